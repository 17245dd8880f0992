use std::path::{Path, PathBuf};

use super::*;
use crate::config::Config;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration")
}

/// A calibration directory in a temporary folder, removed when the guard drops: the fixtures'
/// default files, with `files` (path under the directory, text) written over them.
fn directory_with(files: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for kind in ["camera_intrinsic", "camera_extrinsic", "kinematics"] {
        std::fs::create_dir_all(dir.path().join(kind)).unwrap();
        let default = format!("{kind}/default.yaml");
        std::fs::copy(fixtures().join(&default), dir.path().join(&default)).unwrap();
    }
    for (path, text) in files {
        std::fs::write(dir.path().join(path), text).unwrap();
    }
    dir
}

#[test]
fn reads_real_robots_files_and_falls_back_to_the_defaults() {
    let c = load(&fixtures(), "backseatdriver", 640, 480).unwrap();
    assert!(!c.intrinsic.fallback && !c.extrinsic.fallback && !c.kinematics_source.fallback);
    assert_eq!(c.camera.k[0], 329.56615312750904);
    assert_eq!(c.camera.d[3], 1.9556851814422543e-05);
    assert_eq!(c.camera.h[8], 1.0);
    assert_eq!(c.kinematics.trim, -0.0674736231566);
    assert_eq!(c.kinematics.v_max, Some(0.8));
    assert_eq!(c.kinematics.omega_max, None);
    // anas has camera files but no kinematics of its own.
    let c = load(&fixtures(), "anas", 640, 480).unwrap();
    assert!(!c.intrinsic.fallback && c.kinematics_source.fallback);
    assert!(
        c.kinematics_source
            .file
            .ends_with("kinematics/default.yaml")
    );
    let c = load(&fixtures(), "nobody", 640, 480).unwrap();
    assert!(c.intrinsic.fallback && c.extrinsic.fallback && c.kinematics_source.fallback);
    // The default homography's file wraps its flow sequence over three lines, with a comment.
    assert_eq!(c.camera.h[7], -0.0083250463803537);
}

/// Against Duckietown's own pipeline: `projection-ROBOT.csv` holds the floor points OpenCV's
/// `undistortPoints(K, D, R, P)` and the homography give for a grid of pixels
/// (`tools/calibration/projection-fixture.py`, opencv-python 4.11).
#[test]
fn floor_points_agree_with_duckietowns_pipeline_within_5_mm_up_to_0_6_m() {
    for robot in ["anas", "backseatdriver"] {
        let c = load(&fixtures(), robot, 640, 480).unwrap();
        let csv =
            std::fs::read_to_string(fixtures().join(format!("projection-{robot}.csv"))).unwrap();
        let mut compared = 0;
        let mut worst: f64 = 0.0;
        for line in csv.lines().skip(1) {
            let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            let (u, v, x, y) = (f[0], f[1], f[2], f[3]);
            if !(0.0..=0.6).contains(&x) {
                continue;
            }
            let (gx, gy) = c.camera.pixel_to_ground(u, v).unwrap();
            worst = worst.max((gx - x).hypot(gy - y));
            compared += 1;
        }
        assert!(compared > 100, "{robot}: {compared} points");
        assert!(worst < 0.005, "{robot}: worst {worst} m");
        assert!(
            worst < 1e-6,
            "{robot}: the same arithmetic should agree to rounding: {worst} m"
        );
    }
}

#[test]
fn every_bad_file_is_refused_naming_file_line_and_key() {
    let intrinsic =
        std::fs::read_to_string(fixtures().join("camera_intrinsic/default.yaml")).unwrap();
    let cases: Vec<(&str, String, &str, Option<usize>, &str)> = vec![
        ("camera_intrinsic/r.yaml", intrinsic.replace("image_width: 640", "image_width: 320"),
            "image_width", Some(1), "does not match the camera's frame (640x480"),
        ("camera_intrinsic/r.yaml", intrinsic.replace("  rows: 3\n  cols: 3\n  data: [307", "  rows: 2\n  cols: 3\n  data: [307"),
            "camera_matrix.rows", Some(5), "2; expected 3"),
        ("camera_intrinsic/r.yaml", intrinsic.replace("plumb_bob", "equidistant"),
            "distortion_model", Some(8), "\"equidistant\" is not supported"),
        ("camera_intrinsic/r.yaml", intrinsic.replace(", 0, 0, 1]\ndistortion_model", ", 0, 1]\ndistortion_model"),
            "camera_matrix.data", Some(7), "8 numbers; expected 9"),
        ("camera_intrinsic/r.yaml", intrinsic.replace("image_height: 480\n", ""),
            "image_height", None, "missing"),
        ("camera_intrinsic/r.yaml", intrinsic.replace("data: [1, 0, 0, 0, 1", "data: [one, 0, 0, 0, 1"),
            "rectification_matrix.data", Some(16), "\"one\" is not a finite number"),
        ("camera_intrinsic/r.yaml", intrinsic.replace("image_height: 480", "image_height: [480"),
            "", Some(2), "never closed"),
        ("camera_extrinsic/r.yaml", "homography: [0, 0, 0, 0, 0, 0, 0, 0, 1]\n".into(),
            "homography", Some(1), "singular"),
        ("camera_extrinsic/r.yaml", "homography: [1, 2, 3]\n".into(), "homography", Some(1), "3 numbers; expected 9"),
        ("camera_extrinsic/r.yaml", "homograpy: [1, 2, 3]\n".into(), "homography", None, "missing"),
        ("camera_extrinsic/r.yaml", "homography: [1, 0, 0, 0, 1, 0, 0, 0, -1]\n".into(),
            "homography", Some(1), "does not land on the floor ahead"),
        // A real robot's kinematics file (donalduck, 2018) with a negative baseline.
        ("kinematics/r.yaml", "gain: 0.544450594464\ntrim: -0.0674736231566\nbaseline: -9.6481782648\nradius: 0.0318\nk: 27.0\nlimit: 1.0\n".into(),
            "baseline", Some(3), "-9.6481782648 is out of range"),
        ("kinematics/r.yaml", "gain: 1\ntrim: 1.5\nbaseline: 0.1\nradius: 0.0318\nk: 27\nlimit: 1\n".into(),
            "trim", Some(2), "1.5 is out of range"),
    ];
    for (i, (path, text, key, line, message)) in cases.iter().enumerate() {
        let dir = directory_with(&[(path, text)]);
        let e = load(dir.path(), "r", 640, 480).unwrap_err();
        assert!(e.file.ends_with(path), "case {i}: {e}");
        assert_eq!((e.key.as_str(), e.line), (*key, *line), "case {i}: {e}");
        assert!(e.message.contains(message), "case {i}: {e}");
    }
    let dir = directory_with(&[]);
    std::fs::remove_file(dir.path().join("kinematics/default.yaml")).unwrap();
    let e = load(dir.path(), "r", 640, 480).unwrap_err();
    assert!(e.file.ends_with("kinematics/r.yaml"), "{e}");
    assert!(e.message.contains("missing, and so is default.yaml"), "{e}");
}

#[test]
fn a_config_with_a_calibration_projects_and_drives_with_it() {
    let text = format!(
        "[calibration]\ndirectory = \"{}\"\nrobot = \"backseatdriver\"\n",
        fixtures().display()
    );
    let c = Config::from_str_named(Path::new("cal.toml"), &text).unwrap();
    assert_eq!(c.kinematics.gain, 0.544450594464);
    assert_eq!(c.kinematics.v_max_mps, 0.8);
    assert_eq!(
        c.kinematics.omega_max_radps,
        Config::default().kinematics.omega_max_radps
    );
    let cal = c.calibrated.as_ref().unwrap();
    let projection = c.camera_projection(320, 240);
    let full = cal.camera.pixel_to_ground(320.0, 400.0).unwrap();
    // Continuous coordinates, half-frame scale: (160.25, 200.25) is full-resolution (320.5,
    // 400.5), OpenCV's pixel (320, 400).
    assert_eq!(projection.pixel_to_ground(160.25, 200.25), Some(full));
    // A calibration error is a configuration error naming the calibration file.
    let bad = text.replace("backseatdriver", "r/x");
    let e = Config::from_str_named(Path::new("cal.toml"), &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("calibration.robot"), "{e}");
    let dir = directory_with(&[("kinematics/r.yaml", "gain: 1\n")]);
    let e = Config::from_str_named(
        Path::new("cal.toml"),
        &format!(
            "[calibration]\ndirectory = \"{}\"\nrobot = \"r\"\n",
            dir.path().display()
        ),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("kinematics/r.yaml: trim: missing"), "{e}");
}
