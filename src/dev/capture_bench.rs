//! `ducklane hil-capture-bench` (hidden): the V4L2 capture modes side by side on a real driver.
//!
//! Measures the two ways to capture, draining the V4L2 queue at each tick and a capture thread
//! publishing through a triple buffer, so the default is chosen by measurement. It runs the
//! real executor at
//! `executor.rate_hz` on the real [`V4l2Camera`] once per mode, one after the other, for the
//! same time each, against whatever feeds the device (in the HIL VM: `ducklane hil-feed` into
//! v4l2loopback, `tools/hil/scenarios/capture-bench.sh`). Perception and control are stand-ins
//! that do nothing, and the drive is a null drive, so what differs between the runs is the
//! capture alone. For each mode it reports:
//! * the time spent in `Camera::latest` per cycle (the executor's capture stage histogram);
//! * the frame age at use: perception time − the frame's capture timestamp, for new frames;
//! * frames processed, dropped (latest wins), sequence gaps, cycles without a new frame, errors
//!   (v4l2loopback 0.12.7 numbers its buffers non-consecutively once a capture device was closed
//!   and reopened, so with more than one run per mode the gaps count that, not lost frames);
//! * the process's CPU time (all threads, `getrusage`) per second of run;
//! * the frame memory beyond the driver's mmap buffers (the thread's three copies).
//!
//! and one table with both modes and the ratio thread/drain. The pass criterion is about
//! correctness, not speed: in each mode the run ends on its time limit (no fault), no capture
//! error is counted, at least half the cycles process a new frame, and frames are fresh when
//! used: 99 % of them at most two periods old, none more than three. (A queue read oldest
//! first would age every frame by its depth, four periods here; one scheduling hiccup of the
//! emulated VM on a loaded machine ages one frame by a few milliseconds beyond two periods,
//! which is not a capture fault.) The command exits 1 if any of that
//! fails.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Args;

use super::hil_feed::write_stamp;
use crate::compose::{self, PerceptionStage, World};
use crate::config::Config;
use crate::executor::histogram::{Histogram, Quantiles};
use crate::executor::{CycleRecord, Observer, RunLimits, StopReason};
use crate::exit::{self, OrExit, Outcome};
use crate::hal::v4l2::{CaptureMode, V4l2Camera};
use crate::hal::{Clock, Drive, EmergencyStop, HalError, MonotonicClock, WheelDuty};

/// Arguments of `ducklane hil-capture-bench`.
#[derive(Args, Debug)]
pub struct CaptureBenchArgs {
    /// Configuration laid over the defaults: \[camera\], \[hardware\] (the device) and
    /// executor.rate_hz are used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds each mode runs in all; 1..=3600.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=3600))]
    pub seconds: u64,
    /// Runs per mode, alternating between the modes, each at another phase of the loop against
    /// the feeder (k/N of a period); 1..=100.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub segments: u64,
    /// The feeder stamps its write time into each frame (`hil-feed --stamp`): frame ages are
    /// measured from that, the true capture time, as well as from the camera's timestamp.
    #[arg(long)]
    pub stamped: bool,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What one mode measured, over all its runs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModeResult {
    pub mode: &'static str,
    pub cycles: u64,
    pub deadline_misses: u64,
    /// `Camera::latest` per cycle.
    pub latest: Quantiles,
    /// Perception start minus the feeder's write time (`--stamped`), for each new frame.
    pub frame_age: Option<Quantiles>,
    /// Perception start minus the frame's timestamp as the camera gives it (the driver's when
    /// it is flagged monotonic, else the dequeue time), for each new frame.
    pub frame_age_camera: Quantiles,
    pub frames_processed: u64,
    pub frames_dropped: u64,
    pub sequence_gaps: u64,
    pub cycles_without_frame: u64,
    pub camera_errors: u64,
    /// Process CPU time (user + system, all threads) per second of run [ms/s].
    pub cpu_ms_per_s: f64,
    /// The driver's mmap buffers (the same in both modes) \[B\].
    pub mmap_bytes: usize,
    /// Frame memory beyond the mmap buffers \[B\].
    pub copy_bytes: usize,
    /// Why a run ended early, if one did.
    pub ended_early: Option<String>,
}

/// A drive that accepts everything: the benchmark measures capture, not the motor bus.
struct NullDrive;

struct NullStop;

impl EmergencyStop for NullStop {
    fn stop_now(&self) {}
}

impl Drive for NullDrive {
    fn set(&mut self, _duty: WheelDuty) -> Result<(), HalError> {
        Ok(())
    }

    fn emergency_stop(&self) -> Arc<dyn EmergencyStop> {
        Arc::new(NullStop)
    }
}

/// Per-cycle measurements, kept across a mode's runs (handed from executor to executor).
/// No allocation (fixed histograms).
#[derive(Default)]
struct Observed {
    stamped: bool,
    latest: Histogram,
    age: Histogram,
    age_camera: Histogram,
}

impl Observer for Observed {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.latest.record(r.times.capture_ns);
        if let Some(f) = r.frame {
            // Control runs at `input.now_ns`, right after perception: perception began
            // `vision_ns` earlier, at the end of `Camera::latest`.
            let used_ns = r.input.now_ns - r.times.vision_ns;
            self.age_camera
                .record(used_ns.saturating_sub(f.timestamp_ns));
            if self.stamped
                && let Some(written_ns) = write_stamp(f.data())
            {
                self.age.record(used_ns.saturating_sub(written_ns));
            }
        }
    }
}

/// One mode's totals over its runs.
#[derive(Default)]
struct Tally {
    observed: Observed,
    cycles: u64,
    deadline_misses: u64,
    frames_processed: u64,
    frames_dropped: u64,
    sequence_gaps: u64,
    cycles_without_frame: u64,
    camera_errors: u64,
    cpu_ns: u64,
    wall_ns: u64,
    mmap_bytes: usize,
    copy_bytes: usize,
    ended_early: Option<String>,
}

impl Tally {
    fn result(&self, mode: CaptureMode) -> ModeResult {
        let o = &self.observed;
        ModeResult {
            mode: mode.config_name(),
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            latest: o.latest.summary(),
            frame_age: o.stamped.then(|| o.age.summary()),
            frame_age_camera: o.age_camera.summary(),
            frames_processed: self.frames_processed,
            frames_dropped: self.frames_dropped,
            sequence_gaps: self.sequence_gaps,
            cycles_without_frame: self.cycles_without_frame,
            camera_errors: self.camera_errors,
            cpu_ms_per_s: self.cpu_ns as f64 / 1e6 / (self.wall_ns.max(1) as f64 / 1e9),
            mmap_bytes: self.mmap_bytes,
            copy_bytes: self.copy_bytes,
            ended_early: self.ended_early.clone(),
        }
    }
}

/// CPU time of the whole process so far \[ns\].
fn process_cpu_ns() -> u64 {
    // SAFETY: getrusage writes the struct it is given; zeroed is a valid rusage.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1_000;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// The first time after `now_ns` + 1 ms that lies `phase_ns` after a whole number of periods
/// from `base_ns`.
fn aligned_start_ns(base_ns: u64, now_ns: u64, period_ns: u64, phase_ns: u64) -> u64 {
    let earliest = now_ns + 1_000_000;
    let from = base_ns + phase_ns;
    if earliest <= from {
        return from;
    }
    from + (earliest - from).div_ceil(period_ns) * period_ns
}

/// One run of `run_ns` in `mode`, added to `tally`. Once the camera is open, the loop's
/// schedule starts at `start(now)`.
fn run_once(
    config: &Config,
    mode: CaptureMode,
    start: impl Fn(u64) -> u64,
    run_ns: u64,
    tally: &mut Tally,
) -> anyhow::Result<()> {
    let mut params = crate::robot::camera_params(config);
    params.capture = mode;
    let camera = V4l2Camera::open(params)
        .with_context(|| format!("opening the camera in the {} mode", mode.config_name()))?;
    let info = camera.info();
    tally.mmap_bytes = info.buffers as usize * info.geometry.frame_bytes;
    tally.copy_bytes = camera.copy_bytes();
    let mut cfg = config.clone();
    cfg.executor.report_interval_s = 0.0;
    let clock = MonotonicClock;
    let observed = std::mem::take(&mut tally.observed);
    let devices = World::external(camera, NullDrive, clock);
    let mut ex = compose::assemble(
        &cfg,
        devices,
        PerceptionStage::Blind,
        observed,
        crate::view::Live::default(),
    );
    clock.sleep_until_ns(start(clock.now_ns()));
    let cpu0 = process_cpu_ns();
    let t0 = clock.now_ns();
    let report = ex.run(RunLimits::until_ns(t0 + run_ns));
    tally.wall_ns += clock.now_ns() - t0;
    tally.cpu_ns += process_cpu_ns() - cpu0;
    let c = report.monitor.counters;
    tally.cycles += c.cycles;
    tally.deadline_misses += c.deadline_misses;
    tally.frames_processed += c.frames_processed;
    tally.frames_dropped += c.frames_dropped;
    tally.sequence_gaps += c.sequence_gaps;
    tally.cycles_without_frame += c.cycles_without_frame;
    tally.camera_errors += c.camera_errors;
    if report.reason != StopReason::TimeLimit && tally.ended_early.is_none() {
        tally.ended_early = Some(report.reason.to_string());
    }
    tally.observed = ex.into_observer().0;
    Ok(())
}

/// The problems that fail the benchmark (empty = pass).
pub fn problems(r: &ModeResult, period_ns: u64) -> Vec<String> {
    let mut p = Vec::new();
    let m = r.mode;
    if let Some(why) = &r.ended_early {
        p.push(format!("{m}: a run ended early: {why}"));
    }
    if r.camera_errors > 0 {
        p.push(format!("{m}: {} capture errors", r.camera_errors));
    }
    if r.frames_processed * 2 < r.cycles || r.frames_processed == 0 {
        p.push(format!(
            "{m}: only {} of {} cycles had a new frame",
            r.frames_processed, r.cycles
        ));
    }
    let age = r.frame_age.unwrap_or(r.frame_age_camera);
    let ms = |ns: u64| ns as f64 / 1e6;
    if age.p99_ns > 2 * period_ns {
        p.push(format!(
            "{m}: 1 % of the frames were {:.1} ms old or more when used, more than two periods ({:.1} ms)",
            ms(age.p99_ns),
            ms(2 * period_ns)
        ));
    }
    if age.max_ns > 3 * period_ns {
        p.push(format!(
            "{m}: a frame was {:.1} ms old when used, more than three periods ({:.1} ms)",
            ms(age.max_ns),
            ms(3 * period_ns)
        ));
    }
    p
}

/// The side-by-side table, with thread/drain ratios.
pub fn table(d: &ModeResult, t: &ModeResult) -> String {
    use std::fmt::Write as _;
    let us = |ns: u64| ns as f64 / 1e3;
    let ms = |ns: u64| ns as f64 / 1e6;
    let kib = |b: usize| b as f64 / 1024.0;
    let mut rows: Vec<(&str, f64, f64, usize)> = vec![
        ("cycles", d.cycles as f64, t.cycles as f64, 0),
        (
            "deadline misses",
            d.deadline_misses as f64,
            t.deadline_misses as f64,
            0,
        ),
        (
            "latest() p50 [us]",
            us(d.latest.p50_ns),
            us(t.latest.p50_ns),
            1,
        ),
        (
            "latest() p99 [us]",
            us(d.latest.p99_ns),
            us(t.latest.p99_ns),
            1,
        ),
        (
            "latest() max [us]",
            us(d.latest.max_ns),
            us(t.latest.max_ns),
            1,
        ),
    ];
    if let (Some(a), Some(b)) = (d.frame_age, t.frame_age) {
        rows.extend([
            ("frame age p50 [ms]", ms(a.p50_ns), ms(b.p50_ns), 2),
            ("frame age p99 [ms]", ms(a.p99_ns), ms(b.p99_ns), 2),
            ("frame age max [ms]", ms(a.max_ns), ms(b.max_ns), 2),
        ]);
    }
    let (a, b) = (d.frame_age_camera, t.frame_age_camera);
    rows.extend([
        ("camera-stamped age p50 [ms]", ms(a.p50_ns), ms(b.p50_ns), 2),
        ("camera-stamped age max [ms]", ms(a.max_ns), ms(b.max_ns), 2),
        (
            "frames processed",
            d.frames_processed as f64,
            t.frames_processed as f64,
            0,
        ),
        (
            "dropped (latest wins)",
            d.frames_dropped as f64,
            t.frames_dropped as f64,
            0,
        ),
        (
            "sequence gaps",
            d.sequence_gaps as f64,
            t.sequence_gaps as f64,
            0,
        ),
        (
            "cycles without new frame",
            d.cycles_without_frame as f64,
            t.cycles_without_frame as f64,
            0,
        ),
        (
            "camera errors",
            d.camera_errors as f64,
            t.camera_errors as f64,
            0,
        ),
        ("CPU [ms per s]", d.cpu_ms_per_s, t.cpu_ms_per_s, 2),
        (
            "mmap buffers [KiB]",
            kib(d.mmap_bytes),
            kib(t.mmap_bytes),
            0,
        ),
        (
            "extra copies [KiB]",
            kib(d.copy_bytes),
            kib(t.copy_bytes),
            0,
        ),
    ]);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| {:<27} | {:>10} | {:>10} | {:>12} |",
        "metric", "drain", "thread", "thread/drain"
    );
    let _ = writeln!(s, "|{:-<29}|{:->12}|{:->12}|{:->14}|", "", "", "", "");
    for (name, a, b, prec) in rows {
        let ratio = if a > 0.0 {
            format!("{:.2}", b / a)
        } else if b == 0.0 {
            "=".into()
        } else {
            "-".into()
        };
        let _ = writeln!(
            s,
            "| {name:<27} | {a:>10.prec$} | {b:>10.prec$} | {ratio:>12} |"
        );
    }
    s
}

/// Run both modes, alternating, print the table, fail on a correctness problem.
pub fn run(args: &CaptureBenchArgs) -> Outcome {
    let config = Config::load_or_default(args.config.as_deref()).or_exit(exit::USAGE)?;
    measure(args, &config).or_exit(exit::HARDWARE)
}

/// Both modes measured, reported, and judged.
fn measure(args: &CaptureBenchArgs, config: &Config) -> anyhow::Result<i32> {
    let period_ns = config.executor.period_ns();
    let modes = [CaptureMode::Drain, CaptureMode::Thread];
    let mut tallies: [Tally; 2] = Default::default();
    for t in &mut tallies {
        t.observed.stamped = args.stamped;
    }
    let run_ns = args.seconds * 1_000_000_000 / args.segments;
    let clock = MonotonicClock;
    let base_ns = clock.now_ns();
    for k in 0..args.segments {
        let phase_ns = k * period_ns / args.segments;
        for (mode, tally) in modes.iter().zip(&mut tallies) {
            eprintln!(
                "capture bench: run {}/{} {} mode, loop phase +{:.1} ms",
                k + 1,
                args.segments,
                mode.config_name(),
                phase_ns as f64 / 1e6
            );
            let start = |now| aligned_start_ns(base_ns, now, period_ns, phase_ns);
            run_once(config, *mode, start, run_ns, tally)?;
        }
    }
    let results: Vec<ModeResult> = modes
        .iter()
        .zip(&tallies)
        .map(|(m, t)| t.result(*m))
        .collect();
    let (d, t) = (&results[0], &results[1]);
    println!(
        "capture bench: {} {}x{} {}, loop {} Hz, {} s per mode in {} runs each",
        config.hardware.video_device.display(),
        config.camera.width,
        config.camera.height,
        config.camera.pixel_format.config_name(),
        config.executor.rate_hz,
        args.seconds,
        args.segments
    );
    print!("{}", table(d, t));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&results)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let problems: Vec<String> = results
        .iter()
        .flat_map(|r| problems(r, period_ns))
        .collect();
    for p in &problems {
        println!("capture bench FAIL: {p}");
    }
    if !problems.is_empty() {
        return Ok(exit::FAILED);
    }
    println!(
        "capture bench: both modes delivered fresh frames (p99 <= 2 periods, max <= 3), no errors"
    );
    Ok(exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(mode: &'static str) -> ModeResult {
        let mut age = Histogram::default();
        age.record(10_000_000);
        let mut latest = Histogram::default();
        latest.record(20_000);
        ModeResult {
            mode,
            cycles: 600,
            deadline_misses: 0,
            latest: latest.summary(),
            frame_age: Some(age.summary()),
            frame_age_camera: age.summary(),
            frames_processed: 590,
            frames_dropped: 3,
            sequence_gaps: 0,
            cycles_without_frame: 10,
            camera_errors: 0,
            cpu_ms_per_s: 4.0,
            mmap_bytes: 4 * 614_400,
            copy_bytes: 0,
            ended_early: None,
        }
    }

    #[test]
    fn a_good_run_passes_and_each_criterion_can_fail() {
        let p = 33_333_333;
        assert!(problems(&result("drain"), p).is_empty());
        let mut r = result("thread");
        r.frame_age.as_mut().unwrap().max_ns = 70_000_000;
        assert!(problems(&r, p).is_empty(), "one frame a little late");
        r.frame_age.as_mut().unwrap().p99_ns = 70_000_000;
        r.frame_age.as_mut().unwrap().max_ns = 110_000_000;
        r.camera_errors = 1;
        r.frames_processed = 200;
        r.ended_early = Some("hardware fault in capture: camera".into());
        let found = problems(&r, p);
        assert_eq!(found.len(), 5, "{found:?}");
        assert!(found[3].contains("70.0 ms old or more"), "{found:?}");
        assert!(found[4].contains("110.0 ms old"), "{found:?}");
        // Without the feeder's stamps the camera's timestamps are judged.
        let mut r = result("drain");
        r.frame_age = None;
        r.frame_age_camera.max_ns = 110_000_000;
        assert_eq!(problems(&r, p).len(), 1);
    }

    #[test]
    fn the_table_has_both_modes_and_their_ratio() {
        let d = result("drain");
        let mut t = result("thread");
        t.latest.p50_ns = 2_000;
        t.copy_bytes = 3 * 614_400;
        let s = table(&d, &t);
        let row = |name: &str| s.lines().find(|l| l.contains(name)).unwrap().to_string();
        assert!(
            row("latest() p50").ends_with("|       20.0 |        2.0 |         0.10 |"),
            "{s}"
        );
        assert!(
            row("extra copies").ends_with("|          0 |       1800 |            - |"),
            "{s}"
        );
        assert!(row("camera errors").ends_with("|            = |"), "{s}");
        assert!(row("frame age max").contains("10.00"), "{s}");
    }

    #[test]
    fn runs_start_at_their_phase_of_the_period_after_the_camera_is_open() {
        let p = 100;
        // Far enough ahead: the phase itself.
        assert_eq!(aligned_start_ns(2_000_000, 0, p, 30), 2_000_030);
        // Otherwise the first time at that phase 1 ms or more after now.
        let t = aligned_start_ns(0, 5_000_050, p, 30);
        assert_eq!(t, 6_000_130);
        assert_eq!((t - 30) % p, 0);
    }
}
