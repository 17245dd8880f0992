//! The executor's stops that do not need a process of their own: the watchdog on a stalled
//! camera ([`watchdog`]) and the latch that keeps a stalled stage from commanding after the stop
//! ([`stop_latch`]).

#[path = "../common/mod.rs"]
mod common;

mod stop_latch;
mod watchdog;

use ducklane::hal::mock::ScriptedCamera;
use ducklane::hal::{Camera, CaptureStats, Frame, HalError};

/// A camera that calls `before_read` with the read's number (from 1) before each read.
struct GatedCamera<F: FnMut(u32)> {
    inner: ScriptedCamera,
    reads: u32,
    before_read: F,
}

impl<F: FnMut(u32)> Camera for GatedCamera<F> {
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        self.reads += 1;
        (self.before_read)(self.reads);
        self.inner.latest()
    }
    fn stats(&self) -> CaptureStats {
        self.inner.stats()
    }
}
