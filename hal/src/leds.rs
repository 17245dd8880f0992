//! The HUT's RGB LEDs: a second emulated PCA9685 at I2C address 0x40
//! (the HUT firmware's second I2C slave; the motors are the one at 0x60).
//!
//! Duckietown's `rgb_led.py` (daffy, since June 2023) lights logical LED `L` colour `c`
//! (R 0, G 1, B 2) by `setPWM(3·p + c, b << 4, 4095)` with physical index
//! `p = {0:0, 1:3, 2:1, 3:4, 4:2}[L]`; the firmware turns that register pair back into `b`.
//! Logical LEDs: 0 front-left, 1 rear-left, 2 top (not on a DB21M), 3 rear-right, 4 front-right.
//! The physical order is an open question (§ open questions 3): `ducklane hw leds` lights each
//! physical index in turn so it can be checked on the robot.
//!
//! A status change costs 15 block writes (≈ 9 ms at 100 kHz), so [`HutLeds::show`] writes only
//! when the status differs from what is shown, and the control loop never writes itself: it
//! publishes its status to a [`LedWorker`] (one atomic store), whose low-priority thread shows a
//! new status once it has held for a while ([`Hysteresis`]), so a line lost for one frame does
//! not flash the LEDs.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::i2c::{I2cBus, channel_register, on_off_bytes};
use crate::{FaultKind, HalError};

/// The LED board's I2C address.
pub const LED_ADDRESS: u16 = 0x40;
/// Logical LED → physical index (Duckietown daffy mapping).
pub const LOGICAL_TO_PHYSICAL: [u8; 5] = [0, 3, 1, 4, 2];
/// How many LED positions the firmware drives.
pub const LED_COUNT: usize = 5;

const DEVICE: &str = "HUT LEDs";

/// What the robot is doing, as the LEDs show it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Off,
    /// Following the lane: green.
    Driving,
    /// No line in sight, searching: amber.
    Searching,
    /// A fault stopped the robot: red.
    Fault,
}

impl Status {
    pub const ALL: [Status; 4] = [
        Status::Off,
        Status::Driving,
        Status::Searching,
        Status::Fault,
    ];

    /// The colour (R, G, B; 0..=255) of every LED for this status.
    pub const fn rgb(self) -> [u8; 3] {
        match self {
            Status::Off => [0, 0, 0],
            Status::Driving => [0, 160, 0],
            Status::Searching => [160, 90, 0],
            Status::Fault => [255, 0, 0],
        }
    }
}

impl Status {
    fn code(self) -> u8 {
        self as u8
    }

    fn from_code(code: u8) -> Status {
        Status::ALL
            .into_iter()
            .find(|s| s.code() == code)
            .unwrap_or(Status::Off)
    }

    /// Shown at once, without waiting out the hysteresis: the end of a run.
    fn is_final(self) -> bool {
        matches!(self, Status::Off | Status::Fault)
    }
}

/// Which status to show, sample by sample: a new one once it has been asked for `hold`
/// samples in a row ([`Status::Off`] and [`Status::Fault`] at once).
#[derive(Clone, Copy, Debug)]
pub struct Hysteresis {
    hold: u32,
    shown: Option<Status>,
    candidate: Status,
    held: u32,
}

impl Hysteresis {
    pub fn new(hold: u32) -> Hysteresis {
        Hysteresis {
            hold: hold.max(1),
            shown: None,
            candidate: Status::Off,
            held: 0,
        }
    }

    /// The status to show now that `asked` is asked for, if it changes.
    pub fn sample(&mut self, asked: Status) -> Option<Status> {
        if self.shown == Some(asked) {
            self.held = 0;
            return None;
        }
        if asked == self.candidate {
            self.held += 1;
        } else {
            (self.candidate, self.held) = (asked, 1);
        }
        if self.held >= self.hold || asked.is_final() {
            self.shown = Some(asked);
            self.held = 0;
            return Some(asked);
        }
        None
    }
}

/// The LEDs on a helper thread of their own, off the control loop: [`LedWorker::publish`] is one
/// atomic store; the thread samples it every `poll` and shows it through a [`Hysteresis`] of
/// `hold` samples. Write errors are ignored there: the LEDs are a courtesy and must never stop
/// the robot.
pub struct LedWorker {
    asked: Arc<AtomicU8>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl LedWorker {
    pub fn start<L: StatusLights + Send + 'static>(
        mut lights: L,
        poll: Duration,
        hold: u32,
    ) -> io::Result<LedWorker> {
        let asked = Arc::new(AtomicU8::new(Status::Off.code()));
        let stop = Arc::new(AtomicBool::new(false));
        let (a, st) = (Arc::clone(&asked), Arc::clone(&stop));
        let handle = std::thread::Builder::new()
            .name("leds".into())
            .spawn(move || {
                crate::sched::start_helper("leds");
                let mut hysteresis = Hysteresis::new(hold);
                while !st.load(Ordering::Acquire) {
                    if let Some(s) = hysteresis.sample(Status::from_code(a.load(Ordering::Relaxed)))
                    {
                        let _ = lights.show(s);
                    }
                    std::thread::sleep(poll);
                }
                let _ = lights.show(Status::from_code(a.load(Ordering::Acquire)));
            })?;
        Ok(LedWorker {
            asked,
            stop,
            handle: Some(handle),
        })
    }

    /// Ask for `status` (from the loop: no bus traffic, no allocation).
    pub fn publish(&self, status: Status) {
        self.asked.store(status.code(), Ordering::Relaxed);
    }

    /// Show `last` at once, then end the thread (the thread shows what is asked as it ends, and
    /// dropping the worker ends it).
    pub fn finish(self, last: Status) {
        self.asked.store(last.code(), Ordering::Release);
    }
}

impl Drop for LedWorker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The register bytes that make the firmware send brightness `b`: ON = 16·b, OFF = 4095.
pub const fn brightness_bytes(b: u8) -> [u8; 4] {
    on_off_bytes((b as u16) << 4, 4095)
}

/// Something that can show a [`Status`].
pub trait StatusLights {
    /// Show `status`. Writes only when it changes; no allocation.
    fn show(&mut self, status: Status) -> Result<(), HalError>;
}

/// The HUT's LEDs.
pub struct HutLeds<B: I2cBus> {
    bus: B,
    shown: Option<Status>,
}

impl<B: I2cBus> HutLeds<B> {
    pub fn new(bus: B) -> Self {
        HutLeds { bus, shown: None }
    }

    /// Set physical LED `p` (0..5) to `rgb`, bypassing the logical mapping (for `hw leds`).
    pub fn set_physical(&mut self, p: u8, rgb: [u8; 3]) -> Result<(), HalError> {
        self.shown = None;
        self.write_physical(p, rgb)
            .map_err(|e| HalError::from_io(DEVICE, "LED write failed", &e))
    }

    fn write_physical(&mut self, p: u8, rgb: [u8; 3]) -> io::Result<()> {
        for (c, b) in rgb.into_iter().enumerate() {
            self.bus
                .write_block(channel_register(3 * p + c as u8), &brightness_bytes(b))?;
        }
        Ok(())
    }

    /// Set logical LED `led` (0..5) to `rgb`.
    pub fn set_logical(&mut self, led: usize, rgb: [u8; 3]) -> Result<(), HalError> {
        let p = *LOGICAL_TO_PHYSICAL.get(led).ok_or(HalError::new(
            FaultKind::BadData,
            DEVICE,
            "no such logical LED",
        ))?;
        self.set_physical(p, rgb)
    }
}

impl<B: I2cBus> StatusLights for HutLeds<B> {
    fn show(&mut self, status: Status) -> Result<(), HalError> {
        if self.shown == Some(status) {
            return Ok(());
        }
        for p in LOGICAL_TO_PHYSICAL {
            self.write_physical(p, status.rgb())
                .map_err(|e| HalError::from_io(DEVICE, "LED write failed", &e))?;
        }
        self.shown = Some(status);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::{RecordingBus, Tx, TxLog};

    #[test]
    fn logical_led_goes_to_its_physical_channels() {
        let log = TxLog::default();
        let mut leds = HutLeds::new(RecordingBus::new(LED_ADDRESS, &log));
        // Logical 1 (rear-left) is physical 3: channels 9, 10, 11 → registers 0x2A, 0x2E, 0x32.
        leds.set_logical(1, [255, 16, 0]).unwrap();
        assert_eq!(
            log.take(),
            vec![
                Tx::I2c {
                    addr: 0x40,
                    reg: 0x2A,
                    data: [0xF0, 0x0F, 0xFF, 0x0F]
                },
                Tx::I2c {
                    addr: 0x40,
                    reg: 0x2E,
                    data: [0x00, 0x01, 0xFF, 0x0F]
                },
                Tx::I2c {
                    addr: 0x40,
                    reg: 0x32,
                    data: [0x00, 0x00, 0xFF, 0x0F]
                },
            ]
        );
        assert!(leds.set_logical(5, [1, 1, 1]).is_err());
    }

    #[test]
    fn status_writes_all_fifteen_channels_once_per_change() {
        let log = TxLog::default();
        let mut leds = HutLeds::new(RecordingBus::new(LED_ADDRESS, &log));
        leds.show(Status::Fault).unwrap();
        let txs = log.take();
        assert_eq!(txs.len(), 15);
        let mut regs: Vec<u8> = txs
            .iter()
            .map(|t| match t {
                Tx::I2c { reg, data, .. } => {
                    let red = (reg - 6) / 4 % 3 == 0;
                    assert_eq!(*data, brightness_bytes(if red { 255 } else { 0 }));
                    *reg
                }
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        regs.sort();
        assert_eq!(regs, (0..15).map(channel_register).collect::<Vec<_>>());
        // Same status again: nothing written. A new one: written.
        leds.show(Status::Fault).unwrap();
        assert!(log.take().is_empty());
        leds.show(Status::Driving).unwrap();
        assert_eq!(log.take().len(), 15);
    }

    #[test]
    fn a_new_status_shows_once_it_has_held_and_the_end_of_a_run_at_once() {
        let mut h = Hysteresis::new(3);
        let shown: Vec<Option<Status>> = [
            Status::Driving,
            Status::Driving,
            Status::Driving, // held 3 samples: shown
            Status::Searching,
            Status::Driving, // a one-frame loss of the line: nothing shown
            Status::Searching,
            Status::Searching,
            Status::Searching, // shown
            Status::Fault,     // at once
        ]
        .into_iter()
        .map(|s| h.sample(s))
        .collect();
        let mut want = vec![None; 9];
        want[2] = Some(Status::Driving);
        want[7] = Some(Status::Searching);
        want[8] = Some(Status::Fault);
        assert_eq!(shown, want);
    }

    /// Records what was shown.
    struct Shown(Arc<std::sync::Mutex<Vec<Status>>>);

    impl StatusLights for Shown {
        fn show(&mut self, status: Status) -> Result<(), HalError> {
            self.0.lock().unwrap().push(status);
            Ok(())
        }
    }

    #[test]
    fn the_worker_shows_a_held_status_and_the_last_one_when_finished() {
        let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
        let w = LedWorker::start(Shown(Arc::clone(&seen)), Duration::from_millis(1), 2).unwrap();
        w.publish(Status::Driving);
        let t = std::time::Instant::now();
        while !seen.lock().unwrap().contains(&Status::Driving) {
            assert!(t.elapsed() < Duration::from_secs(10), "never shown");
            std::thread::sleep(Duration::from_millis(1));
        }
        w.finish(Status::Fault);
        assert_eq!(seen.lock().unwrap().last(), Some(&Status::Fault));
    }

    #[test]
    fn a_failed_write_is_an_error_and_is_retried_by_the_next_show() {
        let log = TxLog::default();
        let bus = RecordingBus::new(LED_ADDRESS, &log);
        let mut leds = HutLeds::new(bus.clone());
        bus.fail_next(1);
        assert!(leds.show(Status::Searching).is_err());
        log.take();
        leds.show(Status::Searching).unwrap();
        assert_eq!(log.take().len(), 15);
    }
}
