//! Real-time tuning of the loop thread on the robot: CPU affinity, `SCHED_FIFO` priority and
//! `mlockall`, each optional (from `[executor]`). None of them is required for correctness, so a
//! refusal (no `CAP_SYS_NICE`, a low `RLIMIT_MEMLOCK`, a core that does not exist) is a clear
//! warning saying what to change, and the loop carries on without it.

use crate::config::ExecutorConfig;
use crate::hal::sched;

/// What was asked and what was applied.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RealtimeStatus {
    /// The loop thread runs under `SCHED_FIFO` at this priority.
    pub fifo_priority: Option<u8>,
    /// All current and future pages are locked in RAM.
    pub memory_locked: bool,
    /// The loop thread is pinned to this core.
    pub cpu_core: Option<u32>,
    /// One message per setting that was asked for and refused.
    pub warnings: Vec<String>,
}

fn errno_text() -> (std::io::Error, Option<i32>) {
    let e = std::io::Error::last_os_error();
    let code = e.raw_os_error();
    (e, code)
}

/// Apply the configured settings to the *calling* thread (affinity, scheduler) and the process
/// (memory lock). Runs once at start-up, before the loop; logs a warning per refusal.
pub fn apply(cfg: &ExecutorConfig) -> RealtimeStatus {
    let mut status = RealtimeStatus::default();
    // Before pinning: what the helper threads go back to (`hal::sched`).
    sched::remember_process_cpus();
    if cfg.cpu_core >= 0 {
        let core = cfg.cpu_core as u32;
        match sched::pin_to_cpu(core) {
            Ok(()) => {
                sched::remember_loop_cpu(core);
                status.cpu_core = Some(core);
            }
            Err(e) => status.warnings.push(format!(
                "executor.cpu_core = {core} not applied: {e}; this machine has {} CPUs \
                 (0..={}). The loop runs unpinned; set cpu_core to an existing core or -1.",
                online_cpus(),
                online_cpus().saturating_sub(1)
            )),
        }
    }
    if cfg.realtime_priority > 0 {
        let prio = cfg.realtime_priority;
        match sched::set_fifo(prio) {
            Ok(()) => status.fifo_priority = Some(prio),
            Err(e) => status.warnings.push(format!(
                "executor.realtime_priority = {prio} (SCHED_FIFO) not applied: {e}. The loop runs \
                 under the normal scheduler. Grant CAP_SYS_NICE (`setcap cap_sys_nice+ep \
                 ducklane`), raise RLIMIT_RTPRIO (`ulimit -r 99`, systemd LimitRTPRIO=99) or set \
                 realtime_priority = 0."
            )),
        }
    }
    if cfg.lock_memory {
        // SAFETY: mlockall takes only flags and touches no Rust-visible memory.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            status.memory_locked = true;
        } else {
            let (e, _) = errno_text();
            status.warnings.push(format!(
                "executor.lock_memory = true not applied: mlockall failed: {e}. Pages may be \
                 swapped out or faulted in during the loop. Grant CAP_IPC_LOCK, raise \
                 RLIMIT_MEMLOCK (`ulimit -l unlimited`, systemd LimitMEMLOCK=infinity) or set \
                 lock_memory = false."
            ));
        }
    }
    for w in &status.warnings {
        tracing::warn!("{w}");
    }
    status
}

/// The watchdog thread's scheduling, at its start: a helper's (`hal::sched::as_helper`: off the
/// loop's core), and when the loop runs under `SCHED_FIFO` at `p`, `SCHED_FIFO` at `p + 1`
/// (at most 99). A loop stuck spinning at its priority would otherwise starve a watchdog at the
/// same priority: `SCHED_FIFO` does not time-slice equals, and RT throttling holds back every
/// real-time thread of that core alike.
pub fn schedule_watchdog(loop_fifo: Option<u8>) {
    sched::start_helper("watchdog");
    if let Some(p) = loop_fifo {
        let prio = p.saturating_add(1).min(99);
        if let Err(e) = sched::set_fifo(prio) {
            tracing::warn!(
                "watchdog thread: SCHED_FIFO {prio} not applied ({e}); it runs under the normal scheduler"
            );
        }
    }
}

fn online_cpus() -> u32 {
    // SAFETY: sysconf has no memory-safety preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n < 1 { 1 } else { n as u32 }
}

/// The CPU the calling thread may run on, if it is pinned to exactly one (for tests and reports).
pub fn pinned_core() -> Option<u32> {
    match sched::current().2[..] {
        [cpu] => Some(cpu as u32),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn cfg(edit: impl FnOnce(&mut ExecutorConfig)) -> ExecutorConfig {
        let mut c = Config::default().executor;
        edit(&mut c);
        c
    }

    #[test]
    fn defaults_change_nothing() {
        assert_eq!(
            apply(&Config::default().executor),
            RealtimeStatus::default()
        );
    }

    #[test]
    fn pinning_to_an_existing_core_is_applied_and_a_missing_core_is_a_warning() {
        // In a fresh thread so the test runner's threads keep their affinity.
        std::thread::spawn(|| {
            let s = apply(&cfg(|c| c.cpu_core = 0));
            assert_eq!(s.cpu_core, Some(0));
            assert!(s.warnings.is_empty(), "{:?}", s.warnings);
            assert_eq!(pinned_core(), Some(0));

            let s = apply(&cfg(|c| c.cpu_core = 255));
            assert_eq!(s.cpu_core, None);
            assert_eq!(s.warnings.len(), 1);
            assert!(
                s.warnings[0].starts_with("executor.cpu_core = 255 not applied:"),
                "{}",
                s.warnings[0]
            );
            assert_eq!(
                pinned_core(),
                Some(0),
                "a refused setting leaves the thread as it was"
            );
        })
        .join()
        .unwrap();
    }

    #[test]
    fn the_watchdog_outranks_a_pinned_real_time_loop_and_is_not_pinned_with_it() {
        let process_cpus = sched::current().2;
        std::thread::spawn(move || {
            let s = apply(&cfg(|c| {
                c.realtime_priority = 10;
                c.cpu_core = 0;
            }));
            let Some(p) = s.fifo_priority else {
                assert!(s.warnings[0].contains("CAP_SYS_NICE"), "{:?}", s.warnings);
                return;
            };
            let watchdog = std::thread::spawn(move || {
                schedule_watchdog(Some(p));
                sched::current()
            })
            .join()
            .unwrap();
            assert_eq!(watchdog, (libc::SCHED_FIFO, 11, process_cpus));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn fifo_priority_is_applied_or_explained() {
        std::thread::spawn(|| {
            let s = apply(&cfg(|c| c.realtime_priority = 10));
            match s.fifo_priority {
                Some(p) => {
                    assert_eq!(p, 10);
                    let (policy, priority, _) = sched::current();
                    assert_eq!((policy, priority), (libc::SCHED_FIFO, 10));
                }
                None => assert!(s.warnings[0].contains("CAP_SYS_NICE"), "{:?}", s.warnings),
            }
        })
        .join()
        .unwrap();
    }
}
