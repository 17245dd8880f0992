//! A panic on another thread while the loop drives (a helper thread: capture, encoders,
//! recorder, reporter all run under the same process-wide panic hook): the hook commands the
//! emergency stop, which latches the real HUT driver, so no command reaches the bus after it,
//! though the loop runs on. In its own file because the panic hook is process-wide.

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, StopReason};
use ducklane::hal::hut::MOTOR_ADDRESS;
use ducklane::hal::mock::{OwnedImage, ScriptedCamera};
use ducklane::hal::recording::{RecordingBus, TxLog};
use ducklane::hal::{Frame, ManualClock, PixelFormat, WheelDuty};
use ducklane::lane::LaneEstimate;

mod common;

#[test]
fn a_panic_on_a_helper_thread_stops_the_motors_and_no_command_follows() {
    let log = TxLog::default();
    let bus = || RecordingBus::new(MOTOR_ADDRESS, &log);
    let drive = common::hut::drive(bus(), bus(), &log);
    let mut config = Config::default();
    config.executor.report_interval_s = 0.0;
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(
        vec![OwnedImage::filled(8, 4, PixelFormat::Grey, 9)],
        clock.clone(),
    )
    .periodic(0, config.executor.period_ns(), 1_000_000);
    // The loop waits for the helper's panic at cycle 20 (so that it cannot finish first).
    let (panicked_tx, panicked_rx) = std::sync::mpsc::channel::<()>();
    let panicked_rx = Mutex::new(Some(panicked_rx));
    let mut cycle = 0;
    let (start_helper, helper_go) = std::sync::mpsc::channel::<()>();
    let decide = move |_: &ControlInput| {
        cycle += 1;
        if cycle == 20 {
            start_helper.send(()).unwrap();
            if let Some(rx) = panicked_rx.lock().unwrap().take() {
                let _ = rx.recv_timeout(Duration::from_secs(30));
            }
        }
        WheelDuty::new(0.5, 0.5)
    };
    let perceive = |_: &Frame<'_>, _: u64| LaneEstimate::default();
    let exit_code = Arc::new(AtomicI32::new(-1));
    let seen = Arc::clone(&exit_code);
    let mut ex = Executor::new(&config, camera, drive, clock, perceive, decide)
        .with_exit_action(Arc::new(move |code| seen.store(code, Ordering::SeqCst)));
    let guard = ex.install_process_handlers().expect("install the handlers");
    let helper = std::thread::spawn(move || {
        helper_go.recv().unwrap();
        let result = std::panic::catch_unwind(|| panic!("a bug in a helper thread"));
        assert!(result.is_err());
        panicked_tx.send(()).unwrap();
    });
    let report = ex.run(RunLimits::cycles(100));
    helper.join().unwrap();
    drop(guard);
    assert_eq!(exit_code.load(Ordering::SeqCst), ducklane::exit::PANIC);
    assert!(
        matches!(report.reason, StopReason::Fault { .. }),
        "the loop's next command was refused: {:?}",
        report.reason
    );
    common::hut::assert_the_stop_is_the_last_word(&log.take(), "helper panic");
}
