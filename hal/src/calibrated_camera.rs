//! A camera as Duckietown calibrates it: ROS `camera_info` intrinsics (K, plumb_bob D = k1 k2
//! p1 p2 k3, R, P) and the extrinsic homography H from rectified full-resolution pixels to the
//! floor (metres, x forward, y left). A pixel reaches the floor the way dt-core's ground
//! projection takes it there: undistorted as OpenCV's `undistortPoints(K, D, R, P)` does (five
//! fixed-point iterations, its default criteria), then mapped by H. The way back (floor to
//! pixel) inverts H and applies the distortion forward, as `projectPoints` would.
//!
//! Start-up only: perception projects through a table built from this (ducklane's
//! `vision::floor_table`).

/// Intrinsics and extrinsics of a calibrated camera, at the calibration's image size.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibratedCamera {
    pub width: u32,
    pub height: u32,
    /// Row-major 3×3 camera matrix.
    pub k: [f64; 9],
    /// plumb_bob: k1, k2, p1, p2, k3.
    pub d: [f64; 5],
    /// Row-major 3×3 rectification.
    pub r: [f64; 9],
    /// Row-major 3×4 projection of the rectified image.
    pub p: [f64; 12],
    /// Row-major 3×3 homography, rectified pixel → floor.
    pub h: [f64; 9],
}

/// OpenCV's `undistortPoints` default: five iterations.
const UNDISTORT_ITERATIONS: usize = 5;

impl CalibratedCamera {
    /// P's left 3×3 times R: normalised undistorted coordinates → rectified pixels.
    fn rectify_matrix(&self) -> [f64; 9] {
        let p3 = [
            self.p[0], self.p[1], self.p[2], self.p[4], self.p[5], self.p[6], self.p[8], self.p[9],
            self.p[10],
        ];
        mul3(&p3, &self.r)
    }

    /// Distortion applied to normalised coordinates (x, y).
    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.d;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The rectified pixel of raw pixel (u, v): OpenCV's `undistortPoints(K, D, R, P)`.
    pub fn rectify(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        self.rectify_iterating(u, v, UNDISTORT_ITERATIONS)
    }

    fn rectify_iterating(&self, u: f64, v: f64, iterations: usize) -> Option<(f64, f64)> {
        let [k1, k2, p1, p2, k3] = self.d;
        let (fx, fy, cx, cy) = (self.k[0], self.k[4], self.k[2], self.k[5]);
        let (x0, y0) = ((u - cx) / fx, (v - cy) / fy);
        let (mut x, mut y) = (x0, y0);
        for _ in 0..iterations {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = (x0 - dx) * icdist;
            y = (y0 - dy) * icdist;
        }
        homogeneous(&self.rectify_matrix(), x, y)
    }

    /// Where raw pixel (u, v) lies on the floor \[m\], robot frame; `None` at or beyond the
    /// horizon of the homography.
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (ur, vr) = self.rectify(u, v)?;
        let w = self.h[6] * ur + self.h[7] * vr + self.h[8];
        // Points ahead of the camera have the sign of w at the image's bottom centre.
        let bottom =
            self.h[6] * self.width as f64 / 2.0 + self.h[7] * self.height as f64 + self.h[8];
        if w * bottom <= 0.0 {
            return None;
        }
        homogeneous(&self.h, ur, vr)
    }

    /// The raw pixel that sees floor point (x, y) \[m\], or `None` if the point is behind the
    /// camera. The result may lie outside the image.
    pub fn ground_to_pixel(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (ur, vr) = homogeneous(&invert3(&self.h)?, x, y)?;
        let (xn, yn) = homogeneous(&invert3(&self.rectify_matrix())?, ur, vr)?;
        let (xd, yd) = self.distort(xn, yn);
        let (fx, fy, cx, cy) = (self.k[0], self.k[4], self.k[2], self.k[5]);
        let (u, v) = (fx * xd + cx, fy * yd + cy);
        // A floor point behind the camera maps through H⁻¹ to a pixel above the horizon.
        self.pixel_to_ground(u.clamp(-1e6, 1e6), v.clamp(-1e6, 1e6))?;
        Some((u, v))
    }

    /// The determinant of H divided by the cube of its largest entry: near 0 for a homography
    /// that folds the image onto a line.
    pub fn homography_conditioning(&self) -> f64 {
        let scale = self.h.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if scale == 0.0 {
            return 0.0;
        }
        det3(&self.h) / scale.powi(3)
    }
}

fn homogeneous(m: &[f64; 9], x: f64, y: f64) -> Option<(f64, f64)> {
    let w = m[6] * x + m[7] * y + m[8];
    if w.abs() < 1e-12 {
        return None;
    }
    Some((
        (m[0] * x + m[1] * y + m[2]) / w,
        (m[3] * x + m[4] * y + m[5]) / w,
    ))
}

fn mul3(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
    let mut c = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            c[3 * i + j] = (0..3).map(|k| a[3 * i + k] * b[3 * k + j]).sum();
        }
    }
    c
}

fn det3(m: &[f64; 9]) -> f64 {
    m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
        + m[2] * (m[3] * m[7] - m[4] * m[6])
}

fn invert3(m: &[f64; 9]) -> Option<[f64; 9]> {
    let d = det3(m);
    if d.abs() < 1e-300 {
        return None;
    }
    let c = |a: usize, b: usize, e: usize, f: usize| m[a] * m[b] - m[e] * m[f];
    Some([
        c(4, 8, 5, 7) / d,
        -c(1, 8, 2, 7) / d,
        c(1, 5, 2, 4) / d,
        -c(3, 8, 5, 6) / d,
        c(0, 8, 2, 6) / d,
        -c(0, 5, 2, 3) / d,
        c(3, 7, 4, 6) / d,
        -c(0, 7, 1, 6) / d,
        c(0, 4, 1, 3) / d,
    ])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Duckietown's fleet default intrinsics and a real robot's homography (duckiefleet
    /// `calibrations/camera_intrinsic/default.yaml`, `camera_extrinsic/backseatdriver.yaml`).
    pub(crate) fn duckiebot() -> CalibratedCamera {
        CalibratedCamera {
            width: 640,
            height: 480,
            k: [
                307.7379294605756,
                0.0,
                329.692367951685,
                0.0,
                314.9827773443905,
                244.4605588877848,
                0.0,
                0.0,
                1.0,
            ],
            d: [
                -0.2565888993516047,
                0.04481160508242147,
                -0.00505275149956019,
                0.001308569367976665,
                0.0,
            ],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                210.1107940673828,
                0.0,
                327.2577820024981,
                0.0,
                0.0,
                253.8408660888672,
                239.9969353923052,
                0.0,
                0.0,
                0.0,
                1.0,
                0.0,
            ],
            h: [
                3.0171933071909573e-06,
                -0.00019661116819053918,
                -0.1784280135813363,
                0.0008084557278907081,
                -3.190291214807092e-06,
                -0.25903219250842374,
                6.5939522575589204e-06,
                -0.006473808223855562,
                1.0,
            ],
        }
    }

    /// The floor point's pixel, undistorted to convergence (OpenCV's five iterations leave
    /// pixels of residual at the sides of this strongly distorting lens), is where the inverse
    /// homography puts the floor point.
    #[test]
    fn ground_to_pixel_inverts_the_projection() {
        let cam = duckiebot();
        let h_inv = invert3(&cam.h).unwrap();
        let mut in_view = 0;
        for x in [0.1, 0.2, 0.4, 0.6] {
            for y in [-0.3, -0.1, 0.0, 0.15, 0.3] {
                let (ue, ve) = homogeneous(&h_inv, x, y).unwrap();
                if !(0.0..640.0).contains(&ue) || !(0.0..480.0).contains(&ve) {
                    continue; // out of view, where the distortion polynomial folds over
                }
                in_view += 1;
                let (u, v) = cam.ground_to_pixel(x, y).unwrap();
                let (ur, vr) = cam.rectify_iterating(u, v, 100).unwrap();
                assert!(
                    (ur - ue).hypot(vr - ve) < 1e-6,
                    "({x},{y}): ({ur},{vr}) vs ({ue},{ve})"
                );
                let (gx, gy) = cam.pixel_to_ground(u, v).unwrap();
                assert!(gx > 0.0 && (gy - y).abs() < 0.1, "({x},{y}) -> ({gx},{gy})");
            }
        }
        assert!(in_view >= 10, "{in_view} points in view");
    }

    #[test]
    fn the_sky_and_points_behind_have_no_projection() {
        let cam = duckiebot();
        assert!(cam.pixel_to_ground(320.0, 20.0).is_none());
        assert!(cam.ground_to_pixel(-0.3, 0.0).is_none());
        assert!(cam.homography_conditioning().abs() > 0.0);
    }
}
