//! `ducklane calibration show`: the camera and kinematics in effect, where each value came
//! from, and the floor point of a grid of image pixels, so that a user can hold a ruler to the
//! mat and check the projection.

use serde_json::{Value as Json, json};

use crate::config::Config;

/// Image rows of the grid: from the bottom row up, every `ROW_STEP` px, while the centre
/// pixel still lands on the floor within `MAX_RANGE_M`.
const ROW_STEP: u32 = 40;
const COLUMNS: u32 = 9;
const MAX_RANGE_M: f64 = 1.0;

/// Everything `show` prints, as JSON (the text form is made from it).
pub fn report(config: &Config) -> Json {
    let (w, h) = (config.camera.width, config.camera.height);
    let projection = config.camera_projection(w, h);
    let mut grid = Vec::new();
    let mut v = h - 1;
    loop {
        let centre = projection.pixel_to_ground(w as f64 / 2.0, v as f64 + 0.5);
        if !centre.is_some_and(|(x, _)| x <= MAX_RANGE_M) {
            break;
        }
        for i in 0..COLUMNS {
            let u = (w - 1) * i / (COLUMNS - 1);
            // The pixel's centre (OpenCV's pixel u is [u, u + 1) in continuous coordinates).
            if let Some((x, y)) = projection.pixel_to_ground(u as f64 + 0.5, v as f64 + 0.5) {
                grid.push(json!({"u": u, "v": v, "x_m": x, "y_m": y}));
            }
        }
        if v < ROW_STEP {
            break;
        }
        v -= ROW_STEP;
    }
    let k = &config.kinematics;
    let camera = match &config.calibrated {
        Some(c) => json!({
            "pose_from_homography": super::pose::recover(&c.camera).map(|p| json!({
                "height_m": p.height_m, "forward_m": p.forward_m, "left_m": p.left_m,
                "pitch_deg": p.pitch_deg, "yaw_deg": p.yaw_deg, "roll_deg": p.roll_deg,
            })),
            "source": "calibration",
            "intrinsic_file": c.intrinsic.file, "intrinsic_fallback": c.intrinsic.fallback,
            "extrinsic_file": c.extrinsic.file, "extrinsic_fallback": c.extrinsic.fallback,
            "image_width": c.camera.width, "image_height": c.camera.height,
            "camera_matrix": c.camera.k, "distortion_coefficients": c.camera.d,
            "rectification_matrix": c.camera.r, "projection_matrix": c.camera.p,
            "homography": c.camera.h,
        }),
        None => {
            let c = &config.camera;
            json!({
                "source": "[camera] model (no [calibration] directory)",
                "image_width": c.width, "image_height": c.height,
                "mount_height_m": c.mount_height_m, "pitch_deg": c.pitch_deg, "yaw_deg": c.yaw_deg,
                "forward_offset_m": c.forward_offset_m, "vertical_fov_deg": c.vertical_fov_deg,
                "distortion_k1": c.distortion_k1, "distortion_k2": c.distortion_k2,
            })
        }
    };
    // Which kinematics came from the calibration's file: all six of Duckietown's constants, and
    // v_max and omega_max where the file has them.
    let file = config.calibrated.as_ref().map(|c| &c.kinematics_source);
    let from = |in_file: bool| match file {
        Some(f) if in_file => f.file.display().to_string(),
        _ => "[kinematics]".to_owned(),
    };
    let calibrated = file.is_some();
    let in_file = |pick: fn(&crate::calibration::Kinematics) -> Option<f64>| {
        config
            .calibrated
            .as_ref()
            .is_some_and(|c| pick(&c.kinematics).is_some())
    };
    json!({
        "calibration": {
            "directory": config.calibration.directory,
            "robot": config.calibration.files().map(|(_, r)| r),
        },
        "camera": camera,
        "kinematics": {
            "gain": {"value": k.gain, "from": from(calibrated)},
            "trim": {"value": k.trim, "from": from(calibrated)},
            "k": {"value": k.k, "from": from(calibrated)},
            "radius_m": {"value": k.radius_m, "from": from(calibrated)},
            "baseline_m": {"value": k.baseline_m, "from": from(calibrated)},
            "limit": {"value": k.limit, "from": from(calibrated)},
            "v_max_mps": {"value": k.v_max_mps, "from": from(in_file(|k| k.v_max))},
            "omega_max_radps": {"value": k.omega_max_radps, "from": from(in_file(|k| k.omega_max))},
            "fallback": file.is_some_and(|f| f.fallback),
        },
        "floor_points": grid,
    })
}

/// The report as text.
pub fn text(report: &Json) -> String {
    let mut out = String::new();
    let cal = &report["calibration"];
    let camera = &report["camera"];
    match cal["directory"].as_str() {
        Some("") | None => out.push_str("calibration: none ([calibration] directory is \"\")\n"),
        Some(dir) => out.push_str(&format!(
            "calibration: {dir}, robot {}\n",
            cal["robot"].as_str().unwrap_or("?")
        )),
    }
    if camera["source"] == "calibration" {
        for (what, file, fallback) in [
            ("intrinsics", "intrinsic_file", "intrinsic_fallback"),
            ("extrinsics", "extrinsic_file", "extrinsic_fallback"),
        ] {
            out.push_str(&format!(
                "camera {what}: {}{}\n",
                camera[file].as_str().unwrap_or("?"),
                if camera[fallback] == true {
                    " (Duckietown's default: the robot has no file)"
                } else {
                    ""
                }
            ));
        }
        let pose = &camera["pose_from_homography"];
        if pose.is_null() {
            out.push_str("  camera pose: none fits the homography (check camera_extrinsic)\n");
        } else {
            let f = |k: &str| pose[k].as_f64().unwrap_or(f64::NAN);
            out.push_str(&format!(
                "  camera pose from the homography: {:.3} m high, {:.3} m ahead and {:.3} m left of \
                 the axle centre, pitched {:.1} deg down, yaw {:.1} deg, roll {:.1} deg\n",
                f("height_m"), f("forward_m"), f("left_m"), f("pitch_deg"), f("yaw_deg"), f("roll_deg")
            ));
        }
        for key in [
            "camera_matrix",
            "distortion_coefficients",
            "rectification_matrix",
            "projection_matrix",
            "homography",
        ] {
            out.push_str(&format!("  {key}: {}\n", numbers(&camera[key])));
        }
    } else {
        out.push_str(&format!(
            "camera: {}\n",
            camera["source"].as_str().unwrap_or("?")
        ));
        for key in [
            "mount_height_m",
            "pitch_deg",
            "yaw_deg",
            "forward_offset_m",
            "vertical_fov_deg",
            "distortion_k1",
            "distortion_k2",
        ] {
            out.push_str(&format!("  {key}: {}\n", camera[key]));
        }
    }
    out.push_str("kinematics:\n");
    if let Some(k) = report["kinematics"].as_object() {
        for (key, v) in k {
            if key == "fallback" {
                continue;
            }
            out.push_str(&format!(
                "  {key} = {} ({})\n",
                v["value"],
                v["from"].as_str().unwrap_or("?")
            ));
        }
    }
    out.push_str(&format!(
        "floor points (robot frame: x ahead, y left, from the axle centre) of image pixels, {}x{}:\n",
        camera["image_width"], camera["image_height"]
    ));
    out.push_str("      u      v    x [m]    y [m]\n");
    for p in report["floor_points"].as_array().into_iter().flatten() {
        out.push_str(&format!(
            "  {:5} {:6} {:8.3} {:8.3}\n",
            p["u"].as_u64().unwrap_or_default(),
            p["v"].as_u64().unwrap_or_default(),
            p["x_m"].as_f64().unwrap_or(f64::NAN),
            p["y_m"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    out
}

fn numbers(v: &Json) -> String {
    let items: Vec<String> = v
        .as_array()
        .into_iter()
        .flatten()
        .map(|x| format!("{}", x.as_f64().unwrap_or(f64::NAN)))
        .collect();
    format!("[{}]", items.join(", "))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn shows_each_value_with_its_source_and_floor_points_that_match_the_projection() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration");
        let config = Config::from_str_named(
            Path::new("c.toml"),
            &format!(
                "[calibration]\ndirectory = \"{}\"\nrobot = \"anas\"\n",
                dir.display()
            ),
        )
        .unwrap();
        let r = report(&config);
        assert_eq!(r["camera"]["source"], "calibration");
        assert_eq!(r["camera"]["intrinsic_fallback"], false);
        assert_eq!(r["kinematics"]["fallback"], true);
        assert!(
            r["kinematics"]["gain"]["from"]
                .as_str()
                .unwrap()
                .ends_with("kinematics/default.yaml")
        );
        assert_eq!(r["kinematics"]["v_max_mps"]["from"], "[kinematics]");
        let points = r["floor_points"].as_array().unwrap();
        assert!(points.len() >= 3 * COLUMNS as usize, "{}", points.len());
        let cal = config.calibrated.as_ref().unwrap();
        for p in points {
            let (u, v) = (p["u"].as_f64().unwrap(), p["v"].as_f64().unwrap());
            let (x, y) = cal.camera.pixel_to_ground(u, v).unwrap();
            assert_eq!(
                (p["x_m"].as_f64().unwrap(), p["y_m"].as_f64().unwrap()),
                (x, y)
            );
        }
        let t = text(&r);
        assert!(
            t.contains("calibration: ") && t.contains("robot anas"),
            "{t}"
        );
        assert!(t.contains("gain = 1.0 ("), "{t}");
        let plain = text(&report(&Config::default()));
        assert!(
            plain.contains("calibration: none") && plain.contains("pitch_deg"),
            "{plain}"
        );
    }
}
