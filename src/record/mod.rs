//! Recording runs, reading them back, and exporting them as datasets (replaying them is a world
//! of its own: [`crate::lockstep::replay`]).
//!
//! * [`format`](mod@format): the versioned binary log format (documented there, byte by byte).
//! * [`writer`]: the [`Recorder`], fed by the loop through a preallocated ring, written by a
//!   background thread; when it falls behind, records are dropped from the log and counted.
//! * [`reader`]: [`LogReader`], which reads a log up to its last whole record.
//! * [`export`]: a log as a dataset for learning: PNG frames and a CSV of labels.

pub mod export;
pub mod format;
pub mod observer;
pub mod reader;
pub mod writer;

pub use format::{CycleLog, LogCounters, LoggedFrame};
pub use observer::RecordingObserver;
pub use reader::{LogError, LogReader, Record, Truncation};
pub use writer::{LogSink, Recorder, RecorderOptions, RecorderStats};

/// A recorder for a run with `config` (written whole into the log's header, command-line
/// overrides included, so a replay runs with exactly these settings), sized for the camera's
/// frames.
pub fn open_recorder(
    path: &std::path::Path,
    config: &crate::config::Config,
    keep_every_nth_frame: u32,
) -> anyhow::Result<RecordingObserver> {
    use anyhow::Context;
    let c = &config.camera;
    let recorder = Recorder::create(
        path,
        &config.to_toml(),
        RecorderOptions {
            // Eight records in flight (a quarter second at 30 Hz) before records are dropped
            // from the log: 15 MB of slots for 1280x720 RG10 frames, affordable on a 2 GB Nano.
            slots: 8,
            max_frame_bytes: c.pixel_format.min_stride(c.width) * c.height as usize,
            keep_every_nth_frame,
        },
    )
    .with_context(|| format!("creating the log {}", path.display()))?;
    Ok(RecordingObserver::new(recorder))
}

#[cfg(test)]
mod tests;
