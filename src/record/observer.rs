//! The recorder as the executor's [`Observer`]: each completed cycle becomes one log record.

use super::format::{CycleLog, LogCounters, LoggedFrame};
use super::writer::Recorder;
use crate::executor::{CycleRecord, Observer};

/// Records every cycle the executor completes. Allocation-free per cycle (see [`Recorder`]).
pub struct RecordingObserver {
    recorder: Recorder,
    /// Frames whose rows are padded (stride > row length) are logged without pixels: the log
    /// stores tightly packed rows and repacking would cost a second copy in the loop.
    pub padded_frames_skipped: u64,
    /// Whether the wheels were held stopped in the last cycle recorded.
    held: bool,
}

impl RecordingObserver {
    pub fn new(recorder: Recorder) -> Self {
        RecordingObserver {
            recorder,
            padded_frames_skipped: 0,
            held: false,
        }
    }

    /// The recorder, to finish it after the run.
    pub fn into_recorder(self) -> Recorder {
        self.recorder
    }
}

impl Observer for RecordingObserver {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        if let Some(overlay) = r.retuned {
            self.recorder.record_settings(r.cycle, overlay);
        }
        if r.held != self.held {
            self.held = r.held;
            self.recorder.record_hold(r.cycle, r.held);
        }
        let frame = r.frame.map(|f| {
            let packed = f.stride() == f.format().min_stride(f.width());
            if !packed {
                self.padded_frames_skipped += 1;
            }
            let len = f.format().min_stride(f.width()) * f.height() as usize;
            LoggedFrame {
                sequence: f.sequence,
                timestamp_ns: f.timestamp_ns,
                width: f.width(),
                height: f.height(),
                format: f.format(),
                pixels: if packed { &f.data()[..len] } else { &[] },
            }
        });
        let c = r.counters;
        self.recorder.record(&CycleLog {
            cycle: r.cycle,
            now_ns: r.input.now_ns,
            frame,
            estimate: r.input.estimate,
            command: r.duty,
            counters: LogCounters {
                deadline_misses: c.deadline_misses,
                frames_dropped: c.frames_dropped,
                cycles_without_frame: c.cycles_without_frame,
                cycles_without_line: c.cycles_without_line,
                io_errors: c.io_errors,
                log_records_dropped: 0, // filled in by the recorder
            },
        });
    }
}
