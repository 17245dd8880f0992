//! `[sim]`: the built-in simulator.

use serde::{Deserialize, Serialize};

use super::Validator;
use super::kinematics::validate_motor_response;

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub map: String,
    pub seed: u64,
    pub physics_dt_s: f64,
    pub actuation_delay_s: f64,
    pub motor_time_constant_s: f64,
    pub noise_std: f64,
    pub randomize: bool,
}

impl SimConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.require(
            &["map"],
            !self.map.trim().is_empty(),
            "\"\"",
            "a map name or path is needed",
        );
        v.range("physics_dt_s", self.physics_dt_s, 0.0005, 0.05);
        validate_motor_response(v, self.actuation_delay_s, self.motor_time_constant_s);
        v.range("noise_std", self.noise_std, 0.0, 64.0);
    }
}
