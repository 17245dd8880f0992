//! Clocks: the robot's `CLOCK_MONOTONIC` with absolute-deadline sleeps, and a virtual clock for
//! simulation and tests.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::Clock;

/// `CLOCK_MONOTONIC`, sleeping with `clock_nanosleep(TIMER_ABSTIME)` so periodic deadlines never
/// drift: each wake-up is computed from the schedule, not from when the last sleep ended.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }

    fn sleep_until_ns(&self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    core::ptr::null_mut(),
                )
            };
            // EINTR: a signal woke us early; the deadline is absolute, so just sleep again.
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

/// Virtual time: `now_ns` returns what was last set, and `sleep_until_ns` jumps forward to the
/// deadline instead of waiting. Clones share one time, so a simulated camera stamping frames and
/// the executor scheduling cycles agree on "now". Deterministic and as fast as the CPU allows.
#[derive(Clone, Debug, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicU64>,
}

impl ManualClock {
    pub fn new(start_ns: u64) -> Self {
        ManualClock {
            now_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Move time forward by `dt_ns` (e.g. a test simulating a slow stage).
    pub fn advance_ns(&self, dt_ns: u64) {
        self.now_ns.fetch_add(dt_ns, Ordering::SeqCst);
    }

    /// Set time to `t_ns` if that is later than now (time never goes backwards).
    pub fn advance_to_ns(&self, t_ns: u64) {
        self.now_ns.fetch_max(t_ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }

    fn sleep_until_ns(&self, deadline_ns: u64) {
        self.advance_to_ns(deadline_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_backwards_and_sleeps_past_deadline() {
        let c = MonotonicClock;
        let a = c.now_ns();
        let deadline = a + 2_000_000;
        c.sleep_until_ns(deadline);
        let b = c.now_ns();
        assert!(b >= deadline, "woke at {b}, before deadline {deadline}");
        // A deadline in the past returns at once (well under a second even on a loaded machine).
        c.sleep_until_ns(a);
        assert!(c.now_ns() - b < 1_000_000_000);
    }

    #[test]
    fn manual_clock_jumps_to_deadlines_and_is_shared_by_clones() {
        let c = ManualClock::new(100);
        let other = c.clone();
        c.sleep_until_ns(1_000);
        assert_eq!(other.now_ns(), 1_000);
        c.sleep_until_ns(500); // in the past: no change
        assert_eq!(c.now_ns(), 1_000);
        other.advance_ns(5);
        assert_eq!(c.now_ns(), 1_005);
    }
}
