//! Zero allocation in the loop, proved with a counting `#[global_allocator]`: 10 000 cycles of
//! the real executor against the mock HAL (scripted camera, recording drive, virtual clock) and
//! allocation-free mock stages, after a warm-up, with the watchdog and reporter threads running.
//!
//! Two measurements, one test (the allocator is process-global):
//! 1. on the loop thread only, from cycle `WARMUP` to `WARMUP + CYCLES`, while the watchdog and
//!    the reporter threads run beside it (the reporter formats log lines, so it allocates on its
//!    own thread, which is allowed);
//! 2. on every thread but the test harness's, around a whole `run()` (start, loop, final stop,
//!    report) with the watchdog and the reporter off, the configuration of a simulation.

use std::time::Duration;

use ducklane::config::Config;
use ducklane::executor::{
    ControlInput, CycleRecord, Decide, Executor, Observer, Perceive, RunLimits, StopReason,
    WatchdogMode,
};
use ducklane::hal::mock::{OwnedImage, RecordingDrive, ScriptedCamera};
use ducklane::hal::{Frame, ManualClock, PixelFormat, WheelDuty};
use ducklane::lane::{LaneEstimate, LinesFound};

use crate::common::counting_alloc::{Counts, count_everywhere, counted_here, set_counting_here};

const WARMUP: u64 = 200;
const CYCLES: u64 = 10_000;
const P: u64 = 33_333_333;

/// Perception that reads every pixel of the frame, as a real stage would, into a fixed estimate.
struct MeanBrightness;

impl Perceive for MeanBrightness {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        let mut sum = 0u32;
        for y in 0..frame.height() {
            sum += frame.row(y).iter().map(|&b| u32::from(b)).sum::<u32>();
        }
        let px = frame.width() * frame.height();
        LaneEstimate {
            offset_m: (sum as f32 / px as f32 - 128.0) / 1000.0,
            confidence: 1.0,
            found: LinesFound {
                yellow: sum > 0,
                white: false,
            },
            frame_seq: frame.sequence,
            frame_timestamp_ns: frame.timestamp_ns,
            frame_age_ns: now_ns - frame.timestamp_ns,
            ..LaneEstimate::default()
        }
    }
}

/// A proportional controller that coasts on its last command without a new frame.
#[derive(Default)]
struct Proportional {
    last: WheelDuty,
}

impl Decide for Proportional {
    fn decide(&mut self, input: &ControlInput) -> WheelDuty {
        if let Some(e) = input.estimate {
            let omega = -4.0 * e.offset_m;
            self.last = WheelDuty::new(0.3 - omega, 0.3 + omega);
        }
        self.last
    }
}

/// Turns the per-thread counting on at cycle `WARMUP` and off after `WARMUP + CYCLES` cycles.
#[derive(Default)]
struct Window {
    cycles_seen: u64,
}

impl Observer for Window {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.cycles_seen += 1;
        if r.cycle == WARMUP {
            set_counting_here(true);
        }
        if r.cycle == WARMUP + CYCLES {
            set_counting_here(false);
        }
    }
}

fn world(cycles: u64) -> (ScriptedCamera, RecordingDrive, ManualClock) {
    let clock = ManualClock::new(0);
    let images = (0..4)
        .map(|i| OwnedImage::filled(64, 48, PixelFormat::Rgb24, 40 * i as u8))
        .collect();
    // A frame in most periods; every 7th period two frames (one dropped), every 11th none.
    let mut camera = ScriptedCamera::new(images, clock.clone());
    let mut index = 0;
    for k in 0..cycles {
        if k % 11 == 5 {
            continue;
        }
        let t = k * P + P / 3;
        camera = camera.at(
            t,
            ducklane::hal::mock::CameraEvent::Frame { index: index % 4 },
        );
        index += 1;
        if k % 7 == 3 {
            camera = camera.at(
                t + 1,
                ducklane::hal::mock::CameraEvent::Frame { index: index % 4 },
            );
            index += 1;
        }
    }
    (camera, RecordingDrive::new(cycles as usize + 16), clock)
}

#[test]
fn ten_thousand_cycles_allocate_nothing_after_warm_up() {
    let _one_at_a_time = crate::one_at_a_time();
    let mut config = Config::default();
    config.executor.report_interval_s = 0.001; // the reporter wakes every ms beside the loop

    // 1. Loop thread only, helper threads running.
    let total = WARMUP + CYCLES + 1;
    let (camera, drive, clock) = world(total);
    let mut ex = Executor::new(
        &config,
        camera,
        drive,
        clock,
        MeanBrightness,
        Proportional::default(),
    )
    .with_watchdog(WatchdogMode::Wall {
        limit: Duration::from_secs(30),
    })
    .with_observer(Window::default());
    let report = ex.run(RunLimits::cycles(total));
    assert_eq!(report.reason, StopReason::CycleLimit);
    assert_eq!(ex.observer().cycles_seen, total);
    let c = report.monitor.counters;
    assert!(
        c.frames_dropped > 1000 && c.cycles_without_frame > 800,
        "{c:?}"
    );
    assert_eq!(
        counted_here(),
        Counts::default(),
        "allocations and frees on the loop thread in {CYCLES} cycles after {WARMUP} of warm-up"
    );

    // 2. Every thread, a whole run after a warm-up run, helpers off.
    config.executor.report_interval_s = 0.0;
    let (camera, drive, clock) = world(WARMUP + CYCLES);
    let mut ex = Executor::new(
        &config,
        camera,
        drive,
        clock,
        MeanBrightness,
        Proportional::default(),
    )
    .with_watchdog(WatchdogMode::Off);
    let warm = ex.run(RunLimits::cycles(WARMUP));
    assert_eq!(warm.reason, StopReason::CycleLimit);
    drop(warm);
    let (report, counts) = count_everywhere(|| ex.run(RunLimits::cycles(CYCLES)));
    assert_eq!(report.monitor.counters.cycles, WARMUP + CYCLES);
    assert_eq!(
        counts,
        Counts::default(),
        "allocations and frees in a whole run() of {CYCLES} cycles"
    );
}
