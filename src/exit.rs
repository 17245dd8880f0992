//! Process exit codes. Distinct so a supervisor (systemd, a test, a script) can tell why the
//! autopilot stopped without parsing its log. In every case the motors were commanded to stop
//! before the process exited.

/// A normal end: SIGINT/SIGTERM, the end of a replayed log or pipe, a finished simulation.
pub const OK: i32 = 0;
/// A simulation or check ran but its result failed (e.g. the robot left its lane).
pub const FAILED: i32 = 1;
/// Bad usage or a bad configuration file (nothing was moved).
pub const USAGE: i32 = 2;
/// Bad input data: a malformed frame on the pipe, a corrupt log.
pub const INPUT: i32 = 3;
/// A hardware fault that persisted after the configured retries (camera gone, I2C dead).
pub const HARDWARE: i32 = 4;
/// The watchdog fired: no control cycle completed within its limit.
pub const WATCHDOG: i32 = 5;
/// A panic: a bug. The panic hook stopped the motors first.
pub const PANIC: i32 = 101;
