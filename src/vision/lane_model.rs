//! The lane as one arc: offset `d`, heading `θ` and curvature `κ` of the lane centre, fitted to
//! the tape-centre floor points of both markings at once.
//!
//! Duckietown roads are straight lines and quarter circles, so a circle through the lane centre
//! is the road's own shape, even on a curve that turns 90° within the view (a polynomial
//! `y(x)` cannot follow that, and extrapolating one back to the robot tilts the heading). Each
//! point carries the signed lateral distance its marking keeps from the lane centre (yellow left,
//! white right), so both markings pull on the same three numbers and a segment that fits neither
//! is an outlier by the lane's own geometry: the fit is iteratively reweighted Gauss-Newton with
//! Tukey's biweight, which gives such points zero weight. It returns the covariance of the three
//! numbers, which the lane filter uses as the measurement noise.
//!
//! Signed distance of a floor point from the lane centre arc (robot frame, x ahead, y left; the
//! sign convention of `lane.rs`): with the foot point `P₀ = −d·n`, the lane direction
//! `u = (cos θ, −sin θ)` and its left normal `n = (sin θ, cos θ)`, and `a = (q − P₀)·n`,
//! `b = (q − P₀)·u`, the distance is `s = (2a − κ(a² + b²)) / (1 + √((1 − κa)² + κ²b²))`,
//! exact for a circle and well-conditioned as `κ → 0` (where it is `a`).

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

/// The lane centre relative to the robot, in the convention of `lane.rs`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LaneArc {
    /// Offset of the robot from the lane centre \[m\], positive = robot left of centre.
    pub d: f64,
    /// Heading of the robot relative to the lane \[rad\], positive = robot points left.
    pub theta: f64,
    /// Curvature of the lane \[1/m\], positive = bends left.
    pub kappa: f64,
}

impl LaneArc {
    /// Signed lateral distance of floor point (x, y) from the lane centre \[m\], + left.
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        self.evaluator().distance(x, y)
    }

    /// The arc with its trigonometry done once, for many [`ArcEval::distance`] calls.
    #[inline]
    pub fn evaluator(&self) -> ArcEval {
        let (sin, cos) = self.theta.sin_cos();
        ArcEval {
            sin,
            cos,
            d: self.d,
            kappa: self.kappa,
        }
    }

    /// The lane centre point `s` metres along the lane from the robot's foot point (robot frame).
    pub fn point_along(&self, s: f64) -> (f64, f64) {
        let (sn, cs) = self.theta.sin_cos();
        let (p0x, p0y) = (-self.d * sn, -self.d * cs);
        let (ux, uy, nx, ny) = (cs, -sn, sn, cs);
        let k = self.kappa;
        let (along, across) = if (k * s).abs() < 1e-6 {
            (s, k * s * s / 2.0)
        } else {
            ((k * s).sin() / k, (1.0 - (k * s).cos()) / k)
        };
        (
            p0x + along * ux + across * nx,
            p0y + along * uy + across * ny,
        )
    }

    fn with(self, delta: &Vector3<f64>) -> LaneArc {
        LaneArc {
            d: self.d + delta[0],
            theta: self.theta + delta[1],
            kappa: self.kappa + delta[2],
        }
    }
}

/// A [`LaneArc`] ready for evaluation: ~15 flops and one square root per point.
#[derive(Clone, Copy, Debug)]
pub struct ArcEval {
    sin: f64,
    cos: f64,
    d: f64,
    kappa: f64,
}

impl ArcEval {
    /// See [`LaneArc::distance`].
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        let (wx, wy) = (x + self.d * self.sin, y + self.d * self.cos);
        let a = wx * self.sin + wy * self.cos;
        let b = wx * self.cos - wy * self.sin;
        let k = self.kappa;
        let root = ((1.0 - k * a) * (1.0 - k * a) + k * k * b * b).sqrt();
        (2.0 * a - k * (a * a + b * b)) / (1.0 + root)
    }
}

/// One floor point and the lateral distance its marking keeps from the lane centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArcPoint {
    pub x: f64,
    pub y: f64,
    /// Expected signed distance from the lane centre \[m\], + left (yellow > 0, white < 0), at
    /// the prior's lane width.
    pub shift: f64,
    /// +1 for a marking left of the lane centre, −1 right of it: a lane wider by `Δw` moves the
    /// point's expected distance by `side·Δw/2`.
    pub side: f64,
    /// How much the point counts (1 = one sample).
    pub weight: f64,
}

impl ArcPoint {
    /// The expected distance from the lane centre for a lane `width_delta` wider than the
    /// prior's.
    #[inline]
    pub(super) fn expected(&self, width_delta: f64) -> f64 {
        self.shift + 0.5 * self.side * width_delta
    }
}

/// The result of [`fit_arc`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArcFit {
    pub arc: LaneArc,
    /// How much wider the lane is than the prior's width \[m\] (the markings' separation,
    /// measured where both are seen; the prior's value, 0, where one is).
    pub width_delta_m: f64,
    /// Covariance of (d, θ, κ) \[m², rad², m⁻²\] (and cross terms).
    pub covariance: Matrix3<f64>,
    /// Points within [`TUKEY_C_M`] of their place on the arc: of the marking left of the lane
    /// centre (yellow), and of the one right of it (white).
    pub inliers: [usize; 2],
    /// Weighted RMS residual of the inliers \[m\].
    pub rms_m: f64,
    /// Robust cost (Tukey's ρ over the points, in units of an observation's variance, plus the
    /// prior's χ²): lower explains the points better.
    pub cost: f64,
}

/// Largest |κ| the fit may return \[1/m\]: tighter than any Duckietown curve (lane centre radius
/// ≥ 0.14 m), so a diverging step is caught.
pub const MAX_KAPPA: f64 = 8.0;
/// Tukey's biweight tuning constant \[m\]: residuals beyond it get zero weight. A fifth of the
/// distance between the two markings' lane-centre hypotheses of one tape (~0.23 m).
pub const TUKEY_C_M: f64 = 0.04;
/// The constant of the first iteration \[m\], halved each step down to [`TUKEY_C_M`], so that a
/// start far from the truth (a tight curve fitted from a straight start) still sees its points.
pub const TUKEY_C_START_M: f64 = 0.16;
/// Standard deviation assumed for one floor point's lateral position \[m\] (pixel footprint
/// at mid-range plus tape edge noise); scales the covariance.
pub const POINT_SIGMA_M: f64 = 0.01;
/// Samples along one segment share its errors: one independent observation per this many.
pub const POINTS_PER_OBSERVATION: f64 = 4.0;

/// What is known of the lane before a frame is seen: the robot drives on it, roughly along it.
/// Added to the fit as pseudo-observations, so that of two explanations of the same points the
/// plausible one wins: dashes running across the view are a curve ahead, not a straight lane
/// crossing the robot's path at 60°.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArcPrior {
    pub mean: LaneArc,
    /// Standard deviations of d \[m\], θ \[rad\], κ \[1/m\] and of the lane width \[m\].
    pub std: [f64; 4],
}

impl Default for ArcPrior {
    /// A robot within a lane width of its lane centre, within ~25° of its direction, on a road
    /// of Duckietown curves (|κ| ≤ ~7 m⁻¹: the curvature is hardly constrained).
    fn default() -> Self {
        ArcPrior {
            mean: LaneArc::default(),
            std: [0.1, 0.3, 10.0, 0.03],
        }
    }
}

/// One independent observation's variance \[m²\]: POINTS_PER_OBSERVATION samples share one
/// error of POINT_SIGMA_M.
const OBSERVATION_VARIANCE: f64 = POINT_SIGMA_M * POINT_SIGMA_M * POINTS_PER_OBSERVATION;

impl ArcPrior {
    /// The prior's information on (d, θ, κ, Δw), in units of one observation's.
    fn information(&self) -> Vector4<f64> {
        Vector4::from_fn(|i, _| OBSERVATION_VARIANCE / (self.std[i] * self.std[i]))
    }
}

/// Fits the lane arc to `points` from `start` by Tukey-weighted Gauss-Newton (`iterations`
/// steps) under `prior`. `fit_curvature = false` holds κ at `start.kappa`. `None` if fewer than
/// `min_inliers` points keep a weight, or the normal equations are singular. Budget: ~25 ns per
/// point and iteration; no allocation.
pub fn fit_arc(
    points: &[ArcPoint],
    start: LaneArc,
    prior: &ArcPrior,
    fit_curvature: bool,
    iterations: usize,
    min_inliers: usize,
) -> Option<ArcFit> {
    let prior_info = prior.information();
    let mut arc = start;
    let mut width = 0.0;
    let mut c = TUKEY_C_START_M;
    for _ in 0..iterations.max(1) {
        let mut sums = Sums::of(points, &arc, width, c, fit_curvature);
        if sums.total_inliers() < min_inliers {
            return None;
        }
        let offset = Vector4::new(
            arc.d - prior.mean.d,
            arc.theta - prior.mean.theta,
            arc.kappa - prior.mean.kappa,
            width,
        );
        for k in 0..4 {
            sums.information[(k, k)] += prior_info[k];
            sums.gradient[k] += prior_info[k] * offset[k];
        }
        if !fit_curvature {
            sums.information[(2, 2)] = 1.0;
            sums.gradient[2] = 0.0;
        }
        let step = sums.information.lu().solve(&sums.gradient)?;
        arc = arc.with(&Vector3::new(-step[0], -step[1], -step[2]));
        arc.kappa = arc.kappa.clamp(-MAX_KAPPA, MAX_KAPPA);
        width -= step[3];
        let converged = c <= TUKEY_C_M && step.amax() < CONVERGED_STEP;
        c = (c / 2.0).max(TUKEY_C_M);
        if converged {
            break;
        }
    }
    score(points, arc, width, prior, fit_curvature, min_inliers)
}

/// One pass of Tukey-weighted sums over the points at `arc` (and lane `width` delta), with
/// Tukey constant `c`: what a Gauss-Newton step and the final score are made of.
struct Sums {
    /// Σ w·j·jᵀ and Σ w·j·e over (d, θ, κ, Δw).
    information: Matrix4<f64>,
    gradient: Vector4<f64>,
    /// Points within `c` of their place, left (yellow) and right (white) of the lane centre.
    inliers: [usize; 2],
    /// Σ w, Σ w·e² and Tukey's Σ ρ(e).
    weight: f64,
    weighted_square: f64,
    rho: f64,
}

impl Sums {
    fn of(points: &[ArcPoint], arc: &LaneArc, width: f64, c: f64, fit_curvature: bool) -> Sums {
        let here = arc.evaluator();
        let nudged = nudged(arc);
        let mut sums = Sums {
            information: Matrix4::zeros(),
            gradient: Vector4::zeros(),
            inliers: [0; 2],
            weight: 0.0,
            weighted_square: 0.0,
            rho: 0.0,
        };
        let mut r = Residuals::default();
        for chunk in points.chunks(CHUNK) {
            r.compute(chunk, &here, &nudged, width, c, fit_curvature);
            for (i, p) in chunk.iter().enumerate() {
                let (e, u) = (r.e[i], r.u[i]);
                if u.abs() >= 1.0 {
                    sums.rho += p.weight * c * c / 6.0;
                    continue;
                }
                let w = p.weight * (1.0 - u * u).powi(2);
                let j = Vector4::new(r.j[0][i], r.j[1][i], r.j[2][i], -0.5 * p.side);
                sums.information += w * j * j.transpose();
                sums.gradient += w * j * e;
                sums.inliers[(p.side < 0.0) as usize] += 1;
                sums.weight += w;
                sums.weighted_square += w * e * e;
                sums.rho += p.weight * c * c / 6.0 * (1.0 - (1.0 - u * u).powi(3));
            }
        }
        sums
    }

    fn total_inliers(&self) -> usize {
        self.inliers[0] + self.inliers[1]
    }
}

/// The arc nudged in each of d, θ, κ, for the finite-difference Jacobian.
fn nudged(arc: &LaneArc) -> [ArcEval; 3] {
    [
        arc.with(&Vector3::new(H[0], 0.0, 0.0)).evaluator(),
        arc.with(&Vector3::new(0.0, H[1], 0.0)).evaluator(),
        arc.with(&Vector3::new(0.0, 0.0, H[2])).evaluator(),
    ]
}

/// Points whose residuals [`Residuals::compute`] takes in one pass.
const CHUNK: usize = 32;

/// Residuals of up to [`CHUNK`] points and their finite-difference Jacobian in (d, θ, κ):
/// computed apart from the weighted sums, with no branch, so that the square roots and
/// divisions of many points are in flight (in SIMD lanes) at once instead of one chain per
/// point. Each lane does the scalar code's operations in its order: the same bits.
struct Residuals {
    e: [f64; CHUNK],
    /// `e / c`: Tukey's argument.
    u: [f64; CHUNK],
    /// ∂e/∂d, ∂e/∂θ, ∂e/∂κ (0 when the curvature is held).
    j: [[f64; CHUNK]; 3],
}

impl Default for Residuals {
    fn default() -> Self {
        Residuals {
            e: [0.0; CHUNK],
            u: [0.0; CHUNK],
            j: [[0.0; CHUNK]; 3],
        }
    }
}

impl Residuals {
    /// Fills the first `chunk.len()` entries for `chunk` at the arc `here` (and its `nudged`
    /// copies), lane `width` delta and Tukey constant `c`.
    #[inline]
    fn compute(
        &mut self,
        chunk: &[ArcPoint],
        here: &ArcEval,
        nudged: &[ArcEval; 3],
        width: f64,
        c: f64,
        fit_curvature: bool,
    ) {
        let (mut x, mut y, mut expected) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
        for (i, p) in chunk.iter().enumerate() {
            (x[i], y[i], expected[i]) = (p.x, p.y, p.expected(width));
        }
        let mut distance = [0.0; CHUNK];
        for i in 0..CHUNK {
            distance[i] = here.distance(x[i], y[i]);
            self.e[i] = distance[i] - expected[i];
            self.u[i] = self.e[i] / c;
        }
        for k in 0..3 {
            if k == 2 && !fit_curvature {
                self.j[k] = [0.0; CHUNK];
                continue;
            }
            for i in 0..CHUNK {
                self.j[k][i] = (nudged[k].distance(x[i], y[i]) - distance[i]) / H[k];
            }
        }
    }
}

/// A Gauss-Newton step this small in every parameter (0.1 mm, 0.1 mrad, 10⁻⁴ m⁻¹) ends the fit.
const CONVERGED_STEP: f64 = 1e-4;
/// Finite-difference steps of d \[m\], θ \[rad\] and κ \[1/m\].
const H: [f64; 3] = [1e-5, 1e-5, 1e-4];

/// The fit's statistics at `arc` (and lane `width` delta): inliers, RMS, covariance and the
/// robust cost.
fn score(
    points: &[ArcPoint],
    arc: LaneArc,
    width: f64,
    prior: &ArcPrior,
    fit_curvature: bool,
    min_inliers: usize,
) -> Option<ArcFit> {
    let sums = Sums::of(points, &arc, width, TUKEY_C_M, fit_curvature);
    if sums.total_inliers() < min_inliers {
        return None;
    }
    let rms = (sums.weighted_square / sums.weight.max(1e-12)).sqrt();
    let mut info = sums.information;
    let prior_info = prior.information();
    let mut prior_cost = 0.0;
    let values = [arc.d, arc.theta, arc.kappa, width];
    let means = [prior.mean.d, prior.mean.theta, prior.mean.kappa, 0.0];
    for k in 0..4 {
        let z = (values[k] - means[k]) / prior.std[k];
        prior_cost += z * z;
        info[(k, k)] += prior_info[k];
    }
    if !fit_curvature {
        info[(2, 2)] = 1.0;
    }
    // Residual variance: the nominal one, or the fit's own when worse.
    let scale = (rms * rms * POINTS_PER_OBSERVATION).max(OBSERVATION_VARIANCE);
    let full = info.try_inverse()? * scale;
    let mut covariance = full.fixed_view::<3, 3>(0, 0).into_owned();
    if !fit_curvature {
        for k in 0..3 {
            covariance[(2, k)] = 0.0;
            covariance[(k, 2)] = 0.0;
        }
    }
    let finite = values.iter().all(|v| v.is_finite());
    finite.then_some(ArcFit {
        arc,
        width_delta_m: width,
        covariance,
        inliers: sums.inliers,
        rms_m: rms,
        cost: sums.rho / OBSERVATION_VARIANCE + prior_cost,
    })
}

/// The straight lane through `points` by their principal axis (total least squares), pointing
/// ahead: a start for [`fit_arc`] that does not depend on which way the points run across the
/// view (a curve seen from its entry runs across it). `None` for fewer than two points.
pub fn principal_line(points: &[ArcPoint]) -> Option<LaneArc> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let (mx, my, ms) = points.iter().fold((0.0, 0.0, 0.0), |(x, y, s), p| {
        (x + p.x / n, y + p.y / n, s + p.shift / n)
    });
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - mx, p.y - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // The lane direction in the robot frame, then the robot's heading relative to it.
    let mut phi = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    if phi.cos() < 0.0 {
        phi += std::f64::consts::PI;
    }
    let theta = -phi;
    // On a straight lane the distance is x·sin θ + y·cos θ + d; at the mean point it is the
    // mean shift.
    let (sin, cos) = theta.sin_cos();
    Some(LaneArc {
        d: ms - (mx * sin + my * cos),
        theta,
        kappa: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of the lane centre of `arc`, moved by `shift` across it, `s` from 0.1 to 0.4 m.
    fn marking(arc: &LaneArc, shift: f64) -> Vec<ArcPoint> {
        (0..30)
            .map(|i| {
                let s = 0.1 + 0.01 * i as f64;
                let (x, y) = arc.point_along(s);
                let (x2, y2) = arc.point_along(s + 1e-4);
                let (tx, ty) = ((x2 - x) / 1e-4, (y2 - y) / 1e-4);
                let len = (tx * tx + ty * ty).sqrt();
                ArcPoint {
                    x: x - shift * ty / len,
                    y: y + shift * tx / len,
                    shift,
                    side: shift.signum(),
                    weight: 1.0,
                }
            })
            .collect()
    }

    #[test]
    fn distance_has_the_conventions_of_lane_rs() {
        // Robot 5 cm left of a straight lane's centre, pointing along it: the centre line is at
        // y = -0.05, so the robot's own position is +0.05 from it.
        let arc = LaneArc {
            d: 0.05,
            theta: 0.0,
            kappa: 0.0,
        };
        assert!((arc.distance(0.0, 0.0) - 0.05).abs() < 1e-12);
        assert!((arc.distance(0.3, -0.05)).abs() < 1e-12);
        // Heading left of the lane: the lane runs off to the robot's right.
        let arc = LaneArc {
            d: 0.0,
            theta: 0.2,
            kappa: 0.0,
        };
        let (x, y) = arc.point_along(0.3);
        assert!(y < 0.0 && (y / x + 0.2f64.tan()).abs() < 1e-9);
        // On a left bend of radius 0.5 m the centre a quarter turn on is at (0.5, 0.5).
        let arc = LaneArc {
            d: 0.0,
            theta: 0.0,
            kappa: 2.0,
        };
        let (x, y) = arc.point_along(std::f64::consts::FRAC_PI_2 * 0.5);
        assert!((x - 0.5).abs() < 1e-9 && (y - 0.5).abs() < 1e-9);
        // 0.4 m from the bend's centre (0, 0.5): 0.1 m inside it, which is to the left.
        assert!(
            (arc.distance(0.4, 0.5) - 0.1).abs() < 1e-9,
            "inside the bend = left"
        );
        assert!(
            (arc.distance(0.6, 0.5) + 0.1).abs() < 1e-9,
            "outside the bend = right"
        );
    }

    #[test]
    fn recovers_a_tight_curve_from_both_markings_and_ignores_an_outlier_marking() {
        for truth in [
            LaneArc {
                d: 0.03,
                theta: -0.15,
                kappa: -6.0,
            },
            LaneArc {
                d: -0.02,
                theta: 0.15,
                kappa: 2.2,
            },
            LaneArc {
                d: 0.0,
                theta: 0.05,
                kappa: 0.0,
            },
        ] {
            let mut points = marking(&truth, 0.117);
            points.extend(marking(&truth, -0.129));
            // The far lane's white edge, labelled as this lane's: 0.42 m off.
            let mut far = marking(&truth, 0.117 + 0.21 + 0.024);
            for p in &mut far {
                p.shift = -0.129;
                p.side = -1.0;
            }
            points.extend(far);
            // From the road's own shape nearest the truth (the fitter's bend hypotheses).
            let start = LaneArc {
                kappa: truth.kappa.round(),
                ..LaneArc::default()
            };
            let fit = fit_arc(&points, start, &ArcPrior::default(), true, 12, 10).unwrap();
            // Within the prior's pull on the curve's heading-curvature trade-off.
            assert!(
                (fit.arc.d - truth.d).abs() < 0.01
                    && (fit.arc.theta - truth.theta).abs() < 0.05
                    && (fit.arc.kappa - truth.kappa).abs() < 0.5,
                "{:?} vs {truth:?}",
                fit.arc
            );
            assert_eq!(fit.inliers, [30, 30], "the far edge has no weight");
            let sd = fit.covariance[(0, 0)].sqrt();
            assert!(sd > 1e-4 && sd < 0.02, "offset std {sd}");
        }
    }

    #[test]
    fn too_few_inliers_is_no_fit() {
        let points = marking(&LaneArc::default(), 0.117);
        assert!(
            fit_arc(
                &points[..5],
                LaneArc::default(),
                &ArcPrior::default(),
                true,
                5,
                10
            )
            .is_none()
        );
    }
}
