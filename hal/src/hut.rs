//! The DB21M's motor board: the Duckietown HUT v3, an ATtiny861 that emulates a PCA9685 at I2C
//! address 0x60 on `/dev/i2c-1` (Duckietown's wheels driver picks its `HATv3` for
//! `ROBOT_CONFIGURATION=DB21M`; the firmware answers 0x60, motors, and 0x40, LEDs).
//!
//! ## What goes where
//! | wheel | direction | PWM |
//! |---|---|---|
//! | left | PCA channels 10 (IN1) and 9 (IN2) | channel 8 |
//! | right | Jetson GPIO lines 38 (IN1, BOARD 33) and 200 (IN2, BOARD 31) | channel 13 |
//!
//! The HUT's MCU resets unless GPIO line 149 (BOARD 29) is held high: [`HutDrive::new`] drives
//! it high before anything else and keeps the line for its whole life.
//!
//! ## Bytes
//! Duty → PWM byte exactly as Duckietown's `DaguWheelsDriver` (§1.6): `pwm = 0` at or below the
//! dead zone, else `min(max, floor(|d|·(max−min) + min))`; the channel gets `ON = 0,
//! OFF = 16·pwm`. Direction levels as `hat_driver/motor.py` (§1.4): a PCA direction channel is
//! HIGH = `(ON 4096, OFF 0)`, LOW = `(0, 4096)`; FORWARD = (IN1 H, IN2 L), BACKWARD = (L, H),
//! RELEASE = (L, H) on the PCA-driven wheel and (H, H) on the GPIO-driven one, always with PWM 0.
//! A command writes direction first, then PWM, wheel by wheel, left then right; a stop writes
//! both PWMs first, then the RELEASE levels.
//!
//! Each channel is ONE SMBus I2C-block write of its four registers (`0x06 + 4·ch`, then ON_L,
//! ON_H, OFF_L, OFF_H): the HUT auto-increments, so a channel changes atomically (the Python
//! stack's four byte writes each trigger a firmware update and can leave a half-written duty),
//! and `i2c-stub` accepts the same transfer for the hardware-in-the-loop tests. The bus is an
//! [`I2cBus`]: on the robot [`crate::i2c::LinuxI2c`] (plain `i2cdev`, because
//! linux-embedded-hal's embedded-hal `I2c` allocates on every call).
//!
//! ## Faults
//! A failed write is retried up to `retries` times at once (within the cycle). A wheel whose
//! writes still fail gets one best-effort "PWM 0" so that a new direction can never run with an
//! old speed. Such a cycle is counted; after `fault_cycles` failed cycles in a row both wheels
//! are stopped (best effort) and [`Drive::set`] returns a [`HalError`], which the executor maps to
//! the hardware-fault exit. The HUT has no command watchdog of its own (§1.3: it holds the last
//! command forever), so every exit path must end in a stop; [`HutStop`] does that from any thread
//! on its own I2C file descriptor.
//!
//! ## The stop is latched
//! Once [`HutStop::stop_now`] has run (watchdog, signal, panic hook, fault), [`HutDrive::set`]
//! refuses every command with [`FaultKind::Stopped`] before touching the bus. A command and the
//! stop never interleave: `set` writes while holding the stop's gate, and the stop marks itself
//! tripped, then takes the gate (waiting at most [`GATE_WAIT`] for a command in flight to end)
//! and writes last. Should the loop be stuck inside a transaction past that wait, the stop
//! writes anyway rather than not at all, and the command, when its transaction returns, sees
//! the latch and writes the stop again after its own writes.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::time::{Duration, Instant};

use crate::encoders::WheelDirections;
use crate::gpio::OutputLine;
use crate::i2c::{I2cBus, channel_register, on_off_bytes};
use crate::{Drive, EmergencyStop, FaultKind, HalError, WheelDuty};

/// The motor board's I2C address.
pub const MOTOR_ADDRESS: u16 = 0x60;
pub const LEFT_PWM_CHANNEL: u8 = 8;
pub const LEFT_IN2_CHANNEL: u8 = 9;
pub const LEFT_IN1_CHANNEL: u8 = 10;
pub const RIGHT_PWM_CHANNEL: u8 = 13;

/// A direction channel driven HIGH, as Duckietown writes it (`setPWM(ch, 4096, 0)`).
pub const CHANNEL_HIGH: [u8; 4] = on_off_bytes(4096, 0);
/// A direction channel driven LOW (`setPWM(ch, 0, 4096)`).
pub const CHANNEL_LOW: [u8; 4] = on_off_bytes(0, 4096);

const DEVICE: &str = "HUT motor board";

/// `Adafruit_MotorHAT`'s direction of a motor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    Forward,
    Backward,
    Release,
}

impl Direction {
    /// (IN1, IN2) levels for a motor whose direction goes through PCA channels.
    pub const fn pca_levels(self) -> (bool, bool) {
        match self {
            Direction::Forward => (true, false),
            Direction::Backward | Direction::Release => (false, true),
        }
    }

    /// (IN1, IN2) levels for a motor whose direction goes through Jetson GPIO.
    pub const fn gpio_levels(self) -> (bool, bool) {
        match self {
            Direction::Forward => (true, false),
            Direction::Backward => (false, true),
            Direction::Release => (true, true),
        }
    }
}

/// Duckietown's duty → PWM byte mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PwmMapping {
    /// PWM byte of the smallest duty outside the dead zone.
    pub min: u8,
    /// PWM byte of |duty| = 1 (and the cap).
    pub max: u8,
    /// |duty| at or below this is RELEASE with PWM 0.
    pub deadzone: f32,
}

impl PwmMapping {
    /// `DaguWheelsDriver` (daffy): 60, 255, 0.01.
    pub const DUCKIETOWN: PwmMapping = PwmMapping {
        min: 60,
        max: 255,
        deadzone: 0.01,
    };

    /// Direction and PWM byte for `duty` (NaN is a stop).
    pub fn map(&self, duty: f32) -> (Direction, u8) {
        let mag = f64::from(duty.abs());
        if duty.is_nan() || mag <= f64::from(self.deadzone) {
            return (Direction::Release, 0);
        }
        let (lo, hi) = (f64::from(self.min), f64::from(self.max));
        let pwm = (mag * (hi - lo) + lo).floor().min(hi) as u8;
        let dir = if duty > 0.0 {
            Direction::Forward
        } else {
            Direction::Backward
        };
        (dir, pwm)
    }
}

/// The four register bytes of a PWM channel at `pwm`: ON 0, OFF 16·pwm.
pub const fn pwm_bytes(pwm: u8) -> [u8; 4] {
    on_off_bytes(0, pwm as u16 * 16)
}

const fn level_bytes(high: bool) -> [u8; 4] {
    if high { CHANNEL_HIGH } else { CHANNEL_LOW }
}

/// A stop's block writes, in order: both PWMs to 0 first (on the left wheel RELEASE has the
/// BACKWARD levels, which must never meet the old duty), then the left wheel's RELEASE levels.
/// The right wheel's RELEASE (both GPIO lines high) follows them. Shared by [`Drive::stop`] and
/// the emergency stop, so the two cannot drift apart.
const STOP_BLOCKS: [(u8, [u8; 4]); 4] = {
    let (in1, in2) = Direction::Release.pca_levels();
    [
        (LEFT_PWM_CHANNEL, pwm_bytes(0)),
        (RIGHT_PWM_CHANNEL, pwm_bytes(0)),
        (LEFT_IN1_CHANNEL, level_bytes(in1)),
        (LEFT_IN2_CHANNEL, level_bytes(in2)),
    ]
};

/// How the driver behaves; filled from `[hardware]` by the application.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HutParams {
    pub mapping: PwmMapping,
    /// Swap a wheel's forward direction (motor wired the other way round).
    pub invert_left: bool,
    pub invert_right: bool,
    /// Immediate retries of a failed write.
    pub retries: u32,
    /// Consecutive failed cycles before `set` reports a fault.
    pub fault_cycles: u32,
}

/// The right motor's direction lines.
#[derive(Clone)]
pub struct RightLines {
    pub in1: Arc<dyn OutputLine>,
    pub in2: Arc<dyn OutputLine>,
}

/// Counters of the motor board's bus traffic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusCounters {
    /// Successful writes (I2C block writes and GPIO sets).
    pub writes: u64,
    /// Failed attempts that were retried.
    pub retries: u64,
    /// Writes that still failed after their retries.
    pub failed_writes: u64,
    /// Cycles (calls to `set`) in which some write failed.
    pub failed_cycles: u64,
}

/// The HUT motor driver, generic over the bus so tests can record it.
pub struct HutDrive<B: I2cBus + 'static> {
    bus: B,
    right: RightLines,
    params: HutParams,
    directions: Arc<WheelDirections>,
    estop: Arc<HutStop<B>>,
    stats: BusCounters,
    failed_in_a_row: u32,
    last_errno: Option<i32>,
}

impl<B: I2cBus + 'static> HutDrive<B> {
    /// Drive the keep-alive line high, then command both motors to RELEASE with PWM 0 (what
    /// Duckietown's driver does at start). `bus` is the loop's; `stop_bus` is a second handle on
    /// the same device for the emergency stop, which then never contends with the loop.
    pub fn new(
        bus: B,
        stop_bus: B,
        right: RightLines,
        keepalive: Arc<dyn OutputLine>,
        params: HutParams,
    ) -> Result<Self, HalError> {
        keepalive.set_level(true).map_err(|e| {
            HalError::from_io(DEVICE, "cannot drive the HUT keep-alive line high", &e)
        })?;
        let estop = Arc::new(HutStop::new(stop_bus, right.clone(), keepalive));
        let mut drive = HutDrive {
            bus,
            right,
            params,
            directions: Arc::new(WheelDirections::default()),
            estop,
            stats: BusCounters::default(),
            failed_in_a_row: 0,
            last_errno: None,
        };
        drive.stop()?;
        Ok(drive)
    }

    /// The commanded wheel directions, for the encoders.
    pub fn directions(&self) -> Arc<WheelDirections> {
        Arc::clone(&self.directions)
    }

    /// The board's own counters (writes, retries, failures); [`Drive::stats`] sums them up for
    /// the executor's monitor.
    pub fn bus_stats(&self) -> BusCounters {
        self.stats
    }

    fn note_failure(&mut self, e: &io::Error) {
        self.last_errno = e.raw_os_error();
    }

    /// One write with up to `params.retries` immediate retries, counted in the stats.
    fn retrying(
        &mut self,
        mut write: impl FnMut(&mut B) -> Result<(), io::Error>,
    ) -> Result<(), io::Error> {
        let mut attempt = 0;
        loop {
            match write(&mut self.bus) {
                Ok(()) => {
                    self.stats.writes += 1;
                    return Ok(());
                }
                Err(e) if attempt < self.params.retries => {
                    self.note_failure(&e);
                    self.stats.retries += 1;
                    attempt += 1;
                }
                Err(e) => {
                    self.note_failure(&e);
                    self.stats.failed_writes += 1;
                    return Err(e);
                }
            }
        }
    }

    fn block(&mut self, ch: u8, data: [u8; 4]) -> Result<(), io::Error> {
        let reg = channel_register(ch);
        self.retrying(|bus| bus.write_block(reg, &data))
    }

    fn line(&mut self, right_in1: bool, high: bool) -> Result<(), io::Error> {
        let line = if right_in1 {
            Arc::clone(&self.right.in1)
        } else {
            Arc::clone(&self.right.in2)
        };
        self.retrying(|_| line.set_level(high))
    }

    /// An error once the emergency stop has tripped: a command checks it before each of its
    /// writes, so one stuck in a transaction when the stop comes writes nothing more after it.
    fn live(&self) -> Result<(), io::Error> {
        if self.estop.tripped() {
            Err(io::Error::from(io::ErrorKind::Interrupted))
        } else {
            Ok(())
        }
    }

    fn command_left(&mut self, dir: Direction, pwm: u8) -> Result<(), io::Error> {
        let (in1, in2) = dir.pca_levels();
        let result = self
            .block(LEFT_IN1_CHANNEL, level_bytes(in1))
            .and_then(|()| self.live())
            .and_then(|()| self.block(LEFT_IN2_CHANNEL, level_bytes(in2)))
            .and_then(|()| self.live())
            .and_then(|()| self.block(LEFT_PWM_CHANNEL, pwm_bytes(pwm)));
        if result.is_err() {
            let _ = self
                .bus
                .write_block(channel_register(LEFT_PWM_CHANNEL), &pwm_bytes(0));
        }
        result
    }

    fn command_right(&mut self, dir: Direction, pwm: u8) -> Result<(), io::Error> {
        let (in1, in2) = dir.gpio_levels();
        let result = self
            .live()
            .and_then(|()| self.line(true, in1))
            .and_then(|()| self.live())
            .and_then(|()| self.line(false, in2))
            .and_then(|()| self.live())
            .and_then(|()| self.block(RIGHT_PWM_CHANNEL, pwm_bytes(pwm)));
        if result.is_err() {
            let _ = self
                .bus
                .write_block(channel_register(RIGHT_PWM_CHANNEL), &pwm_bytes(0));
        }
        result
    }

    fn fault(&self, what: &'static str) -> HalError {
        HalError {
            kind: FaultKind::Io,
            device: DEVICE,
            what,
            errno: self.last_errno,
        }
    }
}

impl<B: I2cBus + 'static> Drive for HutDrive<B> {
    /// Budget: 6 block writes of 5 bytes plus 2 GPIO ioctls, ≈ 3.5 ms on a 100 kHz bus
    /// (≈ 1 ms at 400 kHz), more only when writes are retried; an uncontended lock. No
    /// allocation. Refused, writing nothing, once the emergency stop has tripped.
    fn set(&mut self, duty: WheelDuty) -> Result<(), HalError> {
        let estop = Arc::clone(&self.estop);
        let (left, right) = {
            let _gate = estop.gate();
            if estop.tripped() {
                return Err(stopped());
            }
            let m = self.params.mapping;
            self.directions.command(duty, m.deadzone);
            let flip = |invert: bool, d: f32| if invert { -d } else { d };
            let (ldir, lpwm) = m.map(flip(self.params.invert_left, duty.left));
            let (rdir, rpwm) = m.map(flip(self.params.invert_right, duty.right));
            let written = (
                self.command_left(ldir, lpwm),
                self.command_right(rdir, rpwm),
            );
            if estop.tripped() {
                // The stop tripped while this command was on the bus and, tired of waiting for
                // the gate, may have written before it: stop again, after it.
                estop.write_stop();
                return Err(stopped());
            }
            written
        };
        if left.is_ok() && right.is_ok() {
            self.failed_in_a_row = 0;
            return Ok(());
        }
        self.stats.failed_cycles += 1;
        self.failed_in_a_row += 1;
        tracing::warn!(
            failed_in_a_row = self.failed_in_a_row,
            limit = self.params.fault_cycles,
            errno = self.last_errno,
            "HUT motor board: a write failed after its retries; that wheel was set to PWM 0"
        );
        if self.failed_in_a_row >= self.params.fault_cycles {
            self.estop.stop_now();
            return Err(self.fault(
                "I2C/GPIO writes kept failing; motors commanded to stop (check the HUT, its \
                 cable and the keep-alive line)",
            ));
        }
        Ok(())
    }

    /// PWM 0 on both wheels first, then RELEASE (PWM first: on the left wheel RELEASE has the
    /// BACKWARD levels, which must never meet the old duty), each write retried; every write is
    /// attempted even if one fails, and any failure is an error at once. Allowed after the
    /// emergency stop: it only ever stops.
    fn stop(&mut self) -> Result<(), HalError> {
        let estop = Arc::clone(&self.estop);
        let _gate = estop.gate();
        let blocks = STOP_BLOCKS.map(|(ch, data)| self.block(ch, data));
        let (r1, r2) = Direction::Release.gpio_levels();
        let lines = [self.line(true, r1), self.line(false, r2)];
        if blocks.iter().chain(&lines).all(Result::is_ok) {
            return Ok(());
        }
        if blocks.iter().any(Result::is_err) {
            estop.reset_board();
            return Err(self.fault(
                "cannot command the motors to stop over I2C; the HUT's microcontroller is held \
                 in reset through its keep-alive line instead, which stops both motors",
            ));
        }
        Err(self.fault("cannot command the motors to stop"))
    }

    fn emergency_stop(&self) -> Arc<dyn EmergencyStop> {
        Arc::clone(&self.estop) as Arc<dyn EmergencyStop>
    }

    /// Every failed transaction (retried or not) is an I/O error for the monitor.
    fn stats(&self) -> crate::DriveStats {
        crate::DriveStats {
            io_errors: self.stats.retries + self.stats.failed_writes,
            retries: self.stats.retries,
        }
    }
}

/// Stops both motors from any thread, through its own bus handle (never the loop's) and the
/// shared direction lines (`&self` ioctls, no lock). Best effort: every channel is written even if
/// one fails, PWM first (PWM 0 is what stops a wheel), then the RELEASE levels.
///
/// When a motor write fails (the bus or the board's microcontroller is dead), the stop pulls
/// the keep-alive line low: it is the ATtiny861's RESET, which needs no bus. In reset the AVR's
/// pins are high-impedance (the TB6612 H-bridge's inputs have pull-downs, so PWM reads low:
/// brake), and when RESET rises again (this process ends and the line is released; the pin has
/// its own pull-up) the firmware starts from a zeroed register image, in which every channel's
/// ON and OFF counts are 0: PWM 0 on both motors. Either way the wheels stop.
pub struct HutStop<B: I2cBus> {
    bus: Mutex<B>,
    right: RightLines,
    /// The HUT microcontroller's RESET (high = run).
    keepalive: Arc<dyn OutputLine>,
    tripped: AtomicBool,
    /// Held by the drive for the length of each command, and by the stop while it writes.
    gate: Mutex<()>,
}

/// How long the stop waits for a command in flight (≈ 3.5 ms at 100 kHz) before writing anyway.
pub const GATE_WAIT: Duration = Duration::from_millis(50);

fn stopped() -> HalError {
    HalError {
        kind: FaultKind::Stopped,
        device: DEVICE,
        what: "the emergency stop has tripped; the command was refused",
        errno: None,
    }
}

impl<B: I2cBus> HutStop<B> {
    fn new(bus: B, right: RightLines, keepalive: Arc<dyn OutputLine>) -> HutStop<B> {
        HutStop {
            bus: Mutex::new(bus),
            right,
            keepalive,
            tripped: AtomicBool::new(false),
            gate: Mutex::new(()),
        }
    }

    /// Whether the stop has tripped (it never un-trips).
    pub fn tripped(&self) -> bool {
        self.tripped.load(Ordering::SeqCst)
    }

    fn gate(&self) -> MutexGuard<'_, ()> {
        self.gate.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The gate within [`GATE_WAIT`], or `None` (a command stuck in a transaction).
    fn gate_within_wait(&self) -> Option<MutexGuard<'_, ()>> {
        let until = Instant::now() + GATE_WAIT;
        loop {
            match self.gate.try_lock() {
                Ok(g) => return Some(g),
                Err(TryLockError::Poisoned(p)) => return Some(p.into_inner()),
                Err(TryLockError::WouldBlock) if Instant::now() < until => {
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(TryLockError::WouldBlock) => return None,
            }
        }
    }

    /// Trip the latch, wait for a command in flight to end, then write stop on every channel;
    /// the number of writes that failed.
    pub fn stop_counting_failures(&self) -> u32 {
        self.tripped.store(true, Ordering::SeqCst);
        let _gate = self.gate_within_wait();
        self.write_stop()
    }

    /// Write stop on every channel (PWM first), and hold the board in reset if a motor write
    /// failed; the number of writes that failed.
    fn write_stop(&self) -> u32 {
        let mut bus = self.bus.lock().unwrap_or_else(|p| p.into_inner());
        let (r1, r2) = Direction::Release.gpio_levels();
        let mut failed_blocks = 0;
        for (ch, data) in STOP_BLOCKS {
            failed_blocks += u32::from(bus.write_block(channel_register(ch), &data).is_err());
        }
        let mut failed = failed_blocks;
        failed += u32::from(self.right.in1.set_level(r1).is_err());
        failed += u32::from(self.right.in2.set_level(r2).is_err());
        if failed_blocks > 0 {
            self.reset_board();
        }
        failed
    }

    /// Hold the HUT's microcontroller in reset (keep-alive low): the stop that needs no bus.
    /// Nothing drives the motors until the line is released (see the type's doc).
    pub fn reset_board(&self) {
        // A failure here has no fallback left; the RELEASE levels are already written.
        let _ = self.keepalive.set_level(false);
    }
}

impl<B: I2cBus> EmergencyStop for HutStop<B> {
    fn stop_now(&self) {
        self.stop_counting_failures();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoders::Wheel;
    use crate::recording::{RecordingBus, RecordingLine, StallingBus, Tx, TxLog};

    const IN1: u32 = 38;
    const IN2: u32 = 200;
    const KEEP: u32 = 149;

    fn params() -> HutParams {
        HutParams {
            mapping: PwmMapping::DUCKIETOWN,
            invert_left: false,
            invert_right: false,
            retries: 2,
            fault_cycles: 3,
        }
    }

    struct Rig {
        log: TxLog,
        bus: RecordingBus,
        stop_bus: RecordingBus,
        drive: HutDrive<RecordingBus>,
    }

    fn rig(params: HutParams) -> Rig {
        let log = TxLog::default();
        let bus = RecordingBus::new(MOTOR_ADDRESS, &log);
        let stop_bus = RecordingBus::new(MOTOR_ADDRESS, &log);
        let right = RightLines {
            in1: RecordingLine::new(IN1, &log),
            in2: RecordingLine::new(IN2, &log),
        };
        let drive = HutDrive::new(
            bus.clone(),
            stop_bus.clone(),
            right,
            RecordingLine::new(KEEP, &log),
            params,
        )
        .unwrap();
        Rig {
            log,
            bus,
            stop_bus,
            drive,
        }
    }

    fn i2c(ch: u8, data: [u8; 4]) -> Tx {
        Tx::I2c {
            addr: MOTOR_ADDRESS,
            reg: channel_register(ch),
            data,
        }
    }

    /// A motor-board write spelled with its literal register, for the tests that pin the bytes
    /// independently of [`channel_register`].
    fn at_register(reg: u8, data: [u8; 4]) -> Tx {
        Tx::I2c {
            addr: 0x60,
            reg,
            data,
        }
    }

    fn gpio(line: u32, high: bool) -> Tx {
        Tx::Gpio { line, high }
    }

    const H: [u8; 4] = [0x00, 0x10, 0x00, 0x00];
    const L: [u8; 4] = [0x00, 0x00, 0x00, 0x10];

    /// The full, ordered traffic of one `set`.
    fn cycle(left: (Direction, u8), right: (Direction, u8)) -> Vec<Tx> {
        let (a, b) = left.0.pca_levels();
        let (c, d) = right.0.gpio_levels();
        vec![
            i2c(10, if a { H } else { L }),
            i2c(9, if b { H } else { L }),
            i2c(8, pwm_bytes(left.1)),
            gpio(IN1, c),
            gpio(IN2, d),
            i2c(13, pwm_bytes(right.1)),
        ]
    }

    /// The full, ordered traffic of a stop (the drive's and the emergency stop's): both PWMs
    /// to 0, then RELEASE.
    fn stop_traffic() -> Vec<Tx> {
        vec![
            i2c(8, pwm_bytes(0)),
            i2c(13, pwm_bytes(0)),
            i2c(10, L),
            i2c(9, H),
            gpio(IN1, true),
            gpio(IN2, true),
        ]
    }

    #[test]
    fn start_up_raises_keepalive_then_stops_both_motors_pwm_first() {
        let r = rig(params());
        let mut want = vec![gpio(KEEP, true)];
        want.extend(stop_traffic());
        assert_eq!(r.log.take(), want);
        // Exact bytes: PWM 0 on both, then left IN1 LOW, IN2 HIGH; right IN1 = IN2 = HIGH.
        assert_eq!(
            want[1..],
            [
                at_register(0x26, [0, 0, 0, 0]),
                at_register(0x3A, [0, 0, 0, 0]),
                at_register(0x2E, [0, 0, 0, 0x10]),
                at_register(0x2A, [0, 0x10, 0, 0]),
                gpio(38, true),
                gpio(200, true),
            ]
        );
    }

    #[test]
    fn after_the_emergency_stop_every_command_is_refused_before_the_bus() {
        let mut r = rig(params());
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        r.drive.emergency_stop().stop_now();
        r.log.take();
        let err = r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap_err();
        assert_eq!(err.kind, FaultKind::Stopped);
        assert_eq!(r.log.take(), vec![], "nothing written");
        r.drive.stop().unwrap();
        assert_eq!(r.log.take(), stop_traffic(), "stopping is still allowed");
    }

    #[test]
    fn a_stop_from_another_thread_is_the_last_traffic_and_no_command_follows_it() {
        for _ in 0..20 {
            let mut r = rig(params());
            let estop = r.drive.emergency_stop();
            r.log.take();
            let sent = Arc::new(std::sync::atomic::AtomicU32::new(0));
            let counted = Arc::clone(&sent);
            let loop_thread = std::thread::spawn(move || {
                while r.drive.set(WheelDuty::new(0.6, -0.6)).is_ok() {
                    counted.fetch_add(1, Ordering::SeqCst);
                }
                r
            });
            while sent.load(Ordering::SeqCst) < 3 {
                std::thread::yield_now();
            }
            estop.stop_now();
            let r = loop_thread.join().unwrap();
            let log = r.log.take();
            assert_eq!(log[log.len() - 6..], stop_traffic()[..], "the stop is last");
            // From the first stop on, no PWM but 0: a command on the bus when the stop tripped
            // wrote nothing more after its current transaction.
            let first_stop = (0..=log.len() - 6)
                .find(|&i| log[i..i + 6] == stop_traffic()[..])
                .unwrap();
            assert!(first_stop >= 6, "the loop was driving first");
            assert!(log[first_stop..].iter().all(|t| match t {
                Tx::I2c { reg, data, .. } if [0x26, 0x3A].contains(reg) => *data == pwm_bytes(0),
                _ => true,
            }));
        }
    }

    #[test]
    fn forward_reverse_and_stop_bytes() {
        let mut r = rig(params());
        r.log.take();
        // 0.5 → floor(0.5·195 + 60) = 157 → OFF = 2512 = 0x09D0.
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        assert_eq!(
            r.log.take(),
            vec![
                at_register(0x2E, [0, 0x10, 0, 0]),
                at_register(0x2A, [0, 0, 0, 0x10]),
                at_register(0x26, [0, 0, 0xD0, 0x09]),
                gpio(38, true),
                gpio(200, false),
                at_register(0x3A, [0, 0, 0xD0, 0x09]),
            ]
        );
        // Reverse, different speeds: left -0.3 → 118 (0x0760), right -1 → 255 (0x0FF0).
        r.drive.set(WheelDuty::new(-0.3, -1.0)).unwrap();
        assert_eq!(
            r.log.take(),
            vec![
                at_register(0x2E, [0, 0, 0, 0x10]),
                at_register(0x2A, [0, 0x10, 0, 0]),
                at_register(0x26, [0, 0, 0x60, 0x07]),
                gpio(38, false),
                gpio(200, true),
                at_register(0x3A, [0, 0, 0xF0, 0x0F]),
            ]
        );
        r.drive.stop().unwrap();
        assert_eq!(r.log.take(), stop_traffic());
    }

    #[test]
    fn every_direction_change_writes_direction_before_pwm() {
        let mut r = rig(params());
        let duties = [0.4, -0.4, 0.0, -0.7, 0.7, 0.0, 0.4];
        for &a in &duties {
            for &b in &duties {
                r.log.take();
                r.drive.set(WheelDuty::new(a, b)).unwrap();
                let m = PwmMapping::DUCKIETOWN;
                assert_eq!(r.log.take(), cycle(m.map(a), m.map(b)), "duty ({a}, {b})");
            }
        }
    }

    #[test]
    fn duty_to_pwm_edge_cases() {
        let m = PwmMapping::DUCKIETOWN;
        assert_eq!(m.map(0.0), (Direction::Release, 0));
        assert_eq!(m.map(0.01), (Direction::Release, 0), "at the dead zone");
        assert_eq!(m.map(-0.01), (Direction::Release, 0));
        // Just outside: floor(0.0101·195 + 60) = 61.
        assert_eq!(m.map(0.0101), (Direction::Forward, 61));
        assert_eq!(m.map(-0.0101), (Direction::Backward, 61));
        assert_eq!(m.map(1.0), (Direction::Forward, 255));
        assert_eq!(m.map(-1.0), (Direction::Backward, 255));
        // Saturation: out-of-range duties cap at max.
        assert_eq!(m.map(7.5), (Direction::Forward, 255));
        assert_eq!(m.map(f32::NEG_INFINITY), (Direction::Backward, 255));
        assert_eq!(m.map(f32::NAN), (Direction::Release, 0));
        assert_eq!(m.map(0.3), (Direction::Forward, 118));
        // A narrower mapping and dead zone.
        let n = PwmMapping {
            min: 100,
            max: 200,
            deadzone: 0.2,
        };
        assert_eq!(n.map(0.2), (Direction::Release, 0));
        assert_eq!(n.map(0.5), (Direction::Forward, 150));
        assert_eq!(n.map(0.999), (Direction::Forward, 199));
        // PWM 255 is OFF 4080, the largest value the firmware maps back to 255.
        assert_eq!(pwm_bytes(255), [0, 0, 0xF0, 0x0F]);
    }

    #[test]
    fn saturated_and_dead_zone_commands_on_the_bus() {
        let mut r = rig(params());
        r.log.take();
        // Raw duties outside [-1, 1] (the fields are public) saturate; inside the dead zone stop.
        r.drive
            .set(WheelDuty {
                left: 3.0,
                right: 0.005,
            })
            .unwrap();
        assert_eq!(
            r.log.take(),
            cycle((Direction::Forward, 255), (Direction::Release, 0))
        );
    }

    #[test]
    fn invert_flags_swap_one_wheel_and_not_its_encoder_sign() {
        let mut r = rig(HutParams {
            invert_right: true,
            ..params()
        });
        r.log.take();
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        assert_eq!(
            r.log.take(),
            cycle((Direction::Forward, 157), (Direction::Backward, 157))
        );
        // The encoders count "forward" for the right wheel: it drives the robot forward.
        assert_eq!(r.drive.directions().get(Wheel::Right), 1);
        r.drive.set(WheelDuty::new(-0.5, -0.5)).unwrap();
        assert_eq!(r.drive.directions().get(Wheel::Left), -1);
        assert_eq!(r.drive.directions().get(Wheel::Right), -1);
    }

    #[test]
    fn a_transient_failure_is_retried_and_counted() {
        let mut r = rig(params());
        r.log.take();
        r.bus.fail_next(2); // two failures, then success: within 2 retries
        r.drive.set(WheelDuty::new(0.5, 0.0)).unwrap();
        let log = r.log.take();
        assert_eq!(
            log[..3],
            [
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x2E
                },
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x2E
                },
                i2c(10, H),
            ]
        );
        assert_eq!(
            log[3..],
            cycle((Direction::Forward, 157), (Direction::Release, 0))[1..]
        );
        let s = r.drive.bus_stats();
        assert_eq!((s.retries, s.failed_writes, s.failed_cycles), (2, 0, 0));
    }

    #[test]
    fn a_wheel_whose_write_fails_gets_pwm_zero_and_the_cycle_is_counted() {
        let mut r = rig(params());
        r.drive.set(WheelDuty::new(0.8, 0.8)).unwrap();
        r.log.take();
        // IN1 of the left wheel fails 3 times (1 + 2 retries); the zero-PWM fallback goes through.
        r.bus.fail_next(3);
        r.drive.set(WheelDuty::new(-0.5, -0.5)).unwrap();
        let log = r.log.take();
        assert_eq!(
            log[..4],
            [
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x2E
                },
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x2E
                },
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x2E
                },
                i2c(8, pwm_bytes(0)),
            ]
        );
        // The right wheel is still commanded normally.
        assert_eq!(
            log[4..],
            cycle((Direction::Release, 0), (Direction::Backward, 157))[3..]
        );
        let s = r.drive.bus_stats();
        assert_eq!((s.retries, s.failed_writes, s.failed_cycles), (2, 1, 1));
        let monitor = Drive::stats(&r.drive);
        assert_eq!(
            (monitor.io_errors, monitor.retries),
            (3, 2),
            "3 failed attempts, 2 retried"
        );
        // The next good cycle resets the consecutive count.
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        assert_eq!(r.drive.failed_in_a_row, 0);
    }

    #[test]
    fn persistent_failure_stops_best_effort_and_is_a_fault() {
        let mut r = rig(params());
        r.log.take();
        r.bus.fail_next(u32::MAX);
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap();
        r.log.take();
        let err = r.drive.set(WheelDuty::new(0.5, 0.5)).unwrap_err();
        assert_eq!(err.kind, FaultKind::Io);
        assert_eq!(err.errno, Some(libc::EIO));
        assert_eq!(err.device, "HUT motor board");
        // The third failed cycle ends with the emergency stop on the stop bus, which works.
        let log = r.log.take();
        assert_eq!(log[log.len() - 6..], stop_traffic()[..]);
        assert_eq!(r.drive.bus_stats().failed_cycles, 3);
    }

    #[test]
    fn emergency_stop_writes_every_channel_even_when_some_fail() {
        let r = rig(params());
        r.log.take();
        let estop = r.drive.emergency_stop();
        // From another thread, while the loop owns the drive.
        std::thread::spawn(move || estop.stop_now()).join().unwrap();
        assert_eq!(r.log.take(), stop_traffic());
        // With the first two writes failing, the rest are still attempted.
        r.stop_bus.fail_next(2);
        assert_eq!(r.drive.estop.stop_counting_failures(), 2);
        assert_eq!(
            r.log.take(),
            vec![
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x26
                },
                Tx::I2cFailed {
                    addr: 0x60,
                    reg: 0x3A
                },
                i2c(10, L),
                i2c(9, H),
                gpio(IN1, true),
                gpio(IN2, true),
                gpio(KEEP, false),
            ],
            "a failed motor write ends with the board held in reset"
        );
    }

    #[test]
    fn with_the_bus_dead_every_stop_holds_the_board_in_reset() {
        let r = rig(params());
        r.log.take();
        r.stop_bus.fail_next(u32::MAX);
        r.drive.emergency_stop().stop_now();
        let log = r.log.take();
        assert_eq!(log.last(), Some(&gpio(KEEP, false)), "{log:?}");
        // The drive's own stop (the end of a run) does the same on its bus.
        let mut r = rig(params());
        r.log.take();
        r.bus.fail_next(u32::MAX);
        let err = r.drive.stop().unwrap_err();
        assert!(err.what.contains("held in reset"), "{}", err.what);
        assert_eq!(r.log.take().last(), Some(&gpio(KEEP, false)));
    }

    #[test]
    fn a_command_stuck_on_the_bus_past_the_stop_writes_the_stop_again_after_itself() {
        let log = TxLog::default();
        let (release, stalled) = std::sync::mpsc::channel();
        let bus = || RecordingBus::new(MOTOR_ADDRESS, &log);
        // Start-up's stop is 4 block writes; the first command's 2nd write then stalls.
        let mut drive = HutDrive::new(
            StallingBus::new(bus(), 6, stalled),
            StallingBus::never(bus()),
            RightLines {
                in1: RecordingLine::new(IN1, &log),
                in2: RecordingLine::new(IN2, &log),
            },
            RecordingLine::new(KEEP, &log),
            params(),
        )
        .unwrap();
        log.take();
        let estop = drive.emergency_stop();
        let loop_thread = std::thread::spawn(move || drive.set(WheelDuty::new(0.6, 0.6)));
        std::thread::sleep(Duration::from_millis(20));
        let t = Instant::now();
        estop.stop_now();
        assert!(
            t.elapsed() >= GATE_WAIT,
            "the stop waited for the command first"
        );
        release.send(()).unwrap();
        let err = loop_thread.join().unwrap().unwrap_err();
        assert_eq!(err.kind, FaultKind::Stopped);
        let log = log.take();
        assert_eq!(log[log.len() - 6..], stop_traffic()[..], "the stop is last");
    }

    #[test]
    fn a_failing_stop_is_an_error_at_once() {
        let mut r = rig(params());
        r.bus.fail_next(u32::MAX);
        assert!(r.drive.stop().is_err());
    }
}
