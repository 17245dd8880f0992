//! Recording runs, replaying them, and exporting them as datasets.
//!
//! * [`format`]: the versioned binary log format (documented there, byte by byte).
//! * [`writer`]: the [`Recorder`], fed by the loop through a preallocated ring, written by a
//!   background thread; when it falls behind, records are dropped from the log and counted.
//! * [`reader`]: [`LogReader`], which reads a log up to its last whole record.
//! * [`replay`]: a log as a lockstep world whose commands are compared with the recorded ones.

pub mod format;
pub mod observer;
pub mod reader;
pub mod replay;
pub mod writer;

pub use format::{CycleLog, LogCounters, LoggedFrame};
pub use observer::RecordingObserver;
pub use reader::{LogError, LogReader, Truncation};
pub use writer::{Recorder, RecorderOptions, RecorderStats};

#[cfg(test)]
mod tests;
