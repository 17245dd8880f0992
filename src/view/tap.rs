//! What the loop hands the live view: latest-value slots it writes with `try_lock`, never waiting
//! and never allocating (every buffer is sized in [`Tap::prepare`], at start-up).
//!
//! * [`Shot`]: a camera frame with what perception made of it (masks, segments, fits), copied at
//!   most `[view] frame_hz` times a second. Budget: one copy of the frame (≈0.9 MB at 640×480
//!   RGB) and of both masks, when it is due.
//! * The status: every cycle's estimate, command and stage times ([`StatusCore`]), and a ring
//!   of the last [`HISTORY`] cycles for the page's plot. Budget: a ~150-byte copy per cycle.
//!
//! When the view's thread holds a lock, the loop skips that copy (a frame shown later, a gap
//! in the plot); the view copies out under the lock and encodes after releasing it.

use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use heapless::HistoryBuf;

use crate::compose::FrameShape;
use crate::executor::{Counters, CycleRecord, Observer, Perceive, SnapshotSlot, StageTimes};
use crate::hal::{Frame, Projection, WheelDuty};
use crate::lane::{Adaptation, LaneEstimate};
use crate::vision::hough::Segments;
use crate::vision::lines::LineFit;
use crate::vision::pitch::PitchCorrection;
use crate::vision::roi::RoiGeometry;
use crate::vision::{LineKind, Pipeline};

/// Cycles of history kept for the plot: 30 s at 60 Hz.
pub const HISTORY: usize = 1800;

/// A frame and what perception made of it.
#[derive(Clone, Debug, Default)]
pub struct Shot {
    /// Shots taken so far (0 = none yet).
    pub number: u64,
    pub shape: Option<FrameShape>,
    /// The pipeline's region of interest (None with the oracle or blind perception).
    pub roi: Option<RoiGeometry>,
    /// Frame pixels, rows tightly packed, in `shape.format`.
    pub pixels: Vec<u8>,
    /// Masks by [`LineKind::index`], ROI size.
    pub masks: [Vec<u8>; 2],
    pub segments: [Segments; 2],
    pub fits: [LineFit; 2],
    pub regions: [Range<usize>; 2],
    pub estimate: LaneEstimate,
    /// The pitch correction the lane fit projected through (the overlays are drawn through it
    /// too) and what perception had learned by then (None with the oracle or blind perception).
    pub pitch: Option<PitchCorrection>,
    pub adaptation: Option<Adaptation>,
}

impl Shot {
    /// Copy `frame` (and the pipeline's results, if any) in. No allocation: every buffer was
    /// sized for this shape; a frame of another shape is skipped.
    fn take(&mut self, frame: &Frame<'_>, pipeline: Option<&Pipeline>, estimate: &LaneEstimate) {
        let Some(shape) = self.shape else { return };
        if (frame.width(), frame.height(), frame.format())
            != (shape.width, shape.height, shape.format)
        {
            return;
        }
        let row = shape.format.min_stride(shape.width);
        let data = frame.data();
        for (y, out) in self.pixels.chunks_exact_mut(row).enumerate() {
            let start = y * frame.stride();
            out.copy_from_slice(&data[start..start + row]);
        }
        if let Some(p) = pipeline {
            for kind in LineKind::BOTH {
                let i = kind.index();
                let mask = p.mask(kind);
                if self.masks[i].len() == mask.len() {
                    self.masks[i].copy_from_slice(mask);
                }
                self.segments[i].clear();
                let _ = self.segments[i].extend_from_slice(p.segments(kind));
                self.fits[i] = *p.fit(kind);
                self.regions[i] = p.region(kind);
            }
        }
        self.pitch = pipeline.map(|p| *p.pitch());
        self.adaptation = pipeline.and_then(Perceive::adaptation);
        self.estimate = *estimate;
        self.number += 1;
    }
}

/// One cycle as the plot sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Sample {
    /// Cycle index.
    pub cycle: u64,
    /// Loop time \[s\] since the first cycle the view saw.
    pub t_s: f32,
    pub offset_m: f32,
    pub heading_rad: f32,
    pub curvature_per_m: f32,
    pub left: f32,
    pub right: f32,
    /// Bit 0 yellow found, bit 1 white, bit 2 a new frame this cycle.
    pub flags: u8,
}

/// The loop's state after the latest cycle, as the view copies it out.
#[derive(Clone, Copy, Debug, Default)]
pub struct StatusCore {
    pub cycle: u64,
    pub now_ns: u64,
    /// The latest estimate of a new frame.
    pub estimate: LaneEstimate,
    pub duty: WheelDuty,
    pub held: bool,
    pub times: StageTimes,
    pub counters: Counters,
    /// Cycles seen (the number of the newest sample).
    pub samples: u64,
}

/// The status slot: the latest state and the plot's ring.
#[derive(Default)]
struct Status {
    core: StatusCore,
    history: HistoryBuf<Sample, HISTORY>,
    /// Loop time of the first cycle seen \[ns\].
    start_ns: Option<u64>,
}

/// The slots between the loop and the view. See the module docs.
pub struct Tap {
    frame_period_ns: u64,
    /// Loop time of the last shot \[ns\] (u64::MAX = none yet).
    last_shot_ns: AtomicU64,
    shot: Mutex<Shot>,
    status: Mutex<Box<Status>>,
    /// The executor's monitor snapshot (per-stage histograms), once the loop is assembled.
    monitor: Mutex<Option<SnapshotSlot>>,
    /// Shots taken (what `shot.number` will be once the view copies it).
    shots: AtomicU64,
    /// The simulated robot's pose (x, y \[m\], yaw \[rad\]).
    pose: Mutex<Option<[f64; 3]>>,
    /// The camera that projects the overlays, and the pipeline's ROI width (for checking
    /// tuned regions), of the loop last assembled.
    geometry: Mutex<Option<(Projection, Option<usize>)>>,
}

impl Tap {
    /// A tap handing over at most one frame per `frame_period_ns`.
    pub fn new(frame_period_ns: u64) -> Arc<Tap> {
        Arc::new(Tap {
            frame_period_ns,
            last_shot_ns: AtomicU64::new(u64::MAX),
            shot: Mutex::new(Shot::default()),
            status: Mutex::new(Box::default()),
            monitor: Mutex::new(None),
            shots: AtomicU64::new(0),
            pose: Mutex::new(None),
            geometry: Mutex::new(None),
        })
    }

    /// Size the shot for frames of `shape` and `pipeline`'s ROI, read the health from
    /// `monitor`, draw through `camera`. At start-up (allocates); a new run (the simulator's
    /// next) calls it again.
    pub fn prepare(
        &self,
        shape: FrameShape,
        pipeline: Option<&Pipeline>,
        monitor: SnapshotSlot,
        camera: Projection,
    ) {
        *self.geometry.lock().unwrap_or_else(|p| p.into_inner()) =
            Some((camera, pipeline.map(|p| p.roi().width as usize)));
        let mut s = self.shot.lock().unwrap_or_else(|p| p.into_inner());
        let frame_len = shape.format.min_stride(shape.width) * shape.height as usize;
        s.shape = Some(shape);
        s.pixels.resize(frame_len, 0);
        s.roi = pipeline.map(|p| *p.roi());
        let roi_len = pipeline.map_or(0, |p| p.mask(LineKind::Yellow).len());
        for i in 0..2 {
            s.masks[i].clear();
            s.masks[i].resize(roi_len, 0);
        }
        drop(s);
        **self.status.lock().unwrap_or_else(|p| p.into_inner()) = Status::default();
        self.last_shot_ns.store(u64::MAX, Ordering::Relaxed);
        *self.monitor.lock().unwrap_or_else(|p| p.into_inner()) = Some(monitor);
    }

    /// The loop's side, after perception: take a shot when one is due and the slot is free.
    pub fn offer_frame(
        &self,
        frame: &Frame<'_>,
        now_ns: u64,
        pipeline: Option<&Pipeline>,
        estimate: &LaneEstimate,
    ) {
        let last = self.last_shot_ns.load(Ordering::Relaxed);
        if last != u64::MAX && now_ns.saturating_sub(last) < self.frame_period_ns {
            return;
        }
        if let Ok(mut shot) = self.shot.try_lock() {
            shot.take(frame, pipeline, estimate);
            self.shots.store(shot.number, Ordering::Relaxed);
            self.last_shot_ns.store(now_ns, Ordering::Relaxed);
        }
    }

    /// The loop's side, after actuation.
    pub fn offer_cycle(&self, r: &CycleRecord<'_>) {
        let Ok(mut s) = self.status.try_lock() else {
            return;
        };
        let now = r.input.now_ns;
        let start = *s.start_ns.get_or_insert(now);
        let c = &mut s.core;
        c.cycle = r.cycle;
        c.now_ns = now;
        if let Some(e) = r.input.estimate {
            c.estimate = e;
        }
        c.duty = r.duty;
        c.held = r.held;
        c.times = r.times;
        c.counters = *r.counters;
        c.samples += 1;
        let e = c.estimate;
        let sample = Sample {
            cycle: r.cycle,
            t_s: (now.saturating_sub(start) as f64 * 1e-9) as f32,
            offset_m: e.offset_m,
            heading_rad: e.heading_rad,
            curvature_per_m: e.curvature_per_m.unwrap_or(0.0),
            left: r.duty.left,
            right: r.duty.right,
            flags: e.found.yellow as u8
                | (e.found.white as u8) << 1
                | (r.input.estimate.is_some() as u8) << 2,
        };
        s.history.write(sample);
    }

    /// The loop's side (the simulator's observer): where the robot is.
    pub fn offer_pose(&self, x_m: f64, y_m: f64, yaw_rad: f64) {
        if let Ok(mut p) = self.pose.try_lock() {
            *p = Some([x_m, y_m, yaw_rad]);
        }
    }

    /// The view's side: the simulated robot's pose, if there is one.
    pub fn pose(&self) -> Option<[f64; 3]> {
        *self.pose.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The number of the latest shot (0 = none yet).
    pub fn shot_number(&self) -> u64 {
        self.shots.load(Ordering::Relaxed)
    }

    /// The view's side: the latest shot into `out`, unless `out` already holds it (reuses
    /// `out`'s buffers).
    pub fn copy_shot(&self, out: &mut Shot) {
        let s = self.shot.lock().unwrap_or_else(|p| p.into_inner());
        if s.number != out.number || s.shape != out.shape {
            out.clone_from(&s);
        }
    }

    /// The view's side: the status, and the samples newer than `since` appended to `out`.
    pub fn copy_status(&self, since: u64, out: &mut Vec<Sample>) -> StatusCore {
        let s = self.status.lock().unwrap_or_else(|p| p.into_inner());
        let newer = s
            .core
            .samples
            .saturating_sub(since)
            .min(s.history.len() as u64) as usize;
        let skip = s.history.len() - newer;
        out.extend(s.history.oldest_ordered().skip(skip).copied());
        s.core
    }

    /// The view's side: the camera of the overlays and the ROI width, once a loop is assembled.
    pub fn geometry(&self) -> Option<(Projection, Option<usize>)> {
        self.geometry
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The view's side: the executor's per-stage histograms and counters so far.
    pub fn monitor(&self) -> Option<crate::executor::Monitor> {
        let slot = self
            .monitor
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()?;
        let m = *slot.lock().unwrap_or_else(|p| p.into_inner());
        Some(m)
    }
}

/// The tap as an observer: the status after every cycle.
pub struct TapObserver(pub Arc<Tap>);

impl Observer for TapObserver {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.0.offer_cycle(r);
    }
}
