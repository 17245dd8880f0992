//! The stop signals for real (SIGTERM, SIGINT, SIGHUP, SIGQUIT): the executor's handlers are
//! installed, another thread sends the signal to the process mid-run, and the loop must end
//! normally with the wheels' last command being stop. (Without a handler each of these signals
//! would kill the test process, so the test cannot pass by accident.) In its own file because
//! signal dispositions are process-wide.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, StopReason};
use ducklane::hal::mock::{DriveEvent, RecordingDrive, ScriptedCamera};
use ducklane::hal::{Frame, ManualClock, MonotonicClock, WheelDuty};
use ducklane::lane::LaneEstimate;

#[test]
fn each_stop_signal_mid_run_stops_the_motors_and_ends_with_exit_0() {
    assert_eq!(
        ducklane::executor::safety::STOP_SIGNALS,
        [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGQUIT]
    );
    for signal in ducklane::executor::safety::STOP_SIGNALS {
        signal_mid_run_stops_the_motors(signal);
    }
}

fn signal_mid_run_stops_the_motors(signal: libc::c_int) {
    let mut config = Config::default();
    config.executor.rate_hz = 200.0;
    config.executor.watchdog_periods = 100; // 0.5 s: generous for a loaded machine
    config.executor.report_interval_s = 0.0;
    // A camera that never delivers (its clock never moves): the loop runs in real time and the
    // controller coasts, which is all this test needs.
    let camera = ScriptedCamera::new(Vec::new(), ManualClock::new(0));
    let drive = RecordingDrive::new(100_000);
    let log = drive.log();
    let perceive = |_: &Frame<'_>, _: u64| LaneEstimate::default();
    let decide = |_: &ControlInput| WheelDuty::new(0.4, 0.4);
    let exit_code = Arc::new(AtomicI32::new(-1));
    let seen = Arc::clone(&exit_code);
    let mut ex = Executor::new(&config, camera, drive, MonotonicClock, perceive, decide)
        .with_exit_action(Arc::new(move |code| seen.store(code, Ordering::SeqCst)));
    let guard = ex
        .install_process_handlers()
        .expect("install the signal handlers");

    let snapshot = ex.snapshot();
    let killer = std::thread::spawn(move || {
        // Wait until the loop is driving, then signal the whole process.
        while snapshot.lock().unwrap().counters.cycles < 20 {
            std::thread::sleep(Duration::from_millis(5));
        }
        // SAFETY: kill(2) on our own pid with a signal whose handler is installed.
        let rc = unsafe { libc::kill(libc::getpid(), signal) };
        assert_eq!(rc, 0);
    });
    let report = ex.run(RunLimits::forever());
    killer.join().unwrap();
    drop(guard);

    println!("{}", report.to_text());
    assert_eq!(report.reason, StopReason::Stopped, "signal {signal}");
    assert_eq!(report.exit_code, ducklane::exit::OK);
    assert!(report.monitor.counters.cycles >= 20);
    assert_eq!(
        exit_code.load(Ordering::SeqCst),
        -1,
        "neither watchdog nor panic fired"
    );
    let log = log.lock().unwrap();
    assert_eq!(log.overflow, 0);
    let sets = log
        .events
        .iter()
        .filter(|e| matches!(e, DriveEvent::Set(_)))
        .count();
    assert!(sets >= 20, "the loop was driving: {sets} commands");
    assert_eq!(
        log.events.last(),
        Some(&DriveEvent::Stop),
        "the last command is stop"
    );
}
