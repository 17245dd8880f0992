//! Every class of bad input gets a message naming file, line, column, key, value and what is
//! allowed. The texts are asserted, not just the failure.

use std::path::Path;

use super::*;

fn load(text: &str) -> Result<Config, ConfigError> {
    Config::from_str_named(Path::new("robot.toml"), text)
}

/// The error text of `text`, which must fail.
fn error(text: &str) -> String {
    load(text).expect_err("must be rejected").to_string()
}

#[test]
fn defaults_are_complete_and_valid() {
    // Strict decoding of the file alone: every field of `Config` must be present in it, so every
    // key is documented in config/default.toml.
    let strict: Config = toml::from_str(DEFAULT_TOML).expect("default.toml decodes strictly");
    assert_eq!(strict, Config::default());
    assert_eq!(Config::default().executor.period_ns(), 33_333_333);
}

#[test]
fn every_default_key_has_a_comment_with_its_unit_or_range() {
    // Each key line is preceded by a comment block (possibly shared with the keys of a group).
    let mut commented = false;
    for line in DEFAULT_TOML.lines().map(str::trim) {
        if line.starts_with('#') {
            commented = true;
        } else if line.starts_with('[') || line.is_empty() {
            commented = false;
        } else {
            assert!(commented, "key without a comment above it: {line}");
        }
    }
}

#[test]
fn shipped_robot_config_is_valid() {
    let c = Config::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/db21m.toml"
    )))
    .expect("config/db21m.toml is valid");
    assert_eq!(c.camera.pixel_format, crate::hal::PixelFormat::BayerRggb10);
    assert_eq!(c.vision.decimation, 4);
    assert_eq!(
        c.kinematics,
        Config::default().kinematics,
        "untouched sections keep defaults"
    );
}

#[test]
fn overrides_replace_only_their_keys_and_integers_stand_for_floats() {
    let c = load("[executor]\nrate_hz = 20\n[vision]\ncanny_low = 50\n").unwrap();
    assert_eq!(c.executor.rate_hz, 20.0);
    assert_eq!(c.vision.canny_low, 50);
    assert_eq!(c.vision.canny_high, Config::default().vision.canny_high);
}

#[test]
fn wrong_type_names_position_key_and_found_value() {
    assert_eq!(
        error("[executor]\nrate_hz = \"fast\"\n"),
        "robot.toml:2:11: executor.rate_hz: expected a float, found a string `\"fast\"`"
    );
}

#[test]
fn out_of_range_names_value_and_allowed_range() {
    assert_eq!(
        error("[camera]\nfps = 500\n"),
        "robot.toml:2:7: camera.fps: 500 is out of range; allowed 1..=120"
    );
}

#[test]
fn unknown_key_lists_the_allowed_keys() {
    let e = error("[kinematics]\nwheel_radius = 0.03\n");
    assert!(
        e.starts_with(
            "robot.toml:2:1: kinematics.wheel_radius: unknown key in [kinematics]; allowed: "
        ),
        "{e}"
    );
    assert!(e.contains("radius_m"), "{e}");
}

#[test]
fn a_moved_key_says_where_it_went() {
    let e = error("[control]\nactuation_delay_s = 0.15\n");
    assert_eq!(
        e,
        "robot.toml:2:1: control.actuation_delay_s: unknown key in [control]: it moved to \
         [kinematics] actuation_delay_s, as the delay alone; the motors' lag after it is \
         [kinematics] motor_time_constant_s"
    );
}

#[test]
fn unknown_section_is_an_unknown_top_level_key() {
    let e = error("[motors]\nspeed = 1\n");
    assert!(
        e.starts_with(
            "robot.toml:1:2: motors: unknown key at the top level; allowed: calibration, camera"
        ),
        "{e}"
    );
}

#[test]
fn nan_is_out_of_every_range() {
    assert_eq!(
        error("[control]\nkp = nan\n"),
        "robot.toml:2:6: control.kp: NaN is out of range; allowed 0..=100"
    );
}

#[test]
fn negative_period_is_rejected() {
    assert_eq!(
        error("[executor]\nrate_hz = -30.0\n"),
        "robot.toml:2:11: executor.rate_hz: -30 is out of range; allowed 1..=200"
    );
}

#[test]
fn negative_integer_for_unsigned_field() {
    let e = error("[camera]\nwidth = -640\n");
    assert!(
        e.starts_with("robot.toml:2:9: camera.width: invalid value: integer `-640`"),
        "{e}"
    );
}

#[test]
fn not_toml_gives_the_parser_position() {
    let e = error("[camera\nwidth = 640\n");
    assert!(e.starts_with("robot.toml:1:"), "{e}");
    assert!(e.contains("not valid TOML"), "{e}");
}

#[test]
fn empty_file_is_rejected_with_a_hint() {
    let e = error("  \n\n");
    assert!(e.starts_with("robot.toml: the file is empty"), "{e}");
    assert!(e.contains("ducklane config default"), "{e}");
}

#[test]
fn unknown_enumeration_value_lists_the_choices() {
    assert_eq!(
        error("[control]\nmode = \"turbo\"\n"),
        "robot.toml:2:8: control.mode: unknown variant `turbo`, expected `paper` or `fused`"
    );
    assert_eq!(
        error("[camera]\ncapture = \"polling\"\n"),
        "robot.toml:2:11: camera.capture: unknown capture mode \"polling\"; allowed: drain, thread"
    );
    let e = error("[camera]\npixel_format = \"mjpeg\"\n");
    assert!(e.starts_with("robot.toml:2:16: camera.pixel_format: unknown pixel format \"mjpeg\"; allowed: rgb24, yuyv, grey, rggb8, rg10"), "{e}");
}

#[test]
fn cross_field_rule_is_reported_at_the_key_the_user_set() {
    assert_eq!(
        error("[vision]\ncanny_low = 300\n"),
        "robot.toml:2:13: vision.canny_low: vision.canny_high = 200 is not allowed; canny_high must be >= canny_low (300)"
    );
    let e = error("[camera]\npixel_format = \"rg10\"\nwidth = 641\n");
    assert!(e.starts_with("robot.toml:3:9: camera.width: camera.width = 641 is not allowed; this pixel format needs an even width"), "{e}");
}

#[test]
fn array_element_out_of_range_points_at_the_element() {
    assert_eq!(
        error("[vision]\nwhite_hsv_high = [180, 100, 255]\nwhite_hsv_low = [0, 0, 300]\n"),
        "robot.toml:3:24: vision.white_hsv_low[2]: invalid value: integer `300`, expected u8"
    );
}

#[test]
fn every_problem_is_reported_not_just_the_first() {
    let e = load("[camera]\nfps = 0\n[executor]\nwatchdog_periods = 1\n").unwrap_err();
    assert_eq!(e.problems.len(), 2, "{e}");
    assert_eq!(e.problems[1].key, "executor.watchdog_periods");
    assert_eq!(
        e.problems[1].position,
        Some(Position {
            line: 4,
            column: 20
        })
    );
}

#[test]
fn missing_and_unreadable_files() {
    let e = Config::load(Path::new("/nonexistent/ducklane.toml"))
        .unwrap_err()
        .to_string();
    assert_eq!(e, "/nonexistent/ducklane.toml: no such file");
    let dir = tempfile::tempdir().unwrap();
    let e = Config::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("cannot read the file"), "{e}");
    let bin = dir.path().join("binary.toml");
    std::fs::write(&bin, b"[camera]\nwidth = 6\xff\n").unwrap();
    let e = Config::load(&bin).unwrap_err().to_string();
    assert!(
        e.ends_with(":2:10: not a text file: TOML must be UTF-8"),
        "{e}"
    );
}

#[test]
fn the_effective_config_round_trips_through_toml() {
    let mut c =
        load("[control]\nmode = \"paper\"\n[hardware]\ngpio_backend = \"file:/tmp/g.txt\"\n")
            .unwrap();
    c.camera.pixel_format = crate::hal::PixelFormat::Yuyv;
    let again = load(&c.to_toml()).unwrap();
    assert_eq!(again, c);
}

#[test]
fn paper_toml_is_what_paper_mode_switches_to() {
    let from_file = Config::from_str_named(Path::new("config/paper.toml"), PAPER_TOML).unwrap();
    let mut switched = Config::default();
    switched.use_paper_mode();
    assert_eq!(from_file, switched);
}
