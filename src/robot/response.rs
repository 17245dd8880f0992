//! `ducklane hw response`: how the wheels answer a command, measured with the encoders, for
//! `[kinematics] actuation_delay_s` and `motor_time_constant_s`.
//!
//! The robot drives straight ahead at a low speed until the wheels have settled, then the
//! command steps to a higher speed, and the encoders are read every [`SAMPLE_S`] for the
//! run's length. The distance the wheels turned after the step (both wheels' mean ticks) is
//! fitted with what the controller's prediction assumes, a dead time `L` and then a
//! first-order lag `τ` towards the new speed:
//!
//! `s(t) = c + a·t + b·g(t)`, `g(t) = (t − L) − τ·(1 − e^{−(t−L)/τ})` for `t > L`, else 0,
//!
//! where `a` is the speed before the step and `b` the step. For each `(L, τ)` of a grid the
//! model is linear in `(c, a, b)`, solved by least squares; the pair of least squared residual
//! wins. A step between two speeds, not from rest: from rest, static friction and the motor
//! driver's dead zone add a start-up delay that a moving robot does not have. Distance, not
//! speed: a tick is about 1.5 mm, and their sum is smooth where their rate is not.

use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use nalgebra::{Matrix3, Vector3};

use crate::config::KinematicsConfig;
use crate::control::kinematics::Kinematics;
use crate::hal::{Clock, Drive, Encoders};

/// Time between encoder readings \[s\].
pub const SAMPLE_S: f64 = 0.005;
/// Time at the low speed before the step \[s\].
const SETTLE_S: f64 = 0.8;
/// The fitted dead time and time constant range over `0..=MAX_S` in steps of `GRID_S` \[s\].
pub const MAX_S: f64 = 0.4;
const GRID_S: f64 = 0.005;
/// Fewest ticks per wheel after the step for a fit to mean anything.
const MIN_TICKS: i64 = 100;
/// The least rise in speed a fit may find \[ticks/s\] (the default step is ~135).
const MIN_STEP_TICKS_PER_S: f64 = 10.0;

/// How each run drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepDrive {
    /// Speed before the step \[m/s\].
    pub from_mps: f64,
    /// Speed after it \[m/s\].
    pub to_mps: f64,
    /// Time recorded after the step \[s\]: several time constants past the delay.
    pub seconds: f64,
}

impl StepDrive {
    /// The floor one run covers \[m\].
    pub fn distance_m(&self) -> f64 {
        self.from_mps * SETTLE_S + self.to_mps * self.seconds
    }
}

/// One step's fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResponse {
    /// Dead time from the command to the first motion it causes \[s\].
    pub delay_s: f64,
    /// First-order time constant after it \[s\].
    pub time_constant_s: f64,
    /// RMS of the fit's residuals \[ticks\].
    pub rms_ticks: f64,
    /// Mean ticks per wheel counted after the step.
    pub ticks: f64,
}

/// Drive one step run (`how`) and fit it. `None` if `stop` was set (wheels stopped).
pub fn measure(
    drive: &mut dyn Drive,
    clock: &dyn Clock,
    encoders: &dyn Encoders,
    kinematics: &KinematicsConfig,
    how: StepDrive,
    stop: &AtomicBool,
) -> Result<Option<StepResponse>> {
    let k = Kinematics::new(kinematics);
    let samples = (how.seconds / SAMPLE_S).round() as usize;
    let trace = super::checks::run_then_stop(drive, clock, stop, |drive| {
        drive
            .set(k.inverse(how.from_mps, 0.0))
            .context("driving at the low speed")?;
        let settled = clock.now_ns() + (SETTLE_S * 1e9) as u64;
        if !super::checks::wait(clock, settled, stop) {
            return Ok(None);
        }
        let t0 = clock.now_ns();
        let start = encoders.ticks();
        drive
            .set(k.inverse(how.to_mps, 0.0))
            .context("stepping to the high speed")?;
        let mut trace = Vec::with_capacity(samples + 1);
        trace.push((0.0, 0.0));
        for i in 1..=samples {
            let at = t0 + (i as f64 * SAMPLE_S * 1e9) as u64;
            if !super::checks::wait(clock, at, stop) {
                return Ok(None);
            }
            let now = encoders.ticks();
            let t = clock.now_ns().saturating_sub(t0) as f64 * 1e-9;
            let ticks = ((now.left - start.left) + (now.right - start.right)) as f64 / 2.0;
            trace.push((t, ticks));
        }
        let end = encoders.ticks();
        let least = (end.left - start.left).min(end.right - start.right);
        if least < MIN_TICKS {
            bail!(
                "the wheels turned too little to measure ({least} ticks after the step on the \
                 slower wheel; at least {MIN_TICKS}): are the wheels on the floor, the encoders \
                 connected, the speeds high enough?"
            );
        }
        Ok(Some(trace))
    })?;
    let Some(trace) = trace else {
        return Ok(None);
    };
    fit(&trace).map(Some).context("fitting the step response")
}

/// The dead time and time constant of least squared residual for `trace` (seconds after the
/// step, mean ticks since it). Budget: 81² grid points × the samples; a whole simulated
/// run and its fit take 0.14 s in a release build.
pub fn fit(trace: &[(f64, f64)]) -> Result<StepResponse> {
    if trace.len() < 20 {
        bail!("{} samples are too few to fit", trace.len());
    }
    let steps = (MAX_S / GRID_S).round() as usize;
    let mut best: Option<(f64, f64, f64)> = None;
    for i in 0..=steps {
        let delay = i as f64 * GRID_S;
        for j in 0..=steps {
            let tau = j as f64 * GRID_S;
            let Some(ssr) = residual(trace, delay, tau) else {
                continue;
            };
            if best.is_none_or(|(_, _, b)| ssr < b) {
                best = Some((delay, tau, ssr));
            }
        }
    }
    let Some((delay_s, time_constant_s, ssr)) = best else {
        bail!(
            "no dead time and time constant up to {MAX_S} s fit the step (the wheels did not speed up)"
        );
    };
    Ok(StepResponse {
        delay_s,
        time_constant_s,
        rms_ticks: (ssr / trace.len() as f64).sqrt(),
        ticks: trace.last().map_or(0.0, |&(_, s)| s),
    })
}

/// The shape of the step's distance `t` after the command: 0 during the dead time, then the
/// first-order response's integral (per unit of speed step).
fn ramp(t: f64, delay: f64, tau: f64) -> f64 {
    let u = t - delay;
    if u <= 0.0 {
        0.0
    } else if tau <= 0.0 {
        u
    } else {
        u - tau * (1.0 - (-u / tau).exp())
    }
}

/// Squared residual of the least-squares `(c, a, b)` for `(delay, tau)`; `None` where the
/// step's shape cannot be told from a straight line (it begins after the trace ends), or where
/// the speed did not rise.
fn residual(trace: &[(f64, f64)], delay: f64, tau: f64) -> Option<f64> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    let mut btb = 0.0;
    for &(t, s) in trace {
        let row = Vector3::new(1.0, t, ramp(t, delay, tau));
        ata += row * row.transpose();
        atb += row * s;
        btb += s * s;
    }
    let x = ata.try_inverse()? * atb;
    if x[2] < MIN_STEP_TICKS_PER_S {
        return None;
    }
    Some((btb - x.dot(&atb)).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::sim::episode::straight_world;

    const HOW: StepDrive = StepDrive {
        from_mps: 0.1,
        to_mps: 0.3,
        seconds: 1.5,
    };

    fn measure_in_sim(delay_s: f64, time_constant_s: f64) -> StepResponse {
        let mut c = Config::default();
        c.sim.actuation_delay_s = delay_s;
        c.sim.motor_time_constant_s = time_constant_s;
        let world = straight_world(&c, 0.0).unwrap();
        measure(
            &mut world.drive(),
            &world.clock(),
            &world.encoders(),
            &c.kinematics,
            HOW,
            &AtomicBool::new(false),
        )
        .unwrap()
        .unwrap()
    }

    #[test]
    fn recovers_the_simulated_motors_delay_and_lag() {
        for (delay, tau) in [(0.1, 0.05), (0.15, 0.25), (0.2, 0.09), (0.05, 0.0)] {
            let r = measure_in_sim(delay, tau);
            assert!(
                (r.delay_s - delay).abs() <= 0.015 && (r.time_constant_s - tau).abs() <= 0.02,
                "simulated {delay} s + {tau} s, measured {r:?}"
            );
            assert!(r.rms_ticks < 1.0, "{r:?}");
        }
    }

    #[test]
    fn a_trace_without_a_step_does_not_fit() {
        // Constant speed throughout: no grid point has a rising step.
        let flat: Vec<(f64, f64)> = (0..300).map(|i| (i as f64 * 0.005, i as f64)).collect();
        let e = fit(&flat).unwrap_err().to_string();
        assert!(e.contains("did not speed up"), "{e}");
        assert!(fit(&flat[..5]).is_err());
    }
}
