//! Stage 6: from Hough segments to the lane: floor points, the lane arc fitted to both
//! markings, the paper's angle, and the [`LaneEstimate`].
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
//! tape is on, and the points move half a tape width towards the tape's centre line.
//!
//! The points of both markings are then fitted together as one lane arc
//! ([`lane_model`](super::lane_model): offset, heading and curvature of the lane centre, and the
//! lane's width), each point knowing how far its marking lies from the lane centre. Duckietown
//! roads are straight or quarter circles, so the fit tries the road's own shapes first (straight,
//! the left and the right bend of `curve_radii_m`), each from several starts (the last frame's
//! arc, each marking's principal axis, straight ahead), and then the curvature left free,
//! keeping whichever explains the points at the lowest robust cost. A segment that fits neither
//! marking's place on that arc (the far lane's white edge, a bright floor, a dash misread) gets
//! no weight. The lane width is followed over frames from the markings' separation.
//!
//! ## Confidence
//! Per marking: `min(1, inliers / 24)` of its points that fit the arc; a marking counts as found
//! with at least `MIN_POINTS` (10) of them. Combined: `1 − (1 − c_yellow)(1 − c_white)` times
//! `exp(−rms / 2 cm)` of the arc's residuals. The estimate also carries the arc's standard
//! deviations, the lane filter's measurement noise.

use std::sync::Arc;

use super::LineKind;
use super::floor_table::FloorTable;
use super::hough::Segment;
use super::lane_model::{ArcFit, ArcPoint, ArcPrior, LaneArc, fit_arc, principal_line};
use super::least_squares::XOnY;
use super::pitch::PitchCorrection;
use super::roi::RoiGeometry;
use crate::config::{MAX_SEGMENTS, VisionConfig};
use crate::hal::Projection;
use crate::lane::{Adaptation, LaneEstimate, LaneStd, LinesFound};

/// Floor before a stop line that is not the lane's \[m\]: where the line meets the white edge,
/// the edge's corner into the side road begins (a tape's width, and the blur of the seam).
const STOP_LINE_MARGIN_M: f64 = 0.05;
/// The least floor before a stop line (past the margin) a lane is fitted to \[m\]: a shorter
/// stretch gives a heading from a few centimetres of tape, worse than the lane filter's.
const MIN_LANE_BEFORE_STOP_LINE_M: f64 = 0.08;
/// Most samples taken along one segment.
const MAX_SAMPLES_PER_SEGMENT: usize = 9;
/// A bend is kept only if it fits at least this share of the yellow points the straight lane
/// fits.
const YELLOW_KEPT: f64 = 0.8;
/// The most a point of the marking with fewer points is weighted up, so that both markings have
/// the same say in the lane arc.
const MAX_MARKING_WEIGHT: f64 = 4.0;
/// The share of each frame's measured lane width that the running estimate takes.
const LANE_WIDTH_GAIN: f64 = 0.1;
/// The running lane width stays within this of the configured one \[m\].
const MAX_LANE_WIDTH_CHANGE_M: f64 = 0.05;
/// What a free curvature costs before it replaces the road's own bend or straight \[χ²\].
const FREE_CURVATURE_COST: f64 = 1.0;
/// A marking needs this many floor points (two or three segments) to count as found: a
/// single short segment is as likely a colour fringe (a Bayer cell across a white edge reads
/// yellow) as a marking.
const MIN_POINTS: usize = 10;
/// Sample spacing along a segment [px of the ROI].
const SAMPLE_SPACING_PX: f64 = 4.0;
/// The most floor points of one marking the lane arc is fitted to.
const MAX_ARC_POINTS: usize = 64;
/// Gauss-Newton steps of each lane arc fit (the first ones anneal the outlier scale).
const ARC_ITERATIONS: usize = 8;

/// The fitted model of one marking in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineFit {
    pub found: bool,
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
    camera: Projection,
    /// `camera`'s floor point of every ROI pixel corner: what the loop projects through.
    floor: Arc<FloorTable>,
    roi: RoiGeometry,
    min_curve_span_m: f64,
    max_range_m: f64,
    /// The nearest floor the ROI sees, ahead of the robot \[m\].
    near_m: f64,
    /// Lateral position of the lane centre relative to each marking's centre [m, + left].
    centre_shift_m: [f64; 2],
    /// The configured lane width and the one measured so far \[m\], from the markings'
    /// separation wherever both were seen: a mat whose lanes are wider than the configuration
    /// (gym-duckietown's are ~2 cm wider than Duckietown's spec) otherwise tilts every heading
    /// seen from both markings.
    nominal_lane_width_m: f64,
    lane_width_m: f64,
    /// Half the tape width of each marking \[m\].
    half_width_m: [f64; 2],
    /// Tape-centre floor points (x, y) of the marking being fitted.
    points: Vec<(f64, f64)>,
    /// Tape-centre floor points of both markings with the distance each keeps from the lane
    /// centre, yellow first: what the lane arc is fitted to.
    arc_points: Vec<ArcPoint>,
    /// The lane arc of the last frame that had one: the first start of the next fit.
    last_arc: Option<LaneArc>,
    /// How many of `arc_points` are yellow.
    yellow_points: usize,
    /// The bends tried beside the straight lane \[1/m\]: the left one and the right one.
    bend_curvatures: [f64; 2],
    /// The image angle (as [`paper_angle`] measures it) of each marking seen by a robot on its
    /// lane centre heading straight down a straight lane: the zero of the paper's deviation.
    straight_angle_rad: [f64; 2],
    /// The camera's pitch as the straight lanes seen so far measure it.
    pitch: PitchCorrection,
}

impl LaneFitter {
    /// `camera` is the projection at the frame's size, `floor` its table for `roi`, which maps
    /// ROI pixels into the frame.
    pub fn new(
        cfg: &VisionConfig,
        camera: Projection,
        floor: Arc<FloorTable>,
        roi: RoiGeometry,
    ) -> LaneFitter {
        let half_lane = cfg.lane_width_m / 2.0;
        let centre_shift_m = [
            -(half_lane + cfg.yellow_width_m / 2.0),
            half_lane + cfg.white_width_m / 2.0,
        ];
        let pitch = PitchCorrection::new(
            camera
                .model()
                .map(|m| (m.mount_height_m, m.forward_offset_m)),
        );
        let mut fitter = LaneFitter {
            camera,
            floor,
            roi,
            min_curve_span_m: cfg.min_curve_span_m,
            max_range_m: cfg.max_range_m,
            near_m: 0.0,
            centre_shift_m,
            nominal_lane_width_m: cfg.lane_width_m,
            lane_width_m: cfg.lane_width_m,
            half_width_m: [cfg.yellow_width_m / 2.0, cfg.white_width_m / 2.0],
            points: Vec::with_capacity(MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
            arc_points: Vec::with_capacity(2 * MAX_SEGMENTS * MAX_SAMPLES_PER_SEGMENT),
            last_arc: None,
            yellow_points: 0,
            bend_curvatures: [1.0 / cfg.curve_radii_m[0], -1.0 / cfg.curve_radii_m[1]],
            straight_angle_rad: [0.0; 2],
            pitch,
        };
        for (i, shift) in centre_shift_m.iter().enumerate() {
            fitter.straight_angle_rad[i] = fitter.straight_image_angle(-shift);
        }
        let bottom_centre = (roi.width as f64 / 2.0, roi.height as f64);
        fitter.near_m = fitter
            .roi_to_ground(bottom_centre.0, bottom_centre.1)
            .map_or(0.0, |(x, _)| x);
        fitter
    }

    /// The image angle of a straight marking `y_m` left of the robot (negative: right) along
    /// its heading, from floor points projected into the ROI between 0.1 m and `max_range_m`
    /// ahead; 0 if fewer than two such points are visible. Start-up only.
    fn straight_image_angle(&self, y_m: f64) -> f64 {
        let (w, h) = (self.roi.width as f64, self.roi.height as f64);
        let mut fit = XOnY::default(); // x = p + q·y in ROI pixels
        let mut x_m = 0.1;
        while x_m <= self.max_range_m {
            if let Some((x, y)) = self.ground_to_roi(x_m, y_m)
                && (0.0..w).contains(&x)
                && (0.0..h).contains(&y)
            {
                fit.add(x, y);
            }
            x_m += 0.01;
        }
        match fit.line() {
            Some((_, q)) if fit.count() >= 2 => q.atan(),
            _ => 0.0,
        }
    }

    /// What the fits have learned so far: the pitch correction and the lane's width.
    pub fn adaptation(&self) -> Adaptation {
        Adaptation {
            pitch_correction_rad: self.pitch.follows().then(|| self.pitch.delta_rad()),
            pitch_frames: self.pitch.measured,
            lane_width_m: self.lane_width_m,
            configured_lane_width_m: self.nominal_lane_width_m,
        }
    }

    /// The camera's pitch as the straight lanes seen so far measure it: what every floor point
    /// of the fit passes through.
    pub fn pitch(&self) -> &PitchCorrection {
        &self.pitch
    }

    /// Where ROI point (x, y) lies on the floor, robot frame \[m\]: from the floor table, or
    /// outside the ROI (a normal's end past its border) from the projection itself.
    pub fn roi_to_ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        self.floor
            .ground(x, y)
            .or_else(|| {
                let (u, v) = self.roi.frame_point(x, y);
                self.camera.pixel_to_ground(u, v)
            })
            .and_then(|p| self.pitch.apply(p))
    }

    /// The ROI point that sees floor point (x, y), if in front of the camera: the inverse of
    /// [`LaneFitter::roi_to_ground`], pitch correction included.
    pub fn ground_to_roi(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (x, y) = self.pitch.unapply((x, y))?;
        let (u, v) = self.camera.ground_to_pixel(x, y)?;
        let (u0, v0) = self.roi.frame_point(0.0, 0.0);
        let d = self.roi.decimation as f64;
        Some(((u - u0) / d, (v - v0) / d))
    }

    /// Where the marking boundary found at edge pixel (x, y) lies on the floor. Canny's
    /// non-maximum suppression keeps the left (upper) one of the two equal pixels either side of
    /// a step, so the boundary between them lies half a pixel right of and below the edge pixel.
    fn edge_to_ground(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        self.roi_to_ground(x + 0.5, y + 0.5)
    }

    /// Fit both markings and estimate the lane. `segments` and `masks` by [`LineKind::index`],
    /// in ROI pixels (`mask_width` px per row); with a stop line `stop_line_m` ahead, only the
    /// floor before it, and nothing when too little of it is in view. Budget: ≤ 100 µs for
    /// 2 × 128 segments (one floor projection per sample). The returned estimate's frame fields
    /// are 0.
    pub fn run(
        &mut self,
        segments: [&[Segment]; 2],
        masks: [&[u8]; 2],
        mask_width: usize,
        stop_line_m: Option<f32>,
    ) -> ([LineFit; 2], LaneEstimate) {
        self.arc_points.clear();
        // Past a stop line lies an intersection, whose lines are not the lane's.
        let range_m = stop_line_m.map_or(self.max_range_m, |d| {
            self.max_range_m.min(d as f64 - STOP_LINE_MARGIN_M)
        });
        if range_m - self.near_m < MIN_LANE_BEFORE_STOP_LINE_M {
            return ([LineFit::default(); 2], LaneEstimate::default());
        }
        let half_lane = self.lane_width_m / 2.0;
        self.centre_shift_m = [
            -(half_lane + self.half_width_m[0]),
            half_lane + self.half_width_m[1],
        ];
        let mut fits = [LineFit::default(); 2];
        for kind in LineKind::BOTH {
            let i = kind.index();
            fits[i] = self.fit_marking(kind, segments[i], masks[i], mask_width, range_m);
            if kind == LineKind::Yellow {
                self.yellow_points = self.arc_points.len();
            }
        }
        let est = self.estimate(&mut fits);
        (fits, est)
    }

    fn fit_marking(
        &mut self,
        kind: LineKind,
        segments: &[Segment],
        mask: &[u8],
        mask_width: usize,
        range_m: f64,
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
            let n =
                ((len / SAMPLE_SPACING_PX).ceil() as usize).clamp(1, MAX_SAMPLES_PER_SEGMENT - 1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (x, y) = (seg.x1 as f64 + t * dx, seg.y1 as f64 + t * dy);
                if let Some(p) = self.edge_to_ground(x, y)
                    && p.0 <= range_m
                {
                    self.points.push((p.0 + to_tape.0, p.1 + to_tape.1));
                }
            }
        }
        if self.points.len() < MIN_POINTS {
            return fit;
        }
        // Evenly thinned to at most MAX_ARC_POINTS per marking: the arc fit's cost is linear in
        // its points, and samples along one segment share its errors anyway.
        let stride = self.points.len().div_ceil(MAX_ARC_POINTS);
        self.arc_points
            .extend(self.points.iter().step_by(stride).map(|&(x, y)| ArcPoint {
                x,
                y,
                shift: -shift_m,
                side: -shift_m.signum(),
                weight: 1.0,
            }));
        fit.points = self.points.len();
        fit.found = true;
        fit
    }

    /// Combine the markings into the lane estimate (frame fields left at 0): the lane arc
    /// fitted to both markings' points from several starts (the last frame's arc, each
    /// marking alone, straight ahead) in each of the road's shapes, the one of lowest robust
    /// cost kept. A marking counts as found when enough of its points fit that arc. Budget:
    /// ≤ 1 ms at the default config (`ducklane bench` prints the lines stage); no allocation.
    fn estimate(&mut self, fits: &mut [LineFit; 2]) -> LaneEstimate {
        let mut est = LaneEstimate::default();
        // A curvature is fitted only when the points extend far enough (in any direction: a
        // curve seen from its entry runs across the view).
        let extent = {
            let (x0, x1, y0, y1) = self.arc_points.iter().fold(
                (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
                |(x0, x1, y0, y1), p| (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y)),
            );
            (x1 - x0).hypot(y1 - y0)
        };
        let yellow_points = self.yellow_points;
        // Each marking has the same say, however many points it has: white's points include
        // side roads' edges at an intersection, which must not outvote the centre line.
        let counts = [yellow_points, self.arc_points.len() - yellow_points];
        let most = counts[0].max(counts[1]) as f64;
        for (i, p) in self.arc_points.iter_mut().enumerate() {
            let n = counts[(i >= yellow_points) as usize] as f64;
            p.weight = (most / n.max(1.0)).min(MAX_MARKING_WEIGHT);
        }
        let prior = ArcPrior::default();
        let starts = [
            self.last_arc,
            principal_line(&self.arc_points[..yellow_points]),
            principal_line(&self.arc_points[yellow_points..]),
            Some(LaneArc::default()),
        ];
        let fit = |start: LaneArc, curved: bool| {
            fit_arc(
                &self.arc_points,
                start,
                &prior,
                curved,
                ARC_ITERATIONS,
                MIN_POINTS,
            )
        };
        // The road's own shapes first (straight, the left and the right bend), each from every
        // start, then the curvature left free from the best of them, kept if it pays for itself.
        let curvable = extent >= self.min_curve_span_m;
        let bends: &[f64] = if curvable { &self.bend_curvatures } else { &[] };
        let by_shape = |kappa: f64| {
            lowest_cost(
                starts
                    .iter()
                    .flatten()
                    .map(|s| fit(LaneArc { kappa, ..*s }, false)),
            )
        };
        let straight = by_shape(0.0);
        let mut best =
            lowest_cost(std::iter::once(straight).chain(bends.iter().map(|&k| by_shape(k))));
        if curvable
            && let Some(b) = best
            && let Some(free) = fit(b.arc, true)
            && free.cost + FREE_CURVATURE_COST < b.cost
        {
            best = Some(free);
        }
        // The centre line decides the road's shape: a bend that the yellow line does not follow
        // as well as the straight lane does is a side road's white edge at an intersection.
        if let (Some(b), Some(s)) = (best, straight)
            && b.arc.kappa != 0.0
            && s.inliers[0] >= MIN_POINTS
            && (b.inliers[0] as f64) < YELLOW_KEPT * s.inliers[0] as f64
        {
            best = straight;
        }
        let curved = best.is_some_and(|b| b.arc.kappa != 0.0);
        self.last_arc = best.map(|b| b.arc);
        let Some(arc) = best else {
            for fit in fits.iter_mut() {
                fit.found = false;
            }
            return est;
        };
        self.pitch
            .observe(&self.arc_points, yellow_points, &arc.arc, arc.width_delta_m);
        let inliers = arc.inliers;
        let mut miss = 1.0;
        for (i, fit) in fits.iter_mut().enumerate() {
            fit.found = inliers[i] >= MIN_POINTS;
            fit.confidence = if fit.found {
                (inliers[i] as f64 / 24.0).min(1.0) as f32
            } else {
                0.0
            };
            miss *= 1.0 - fit.confidence as f64;
        }
        est.found = LinesFound {
            yellow: fits[0].found,
            white: fits[1].found,
        };
        if est.found.yellow && est.found.white {
            self.lane_width_m = (self.lane_width_m + LANE_WIDTH_GAIN * arc.width_delta_m).clamp(
                self.nominal_lane_width_m - MAX_LANE_WIDTH_CHANGE_M,
                self.nominal_lane_width_m + MAX_LANE_WIDTH_CHANGE_M,
            );
        }
        est.paper_angle_rad = if fits[0].found {
            fits[0].paper_angle_rad
        } else {
            None
        };
        if !est.found.any() {
            return est;
        }
        est.heading_rad = arc.arc.theta as f32;
        est.offset_m = arc.arc.d as f32;
        est.curvature_per_m = curved.then_some(arc.arc.kappa as f32);
        est.confidence = ((1.0 - miss) * (-arc.rms_m / 0.02).exp()).clamp(0.0, 1.0) as f32;
        let c = &arc.covariance;
        est.std = LaneStd {
            offset_m: c[(0, 0)].max(0.0).sqrt() as f32,
            heading_rad: c[(1, 1)].max(0.0).sqrt() as f32,
            curvature_per_m: if curved {
                c[(2, 2)].max(0.0).sqrt() as f32
            } else {
                0.0
            },
        };
        est
    }
}

/// The fit of lowest cost among `fits`.
fn lowest_cost(fits: impl Iterator<Item = Option<ArcFit>>) -> Option<ArcFit> {
    fits.flatten().min_by(|a, b| a.cost.total_cmp(&b.cost))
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

/// The least-squares image line `x = p + q·y` through the segments' endpoints (ROI pixels,
/// [`XOnY`]: the ends of yellow dashes across it barely tilt it), with the rows it spans:
/// `(p, q, y_top, y_bottom)`.
pub fn image_line(segments: &[Segment]) -> Option<(f64, f64, f64, f64)> {
    let mut fit = XOnY::default();
    let (mut y_top, mut y_bottom) = (f64::MAX, f64::MIN);
    for seg in segments {
        for (x, y) in [(seg.x1, seg.y1), (seg.x2, seg.y2)] {
            let (x, y) = (x as f64, y as f64);
            fit.add(x, y);
            y_top = y_top.min(y);
            y_bottom = y_bottom.max(y);
        }
    }
    let (p, q) = fit.line()?;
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
    use crate::config::Config;
    use crate::hal::PixelFormat;

    fn seg(x1: i32, y1: i32, x2: i32, y2: i32) -> Segment {
        Segment { x1, y1, x2, y2 }
    }

    /// The fitter of the default configuration (640×480 camera, its ROI).
    fn fitter() -> LaneFitter {
        let c = Config::default();
        let v = &c.vision;
        let (w, h) = (c.camera.width, c.camera.height);
        let roi = RoiGeometry::new(w, h, PixelFormat::Rgb24, v.roi_top_fraction, v.decimation);
        let camera = c.camera_projection(w, h);
        let floor = Arc::new(FloorTable::new(&camera, &roi));
        LaneFitter::new(v, camera, floor, roi)
    }

    /// A straight lane as seen by a robot `offset_m` left of its lane centre, pointing
    /// `heading_rad` left of the lane: each tape's two edges as segments (from the nearest to
    /// the farthest of their floor points that the ROI shows) and each tape's mask (the ROI
    /// pixels whose floor point lies on the tape), by [`LineKind::index`].
    fn straight_lane_view(
        f: &LaneFitter,
        offset_m: f64,
        heading_rad: f64,
    ) -> ([Vec<Segment>; 2], [Vec<u8>; 2]) {
        let v = Config::default().vision;
        let half_lane = v.lane_width_m / 2.0;
        // Tape centre (left of the lane centre) and half width, yellow then white.
        let tapes = [
            (half_lane + v.yellow_width_m / 2.0, v.yellow_width_m / 2.0),
            (-(half_lane + v.white_width_m / 2.0), v.white_width_m / 2.0),
        ];
        let (sin, cos) = heading_rad.sin_cos();
        let to_robot = |s: f64, y: f64| {
            let dy = y - offset_m;
            (cos * s + sin * dy, -sin * s + cos * dy)
        };
        let to_lane = |x: f64, y: f64| (cos * x - sin * y, sin * x + cos * y + offset_m);
        let (w, h) = (f.roi.width as usize, f.roi.height as usize);
        let mut segments = [Vec::new(), Vec::new()];
        let mut masks = [vec![0u8; w * h], vec![0u8; w * h]];
        for (k, &(centre, half)) in tapes.iter().enumerate() {
            for edge in [centre - half, centre + half] {
                // The edge's pixels in view, nearest to farthest, every centimetre of floor.
                let in_view: Vec<(i32, i32)> = (10..=60)
                    .filter_map(|cm| {
                        let (x, y) = to_robot(cm as f64 / 100.0, edge);
                        let (u, v) = f.ground_to_roi(x, y)?;
                        let (u, v) = (u.round() as i32, v.round() as i32);
                        ((0..w as i32).contains(&u) && (0..h as i32).contains(&v)).then_some((u, v))
                    })
                    .collect();
                let (&(xa, ya), &(xb, yb)) = (in_view.first().unwrap(), in_view.last().unwrap());
                segments[k].push(seg(xa, ya, xb, yb));
            }
            for row in 0..h {
                for col in 0..w {
                    if let Some((x, y)) = f.roi_to_ground(col as f64 + 0.5, row as f64 + 0.5) {
                        let (_, lateral) = to_lane(x, y);
                        if (lateral - centre).abs() <= half {
                            masks[k][row * w + col] = 255;
                        }
                    }
                }
            }
        }
        (segments, masks)
    }

    fn estimate(offset_m: f64, heading_rad: f64) -> LaneEstimate {
        let mut f = fitter();
        let (segments, masks) = straight_lane_view(&f, offset_m, heading_rad);
        let w = f.roi.width as usize;
        f.run(
            [&segments[0], &segments[1]],
            [&masks[0], &masks[1]],
            w,
            None,
        )
        .1
    }

    #[test]
    fn ground_and_roi_projections_invert_each_other() {
        let f = fitter();
        for (x, y) in [(0.2, 0.0), (0.35, 0.1), (0.5, -0.12)] {
            let (u, v) = f.ground_to_roi(x, y).unwrap();
            let (x2, y2) = f.roi_to_ground(u, v).unwrap();
            // Through the floor table: bilinear between pixel corners.
            assert!((x2 - x).abs() < 1e-4 && (y2 - y).abs() < 1e-4, "{x2}, {y2}");
        }
        // Left of the robot is left in the image; further ahead is higher up.
        let (left, _) = f.ground_to_roi(0.3, 0.05).unwrap();
        let (right, _) = f.ground_to_roi(0.3, -0.05).unwrap();
        assert!(left < right);
        let (_, near) = f.ground_to_roi(0.2, 0.0).unwrap();
        let (_, far) = f.ground_to_roi(0.5, 0.0).unwrap();
        assert!(far < near);
    }

    #[test]
    fn a_centred_robot_on_a_straight_lane_is_found_centred_and_straight() {
        let e = estimate(0.0, 0.0);
        assert!(e.found.yellow && e.found.white, "{e:?}");
        assert!(e.offset_m.abs() < 0.01, "offset {}", e.offset_m);
        assert!(e.heading_rad.abs() < 0.02, "heading {}", e.heading_rad);
        assert!(e.curvature_per_m.is_none_or(|k| k.abs() < 0.5), "{e:?}");
        assert!(e.confidence > 0.5, "{e:?}");
    }

    #[test]
    fn offset_and_heading_have_the_sign_convention_of_lane_rs() {
        // Left of the lane centre: positive offset; pointing left of the lane: positive heading.
        for (offset, heading) in [(0.04, 0.0), (-0.04, 0.0), (0.0, 0.15), (0.0, -0.15)] {
            let e = estimate(offset, heading);
            assert!(e.found.any(), "{offset}, {heading}: {e:?}");
            assert!(
                (e.offset_m as f64 - offset).abs() < 0.015,
                "offset {offset}: estimated {}",
                e.offset_m
            );
            assert!(
                (e.heading_rad as f64 - heading).abs() < 0.05,
                "heading {heading}: estimated {}",
                e.heading_rad
            );
        }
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
