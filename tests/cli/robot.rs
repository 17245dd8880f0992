//! `ducklane run` and `ducklane hw` as a user runs them, on a machine without the robot's
//! devices: the exit codes and messages of the refusals and of a missing device.

use crate::common::run as ducklane;

#[test]
fn run_options_that_do_not_fit_the_world_are_refused_with_exit_2() {
    let (code, _, err) = ducklane(&["run", "--world", "pipe", "--dry-run"]);
    assert_eq!(code, 2);
    assert!(err.contains("the pipe has none"), "{err}");
    let (code, _, err) = ducklane(&["run", "--record-every", "0"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--record-every") && err.contains("0 is not in 1..=1000"),
        "{err}"
    );
}

/// The fault injection that the HIL scenario `helper-panic` arms is refused when malformed,
/// before anything starts: a typo must not quietly run a test without its fault.
#[test]
fn a_malformed_fault_injection_is_refused_with_exit_2() {
    let mut cmd = crate::common::ducklane();
    cmd.args(["config", "default"])
        .env("DUCKLANE_INJECT_PANIC", "encoder:5");
    let out = crate::common::finish(cmd, Vec::new());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("DUCKLANE_INJECT_PANIC=\"encoder:5\": expected THREAD:N"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

/// `hw trim` in the simulator: two runs that agree, and the robot's kinematics file written
/// with the trim, its other keys kept.
#[test]
fn trim_in_the_simulator_writes_the_kinematics_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Duckietown's defaults for the camera (the config reads the whole calibration).
    let fixtures =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration");
    for kind in ["camera_intrinsic", "camera_extrinsic", "kinematics"] {
        std::fs::create_dir_all(dir.join(kind)).unwrap();
    }
    for kind in ["camera_intrinsic", "camera_extrinsic"] {
        let file = format!("{kind}/default.yaml");
        std::fs::copy(fixtures.join(&file), dir.join(&file)).unwrap();
    }
    std::fs::write(
        dir.join("kinematics/default.yaml"),
        "baseline: 0.1\ngain: 1.0\nk: 27.0\nlimit: 1.0\nradius: 0.0318\ntrim: 0.0\n",
    )
    .unwrap();
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        format!(
            "[calibration]\ndirectory = \"{}\"\nrobot = \"quacky\"\n",
            dir.display()
        ),
    )
    .unwrap();
    let args = [
        "hw",
        "trim",
        "--simulate",
        "-0.08",
        "--config",
        config.to_str().unwrap(),
    ];
    let (code, out, err) = ducklane(&args);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("run 2: with trim +0.0"), "{out}");
    let written = std::fs::read_to_string(dir.join("kinematics/quacky.yaml")).unwrap();
    assert!(
        written.starts_with("baseline: 0.1\ngain: 1.0\n"),
        "{written}"
    );
    let trim: f64 = written
        .lines()
        .find_map(|l| l.strip_prefix("trim: "))
        .unwrap()
        .parse()
        .unwrap();
    assert!((trim - 0.08).abs() < 0.01, "{written}");
}

/// `hw response` in the simulator: the configuration lines it prints carry the simulated
/// motors' delay and time constant; a step too small to measure is refused.
#[test]
fn response_in_the_simulator_prints_the_motors_delay_and_lag() {
    let (code, out, err) = ducklane(&["hw", "response", "--simulate", "0.12", "0.2"]);
    assert_eq!(code, 0, "{out}{err}");
    let value = |key: &str| -> f64 {
        out.lines()
            .find_map(|l| l.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {out}"))
            .parse()
            .unwrap()
    };
    assert!(out.contains("\n[kinematics]\n"), "{out}");
    assert!(
        (value("actuation_delay_s = ") - 0.12).abs() <= 0.015,
        "{out}"
    );
    assert!(
        (value("motor_time_constant_s = ") - 0.2).abs() <= 0.02,
        "{out}"
    );
    let (code, _, err) = ducklane(&["hw", "response", "--from", "0.25", "--to", "0.3"]);
    assert_eq!(code, 2);
    assert!(err.contains("too small a step"), "{err}");
}

#[test]
fn wheel_check_refuses_a_high_duty() {
    let (code, _, err) = ducklane(&["hw", "wheels", "--duty", "0.9"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--duty") && err.contains("0.9 is out of range; allowed 0.05..=0.6"),
        "{err}"
    );
}

#[test]
fn a_missing_device_is_a_hardware_fault_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let config = dir.join("hil.toml");
    std::fs::write(
        &config,
        format!(
            "[hardware]\ngpio_backend = \"file:{}\"\ni2c_bus = \"/nonexistent/i2c-3\"\n",
            dir.join("levels").display()
        ),
    )
    .unwrap();
    for args in [
        &["run", "--config"][..],
        &["run", "--dry-run", "--config"][..],
        &["hw", "wheels", "--config"][..],
        &["hw", "leds", "--config"][..],
    ] {
        let mut a = args.to_vec();
        a.push(config.to_str().unwrap());
        let (code, _, err) = ducklane(&a);
        assert_eq!(code, 4, "{a:?}: {err}");
        assert!(
            err.contains("/nonexistent/i2c-3 address 0x60"),
            "{a:?}: {err}"
        );
    }
}

/// `hw stop` (the systemd unit's `ExecStopPost`) on a board that does not answer over I2C: the
/// stop that needs no bus, the HUT's microcontroller held in reset through the keep-alive line.
#[test]
fn hw_stop_without_the_bus_holds_the_board_in_reset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (config, levels) = (dir.join("hil.toml"), dir.join("levels"));
    std::fs::write(
        &config,
        format!(
            "[hardware]\ngpio_backend = \"file:{}\"\ni2c_bus = \"/nonexistent/i2c-3\"\n",
            levels.display()
        ),
    )
    .unwrap();
    let (code, _, err) = ducklane(&["hw", "stop", "--config", config.to_str().unwrap()]);
    assert_eq!(code, 4, "{err}");
    assert!(
        err.contains("held in reset through the keep-alive line (GPIO 149)")
            && err.contains("/nonexistent/i2c-3"),
        "{err}"
    );
    let text = std::fs::read_to_string(&levels).unwrap();
    let lines = ducklane::hal::gpio::read_level_file(&text).unwrap();
    assert!(lines.contains(&(149, false)), "keep-alive low: {lines:?}");
}
