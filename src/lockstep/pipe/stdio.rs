//! The pipe world: frames from an external simulator on stdin, commands on stdout, through the
//! [`Lockstep`](crate::lockstep::Lockstep) world and the real executor.

use std::io::{Read, Write};

use super::protocol::{FrameReader, write_command};
use crate::hal::{Frame, WheelDuty};
use crate::lockstep::{CommandSink, Item, ItemSource};

/// Frames read with the protocol's [`FrameReader`].
pub struct PipeSource<R> {
    reader: FrameReader<R>,
    current: Option<super::protocol::FrameHeader>,
    /// The first frame was read ahead (to size the pipeline) and is the next item.
    primed: bool,
}

impl<R: Read> PipeSource<R> {
    pub fn new(input: R) -> Self {
        PipeSource {
            reader: FrameReader::new(input),
            current: None,
            primed: false,
        }
    }

    /// Read the first frame ahead, so the pipeline can be sized from it before the loop starts;
    /// it is still the first item the loop gets. `Ok(None)`: the stream is empty.
    pub fn prime(&mut self) -> Result<Option<super::protocol::FrameHeader>, String> {
        self.current = self
            .reader
            .next_frame()
            .map_err(|e| format!("stdin: {e}"))?;
        self.primed = self.current.is_some();
        Ok(self.current)
    }
}

impl<R: Read + Send> ItemSource for PipeSource<R> {
    fn advance(&mut self) -> Result<Option<Item>, String> {
        if !std::mem::take(&mut self.primed) {
            self.current = self
                .reader
                .next_frame()
                .map_err(|e| format!("stdin: {e}"))?;
        }
        Ok(self.current.map(|h| Item {
            now_ns: h.t_ns,
            has_frame: true,
            sequence: h.sequence as u64,
            recorded_command: None,
        }))
    }

    fn frame(&self) -> Option<Frame<'_>> {
        let h = self.current?;
        Frame::new(
            self.reader.payload(),
            h.width as u32,
            h.height as u32,
            h.format.min_stride(h.width as u32),
            h.format,
            h.sequence as u64,
            h.t_ns,
        )
        .ok()
    }
}

/// Commands written with the protocol's encoding, flushed one by one.
pub struct PipeSink<W> {
    out: W,
    last: Item,
    aborted: bool,
    /// Commands written (for the report).
    pub commands: u64,
}

impl<W: Write> PipeSink<W> {
    pub fn new(out: W) -> Self {
        PipeSink {
            out,
            last: Item {
                now_ns: 0,
                has_frame: false,
                sequence: 0,
                recorded_command: None,
            },
            aborted: false,
            commands: 0,
        }
    }
}

impl PipeSink<Vec<u8>> {
    /// What was written (when writing to memory, in tests).
    pub fn output(&self) -> &[u8] {
        &self.out
    }
}

impl<W: Write + Send> CommandSink for PipeSink<W> {
    fn command(&mut self, item: &Item, duty: WheelDuty) -> Result<(), String> {
        self.last = *item;
        self.commands += 1;
        write_command(&mut self.out, item.sequence as u32, item.now_ns, duty)
            .map_err(|e| format!("stdout: cannot write the command: {e}"))
    }

    fn abort(&mut self) {
        if !self.aborted {
            self.aborted = true;
            // Best effort: the other side may be gone already.
            let _ = write_command(
                &mut self.out,
                self.last.sequence as u32,
                self.last.now_ns,
                WheelDuty::STOP,
            );
        }
    }
}
