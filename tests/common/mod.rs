//! Helpers shared by the integration tests.

// One counting allocator for every zero-allocation test, the hal's included.
#[path = "../../hal/tests/support/counting_alloc.rs"]
pub mod counting_alloc;
pub mod hut;

use std::io::{Read, Write};
use std::process::{Command, Output, Stdio};
use std::thread;
use std::time::{Duration, Instant};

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

/// How long a started `ducklane` may run before the test kills it and fails. The slowest run
/// (the simulator's, under qemu-user) takes ~15 s; a hang (seen: a qemu-user 7.2 fork child that
/// never exec'd) would otherwise stall the whole suite with no name on it.
const DEADLINE: Duration = Duration::from_secs(300);

/// Start `cmd` with piped stdio, write `input` to its stdin (then close it), and collect its
/// output. A child still running after [`DEADLINE`] is killed and the test fails, naming the
/// command. A broken pipe on stdin is not an error: the child may stop reading early (bad
/// input).
#[allow(dead_code)] // each test crate compiles this module; not all of them call this
pub fn finish(cmd: Command, input: Vec<u8>) -> Output {
    finish_within(cmd, input, DEADLINE)
}

/// [`finish`] with its own deadline.
#[allow(dead_code)] // each test crate compiles this module; not all of them call this
pub fn finish_within(mut cmd: Command, input: Vec<u8>, deadline: Duration) -> Output {
    let what = format!("{cmd:?}");
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
    let mut stdin = child.stdin.take().expect("piped");
    let writer = thread::spawn(move || {
        let _ = stdin.write_all(&input);
    });
    fn drain(mut pipe: impl Read + Send + 'static) -> thread::JoinHandle<Vec<u8>> {
        thread::spawn(move || {
            let mut bytes = Vec::new();
            let _ = pipe.read_to_end(&mut bytes);
            bytes
        })
    }
    let stdout = drain(child.stdout.take().expect("piped"));
    let stderr = drain(child.stderr.take().expect("piped"));
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for ducklane") {
            break status;
        }
        if started.elapsed() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            let err = stderr.join().unwrap_or_default();
            panic!(
                "{what} did not finish in {} s and was killed; its stderr:\n{}",
                deadline.as_secs_f64(),
                String::from_utf8_lossy(&err)
            );
        }
        thread::sleep(Duration::from_millis(10));
    };
    writer.join().expect("stdin writer");
    Output {
        status,
        stdout: stdout.join().expect("stdout reader"),
        stderr: stderr.join().expect("stderr reader"),
    }
}

/// Run `ducklane ARGS` in the package directory: (exit code, stdout, stderr).
#[allow(dead_code)] // each test crate compiles this module; not all of them call this
pub fn run(args: &[&str]) -> (i32, String, String) {
    let mut cmd = ducklane();
    cmd.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    let out = finish(cmd, Vec::new());
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
