//! Checks run by hand on the robot: `run --dry-run` (opens everything, moves nothing),
//! `hw wheels` (each wheel forward then backward at low duty, to confirm direction polarity,
//! which Duckietown's sources leave open: README, "Check on your robot") and `hw leds` (each
//! physical LED in turn, to confirm their order, and each status colour).
//!
//! Every path that moves a wheel ends in a stop: at the end, on Ctrl-C/SIGTERM (a signal handler
//! sets a flag that the waits check every 10 ms), on an error, and on a panic (a hook calls the
//! drive's emergency stop before the process aborts).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};

use super::response::{StepDrive, StepResponse};
use super::trim::{AGREEMENT, MAX_RUNS, TrimDrive, TrimRun, calibrate, kinematics_yaml};
use super::{bring_up, bring_up_board};
use crate::config::Config;
use crate::hal::leds::{LED_COUNT, Status, StatusLights};
use crate::hal::{Camera, Clock, Drive, EmergencyStop, Encoders, MonotonicClock, WheelDuty};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Route the executor's stop signals (SIGINT, SIGTERM, SIGHUP, SIGQUIT) to the [`INTERRUPTED`]
/// flag.
fn catch_signals() -> &'static AtomicBool {
    INTERRUPTED.store(false, Ordering::SeqCst);
    for sig in crate::executor::safety::STOP_SIGNALS {
        // SAFETY: installing a handler that only stores to an atomic.
        unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
    }
    &INTERRUPTED
}

/// On a panic, stop the wheels before anything else (release builds abort on panic, so no
/// destructor would run).
fn stop_on_panic(estop: Arc<dyn EmergencyStop>) {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        estop.stop_now();
        previous(info);
    }));
}

/// Wait until `deadline_ns` or until `stop` is set; false if interrupted.
pub(super) fn wait(clock: &dyn Clock, deadline_ns: u64, stop: &AtomicBool) -> bool {
    while clock.now_ns() < deadline_ns {
        if stop.load(Ordering::SeqCst) {
            return false;
        }
        clock.sleep_until_ns(deadline_ns.min(clock.now_ns() + 10_000_000));
    }
    !stop.load(Ordering::SeqCst)
}

/// Pause after a measuring run, wheels stopped, so that the next starts from rest \[s\].
const PAUSE_AFTER_RUN_S: f64 = 0.5;

/// One measuring run on the wheels (`hw trim`, `hw response`): `drive_it` commands them and
/// returns what it measured, `None` when `stop` interrupted it. The wheels are stopped
/// whatever it returned, error included, and after a whole run the robot rests
/// `PAUSE_AFTER_RUN_S`.
pub(super) fn run_then_stop<T>(
    drive: &mut dyn Drive,
    clock: &dyn Clock,
    stop: &AtomicBool,
    drive_it: impl FnOnce(&mut dyn Drive) -> Result<Option<T>>,
) -> Result<Option<T>> {
    let measured = drive_it(drive);
    let stopped = drive.stop().context("stopping after the run");
    let measured = measured?;
    stopped?;
    if measured.is_some() {
        wait(
            clock,
            clock.now_ns() + (PAUSE_AFTER_RUN_S * 1e9) as u64,
            stop,
        );
    }
    Ok(measured)
}

/// One step of the wheel check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelStep {
    pub label: &'static str,
    pub duty: WheelDuty,
    pub duration_ns: u64,
}

/// Left forward, left backward, right forward, right backward, each for `seconds` at `duty`,
/// with a 0.5 s stop after each.
pub fn wheel_steps(duty: f32, seconds: f64) -> Vec<WheelStep> {
    let run_ns = (seconds * 1e9) as u64;
    let pause = |label| WheelStep {
        label,
        duty: WheelDuty::STOP,
        duration_ns: 500_000_000,
    };
    let mut steps = Vec::new();
    for (label, d) in [
        (
            "LEFT wheel FORWARD (it should push the robot forward)",
            WheelDuty::new(duty, 0.0),
        ),
        ("LEFT wheel BACKWARD", WheelDuty::new(-duty, 0.0)),
        (
            "RIGHT wheel FORWARD (it should push the robot forward)",
            WheelDuty::new(0.0, duty),
        ),
        ("RIGHT wheel BACKWARD", WheelDuty::new(0.0, -duty)),
    ] {
        steps.push(WheelStep {
            label,
            duty: d,
            duration_ns: run_ns,
        });
        steps.push(pause("stop"));
    }
    steps
}

/// Run `steps` on `drive`; stop at the end, on `stop`, and on an error (then return it).
/// `after` sees each step once it has finished. Ok(false) if interrupted.
pub fn run_steps(
    drive: &mut dyn Drive,
    clock: &dyn Clock,
    steps: &[WheelStep],
    stop: &AtomicBool,
    mut after: impl FnMut(&WheelStep),
) -> Result<bool> {
    let mut completed = true;
    for step in steps {
        if let Err(e) = drive.set(step.duty) {
            let _ = drive.stop();
            return Err(e).context(step.label);
        }
        let deadline = clock.now_ns() + step.duration_ns;
        if !wait(clock, deadline, stop) {
            completed = false;
            break;
        }
        after(step);
    }
    drive.stop().context("final stop")?;
    Ok(completed)
}

/// `ducklane hw wheels`.
pub fn wheels(c: &Config, duty: f32, seconds: f64) -> Result<()> {
    let stop = catch_signals();
    let mut robot_board = bring_up_board(c)?;
    for line in &robot_board.report {
        println!("{line}");
    }
    stop_on_panic(robot_board.drive.emergency_stop());
    let encoders = match robot_board.gpio.chip() {
        Some(chip) => Some(crate::hal::encoders::GpioEncoders::start(
            chip,
            c.hardware.encoder_left_line,
            c.hardware.encoder_right_line,
            robot_board.drive.directions(),
        )?),
        None => None,
    };
    println!("Wheels off the ground! Ctrl-C stops them at any time.");
    let steps = wheel_steps(duty, seconds);
    let clock = MonotonicClock;
    let mut last = encoders.as_ref().map(|e| e.ticks());
    let done = run_steps(&mut robot_board.drive, &clock, &steps, stop, |step| {
        if step.duty.is_stop() {
            return;
        }
        print!(
            "{} at duty {:.2}",
            step.label,
            step.duty.left + step.duty.right
        );
        if let (Some(e), Some(before)) = (&encoders, last) {
            let now = e.ticks();
            print!(
                ": encoder ticks left {:+}, right {:+}",
                now.left - before.left,
                now.right - before.right
            );
            last = Some(now);
        }
        println!();
    })?;
    println!(
        "{}; motors stopped. If a wheel turned the wrong way, set hardware.invert_left or \
         invert_right.",
        if done { "done" } else { "interrupted" }
    );
    let s = robot_board.drive.bus_stats();
    println!(
        "bus: {} writes, {} retries, {} failed",
        s.writes, s.retries, s.failed_writes
    );
    Ok(())
}

/// `ducklane hw trim`: the trim from straight runs on the robot's encoders, or in the built-in
/// simulator with its motors `simulate` apart (the right `1 + simulate` times the nominal rate,
/// the left `1 - simulate` times); written as the robot's Duckietown kinematics file.
pub fn trim(c: &Config, how: TrimDrive, out: Option<&Path>, simulate: Option<f64>) -> Result<()> {
    let (path, existing) = super::trim::destination(c, out)?;
    let stop = catch_signals();
    let print = |run: usize, r: &TrimRun| {
        println!(
            "run {run}: with trim {:+.4} the encoders counted left {} right {} ticks: trim {:+.4}",
            r.trim, r.ticks.left, r.ticks.right, r.next_trim
        )
    };
    let simulated = simulate.map(|mismatch| {
        println!(
            "simulated robot on map {:?}: right motor {:+.3}, left {:+.3} of nominal",
            c.sim.map, mismatch, -mismatch
        );
        (c.clone(), mismatch)
    });
    let clear_m = MAX_RUNS as f64 * how.speed_mps * (how.seconds + 0.5);
    let found = on_the_wheels(c, simulated, clear_m, |drive, clock, encoders| {
        calibrate(drive, clock, encoders, &c.kinematics, how, stop, print)
    })?;
    let Some(trim) = found else {
        println!("interrupted: motors stopped, nothing written");
        return Ok(());
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(
        &path,
        kinematics_yaml(existing.as_deref(), &c.kinematics, trim),
    )
    .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "trim {trim:+.4} (confirmed by two runs within {AGREEMENT}) written to {}",
        path.display()
    );
    Ok(())
}

/// Run `measure` with the robot's wheels, clock and encoders (after saying how much floor it
/// needs clear ahead), or with those of the built-in simulator's straight world: `simulated`
/// is the configuration it is built from and its motor mismatch.
fn on_the_wheels<R>(
    c: &Config,
    simulated: Option<(Config, f64)>,
    clear_m: f64,
    measure: impl FnOnce(&mut dyn Drive, &dyn Clock, &dyn Encoders) -> Result<R>,
) -> Result<R> {
    if let Some((sim, mismatch)) = simulated {
        let world = crate::sim::episode::straight_world(&sim, mismatch)?;
        return measure(&mut world.drive(), &world.clock(), &world.encoders());
    }
    let mut board = bring_up_board(c)?;
    for line in &board.report {
        println!("{line}");
    }
    stop_on_panic(board.drive.emergency_stop());
    let Some(chip) = board.gpio.chip() else {
        anyhow::bail!(
            "the encoders need the GPIO character device (hardware.gpio_backend = \"cdev\")"
        );
    };
    let encoders = crate::hal::encoders::GpioEncoders::start(
        chip,
        c.hardware.encoder_left_line,
        c.hardware.encoder_right_line,
        board.drive.directions(),
    )?;
    println!("Wheels on the floor, about {clear_m:.1} m clear ahead! Ctrl-C stops at any time.");
    measure(&mut board.drive, &MonotonicClock, &encoders)
}

/// `ducklane hw response`: `runs` step runs (`how`), each fit printed, then their mean as the
/// `[kinematics]` lines to put in the robot's configuration. `simulate`: in the built-in
/// simulator, its motors with this delay and time constant \[s\].
pub fn response(
    c: &Config,
    how: StepDrive,
    runs: usize,
    simulate: Option<(f64, f64)>,
) -> Result<()> {
    let stop = catch_signals();
    let simulated = simulate.map(|(delay_s, time_constant_s)| {
        println!(
            "simulated robot on map {:?}: delay {delay_s} s, time constant {time_constant_s} s",
            c.sim.map
        );
        let mut sim = c.clone();
        sim.sim.actuation_delay_s = delay_s;
        sim.sim.motor_time_constant_s = time_constant_s;
        (sim, 0.0)
    });
    let clear_m = runs as f64 * how.distance_m();
    let fits = on_the_wheels(c, simulated, clear_m, |drive, clock, encoders| {
        let mut fits = Vec::with_capacity(runs);
        for run in 1..=runs {
            let Some(r) =
                super::response::measure(drive, clock, encoders, &c.kinematics, how, stop)?
            else {
                return Ok(None);
            };
            println!(
                "run {run}: {:.0} ticks after the step from {} to {} m/s: delay {:.3} s, time \
                 constant {:.3} s (fit RMS {:.2} ticks)",
                r.ticks, how.from_mps, how.to_mps, r.delay_s, r.time_constant_s, r.rms_ticks
            );
            fits.push(r);
        }
        Ok(Some(fits))
    })?;
    let Some(fits) = fits else {
        println!("interrupted: motors stopped");
        return Ok(());
    };
    let n = fits.len() as f64;
    let delay = fits.iter().map(|r| r.delay_s).sum::<f64>() / n;
    let tau = fits.iter().map(|r| r.time_constant_s).sum::<f64>() / n;
    let spread = |f: fn(&StepResponse) -> f64| {
        let (lo, hi) = fits
            .iter()
            .map(f)
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        hi - lo
    };
    let (delay_spread, tau_spread) = (spread(|r| r.delay_s), spread(|r| r.time_constant_s));
    println!(
        "mean of {runs} run(s) (spread: delay {delay_spread:.3} s, time constant \
         {tau_spread:.3} s); for the robot's configuration:\n[kinematics]\n\
         actuation_delay_s = {delay:.3}\nmotor_time_constant_s = {tau:.3}"
    );
    if delay_spread > 0.03 || tau_spread > 0.05 {
        println!(
            "the runs disagree: the wheels may slip, or the floor may not be level; measure again"
        );
    }
    Ok(())
}

/// `ducklane hw leds`: each physical LED white for 2 s, then each status colour for 1.5 s.
pub fn leds(c: &Config) -> Result<()> {
    let stop = catch_signals();
    let mut board = bring_up_board(c)?;
    for line in &board.report {
        println!("{line}");
    }
    let clock = MonotonicClock;
    let off = [0, 0, 0];
    let mut go_on = true;
    for p in 0..LED_COUNT as u8 {
        for q in 0..LED_COUNT as u8 {
            board
                .leds
                .set_physical(q, if q == p { [120, 120, 120] } else { off })?;
        }
        println!(
            "physical LED {p} (channels {}..={}) is white: note where it sits",
            3 * p,
            3 * p + 2
        );
        go_on = wait(&clock, clock.now_ns() + 2_000_000_000, stop);
        if !go_on {
            break;
        }
    }
    if go_on {
        for status in [Status::Driving, Status::Searching, Status::Fault] {
            board.leds.show(status)?;
            println!("status {status:?}: every LED {:?}", status.rgb());
            if !wait(&clock, clock.now_ns() + 1_500_000_000, stop) {
                break;
            }
        }
    }
    board.leds.show(Status::Off)?;
    println!("LEDs off.");
    Ok(())
}

/// `ducklane run --dry-run`: bring everything up, take frames for about a second, report, and
/// leave the motors stopped.
pub fn dry_run(c: &Config) -> Result<()> {
    let stop = catch_signals();
    let mut robot = bring_up(c)?;
    stop_on_panic(robot.drive.emergency_stop());
    for line in &robot.report {
        println!("{line}");
    }
    robot.leds.show(Status::Searching)?;
    let clock = MonotonicClock;
    let start = clock.now_ns();
    let (mut frames, mut first_ts, mut last_ts, mut max_age_ns) = (0u64, None, 0u64, 0u64);
    while clock.now_ns() < start + 1_000_000_000 && !stop.load(Ordering::SeqCst) {
        robot.camera.wait_frame(c.hardware.video_timeout_ms)?;
        if let Some(f) = robot.camera.latest()? {
            frames += 1;
            first_ts.get_or_insert(f.timestamp_ns);
            last_ts = f.timestamp_ns;
            max_age_ns = max_age_ns.max(clock.now_ns().saturating_sub(f.timestamp_ns));
        }
    }
    let s = robot.camera.stats();
    let span_s = (last_ts - first_ts.unwrap_or(last_ts)) as f64 / 1e9;
    println!(
        "camera: {frames} frames in 1 s ({:.1} fps by timestamps), {} dropped (latest wins), {} \
         sequence gaps, {} capture errors, max frame age {:.1} ms, timestamps {}",
        if span_s > 0.0 {
            (frames - 1) as f64 / span_s
        } else {
            0.0
        },
        s.dropped,
        s.sequence_gaps,
        s.errors,
        max_age_ns as f64 / 1e6,
        match robot.camera.monotonic_timestamps() {
            Some(true) => "monotonic (driver)",
            Some(false) => "NOT monotonic (dequeue time used)",
            None => "unknown (no frame)",
        }
    );
    if let Some(us) = robot.camera.auto_exposure_us() {
        println!("auto-exposure: exposure now {us} us");
    }
    if let Some(e) = &robot.encoders {
        let t = e.ticks();
        println!(
            "encoders: left {} right {} ticks (turn a wheel by hand to see them count)",
            t.left, t.right
        );
    }
    robot.drive.stop()?;
    robot.leds.show(Status::Off)?;
    println!("dry run done: every device answered; the wheels were never moved.");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::FaultKind;
    use crate::hal::ManualClock;
    use crate::hal::mock::{DriveEvent, RecordingDrive};
    use anyhow::bail;

    #[test]
    fn the_wheel_check_runs_each_wheel_both_ways_and_ends_stopped() {
        let mut drive = RecordingDrive::new(64);
        let log = drive.log();
        let clock = ManualClock::new(0);
        let stop = AtomicBool::new(false);
        let steps = wheel_steps(0.3, 1.0);
        let mut seen = Vec::new();
        let done = run_steps(&mut drive, &clock, &steps, &stop, |s| seen.push(s.label)).unwrap();
        assert!(done);
        let events = log.lock().unwrap().events.clone();
        let d = |l, r| DriveEvent::Set(WheelDuty::new(l, r));
        let z = DriveEvent::Set(WheelDuty::STOP);
        assert_eq!(
            events,
            vec![
                d(0.3, 0.0),
                z,
                d(-0.3, 0.0),
                z,
                d(0.0, 0.3),
                z,
                d(0.0, -0.3),
                z,
                DriveEvent::Stop
            ]
        );
        assert_eq!(seen.len(), 8);
        // Virtual time advanced by 4 × 1 s + 4 × 0.5 s.
        assert_eq!(clock.now_ns(), 6_000_000_000);
    }

    #[test]
    fn an_interrupt_stops_at_once() {
        let mut drive = RecordingDrive::new(16);
        let log = drive.log();
        let clock = ManualClock::new(0);
        let stop = AtomicBool::new(true);
        let done = run_steps(&mut drive, &clock, &wheel_steps(0.3, 1.0), &stop, |_| {}).unwrap();
        assert!(!done);
        let events = log.lock().unwrap().events.clone();
        assert_eq!(
            events,
            vec![DriveEvent::Set(WheelDuty::new(0.3, 0.0)), DriveEvent::Stop]
        );
    }

    #[test]
    fn a_drive_fault_stops_and_is_reported() {
        let mut drive = RecordingDrive::new(16).failing_after(2, FaultKind::Io);
        let log = drive.log();
        let clock = ManualClock::new(0);
        let stop = AtomicBool::new(false);
        let err = run_steps(&mut drive, &clock, &wheel_steps(0.3, 1.0), &stop, |_| {}).unwrap_err();
        assert!(
            format!("{err:#}").starts_with("LEFT wheel BACKWARD: "),
            "{err:#}"
        );
        assert_eq!(log.lock().unwrap().events.last(), Some(&DriveEvent::Stop));
    }

    #[test]
    fn a_measuring_run_stops_the_wheels_on_every_ending_and_rests_after_a_whole_one() {
        let stop = AtomicBool::new(false);
        let go = DriveEvent::Set(WheelDuty::new(0.2, 0.2));
        type Outcome = Result<Option<u8>>;
        let endings: [(fn() -> Outcome, u64); 3] = [
            (|| Ok(Some(7)), 500_000_000),
            (|| Ok(None), 0),
            (|| bail!("the encoders went quiet"), 0),
        ];
        for (ending, rest_ns) in endings {
            let mut drive = RecordingDrive::new(8);
            let log = drive.log();
            let clock = ManualClock::new(0);
            let r = run_then_stop(&mut drive, &clock, &stop, |d| {
                d.set(WheelDuty::new(0.2, 0.2))?;
                ending()
            });
            assert_eq!(log.lock().unwrap().events, vec![go, DriveEvent::Stop]);
            assert_eq!(clock.now_ns(), rest_ns);
            match ending() {
                Ok(expected) => assert_eq!(r.unwrap(), expected),
                Err(e) => assert_eq!(r.unwrap_err().to_string(), e.to_string()),
            }
        }
    }
}
