//! `ducklane sim` as a user runs it: the table, the JSON, the plot, and errors.

use crate::common::run as ducklane;

#[test]
fn sim_prints_the_figure_2_table_and_writes_json_and_a_png() {
    let tmp = tempfile::tempdir().unwrap();
    let [json, png] = ["out.json", "out.png"].map(|f| tmp.path().join(f));
    let (code, out, err) = ducklane(&[
        "sim",
        "--map",
        "small_loop",
        "--runs",
        "2",
        "--seconds",
        "8",
        "--json",
        json.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("Round 1") && out.contains("Round 2") && out.contains("Cumulative"),
        "{out}"
    );
    assert!(out.contains("16.0/"), "two full 8 s runs: {out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["map"], "small_loop");
    assert_eq!(v["mode"], "fused");
    assert_eq!(v["runs"].as_array().unwrap().len(), 2);
    assert_eq!(v["cumulative_survival_s"].as_f64().unwrap(), 16.0);
    assert_eq!(v["runs"][0]["ended"], "time");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn a_run_that_leaves_its_lane_exits_1() {
    // The paper's controller has no latency compensation: with half a second of actuation
    // delay it loses the small loop's tight curves.
    let (code, out, err) = ducklane(&[
        "sim",
        "--map",
        "small_loop",
        "--mode",
        "paper",
        "--delay",
        "0.5",
        "--runs",
        "1",
        "--seconds",
        "30",
    ]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(
        out.contains("left_lane") || out.contains("off_road"),
        "{out}"
    );
    assert!(err.contains("1 of 1 run(s) ended before 30 s"), "{err}");
}

#[test]
fn a_malformed_map_file_is_a_usage_error_naming_row_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let map = tmp.path().join("bad.yaml");
    std::fs::write(&map, "tiles:\n- [grass, grass]\n- [grass, straight/Q]\n").unwrap();
    let (code, _, err) = ducklane(&["sim", "--map", map.to_str().unwrap(), "--runs", "1"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("row 1, column 1: unknown tile \"straight/Q\""),
        "{err}"
    );
    let (code, _, err) = ducklane(&["sim", "--map", "nowhere"]);
    assert_eq!(code, 2);
    assert!(err.contains("loop, small_loop, zigzag, town"), "{err}");
    let (code, _, err) = ducklane(&["sim", "--delay", "3"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--delay") && err.contains("3 is out of range; allowed 0..=1"),
        "{err}"
    );
}

#[test]
fn a_view_needs_real_time_and_loopback_unless_allowed() {
    let (code, _, err) = ducklane(&["sim", "--seconds", "1", "--view", "127.0.0.1:0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--realtime"), "{err}");
    let args = ["sim", "--realtime", "--seconds", "1", "--view", "0.0.0.0:0"];
    let (code, _, err) = ducklane(&args);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("allow_remote = true"), "{err}");
    let (code, _, err) = ducklane(&["sim", "--realtime", "--seconds", "1", "--view", "nowhere"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("expected IP:PORT"), "{err}");
    // Allowed by the config, it binds to every address and drives.
    let tmp = tempfile::tempdir().unwrap();
    let allowed = tmp.path().join("remote.toml");
    std::fs::write(&allowed, "[view]\nallow_remote = true\n").unwrap();
    let (code, _, err) = ducklane(&[
        "sim",
        "--realtime",
        "--seconds",
        "1",
        "--runs",
        "1",
        "--config",
        allowed.to_str().unwrap(),
        "--view",
        "0.0.0.0:0",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("view: http://0.0.0.0:"), "{err}");
}
