//! Where a Duckietown calibration puts the camera: the pose recovered from the homography and
//! the rectified camera's intrinsics. H maps rectified pixels to the floor, so H⁻¹ maps floor
//! point (X, Y, 1) to a pixel ∝ P·R·[r1 r2 t]·(X, Y, 1): (P·R)⁻¹·H⁻¹ is, up to scale, the
//! floor-to-camera rotation's first two columns and the translation. `calibration show` prints
//! it so that a user can check the homography against a ruler (a camera "2 m up" is a bad
//! calibration). Start-up only.

use nalgebra::Matrix3;

use crate::hal::calibrated_camera::CalibratedCamera;

/// The camera's optical centre in the robot frame and the direction it looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    pub height_m: f64,
    /// Ahead of the robot frame's origin (Duckietown's: the axle centre).
    pub forward_m: f64,
    pub left_m: f64,
    /// Optical axis below horizontal.
    pub pitch_deg: f64,
    /// Optical axis left of straight ahead.
    pub yaw_deg: f64,
    /// The image's x axis (to its right) above horizontal.
    pub roll_deg: f64,
}

/// The pose, or `None` for a homography that no camera above the floor could have.
pub fn recover(c: &CalibratedCamera) -> Option<CameraPose> {
    let p = &c.p;
    let p3 = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let r = Matrix3::from_row_slice(&c.r);
    let h = Matrix3::from_row_slice(&c.h);
    let m = (p3 * r).try_inverse()? * h.try_inverse()?;
    let (m1, m2, m3) = (m.column(0), m.column(1), m.column(2));
    let mut scale = 2.0 / (m1.norm() + m2.norm());
    // A floor point ahead lies in front of the camera (positive depth).
    if (m1 * 0.3 + m3).z * scale < 0.0 {
        scale = -scale;
    }
    let (r1, r2, t) = (m1 * scale, m2 * scale, m3 * scale);
    let rotation = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    // The nearest rotation (measured homographies are not exactly a camera's).
    let svd = rotation.svd(true, true);
    let rotation = svd.u? * svd.v_t?;
    if rotation.determinant() <= 0.0 {
        return None;
    }
    let centre = -rotation.transpose() * t;
    let axis = rotation.row(2).transpose();
    let right = rotation.row(0).transpose();
    (centre.z > 0.0).then(|| CameraPose {
        height_m: centre.z,
        forward_m: centre.x,
        left_m: centre.y,
        pitch_deg: (-axis.z).asin().to_degrees(),
        yaw_deg: axis.y.atan2(axis.x).to_degrees(),
        roll_deg: right.z.asin().to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    /// The homography of a pinhole at a known pose (Duckietown's own construction: H⁻¹ =
    /// K·[r1 r2 t]), recovered.
    #[test]
    fn recovers_the_pose_a_homography_was_made_from() {
        let (height, forward, pitch, yaw) = (0.105, 0.07, 19f64.to_radians(), 2f64.to_radians());
        let (sp, cp, sy, cy) = (pitch.sin(), pitch.cos(), yaw.sin(), yaw.cos());
        let z_cam = Vector3::new(cp * cy, cp * sy, -sp);
        let x_cam = Vector3::new(sy, -cy, 0.0);
        let y_cam = z_cam.cross(&x_cam);
        let rotation =
            Matrix3::from_rows(&[x_cam.transpose(), y_cam.transpose(), z_cam.transpose()]);
        let t = -rotation * Vector3::new(forward, 0.01, height);
        let k = Matrix3::new(300.0, 0.0, 320.0, 0.0, 300.0, 240.0, 0.0, 0.0, 1.0);
        let h_inv =
            k * Matrix3::from_columns(&[rotation.column(0).into(), rotation.column(1).into(), t]);
        let h = h_inv.try_inverse().unwrap() * 3.7; // any scale
        let mut p = [0.0; 12];
        for i in 0..3 {
            for j in 0..3 {
                p[4 * i + j] = k[(i, j)];
            }
        }
        let camera = CalibratedCamera {
            width: 640,
            height: 480,
            k: [300.0, 0.0, 320.0, 0.0, 300.0, 240.0, 0.0, 0.0, 1.0],
            d: [0.0; 5],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p,
            h: std::array::from_fn(|i| h[(i / 3, i % 3)]),
        };
        let pose = recover(&camera).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(
            close(pose.height_m, height) && close(pose.forward_m, forward),
            "{pose:?}"
        );
        assert!(close(pose.left_m, 0.01), "{pose:?}");
        assert!(
            close(pose.pitch_deg, 19.0) && close(pose.yaw_deg, 2.0),
            "{pose:?}"
        );
        assert!(close(pose.roll_deg, 0.0), "{pose:?}");
    }
}
