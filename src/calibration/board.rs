//! `ducklane calibration board`: what the camera sees of Duckietown's extrinsic calibration
//! board, placed as Duckietown's procedure places it, rendered through the configured camera;
//! with `--truth DIR`, that camera written as Duckietown calibration files. Together they test
//! the extrinsic helper (`tools/calibration/extrinsic.py`) against a camera known exactly.
//!
//! The board (dt_computer_vision's `CalibrationBoard8by6`): 8 × 6 squares of 31 mm, 7 × 5 inner
//! corners; its squares span 0.160-0.346 m ahead of the axle and ±0.124 m to the sides, so its
//! inner corners run from 0.191 to 0.315 m ahead and from +0.093 to −0.093 m, on white paper.

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::config::Config;
use crate::hal::calibrated_camera::CalibratedCamera;
use crate::hal::{CameraModel, Projection};

pub const SQUARE_M: f64 = 0.031;
pub const SQUARES: (usize, usize) = (6, 8); // along x (ahead), along y
/// The near edge of the squares and their left edge (robot frame).
pub const NEAR_M: f64 = 0.16;
pub const LEFT_M: f64 = 0.124;
/// White paper around the squares.
const MARGIN_M: f64 = 0.03;
/// Samples per pixel side: edges are anti-aliased as a real lens blurs them.
const SUPERSAMPLE: usize = 4;

const BLACK: f64 = 25.0;
const WHITE: f64 = 225.0;
const FLOOR: f64 = 90.0;
const SKY: f64 = 150.0;

/// The grey level of floor point (x, y).
fn floor_grey(x: f64, y: f64) -> f64 {
    let (i, j) = ((x - NEAR_M) / SQUARE_M, (LEFT_M - y) / SQUARE_M);
    let inside = |v: f64, n: usize| (0.0..n as f64).contains(&v);
    if inside(i, SQUARES.0) && inside(j, SQUARES.1) {
        return if (i as usize + j as usize).is_multiple_of(2) {
            BLACK
        } else {
            WHITE
        };
    }
    let margin = MARGIN_M / SQUARE_M;
    let near = |v: f64, n: usize| v > -margin && v < n as f64 + margin;
    if near(i, SQUARES.0) && near(j, SQUARES.1) {
        WHITE
    } else {
        FLOOR
    }
}

/// The board seen through `projection`, grey, `width`×`height`, rows top first.
pub fn render(projection: &Projection) -> (u32, u32, Vec<u8>) {
    let (width, height) = projection.image_size();
    let mut grey = Vec::with_capacity((width * height) as usize);
    let step = 1.0 / SUPERSAMPLE as f64;
    for v in 0..height {
        for u in 0..width {
            let mut sum = 0.0;
            for a in 0..SUPERSAMPLE {
                for b in 0..SUPERSAMPLE {
                    let (pu, pv) = (
                        u as f64 + (b as f64 + 0.5) * step,
                        v as f64 + (a as f64 + 0.5) * step,
                    );
                    sum += projection
                        .pixel_to_ground(pu, pv)
                        .map_or(SKY, |(x, y)| floor_grey(x, y));
                }
            }
            grey.push((sum / (SUPERSAMPLE * SUPERSAMPLE) as f64).round() as u8);
        }
    }
    (width, height, grey)
}

/// The camera model as a Duckietown calibration: K and plumb_bob D from its intrinsics (OpenCV
/// puts pixel centres at integers: half a pixel less than the model's continuous coordinates),
/// R = I, P = [K | 0], and the homography its pose gives: H⁻¹ = K·[r1 r2 t] with r1, r2 the
/// floor axes and t the floor origin in camera coordinates.
pub fn as_calibration(m: &CameraModel) -> CalibratedCamera {
    let k = [m.fx, 0.0, m.cx - 0.5, 0.0, m.fy, m.cy - 0.5, 0.0, 0.0, 1.0];
    let (sp, cp) = m.pitch_rad.sin_cos();
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), m.yaw_rad);
    // The optical frame's axes in the robot frame (camera_model.rs), turned by the yaw.
    let axes = [
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(-sp, 0.0, -cp),
        Vector3::new(cp, 0.0, -sp),
    ]
    .map(|a| yaw * a);
    let centre = Vector3::new(m.forward_offset_m, 0.0, m.mount_height_m);
    // Columns: where floor x and y point, and where the floor origin is, in camera coordinates.
    let rt = Matrix3::from_fn(|row, col| match col {
        2 => -axes[row].dot(&centre),
        _ => axes[row][col],
    });
    let h = (Matrix3::from_row_slice(&k) * rt)
        .try_inverse()
        .expect("a camera above the floor has an invertible homography");
    let h: [f64; 9] = std::array::from_fn(|i| h[(i / 3, i % 3)]);
    CalibratedCamera {
        width: m.width,
        height: m.height,
        k,
        d: [m.k1, m.k2, 0.0, 0.0, 0.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        h: h.map(|x| x / h[8]),
    }
}

fn list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// Write `c` as Duckietown writes its files: DIR/camera_intrinsic/ROBOT.yaml and
/// DIR/camera_extrinsic/ROBOT.yaml.
pub fn write_calibration(c: &CalibratedCamera, dir: &Path, robot: &str) -> Result<()> {
    let intrinsic = format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {robot}/camera_node\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
         data: {}\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: {}\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {}\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: {}\n",
        c.width,
        c.height,
        list(&c.k),
        list(&c.d),
        list(&c.r),
        list(&c.p)
    );
    for (kind, text) in [
        ("camera_intrinsic", intrinsic),
        ("camera_extrinsic", format!("homography: {}\n", list(&c.h))),
    ] {
        let folder = dir.join(kind);
        std::fs::create_dir_all(&folder)
            .with_context(|| format!("creating {}", folder.display()))?;
        let file = folder.join(format!("{robot}.yaml"));
        std::fs::write(&file, text).with_context(|| format!("writing {}", file.display()))?;
    }
    Ok(())
}

/// `ducklane calibration board`.
pub fn run(config: &Config, out: &Path, truth: Option<&Path>) -> Result<()> {
    let (w, h) = (config.camera.width, config.camera.height);
    let projection = config.camera_projection(w, h);
    let (w, h, grey) = render(&projection);
    crate::vision::inspect::write_png(
        out,
        w as usize,
        h as usize,
        png::ColorType::Grayscale,
        &grey,
    )?;
    println!(
        "{}: Duckietown's extrinsic board seen by the configured camera, {w}x{h}",
        out.display()
    );
    if let Some(dir) = truth {
        let Some(model) = projection.model() else {
            bail!(
                "--truth writes the [camera] model as a calibration; this config already has one"
            );
        };
        write_calibration(&as_calibration(model), dir, "sim")?;
        println!(
            "{}: the camera as Duckietown calibration files (robot \"sim\")",
            dir.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model and the calibration written from it put every pixel in the lower image on the
    /// same floor point (the calibration through OpenCV's five undistortion iterations).
    #[test]
    fn the_model_as_a_calibration_projects_alike() {
        let config = Config::from_str_named(
            Path::new("c.toml"),
            "[camera]\ndistortion_k1 = -0.1\nyaw_deg = 2.0\n",
        )
        .unwrap();
        let model = config.camera.model();
        let calibrated = Projection::calibrated(as_calibration(&model), model.width);
        let mut worst: f64 = 0.0;
        for v in (250..480).step_by(10) {
            for u in (100..540).step_by(10) {
                let (pu, pv) = (u as f64 + 0.5, v as f64 + 0.5);
                let (Some(a), Some(b)) = (
                    model.pixel_to_ground(pu, pv),
                    calibrated.pixel_to_ground(pu, pv),
                ) else {
                    panic!("({u},{v}) off the floor");
                };
                if a.0 <= 0.6 {
                    worst = worst.max((a.0 - b.0).hypot(a.1 - b.1));
                }
            }
        }
        assert!(worst < 1e-3, "worst {worst} m");
    }

    #[test]
    fn the_board_has_its_corners_where_duckietown_puts_them() {
        // Just either side of the inner corner nearest the robot on the left, (0.191, 0.093):
        // square (0, 0) is black, its neighbours white.
        let (x, y) = (NEAR_M + SQUARE_M, LEFT_M - SQUARE_M);
        assert_eq!(floor_grey(x - 0.001, y + 0.001), BLACK);
        assert_eq!(floor_grey(x + 0.001, y + 0.001), WHITE);
        assert_eq!(floor_grey(x - 0.001, y - 0.001), WHITE);
        assert_eq!(floor_grey(x + 0.001, y - 0.001), BLACK);
        assert_eq!(floor_grey(0.15, 0.0), WHITE); // the paper
        assert_eq!(floor_grey(0.5, 0.0), FLOOR);
    }
}
