//! "Latest frame wins" over a V4L2 buffer queue, as logic that does not need a device.
//!
//! [`Drain::next`] runs once per loop cycle against a [`BufferQueue`] (the real mmap queue in
//! `super::stream`, a scripted fake in the tests):
//! 1. the buffer handed out last time is queued back (its [`crate::Frame`] borrow has ended);
//! 2. every buffer the driver has filled is dequeued without blocking; each one older than the
//!    newest is queued back at once and counted as dropped, so the driver always has buffers to
//!    fill and the loop never sees a stale frame;
//! 3. buffers flagged `V4L2_BUF_FLAG_ERROR` or shorter than a frame (`bytesused`) are queued back
//!    and counted as corrupt;
//! 4. gaps in the driver's sequence numbers (frames the driver dropped because it had no free
//!    buffer) are counted.
//!
//! Invariant: an index is queued only after a successful dequeue returned it, and at most once.

use crate::{CaptureStats, HalError};

/// A dequeued buffer's metadata.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dequeued {
    pub index: u32,
    pub bytesused: u32,
    pub flags: u32,
    pub sequence: u32,
    /// Capture time on CLOCK_MONOTONIC \[ns\] (see [`capture_time_ns`]).
    pub timestamp_ns: u64,
}

/// The operations the drain needs from a V4L2 capture queue.
pub trait BufferQueue {
    /// `VIDIOC_DQBUF` on a non-blocking fd: `Ok(None)` on EAGAIN (nothing filled).
    fn dequeue(&mut self) -> Result<Option<Dequeued>, HalError>;
    /// `VIDIOC_QBUF` of a buffer previously dequeued.
    fn queue(&mut self, index: u32) -> Result<(), HalError>;
}

/// `V4L2_BUF_FLAG_ERROR`.
pub const FLAG_ERROR: u32 = 0x0040;
/// `V4L2_BUF_FLAG_TIMESTAMP_MASK` and `..._MONOTONIC`.
pub const FLAG_TIMESTAMP_MASK: u32 = 0xE000;
pub const FLAG_TIMESTAMP_MONOTONIC: u32 = 0x2000;

/// The capture time of a buffer on CLOCK_MONOTONIC: the driver's timestamp (µs resolution) when
/// its flags say it is monotonic, else `dequeued_at_ns` (the time we took it, which is later than
/// the capture by up to a frame period; the bring-up report says which one a camera gives).
pub fn capture_time_ns(flags: u32, sec: i64, usec: i64, dequeued_at_ns: u64) -> u64 {
    if flags & FLAG_TIMESTAMP_MASK == FLAG_TIMESTAMP_MONOTONIC && sec >= 0 && usec >= 0 {
        sec as u64 * 1_000_000_000 + usec as u64 * 1_000
    } else {
        dequeued_at_ns
    }
}

/// The drain's state: which buffer the loop holds, the last sequence number, counters.
#[derive(Debug, Default)]
pub struct Drain {
    held: Option<u32>,
    last_sequence: Option<u32>,
    frame_bytes: usize,
    stats: CaptureStats,
    corrupt: u64,
    monotonic: Option<bool>,
}

impl Drain {
    /// A drain for frames of `frame_bytes` bytes.
    pub fn new(frame_bytes: usize) -> Self {
        Drain {
            frame_bytes,
            ..Drain::default()
        }
    }

    /// Requeue the held buffer and return the newest filled one (now held), if any.
    /// Budget: one QBUF per buffer requeued plus one DQBUF per buffer filled plus one EAGAIN;
    /// a few µs each. No allocation. A failed ioctl is counted in [`CaptureStats::errors`].
    pub fn next<Q: BufferQueue>(&mut self, q: &mut Q) -> Result<Option<Dequeued>, HalError> {
        let r = self.drain(q);
        if r.is_err() {
            self.stats.errors += 1;
        }
        r
    }

    fn drain<Q: BufferQueue>(&mut self, q: &mut Q) -> Result<Option<Dequeued>, HalError> {
        self.requeue_held(q)?;
        let mut newest: Option<Dequeued> = None;
        while let Some(b) = q.dequeue()? {
            if let Some(last) = self.last_sequence {
                let step = b.sequence.wrapping_sub(last);
                // Only forward steps count; a restart of the numbering (reopen) is not a gap.
                if step > 1 && step < u32::MAX / 2 {
                    self.stats.sequence_gaps += u64::from(step - 1);
                }
            }
            self.last_sequence = Some(b.sequence);
            if b.flags & FLAG_ERROR != 0 || (b.bytesused as usize) < self.frame_bytes {
                self.corrupt += 1;
                self.stats.errors += 1;
                q.queue(b.index)?;
                continue;
            }
            if let Some(old) = newest.replace(b) {
                self.stats.dropped += 1;
                q.queue(old.index)?;
            }
        }
        if let Some(b) = newest {
            self.held = Some(b.index);
            self.stats.delivered += 1;
            self.monotonic = Some(b.flags & FLAG_TIMESTAMP_MASK == FLAG_TIMESTAMP_MONOTONIC);
        }
        Ok(newest)
    }

    /// Queue the held buffer back now, if there is one: the capture thread has copied it out
    /// and gives it straight back to the driver. Budget: one QBUF. No allocation. A failed
    /// QBUF is counted in [`CaptureStats::errors`].
    pub fn release<Q: BufferQueue>(&mut self, q: &mut Q) -> Result<(), HalError> {
        let r = self.requeue_held(q);
        if r.is_err() {
            self.stats.errors += 1;
        }
        r
    }

    fn requeue_held<Q: BufferQueue>(&mut self, q: &mut Q) -> Result<(), HalError> {
        match self.held.take() {
            Some(index) => q.queue(index),
            None => Ok(()),
        }
    }

    /// Count a capture fault seen outside the queue (no frame for the configured time, a
    /// failed `poll`) as an error.
    pub fn count_error(&mut self) {
        self.stats.errors += 1;
    }

    /// Forget the held buffer (the stream was torn down: every buffer went with it).
    pub fn reset(&mut self) {
        self.held = None;
        self.last_sequence = None;
    }

    pub fn stats(&self) -> CaptureStats {
        self.stats
    }

    /// Buffers dropped because of the error flag or a short `bytesused`.
    pub fn corrupt(&self) -> u64 {
        self.corrupt
    }

    /// Whether the last delivered frame had a driver monotonic timestamp (`None` before one).
    pub fn monotonic_timestamps(&self) -> Option<bool> {
        self.monotonic
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FaultKind;
    use std::collections::VecDeque;

    /// A fake driver with `n` buffers: the test "fills" buffers it owns; the drain dequeues and
    /// queues them. It checks the invariants a real driver enforces with EINVAL.
    struct FakeQueue {
        queued: VecDeque<u32>,
        filled: VecDeque<Dequeued>,
        user: Vec<u32>,
        sequence: u32,
        fail: Option<FaultKind>,
    }

    impl FakeQueue {
        fn new(n: u32) -> Self {
            FakeQueue {
                queued: (0..n).collect(),
                filled: VecDeque::new(),
                user: Vec::new(),
                sequence: 0,
                fail: None,
            }
        }
        /// The driver captures a frame into the next queued buffer (or drops it if none).
        fn capture(&mut self, bytesused: u32, flags: u32) {
            let seq = self.sequence;
            self.sequence += 1;
            if let Some(index) = self.queued.pop_front() {
                self.filled.push_back(Dequeued {
                    index,
                    bytesused,
                    flags,
                    sequence: seq,
                    timestamp_ns: u64::from(seq) * 1000,
                });
            }
        }
    }

    impl BufferQueue for FakeQueue {
        fn dequeue(&mut self) -> Result<Option<Dequeued>, HalError> {
            if let Some(kind) = self.fail {
                return Err(HalError::new(kind, "fake", "dqbuf"));
            }
            let b = self.filled.pop_front();
            if let Some(b) = b {
                self.user.push(b.index);
            }
            Ok(b)
        }
        fn queue(&mut self, index: u32) -> Result<(), HalError> {
            let pos = self.user.iter().position(|&i| i == index);
            let pos = pos.expect("QBUF of a buffer the user does not own (EINVAL)");
            self.user.remove(pos);
            self.queued.push_back(index);
            Ok(())
        }
    }

    const OK: u32 = FLAG_TIMESTAMP_MONOTONIC;

    #[test]
    fn nothing_filled_is_none() {
        let mut q = FakeQueue::new(4);
        let mut d = Drain::new(100);
        assert_eq!(d.next(&mut q).unwrap(), None);
        assert_eq!(d.stats(), CaptureStats::default());
    }

    #[test]
    fn the_newest_wins_and_older_ones_are_requeued_and_counted() {
        let mut q = FakeQueue::new(4);
        let mut d = Drain::new(100);
        for _ in 0..3 {
            q.capture(100, OK);
        }
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!((b.index, b.sequence), (2, 2));
        assert_eq!(d.stats().dropped, 2);
        assert_eq!(d.stats().delivered, 1);
        // The loop holds one buffer; the driver has the other three to fill.
        assert_eq!(q.user, vec![2]);
        assert_eq!(q.queued.len(), 3);
        // Next cycle: the held buffer goes back, the new frame comes out.
        q.capture(100, OK);
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!(b.sequence, 3);
        assert_eq!(q.user, vec![b.index]);
        assert_eq!(d.stats().dropped, 2);
        // Nothing new: None, and the held buffer is returned to the driver.
        assert_eq!(d.next(&mut q).unwrap(), None);
        assert!(q.user.is_empty());
        assert_eq!(q.queued.len(), 4);
        assert_eq!(d.monotonic_timestamps(), Some(true));
    }

    #[test]
    fn release_gives_the_held_buffer_back_at_once_and_only_once() {
        let mut q = FakeQueue::new(2);
        let mut d = Drain::new(10);
        q.capture(10, OK);
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!(q.user, vec![b.index]);
        d.release(&mut q).unwrap();
        assert!(q.user.is_empty(), "the driver has both buffers again");
        // Nothing held any more: the next drain queues nothing twice (the fake would panic).
        d.release(&mut q).unwrap();
        assert_eq!(d.next(&mut q).unwrap(), None);
        assert_eq!(q.queued.len(), 2);
    }

    #[test]
    fn driver_drops_show_as_sequence_gaps() {
        // Two buffers, the loop holds one: the driver runs out and skips sequence numbers.
        let mut q = FakeQueue::new(2);
        let mut d = Drain::new(10);
        q.capture(10, OK); // seq 0
        d.next(&mut q).unwrap().unwrap(); // held: one buffer left
        q.capture(10, OK); // seq 1 fills the last free buffer
        q.capture(10, OK); // seq 2: no buffer, dropped by the driver
        q.capture(10, OK); // seq 3: dropped
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!(b.sequence, 1);
        assert_eq!(d.stats().sequence_gaps, 0);
        q.capture(10, OK); // seq 4
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!(b.sequence, 4);
        assert_eq!(d.stats().sequence_gaps, 2);
        // A restarted numbering (reopen) is not a gap.
        d.reset();
        q.sequence = 0;
        q.user.clear();
        q.queued = (0..2).collect();
        q.capture(10, OK);
        d.next(&mut q).unwrap().unwrap();
        assert_eq!(d.stats().sequence_gaps, 2);
    }

    #[test]
    fn error_flagged_and_short_buffers_are_requeued_as_corrupt() {
        let mut q = FakeQueue::new(4);
        let mut d = Drain::new(100);
        q.capture(100, OK);
        q.capture(100, OK | FLAG_ERROR);
        q.capture(99, OK);
        let b = d.next(&mut q).unwrap().unwrap();
        assert_eq!(b.sequence, 0, "the newest *good* frame");
        assert_eq!(d.corrupt(), 2);
        assert_eq!(
            d.stats().errors,
            2,
            "flagged and short buffers are capture errors"
        );
        assert_eq!(d.stats().dropped, 0);
        assert_eq!(q.user, vec![b.index]);
        // Only corrupt ones: None, all buffers back with the driver.
        q.capture(0, OK);
        assert_eq!(d.next(&mut q).unwrap(), None);
        assert!(q.user.is_empty());
    }

    #[test]
    fn a_dequeue_fault_is_returned() {
        let mut q = FakeQueue::new(4);
        let mut d = Drain::new(100);
        q.fail = Some(FaultKind::Disconnected);
        let e = d.next(&mut q).unwrap_err();
        assert_eq!(e.kind, FaultKind::Disconnected);
        assert_eq!(d.stats().errors, 1, "the failed DQBUF is counted");
        q.fail = None;
        q.capture(100, OK);
        assert!(d.next(&mut q).unwrap().is_some());
        assert_eq!(d.stats().errors, 1);
    }

    #[test]
    fn timestamps_are_used_only_when_monotonic() {
        assert_eq!(capture_time_ns(OK, 12, 345_678, 99), 12_345_678_000);
        assert_eq!(capture_time_ns(OK | FLAG_ERROR, 1, 0, 99), 1_000_000_000);
        assert_eq!(capture_time_ns(0, 12, 345_678, 99), 99, "TIMESTAMP_UNKNOWN");
        assert_eq!(capture_time_ns(0x4000, 12, 0, 99), 99, "TIMESTAMP_COPY");
    }
}
