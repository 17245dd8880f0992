//! A camera that stalls (a driver call that never returns): the watchdog, on the wall clock,
//! stops the wheels through the emergency-stop handle and calls the exit action with
//! `exit::WATCHDOG`; once the camera returns, the loop sends no further command.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, StopReason};
use ducklane::hal::mock::{DriveEvent, OwnedImage, RecordingDrive, ScriptedCamera};
use ducklane::hal::{Clock, Frame, ManualClock, MonotonicClock, PixelFormat, WheelDuty};
use ducklane::lane::LaneEstimate;

#[test]
fn a_stalled_camera_trips_the_watchdog_which_stops_the_motors() {
    let mut config = Config::default();
    config.executor.report_interval_s = 0.0;
    // 10 periods at 30 Hz = 333 ms of wall time, generous for a loaded CI machine while the loop
    // runs in virtual time before the stall.
    config.executor.watchdog_periods = 10;
    let limit_ns = config.executor.period_ns() * 10;

    let clock = ManualClock::new(0);
    let images = vec![OwnedImage::filled(8, 4, PixelFormat::Grey, 9)];
    let period = config.executor.period_ns();
    let (release_tx, release_rx) = mpsc::channel();
    let stalled_at_ns = Arc::new(AtomicU64::new(0));
    // The 30th read blocks until `release` fires.
    let stalled = Arc::clone(&stalled_at_ns);
    let camera = crate::GatedCamera {
        inner: ScriptedCamera::new(images, clock.clone()).periodic(0, period, 100),
        reads: 0,
        before_read: move |n| {
            if n == 30 {
                stalled.store(MonotonicClock.now_ns(), Ordering::SeqCst);
                let _ = release_rx.recv();
            }
        },
    };
    let drive = RecordingDrive::new(256);
    let log = drive.log();
    let perceive = |_: &Frame<'_>, _: u64| LaneEstimate::default();
    let decide = |_: &ControlInput| WheelDuty::new(0.3, 0.3);

    let (fired_tx, fired_rx) = mpsc::channel();
    let fired_tx = Mutex::new(fired_tx);
    let exit = Arc::new(move |code: i32| {
        let _ = fired_tx
            .lock()
            .unwrap()
            .send((code, MonotonicClock.now_ns()));
    });
    // The watchdog limit comes from the configuration (the default mode).
    let mut ex =
        Executor::new(&config, camera, drive, clock, perceive, decide).with_exit_action(exit);
    let runner = std::thread::spawn(move || ex.run(RunLimits::forever()));

    let (code, fired_ns) = fired_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the watchdog fired");
    assert_eq!(code, ducklane::exit::WATCHDOG);
    let stalled_ns = stalled_at_ns.load(Ordering::SeqCst);
    assert!(
        stalled_ns > 0,
        "the watchdog fired before the camera stalled"
    );
    let latency_ns = fired_ns - stalled_ns;
    println!(
        "watchdog fired {:.1} ms after the stall (limit {:.1} ms)",
        latency_ns as f64 / 1e6,
        limit_ns as f64 / 1e6
    );
    assert!(latency_ns >= limit_ns, "never before its limit");
    {
        let log = log.lock().unwrap();
        assert_eq!(log.events.len(), 30, "29 cycles of commands, then the stop");
        assert_eq!(log.events.last(), Some(&DriveEvent::EmergencyStop));
    }

    // The camera comes back: the loop sees the tripped watchdog and sends nothing but stop.
    release_tx.send(()).unwrap();
    let report = runner.join().unwrap();
    assert_eq!(report.reason, StopReason::Watchdog);
    assert_eq!(report.exit_code, ducklane::exit::WATCHDOG);
    let log = log.lock().unwrap();
    let after: Vec<_> = log.events[29..].to_vec();
    assert_eq!(after, [DriveEvent::EmergencyStop, DriveEvent::Stop]);
}
