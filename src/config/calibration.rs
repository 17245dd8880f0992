//! `[calibration]`: where the robot's Duckietown calibration files are (see `crate::calibration`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Validator;

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// "" = no calibration.
    pub directory: String,
    /// "" = this machine's hostname.
    pub robot: String,
}

impl CalibrationConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        let ok = !self.robot.contains('/') && !self.robot.contains('\0');
        v.require(
            &["robot"],
            ok,
            format!("{:?}", self.robot),
            "a file name, without '/'",
        );
    }

    /// The directory and the robot's name, when a calibration is configured.
    pub fn files(&self) -> Option<(PathBuf, String)> {
        if self.directory.is_empty() {
            return None;
        }
        let robot = if self.robot.is_empty() {
            hostname()
        } else {
            self.robot.clone()
        };
        Some((PathBuf::from(&self.directory), robot))
    }
}

/// This machine's hostname (Duckietown names a robot's calibration files after it).
fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}
