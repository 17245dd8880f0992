//! The counting global allocator of the zero-allocation tests. A test crate installs it with
//! `#[global_allocator] static GLOBAL: CountingAlloc = CountingAlloc;` and counts either on its
//! own thread ([`count_here`], [`set_counting_here`]: the loop's thread, while helper threads may
//! allocate in their own right) or on every thread but the harness's ([`count_everywhere`]).
//! Allocations, zeroed allocations and reallocations count as allocations; frees are counted
//! apart.
#![allow(dead_code)] // each test crate compiles this module; not all of them call everything

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Forwards to the system allocator and counts.
pub struct CountingAlloc;

/// Heap operations counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub allocs: u64,
    pub frees: u64,
}

static EVERYWHERE: AtomicBool = AtomicBool::new(false);
static EVERYWHERE_ALLOCS: AtomicU64 = AtomicU64::new(0);
static EVERYWHERE_FREES: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Const-initialised and without destructors: reading them never allocates, even while a
    // thread is being torn down.
    static HERE: Cell<bool> = const { Cell::new(false) };
    static HERE_COUNTS: Cell<Counts> = const { Cell::new(Counts { allocs: 0, frees: 0 }) };
    // Whether this is the process's main thread, once asked.
    static MAIN_THREAD: Cell<Option<bool>> = const { Cell::new(None) };
}

/// Whether the calling thread is the process's main thread. libtest runs every test on a
/// thread of its own and keeps the main thread for itself; what it allocates there (a
/// "has been running for over 60 seconds" warning for a test waiting its turn, another test's
/// result) is not the code under test's, and on a slow machine it lands inside a count.
fn on_main_thread() -> bool {
    MAIN_THREAD.with(|m| {
        let main = m.get().unwrap_or_else(|| {
            // SAFETY: getpid and gettid take no arguments, touch no memory and cannot fail.
            unsafe { libc::getpid() == libc::gettid() }
        });
        m.set(Some(main));
        main
    })
}

fn note(alloc: bool) {
    if EVERYWHERE.load(Ordering::Relaxed) && !on_main_thread() {
        let counter = if alloc {
            &EVERYWHERE_ALLOCS
        } else {
            &EVERYWHERE_FREES
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }
    if HERE.with(Cell::get) {
        HERE_COUNTS.with(|c| {
            let mut n = c.get();
            if alloc {
                n.allocs += 1;
            } else {
                n.frees += 1;
            }
            c.set(n);
        });
    }
}

// SAFETY: every call forwards to the system allocator with the same arguments; counting only
// touches atomics and const thread-locals, which do not allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(true);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(true);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note(false);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(true);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Turn counting on this thread on (from zero) or off; [`counted_here`] reads the count.
pub fn set_counting_here(on: bool) {
    if on {
        HERE_COUNTS.with(|c| c.set(Counts::default()));
    }
    HERE.with(|h| h.set(on));
}

/// What this thread counted since counting here was last turned on.
pub fn counted_here() -> Counts {
    HERE_COUNTS.with(Cell::get)
}

/// Run `f`, counting the heap operations of this thread only.
pub fn count_here<R>(f: impl FnOnce() -> R) -> (R, Counts) {
    set_counting_here(true);
    let r = f();
    set_counting_here(false);
    (r, counted_here())
}

/// Run `f`, counting the heap operations of every thread but the process's main thread (the
/// test harness's, see [`on_main_thread`]).
pub fn count_everywhere<R>(f: impl FnOnce() -> R) -> (R, Counts) {
    let before = (
        EVERYWHERE_ALLOCS.load(Ordering::SeqCst),
        EVERYWHERE_FREES.load(Ordering::SeqCst),
    );
    EVERYWHERE.store(true, Ordering::SeqCst);
    let r = f();
    EVERYWHERE.store(false, Ordering::SeqCst);
    let counts = Counts {
        allocs: EVERYWHERE_ALLOCS.load(Ordering::SeqCst) - before.0,
        frees: EVERYWHERE_FREES.load(Ordering::SeqCst) - before.1,
    };
    (r, counts)
}
