//! Helpers shared by the integration tests.

use std::process::Command;

/// A `Command` for the `ducklane` binary under test. When the test suite itself runs under
/// qemu-user (CI's aarch64 pass), the binary is foreign to the host kernel, so it is started
/// through the runner named by `DUCKLANE_TEST_RUNNER` (e.g.
/// `qemu-aarch64-static -L /usr/aarch64-linux-gnu`).
pub fn ducklane() -> Command {
    let bin = env!("CARGO_BIN_EXE_ducklane");
    match std::env::var("DUCKLANE_TEST_RUNNER") {
        Ok(runner) if !runner.trim().is_empty() => {
            let mut parts = runner.split_whitespace();
            let mut cmd = Command::new(parts.next().expect("non-empty"));
            cmd.args(parts).arg(bin);
            cmd
        }
        _ => Command::new(bin),
    }
}

/// Run `ducklane ARGS` in the package directory: (exit code, stdout, stderr).
#[allow(dead_code)] // each test crate compiles this module; not all of them call this
pub fn run(args: &[&str]) -> (i32, String, String) {
    let out = ducklane()
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run ducklane");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
