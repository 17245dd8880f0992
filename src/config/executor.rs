//! `[executor]`: the fixed-rate loop, its budget, watchdog and real-time settings.

use serde::{Deserialize, Serialize};

use super::Validator;

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutorConfig {
    pub rate_hz: f64,
    pub compute_budget_ms: f64,
    pub watchdog_periods: u32,
    pub report_interval_s: f64,
    pub realtime_priority: u8,
    pub lock_memory: bool,
    pub cpu_core: i32,
}

impl ExecutorConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("rate_hz", self.rate_hz, 1.0, 200.0);
        v.range("compute_budget_ms", self.compute_budget_ms, 0.1, 1000.0);
        v.range("watchdog_periods", self.watchdog_periods, 2, 100);
        v.range("report_interval_s", self.report_interval_s, 0.0, 3600.0);
        v.range("realtime_priority", self.realtime_priority, 0, 99);
        v.range("cpu_core", self.cpu_core, -1, 255);
    }

    /// The loop period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}
