//! Stopping the wheels when an allocation fails. Rust's answer to a failed allocation is to
//! abort, which runs neither the panic hook nor a destructor, and the HUT would hold its last
//! command. [`StopOnAllocFailure`] is the binary's global allocator (`src/main.rs`): the system
//! allocator, except that when it returns null the registered emergency stop is commanded first;
//! the caller then aborts as usual. On Linux with memory overcommit a large allocation rarely
//! fails (the OOM killer ends the process instead, which nothing inside it can see); it does
//! fail under an address-space limit (`ulimit -v`, systemd's `MemoryMax` with overcommit off).
//!
//! The stop path allocates nothing: a `try_lock` of the registered stop (never waiting: the
//! allocator may be called with any lock held) and the stop's own writes.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crate::hal::EmergencyStop;

static REGISTERED: Mutex<Option<Arc<dyn EmergencyStop>>> = Mutex::new(None);
/// Set while a failure is being handled: a stop that failed to allocate does not recurse.
static HANDLING: AtomicBool = AtomicBool::new(false);

/// The system allocator, stopping the wheels before an allocation failure aborts the process.
pub struct StopOnAllocFailure;

impl StopOnAllocFailure {
    fn failed(&self) {
        if HANDLING.swap(true, Ordering::SeqCst) {
            return;
        }
        if let Ok(guard) = REGISTERED.try_lock()
            && let Some(stop) = guard.as_ref()
        {
            stop.stop_now();
        }
        HANDLING.store(false, Ordering::SeqCst);
        const MESSAGE: &[u8] = b"ducklane: an allocation failed; motors commanded to stop\n";
        // SAFETY: write(2) of a static buffer to stderr; no allocation.
        unsafe { libc::write(2, MESSAGE.as_ptr().cast(), MESSAGE.len()) };
    }
}

// SAFETY: every call is forwarded to `System` unchanged; only a null result is acted on.
unsafe impl GlobalAlloc for StopOnAllocFailure {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            self.failed();
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            self.failed();
        }
        p
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            self.failed();
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Keeps an emergency stop registered with [`StopOnAllocFailure`]; unregisters it on drop.
pub struct AllocGuard(());

/// Register `stop` to be commanded when an allocation fails (replacing any earlier one).
pub fn register(stop: Arc<dyn EmergencyStop>) -> AllocGuard {
    *REGISTERED.lock().unwrap_or_else(|p| p.into_inner()) = Some(stop);
    AllocGuard(())
}

impl Drop for AllocGuard {
    fn drop(&mut self) {
        *REGISTERED.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}
