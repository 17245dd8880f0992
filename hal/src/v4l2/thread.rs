//! The capture-thread mode (`camera.capture = "thread"`): a thread blocks in `poll()` on the
//! device, dequeues each filled buffer ([`Drain`], so bursts still keep only the newest),
//! copies it into the free slot of a triple buffer ([`crate::triple`]), queues the buffer back
//! at once and publishes the copy. [`Camera::latest`](crate::Camera::latest) on the loop's
//! thread then only fetches the newest published copy: one atomic swap.
//!
//! Why a copy rather than handing the mmap buffer's index to the loop: the loop would hold a
//! driver buffer for a whole cycle and give it back through another channel to the thread,
//! which owns the queue; the copy (one `memcpy` of a frame, ~0.1 ms for 600 KB) keeps every
//! buffer with the driver except for that copy, and the loop never touches the device.
//!
//! Faults reach the loop through the same triple buffer: the thread publishes a slot carrying
//! the [`HalError`] (a failed ioctl, `poll` error, no frame for `timeout_ms`) as its last
//! publish and ends, closing the stream. The loop's `latest` returns that error; the loop stops
//! the motors and calls `recover`, which joins the thread, reopens the device and starts a new
//! thread on the same triple buffer and counters.
//!
//! Counters the thread keeps (drops in a burst, sequence gaps, errors, copies replaced before
//! the loop fetched them) are atomics written with `Relaxed` stores: they are statistics, read
//! by [`Camera::stats`](crate::Camera::stats), and nothing is synchronised through them.
//!
//! Memory: three copies of a frame (3 × 614 400 B for 640×480 YUYV), allocated at start-up.
//! CPU: one wake-up per frame plus one per [`POLL_SLICE_MS`] to see the stop flag.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use super::format::Geometry;
use super::queue::Drain;
use super::stream::DEVICE;
use super::{Open, frame_of};
use crate::inject::{Helper, Injected};
use crate::triple::{Reader, Writer, triple};
use crate::{CaptureStats, Clock, FaultKind, Frame, HalError, MonotonicClock};

/// Longest single `poll()`: how soon the thread sees the stop flag \[ms\].
pub const POLL_SLICE_MS: u64 = 50;

/// What the thread needs besides the device.
#[derive(Clone, Copy, Debug)]
pub(super) struct ThreadParams {
    pub geometry: Geometry,
    /// No frame for this long is a fault \[ns\].
    pub timeout_ns: u64,
    pub ae_roi_top_fraction: f32,
}

/// One published frame (or the fault that ended the thread).
struct Slot {
    /// The frame's bytes; capacity `frame_bytes`, allocated once.
    data: Vec<u8>,
    sequence: u64,
    timestamp_ns: u64,
    monotonic: bool,
    fault: Option<HalError>,
}

/// Counters shared by the thread (writer) and the camera (reader).
#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    dropped: AtomicU64,
    sequence_gaps: AtomicU64,
    errors: AtomicU64,
    /// Published copies the loop never fetched (replaced by a newer one).
    replaced: AtomicU64,
    /// The exposure the auto-exposure last set \[µs\]; 0 = it does not run.
    exposure_us: AtomicU32,
}

impl Shared {
    fn store(&self, drain: &Drain, replaced: u64) {
        let s = drain.stats();
        self.dropped.store(s.dropped, Ordering::Relaxed);
        self.sequence_gaps.store(s.sequence_gaps, Ordering::Relaxed);
        self.errors.store(s.errors, Ordering::Relaxed);
        self.replaced.store(replaced, Ordering::Relaxed);
    }
}

/// What the thread hands back when it ends, to be handed to the next one after a reopen.
struct Parts {
    writer: Writer<Slot>,
    drain: Drain,
    replaced: u64,
}

/// The loop's side of the capture thread.
pub(super) struct ThreadCapture {
    reader: Reader<Slot>,
    shared: Arc<Shared>,
    running: Option<JoinHandle<Parts>>,
    /// The thread's parts while no thread runs (after a fault, before the reopen).
    parked: Option<Parts>,
    /// The fault the thread ended with, returned again until `recover`.
    failed: Option<HalError>,
    delivered: u64,
    monotonic: Option<bool>,
}

impl ThreadCapture {
    /// Allocate the triple buffer and start the thread on `open` (its first frame is ready).
    pub(super) fn start(open: Open, p: ThreadParams) -> io::Result<ThreadCapture> {
        let bytes = p.geometry.frame_bytes;
        let (writer, reader) = triple(|| Slot {
            data: Vec::with_capacity(bytes),
            sequence: 0,
            timestamp_ns: 0,
            monotonic: false,
            fault: None,
        });
        let mut t = ThreadCapture {
            reader,
            shared: Arc::new(Shared::default()),
            running: None,
            parked: Some(Parts {
                writer,
                drain: Drain::new(bytes),
                replaced: 0,
            }),
            failed: None,
            delivered: 0,
            monotonic: None,
        };
        t.restart(open, p)?;
        Ok(t)
    }

    /// Start a thread on `open` with the parked parts (after `stop`).
    pub(super) fn restart(&mut self, open: Open, p: ThreadParams) -> io::Result<()> {
        let parts = self.parked.take().ok_or_else(|| {
            io::Error::other("the capture thread is still running or its state was lost")
        })?;
        // Whatever the old thread published last (its fault) is not a frame of the new stream.
        let _ = self.reader.fetch();
        self.failed = None;
        self.shared.stop.store(false, Ordering::Release);
        let shared = Arc::clone(&self.shared);
        let handle = std::thread::Builder::new()
            .name("ducklane-capture".into())
            .spawn(move || capture(open, parts, p, &shared))?;
        self.running = Some(handle);
        Ok(())
    }

    /// Stop the thread and wait for it (at most [`POLL_SLICE_MS`] plus one frame's copy).
    /// The stream is closed by the thread as it ends. Idempotent.
    pub(super) fn stop(&mut self) {
        let Some(handle) = self.running.take() else {
            return;
        };
        self.shared.stop.store(true, Ordering::Release);
        match handle.join() {
            Ok(parts) => self.parked = Some(parts),
            // The thread panicked (a bug): its parts are gone, so no restart; the fault is final.
            Err(_) => {
                self.failed = Some(HalError::new(
                    FaultKind::BadData,
                    DEVICE,
                    "the capture thread panicked",
                ))
            }
        }
    }

    /// The newest copy the thread published since the last call, or its fault.
    /// Budget: one atomic load, one swap when there is a new frame. No allocation.
    pub(super) fn latest(&mut self, g: &Geometry) -> Result<Option<Frame<'_>>, HalError> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        if self.running.is_none() {
            return Err(HalError::new(
                FaultKind::Disconnected,
                DEVICE,
                "the capture thread is not running (recover() restarts it)",
            ));
        }
        let Some(slot) = self.reader.fetch() else {
            return Ok(None);
        };
        if let Some(e) = slot.fault {
            self.failed = Some(e);
            return Err(e);
        }
        self.delivered += 1;
        self.monotonic = Some(slot.monotonic);
        frame_of(g, &slot.data, slot.sequence, slot.timestamp_ns).map(Some)
    }

    pub(super) fn stats(&self) -> CaptureStats {
        let s = &self.shared;
        CaptureStats {
            dropped: s.dropped.load(Ordering::Relaxed) + s.replaced.load(Ordering::Relaxed),
            sequence_gaps: s.sequence_gaps.load(Ordering::Relaxed),
            delivered: self.delivered,
            errors: s.errors.load(Ordering::Relaxed),
        }
    }

    pub(super) fn monotonic_timestamps(&self) -> Option<bool> {
        self.monotonic
    }

    pub(super) fn auto_exposure_us(&self) -> Option<u32> {
        match self.shared.exposure_us.load(Ordering::Relaxed) {
            0 => None,
            us => Some(us),
        }
    }

    /// Sleep in 1 ms steps until a copy is ready for `latest` or `timeout_ms` passed.
    /// For checks such as `run --dry-run`, not the loop.
    pub(super) fn wait_frame(&self, timeout_ms: u32) -> bool {
        for _ in 0..=timeout_ms {
            if self.reader.is_fresh() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.reader.is_fresh()
    }
}

impl Drop for ThreadCapture {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The thread's body: capture until stopped or a fault, then hand the parts back. The stream
/// (`open`) is dropped here, so STREAMOFF and close happen on this thread as it ends.
fn capture(mut open: Open, mut parts: Parts, p: ThreadParams, shared: &Shared) -> Parts {
    // A restart comes from the loop thread: do not inherit its core and priority.
    crate::sched::start_helper("capture");
    let clock = MonotonicClock;
    let Parts {
        writer,
        drain,
        replaced,
    } = &mut parts;
    drain.reset();
    let frame_bytes = p.geometry.frame_bytes;
    let mut last_frame_ns = clock.now_ns();
    let mut injected = Injected::for_thread(Helper::Capture);
    let fault = loop {
        if shared.stop.load(Ordering::Acquire) {
            break None;
        }
        let waited = clock.now_ns().saturating_sub(last_frame_ns);
        if waited > p.timeout_ns {
            drain.count_error();
            break Some(HalError::new(
                FaultKind::Timeout,
                DEVICE,
                "no frame within hardware.video_timeout_ms",
            ));
        }
        let slice_ms = ((p.timeout_ns - waited) / 1_000_000 + 1).min(POLL_SLICE_MS) as u32;
        match open.wait_frame(slice_ms) {
            Ok(true) => {}
            Ok(false) => continue,
            Err(e) => {
                drain.count_error();
                break Some(e);
            }
        }
        let now = clock.now_ns();
        let b = match drain.next(&mut open.stream.queue(now)) {
            Ok(Some(b)) => b,
            Ok(None) => {
                shared.store(drain, *replaced);
                continue;
            }
            Err(e) => break Some(e),
        };
        let slot = writer.input();
        let src = open.stream.data(b.index, b.bytesused as usize);
        slot.data.clear();
        slot.data
            .extend_from_slice(&src[..frame_bytes.min(src.len())]);
        if let Err(e) = drain.release(&mut open.stream.queue(now)) {
            break Some(e);
        }
        slot.sequence = u64::from(b.sequence);
        slot.timestamp_ns = b.timestamp_ns;
        slot.monotonic = drain.monotonic_timestamps() == Some(true);
        slot.fault = None;
        if let Ok(frame) = frame_of(&p.geometry, &slot.data, slot.sequence, slot.timestamp_ns) {
            Open::auto_expose(
                &mut open.ae,
                open.exposure.as_ref(),
                open.dev.handle().fd(),
                &frame,
                p.ae_roi_top_fraction,
                now,
            );
        }
        if let Some(ae) = &open.ae {
            shared
                .exposure_us
                .store(ae.exposure_us().max(1), Ordering::Relaxed);
        }
        *replaced += u64::from(writer.publish());
        last_frame_ns = now;
        shared.store(drain, *replaced);
        injected.count();
    };
    if let Some(e) = fault {
        let slot = writer.input();
        slot.fault = Some(e);
        *replaced += u64::from(writer.publish());
        tracing::warn!(error = %e, "capture thread ends on a fault");
    }
    shared.store(drain, *replaced);
    drop(open);
    parts
}
