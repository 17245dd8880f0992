//! The camera's pitch, followed online from the road: on a straight lane the two markings are
//! parallel, and a pitch other than the configured one projects them onto the floor no longer
//! parallel (a camera that looks further down than configured: they diverge ahead). Each
//! frame fitted as a straight lane with both markings, each of them straight within the view,
//! measures the pitch change that makes them parallel; a running estimate takes a small share
//! of it, and every floor point of the lane fit is re-projected through it.
//!
//! A focal length other than the configured one spreads the markings too, and the estimate
//! absorbs it as an effective pitch: one that makes them parallel, which leaves the floor's
//! scale as the focal length and the mount height set it. (Parallelism and the lane's width
//! cannot tell the focal length from the height apart, and a two-parameter fit of them
//! amplifies the height's error into the focal length's.)
//!
//! The re-projection turns a floor point seen at the configured pitch back into its ray from the
//! optical centre, rotates the ray about the camera's lateral axis by the correction, and meets
//! the floor again: exact for a pinhole at any distortion (the ray of a pixel does not depend
//! on the pitch). Fixed-size state, no allocation.

use super::lane_model::{ArcPoint, LaneArc};
use super::least_squares::XOnY;

/// The share of one frame's measured correction that the running estimate takes.
const GAIN: f64 = 0.05;
/// The largest correction \[rad\] (8°). gym-duckietown's randomisation draws the pitch within
/// ±3.8° and the field of view within ±20 %; most draws call for less, a steep and narrow
/// camera for up to about 7.6°.
const MAX_CORRECTION_RAD: f64 = 0.14;
/// Points of each marking within this of the marking's own line are measured \[m\].
const INLIER_M: f64 = 0.03;
/// A marking's line is first fitted to its points within this of their place on the arc \[m\]:
/// under a 7° pitch error the markings diverge by ~0.3 m per metre ahead, and their points
/// 0.15-0.5 m ahead stray up to ~5 cm from a parallel lane's places.
const NEAR_PLACE_M: f64 = 0.08;
/// Each marking needs this many inlier points spanning this much floor along the lane.
const MIN_POINTS: usize = 16;
const MIN_SPAN_M: f64 = 0.15;
/// A marking whose points across the lane have a quadratic term (against the distance along
/// it) above this \[1/m\] bends within the view, and the frame measures nothing.
const MAX_BEND_PER_M: f64 = 0.25;
/// The pitch step of the secant's second point \[rad\].
const PROBE_RAD: f64 = 0.01;

/// The running pitch correction and the camera geometry it needs.
#[derive(Clone, Copy, Debug)]
pub struct PitchCorrection {
    /// Optical centre above the floor and ahead of the axle \[m\]; `None` (no correction) for a
    /// projection that is not the camera model (a Duckietown calibration measured the pitch).
    camera: Option<(f64, f64)>,
    /// The correction \[rad\], positive = the camera looks further down than configured.
    delta_rad: f64,
    sin: f64,
    cos: f64,
    /// Frames that measured it.
    pub measured: u64,
}

impl PitchCorrection {
    /// No correction yet; `camera` as for the field.
    pub fn new(camera: Option<(f64, f64)>) -> PitchCorrection {
        PitchCorrection {
            camera,
            delta_rad: 0.0,
            sin: 0.0,
            cos: 1.0,
            measured: 0,
        }
    }

    /// Whether the pitch is followed at all (not for a Duckietown calibration).
    pub fn follows(&self) -> bool {
        self.camera.is_some()
    }

    /// The correction so far \[rad\].
    pub fn delta_rad(&self) -> f64 {
        self.delta_rad
    }

    /// Floor point `p` (seen at the configured pitch) at the corrected pitch.
    #[inline]
    pub fn apply(&self, p: (f64, f64)) -> Option<(f64, f64)> {
        if self.delta_rad == 0.0 {
            return Some(p);
        }
        self.rotate(p, self.sin, self.cos)
    }

    /// The floor point that [`PitchCorrection::apply`] takes to `p`.
    #[inline]
    pub fn unapply(&self, p: (f64, f64)) -> Option<(f64, f64)> {
        if self.delta_rad == 0.0 {
            return Some(p);
        }
        self.rotate(p, -self.sin, self.cos)
    }

    /// Floor point `p` re-projected with the camera pitched `delta_rad` further down.
    #[cfg(test)]
    fn repitch(&self, p: (f64, f64), delta_rad: f64) -> Option<(f64, f64)> {
        let (sin, cos) = delta_rad.sin_cos();
        self.rotate(p, sin, cos)
    }

    #[inline]
    fn rotate(&self, (x, y): (f64, f64), sin: f64, cos: f64) -> Option<(f64, f64)> {
        let Some((h, ahead)) = self.camera else {
            return Some((x, y));
        };
        let f = x - ahead;
        let (f2, z2) = (f * cos - h * sin, -f * sin - h * cos);
        if z2 >= -1e-6 {
            return None;
        }
        let s = -h / z2;
        Some((ahead + s * f2, s * y))
    }

    /// Measure the correction from a frame whose lane `arc` was fitted straight to `points`
    /// (the first `yellow` of them yellow, the rest white; already corrected by the running
    /// estimate) with the lane `width_delta_m` wider than the points' shifts say, and move the
    /// estimate a share of the way. Each marking is measured along its own straight line, found
    /// near its place on the arc, so markings that diverge under a large pitch error are
    /// measured too. Does nothing unless both markings have enough points on their lines along
    /// enough floor and each is straight within the view. Runs once per frame: six passes over
    /// the points (each marking's line twice, the bend test and the secant's two spreads), no
    /// allocation.
    pub fn observe(
        &mut self,
        points: &[ArcPoint],
        yellow: usize,
        arc: &LaneArc,
        width_delta_m: f64,
    ) {
        if self.camera.is_none() || arc.kappa != 0.0 {
            return;
        }
        let lane = LaneFrame::new(arc);
        let (yellow_points, white_points) = points.split_at(yellow);
        let (Some(yellow_line), Some(white_line)) = (
            MarkingLine::find(yellow_points, &lane, width_delta_m),
            MarkingLine::find(white_points, &lane, width_delta_m),
        ) else {
            return;
        };
        let markings = [(yellow_points, yellow_line), (white_points, white_line)];
        // A marking that bends within the view (a curve ahead fitted straight) is no straight
        // lane: its spread measures the bend, not the camera.
        let straight = |(marking, line): &(&[ArcPoint], MarkingLine)| {
            line.bend(marking, &lane)
                .is_some_and(|c| c.abs() < MAX_BEND_PER_M)
        };
        if !markings.iter().all(straight) {
            return;
        }
        let spread = |d: f64| self.spread(&markings, &lane, d);
        let (Some(at0), Some(at1)) = (spread(0.0), spread(PROBE_RAD)) else {
            return;
        };
        let slope = (at1 - at0) / PROBE_RAD;
        // Pitching down narrows the far lane: the spread falls with the correction.
        if slope >= -1e-3 {
            return;
        }
        let step = (-at0 / slope).clamp(-MAX_CORRECTION_RAD, MAX_CORRECTION_RAD);
        self.delta_rad =
            (self.delta_rad + GAIN * step).clamp(-MAX_CORRECTION_RAD, MAX_CORRECTION_RAD);
        (self.sin, self.cos) = self.delta_rad.sin_cos();
        self.measured += 1;
    }

    /// How much faster the yellow marking moves left than the white one per metre along the
    /// lane (0 for parallel markings), after re-projecting each marking's points on its line
    /// `delta_rad` further down; `None` if a marking has too few of them or too short a span.
    fn spread(
        &self,
        markings: &[(&[ArcPoint], MarkingLine); 2],
        lane: &LaneFrame,
        delta_rad: f64,
    ) -> Option<f64> {
        let (sin, cos) = delta_rad.sin_cos();
        let slope = |(marking, line): &(&[ArcPoint], MarkingLine)| {
            let mut fit = XOnY::default(); // across on along
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for p in marking.iter().filter(|p| line.holds(lane, p)) {
                let (along, across) = lane.along_across(self.rotate((p.x, p.y), sin, cos)?);
                fit.add(across, along);
                lo = lo.min(along);
                hi = hi.max(along);
            }
            if fit.count() < MIN_POINTS || hi - lo < MIN_SPAN_M {
                return None;
            }
            fit.line().map(|(_, q)| q)
        };
        Some(slope(&markings[0])? - slope(&markings[1])?)
    }
}

/// One marking's straight line in the lane's coordinates, `across = p + q·along`: fitted to
/// the points near the marking's place on the arc, then again to the points near that line.
#[derive(Clone, Copy, Debug)]
struct MarkingLine {
    p: f64,
    q: f64,
}

impl MarkingLine {
    /// The line of `marking` (points of one marking) in `lane`, whose width is `width_delta_m`
    /// more than the points' shifts say; `None` if too few points are near it.
    fn find(marking: &[ArcPoint], lane: &LaneFrame, width_delta_m: f64) -> Option<MarkingLine> {
        let place = marking.first()?.expected(width_delta_m);
        let near_place = MarkingLine { p: place, q: 0.0 };
        let first = near_place.refit(marking, lane, NEAR_PLACE_M)?;
        first.refit(marking, lane, INLIER_M)
    }

    /// Point `p`'s place along and across `lane`, and how far across it lies off the line.
    #[inline]
    fn place_of(&self, lane: &LaneFrame, p: &ArcPoint) -> (f64, f64, f64) {
        let (along, across) = lane.along_across((p.x, p.y));
        (along, across, across - self.p - self.q * along)
    }

    /// The line fitted to the points of `marking` within `band` of this one.
    fn refit(&self, marking: &[ArcPoint], lane: &LaneFrame, band: f64) -> Option<MarkingLine> {
        let mut fit = XOnY::default(); // across on along
        for p in marking {
            let (along, across, off) = self.place_of(lane, p);
            if off.abs() < band {
                fit.add(across, along);
            }
        }
        if fit.count() < MIN_POINTS {
            return None;
        }
        fit.line().map(|(p, q)| MarkingLine { p, q })
    }

    /// Whether point `p` lies on the line (within [`INLIER_M`]).
    #[inline]
    fn holds(&self, lane: &LaneFrame, p: &ArcPoint) -> bool {
        self.place_of(lane, p).2.abs() < INLIER_M
    }

    /// The quadratic coefficient of the points of `marking` on the line, across against along
    /// the lane \[1/m\]: half the curvature of a marking that bends within the view.
    fn bend(&self, marking: &[ArcPoint], lane: &LaneFrame) -> Option<f64> {
        let mut m = nalgebra::Matrix3::<f64>::zeros();
        let mut r = nalgebra::Vector3::<f64>::zeros();
        let mut n = 0usize;
        for p in marking {
            let (along, across, off) = self.place_of(lane, p);
            if off.abs() >= INLIER_M {
                continue;
            }
            let v = nalgebra::Vector3::new(1.0, along, along * along);
            m += v * v.transpose();
            r += v * across;
            n += 1;
        }
        if n < MIN_POINTS {
            return None;
        }
        m.lu().solve(&r).map(|c| c[2])
    }
}

/// Coordinates along and across a straight lane fit: from the arc's foot point, rotated by its
/// heading.
struct LaneFrame {
    origin: (f64, f64),
    sin: f64,
    cos: f64,
}

impl LaneFrame {
    fn new(arc: &LaneArc) -> LaneFrame {
        let (sin, cos) = arc.theta.sin_cos();
        LaneFrame {
            origin: (-arc.d * sin, -arc.d * cos),
            sin,
            cos,
        }
    }

    #[inline]
    fn along_across(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let (qx, qy) = (x - self.origin.0, y - self.origin.1);
        (qx * self.cos - qy * self.sin, qx * self.sin + qy * self.cos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAMERA: (f64, f64) = (0.108, 0.066);

    /// Points of a straight lane's two markings (yellow 0.12 m left, white 0.12 m right of the
    /// robot) 0.15-0.5 m ahead, as a camera pitched `error_rad` further down than configured
    /// reports them.
    fn seen_with_pitch_error(error_rad: f64) -> Vec<ArcPoint> {
        let truth = PitchCorrection::new(Some(CAMERA));
        let mut points = Vec::new();
        for (y, shift, side) in [(0.12, 0.12, 1.0), (-0.12, -0.12, -1.0)] {
            for i in 0..30 {
                let x = 0.15 + 0.35 * i as f64 / 29.0;
                // The configured camera sees the true point where the true one, pitched by the
                // error, would see it: undo the error.
                let (sx, sy) = truth.repitch((x, y), -error_rad).unwrap();
                points.push(ArcPoint {
                    x: sx,
                    y: sy,
                    shift,
                    side,
                    weight: 1.0,
                });
            }
        }
        points
    }

    /// Runs `frames` frames of `points` through a correction that starts at zero, each frame
    /// re-projected through the estimate so far, as the lane fitter does.
    fn follow(points: &[ArcPoint], width_delta_m: f64, frames: usize) -> PitchCorrection {
        let mut c = PitchCorrection::new(Some(CAMERA));
        for _ in 0..frames {
            let corrected: Vec<ArcPoint> = points
                .iter()
                .map(|p| {
                    let (x, y) = c.apply((p.x, p.y)).unwrap();
                    ArcPoint { x, y, ..*p }
                })
                .collect();
            c.observe(&corrected, 30, &LaneArc::default(), width_delta_m);
        }
        c
    }

    #[test]
    fn re_projection_round_trips_and_pitching_down_brings_the_floor_nearer() {
        let c = PitchCorrection::new(Some(CAMERA));
        let p = (0.4, 0.1);
        let down = c.repitch(p, 0.05).unwrap();
        assert!(down.0 < p.0 && down.1.abs() < p.1, "{down:?}");
        let back = c.repitch(down, -0.05).unwrap();
        assert!((back.0 - p.0).abs() < 1e-12 && (back.1 - p.1).abs() < 1e-12);
        // The running correction's inverse.
        let mut c = c;
        (c.delta_rad, c.sin, c.cos) = (0.05, 0.05f64.sin(), 0.05f64.cos());
        let there = c.apply(p).unwrap();
        assert!((there.0 - down.0).abs() < 1e-12 && (there.1 - down.1).abs() < 1e-12);
        let back = c.unapply(there).unwrap();
        assert!((back.0 - p.0).abs() < 1e-12 && (back.1 - p.1).abs() < 1e-12);
        // A calibrated projection is left alone.
        assert_eq!(PitchCorrection::new(None).repitch(p, 0.05), Some(p));
    }

    #[test]
    fn straight_markings_seen_with_a_pitch_error_lead_the_estimate_to_it() {
        for error in [0.06, -0.05] {
            let c = follow(&seen_with_pitch_error(error), 0.0, 200);
            assert!(
                (c.delta_rad() - error).abs() < 2e-3,
                "error {error}: estimate {}",
                c.delta_rad()
            );
            assert_eq!(c.measured, 200);
        }
    }

    #[test]
    fn markings_that_diverge_far_from_a_lane_adapted_to_them_are_measured_on_their_own_lines() {
        // 4.9° down: the markings diverge by ~0.2 m per metre ahead, and the lane they were
        // sorted against is 3 cm narrower than the fit measures it. Near their places on the
        // arc, within 3 cm, too few points remain to measure: on its own line, each marking
        // has all of them.
        let error = 0.085;
        let mut points = seen_with_pitch_error(error);
        for p in points.iter_mut() {
            p.shift -= 0.015 * p.side;
        }
        let c = follow(&points, 0.03, 300);
        assert!(
            (c.delta_rad() - error).abs() < 2e-3,
            "estimate {} after {} frames",
            c.delta_rad(),
            c.measured
        );
    }

    #[test]
    fn markings_that_bend_within_the_view_measure_nothing_under_a_straight_fit() {
        // A left bend of radius 1.4 m starting in view, fitted straight. The inner (yellow)
        // marking turns sharper than the outer one, so the spread measures the bend.
        let mut points = seen_with_pitch_error(0.0);
        for p in points.iter_mut() {
            let into_bend = (p.x - 0.15).max(0.0);
            p.y += into_bend * into_bend / (2.0 * (1.4 - p.shift));
        }
        let mut c = PitchCorrection::new(Some(CAMERA));
        c.observe(&points, 30, &LaneArc::default(), 0.0);
        assert_eq!((c.measured, c.delta_rad()), (0, 0.0));
    }

    #[test]
    fn a_bend_or_a_lone_marking_measures_nothing() {
        let points = seen_with_pitch_error(0.05);
        let mut c = PitchCorrection::new(Some(CAMERA));
        c.observe(
            &points,
            30,
            &LaneArc {
                kappa: 2.5,
                ..LaneArc::default()
            },
            0.0,
        );
        c.observe(&points[..30], 30, &LaneArc::default(), 0.0);
        assert_eq!((c.measured, c.delta_rad()), (0, 0.0));
    }
}
