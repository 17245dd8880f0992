//! The floor point of every ROI pixel corner, computed at start-up from the camera's projection
//! (a Duckietown calibration's undistortion and homography, or the camera model's Newton
//! inversion of its distortion), so that the loop pays a bilinear lookup per floor point. The
//! map from pixels to the floor is smooth at a pixel's scale: the lookup agrees with the
//! projection to within a millimetre up to a metre ahead (tested below).

use std::sync::atomic::{AtomicU64, Ordering};

use crate::hal::Projection;

use super::roi::RoiGeometry;

/// Floor points (x ahead, y left \[m\]) at the ROI's pixel corners; NaN where a corner sees no
/// floor.
#[derive(Debug)]
pub struct FloorTable {
    /// Corners per row: the ROI's width + 1.
    columns: usize,
    rows: usize,
    points: Vec<[f32; 2]>,
    /// Lookups so far (what `ducklane bench` prices per frame). A plain load and store, not a
    /// locked add: only the loop's thread looks up.
    lookups: AtomicU64,
}

impl FloorTable {
    /// Project every corner of `roi`'s pixels. Start-up only.
    pub fn new(projection: &Projection, roi: &RoiGeometry) -> FloorTable {
        let (columns, rows) = (roi.width as usize + 1, roi.height as usize + 1);
        let mut points = Vec::with_capacity(columns * rows);
        for y in 0..rows {
            for x in 0..columns {
                let (u, v) = roi.frame_point(x as f64, y as f64);
                points.push(
                    projection
                        .pixel_to_ground(u, v)
                        .map_or([f32::NAN; 2], |(gx, gy)| [gx as f32, gy as f32]),
                );
            }
        }
        FloorTable {
            columns,
            rows,
            points,
            lookups: AtomicU64::new(0),
        }
    }

    /// Lookups made so far.
    pub fn lookups(&self) -> u64 {
        self.lookups.load(Ordering::Relaxed)
    }

    /// The floor point of ROI point (x, y), interpolated between the four corners around it;
    /// `None` outside the ROI or where one of them sees no floor. Budget: four loads and a few
    /// multiplies.
    #[inline]
    pub fn ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        self.lookups
            .store(self.lookups.load(Ordering::Relaxed) + 1, Ordering::Relaxed);
        let max_x = (self.columns - 1) as f64;
        let max_y = (self.rows - 1) as f64;
        if !(0.0..=max_x).contains(&x) || !(0.0..=max_y).contains(&y) {
            return None;
        }
        let i = (x as usize).min(self.columns - 2);
        let j = (y as usize).min(self.rows - 2);
        let (fx, fy) = ((x - i as f64) as f32, (y - j as f64) as f32);
        let at = |i: usize, j: usize| self.points[j * self.columns + i];
        let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
        let lerp = |k: usize| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            top + (bottom - top) * fy
        };
        let (gx, gy) = (lerp(0), lerp(1));
        (gx.is_finite() && gy.is_finite()).then_some((gx as f64, gy as f64))
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::config::Config;
    use crate::hal::PixelFormat;

    /// Against the projection itself, at points between the corners, for the default camera
    /// model, one with barrel distortion, and a real robot's Duckietown calibration. The worst
    /// points are in the bottom corners, where the distortion bends the map most.
    #[test]
    fn lookups_agree_with_the_projection_within_a_millimetre() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration");
        let calibrated = Config::from_str_named(
            Path::new("c.toml"),
            &format!(
                "[calibration]\ndirectory = \"{}\"\nrobot = \"anas\"\n",
                dir.display()
            ),
        )
        .unwrap();
        let barrel =
            Config::from_str_named(Path::new("b.toml"), "[camera]\ndistortion_k1 = -0.1\n")
                .unwrap();
        for (name, config) in [
            ("default", Config::default()),
            ("barrel", barrel),
            ("anas", calibrated),
        ] {
            let v = &config.vision;
            let roi = RoiGeometry::new(
                640,
                480,
                PixelFormat::Rgb24,
                v.roi_top_fraction,
                v.decimation,
            );
            let projection = config.camera_projection(640, 480);
            let table = FloorTable::new(&projection, &roi);
            let mut worst: f64 = 0.0;
            let mut compared = 0;
            for j in 0..roi.height * 4 {
                for i in 0..roi.width * 4 {
                    let (x, y) = (i as f64 / 4.0 + 0.13, j as f64 / 4.0 + 0.07);
                    let (u, v) = roi.frame_point(x, y);
                    let (Some(t), Some(p)) = (table.ground(x, y), projection.pixel_to_ground(u, v))
                    else {
                        continue;
                    };
                    if p.0 > 1.0 {
                        continue; // beyond what perception uses (max_range_m)
                    }
                    worst = worst.max((t.0 - p.0).hypot(t.1 - p.1));
                    compared += 1;
                }
            }
            assert!(compared > 1000, "{compared}");
            assert!(worst < 1e-3, "{name}: worst {worst} m");
        }
    }

    #[test]
    fn outside_the_roi_there_is_nothing() {
        let config = Config::default();
        let v = &config.vision;
        let roi = RoiGeometry::new(
            640,
            480,
            PixelFormat::Rgb24,
            v.roi_top_fraction,
            v.decimation,
        );
        let table = FloorTable::new(&config.camera_projection(640, 480), &roi);
        assert!(table.ground(-0.1, 5.0).is_none());
        assert!(table.ground(5.0, roi.height as f64 + 0.1).is_none());
        assert!(table.ground(roi.width as f64, roi.height as f64).is_some());
    }
}
