//! `[control]`: the control half of the paper, and the fused controller.

use serde::{Deserialize, Serialize};

use super::Validator;

/// Which controller drives (also `ducklane sim --mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ControlMode {
    /// Faithful to the paper: centre line angle, one integer of direction memory, PID.
    Paper,
    /// Yellow and white lines, offset and heading, latency compensation.
    Fused,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub mode: ControlMode,
    pub base_speed_mps: f64,
    pub min_speed_mps: f64,
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub integral_limit_radps: f64,
    pub lost_line_speed_fraction: f64,
    pub lost_line_omega_radps: f64,
    pub lost_line_timeout_s: f64,
    pub straight_band_deg: f64,
    pub lookahead_m: f64,
    pub speed_error_gain: f64,
    pub speed_curvature_gain_m: f64,
    pub coast_s: f64,
    pub crossing_m: f64,
    pub min_confidence: f64,
}

impl ControlConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("base_speed_mps", self.base_speed_mps, 0.0, 1.0);
        v.range(
            "min_speed_mps",
            self.min_speed_mps,
            0.0,
            self.base_speed_mps.max(0.0),
        );
        v.range("kp", self.kp, 0.0, 100.0);
        v.range("ki", self.ki, 0.0, 100.0);
        v.range("kd", self.kd, 0.0, 100.0);
        v.range("integral_limit_radps", self.integral_limit_radps, 0.0, 10.0);
        v.range(
            "lost_line_speed_fraction",
            self.lost_line_speed_fraction,
            0.0,
            1.0,
        );
        v.range(
            "lost_line_omega_radps",
            self.lost_line_omega_radps,
            0.0,
            8.0,
        );
        v.range("lost_line_timeout_s", self.lost_line_timeout_s, 0.1, 30.0);
        v.range("straight_band_deg", self.straight_band_deg, 0.0, 45.0);
        v.range("lookahead_m", self.lookahead_m, 0.05, 1.0);
        v.range("speed_error_gain", self.speed_error_gain, 0.0, 20.0);
        v.range(
            "speed_curvature_gain_m",
            self.speed_curvature_gain_m,
            0.0,
            5.0,
        );
        v.range("coast_s", self.coast_s, 0.0, 5.0);
        v.range("crossing_m", self.crossing_m, 0.0, 2.0);
        v.range("min_confidence", self.min_confidence, 0.0, 1.0);
    }
}
