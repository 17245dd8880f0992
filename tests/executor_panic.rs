//! A panic inside the loop: the executor's panic hook stops the wheels first (through the
//! emergency-stop handle, not the loop), then reports and calls the exit action with
//! `exit::PANIC`. The release build aborts right there; tests unwind, so the exit action here
//! only records the code and `catch_unwind` takes the panic. In its own file because the panic
//! hook is process-wide.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, WatchdogMode};
use ducklane::hal::mock::{DriveEvent, RecordingDrive, ScriptedCamera};
use ducklane::hal::{Frame, ManualClock, WheelDuty};
use ducklane::lane::LaneEstimate;

#[test]
fn a_panic_in_the_loop_stops_the_motors_first_and_exits_with_the_panic_code() {
    let mut config = Config::default();
    config.executor.report_interval_s = 0.0;
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(Vec::new(), clock.clone());
    let drive = RecordingDrive::new(64);
    let log = drive.log();
    let perceive = |_: &Frame<'_>, _: u64| LaneEstimate::default();
    let mut calls = 0;
    let decide = move |_: &ControlInput| {
        calls += 1;
        assert!(calls < 10, "a bug in the controller at cycle {calls}");
        WheelDuty::new(0.5, 0.5)
    };
    let exit_code = Arc::new(AtomicI32::new(-1));
    let seen = Arc::clone(&exit_code);
    let mut ex = Executor::new(&config, camera, drive, clock, perceive, decide)
        // The watchdog runs (and must be joined while the panic unwinds out of `run`).
        .with_watchdog(WatchdogMode::Wall {
            limit: Duration::from_secs(30),
        })
        .with_exit_action(Arc::new(move |code| seen.store(code, Ordering::SeqCst)));
    let guard = ex.install_process_handlers().expect("install the handlers");

    let result = catch_unwind(AssertUnwindSafe(|| ex.run(RunLimits::forever())));
    assert!(result.is_err(), "the panic propagated out of run()");
    assert_eq!(exit_code.load(Ordering::SeqCst), ducklane::exit::PANIC);
    {
        let log = log.lock().unwrap();
        assert_eq!(
            log.events.len(),
            10,
            "9 commands, then the emergency stop: {:?}",
            log.events
        );
        assert!(
            log.events[..9]
                .iter()
                .all(|e| matches!(e, DriveEvent::Set(_)))
        );
        assert_eq!(log.events.last(), Some(&DriveEvent::EmergencyStop));
    }

    // A panic on any other thread stops the wheels too.
    exit_code.store(-1, Ordering::SeqCst);
    let other = std::thread::spawn(|| panic!("a bug in a helper thread")).join();
    assert!(other.is_err());
    assert_eq!(exit_code.load(Ordering::SeqCst), ducklane::exit::PANIC);
    assert_eq!(log.lock().unwrap().events.len(), 11);

    // Dropping the guard puts the previous hook back: no more stops from this executor.
    drop(guard);
    exit_code.store(-1, Ordering::SeqCst);
    let after = std::thread::spawn(|| panic!("after the run")).join();
    assert!(after.is_err());
    assert_eq!(exit_code.load(Ordering::SeqCst), -1);
    assert_eq!(log.lock().unwrap().events.len(), 11);
}
