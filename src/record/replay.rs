//! Replay: the recorded frames fed back through the real executor, pipeline and controller in
//! the recorded cycle times, with every command compared to the recorded one.
//!
//! With the same configuration and an undecimated log the replay is bit-exact: perception and
//! control are deterministic functions of the frames and the cycle times, and the log holds
//! both exactly. A cycle whose frame pixels were decimated away is replayed as a cycle without a
//! new frame (the controller coasts) and counted, so such a log is compared honestly but is not
//! expected to match.

use std::path::Path;

use super::reader::{LogError, LogReader, Truncation};
use crate::hal::{Frame, PixelFormat, WheelDuty};
use crate::lockstep::{CommandSink, Item, ItemSource};

/// The cycles of a log as lockstep items.
pub struct LogSource {
    reader: LogReader,
    pixels: Vec<u8>,
    frame: Option<(u64, u64, u32, u32, PixelFormat)>,
    /// Cycles read so far.
    pub cycles: u64,
    /// Cycles whose frame was logged without pixels (decimated), replayed without a frame.
    pub frames_without_pixels: u64,
}

impl LogSource {
    pub fn open(path: &Path) -> Result<LogSource, LogError> {
        Ok(LogSource {
            reader: LogReader::open(path)?,
            pixels: Vec::new(),
            frame: None,
            cycles: 0,
            frames_without_pixels: 0,
        })
    }

    /// The configuration overrides the recorded run used.
    pub fn config_text(&self) -> &str {
        self.reader.config_text()
    }

    /// Where the log was cut short, if it was.
    pub fn truncated(&self) -> Option<Truncation> {
        self.reader.truncated()
    }
}

impl ItemSource for LogSource {
    fn advance(&mut self) -> Result<Option<Item>, String> {
        let Some(c) = self.reader.next_cycle().map_err(|e| e.to_string())? else {
            return Ok(None);
        };
        self.cycles += 1;
        self.frame = None;
        let mut sequence = c.cycle;
        if let Some(f) = c.frame {
            sequence = f.sequence;
            if f.pixels.is_empty() {
                self.frames_without_pixels += 1;
            } else {
                // Grows only until the largest frame has been seen (once, for a fixed size).
                self.pixels.clear();
                self.pixels.extend_from_slice(f.pixels);
                self.frame = Some((f.sequence, f.timestamp_ns, f.width, f.height, f.format));
            }
        }
        Ok(Some(Item {
            now_ns: c.now_ns,
            has_frame: self.frame.is_some(),
            sequence,
            recorded_command: Some(c.command),
        }))
    }

    fn frame(&self) -> Option<Frame<'_>> {
        let (seq, t, w, h, format) = self.frame?;
        Frame::new(&self.pixels, w, h, format.min_stride(w), format, seq, t).ok()
    }
}

/// How the replayed commands compare with the recorded ones.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    pub cycles: u64,
    /// Cycles whose command matched the recorded one bit for bit.
    pub identical: u64,
    pub differing: u64,
    /// The first differing cycles (at most 10): (cycle index, recorded, replayed).
    pub first_differences: Vec<(u64, [f32; 2], [f32; 2])>,
    /// Largest |replayed − recorded| over both wheels.
    pub max_abs_difference: f32,
}

/// Compares each command with the recorded one.
#[derive(Default)]
pub struct CompareSink {
    pub comparison: Comparison,
}

impl CommandSink for CompareSink {
    fn command(&mut self, item: &Item, duty: WheelDuty) -> Result<(), String> {
        let Some(rec) = item.recorded_command else {
            return Ok(());
        };
        let c = &mut self.comparison;
        let index = c.cycles;
        c.cycles += 1;
        let same = rec.left.to_bits() == duty.left.to_bits()
            && rec.right.to_bits() == duty.right.to_bits();
        if same {
            c.identical += 1;
        } else {
            c.differing += 1;
            let d = (rec.left - duty.left)
                .abs()
                .max((rec.right - duty.right).abs());
            c.max_abs_difference = c.max_abs_difference.max(d);
            if c.first_differences.len() < 10 {
                c.first_differences
                    .push((index, [rec.left, rec.right], [duty.left, duty.right]));
            }
        }
        Ok(())
    }

    /// A damaged log ends the replay; there is no other side to tell.
    fn abort(&mut self) {}
}
