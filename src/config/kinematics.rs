//! `[kinematics]`: Duckietown's inverse kinematics constants (dt-car-interface), and how the
//! wheels answer a command in time (delay, first-order lag).

use serde::{Deserialize, Serialize};

use super::Validator;

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicsConfig {
    pub gain: f64,
    pub trim: f64,
    pub k: f64,
    pub radius_m: f64,
    pub baseline_m: f64,
    pub limit: f64,
    pub v_max_mps: f64,
    pub omega_max_radps: f64,
    /// From a command's issue to the wheels' response \[s\]: the motor driver's and the bus's
    /// latency, which the fused controller compensates.
    pub actuation_delay_s: f64,
    /// The wheels' first-order response to a command \[s\]; 0 = at once.
    pub motor_time_constant_s: f64,
}

impl KinematicsConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("gain", self.gain, 0.1, 5.0);
        v.range("trim", self.trim, -1.0, 1.0);
        v.range("k", self.k, 1.0, 100.0);
        v.range("radius_m", self.radius_m, 0.01, 0.1);
        v.range("baseline_m", self.baseline_m, 0.05, 0.3);
        v.range("limit", self.limit, 0.0, 1.0);
        v.range("v_max_mps", self.v_max_mps, 0.0, 2.0);
        v.range("omega_max_radps", self.omega_max_radps, 0.0, 20.0);
        validate_motor_response(v, self.actuation_delay_s, self.motor_time_constant_s);
    }
}

/// The ranges of a motor response, `actuation_delay_s` and `motor_time_constant_s`: the
/// controller's model of it here, the simulated robot's true one in `[sim]`.
pub(super) fn validate_motor_response(v: &mut Validator, delay_s: f64, time_constant_s: f64) {
    v.range("actuation_delay_s", delay_s, 0.0, 1.0);
    v.range("motor_time_constant_s", time_constant_s, 0.0, 1.0);
}
