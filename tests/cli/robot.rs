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
    let dir = std::env::temp_dir().join(format!("ducklane-cli-robot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
    std::fs::remove_dir_all(&dir).unwrap();
}
