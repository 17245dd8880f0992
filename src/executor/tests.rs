//! The loop against the mock HAL in virtual time: latest frame wins, coasting, the schedule on
//! overruns, the budget, faults and every way of ending a run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use ducklane_hal::mock::{
    CameraEvent, DriveEvent, DriveLog, OwnedImage, RecordingDrive, ScriptedCamera,
};
use ducklane_hal::{FaultKind, Frame, ManualClock, PixelFormat, WheelDuty};

use super::*;
use crate::lane::LinesFound;

const P: u64 = 33_333_333; // the default period, 30 Hz

fn config() -> Config {
    let mut c = Config::default();
    c.executor.report_interval_s = 0.0;
    c
}

fn images() -> Vec<OwnedImage> {
    (0..3)
        .map(|i| OwnedImage::filled(4, 2, PixelFormat::Grey, i as u8))
        .collect()
}

/// Perception that reports which image it saw (its fill value) in `frame_seq`'s place.
fn seeing(seen: Arc<Mutex<Vec<u8>>>) -> impl FnMut(&Frame<'_>, u64) -> LaneEstimate {
    move |f: &Frame<'_>, _now: u64| {
        seen.lock().unwrap().push(f.row(0)[0]);
        LaneEstimate {
            found: LinesFound {
                yellow: true,
                white: false,
            },
            frame_seq: f.sequence,
            frame_timestamp_ns: f.timestamp_ns,
            ..LaneEstimate::default()
        }
    }
}

fn forward(_: &ControlInput) -> WheelDuty {
    WheelDuty::new(0.3, 0.3)
}

/// The executor every test here drives: the test config, a scripted camera and recording drive
/// on a manual clock, and the watchdog off (it runs on the wall clock;
/// `tests/executor_stops/watchdog.rs` tests it).
fn executor<P: Perceive, Q: Decide>(
    camera: ScriptedCamera,
    drive: RecordingDrive,
    clock: ManualClock,
    perceive: P,
    decide: Q,
) -> Executor<ScriptedCamera, RecordingDrive, ManualClock, P, Q> {
    Executor::new(&config(), camera, drive, clock, perceive, decide)
        .with_watchdog(WatchdogMode::Off)
}

fn events(log: &Arc<Mutex<DriveLog>>) -> Vec<DriveEvent> {
    log.lock().unwrap().events.clone()
}

/// Release times seen by the observer.
#[derive(Default)]
struct Releases(Vec<u64>);

impl Observer for Releases {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.0.push(r.release_ns);
    }
}

#[test]
fn a_burst_of_three_frames_processes_only_the_newest_and_counts_two_dropped() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone())
        .at(10, CameraEvent::Frame { index: 0 })
        .at(11, CameraEvent::Frame { index: 1 })
        .at(12, CameraEvent::Frame { index: 2 });
    let seen = Arc::new(Mutex::new(Vec::new()));
    let drive = RecordingDrive::new(16);
    let mut ex = executor(camera, drive, clock, seeing(seen.clone()), forward);
    let report = ex.run(RunLimits::cycles(3));
    assert_eq!(
        *seen.lock().unwrap(),
        [2],
        "only the newest image is perceived, once"
    );
    let c = report.monitor.counters;
    assert_eq!(c.frames_processed, 1);
    assert_eq!(c.frames_dropped, 2);
    assert_eq!(c.cycles_without_frame, 2);
    assert_eq!(report.capture.dropped, 2);
    assert_eq!(report.reason, StopReason::CycleLimit);
}

#[test]
fn without_a_new_frame_the_controller_is_asked_anyway_with_the_growing_frame_age() {
    let clock = ManualClock::new(0);
    let camera =
        ScriptedCamera::new(images(), clock.clone()).at(0, CameraEvent::Frame { index: 1 });
    let inputs = Arc::new(Mutex::new(Vec::new()));
    let log_inputs = inputs.clone();
    let decide = move |i: &ControlInput| {
        log_inputs.lock().unwrap().push(*i);
        WheelDuty::STOP
    };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, RecordingDrive::new(8), clock, seeing(seen), decide);
    let report = ex.run(RunLimits::cycles(3));
    let inputs = inputs.lock().unwrap();
    let got: Vec<(bool, Option<u64>, u64)> = inputs
        .iter()
        .map(|i| (i.estimate.is_some(), i.frame_age_ns, i.now_ns))
        .collect();
    assert_eq!(
        got,
        [
            (true, Some(0), 0),
            (false, Some(P), P),
            (false, Some(2 * P), 2 * P)
        ]
    );
    assert!(inputs.iter().all(|i| i.period_ns == P));
    assert_eq!(report.monitor.counters.cycles_without_frame, 2);
    assert_eq!(report.monitor.stages.frame_age.max_ns(), 2 * P);
}

#[test]
fn an_overrunning_stage_is_one_miss_and_the_schedule_skips_instead_of_bursting() {
    let clock = ManualClock::new(1_000);
    let camera = ScriptedCamera::new(images(), clock.clone());
    let slow = clock.clone();
    let mut calls = 0;
    // The third control call takes 2.5 periods.
    let decide = move |_: &ControlInput| {
        calls += 1;
        if calls == 3 {
            slow.advance_ns(5 * P / 2);
        }
        WheelDuty::STOP
    };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, RecordingDrive::new(8), clock, seeing(seen), decide)
        .with_observer(Releases::default());
    let report = ex.run(RunLimits::cycles(5));
    let origin = 1_000;
    // Cycle 2 (released at 2P) ends at 4.5P: 3P and 4P are skipped, the next release is 5P.
    let want: Vec<u64> = [0, 1, 2, 5, 6].iter().map(|k| origin + k * P).collect();
    assert_eq!(ex.observer().0, want);
    let c = report.monitor.counters;
    assert_eq!((c.deadline_misses, c.skipped_periods), (1, 2));
    assert_eq!(
        c.budget_overruns, 1,
        "2.5 periods is over the 20 ms budget too"
    );
    assert_eq!(
        report.monitor.stages.jitter.max_ns(),
        0,
        "every cycle started on its release"
    );
}

#[test]
fn over_budget_but_on_time_is_counted_as_budget_overrun_not_as_a_miss() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone()).periodic(0, P, 4);
    let slow = clock.clone();
    // 25 ms of perception: over the 20 ms budget, inside the 33.3 ms period.
    let perceive = move |f: &Frame<'_>, _now: u64| {
        slow.advance_ns(25_000_000);
        LaneEstimate {
            frame_seq: f.sequence,
            ..LaneEstimate::default()
        }
    };
    let mut ex = executor(camera, RecordingDrive::new(8), clock, perceive, forward);
    let report = ex.run(RunLimits::cycles(4));
    let c = report.monitor.counters;
    assert_eq!((c.budget_overruns, c.deadline_misses), (4, 0));
    assert_eq!(c.cycles_without_line, 4, "the estimates found no line");
    let s = report.monitor.stages;
    assert_eq!(s.vision.min_ns(), 25_000_000);
    assert_eq!(
        (s.pickup_age.count(), s.pickup_age.max_ns()),
        (4, 0),
        "each frame was taken as it came"
    );
    assert_eq!(
        s.frame_age.min_ns(),
        25_000_000,
        "the age at control includes vision"
    );
}

#[test]
fn a_camera_fault_stops_the_motors_and_ends_the_run_as_a_hardware_fault() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone())
        .periodic(0, P, 2)
        .at(2 * P, CameraEvent::Fault(FaultKind::Disconnected));
    let drive = RecordingDrive::new(8);
    let log = drive.log();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, drive, clock, seeing(seen), forward);
    let report = ex.run(RunLimits::forever());
    match report.reason {
        StopReason::Fault { stage, error } => {
            assert_eq!(stage, FaultStage::Capture);
            assert_eq!(error.kind, FaultKind::Disconnected);
        }
        other => panic!("expected a fault, got {other:?}"),
    }
    assert_eq!(report.exit_code, crate::exit::HARDWARE);
    let ev = events(&log);
    assert_eq!(
        ev.len(),
        4,
        "two cycles, the fault's stop, the final stop: {ev:?}"
    );
    assert_eq!(
        ev[2],
        DriveEvent::Stop,
        "stopped at the fault, before the report"
    );
    assert_eq!(log.lock().unwrap().last_duty(), Some(WheelDuty::STOP));
    assert!(report.to_text().contains("hardware fault in capture"));
    assert_eq!(
        report.monitor.counters.camera_errors, 1,
        "the fault that ended the run is counted although its cycle never completed"
    );
}

#[test]
fn a_camera_that_reopens_after_a_fault_is_driven_again_after_a_stop() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone())
        .periodic(0, P, 2)
        .at(2 * P, CameraEvent::Fault(FaultKind::Io))
        .at(3 * P, CameraEvent::Frame { index: 2 })
        .recoverable(1);
    let drive = RecordingDrive::new(16);
    let log = drive.log();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, drive, clock, seeing(seen.clone()), forward);
    let report = ex.run(RunLimits::cycles(4));
    assert_eq!(report.reason, StopReason::CycleLimit);
    assert_eq!(report.monitor.counters.camera_recoveries, 1);
    assert_eq!(ex.camera().recover_calls, 1);
    assert_eq!(
        *seen.lock().unwrap(),
        [0, 1, 2],
        "frames after the reopen are processed"
    );
    let ev = events(&log);
    let fwd = DriveEvent::Set(WheelDuty::new(0.3, 0.3));
    assert_eq!(
        ev[..3],
        [fwd, fwd, DriveEvent::Stop],
        "stopped at the fault: {ev:?}"
    );
    assert_eq!(ev[3], fwd, "driving again after the reopen: {ev:?}");
    assert_eq!(log.lock().unwrap().last_duty(), Some(WheelDuty::STOP));
    // The recovered fault is in every form of the report, beside the drive's counters.
    let c = &report.monitor.counters;
    assert_eq!((c.camera_errors, c.io_errors, c.retries), (1, 0, 0));
    let text = report.to_text();
    assert!(
        text.contains("drive I/O errors 0, retries 0; camera errors 1, camera reopened 1 times"),
        "{text}"
    );
    assert!(
        report
            .monitor
            .one_line()
            .contains(" io_errors=0 camera_errors=1 "),
        "{}",
        report.monitor.one_line()
    );
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["counters"]["camera_errors"], 1);
    assert_eq!(json["counters"]["camera_recoveries"], 1);
}

#[test]
fn a_drive_fault_stops_the_motors_counts_the_io_error_and_ends_as_a_hardware_fault() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone()).periodic(0, P, 10);
    let drive = RecordingDrive::new(8).failing_after(2, FaultKind::Io);
    let log = drive.log();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, drive, clock, seeing(seen), forward);
    let report = ex.run(RunLimits::forever());
    assert!(matches!(
        report.reason,
        StopReason::Fault {
            stage: FaultStage::Actuation,
            ..
        }
    ));
    assert_eq!(report.exit_code, crate::exit::HARDWARE);
    assert_eq!(report.monitor.counters.io_errors, 1);
    assert_eq!(
        report.monitor.counters.cycles, 2,
        "the failed cycle did not complete"
    );
    assert_eq!(log.lock().unwrap().last_duty(), Some(WheelDuty::STOP));
}

#[test]
fn the_end_of_a_replayed_stream_is_a_normal_end_with_the_motors_stopped() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone())
        .periodic(0, P, 3)
        .at(3 * P, CameraEvent::Fault(FaultKind::EndOfStream));
    let drive = RecordingDrive::new(8);
    let log = drive.log();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, drive, clock, seeing(seen.clone()), forward);
    let report = ex.run(RunLimits::forever());
    assert_eq!(report.reason, StopReason::EndOfStream);
    assert_eq!(report.exit_code, crate::exit::OK);
    assert_eq!(*seen.lock().unwrap(), [0, 1, 2]);
    assert_eq!(events(&log).last(), Some(&DriveEvent::Stop));
}

#[test]
fn the_stop_flag_ends_the_run_at_the_next_cycle_with_a_stop_command() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone());
    let drive = RecordingDrive::new(16);
    let log = drive.log();
    let flag = Arc::new(AtomicBool::new(false));
    let setter = flag.clone();
    let mut calls = 0;
    let decide = move |_: &ControlInput| {
        calls += 1;
        if calls == 4 {
            setter.store(true, Ordering::Release);
        }
        WheelDuty::new(0.2, 0.2)
    };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, drive, clock, seeing(seen), decide).with_stop_flag(flag);
    let report = ex.run(RunLimits::forever());
    assert_eq!(report.reason, StopReason::Stopped);
    assert_eq!(report.exit_code, crate::exit::OK);
    assert_eq!(
        report.monitor.counters.cycles, 4,
        "the cycle that saw the flag completed, no more"
    );
    let ev = events(&log);
    assert_eq!(
        ev.iter()
            .filter(|e| matches!(e, DriveEvent::Set(_)))
            .count(),
        4
    );
    assert_eq!(ev.last(), Some(&DriveEvent::Stop));
}

#[test]
fn a_virtual_time_limit_ends_the_run_before_the_first_release_at_or_after_it() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone()).periodic(0, P, 100);
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(
        camera,
        RecordingDrive::new(32),
        clock,
        seeing(seen),
        forward,
    );
    let report = ex.run(RunLimits::until_ns(10 * P));
    assert_eq!(report.reason, StopReason::TimeLimit);
    assert_eq!(report.monitor.counters.cycles, 10);
    assert_eq!(report.monitor.counters.frames_dropped, 0);
}

#[test]
fn the_json_report_carries_counters_and_stage_quantiles() {
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(images(), clock.clone())
        .at(1, CameraEvent::Frame { index: 0 })
        .at(2, CameraEvent::Frame { index: 1 });
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut ex = executor(camera, RecordingDrive::new(8), clock, seeing(seen), forward);
    let report = ex.run(RunLimits::cycles(2));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("report.json");
    write_json_report(&report, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["exit_code"], 0);
    assert_eq!(v["stop_reason"], "cycle limit reached");
    assert_eq!(v["counters"]["cycles"], 2);
    assert_eq!(v["counters"]["frames_dropped"], 1);
    assert_eq!(v["frames_delivered"], 1);
    assert_eq!(v["stages"]["compute"]["count"], 2);
    assert_eq!(v["stages"]["vision"]["count"], 1);
    assert!(v["fault"].is_null());
    assert!(v["adaptation"].is_null(), "a closure learns nothing");
    let text = report.to_text();
    assert!(!text.contains("learned"), "{text}");
    for needle in [
        "cycle limit reached",
        "dropped (latest wins) 1",
        "compute",
        "jitter",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
}

/// Perception that has learned a camera pitched 2° further down and a 23 cm lane.
struct Learned;

impl Perceive for Learned {
    fn perceive(&mut self, frame: &Frame<'_>, _: u64) -> LaneEstimate {
        LaneEstimate::nothing_found(frame.sequence, frame.timestamp_ns, frame.timestamp_ns)
    }

    fn adaptation(&self) -> Option<crate::lane::Adaptation> {
        Some(crate::lane::Adaptation {
            pitch_correction_rad: Some(2f64.to_radians()),
            pitch_frames: 120,
            lane_width_m: 0.23,
            configured_lane_width_m: 0.21,
        })
    }
}

#[test]
fn the_report_says_what_perception_learned_of_the_camera_and_the_lane() {
    let clock = ManualClock::new(0);
    let camera =
        ScriptedCamera::new(images(), clock.clone()).at(1, CameraEvent::Frame { index: 0 });
    let mut ex = executor(camera, RecordingDrive::new(8), clock, Learned, forward);
    let report = ex.run(RunLimits::cycles(2));
    let text = report.to_text();
    assert!(
        text.contains("camera pitch +2.00° against the configuration (120 straight-lane frames")
            && text.contains("lane width 23.0 cm (configured 21.0)"),
        "{text}"
    );
    let v: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(v["adaptation"]["pitch_frames"], 120);
    assert_eq!(v["adaptation"]["lane_width_m"], 0.23);
}

#[test]
fn frames_from_the_future_stale_or_going_backwards_are_not_used() {
    assert!(frame_time_ok(90, 100, Some(80)));
    assert!(
        frame_time_ok(90, 100, Some(90)),
        "the same time again is not backwards"
    );
    assert!(!frame_time_ok(101, 100, None), "from the future");
    assert!(!frame_time_ok(0, MAX_FRAME_AGE_NS + 1, None), "stale");
    assert!(!frame_time_ok(50, 100, Some(60)), "backwards");
    assert!(
        frame_time_ok(u64::MAX, u64::MAX, Some(0)),
        "no overflow at the top"
    );
}
