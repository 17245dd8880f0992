//! The lane state filter: offset `d`, heading `θ` and curvature `κ` of the lane over time, an
//! extended Kalman filter between perception and control.
//!
//! Prediction is the commanded motion in lane coordinates (`ḋ = v·sin θ`, `θ̇ = ω − v·κ`,
//! `κ̇ = 0`); the process noise grows with time and with the distance driven, most of it on `κ`,
//! which jumps where a straight tile meets a curve. Each frame's estimate is a measurement of all
//! three with its own covariance, gated by its Mahalanobis distance from the prediction: one
//! bad frame (a marking mistaken, a stop line) is refused and counted, and after
//! [`RESET_AFTER_REFUSALS`] refusals in a row the filter trusts perception again and restarts
//! from it (the prediction, not the road, was wrong: a bump, a slip, a start off the lane).
//! Fixed-size state: `Copy`, no allocation.

use nalgebra::{Matrix3, Vector3};

/// χ² with 3 degrees of freedom at 0.999: innovations beyond it are refused.
pub const GATE_CHI2: f64 = 16.27;
/// Consecutive refused measurements after which the filter restarts from the measurement.
pub const RESET_AFTER_REFUSALS: u32 = 4;
/// The gate of a heading-only measurement: χ²(1) at 0.999.
pub const HEADING_GATE_CHI2: f64 = 10.83;

/// The curvature's standard deviation before anything measured it \[1/m\]: no Duckietown lane
/// bends tighter than the right lane's ~0.17 m radius (5.9 m⁻¹). A start from an estimate
/// without curvature takes this, not the estimate's "unmeasured" variance: with that one a
/// heading seen a little off, at a start's low speed (where `θ̇ = ω − v·κ` ties θ to κ weakly),
/// became a bend of up to 27 m⁻¹.
pub const KAPPA_PRIOR_STD: f64 = 6.0;

/// Process noise of the filter: variance added per second and per metre driven.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessNoise {
    /// \[m²/s, rad²/s, m⁻²/s\]
    pub per_s: [f64; 3],
    /// \[m²/m, rad²/m, m⁻²/m\]
    pub per_m: [f64; 3],
}

impl Default for ProcessNoise {
    /// Wheel slip and unmodelled motor lag on `d` and `θ`; on `κ`, a change of a whole
    /// Duckietown curvature (~3-7 m⁻¹) within a few centimetres of a tile boundary.
    fn default() -> Self {
        ProcessNoise {
            per_s: [2e-4, 2e-2, 1.0],
            per_m: [1e-3, 5e-2, 120.0],
        }
    }
}

/// What became of a measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gate {
    /// The first measurement: the filter starts from it.
    Started,
    Accepted,
    /// Too far from the prediction; the state is unchanged.
    Refused,
    /// Refused too often in a row: the filter restarted from this measurement.
    Restarted,
}

/// The filter's state at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneFilter {
    /// (d \[m\], θ \[rad\], κ \[1/m\]), signs of `lane.rs`.
    pub x: Vector3<f64>,
    pub p: Matrix3<f64>,
    pub noise: ProcessNoise,
    started: bool,
    refusals: u32,
    /// Measurements refused since the start.
    pub refused_total: u64,
}

impl LaneFilter {
    pub fn new(noise: ProcessNoise) -> LaneFilter {
        LaneFilter {
            x: Vector3::zeros(),
            p: Matrix3::identity(),
            noise,
            started: false,
            refusals: 0,
            refused_total: 0,
        }
    }

    /// Whether a measurement has been taken since the start (or the last [`Self::clear`]).
    pub fn started(&self) -> bool {
        self.started
    }

    /// Forget the state (the lane was lost for good): the next start takes an unmeasured
    /// curvature as the prior's mean, straight, not the lane of before the loss.
    pub fn clear(&mut self) {
        self.x = Vector3::zeros();
        self.started = false;
        self.refusals = 0;
    }

    /// Advance the state by `dt_s` under forward speed `v` \[m/s\] and yaw rate `omega`
    /// \[rad/s\].
    pub fn predict(&mut self, v: f64, omega: f64, dt_s: f64) {
        if !self.started || dt_s <= 0.0 {
            return;
        }
        let (d, theta, kappa) = (self.x[0], self.x[1], self.x[2]);
        self.x = Vector3::new(
            d + v * theta.sin() * dt_s,
            theta + (omega - v * kappa) * dt_s,
            kappa,
        );
        let f = Matrix3::new(
            1.0,
            v * theta.cos() * dt_s,
            0.0,
            0.0,
            1.0,
            -v * dt_s,
            0.0,
            0.0,
            1.0,
        );
        let driven = v.abs() * dt_s;
        let q = Matrix3::from_diagonal(&Vector3::from_fn(|i, _| {
            self.noise.per_s[i] * dt_s + self.noise.per_m[i] * driven
        }));
        self.p = f * self.p * f.transpose() + q;
    }

    /// Take a measurement `z` = (d, θ, κ) with covariance `r`.
    pub fn update(&mut self, z: Vector3<f64>, r: Matrix3<f64>) -> Gate {
        if !self.started {
            self.restart(z, r);
            return Gate::Started;
        }
        if !self.take(z, r, GATE_CHI2) {
            return self.refuse(z, r);
        }
        self.refusals = 0;
        Gate::Accepted
    }

    /// Take measurement `z` with covariance `r` through the same gate as [`LaneFilter::update`]
    /// (a started filter), but a refusal is not counted towards a restart: for stretches where
    /// wrong measurements can persist (inside an intersection). Returns whether it was taken.
    pub fn update_without_restart(&mut self, z: Vector3<f64>, r: Matrix3<f64>) -> bool {
        self.started && self.take(z, r, GATE_CHI2)
    }

    /// The Kalman update with `z` and `r` if the innovation's squared Mahalanobis distance is
    /// at most `gate_chi2`.
    fn take(&mut self, z: Vector3<f64>, r: Matrix3<f64>, gate_chi2: f64) -> bool {
        let innovation = z - self.x;
        let Some(s_inv) = (self.p + r).try_inverse() else {
            return false;
        };
        let mahalanobis2 = (innovation.transpose() * s_inv * innovation)[0];
        if mahalanobis2.is_nan() || mahalanobis2 > gate_chi2 {
            return false;
        }
        let k = self.p * s_inv;
        self.x += k * innovation;
        // Joseph form: stays symmetric and positive definite.
        let i_k = Matrix3::identity() - k;
        self.p = i_k * self.p * i_k.transpose() + k * r * k.transpose();
        true
    }

    /// Hold the curvature at `kappa_per_m`, known exactly: its variance and its covariances
    /// with d and θ are zeroed, so no update moves it until the prediction's process noise
    /// makes it uncertain again. For a stretch whose shape is known (straight across an
    /// intersection): a measurement without curvature still moves κ through its covariance
    /// with θ (θ̇ = ω − v·κ), and a heading seen off by a few degrees becomes a bend.
    pub fn hold_curvature(&mut self, kappa_per_m: f64) {
        self.x[2] = kappa_per_m;
        self.p.row_mut(2).fill(0.0);
        self.p.column_mut(2).fill(0.0);
    }

    /// A measurement of the heading alone, `heading_rad` with variance `var`, gated at
    /// [`HEADING_GATE_CHI2`]. A refusal is not counted towards a restart: the full
    /// measurements decide that. Returns whether it was taken.
    pub fn update_heading(&mut self, heading_rad: f64, var: f64) -> bool {
        let s = self.p[(1, 1)] + var;
        let innovation = heading_rad - self.x[1];
        let mahalanobis2 = innovation * innovation / s;
        if !self.started || mahalanobis2.is_nan() || mahalanobis2 > HEADING_GATE_CHI2 {
            return false;
        }
        let k = self.p.column(1) / s;
        self.x += k * innovation;
        // Joseph form, with H = [0 1 0].
        let mut i_k = Matrix3::identity();
        i_k.set_column(1, &(i_k.column(1) - k));
        self.p = i_k * self.p * i_k.transpose() + k * var * k.transpose();
        true
    }

    fn refuse(&mut self, z: Vector3<f64>, r: Matrix3<f64>) -> Gate {
        self.refused_total += 1;
        self.refusals += 1;
        if self.refusals >= RESET_AFTER_REFUSALS {
            self.restart(z, r);
            return Gate::Restarted;
        }
        Gate::Refused
    }

    fn restart(&mut self, z: Vector3<f64>, r: Matrix3<f64>) {
        self.x = z;
        self.p = r;
        // Unmeasured (the measurement carries the filter's own κ): the prior's variance.
        self.p[(2, 2)] = r[(2, 2)].min(KAPPA_PRIOR_STD.powi(2));
        self.started = true;
        self.refusals = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r() -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-3, 0.5))
    }

    #[test]
    fn prediction_follows_the_lane_kinematics() {
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::new(0.0, 0.1, 0.0), r());
        // Pointing 0.1 rad left at 0.3 m/s for 1 s: 3 cm further left.
        for _ in 0..100 {
            f.predict(0.3, 0.0, 0.01);
        }
        assert!((f.x[0] - 0.3 * 0.1f64.sin()).abs() < 1e-9, "{}", f.x);
        // On a left bend (κ = 2) driven straight, the lane turns away: heading falls by v·κ·t.
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::new(0.0, 0.0, 2.0), r());
        f.predict(0.3, 0.0, 0.5);
        assert!((f.x[1] + 0.3).abs() < 1e-9);
        assert!(f.p[(1, 1)] > r()[(1, 1)], "uncertainty grows");
    }

    #[test]
    fn an_outlier_is_refused_and_persistent_disagreement_restarts() {
        let mut f = LaneFilter::new(ProcessNoise::default());
        assert_eq!(f.update(Vector3::new(0.0, 0.0, 0.0), r()), Gate::Started);
        assert_eq!(f.update(Vector3::new(0.01, 0.02, 0.1), r()), Gate::Accepted);
        let before = f.x;
        // The far lane's white edge taken for ours: the lane centre 20 cm off.
        assert_eq!(f.update(Vector3::new(-0.2, 0.0, 0.0), r()), Gate::Refused);
        assert_eq!(f.x, before);
        for _ in 1..RESET_AFTER_REFUSALS - 1 {
            assert_eq!(f.update(Vector3::new(-0.2, 0.0, 0.0), r()), Gate::Refused);
        }
        assert_eq!(f.update(Vector3::new(-0.2, 0.0, 0.0), r()), Gate::Restarted);
        assert!((f.x[0] + 0.2).abs() < 1e-12);
        assert_eq!(f.refused_total, RESET_AFTER_REFUSALS as u64);
    }

    #[test]
    fn after_lost_lines_the_uncertainty_lets_the_lane_back_in() {
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::new(0.0, 0.0, 0.0), r());
        // Two seconds at 0.3 m/s without a line: the lane may have turned into a curve.
        for _ in 0..200 {
            f.predict(0.3, 0.0, 0.01);
        }
        assert_eq!(
            f.update(Vector3::new(0.02, -0.3, -5.0), r()),
            Gate::Accepted,
            "a curve after a blind stretch is plausible"
        );
        assert!(f.x[2] < -3.0, "{}", f.x);
    }

    #[test]
    fn a_start_without_curvature_takes_the_curvature_prior() {
        let mut unmeasured = r();
        unmeasured[(2, 2)] = 1e4;
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::new(0.01, 0.45, 0.0), unmeasured);
        assert_eq!(f.p[(2, 2)], KAPPA_PRIOR_STD.powi(2));
        // Creeping off at 5 cm/s while the heading is seen 0.03 rad lower each frame (the fit
        // of a bend without curvature shifting): the curvature stays a Duckietown one.
        for i in 1..=4 {
            f.predict(0.05, 0.0, 1.0 / 30.0);
            f.update(
                Vector3::new(0.01, 0.45 - 0.03 * i as f64, f.x[2]),
                unmeasured,
            );
        }
        assert!(f.x[2].abs() < KAPPA_PRIOR_STD, "{}", f.x);
    }

    #[test]
    fn a_cleared_filter_forgets_the_lane_it_had() {
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::new(0.02, 0.1, 3.0), r());
        f.clear();
        assert!(!f.started());
        // What the controller hands a restart as the unmeasured curvature is the state's.
        assert_eq!(f.x, Vector3::zeros());
    }

    #[test]
    fn a_held_curvature_is_not_moved_by_measurements_without_one() {
        let mut f = LaneFilter::new(ProcessNoise::default());
        f.update(Vector3::zeros(), r());
        // Driven 0.3 m: κ's variance and its covariance with θ have grown.
        for _ in 0..30 {
            f.predict(0.3, 0.0, 1.0 / 30.0);
        }
        assert!(f.p[(1, 2)].abs() > 1e-3, "{}", f.p);
        // A heading 0.1 rad off, its curvature not measured (z's κ is the state's, with a
        // large variance).
        let mut r_no_kappa = r();
        r_no_kappa[(2, 2)] = 100.0;
        let z = Vector3::new(0.0, 0.1, f.x[2]);
        let mut free = f;
        assert!(free.update_without_restart(z, r_no_kappa));
        assert!(free.x[2].abs() > 0.1, "the covariance moves κ: {}", free.x);
        f.hold_curvature(0.0);
        assert!(f.update_without_restart(z, r_no_kappa));
        assert_eq!(f.x[2], 0.0);
        assert!(f.x[1] > 0.05, "the heading is taken: {}", f.x);
    }
}
