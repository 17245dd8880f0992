//! Safety outside the loop: the watchdog thread, the SIGINT/SIGTERM handler and the panic hook.
//! Each of them stops the wheels through the drive's [`EmergencyStop`] handle, which does not
//! go through the loop (the loop may be what is stuck).
//!
//! ## The watchdog runs on the wall clock, always
//! Its job is to notice that the loop *thread* stopped making progress: a driver call that hangs,
//! a livelock, a priority inversion. A stuck thread also stops virtual time (in simulation the
//! loop is what advances it), so a watchdog measuring virtual time could never fire. It therefore
//! reads `CLOCK_MONOTONIC` ([`MonotonicClock`]) even when the loop runs on a virtual clock. In
//! simulation, where a cycle may legitimately take longer in wall time than its virtual period
//! (a debug build rendering the camera), the integrator turns it off
//! ([`WatchdogMode::Off`](super::WatchdogMode)); a stuck simulation is caught by its caller's
//! timeout instead. Tests that run on a virtual clock but want the watchdog (a camera that hangs)
//! turn it on explicitly, with a limit generous enough for a loaded CI machine.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::Duration;

use ducklane_hal::{Clock, EmergencyStop, MonotonicClock};

use super::monitor::Monitor;
use super::realtime;

/// What ends the process: `std::process::exit` on the robot, something observable in tests.
pub type ExitAction = Arc<dyn Fn(i32) + Send + Sync>;

/// The real exit: `std::process::exit(code)`.
pub fn process_exit() -> ExitAction {
    Arc::new(|code| std::process::exit(code))
}

/// The latest monitor snapshot, shared with the reporter, watchdog and panic hook. The loop only
/// ever `try_lock`s it (and skips publishing when it is busy), so it never blocks on a reader.
pub type SnapshotSlot = Arc<Mutex<Monitor>>;

/// The copy of the snapshot if it can be had without waiting (the panic hook may run while the
/// loop thread holds the lock).
pub(crate) fn try_read(slot: &SnapshotSlot) -> Option<Monitor> {
    match slot.try_lock() {
        Ok(g) => Some(*g),
        Err(std::sync::TryLockError::Poisoned(p)) => Some(*p.into_inner()),
        Err(std::sync::TryLockError::WouldBlock) => None,
    }
}

/// Proof of life from the loop, read by the watchdog.
#[derive(Debug, Default)]
pub struct Heartbeat {
    /// Wall time ([`MonotonicClock`]) of the last completed cycle \[ns\].
    last_beat_ns: AtomicU64,
    /// The watchdog fired: the loop must not command the wheels again.
    tripped: AtomicBool,
    /// The run is over: helper threads end.
    done: AtomicBool,
    /// The loop stopped the wheels and is reopening a device (which may take seconds): the
    /// watchdog has nothing to protect until it resumes.
    paused: AtomicBool,
}

impl Heartbeat {
    /// A cycle completed. Budget: one `clock_gettime` and one atomic store.
    pub fn beat(&self) {
        self.last_beat_ns
            .store(MonotonicClock.now_ns(), Ordering::Release);
    }

    /// The wheels are stopped and the loop is recovering a device: suspend the watchdog.
    pub(crate) fn pause(&self) {
        self.paused.store(true, Ordering::Release);
    }

    /// Recovery is over: count time from now again.
    pub(crate) fn resume(&self) {
        self.beat();
        self.paused.store(false, Ordering::Release);
    }

    pub fn tripped(&self) -> bool {
        self.tripped.load(Ordering::Acquire)
    }

    /// A new run begins: helper threads may run again (a tripped watchdog stays tripped).
    pub(crate) fn restart(&self) {
        self.done.store(false, Ordering::Release);
    }

    pub(crate) fn finish(&self) {
        self.done.store(true, Ordering::Release);
    }

    fn is_done(&self) -> bool {
        self.done.load(Ordering::Acquire)
    }
}

/// A helper thread that ends when its [`Heartbeat`] says the run is done; joined on drop, so even
/// a panic unwinding out of the loop (in tests) cannot leave a watchdog behind to fire later.
pub(crate) struct Helper {
    heartbeat: Arc<Heartbeat>,
    handle: Option<JoinHandle<()>>,
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.heartbeat.finish();
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

/// Start the watchdog: if no cycle completes within `limit` of wall time, stop the wheels, log,
/// and call `exit(exit::WATCHDOG)`. It polls four times per limit, so it fires between `limit`
/// and 1.25·`limit` (plus scheduling delay) after the last completed cycle, never before.
/// `loop_fifo` is the loop's `SCHED_FIFO` priority, if it has one
/// ([`realtime::schedule_watchdog`]).
pub(crate) fn spawn_watchdog(
    heartbeat: Arc<Heartbeat>,
    estop: Arc<dyn EmergencyStop>,
    limit: Duration,
    snapshot: SnapshotSlot,
    exit: ExitAction,
    loop_fifo: Option<u8>,
) -> Helper {
    heartbeat.beat();
    let hb = Arc::clone(&heartbeat);
    let poll = (limit / 4).max(Duration::from_millis(1));
    let limit_ns = limit.as_nanos() as u64;
    let handle = thread::Builder::new()
        .name("ducklane-watchdog".into())
        .spawn(move || {
            realtime::schedule_watchdog(loop_fifo);
            while !hb.is_done() {
                thread::park_timeout(poll);
                let since_ns = MonotonicClock
                    .now_ns()
                    .saturating_sub(hb.last_beat_ns.load(Ordering::Acquire));
                if hb.is_done() || hb.paused.load(Ordering::Acquire) || since_ns <= limit_ns {
                    continue;
                }
                // Motors first, explanation second.
                hb.tripped.store(true, Ordering::Release);
                estop.stop_now();
                tracing::error!(
                    "watchdog: no control cycle completed for {:.1} ms (limit {:.1} ms); \
                     motors stopped, exiting with code {}. Last state: {}",
                    since_ns as f64 / 1e6,
                    limit_ns as f64 / 1e6,
                    crate::exit::WATCHDOG,
                    try_read(&snapshot).map_or_else(|| "unavailable".into(), |m| m.one_line())
                );
                exit(crate::exit::WATCHDOG);
                return;
            }
        })
        .expect("spawn the watchdog thread");
    Helper {
        heartbeat,
        handle: Some(handle),
    }
}

/// Start the reporter: one `tracing` line from the snapshot every `interval` of wall time (also
/// in simulation: the summary is for the person watching, who lives in wall time).
pub(crate) fn spawn_reporter(
    heartbeat: Arc<Heartbeat>,
    interval: Duration,
    snapshot: SnapshotSlot,
) -> Helper {
    let hb = Arc::clone(&heartbeat);
    let handle = thread::Builder::new()
        .name("ducklane-reporter".into())
        .spawn(move || {
            crate::hal::sched::start_helper("reporter");
            let mut next = std::time::Instant::now() + interval;
            while !hb.is_done() {
                thread::park_timeout(next.saturating_duration_since(std::time::Instant::now()));
                if hb.is_done() {
                    break;
                }
                if std::time::Instant::now() < next {
                    continue; // a spurious wake-up
                }
                next += interval;
                // Copy out under the lock, format outside it.
                let m = *snapshot.lock().unwrap_or_else(|p| p.into_inner());
                tracing::info!("executor: {}", m.one_line());
            }
        })
        .expect("spawn the reporter thread");
    Helper {
        heartbeat,
        handle: Some(handle),
    }
}

/// The signals that end a run the orderly way (stop the wheels, report, exit 0): SIGINT and
/// SIGTERM, and SIGHUP (the SSH session of `sudo ./ducklane run` dropped) and SIGQUIT, whose
/// default actions would end the process with the wheels turning.
pub const STOP_SIGNALS: [libc::c_int; 4] =
    [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGQUIT];

/// Keeps the [`STOP_SIGNALS`] handlers registered; unregisters them on drop. (After that the
/// signals are caught and ignored rather than restored to their default action, a limitation of
/// `signal-hook`; by then the process is about to exit anyway.)
pub struct SignalGuard {
    ids: Vec<signal_hook::SigId>,
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        for &id in &self.ids {
            signal_hook::low_level::unregister(id);
        }
    }
}

/// Each of [`STOP_SIGNALS`] sets `stop`. The handler does nothing else (it must be
/// async-signal-safe); the loop sees the flag at the start of its next cycle, stops the wheels
/// and reports. If the loop is stuck instead, the watchdog stops the wheels.
pub fn install_signal_handlers(stop: &Arc<AtomicBool>) -> std::io::Result<SignalGuard> {
    let mut guard = SignalGuard {
        ids: Vec::with_capacity(STOP_SIGNALS.len()),
    };
    for sig in STOP_SIGNALS {
        // On an error the guard unregisters what was registered.
        guard
            .ids
            .push(signal_hook::flag::register(sig, Arc::clone(stop))?);
    }
    Ok(guard)
}

/// Puts back the panic hook that was installed before [`install_panic_hook`] when dropped, so a
/// process that runs several executors (tests, a batch of simulations) does not chain hooks that
/// stop drives which no longer exist.
pub struct PanicHookGuard {
    previous: Option<Arc<Hook>>,
}

type Hook = Box<dyn Fn(&std::panic::PanicHookInfo<'_>) + Sync + Send + 'static>;

impl Drop for PanicHookGuard {
    fn drop(&mut self) {
        if let Some(previous) = self.previous.take() {
            std::panic::set_hook(Box::new(move |info| previous(info)));
        }
    }
}

/// On a panic in any thread: stop the wheels, print the panic message (through the hook that was
/// installed before), print the last monitor snapshot, then `exit(exit::PANIC)`. With the
/// release profile's `panic = "abort"` nothing unwinds, so the hook is the only place a panic can
/// be turned into a stop; in tests (which unwind) `exit` can be an observer that returns.
pub fn install_panic_hook(
    estop: Arc<dyn EmergencyStop>,
    snapshot: SnapshotSlot,
    exit: ExitAction,
) -> PanicHookGuard {
    let previous: Arc<Hook> = Arc::new(std::panic::take_hook());
    let chained = Arc::clone(&previous);
    std::panic::set_hook(Box::new(move |info| {
        estop.stop_now();
        chained(info);
        match try_read(&snapshot) {
            Some(m) => eprintln!(
                "ducklane: motors stopped after a panic; last state: {}",
                m.one_line()
            ),
            None => eprintln!("ducklane: motors stopped after a panic"),
        }
        exit(crate::exit::PANIC);
    }));
    PanicHookGuard {
        previous: Some(previous),
    }
}
