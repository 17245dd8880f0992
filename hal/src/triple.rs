//! A lock-free triple buffer: one writer thread publishes values, one reader takes the newest.
//!
//! Three slots, preallocated by [`triple`] and never reallocated. At any time the writer owns
//! one slot (it fills it in place), the reader owns one (it reads it in place), and the third,
//! the *back* slot, holds the newest published value. One `AtomicU8` holds the back slot's index
//! (bits 0–1) and a *fresh* bit (bit 2) that says the back slot was published after the reader's
//! last fetch.
//!
//! * [`Writer::publish`] swaps its slot with the back slot and sets *fresh*: the writer never
//!   blocks and never waits for the reader; a value the reader has not fetched is overwritten
//!   by the next publish (latest wins), and the caller can count that.
//! * [`Reader::fetch`] swaps its slot with the back slot only if *fresh* is set, so it gets the
//!   newest published value, never the same one twice, and never an older one than before.
//!
//! ## Memory ordering
//! Both swaps are `AcqRel` on the one atomic, so they form a single total order:
//! * the writer's *release* makes everything it wrote into its slot visible to the reader whose
//!   *acquire* swap receives that slot's index;
//! * the reader's *release* makes its reads of its old slot happen before the writer's
//!   *acquire* swap that later hands that slot to the writer, so the writer never overwrites a
//!   slot the reader is still reading.
//!
//! The check of the *fresh* bit before the reader's swap may be `Relaxed`: if the bit is seen
//! clear the reader simply reports nothing new; only the swap transfers ownership. Between the
//! check and the swap only the writer can change the state, and a writer's publish only sets
//! *fresh*, so the swap still takes a fresh slot.
//!
//! Time: `publish` and `fetch` are one atomic swap each (tens of nanoseconds); no allocation,
//! no system call. Memory: three `T`s, allocated once.
//!
//! Why not the `triple_buffer` crate: it is MPL-2.0, and the capture thread
//! needs only these ~60 lines.

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

const INDEX: u8 = 0b011;
const FRESH: u8 = 0b100;

struct Shared<T> {
    slots: [UnsafeCell<T>; 3],
    /// Back slot index | FRESH.
    state: AtomicU8,
}

// SAFETY: each slot is accessed by exactly one side at a time: the writer's index, the reader's
// index and the back index are always a permutation of {0, 1, 2}, and ownership moves only
// through the AcqRel swaps described in the module documentation. `T: Send` because values
// written on one thread are read on the other.
unsafe impl<T: Send> Sync for Shared<T> {}

/// The publishing side. `Send`, not `Clone`: there is one writer.
pub struct Writer<T> {
    shared: Arc<Shared<T>>,
    index: u8,
}

/// The fetching side. `Send`, not `Clone`: there is one reader.
pub struct Reader<T> {
    shared: Arc<Shared<T>>,
    index: u8,
}

// SAFETY: a Writer or Reader only touches the slot it owns (and the atomic); moving it to another
// thread moves that ownership with it.
unsafe impl<T: Send> Send for Writer<T> {}
unsafe impl<T: Send> Send for Reader<T> {}

/// A triple buffer whose three slots are made by `make` (called three times, here, once).
/// The writer starts on slot 0, the back slot is 1 (not fresh), the reader holds slot 2.
pub fn triple<T>(mut make: impl FnMut() -> T) -> (Writer<T>, Reader<T>) {
    let shared = Arc::new(Shared {
        slots: [
            UnsafeCell::new(make()),
            UnsafeCell::new(make()),
            UnsafeCell::new(make()),
        ],
        state: AtomicU8::new(1),
    });
    (
        Writer {
            shared: Arc::clone(&shared),
            index: 0,
        },
        Reader { shared, index: 2 },
    )
}

impl<T> Writer<T> {
    /// The slot being filled. Its old contents are whatever was published into it earlier
    /// (reuse its buffers; do not assume they are cleared).
    pub fn input(&mut self) -> &mut T {
        // SAFETY: the writer's index is owned by the writer alone (module docs).
        unsafe { &mut *self.shared.slots[self.index as usize].get() }
    }

    /// Publish the slot filled through [`Writer::input`]; the writer continues on another
    /// slot. Returns whether the reader had not fetched the previous publish, which this one
    /// now replaces (a value dropped unseen). Never blocks. Budget: one atomic swap.
    pub fn publish(&mut self) -> bool {
        let old = self.shared.state.swap(self.index | FRESH, Ordering::AcqRel);
        self.index = old & INDEX;
        old & FRESH != 0
    }
}

impl<T> Reader<T> {
    /// Whether a value was published since the last fetch (a hint: the next `fetch` may still
    /// be the one that takes it). Budget: one relaxed load.
    pub fn is_fresh(&self) -> bool {
        self.shared.state.load(Ordering::Relaxed) & FRESH != 0
    }

    /// The newest value published since the last fetch, or `None` if nothing new was
    /// published. The value stays the reader's, unchanged, until the next `fetch`.
    /// Budget: one relaxed load, and one atomic swap when there is something new.
    pub fn fetch(&mut self) -> Option<&T> {
        if self.shared.state.load(Ordering::Relaxed) & FRESH == 0 {
            return None;
        }
        let old = self.shared.state.swap(self.index, Ordering::AcqRel);
        self.index = old & INDEX;
        // SAFETY: the reader's index is owned by the reader alone (module docs); the writer's
        // release swap that published it happened before our acquire swap.
        Some(unsafe { &*self.shared.slots[self.index as usize].get() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_published_is_none_and_a_value_is_fetched_once() {
        let (mut w, mut r) = triple(|| 0u32);
        assert!(r.fetch().is_none());
        *w.input() = 7;
        assert!(!w.publish(), "nothing was pending");
        assert!(r.is_fresh());
        assert_eq!(r.fetch(), Some(&7));
        assert!(!r.is_fresh());
        assert!(r.fetch().is_none(), "never the same value twice");
    }

    #[test]
    fn the_newest_publish_wins_and_the_writer_learns_what_it_replaced() {
        let (mut w, mut r) = triple(|| 0u32);
        for v in 1..=3 {
            *w.input() = v;
            assert_eq!(w.publish(), v > 1, "publish {v}");
        }
        assert_eq!(r.fetch(), Some(&3));
        assert!(r.fetch().is_none());
        *w.input() = 4;
        assert!(!w.publish(), "the reader had taken 3");
        assert_eq!(r.fetch(), Some(&4));
    }

    #[test]
    fn the_three_slots_stay_distinct_and_are_reused_without_allocation() {
        let (mut w, mut r) = triple(|| Vec::<u8>::with_capacity(16));
        let ptrs: Vec<*const u8> = (0..6)
            .map(|i| {
                let slot = w.input();
                slot.clear();
                slot.push(i);
                let p = slot.as_ptr();
                w.publish();
                let got = r.fetch().unwrap();
                assert_eq!(got[..], [i]);
                assert_eq!(got.capacity(), 16);
                p
            })
            .collect();
        let mut distinct = ptrs.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(
            distinct.len(),
            3,
            "exactly the three preallocated buffers: {ptrs:?}"
        );
    }

    /// A frame-like value: a sequence number and a body filled with bytes derived from it, so a
    /// torn read (body from two publishes) shows as a mismatch.
    struct Payload {
        sequence: u64,
        body: [u64; 64],
    }

    fn body_of(sequence: u64) -> u64 {
        sequence.wrapping_mul(0x9E37_79B9_7F4A_7C15)
    }

    #[test]
    fn two_threads_the_reader_never_sees_a_torn_duplicated_or_older_value() {
        const N: u64 = 200_000;
        let (mut w, mut r) = triple(|| Payload {
            sequence: 0,
            body: [0; 64],
        });
        let writer = std::thread::spawn(move || {
            let mut replaced = 0u64;
            for seq in 1..=N {
                let p = w.input();
                p.sequence = seq;
                for (i, word) in p.body.iter_mut().enumerate() {
                    *word = body_of(seq) ^ i as u64;
                }
                replaced += u64::from(w.publish());
            }
            replaced
        });
        let mut last = 0u64;
        let mut fetched = 0u64;
        while last < N {
            let Some(p) = r.fetch() else {
                std::hint::spin_loop();
                continue;
            };
            assert!(p.sequence > last, "got {} after {last}", p.sequence);
            for (i, &word) in p.body.iter().enumerate() {
                assert_eq!(
                    word,
                    body_of(p.sequence) ^ i as u64,
                    "torn value {}",
                    p.sequence
                );
            }
            last = p.sequence;
            fetched += 1;
        }
        let replaced = writer.join().unwrap();
        assert!(r.fetch().is_none(), "the last value was already fetched");
        // Every publish was either fetched or replaced unseen: nothing is lost uncounted.
        assert_eq!(fetched + replaced, N);
    }
}
