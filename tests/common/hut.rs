//! The real HUT motor driver over a recording bus, and what its traffic must look like after an
//! emergency stop (for the tests of the stop's latch).
#![allow(dead_code)] // each test crate compiles this module; not all of them call everything

use ducklane::hal::hut::{
    CHANNEL_HIGH, CHANNEL_LOW, HutDrive, HutParams, MOTOR_ADDRESS, PwmMapping, RightLines,
    pwm_bytes,
};
use ducklane::hal::i2c::{I2cBus, channel_register};
use ducklane::hal::recording::{RecordingLine, Tx, TxLog};

/// A HUT driver on `bus` (the loop's) and `stop_bus` (the emergency stop's), its GPIO lines
/// recorded into `log` too; started (so `log` begins with the start-up stop).
pub fn drive<B: I2cBus + 'static>(bus: B, stop_bus: B, log: &TxLog) -> HutDrive<B> {
    HutDrive::new(
        bus,
        stop_bus,
        RightLines {
            in1: RecordingLine::new(38, log),
            in2: RecordingLine::new(200, log),
        },
        RecordingLine::new(149, log),
        HutParams {
            mapping: PwmMapping::DUCKIETOWN,
            invert_left: false,
            invert_right: false,
            retries: 0,
            fault_cycles: 3,
        },
    )
    .expect("a recording bus always answers")
}

/// The ordered traffic of a stop: both PWMs to 0, then RELEASE.
pub fn stop_traffic() -> Vec<Tx> {
    let i2c = |ch, data| Tx::I2c {
        addr: MOTOR_ADDRESS,
        reg: channel_register(ch),
        data,
    };
    vec![
        i2c(8, pwm_bytes(0)),
        i2c(13, pwm_bytes(0)),
        i2c(10, CHANNEL_LOW),
        i2c(9, CHANNEL_HIGH),
        Tx::Gpio {
            line: 38,
            high: true,
        },
        Tx::Gpio {
            line: 200,
            high: true,
        },
    ]
}

/// Check `txs`: the loop drove first, the last transactions are a stop, and from the first stop
/// after start-up on, no PWM but 0 reached the bus (on the robot the process ends right after
/// the emergency stop, so nothing may follow it).
pub fn assert_the_stop_is_the_last_word(txs: &[Tx], what: &str) {
    let stop = stop_traffic();
    assert!(txs.len() > 12, "{what}: the loop drove first");
    assert_eq!(txs[txs.len() - 6..], stop[..], "{what}: the stop is last");
    let first = (6..txs.len() - 5)
        .find(|&i| txs[i..i + 6] == stop[..])
        .expect("a stop");
    let pwm = [channel_register(8), channel_register(13)];
    let late: Vec<&Tx> = txs[first..]
        .iter()
        .filter(|t| matches!(t, Tx::I2c { reg, data, .. } if pwm.contains(reg) && *data != pwm_bytes(0)))
        .collect();
    assert!(late.is_empty(), "{what}: commands after the stop: {late:?}");
}
