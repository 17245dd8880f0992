//! Wheel encoders: rising edges on two GPIO lines, counted on a thread, signed by the direction
//! the wheel was last commanded, read lock-free by the loop.
//!
//! The DB21M's Hall encoders give 135 rising edges per wheel turn and no direction signal
//! (`resolution: 135` in Duckietown's wheel-encoder driver config), so, like Duckietown's driver, each tick takes the sign of the
//! commanded direction. [`WheelDirections`] is the shared state: the motor driver stores the
//! sign of each wheel's command (after its dead zone, before the wiring inversion, so +1 always
//! means "this wheel drives the robot forward"), the counting thread reads it per edge. A command
//! inside the dead zone keeps the previous sign: a wheel still rolling after a stop keeps
//! counting the way it was going. A wheel pushed by hand against its last command counts the
//! wrong way; nothing can tell without a direction signal.

use std::io;
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI8, AtomicI64, Ordering};
use std::thread::JoinHandle;

use gpio_cdev::{Chip, EventRequestFlags, LineEventHandle, LineRequestFlags};

use crate::inject::{Helper, Injected};
use crate::{EncoderTicks, Encoders, FaultKind, HalError, WheelDuty};

/// The sign (+1/-1) of each wheel's last command outside the dead zone.
#[derive(Debug)]
pub struct WheelDirections {
    left: AtomicI8,
    right: AtomicI8,
}

impl Default for WheelDirections {
    fn default() -> Self {
        WheelDirections {
            left: AtomicI8::new(1),
            right: AtomicI8::new(1),
        }
    }
}

impl WheelDirections {
    /// Record a command: each wheel whose |duty| exceeds `deadzone` takes the duty's sign.
    pub fn command(&self, duty: WheelDuty, deadzone: f32) {
        for (d, slot) in [(duty.left, &self.left), (duty.right, &self.right)] {
            if d > deadzone {
                slot.store(1, Ordering::Relaxed);
            } else if d < -deadzone {
                slot.store(-1, Ordering::Relaxed);
            }
        }
    }

    pub fn get(&self, wheel: Wheel) -> i8 {
        match wheel {
            Wheel::Left => self.left.load(Ordering::Relaxed),
            Wheel::Right => self.right.load(Ordering::Relaxed),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wheel {
    Left,
    Right,
}

/// Signed cumulative ticks; written by the edge thread, read by the loop.
#[derive(Debug)]
pub struct TickCounter {
    directions: Arc<WheelDirections>,
    left: AtomicI64,
    right: AtomicI64,
}

impl TickCounter {
    pub fn new(directions: Arc<WheelDirections>) -> Self {
        TickCounter {
            directions,
            left: AtomicI64::new(0),
            right: AtomicI64::new(0),
        }
    }

    /// One rising edge of `wheel`'s encoder.
    pub fn edge(&self, wheel: Wheel) {
        let sign = i64::from(self.directions.get(wheel));
        match wheel {
            Wheel::Left => self.left.fetch_add(sign, Ordering::Relaxed),
            Wheel::Right => self.right.fetch_add(sign, Ordering::Relaxed),
        };
    }

    pub fn ticks(&self) -> EncoderTicks {
        EncoderTicks {
            left: self.left.load(Ordering::Relaxed),
            right: self.right.load(Ordering::Relaxed),
        }
    }
}

/// The encoders on a GPIO character device: one thread waits (poll, 100 ms timeout so it can
/// notice shutdown) for rising-edge events on both lines.
pub struct GpioEncoders {
    counter: Arc<TickCounter>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

const DEVICE: &str = "wheel encoders";

impl GpioEncoders {
    /// Request rising-edge events on `left_line` and `right_line` of `chip` and start counting.
    pub fn start(
        chip: &mut Chip,
        left_line: u32,
        right_line: u32,
        directions: Arc<WheelDirections>,
    ) -> Result<GpioEncoders, HalError> {
        let request = |chip: &mut Chip, offset: u32| -> Result<LineEventHandle, HalError> {
            chip.get_line(offset)
                .and_then(|l| {
                    l.events(
                        LineRequestFlags::INPUT,
                        EventRequestFlags::RISING_EDGE,
                        "ducklane-encoder",
                    )
                })
                .map_err(|_| {
                    HalError::new(
                        FaultKind::Io,
                        DEVICE,
                        "cannot request edge events on the encoder line (busy or missing?)",
                    )
                })
        };
        let handles = [request(chip, left_line)?, request(chip, right_line)?];
        let counter = Arc::new(TickCounter::new(directions));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let counter = Arc::clone(&counter);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("encoders".into())
                .spawn(move || {
                    crate::sched::start_helper("encoder");
                    count_edges(handles, &counter, &stop)
                })
                .map_err(|e| HalError::from_io(DEVICE, "cannot start the encoder thread", &e))?
        };
        Ok(GpioEncoders {
            counter,
            stop,
            thread: Some(thread),
        })
    }
}

/// Consecutive failed `poll` calls (other than EINTR) before the thread gives up; it waits
/// 10 ms after each, so a broken descriptor is not spun on.
const POLL_FAILURES: u32 = 50;

fn count_edges(mut handles: [LineEventHandle; 2], counter: &TickCounter, stop: &AtomicBool) {
    let wheels = [Wheel::Left, Wheel::Right];
    let mut injected = Injected::for_thread(Helper::Encoders);
    let mut failures = 0;
    while !stop.load(Ordering::Relaxed) {
        let mut fds = [
            libc::pollfd {
                fd: handles[0].as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: handles[1].as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: `fds` is a valid array of two pollfd for the duration of the call.
        let n = unsafe { libc::poll(fds.as_mut_ptr(), 2, 100) };
        if n < 0 && io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            failures += 1;
            if failures >= POLL_FAILURES {
                tracing::error!(
                    error = %io::Error::last_os_error(),
                    "encoder poll keeps failing; encoder counting stopped"
                );
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
            continue;
        }
        failures = 0;
        if n <= 0 {
            continue; // timeout or EINTR: check the stop flag
        }
        for i in 0..2 {
            if fds[i].revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
                // The line went away (chip removed): stop instead of spinning on the error.
                tracing::error!(line = i, "encoder line failed; encoder counting stopped");
                return;
            }
            if fds[i].revents & libc::POLLIN != 0 && handles[i].get_event().is_ok() {
                counter.edge(wheels[i]);
                injected.count();
            }
        }
    }
}

impl Encoders for GpioEncoders {
    fn ticks(&self) -> EncoderTicks {
        self.counter.ticks()
    }
}

impl Drop for GpioEncoders {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_take_the_sign_of_the_last_command_outside_the_dead_zone() {
        let dirs = Arc::new(WheelDirections::default());
        let c = TickCounter::new(Arc::clone(&dirs));
        // Before any command: forward.
        c.edge(Wheel::Left);
        assert_eq!(c.ticks(), EncoderTicks { left: 1, right: 0 });
        dirs.command(WheelDuty::new(-0.5, 0.3), 0.01);
        for _ in 0..3 {
            c.edge(Wheel::Left);
            c.edge(Wheel::Right);
        }
        assert_eq!(c.ticks(), EncoderTicks { left: -2, right: 3 });
        // A stop (dead zone) keeps the signs: the wheels may still be rolling that way.
        dirs.command(WheelDuty::new(0.005, -0.01), 0.01);
        c.edge(Wheel::Left);
        c.edge(Wheel::Right);
        assert_eq!(c.ticks(), EncoderTicks { left: -3, right: 4 });
        // Reversing the right wheel.
        dirs.command(WheelDuty::new(0.0, -0.2), 0.01);
        c.edge(Wheel::Right);
        c.edge(Wheel::Right);
        assert_eq!(c.ticks(), EncoderTicks { left: -3, right: 2 });
    }
}
