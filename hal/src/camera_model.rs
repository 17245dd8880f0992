//! The camera's geometry: a pinhole with radial (Brown k1, k2) distortion, mounted on the robot
//! at a height, a forward offset and a downward pitch. Shared by the simulator's renderer (pixel
//! → floor, to paint each pixel) and by perception (pixel → floor, to measure line offsets in
//! metres), so the two agree by construction.
//!
//! Frames (REP-103): robot x forward, y left, z up, origin on the floor under the wheel axle
//! centre. Optical frame: z along the optical axis, x to the image right, y to the image bottom.
//!
//! Not for the hot loop per pixel: callers precompute what they need (the renderer a per-pixel
//! floor table, perception a few rows) at start-up.

/// Intrinsics and mounting of the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    /// Focal lengths \[px\].
    pub fx: f64,
    pub fy: f64,
    /// Principal point \[px\].
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion of normalised coordinates: r_d = r (1 + k1 r² + k2 r⁴).
    pub k1: f64,
    pub k2: f64,
    /// Optical centre above the floor \[m\].
    pub mount_height_m: f64,
    /// Optical centre ahead of the axle \[m\].
    pub forward_offset_m: f64,
    /// Optical axis below horizontal \[rad\].
    pub pitch_rad: f64,
    /// Optical axis turned left of the robot's heading \[rad\] (a mounting error, about the
    /// robot's z axis through the optical centre).
    pub yaw_rad: f64,
}

impl CameraModel {
    /// A centred pinhole with square pixels whose vertical field of view is `vertical_fov_rad`.
    #[allow(clippy::too_many_arguments)]
    pub fn from_fov(
        width: u32,
        height: u32,
        vertical_fov_rad: f64,
        k1: f64,
        k2: f64,
        mount_height_m: f64,
        forward_offset_m: f64,
        pitch_rad: f64,
    ) -> Self {
        let f = (height as f64 / 2.0) / (vertical_fov_rad / 2.0).tan();
        CameraModel {
            width,
            height,
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            k1,
            k2,
            mount_height_m,
            forward_offset_m,
            pitch_rad,
            yaw_rad: 0.0,
        }
    }

    /// The same camera for an image scaled by `1/factor` (decimation): focal lengths and
    /// principal point scale, the mounting does not.
    pub fn scaled(&self, factor: f64) -> Self {
        CameraModel {
            width: (self.width as f64 / factor) as u32,
            height: (self.height as f64 / factor) as u32,
            fx: self.fx / factor,
            fy: self.fy / factor,
            cx: self.cx / factor,
            cy: self.cy / factor,
            ..*self
        }
    }

    fn distortion(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// Undistorted normalised coordinates of pixel (u, v), or `None` where no undistorted ray
    /// maps there (beyond the radius where a barrel model folds back on itself).
    pub fn normalised(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        if self.k1 == 0.0 && self.k2 == 0.0 {
            return Some((xd, yd));
        }
        // Solve r·s(r²) = r_d for r by Newton's method from r = r_d, staying on the branch where
        // the mapping is increasing (d(r_d)/dr > 0).
        let rd = (xd * xd + yd * yd).sqrt();
        if rd < 1e-12 {
            return Some((xd, yd));
        }
        let mut r = rd;
        for _ in 0..50 {
            let r2 = r * r;
            let f = r * self.distortion(r2) - rd;
            let df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if df <= 1e-6 {
                return None;
            }
            let step = f / df;
            r -= step;
            if r <= 0.0 {
                return None;
            }
            if step.abs() < 1e-12 {
                let scale = r / rd;
                return Some((xd * scale, yd * scale));
            }
        }
        None
    }

    /// Where the ray through pixel (u, v) meets the floor, in the robot frame \[m\], or `None` if
    /// it points at or above the horizon.
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (x, y) = self.normalised(u, v)?;
        let (s, c) = self.pitch_rad.sin_cos();
        // Ray = x·x_opt + y·y_opt + z_opt with x_opt = (0,-1,0), y_opt = (-s,0,-c), z_opt = (c,0,-s).
        let dx = c - y * s;
        let dy = -x;
        let dz = -y * c - s;
        if dz >= -1e-9 {
            return None;
        }
        let t = self.mount_height_m / -dz;
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (ax, ay) = (t * dx, t * dy);
        Some((self.forward_offset_m + cy * ax - sy * ay, sy * ax + cy * ay))
    }

    /// The pixel (u, v) that sees floor point (x, y) of the robot frame, or `None` if the point
    /// is behind the camera. The result may lie outside the image.
    pub fn ground_to_pixel(&self, x_m: f64, y_m: f64) -> Option<(f64, f64)> {
        let (s, c) = self.pitch_rad.sin_cos();
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (ax, ay) = (x_m - self.forward_offset_m, y_m);
        let px = cy * ax + sy * ay;
        let py = -sy * ax + cy * ay;
        let pz = -self.mount_height_m;
        let cam_x = -py;
        let cam_y = -px * s - pz * c;
        let cam_z = px * c - pz * s;
        if cam_z <= 1e-9 {
            return None;
        }
        let (xn, yn) = (cam_x / cam_z, cam_y / cam_z);
        let d = self.distortion(xn * xn + yn * yn);
        Some((self.fx * xn * d + self.cx, self.fy * yn * d + self.cy))
    }

    /// The image row of the horizon (rays above it never reach the floor), at the image centre
    /// column, ignoring distortion.
    pub fn horizon_row(&self) -> f64 {
        self.cy - self.fy * self.pitch_rad.tan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn db21m(k1: f64) -> CameraModel {
        CameraModel::from_fov(
            640,
            480,
            75f64.to_radians(),
            k1,
            0.0,
            0.10,
            0.066,
            19f64.to_radians(),
        )
    }

    #[test]
    fn centre_pixel_sees_the_floor_where_the_optical_axis_meets_it() {
        let cam = db21m(0.0);
        let (x, y) = cam.pixel_to_ground(320.0, 240.0).unwrap();
        let expect = 0.066 + 0.10 / 19f64.to_radians().tan();
        assert!((x - expect).abs() < 1e-9, "{x} vs {expect}");
        assert!(y.abs() < 1e-12);
    }

    #[test]
    fn left_of_image_is_left_of_robot_and_lower_rows_are_nearer() {
        let cam = db21m(0.0);
        let (_, y_left) = cam.pixel_to_ground(100.0, 400.0).unwrap();
        assert!(y_left > 0.0);
        let (x_low, _) = cam.pixel_to_ground(320.0, 470.0).unwrap();
        let (x_high, _) = cam.pixel_to_ground(320.0, 300.0).unwrap();
        assert!(x_low < x_high);
    }

    #[test]
    fn rays_above_the_horizon_miss_the_floor() {
        let cam = db21m(0.0);
        let h = cam.horizon_row();
        assert!(cam.pixel_to_ground(320.0, h - 1.0).is_none());
        assert!(cam.pixel_to_ground(320.0, h + 1.0).is_some());
    }

    #[test]
    fn ground_and_pixel_round_trip_with_and_without_distortion() {
        for k1 in [0.0, -0.1] {
            let cam = db21m(k1);
            for &(u, v) in &[
                (60.0, 440.0),
                (320.0, 300.0),
                (600.0, 250.0),
                (320.0, 479.0),
            ] {
                let (x, y) = cam.pixel_to_ground(u, v).unwrap();
                let (u2, v2) = cam.ground_to_pixel(x, y).unwrap();
                assert!(
                    (u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6,
                    "k1={k1}: ({u},{v}) -> ({u2},{v2})"
                );
            }
        }
    }

    #[test]
    fn a_yawed_camera_sees_the_floor_turned_about_its_optical_centre() {
        let straight = db21m(-0.1);
        let yawed = CameraModel {
            yaw_rad: 5f64.to_radians(),
            ..straight
        };
        let (x0, y0) = straight.pixel_to_ground(320.0, 240.0).unwrap();
        let (x1, y1) = yawed.pixel_to_ground(320.0, 240.0).unwrap();
        let reach = x0 - 0.066;
        assert!(y0.abs() < 1e-12 && y1 > 0.0, "turned left");
        assert!((y1.atan2(x1 - 0.066) - 5f64.to_radians()).abs() < 1e-9);
        assert!(((x1 - 0.066).hypot(y1) - reach).abs() < 1e-9);
        for &(u, v) in &[(60.0, 440.0), (600.0, 250.0)] {
            let (x, y) = yawed.pixel_to_ground(u, v).unwrap();
            let (u2, v2) = yawed.ground_to_pixel(x, y).unwrap();
            assert!((u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6);
        }
    }

    #[test]
    fn scaling_keeps_the_geometry() {
        let cam = db21m(0.0);
        let half = cam.scaled(2.0);
        let a = cam.pixel_to_ground(200.0, 400.0).unwrap();
        let b = half.pixel_to_ground(100.0, 200.0).unwrap();
        assert!((a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9);
    }

    #[test]
    fn points_behind_the_camera_have_no_pixel() {
        assert!(db21m(0.0).ground_to_pixel(-1.0, 0.0).is_none());
    }
}
