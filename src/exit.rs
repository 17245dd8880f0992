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

/// Why a subcommand failed: the exit code it maps to and the error, printed once, by `main`,
/// after the subcommand's name.
#[derive(Debug)]
pub struct Failure {
    pub code: i32,
    pub error: anyhow::Error,
}

/// What every subcommand returns: the exit code of a run that went through (`OK`, or `FAILED`,
/// `HARDWARE`, `WATCHDOG` as the run's own result says), or the [`Failure`] that stopped it.
pub type Outcome = Result<i32, Failure>;

impl Failure {
    pub fn new(code: i32, error: impl Into<anyhow::Error>) -> Failure {
        Failure {
            code,
            error: error.into(),
        }
    }

    /// Bad usage or configuration ([`USAGE`]).
    pub fn usage(error: impl Into<anyhow::Error>) -> Failure {
        Failure::new(USAGE, error)
    }

    /// Bad input data ([`INPUT`]).
    pub fn input(error: impl Into<anyhow::Error>) -> Failure {
        Failure::new(INPUT, error)
    }
}

impl Failure {
    /// The error and its causes, each once: many typed errors already write their source
    /// into their own message (`"{path}: {source}"`), which `{:#}` would print a second time.
    pub fn message(&self) -> String {
        let mut text = String::new();
        for cause in self.error.chain() {
            let cause = cause.to_string();
            if text.is_empty() {
                text = cause;
            } else if !text.contains(&cause) {
                text = format!("{text}: {cause}");
            }
        }
        text
    }
}

/// `result.or_exit(code)`: an error becomes the [`Failure`] of that exit code.
pub trait OrExit<T> {
    fn or_exit(self, code: i32) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> OrExit<T> for Result<T, E> {
    fn or_exit(self, code: i32) -> Result<T, Failure> {
        self.map_err(|e| Failure::new(code, e))
    }
}

/// Let a closed stdout end the process as it ends `cat`: SIGPIPE back to its default action,
/// so `ducklane inspect frame.png | head` stops quietly instead of panicking on the first
/// write after the reader left. Only for commands that move nothing and serve nothing:
/// `run` and `hw` keep Rust's ignored SIGPIPE, under which a closed pipe is an error they
/// meet after stopping the wheels, and the live view's sockets must not end a run.
pub fn end_quietly_on_closed_stdout() {
    // SAFETY: sets a process-wide disposition that runs no handler code; sound from any
    // thread.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Located {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_failure_names_each_cause_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let located = Failure::input(Located {
            path: "run.log".into(),
            source: io(),
        });
        assert_eq!(located.message(), "run.log: no such file");
        let with_context = Failure::usage(anyhow::Error::new(io()).context("reading run.log"));
        assert_eq!(with_context.message(), "reading run.log: no such file");
    }
}
