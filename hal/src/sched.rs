//! Thread scheduling: the control loop's real-time primitives ([`set_fifo`], [`pin_to_cpu`]),
//! and how every other thread leaves what it inherited from the loop.
//!
//! The loop thread may run under `SCHED_FIFO`, pinned to one core (`[executor]` in the config),
//! and a Linux thread inherits its creator's policy, priority and CPU affinity. A helper started
//! from the loop thread would share the loop's core at the loop's priority. That covers the
//! capture thread restarted by `recover()`, and the watchdog and reporter started by a run.
//! Under `SCHED_FIFO`, equal priorities do not time-slice, which does harm both ways:
//! - a helper busy on the core delays the loop's wake-up;
//! - a loop stuck spinning starves the watchdog meant to catch exactly that.
//!
//! So the loop's real-time set-up calls [`remember_process_cpus`] before it pins its thread.
//! Every helper calls [`as_helper`] first: back under the normal scheduler, on the CPUs the
//! process had.

use std::io;
use std::sync::OnceLock;

/// The CPUs the process could use before the loop thread was pinned.
static PROCESS_CPUS: OnceLock<libc::cpu_set_t> = OnceLock::new();

/// The core the loop thread is pinned to (-1: not pinned).
static LOOP_CPU: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(-1);

/// Record that the loop thread runs on `cpu` alone (for [`leave_loop_cpu`]).
pub fn remember_loop_cpu(cpu: u32) {
    LOOP_CPU.store(cpu as i32, std::sync::atomic::Ordering::Relaxed);
}

/// Take the loop's core out of the calling thread's CPUs, when the loop is pinned and others
/// remain: for helpers whose work comes in bursts (the live view's encoding), which the normal
/// scheduler would otherwise place on the loop's core, idle between cycles, where a burst that
/// just woke delays the loop's own wake-up.
pub fn leave_loop_cpu() -> io::Result<()> {
    let cpu = LOOP_CPU.load(std::sync::atomic::Ordering::Relaxed);
    if cpu < 0 || cpu as usize >= libc::CPU_SETSIZE as usize {
        return Ok(());
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; the calls read and write only `set`, and
    // the bit index is within CPU_SETSIZE (checked above); 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(io::Error::last_os_error());
        }
        if !libc::CPU_ISSET(cpu as usize, &set) || libc::CPU_COUNT(&set) < 2 {
            return Ok(());
        }
        libc::CPU_CLR(cpu as usize, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Record the calling thread's CPU affinity as the process's, once (later calls keep the
/// first). Call it before pinning the thread.
pub fn remember_process_cpus() {
    if PROCESS_CPUS.get().is_some() {
        return;
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; sched_getaffinity writes at most its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: as above; 0 is the calling thread.
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } == 0
    {
        let _ = PROCESS_CPUS.set(set);
    }
}

/// Put the calling thread under the normal scheduler (`SCHED_OTHER`), on the CPUs recorded by
/// [`remember_process_cpus`] (if nothing was recorded, nothing was pinned, and the affinity it
/// inherited is the process's). Leaving a real-time policy needs no privilege.
pub fn as_helper() -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_self is valid for the calling thread; `param` is a valid struct.
    let rc =
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
    if rc != 0 {
        return Err(io::Error::from_raw_os_error(rc));
    }
    if let Some(set) = PROCESS_CPUS.get() {
        // SAFETY: `set` is a valid cpu_set_t; 0 is the calling thread.
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) } != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Put the calling thread under `SCHED_FIFO` at `priority` (needs `CAP_SYS_NICE` or an
/// `RLIMIT_RTPRIO` at least that high).
pub fn set_fifo(priority: u8) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pthread_self is always valid for the calling thread; `param` is a valid struct.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(io::Error::from_raw_os_error(rc));
    }
    Ok(())
}

/// Let the calling thread run on `cpu` only.
pub fn pin_to_cpu(cpu: u32) -> io::Result<()> {
    if cpu as usize >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::from_raw_os_error(libc::EINVAL));
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes within it (bounds checked
    // above); sched_setaffinity(0, ..) applies to the calling thread and reads only `set`.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu as usize, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// [`as_helper`] for a helper thread at its start: a refusal is logged, and the thread runs on
/// as it inherited.
pub fn start_helper(name: &str) {
    if let Err(e) = as_helper() {
        tracing::warn!("{name} thread: could not leave the loop's scheduling ({e})");
    }
}

/// Lower the calling thread's weight under the normal scheduler to `nice` (1..=19; Linux
/// keeps a nice value per thread). For helpers whose work is bulk (the live view's encoding):
/// when the loop runs under the normal scheduler too, a wake-up of the loop preempts them
/// sooner. Raising the weight back needs privilege; lowering it does not.
pub fn set_nice(nice: i32) -> io::Result<()> {
    // SAFETY: gettid has no preconditions; setpriority on our own thread id.
    let rc = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice)
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The calling thread's policy and priority, and the CPUs it may run on (none if the kernel
/// refuses to say).
pub fn current() -> (i32, i32, Vec<usize>) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain queries of the calling thread into valid out-parameters.
    let cpus = unsafe {
        libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param);
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set);
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    };
    (policy, param.sched_priority, cpus)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Make the calling thread `SCHED_FIFO` 10 and pin it to CPU 0, as the loop thread on the
    /// robot; false if that is refused.
    fn as_loop_thread() -> bool {
        remember_process_cpus();
        set_fifo(10).is_ok() && pin_to_cpu(0).is_ok()
    }

    #[test]
    fn a_helper_started_by_a_real_time_loop_leaves_its_core_and_priority() {
        let process_cpus = current().2;
        std::thread::spawn(move || {
            if !as_loop_thread() {
                // Without CAP_SYS_NICE there is no real-time loop to inherit from.
                eprintln!("SCHED_FIFO refused here: nothing inherited to undo");
                return;
            }
            let inherited = std::thread::spawn(current).join().unwrap();
            assert_eq!(
                inherited,
                (libc::SCHED_FIFO, 10, vec![0]),
                "Linux threads inherit the creator's scheduling"
            );
            let helper = std::thread::spawn(|| {
                as_helper().unwrap();
                current()
            })
            .join()
            .unwrap();
            assert_eq!(helper, (libc::SCHED_OTHER, 0, process_cpus));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_bursty_helper_leaves_the_loops_core_and_keeps_the_others() {
        std::thread::spawn(|| {
            let cpus = current().2;
            if cpus.len() < 2 {
                return; // one CPU: nothing to leave it for
            }
            remember_loop_cpu(cpus[0] as u32);
            leave_loop_cpu().unwrap();
            assert_eq!(current().2, cpus[1..]);
            set_nice(10).unwrap();
            // SAFETY: getpriority of our own thread id.
            let nice = unsafe {
                libc::getpriority(libc::PRIO_PROCESS, libc::syscall(libc::SYS_gettid) as u32)
            };
            assert_eq!(nice, 10);
            LOOP_CPU.store(-1, std::sync::atomic::Ordering::Relaxed);
        })
        .join()
        .unwrap();
    }
}
