//! The `ducklane config` commands as a user runs them: exit codes and messages.

use crate::common::run as ducklane;

#[test]
fn check_accepts_the_shipped_configs() {
    for file in ["config/default.toml", "config/db21m.toml"] {
        let (code, out, err) = ducklane(&["config", "check", file]);
        assert_eq!(code, 0, "{file}: {err}");
        assert_eq!(out.trim(), format!("{file}: ok"));
    }
}

#[test]
fn check_rejects_a_bad_file_with_exit_2_and_a_located_message() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.toml");
    std::fs::write(&path, "[executor]\nrate_hz = 0.5\n").unwrap();
    let (code, _, err) = ducklane(&["config", "check", path.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        format!(
            "{}:2:11: executor.rate_hz: 0.5 is out of range; allowed 1..=200",
            path.display()
        )
    );
}

#[test]
fn check_of_a_missing_file_exits_2() {
    let (code, _, err) = ducklane(&["config", "check", "no/such/file.toml"]);
    assert_eq!(code, 2);
    assert_eq!(err.trim(), "no/such/file.toml: no such file");
}

#[test]
fn default_prints_the_commented_defaults_which_check_accepts() {
    let (code, out, _) = ducklane(&["config", "default"]);
    assert_eq!(code, 0);
    assert_eq!(out, include_str!("../../config/default.toml"));
    assert!(out.contains("# Control loop rate [Hz]; 1..=200."));
}

#[test]
fn usage_errors_exit_2() {
    let (code, _, err) = ducklane(&["no-such-command"]);
    assert_eq!(code, 2);
    assert!(err.contains("unrecognized subcommand"), "{err}");
}

/// `ducklane config default | head -1`: a reader that leaves early ends the command as it ends
/// `cat`, by SIGPIPE, with nothing on stderr (it used to panic: "failed printing to stdout").
#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().unwrap();
    // Closed before the command starts, so its first write meets no reader.
    drop(reader);
    let out = crate::common::ducklane()
        .args(["config", "default"])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}", out.status);
    assert_eq!(String::from_utf8_lossy(&out.stderr), "");
}
