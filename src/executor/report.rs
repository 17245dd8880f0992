//! The report at the end of a run: text for people, JSON (`--report OUT.json`) for machines.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use ducklane_hal::CaptureStats;

use super::monitor::{Counters, Monitor, StageSummaries, ms};
use super::realtime::RealtimeStatus;
use super::{FaultStage, StopReason};
use crate::lane::Adaptation;

/// How a run went.
#[derive(Clone, Debug)]
pub struct RunReport {
    pub reason: StopReason,
    /// What the process should exit with ([`StopReason::exit_code`]).
    pub exit_code: i32,
    pub rate_hz: f64,
    pub compute_budget_ms: f64,
    /// Loop-clock time from the start of the run to its end \[ns\].
    pub elapsed_ns: u64,
    /// The final `Drive::stop` succeeded (else the emergency stop was used).
    pub stopped_cleanly: bool,
    pub capture: CaptureStats,
    pub monitor: Monitor,
    pub realtime: RealtimeStatus,
    /// What perception learned of the camera and the road ([`crate::lane::Adaptation`]).
    pub adaptation: Option<Adaptation>,
}

/// The JSON shape of [`RunReport`]: stable field names, nanoseconds as integers.
#[derive(serde::Serialize)]
struct JsonReport<'a> {
    stop_reason: String,
    fault: Option<JsonFault>,
    exit_code: i32,
    rate_hz: f64,
    compute_budget_ms: f64,
    elapsed_ns: u64,
    stopped_cleanly: bool,
    counters: &'a Counters,
    frames_delivered: u64,
    stages: StageSummaries,
    realtime: &'a RealtimeStatus,
    adaptation: Option<Adaptation>,
}

#[derive(serde::Serialize)]
struct JsonFault {
    stage: FaultStage,
    device: &'static str,
    what: &'static str,
    kind: String,
    errno: Option<i32>,
}

impl RunReport {
    /// The full report as text: why it ended, the counters, and p50/p90/p99/max per stage.
    pub fn to_text(&self) -> String {
        let c = &self.monitor.counters;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "run ended: {} (exit {}) after {:.3} s, {} cycles at {} Hz",
            self.reason,
            self.exit_code,
            self.elapsed_ns as f64 / 1e9,
            c.cycles,
            self.rate_hz
        );
        if !self.stopped_cleanly {
            let _ = writeln!(s, "the final stop failed; the emergency stop was used");
        }
        let _ = writeln!(
            s,
            "deadline misses {} (periods skipped {}), over the {} ms budget {}",
            c.deadline_misses, c.skipped_periods, self.compute_budget_ms, c.budget_overruns
        );
        let _ = writeln!(
            s,
            "frames processed {}, dropped (latest wins) {}, sequence gaps {}; cycles without a \
             new frame {}, without a line {}",
            c.frames_processed,
            c.frames_dropped,
            c.sequence_gaps,
            c.cycles_without_frame,
            c.cycles_without_line
        );
        let _ = writeln!(
            s,
            "drive I/O errors {}, retries {}; camera errors {}, camera reopened {} times, \
             frames with a bad timestamp {}",
            c.io_errors, c.retries, c.camera_errors, c.camera_recoveries, c.bad_frame_times
        );
        let r = &self.realtime;
        let _ = writeln!(
            s,
            "real time: SCHED_FIFO {}, memory locked {}, pinned to {}",
            r.fifo_priority.map_or("no".into(), |p| p.to_string()),
            if r.memory_locked { "yes" } else { "no" },
            r.cpu_core.map_or("no core".into(), |c| format!("core {c}")),
        );
        if let Some(a) = &self.adaptation {
            let _ = writeln!(s, "learned from the lane: {a}");
        }
        let _ = writeln!(
            s,
            "{:<10} {:>8} {:>10} {:>10} {:>10} {:>10}  [ms]",
            "stage", "count", "p50", "p90", "p99", "max"
        );
        for (name, h) in self.monitor.summaries().rows() {
            let _ = writeln!(
                s,
                "{:<10} {:>8} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                name,
                h.count,
                ms(h.p50_ns),
                ms(h.p90_ns),
                ms(h.p99_ns),
                ms(h.max_ns)
            );
        }
        s
    }

    /// The report as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        let fault = match self.reason {
            StopReason::Fault { stage, error } => Some(JsonFault {
                stage,
                device: error.device,
                what: error.what,
                kind: format!("{:?}", error.kind),
                errno: error.errno,
            }),
            _ => None,
        };
        let j = JsonReport {
            stop_reason: self.reason.to_string(),
            fault,
            exit_code: self.exit_code,
            rate_hz: self.rate_hz,
            compute_budget_ms: self.compute_budget_ms,
            elapsed_ns: self.elapsed_ns,
            stopped_cleanly: self.stopped_cleanly,
            counters: &self.monitor.counters,
            frames_delivered: self.capture.delivered,
            stages: self.monitor.summaries(),
            realtime: &self.realtime,
            adaptation: self.adaptation,
        };
        serde_json::to_string_pretty(&j).expect("the report serialises")
    }
}

/// Write `report` as JSON to `path` (the `--report OUT.json` flag of `run` and `sim`).
pub fn write_json_report(report: &RunReport, path: &Path) -> anyhow::Result<()> {
    std::fs::write(path, report.to_json() + "\n")
        .with_context(|| format!("cannot write the run report to {}", path.display()))
}
