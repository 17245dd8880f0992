//! The recorder: the loop hands it one [`CycleLog`] per cycle; a background thread writes them.
//!
//! The loop side never blocks and never allocates: record bodies are encoded into one of a fixed
//! number of slots, each allocated at start-up with room for the largest record (a whole frame),
//! and slots travel between the loop and the writer thread through two bounded channels
//! (`std::sync::mpsc::sync_channel`, whose bounded flavour keeps messages in a preallocated
//! array). When the writer falls behind and no slot is free, the record is dropped from the log
//! and counted — never from the loop.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::thread::JoinHandle;

use super::format::{
    CYCLE_FIXED_LEN, CycleLog, LoggedFrame, MAX_SETTINGS_TEXT, encode_cycle, encode_file_header,
    encode_hold, encode_settings,
};

/// How the recorder is sized.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Records in flight between the loop and the writer thread.
    pub slots: usize,
    /// Largest frame payload to keep \[bytes\]; bigger frames are logged without pixels.
    pub max_frame_bytes: usize,
    /// Keep the pixels of every Nth frame (1 = all); the others keep only their metadata.
    pub keep_every_nth_frame: u32,
}

/// What the recorder did, returned when it is finished.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecorderStats {
    pub records_written: u64,
    pub records_dropped: u64,
    pub bytes_written: u64,
}

impl std::fmt::Display for RecorderStats {
    /// The line `run` prints when a recording ends.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "log: {} records written, {} dropped (writer behind)",
            self.records_written, self.records_dropped
        )
    }
}

/// Where the writer thread puts the log: a file, or any byte sink that can make what it was
/// given durable.
pub trait LogSink: Write + Send + 'static {
    /// Make everything written so far durable (a file: `fsync` of its data).
    fn sync(&mut self) -> io::Result<()>;
}

impl LogSink for File {
    fn sync(&mut self) -> io::Result<()> {
        self.sync_data()
    }
}

/// Nowhere: a recording whose bytes are not kept (what the loop side costs does not depend on
/// where the writer thread writes), with nothing to make durable.
impl LogSink for io::Sink {
    fn sync(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Records cycles to a log file from a background thread.
pub struct Recorder {
    free: Receiver<Vec<u8>>,
    filled: Option<SyncSender<Vec<u8>>>,
    writer: Option<JoinHandle<io::Result<(u64, u64)>>>,
    options: RecorderOptions,
    frames_seen: u64,
    dropped: u64,
    path: PathBuf,
}

impl Recorder {
    /// Create `path` (truncating it), write the header naming `config_text`, start the writer.
    pub fn create(path: &Path, config_text: &str, options: RecorderOptions) -> io::Result<Self> {
        Self::start(File::create(path)?, path, config_text, options)
    }

    /// Write the header naming `config_text` to `sink` (called `name` in messages) and start
    /// the writer thread on it.
    pub fn start<S: LogSink>(
        sink: S,
        name: &Path,
        config_text: &str,
        options: RecorderOptions,
    ) -> io::Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 20, sink);
        let mut header = Vec::new();
        encode_file_header(config_text, &mut header);
        out.write_all(&header)?;
        out.flush()?;
        let slots = options.slots.max(1);
        let (filled_tx, filled_rx) = sync_channel::<Vec<u8>>(slots);
        let (free_tx, free_rx) = sync_channel::<Vec<u8>>(slots);
        for _ in 0..slots {
            free_tx
                .send(Vec::with_capacity(
                    (CYCLE_FIXED_LEN + options.max_frame_bytes).max(13 + MAX_SETTINGS_TEXT),
                ))
                .expect("receiver alive");
        }
        let header_len = header.len() as u64;
        let writer = std::thread::Builder::new()
            .name("ducklane-recorder".into())
            .spawn(move || {
                crate::hal::sched::start_helper("recorder");
                write_loop(out, filled_rx, free_tx, header_len)
            })?;
        Ok(Recorder {
            free: free_rx,
            filled: Some(filled_tx),
            writer: Some(writer),
            options,
            frames_seen: 0,
            dropped: 0,
            path: name.to_path_buf(),
        })
    }

    /// Records dropped so far because the writer was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Queue one cycle. Never blocks, never allocates: O(record size) copy into a free slot.
    /// The log's `log_records_dropped` counter is filled in here.
    pub fn record(&mut self, cycle: &CycleLog<'_>) {
        let Ok(mut slot) = self.free.try_recv() else {
            self.dropped += 1;
            return;
        };
        let keep_pixels = cycle.frame.is_some_and(|f| {
            let nth = self
                .frames_seen
                .is_multiple_of(self.options.keep_every_nth_frame.max(1) as u64);
            nth && f.pixels.len() <= self.options.max_frame_bytes
        });
        if cycle.frame.is_some() {
            self.frames_seen += 1;
        }
        let mut c = *cycle;
        c.counters.log_records_dropped = self.dropped;
        if !keep_pixels {
            c.frame = c.frame.map(|f| LoggedFrame { pixels: &[], ..f });
        }
        slot.clear();
        encode_cycle(&c, &mut slot);
        match self.filled.as_ref().expect("not finished").try_send(slot) {
            Ok(()) => {}
            // Unreachable while slots == channel capacity, but never block the loop.
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// Queue a settings record (a live-tuning change applied in cycle `cycle`, the overlay
    /// `text`, at most [`MAX_SETTINGS_TEXT`] bytes). Never blocks, never allocates; a record
    /// that finds no free slot is dropped and counted, as a cycle's is.
    pub fn record_settings(&mut self, cycle: u64, text: &str) {
        if text.len() > MAX_SETTINGS_TEXT {
            self.dropped += 1;
            return;
        }
        self.record_body(|slot| encode_settings(cycle, text, slot));
    }

    /// Queue a hold record (from cycle `cycle` the wheels are `held`, or released). Never
    /// blocks, never allocates; dropped and counted when no slot is free.
    pub fn record_hold(&mut self, cycle: u64, held: bool) {
        self.record_body(|slot| encode_hold(cycle, held, slot));
    }

    /// Encode a small record into a free slot and queue it.
    fn record_body(&mut self, encode: impl FnOnce(&mut Vec<u8>)) {
        let Ok(mut slot) = self.free.try_recv() else {
            self.dropped += 1;
            return;
        };
        slot.clear();
        encode(&mut slot);
        if self
            .filled
            .as_ref()
            .expect("not finished")
            .try_send(slot)
            .is_err()
        {
            self.dropped += 1;
        }
    }

    /// Stop the writer after it has written everything queued; flush and close the file.
    pub fn finish(mut self) -> io::Result<RecorderStats> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> io::Result<RecorderStats> {
        self.filled = None;
        let Some(writer) = self.writer.take() else {
            return Ok(RecorderStats::default());
        };
        let (records, bytes) = writer.join().map_err(|_| {
            io::Error::other(format!("{}: the log writer panicked", self.path.display()))
        })??;
        Ok(RecorderStats {
            records_written: records,
            records_dropped: self.dropped,
            bytes_written: bytes,
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            tracing::error!("{}: could not finish the log: {e}", self.path.display());
        }
    }
}

fn write_loop<S: LogSink>(
    mut out: BufWriter<S>,
    filled: Receiver<Vec<u8>>,
    free: SyncSender<Vec<u8>>,
    mut bytes: u64,
) -> io::Result<(u64, u64)> {
    let mut records = 0u64;
    loop {
        let body = match filled.try_recv() {
            Ok(body) => body,
            // Nothing queued: hand what we have to the OS (so a power cut loses little), then wait.
            Err(TryRecvError::Empty) => {
                out.flush()?;
                match filled.recv() {
                    Ok(body) => body,
                    Err(_) => break,
                }
            }
            Err(TryRecvError::Disconnected) => break,
        };
        out.write_all(&(body.len() as u32).to_le_bytes())?;
        out.write_all(&crc32fast::hash(&body).to_le_bytes())?;
        out.write_all(&body)?;
        records += 1;
        bytes += 8 + body.len() as u64;
        // The loop may be gone (finishing); then the slot is simply freed.
        let _ = free.try_send(body);
    }
    out.flush()?;
    out.get_mut().sync()?;
    Ok((records, bytes))
}
