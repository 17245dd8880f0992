//! Duckietown's inverse and forward kinematics (dt-car-interface
//! `packages/dagu_car/src/kinematics_node.py`), exactly: (v, ω) → wheel duties and back.
//!
//! Inverse: clamp v to ±v_max and ω to ±ω_max; wheel rates ω_r,l = (v ± ½·ω·b)/r; duties
//! u_r = ω_r·(gain + trim)/k, u_l = ω_l·(gain − trim)/k, each clamped to ±limit.
//! Forward (the node's open-loop estimate): ω_r,l = u_r,l / ((gain ± trim)/k),
//! v = r(ω_r + ω_l)/2, ω = r(ω_r − ω_l)/b. The fused controller's latency compensation uses the
//! forward model to know what the commands in flight will do.

use crate::config::KinematicsConfig;
use crate::hal::WheelDuty;

/// The calibrated kinematics of one robot. `Copy`, a few multiplies per call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematics {
    gain: f64,
    trim: f64,
    k: f64,
    radius_m: f64,
    baseline_m: f64,
    limit: f64,
    v_max_mps: f64,
    omega_max_radps: f64,
}

impl Kinematics {
    pub fn new(c: &KinematicsConfig) -> Kinematics {
        Kinematics {
            gain: c.gain,
            trim: c.trim,
            k: c.k,
            radius_m: c.radius_m,
            baseline_m: c.baseline_m,
            limit: c.limit,
            v_max_mps: c.v_max_mps,
            omega_max_radps: c.omega_max_radps,
        }
    }

    fn k_r_inv(&self) -> f64 {
        (self.gain + self.trim) / self.k
    }
    fn k_l_inv(&self) -> f64 {
        (self.gain - self.trim) / self.k
    }

    /// Wheel duties for forward speed `v_mps` and yaw rate `omega_radps` (positive = left).
    pub fn inverse(&self, v_mps: f64, omega_radps: f64) -> WheelDuty {
        let v = v_mps.clamp(-self.v_max_mps, self.v_max_mps);
        let omega = omega_radps.clamp(-self.omega_max_radps, self.omega_max_radps);
        let omega_r = (v + 0.5 * omega * self.baseline_m) / self.radius_m;
        let omega_l = (v - 0.5 * omega * self.baseline_m) / self.radius_m;
        let u_r = (omega_r * self.k_r_inv()).clamp(-self.limit, self.limit);
        let u_l = (omega_l * self.k_l_inv()).clamp(-self.limit, self.limit);
        WheelDuty::new(u_l as f32, u_r as f32)
    }

    /// (v [m/s], ω [rad/s]) that duties `duty` produce according to the calibration.
    pub fn forward(&self, duty: WheelDuty) -> (f64, f64) {
        let rate = |u: f32, k_inv: f64| if k_inv == 0.0 { 0.0 } else { u as f64 / k_inv };
        let omega_r = rate(duty.right, self.k_r_inv());
        let omega_l = rate(duty.left, self.k_l_inv());
        (
            self.radius_m * (omega_r + omega_l) / 2.0,
            self.radius_m * (omega_r - omega_l) / self.baseline_m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn kin(f: impl FnOnce(&mut KinematicsConfig)) -> Kinematics {
        let mut c = Config::default().kinematics;
        f(&mut c);
        Kinematics::new(&c)
    }

    #[test]
    fn inverse_matches_the_dt_car_interface_formula() {
        let k = kin(|c| c.trim = 0.1);
        let (v, w) = (0.3, 2.0);
        let d = k.inverse(v, w);
        // u_r = (gain+trim)(v + ½ωb)/(r·k), u_l = (gain−trim)(v − ½ωb)/(r·k).
        let ur = 1.1 * (0.3 + 0.5 * 2.0 * 0.1) / (0.0318 * 27.0);
        let ul = 0.9 * (0.3 - 0.5 * 2.0 * 0.1) / (0.0318 * 27.0);
        assert!(
            (d.right as f64 - ur).abs() < 1e-6 && (d.left as f64 - ul).abs() < 1e-6,
            "{d:?}"
        );
    }

    #[test]
    fn inputs_are_clamped_to_v_max_omega_max_and_duties_to_limit() {
        let k = kin(|c| {
            c.v_max_mps = 0.5;
            c.omega_max_radps = 4.0;
            c.limit = 0.6;
        });
        // v = 2 clamps to 0.5 → u = 0.5/(0.0318·27) = 0.582 < 0.6.
        let d = k.inverse(2.0, 0.0);
        assert!((d.left as f64 - 0.5 / (0.0318 * 27.0)).abs() < 1e-6);
        // ω = 100 clamps to 4: u_r = (0.5 + 0.2)/0.8586 = 0.815 → limit 0.6.
        let d = k.inverse(0.5, 100.0);
        assert_eq!(d.right, 0.6);
        assert!((d.left as f64 - 0.3 / (0.0318 * 27.0)).abs() < 1e-6);
    }

    #[test]
    fn forward_inverts_inverse_inside_the_limits() {
        let k = kin(|c| c.trim = -0.05);
        for &(v, w) in &[(0.3, 0.0), (0.2, 1.5), (0.1, -3.0), (-0.2, 0.5)] {
            let (v2, w2) = k.forward(k.inverse(v, w));
            assert!(
                (v - v2).abs() < 1e-6 && (w - w2).abs() < 1e-5,
                "{v},{w} -> {v2},{w2}"
            );
        }
    }
}
