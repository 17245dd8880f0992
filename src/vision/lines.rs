//! Stage 6: from Hough segments to the lane: floor points, one least-squares lane model per
//! marking, the paper's angle, and the combined [`LaneEstimate`].
//!
//! ## The paper's angle (image space)
//! As the paper does it, by trigonometry on the Hough segments of the centre line, in the image:
//! the angle from straight up of the line fitted through their endpoints ([`paper_angle`]), minus
//! the angle the same line has when the robot drives straight down its lane centre (computed
//! from the camera model at start-up). So it is the line's *deviation*: 0 on a straight lane
//! driven well, positive when the line heads off further left than that (the road turns left, or
//! the robot points right of it), as `lane.rs` defines. Without that zero, perspective alone
//! makes a straight lane's yellow line lean right, and a controller steering on the raw angle
//! drives off the road within about a second (measured in `ducklane sim --mode paper`).
//!
//! ## Heading, offset, curvature (floor)
//! Each segment is sampled (endpoints and points ~4 px apart) and every sample projected onto
//! the floor with the camera model (`CameraModel::pixel_to_ground`, robot frame: x ahead,
//! y left), half a pixel right of and below the edge pixel (where Canny's asymmetric
//! non-maximum suppression puts the step). Canny finds both edges of a tape; the marking's mask,
//! sampled either side of the segment (as dt-core does for its normals), tells which side the
//! tape is on, and the points move half a tape width towards the tape's centre line. Then they
//! move on, across the road, to the *lane centre* (by `lane_width_m` and the tape widths), so
//! the points of both markings describe one curve, and `y = a + b·x + c·x²` is fitted to all of
//! them by least squares (nalgebra, fixed-size 3×3 normal equations; a straight line, `c = 0`,
//! when the points span less than `min_curve_span_m` along the road, since a parabola over a
//! short span is noise). At the robot (x = 0):
//! * `heading_rad = −atan(b)` (the lane direction in the robot frame is `atan b`),
//! * `offset_m = −a·cos(atan b)` (the robot's signed distance from the centre line),
//! * `curvature_per_m = 2c / (1 + b²)^{3/2}`.
//!
//! Each marking is also fitted alone (in its tape's centre) for its own confidence, for the
//! consistency check and for drawing.
//!
//! ## Confidence
//! Per marking: `min(1, points / 24)` times `exp(−rms / 1 cm)` of its own fit's residuals.
//! Combined: `1 − (1 − c_yellow)(1 − c_white)`, halved when both markings are found but the
//! lane centre each implies alone disagrees where the points are (direction by more than 0.2 rad, or position by more than 5 cm).

use nalgebra::{Matrix3, Vector3};

use super::LineKind;
use super::hough::Segment;
use super::roi::RoiGeometry;
use crate::config::{MAX_SEGMENTS, VisionConfig};
use crate::hal::CameraModel;
use crate::lane::{LaneEstimate, LinesFound};

/// Most samples taken along one segment.
const MAX_SAMPLES_PER_SEGMENT: usize = 9;
/// The curved lane model is kept when its F statistic against the line exceeds this.
pub const CURVE_F_MIN: f64 = 6.0;
/// Samples counted as one independent observation in that F statistic.
const POINTS_PER_SEGMENT: f64 = 4.0;
/// A straight line fitting this well [m RMS] is kept without trying a curve (pixel precision at
/// the far end of the ROI is ~2-3 mm).
pub const LINE_RMS_FLOOR_M: f64 = 0.002;
/// A marking needs this many floor points (two or three segments) to count as found: a
/// single short segment is as likely a colour fringe (a Bayer cell across a white edge reads
/// yellow) as a marking.
const MIN_POINTS: usize = 10;
/// Segments further than this from the direction of the first fit are dropped \[rad\].
const MAX_CROSSING_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Sample spacing along a segment [px of the ROI].
const SAMPLE_SPACING_PX: f64 = 4.0;

/// A least-squares lane curve over floor points: `y = a + b·x + c·x² + c³·x⁴`, or a straight
/// line (`c = 0`).
///
/// The quartic term is what a *circle* adds to its parabola (`R − √(R² − x²) = x²/2R + x⁴/8R³ +
/// …`, and `c = 1/2R`): the camera sees the road only from ~0.13 to ~0.36 m ahead, and over that
/// window a plain parabola fitted to a Duckietown curve (R ≈ 0.4-0.6 m) overestimates the
/// curvature by ~30 % and tilts the heading extrapolated to the robot by several degrees. The
/// model is non-linear in `c`, so it is solved by Gauss-Newton from the parabola's fit (three
/// steps; each is one 3×3 solve).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Poly {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub curved: bool,
    pub rms_m: f64,
    pub x_min_m: f64,
    pub x_max_m: f64,
}

impl Poly {
    /// The fit of `points` (at least 3). The curved model is tried when the points span
    /// `min_curve_span_m` along x, and kept only if it explains the points significantly better
    /// than the straight line (F statistic above [`CURVE_F_MIN`], and the line's RMS above
    /// [`LINE_RMS_FLOOR_M`]): over a short window the curvature trades off against the heading
    /// extrapolated to the robot, so a curvature the data do not demand only adds noise there.
    pub fn fit(points: &[(f64, f64)], min_curve_span_m: f64) -> Option<Poly> {
        let line = Self::fit_model(points, false)?;
        if line.x_max_m - line.x_min_m < min_curve_span_m || line.rms_m <= LINE_RMS_FLOOR_M {
            return Some(line);
        }
        let curve = Self::fit_model(points, true)?;
        // F statistic of the curvature, counting one independent point per segment's worth of
        // samples (samples along one segment share its errors).
        let n_eff = (points.len() as f64 / POINTS_PER_SEGMENT).max(4.0);
        let (sse_line, sse_curve) = (line.rms_m.powi(2), curve.rms_m.powi(2).max(1e-12));
        let f = (sse_line - sse_curve) / (sse_curve / (n_eff - 3.0));
        Some(if f > CURVE_F_MIN { curve } else { line })
    }

    fn fit_model(points: &[(f64, f64)], curved: bool) -> Option<Poly> {
        if points.len() < 3 {
            return None;
        }
        let (x_min, x_max) = points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(p.0), hi.max(p.0))
        });
        // Each step solves y + 2c₀³x⁴ = a + b·x + c·(x² + 3c₀²x⁴) (the model linearised at c₀;
        // c₀ = 0 is the plain parabola, or the line when not curved).
        let solve = |c0: f64| -> Option<Vector3<f64>> {
            let mut m = Matrix3::<f64>::zeros();
            let mut r = Vector3::<f64>::zeros();
            for &(x, y) in points {
                let x2 = x * x;
                let basis = Vector3::new(
                    1.0,
                    x,
                    if curved {
                        x2 + 3.0 * c0 * c0 * x2 * x2
                    } else {
                        0.0
                    },
                );
                m += basis * basis.transpose();
                r += basis * (y + 2.0 * c0 * c0 * c0 * x2 * x2);
            }
            if !curved {
                m[(2, 2)] = 1.0;
            }
            m.lu().solve(&r)
        };
        let mut coef = solve(0.0)?;
        if curved {
            for _ in 0..3 {
                coef = solve(coef[2])?;
            }
        }
        let mut poly = Poly {
            a: coef[0],
            b: coef[1],
            c: coef[2],
            curved,
            rms_m: 0.0,
            x_min_m: x_min,
            x_max_m: x_max,
        };
        let sq: f64 = points.iter().map(|&(x, y)| (y - poly.at(x)).powi(2)).sum();
        poly.rms_m = (sq / points.len() as f64).sqrt();
        (poly.a.is_finite() && poly.b.is_finite() && poly.c.is_finite()).then_some(poly)
    }

    pub fn at(&self, x: f64) -> f64 {
        let x2 = x * x;
        self.a + self.b * x + self.c * x2 + self.c.powi(3) * x2 * x2
    }

    pub fn slope_at(&self, x: f64) -> f64 {
        self.b + 2.0 * self.c * x + 4.0 * self.c.powi(3) * x * x * x
    }
}

/// The fitted model of one marking in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFit {
    pub found: bool,
    /// The tape's centre line on the floor, robot frame \[m\].
    pub poly: Poly,
    /// Floor points used.
    pub points: usize,
    /// The paper's angle of this marking's segments \[rad\], positive = heads left.
    pub paper_angle_rad: Option<f32>,
    /// Image-space fit in ROI pixels, `x = p + q·y`, over rows `y_top..=y_bottom` (for drawing).
    pub image_p: f64,
    pub image_q: f64,
    pub image_y_top: f64,
    pub image_y_bottom: f64,
    pub confidence: f32,
}

/// Turns segments into [`LineFit`]s and the [`LaneEstimate`]. Owns its point buffers.
#[derive(Clone, Debug)]
pub struct LaneFitter {
    camera: CameraModel,
    roi: RoiGeometry,
    min_curve_span_m: f64,
    max_range_m: f64,
    /// Lateral position of the lane centre relative to each marking's centre [m, + left].
    centre_shift_m: [f64; 2],
    /// Half the tape width of each marking \[m\].
    half_width_m: [f64; 2],
    /// Tape-centre floor points (x, y) of the marking being fitted...
    points: Vec<(f64, f64)>,
    /// ... and the floor direction of the segment each came from [rad, −π/2..π/2].
    directions: Vec<f64>,
    /// Lane-centre floor points of both markings, yellow first.
    centre: Vec<(f64, f64)>,
    yellow_centre_points: usize,
    /// The image angle (as [`paper_angle`] measures it) of each marking seen by a robot on its
    /// lane centre heading straight down a straight lane: the zero of the paper's deviation.
    straight_angle_rad: [f64; 2],
}

impl LaneFitter {
    /// `camera` is the model at the frame's size; `roi` maps ROI pixels into the frame.
    pub fn new(cfg: &VisionConfig, camera: CameraModel, roi: RoiGeometry) -> LaneFitter {
        let half_lane = cfg.lane_width_m / 2.0;
        let centre_shift_m = [
            -(half_lane + cfg.yellow_width_m / 2.0),
            half_lane + cfg.white_width_m / 2.0,
        ];
        let mut fitter = LaneFitter {
            camera,
            roi,
            min_curve_span_m: cfg.min_curve_span_m,
            max_range_m: cfg.max_range_m,
            centre_shift_m,
            half_width_m: [cfg.yellow_width_m / 2.0, cfg.white_width_m / 2.0],
            points: Vec::with_capacity(MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
            directions: Vec::with_capacity(MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
            centre: Vec::with_capacity(2 * MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
            yellow_centre_points: 0,
            straight_angle_rad: [0.0; 2],
        };
        for (i, shift) in centre_shift_m.iter().enumerate() {
            fitter.straight_angle_rad[i] = fitter.straight_image_angle(-shift);
        }
        fitter
    }

    /// The image angle of a straight marking `y_m` left of the robot (negative: right) along
    /// its heading, from floor points projected into the ROI between 0.1 m and `max_range_m`
    /// ahead; 0 if fewer than two such points are visible. Start-up only.
    fn straight_image_angle(&self, y_m: f64) -> f64 {
        let (w, h) = (self.roi.width as f64, self.roi.height as f64);
        let mut s = [0.0f64; 5]; // n, Σy, Σy², Σx, Σxy (x = p + q·y in ROI pixels)
        let mut x_m = 0.1;
        while x_m <= self.max_range_m {
            if let Some((x, y)) = self.ground_to_roi(x_m, y_m)
                && (0.0..w).contains(&x)
                && (0.0..h).contains(&y)
            {
                s = [s[0] + 1.0, s[1] + y, s[2] + y * y, s[3] + x, s[4] + x * y];
            }
            x_m += 0.01;
        }
        let det = s[0] * s[2] - s[1] * s[1];
        if s[0] < 2.0 || det.abs() < 1e-9 {
            return 0.0;
        }
        ((s[0] * s[4] - s[1] * s[3]) / det).atan()
    }

    /// Where ROI point (x, y) lies on the floor, robot frame \[m\].
    pub fn roi_to_ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (u, v) = self.roi.frame_point(x, y);
        self.camera.pixel_to_ground(u, v)
    }

    /// The ROI point that sees floor point (x, y), if in front of the camera.
    pub fn ground_to_roi(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (u, v) = self.camera.ground_to_pixel(x, y)?;
        let (u0, v0) = self.roi.frame_point(0.0, 0.0);
        let d = self.roi.decimation as f64;
        Some(((u - u0) / d, (v - v0) / d))
    }

    /// Where the marking boundary found at edge pixel (x, y) lies on the floor. Canny's
    /// non-maximum suppression keeps the left (upper) one of the two equal pixels either side of
    /// a step, so the boundary between them lies half a pixel right of and below the edge pixel.
    fn edge_to_ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (u, v) = self.roi.frame_point(x + 0.5, y + 0.5);
        self.camera.pixel_to_ground(u, v)
    }

    /// Fit both markings and estimate the lane. `segments` and `masks` by [`LineKind::index`],
    /// in ROI pixels (`mask_width` px per row). Budget: ≤ 100 µs for 2 × 128 segments (one floor
    /// projection per sample). The returned estimate's frame fields are 0.
    pub fn run(
        &mut self,
        segments: [&[Segment]; 2],
        masks: [&[u8]; 2],
        mask_width: usize,
    ) -> ([LineFit; 2], LaneEstimate) {
        self.centre.clear();
        let mut fits = [LineFit::default(); 2];
        for kind in LineKind::BOTH {
            let i = kind.index();
            fits[i] = self.fit_marking(kind, segments[i], masks[i], mask_width);
            if kind == LineKind::Yellow {
                self.yellow_centre_points = self.centre.len();
            }
        }
        let est = self.estimate(&fits);
        (fits, est)
    }

    fn fit_marking(
        &mut self,
        kind: LineKind,
        segments: &[Segment],
        mask: &[u8],
        mask_width: usize,
    ) -> LineFit {
        let straight = self.straight_angle_rad[kind.index()] as f32;
        let mut fit = LineFit {
            paper_angle_rad: paper_angle(segments).map(|a| a - straight),
            ..LineFit::default()
        };
        if let Some((p, q, y_top, y_bottom)) = image_line(segments) {
            fit.image_p = p;
            fit.image_q = q;
            fit.image_y_top = y_top;
            fit.image_y_bottom = y_bottom;
        }

        self.points.clear();
        self.directions.clear();
        let half_width = self.half_width_m[kind.index()];
        let shift_m = self.centre_shift_m[kind.index()];
        for seg in segments {
            let (dx, dy) = ((seg.x2 - seg.x1) as f64, (seg.y2 - seg.y1) as f64);
            let len = dx.abs().max(dy.abs());
            let (Some(g1), Some(g2)) = (
                self.edge_to_ground(seg.x1 as f64, seg.y1 as f64),
                self.edge_to_ground(seg.x2 as f64, seg.y2 as f64),
            ) else {
                continue;
            };
            let to_tape = self.toward_tape(seg, g1, g2, mask, mask_width, half_width);
            let direction = ((g2.1 - g1.1) / (g2.0 - g1.0)).atan();
            let n =
                ((len / SAMPLE_SPACING_PX).ceil() as usize).clamp(1, MAX_SAMPLES_PER_SEGMENT - 1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (x, y) = (seg.x1 as f64 + t * dx, seg.y1 as f64 + t * dy);
                if let Some(p) = self.edge_to_ground(x, y)
                    && p.0 <= self.max_range_m
                {
                    self.points.push((p.0 + to_tape.0, p.1 + to_tape.1));
                    self.directions.push(direction);
                }
            }
        }
        if self.points.len() < MIN_POINTS {
            return fit;
        }
        let Some(first) = Poly::fit(&self.points, self.min_curve_span_m) else {
            return fit;
        };
        // Drop the segments that run across the fitted line (the ends of yellow dashes, seen as
        // long horizontal edges near the robot) and fit again.
        let mut kept = 0;
        for i in 0..self.points.len() {
            let along = first.slope_at(self.points[i].0).atan();
            let mut diff = (self.directions[i] - along).abs();
            if diff > std::f64::consts::FRAC_PI_2 {
                diff = std::f64::consts::PI - diff;
            }
            if diff <= MAX_CROSSING_RAD {
                self.points[kept] = self.points[i];
                kept += 1;
            }
        }
        self.points.truncate(kept);
        if self.points.len() < MIN_POINTS {
            return fit;
        }
        let Some(poly) = Poly::fit(&self.points, self.min_curve_span_m) else {
            return fit;
        };
        // Across the road to the lane centre, along the tape's own normal at each point (not the
        // segment's: the end of a dash runs across the tape).
        for &(x, y) in &self.points {
            let slope = poly.slope_at(x);
            let norm = (1.0 + slope * slope).sqrt();
            self.centre
                .push((x - shift_m * slope / norm, y + shift_m / norm));
        }
        fit.poly = poly;
        fit.points = self.points.len();
        fit.found = true;
        fit.confidence = ((fit.points as f64 / 24.0).min(1.0) * (-poly.rms_m / 0.01).exp()) as f32;
        fit
    }

    /// Combine the markings into the lane estimate (frame fields left at 0).
    fn estimate(&self, fits: &[LineFit; 2]) -> LaneEstimate {
        let mut est = LaneEstimate {
            found: LinesFound {
                yellow: fits[0].found,
                white: fits[1].found,
            },
            paper_angle_rad: if fits[0].found {
                fits[0].paper_angle_rad
            } else {
                None
            },
            ..LaneEstimate::default()
        };
        let Some(lane) = Poly::fit(&self.centre, self.min_curve_span_m) else {
            return est;
        };
        let slope = lane.b.atan();
        est.heading_rad = -slope as f32;
        est.offset_m = (-lane.a * slope.cos()) as f32;
        est.curvature_per_m = lane
            .curved
            .then(|| (2.0 * lane.c / (1.0 + lane.b * lane.b).powf(1.5)) as f32);
        let mut conf = 1.0 - (1.0 - fits[0].confidence) * (1.0 - fits[1].confidence);
        if fits[0].found && fits[1].found {
            // Each marking's own lane-centre points, fitted alone, must describe the same lane
            // where the points are (not at the robot: extrapolating a short or dashed run is
            // noisy).
            let (yellow, white) = self.centre.split_at(self.yellow_centre_points);
            if let (Some(y), Some(w)) = (
                Poly::fit(yellow, self.min_curve_span_m),
                Poly::fit(white, self.min_curve_span_m),
            ) {
                let x = (lane.x_min_m + lane.x_max_m) / 2.0;
                if (y.slope_at(x).atan() - w.slope_at(x).atan()).abs() > 0.2
                    || (y.at(x) - w.at(x)).abs() > 0.05
                {
                    conf *= 0.5;
                }
            }
        }
        est.confidence = conf.clamp(0.0, 1.0);
        est
    }
}

impl LaneFitter {
    /// The floor vector (half a tape width long) from an edge segment towards its tape's centre,
    /// or (0, 0) if the mask is on both sides or neither (a thin far tape whose edges merged, a
    /// dash end).
    fn toward_tape(
        &self,
        seg: &Segment,
        g1: (f64, f64),
        g2: (f64, f64),
        mask: &[u8],
        mask_width: usize,
        half_width_m: f64,
    ) -> (f64, f64) {
        const PROBE_PX: f64 = 2.5;
        let (dx, dy) = ((seg.x2 - seg.x1) as f64, (seg.y2 - seg.y1) as f64);
        let len = (dx * dx + dy * dy).sqrt();
        if len == 0.0 || mask_width == 0 {
            return (0.0, 0.0);
        }
        let height = mask.len() / mask_width;
        let (nx, ny) = (-dy / len, dx / len);
        let (mx, my) = (
            (seg.x1 + seg.x2) as f64 / 2.0,
            (seg.y1 + seg.y2) as f64 / 2.0,
        );
        let on = |sign: f64| {
            let x = (mx + sign * PROBE_PX * nx).round();
            let y = (my + sign * PROBE_PX * ny).round();
            x >= 0.0
                && y >= 0.0
                && (x as usize) < mask_width
                && (y as usize) < height
                && mask[y as usize * mask_width + x as usize] != 0
        };
        let sign = match (on(1.0), on(-1.0)) {
            (true, false) => 1.0,
            (false, true) => -1.0,
            _ => return (0.0, 0.0),
        };
        // The side in the image, as a floor direction...
        let Some(side) = self.roi_to_ground(mx + sign * nx, my + sign * ny) else {
            return (0.0, 0.0);
        };
        let Some(mid) = self.roi_to_ground(mx, my) else {
            return (0.0, 0.0);
        };
        // ... and the floor normal of the segment that points that way.
        let (gx, gy) = (g2.0 - g1.0, g2.1 - g1.1);
        let glen = (gx * gx + gy * gy).sqrt();
        if glen == 0.0 {
            return (0.0, 0.0);
        }
        let (mut fx, mut fy) = (-gy / glen, gx / glen);
        if fx * (side.0 - mid.0) + fy * (side.1 - mid.1) < 0.0 {
            (fx, fy) = (-fx, -fy);
        }
        (fx * half_width_m, fy * half_width_m)
    }
}

/// The least-squares image line `x = p + q·y` through the segments' endpoints (ROI pixels),
/// with the rows it spans: `(p, q, y_top, y_bottom)`. Fitting x on y keeps the line's slope
/// insensitive to short segments across it (the ends of yellow dashes).
pub fn image_line(segments: &[Segment]) -> Option<(f64, f64, f64, f64)> {
    let mut s = [0f64; 5]; // n, Σy, Σy², Σx, Σxy
    let (mut y_top, mut y_bottom) = (f64::MAX, f64::MIN);
    for seg in segments {
        for (x, y) in [(seg.x1, seg.y1), (seg.x2, seg.y2)] {
            let (x, y) = (x as f64, y as f64);
            s[0] += 1.0;
            s[1] += y;
            s[2] += y * y;
            s[3] += x;
            s[4] += x * y;
            y_top = y_top.min(y);
            y_bottom = y_bottom.max(y);
        }
    }
    let det = s[0] * s[2] - s[1] * s[1];
    if det.abs() < 1e-9 {
        return None;
    }
    let q = (s[0] * s[4] - s[1] * s[3]) / det;
    let p = (s[3] - q * s[1]) / s[0];
    Some((p, q, y_top, y_bottom))
}

/// The paper's deviation angle of a marking: the angle of its image line ([`image_line`]) from
/// straight up the image, positive = the line heads left (its top lies left of its bottom);
/// `None` without segments spanning more than one row.
pub fn paper_angle(segments: &[Segment]) -> Option<f32> {
    image_line(segments).map(|(_, q, _, _)| q.atan() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(x1: i32, y1: i32, x2: i32, y2: i32) -> Segment {
        Segment { x1, y1, x2, y2 }
    }

    #[test]
    fn paper_angle_is_positive_when_the_line_heads_left() {
        // Bottom at x = 50, top further left at x = 40: heads left.
        let a = paper_angle(&[seg(50, 100, 40, 0)]).unwrap();
        assert!((a - (0.1f32).atan()).abs() < 1e-6);
        // A short dash end across the line barely moves it.
        let b = paper_angle(&[seg(50, 100, 40, 0), seg(40, 50, 50, 50)]).unwrap();
        assert!((b - a).abs() < 0.01, "{b} vs {a}");
        // Endpoint order does not matter.
        assert_eq!(paper_angle(&[seg(40, 0, 50, 100)]), Some(a));
        assert_eq!(paper_angle(&[seg(0, 5, 9, 5)]), None, "horizontal only");
    }
}
