//! What the loop measures about itself: fixed-size histograms per stage and counters, all in
//! one `Copy` value so it can be published to the reporter thread by plain copy.

use super::histogram::{Histogram, Quantiles};

/// Time spent in each part of one cycle, and how late it started \[ns\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// `Camera::latest`.
    pub capture_ns: u64,
    /// Perception (0 when there was no new frame).
    pub vision_ns: u64,
    /// The controller.
    pub control_ns: u64,
    /// `Drive::set`.
    pub actuation_ns: u64,
    /// Capture start to actuation end: what the compute budget is compared with.
    pub compute_ns: u64,
    /// Wake-up time minus scheduled release time: the period jitter.
    pub jitter_ns: u64,
}

/// Event counts since the start of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Cycles completed.
    pub cycles: u64,
    /// Cycles that ended after the start of the next period.
    pub deadline_misses: u64,
    /// Periods skipped after misses (the schedule never bursts to catch up).
    pub skipped_periods: u64,
    /// Cycles whose compute time exceeded `executor.compute_budget_ms`.
    pub budget_overruns: u64,
    /// New frames processed (each exactly once).
    pub frames_processed: u64,
    /// Frames replaced by a newer one before the loop asked (latest wins), from the camera.
    pub frames_dropped: u64,
    /// Frames missing from the driver's sequence numbers, from the camera.
    pub sequence_gaps: u64,
    /// Cycles in which the camera had no new frame (the controller coasted).
    pub cycles_without_frame: u64,
    /// Processed frames in which perception found no lane marking.
    pub cycles_without_line: u64,
    /// I/O errors counted by the drive (a fault that ends the run is the report's stop reason).
    pub io_errors: u64,
    /// Capture errors counted by the camera: failed dequeue/queue ioctls, buffers the driver
    /// flagged as bad, capture timeouts (each fault that reached the loop is also a reopen or
    /// the stop reason).
    pub camera_errors: u64,
    /// Retries the drive made internally.
    pub retries: u64,
    /// Times the camera failed and was reopened (the wheels were stopped each time).
    pub camera_recoveries: u64,
    /// Frames not used because their timestamp was in the future, more than a second old or
    /// before the last frame's (see `executor::MAX_FRAME_AGE_NS`).
    pub bad_frame_times: u64,
    /// Live-tuning changes applied ([`crate::tuning`]).
    pub retunes: u64,
}

/// Histograms of one run.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageHistograms {
    pub capture: Histogram,
    pub vision: Histogram,
    pub control: Histogram,
    pub actuation: Histogram,
    pub compute: Histogram,
    /// Capture time to control time of the frame the controller used.
    pub frame_age: Histogram,
    /// Capture time to the moment the loop took a new frame: how stale the newest frame was.
    /// Latest frame wins keeps it within about one camera frame interval, whatever vision
    /// costs (the HIL `latest-frame` scenario bounds it).
    pub pickup_age: Histogram,
    pub jitter: Histogram,
}

/// Everything the loop knows about how it is doing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Monitor {
    pub stages: StageHistograms,
    pub counters: Counters,
}

impl Monitor {
    /// Record one cycle's times; `pickup_age_ns` is the new frame's age when the loop took it,
    /// `None` when no new frame came. Budget: well under a microsecond, no allocation.
    pub fn record(
        &mut self,
        t: &StageTimes,
        frame_age_ns: Option<u64>,
        pickup_age_ns: Option<u64>,
    ) {
        let s = &mut self.stages;
        s.capture.record(t.capture_ns);
        if let Some(age) = pickup_age_ns {
            s.vision.record(t.vision_ns);
            s.pickup_age.record(age);
        }
        s.control.record(t.control_ns);
        s.actuation.record(t.actuation_ns);
        s.compute.record(t.compute_ns);
        s.jitter.record(t.jitter_ns);
        if let Some(age) = frame_age_ns {
            s.frame_age.record(age);
        }
    }

    /// Quantile summaries of every histogram.
    pub fn summaries(&self) -> StageSummaries {
        let s = &self.stages;
        StageSummaries {
            capture: s.capture.summary(),
            vision: s.vision.summary(),
            control: s.control.summary(),
            actuation: s.actuation.summary(),
            compute: s.compute.summary(),
            frame_age: s.frame_age.summary(),
            pickup_age: s.pickup_age.summary(),
            jitter: s.jitter.summary(),
        }
    }

    /// The reporter's one-line summary.
    pub fn one_line(&self) -> String {
        let c = &self.counters;
        let s = &self.stages;
        format!(
            "cycles={} misses={} over_budget={} frames={} dropped={} no_frame={} no_line={} \
             io_errors={} camera_errors={} compute p99={:.2}ms max={:.2}ms jitter p99={:.3}ms max={:.3}ms \
             frame_age p50={:.1}ms",
            c.cycles,
            c.deadline_misses,
            c.budget_overruns,
            c.frames_processed,
            c.frames_dropped,
            c.cycles_without_frame,
            c.cycles_without_line,
            c.io_errors,
            c.camera_errors,
            ms(s.compute.quantile_ns(0.99)),
            ms(s.compute.max_ns()),
            ms(s.jitter.quantile_ns(0.99)),
            ms(s.jitter.max_ns()),
            ms(s.frame_age.quantile_ns(0.5)),
        )
    }
}

/// Quantiles of every histogram, as written to the JSON report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct StageSummaries {
    pub capture: Quantiles,
    pub vision: Quantiles,
    pub control: Quantiles,
    pub actuation: Quantiles,
    pub compute: Quantiles,
    pub frame_age: Quantiles,
    pub pickup_age: Quantiles,
    pub jitter: Quantiles,
}

impl StageSummaries {
    /// (name, summary) in report order.
    pub fn rows(&self) -> [(&'static str, &Quantiles); 8] {
        [
            ("capture", &self.capture),
            ("vision", &self.vision),
            ("control", &self.control),
            ("actuation", &self.actuation),
            ("compute", &self.compute),
            ("frame_age", &self.frame_age),
            ("pickup_age", &self.pickup_age),
            ("jitter", &self.jitter),
        ]
    }
}

pub(crate) fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vision_and_pickup_age_are_only_recorded_for_new_frames_and_age_only_once_known() {
        let mut m = Monitor::default();
        let t = StageTimes {
            capture_ns: 10,
            vision_ns: 500,
            control_ns: 20,
            actuation_ns: 30,
            compute_ns: 560,
            jitter_ns: 1,
        };
        m.record(&t, None, None);
        m.record(&t, Some(7_000), Some(3_000));
        m.record(&t, Some(9_000), None);
        let s = m.summaries();
        assert_eq!(s.capture.count, 3);
        assert_eq!(s.vision.count, 1);
        assert_eq!((s.pickup_age.count, s.pickup_age.max_ns), (1, 3_000));
        assert_eq!(s.frame_age.count, 2);
        assert_eq!(s.frame_age.max_ns, 9_000);
        assert!(m.one_line().starts_with("cycles=0 misses=0"));
    }
}
