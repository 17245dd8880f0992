//! `[view]`: the live view in a browser (`--view ADDR`, see `crate::view`).

use serde::{Deserialize, Serialize};

use super::Validator;

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ViewConfig {
    /// Let `--view` bind to an address other than loopback (a robot on a shared network).
    pub allow_remote: bool,
    /// Camera frames handed to the view per second at most.
    pub frame_hz: f64,
    /// Browser connections served at once; more are refused (503).
    pub max_clients: u32,
}

impl ViewConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("frame_hz", self.frame_hz, 0.5, 30.0);
        v.range("max_clients", self.max_clients, 1, 16);
    }

    /// The shortest time between two frames handed to the view \[ns\].
    pub fn frame_period_ns(&self) -> u64 {
        (1e9 / self.frame_hz) as u64
    }
}
