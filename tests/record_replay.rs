//! Record a simulated run, replay it: bit-exact with the recorded configuration, different
//! with another, and a log cut short replays up to its last whole record.

mod common;

use common::run as ducklane;

/// `ducklane replay LOG [EXTRA…] --json JSON`, which must exit 0: its comparison and stdout.
fn replay(
    log: &std::path::Path,
    extra: &[&str],
    json: &std::path::Path,
) -> (serde_json::Value, String) {
    let mut args = vec!["replay", log.to_str().unwrap()];
    args.extend_from_slice(extra);
    args.extend(["--json", json.to_str().unwrap()]);
    let (code, out, err) = ducklane(&args);
    assert_eq!(code, 0, "{err}");
    let c = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (c, out)
}

#[test]
fn a_recorded_sim_run_replays_bit_exact_and_differs_under_another_config() {
    let tmp = tempfile::tempdir().unwrap();
    let [log, json, other] = ["run.dlog", "cmp.json", "other.toml"].map(|f| tmp.path().join(f));
    // YUYV keeps the log small. The file says paper mode and the command line says fused: the
    // log's header must carry the effective (fused) configuration.
    std::fs::write(
        &other,
        "[camera]\npixel_format = \"yuyv\"\n[control]\nmode = \"paper\"\n",
    )
    .unwrap();
    let (code, sim_out, err) = ducklane(&[
        "sim",
        "--map",
        "zigzag",
        "--runs",
        "1",
        "--seconds",
        "3",
        "--mode",
        "fused",
        "--config",
        other.to_str().unwrap(),
        "--record",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{sim_out}\n{err}");

    let (c, out) = replay(&log, &[], &json);
    let cycles = c["comparison"]["cycles"].as_u64().unwrap();
    assert!(cycles >= 85, "3 s at 30 Hz: {out}");
    assert_eq!(
        c["comparison"]["identical"].as_u64().unwrap(),
        cycles,
        "{out}"
    );
    assert_eq!(c["comparison"]["differing"].as_u64().unwrap(), 0);
    assert_eq!(c["config"], "the log header");
    // What perception learned over the log is reported: the replayed lane width, followed
    // from the configured one.
    let a = &c["adaptation"];
    let (width, configured) = (
        a["lane_width_m"].as_f64().unwrap(),
        a["configured_lane_width_m"].as_f64().unwrap(),
    );
    assert!((width - configured).abs() <= 0.05, "{a}");
    assert!(a["pitch_correction_rad"].is_f64(), "a camera model: {a}");
    assert!(out.contains("learned from the lane: camera pitch"), "{out}");

    // Another controller (the file's paper mode, not the recorded fused mode): the commands
    // must differ.
    let (c, out) = replay(&log, &["--config", other.to_str().unwrap()], &json);
    assert!(c["comparison"]["differing"].as_u64().unwrap() > 10, "{out}");
    assert!(
        out.contains("recorded ("),
        "the first differences are listed: {out}"
    );

    // Cut the log in the middle of a record: replayed up to the last whole one.
    let bytes = std::fs::read(&log).unwrap();
    std::fs::write(&log, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let (c, out) = replay(&log, &[], &json);
    let replayed = c["comparison"]["cycles"].as_u64().unwrap();
    assert!(replayed < cycles && replayed > cycles / 2, "{out}");
    assert_eq!(c["comparison"]["identical"].as_u64().unwrap(), replayed);
    assert!(out.contains("cut short at byte"), "{out}");
}

#[test]
fn replaying_something_that_is_not_a_log_is_an_input_error() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("not-a-log");
    std::fs::write(&path, "hello").unwrap();
    let (code, _, err) = ducklane(&["replay", path.to_str().unwrap()]);
    assert_eq!(code, 3);
    assert!(err.contains("not a ducklane log"), "{err}");
}
