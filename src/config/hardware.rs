//! `[hardware]`: the DB21M's buses, addresses, GPIO lines and fault policy.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Validator;

/// Where the GPIO lines (right-motor direction, keep-alive, encoders) go.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub enum GpioBackend {
    /// The GPIO character device (`hardware.gpio_chip`): the robot.
    Cdev,
    /// Line levels written to a file, for hardware-in-the-loop tests in a VM without GPIO.
    /// Never chosen silently: only by this setting.
    File(PathBuf),
}

impl From<GpioBackend> for String {
    fn from(b: GpioBackend) -> String {
        match b {
            GpioBackend::Cdev => "cdev".into(),
            GpioBackend::File(path) => format!("file:{}", path.display()),
        }
    }
}

impl TryFrom<String> for GpioBackend {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        if s == "cdev" {
            Ok(GpioBackend::Cdev)
        } else if let Some(path) = s.strip_prefix("file:").filter(|p| !p.is_empty()) {
            Ok(GpioBackend::File(PathBuf::from(path)))
        } else {
            Err(format!(
                "unknown GPIO backend {s:?}; allowed: \"cdev\" or \"file:PATH\""
            ))
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HardwareConfig {
    pub i2c_bus: PathBuf,
    pub motor_address: u16,
    pub led_address: u16,
    pub gpio_chip: PathBuf,
    pub right_in1_line: u32,
    pub right_in2_line: u32,
    pub keepalive_line: u32,
    pub encoder_left_line: u32,
    pub encoder_right_line: u32,
    pub encoder_ticks_per_rev: u32,
    pub pwm_min: u8,
    pub pwm_max: u8,
    pub duty_deadzone: f64,
    pub invert_left: bool,
    pub invert_right: bool,
    pub i2c_retries: u32,
    pub i2c_fault_cycles: u32,
    pub video_device: PathBuf,
    pub video_buffers: u32,
    pub video_timeout_ms: u32,
    pub camera_reopen_attempts: u32,
    pub exposure_us: u32,
    pub analogue_gain: u32,
    pub auto_exposure: bool,
    pub ae_target: f64,
    pub ae_deadband: f64,
    pub ae_interval_ms: u32,
    pub ae_max_step: f64,
    pub ae_max_exposure_us: u32,
    pub gpio_backend: GpioBackend,
}

impl HardwareConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("motor_address", self.motor_address, 0x03, 0x77);
        v.range("led_address", self.led_address, 0x03, 0x77);
        for (key, line) in [
            ("right_in1_line", self.right_in1_line),
            ("right_in2_line", self.right_in2_line),
            ("keepalive_line", self.keepalive_line),
            ("encoder_left_line", self.encoder_left_line),
            ("encoder_right_line", self.encoder_right_line),
        ] {
            v.range(key, line, 0, 1023);
        }
        v.range(
            "encoder_ticks_per_rev",
            self.encoder_ticks_per_rev,
            1,
            10_000,
        );
        v.require(
            &["pwm_max", "pwm_min"],
            self.pwm_min <= self.pwm_max,
            self.pwm_max,
            &format!("pwm_max must be >= pwm_min ({})", self.pwm_min),
        );
        v.range("duty_deadzone", self.duty_deadzone, 0.0, 0.5);
        v.range("i2c_retries", self.i2c_retries, 0, 10);
        v.range("i2c_fault_cycles", self.i2c_fault_cycles, 1, 1000);
        v.range("video_buffers", self.video_buffers, 2, 8);
        v.range("video_timeout_ms", self.video_timeout_ms, 1, 5000);
        v.range(
            "camera_reopen_attempts",
            self.camera_reopen_attempts,
            0,
            100,
        );
        v.range("exposure_us", self.exposure_us, 0, 1_000_000);
        v.range("analogue_gain", self.analogue_gain, 0, 1000);
        v.range("ae_target", self.ae_target, 0.05, 0.95);
        v.range("ae_deadband", self.ae_deadband, 0.0, 0.3);
        v.range("ae_interval_ms", self.ae_interval_ms, 10, 5000);
        v.range("ae_max_step", self.ae_max_step, 1.01, 4.0);
        v.range("ae_max_exposure_us", self.ae_max_exposure_us, 1, 1_000_000);
    }
}
