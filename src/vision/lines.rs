//! Stage 6: from Hough segments to the lane: floor points, one least-squares lane model per
//! marking, the paper's angle, and the combined [`LaneEstimate`].
//!
//! ## The paper's angle (image space)
//! As the paper (and the NTU code it builds on) does it, by trigonometry on the segments of the
//! centre line: per segment the slope `Δx/Δy` in the image (horizontal segments skipped), their
//! mean, and its arctangent. With image y pointing down, a positive value means the line's top
//! lies further left than its bottom: the line heads off to the left, as `lane.rs` defines.
//!
//! ## Heading, offset, curvature (floor)
//! Each segment is sampled (endpoints and points ~4 px apart), every sample projected onto the
//! floor with the camera model (`CameraModel::pixel_to_ground`, robot frame: x ahead, y left),
//! and `y = a + b·x + c·x²` is fitted by weighted least squares (nalgebra, fixed-size 3×3 normal
//! equations; a straight line `c = 0` when the points span less than `min_curve_span_m` along
//! the road, since a parabola over a short span is noise). Canny finds both edges of a tape, so
//! the fit runs along the tape's centre. The lane centre is then the marking shifted sideways by
//! the road geometry (`lane_width_m`, tape widths), and at the robot (x = 0):
//! * `heading_rad = −atan(b)` (the lane direction in the robot frame is `atan b`),
//! * `offset_m = −a_centre·cos(atan b)` (the robot's signed distance from the centre line),
//! * `curvature_per_m` from `2c / (1 + b²)^{3/2}`, moved from the marking to the lane centre.
//!
//! ## Confidence
//! Per marking: `min(1, points / 24)` times `exp(−excess / 2 cm)`, where `excess` is how much
//! the fit's RMS residual exceeds half the tape width (what two edges of a straight tape give).
//! Combined: `1 − (1 − c_yellow)(1 − c_white)`, halved when both markings are found but disagree
//! (heading by more than 0.35 rad or lane centre by more than 8 cm).

use nalgebra::{Matrix3, Vector3};

use super::LineKind;
use super::hough::Segment;
use super::roi::RoiGeometry;
use crate::config::{MAX_SEGMENTS, VisionConfig};
use crate::hal::CameraModel;
use crate::lane::{LaneEstimate, LinesFound};

/// Most samples taken along one segment.
const MAX_SAMPLES_PER_SEGMENT: usize = 9;
/// Sample spacing along a segment [px of the ROI].
const SAMPLE_SPACING_PX: f64 = 4.0;

/// The fitted model of one marking in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFit {
    pub found: bool,
    /// `y = a + b·x + c·x²` on the floor, robot frame [m].
    pub a: f64,
    pub b: f64,
    pub c: f64,
    /// Whether `c` was fitted (the points spanned enough road).
    pub curved: bool,
    /// RMS of the floor residuals [m].
    pub rms_m: f64,
    /// Floor points used.
    pub points: usize,
    /// Nearest and farthest floor point [m ahead].
    pub x_min_m: f64,
    pub x_max_m: f64,
    /// The paper's angle of this marking's segments [rad], positive = heads left.
    pub paper_angle_rad: Option<f32>,
    /// Image-space fit in ROI pixels, `x = p + q·y`, over rows `y_top..=y_bottom` (for drawing).
    pub image_p: f64,
    pub image_q: f64,
    pub image_y_top: f64,
    pub image_y_bottom: f64,
    pub confidence: f32,
}

/// Turns segments into [`LineFit`]s and the [`LaneEstimate`]. Owns its point buffer.
#[derive(Clone, Debug)]
pub struct LaneFitter {
    camera: CameraModel,
    roi: RoiGeometry,
    min_curve_span_m: f64,
    max_range_m: f64,
    /// Lateral position of the lane centre relative to each marking's centre [m, + left].
    centre_shift_m: [f64; 2],
    /// Half the tape width of each marking [m].
    half_width_m: [f64; 2],
    /// Floor points (x, y) of the current marking.
    points: Vec<(f64, f64)>,
}

impl LaneFitter {
    /// `camera` is the model at the frame's size; `roi` maps ROI pixels into the frame.
    pub fn new(cfg: &VisionConfig, camera: CameraModel, roi: RoiGeometry) -> LaneFitter {
        let half_lane = cfg.lane_width_m / 2.0;
        LaneFitter {
            camera,
            roi,
            min_curve_span_m: cfg.min_curve_span_m,
            max_range_m: cfg.max_range_m,
            centre_shift_m: [
                -(half_lane + cfg.yellow_width_m / 2.0),
                half_lane + cfg.white_width_m / 2.0,
            ],
            half_width_m: [cfg.yellow_width_m / 2.0, cfg.white_width_m / 2.0],
            points: Vec::with_capacity(MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
        }
    }

    /// Where ROI point (x, y) lies on the floor, robot frame [m].
    pub fn roi_to_ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (u, v) = self.roi.frame_point(x, y);
        self.camera.pixel_to_ground(u, v)
    }

    /// Fit one marking's segments (ROI pixel coordinates). Budget: ≤ 50 µs for 128 segments
    /// (one floor projection per sample).
    pub fn fit(&mut self, kind: LineKind, segments: &[Segment]) -> LineFit {
        let mut fit = LineFit {
            paper_angle_rad: paper_angle(segments),
            ..LineFit::default()
        };
        // Image-space line x = p + q·y through the endpoints, for drawing.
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
        if det.abs() > 1e-9 {
            fit.image_q = (s[0] * s[4] - s[1] * s[3]) / det;
            fit.image_p = (s[3] - fit.image_q * s[1]) / s[0];
            fit.image_y_top = y_top;
            fit.image_y_bottom = y_bottom;
        }

        self.points.clear();
        for seg in segments {
            let (dx, dy) = ((seg.x2 - seg.x1) as f64, (seg.y2 - seg.y1) as f64);
            let len = dx.abs().max(dy.abs());
            let n = ((len / SAMPLE_SPACING_PX).ceil() as usize).clamp(1, MAX_SAMPLES_PER_SEGMENT - 1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (x, y) = (seg.x1 as f64 + t * dx, seg.y1 as f64 + t * dy);
                if let Some(p) = self.roi_to_ground(x, y)
                    && p.0 <= self.max_range_m
                {
                    self.points.push(p);
                }
            }
        }
        if self.points.len() < 3 {
            return fit;
        }
        let (x_min, x_max) = self
            .points
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
        let curved = x_max - x_min >= self.min_curve_span_m;
        // Normal equations of y = a + b x + c x², in x relative to the mean for conditioning.
        let x_mean = self.points.iter().map(|p| p.0).sum::<f64>() / self.points.len() as f64;
        let mut m = Matrix3::<f64>::zeros();
        let mut r = Vector3::<f64>::zeros();
        for &(x, y) in &self.points {
            let u = x - x_mean;
            let basis = Vector3::new(1.0, u, if curved { u * u } else { 0.0 });
            m += basis * basis.transpose();
            r += basis * y;
        }
        if !curved {
            m[(2, 2)] = 1.0;
        }
        let Some(coef) = m.lu().solve(&r) else {
            return fit;
        };
        // Back from u = x − x̄ to x.
        let (a0, b0, c0) = (coef[0], coef[1], coef[2]);
        fit.a = a0 - b0 * x_mean + c0 * x_mean * x_mean;
        fit.b = b0 - 2.0 * c0 * x_mean;
        fit.c = c0;
        fit.curved = curved;
        let sq: f64 = self
            .points
            .iter()
            .map(|&(x, y)| {
                let e = y - (fit.a + fit.b * x + fit.c * x * x);
                e * e
            })
            .sum();
        fit.rms_m = (sq / self.points.len() as f64).sqrt();
        fit.points = self.points.len();
        fit.x_min_m = x_min;
        fit.x_max_m = x_max;
        fit.found = true;
        let excess = (fit.rms_m - self.half_width_m[kind.index()]).max(0.0);
        fit.confidence = ((fit.points as f64 / 24.0).min(1.0) * (-excess / 0.02).exp()) as f32;
        fit
    }

    /// Combine the two markings' fits into the lane estimate (frame fields left at 0).
    pub fn estimate(&self, fits: &[LineFit; 2]) -> LaneEstimate {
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
        // Per marking: (heading, offset, curvature or NaN, weight).
        let mut per = [(0f64, 0f64, f64::NAN, 0f64); 2];
        for kind in LineKind::BOTH {
            let f = &fits[kind.index()];
            if !f.found {
                continue;
            }
            let slope = f.b.atan();
            let shift = self.centre_shift_m[kind.index()];
            // The centre line is parallel to the marking at `shift` across it.
            let a_centre = f.a + shift * (1.0 + f.b * f.b).sqrt();
            let curvature = if f.curved {
                let k_line = 2.0 * f.c / (1.0 + f.b * f.b).powf(1.5);
                // A curve offset by d to the left of the centre has κ_line = κ_c / (1 − d κ_c),
                // so κ_c = κ_line / (1 + d κ_line) with d = −shift.
                k_line / (1.0 - shift * k_line)
            } else {
                f64::NAN
            };
            per[kind.index()] = (
                -slope,
                -a_centre * slope.cos(),
                curvature,
                f.confidence.max(1e-3) as f64,
            );
        }
        let total: f64 = per.iter().map(|p| p.3).sum();
        if total == 0.0 {
            return est;
        }
        est.heading_rad = (per.iter().map(|p| p.0 * p.3).sum::<f64>() / total) as f32;
        est.offset_m = (per.iter().map(|p| p.1 * p.3).sum::<f64>() / total) as f32;
        let (kw, k): (f64, f64) = per
            .iter()
            .filter(|p| p.3 > 0.0 && !p.2.is_nan())
            .fold((0.0, 0.0), |(w, s), p| (w + p.3, s + p.2 * p.3));
        est.curvature_per_m = (kw > 0.0).then(|| (k / kw) as f32);
        let mut conf = 1.0 - (1.0 - fits[0].confidence) * (1.0 - fits[1].confidence);
        if fits[0].found
            && fits[1].found
            && ((per[0].0 - per[1].0).abs() > 0.35 || (per[0].1 - per[1].1).abs() > 0.08)
        {
            conf *= 0.5;
        }
        est.confidence = conf.clamp(0.0, 1.0);
        est
    }
}

/// The paper's deviation angle: atan of the mean image slope Δx/Δy of the segments
/// (positive = heads left); `None` without a non-horizontal segment.
pub fn paper_angle(segments: &[Segment]) -> Option<f32> {
    let (mut sum, mut n) = (0f64, 0usize);
    for s in segments {
        if s.y1 != s.y2 {
            sum += (s.x2 - s.x1) as f64 / (s.y2 - s.y1) as f64;
            n += 1;
        }
    }
    (n > 0).then(|| (sum / n as f64).atan() as f32)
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
        // Endpoint order does not matter.
        assert_eq!(paper_angle(&[seg(40, 0, 50, 100)]), Some(a));
        assert_eq!(paper_angle(&[seg(0, 5, 9, 5)]), None, "horizontal only");
    }
}
