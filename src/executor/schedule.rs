//! The periodic schedule: absolute release times `origin + k·period`, skipping missed periods.
//!
//! Release times are computed from the origin, never from when the last sleep ended, so the
//! rate does not drift however late individual wake-ups are. When a cycle ends after the start
//! of the next period (a deadline miss), the periods that have already begun are skipped and the
//! next cycle is released at the first period boundary still in the future: a late loop runs
//! *once*, on time, rather than bursting through the cycles it missed with stale data.

/// Where the loop is in its schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    origin_ns: u64,
    period_ns: u64,
    /// Index of the period whose release comes next.
    next_k: u64,
}

/// What [`Schedule::complete`] found about the cycle that just ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Completion {
    /// The cycle ended after its deadline (the start of the following period).
    pub missed: bool,
    /// Whole periods skipped because they had begun before the cycle ended.
    pub skipped_periods: u64,
    /// Release time of the next cycle.
    pub next_release_ns: u64,
}

impl Schedule {
    /// A schedule whose first release is `origin_ns`. `period_ns` must be > 0.
    pub fn new(origin_ns: u64, period_ns: u64) -> Self {
        assert!(period_ns > 0, "a schedule needs a positive period");
        Schedule {
            origin_ns,
            period_ns,
            next_k: 0,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Release time of the cycle about to run.
    pub fn release_ns(&self) -> u64 {
        self.origin_ns + self.next_k * self.period_ns
    }

    /// The cycle released at [`release_ns`](Self::release_ns) ended at `end_ns`: advance to the
    /// next release. Its deadline is the next period's start; ending exactly on it is on time.
    pub fn complete(&mut self, end_ns: u64) -> Completion {
        let deadline_ns = self.release_ns() + self.period_ns;
        let missed = end_ns > deadline_ns;
        let mut skipped_periods = 0;
        self.next_k += 1;
        if missed {
            // First period whose start is strictly after end_ns.
            let k = (end_ns - self.origin_ns) / self.period_ns + 1;
            skipped_periods = k - self.next_k;
            self.next_k = k;
        }
        Completion {
            missed,
            skipped_periods,
            next_release_ns: self.release_ns(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_cycles_release_every_period_from_the_origin() {
        let mut s = Schedule::new(1_000, 100);
        assert_eq!(s.release_ns(), 1_000);
        for k in 1..=5u64 {
            let c = s.complete(1_000 + (k - 1) * 100 + 40);
            assert!(!c.missed);
            assert_eq!(c.skipped_periods, 0);
            assert_eq!(c.next_release_ns, 1_000 + k * 100);
        }
        // Ending exactly at the deadline is on time.
        let c = s.complete(s.release_ns() + 100);
        assert!(!c.missed);
    }

    #[test]
    fn an_overrun_skips_the_begun_periods_instead_of_bursting() {
        let mut s = Schedule::new(0, 100);
        // Cycle 0 ends at 250: periods 1 (100) and 2 (200) have begun; next release is 300.
        let c = s.complete(250);
        assert_eq!(
            c,
            Completion {
                missed: true,
                skipped_periods: 2,
                next_release_ns: 300
            }
        );
        // Cycle 3 ends 1 ns after its deadline: period 4 (400) has begun, release 500.
        let c = s.complete(401);
        assert_eq!(
            (c.missed, c.skipped_periods, c.next_release_ns),
            (true, 1, 500)
        );
    }
}
