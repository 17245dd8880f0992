//! The emergency stop is the bus's last word. The real HUT driver (over a recording I2C bus and
//! GPIO lines) under the executor: the loop stalls in one stage (the camera read, vision,
//! control, or inside a bus transaction of the command), the watchdog trips and commands the stop, the stage returns
//! and the loop carries on; or a thread panics while the loop drives. In every case the last
//! transactions on the bus are the stop, and no command follows it.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits};
use ducklane::hal::hut::MOTOR_ADDRESS;
use ducklane::hal::mock::{OwnedImage, ScriptedCamera};
use ducklane::hal::recording::{RecordingBus, StallingBus, TxLog};
use ducklane::hal::{Frame, ManualClock, PixelFormat, WheelDuty};
use ducklane::lane::LaneEstimate;

/// Where the loop stalls, at its `STALL_CYCLE`-th cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// Inside `Camera::latest` (a driver call that does not return).
    Capture,
    Vision,
    Control,
    /// Inside the command's second block write.
    Actuation,
}

const STALL_CYCLE: u32 = 20;

fn stall_in(stage: Stage) {
    let log = TxLog::default();
    let (release, stalled) = mpsc::channel::<()>();
    let bus = || RecordingBus::new(MOTOR_ADDRESS, &log);
    // The receiver stalls the bus (the command's second block write, after start-up's stop of
    // 4 and 4 per command) or the stage, once.
    let (drive, stage_gate) = if stage == Stage::Actuation {
        let stall_at = 4 + 4 * (STALL_CYCLE - 1) + 2;
        let stalling = StallingBus::new(bus(), stall_at, stalled);
        let drive = crate::common::hut::drive(stalling, StallingBus::never(bus()), &log);
        (drive, None)
    } else {
        let drive =
            crate::common::hut::drive(StallingBus::never(bus()), StallingBus::never(bus()), &log);
        (drive, Some(stalled))
    };
    let stage_gate = Arc::new(Mutex::new(stage_gate));

    let mut config = Config::default();
    config.executor.report_interval_s = 0.0;
    config.executor.watchdog_periods = 10;
    let period = config.executor.period_ns();
    let clock = ManualClock::new(0);
    let cycles = Arc::new(AtomicU32::new(0));
    let stall_here = move |here: Stage, n: u32| {
        if here == stage
            && n == STALL_CYCLE
            && let Some(r) = stage_gate.lock().unwrap().take()
        {
            let _ = r.recv();
        }
    };
    let s0 = stall_here.clone();
    let camera = crate::GatedCamera {
        inner: ScriptedCamera::new(
            vec![OwnedImage::filled(8, 4, PixelFormat::Grey, 9)],
            clock.clone(),
        )
        .periodic(0, period, 1000),
        reads: 0,
        before_read: move |n| s0(Stage::Capture, n),
    };
    let (c1, s1) = (Arc::clone(&cycles), stall_here.clone());
    let perceive = move |_: &Frame<'_>, _: u64| {
        s1(Stage::Vision, c1.fetch_add(1, Ordering::SeqCst) + 1);
        LaneEstimate::default()
    };
    let c2 = Arc::clone(&cycles);
    let decide = move |_: &ControlInput| {
        stall_here(Stage::Control, c2.load(Ordering::SeqCst));
        WheelDuty::new(0.5, 0.5)
    };
    let (fired_tx, fired_rx) = mpsc::channel();
    let fired_tx = Mutex::new(fired_tx);
    let exit = Arc::new(move |code: i32| {
        let _ = fired_tx.lock().unwrap().send(code);
    });
    let mut ex =
        Executor::new(&config, camera, drive, clock, perceive, decide).with_exit_action(exit);
    let runner = std::thread::spawn(move || ex.run(RunLimits::cycles(200)));
    let code = fired_rx
        .recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("{stage:?}: the watchdog never fired"));
    assert_eq!(code, ducklane::exit::WATCHDOG, "{stage:?}");
    release.send(()).unwrap();
    runner.join().unwrap();
    crate::common::hut::assert_the_stop_is_the_last_word(&log.take(), &format!("{stage:?}"));
}

#[test]
fn a_stall_in_the_camera_read_ends_with_the_stop_on_the_bus() {
    stall_in(Stage::Capture);
}

#[test]
fn a_stall_in_vision_ends_with_the_stop_on_the_bus() {
    stall_in(Stage::Vision);
}

#[test]
fn a_stall_in_control_ends_with_the_stop_on_the_bus() {
    stall_in(Stage::Control);
}

#[test]
fn a_stall_inside_a_bus_write_ends_with_the_stop_on_the_bus() {
    stall_in(Stage::Actuation);
}
