//! A PID controller for the steering: derivative on the measurement, and anti-windup by both
//! clamping the integral's contribution and conditional integration.
//!
//! * **Derivative on measurement**: d/dt of the measurement, not of the error, so a jump of the
//!   setpoint (or a new frame with a different reference) gives no derivative kick.
//! * **Clamp**: the integral term (stored as its contribution to the output, ki·∫e) stays within
//!   ±`integral_limit`.
//! * **Conditional integration**: while the output is saturated and the error would push it
//!   further into saturation, the integral does not grow, so it recovers at once when the error
//!   changes sign instead of unwinding first.

/// State and gains of one PID loop. `update` costs a few flops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Largest |integral contribution| [output units].
    pub integral_limit: f64,
    /// Largest |output| [output units].
    pub output_limit: f64,
    integral: f64,
    last_measurement: Option<f64>,
}

impl Pid {
    pub fn new(kp: f64, ki: f64, kd: f64, integral_limit: f64, output_limit: f64) -> Pid {
        Pid {
            kp,
            ki,
            kd,
            integral_limit,
            output_limit,
            integral: 0.0,
            last_measurement: None,
        }
    }

    /// Forget the integral and the last measurement (after the line was lost, or a stop).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_measurement = None;
    }

    /// The integral's current contribution to the output.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One step: error = setpoint − measurement, over `dt_s` since the last step (> 0).
    pub fn update(&mut self, setpoint: f64, measurement: f64, dt_s: f64) -> f64 {
        let error = setpoint - measurement;
        let p = self.kp * error;
        let d = match self.last_measurement {
            Some(last) if dt_s > 0.0 => -self.kd * (measurement - last) / dt_s,
            _ => 0.0,
        };
        self.last_measurement = Some(measurement);
        let unsaturated = p + self.integral + d;
        let saturated = unsaturated.abs() > self.output_limit;
        let pushes_further = error * unsaturated > 0.0;
        if !(saturated && pushes_further) && dt_s > 0.0 {
            self.integral = (self.integral + self.ki * error * dt_s)
                .clamp(-self.integral_limit, self.integral_limit);
        }
        (p + self.integral + d).clamp(-self.output_limit, self.output_limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A first-order plant y' = (u − y)/τ under the PID, for `n` steps of `dt`.
    fn simulate(pid: &mut Pid, setpoint: impl Fn(usize) -> f64, n: usize) -> Vec<f64> {
        let (dt, tau) = (0.01, 0.2);
        let mut y = 0.0;
        (0..n)
            .map(|i| {
                let u = pid.update(setpoint(i), y, dt);
                y += (u - y) / tau * dt;
                y
            })
            .collect()
    }

    #[test]
    fn step_response_settles_on_the_setpoint_without_steady_error() {
        let mut pid = Pid::new(2.0, 4.0, 0.05, 10.0, 10.0);
        let ys = simulate(&mut pid, |_| 1.0, 600);
        let last = *ys.last().unwrap();
        assert!((last - 1.0).abs() < 0.01, "settles at {last}");
        let peak = ys.iter().cloned().fold(f64::MIN, f64::max);
        assert!(peak < 1.3, "overshoot {peak}");
        // P alone leaves a steady error of 1/(1+kp).
        let mut p_only = Pid::new(2.0, 0.0, 0.0, 10.0, 10.0);
        let last = *simulate(&mut p_only, |_| 1.0, 600).last().unwrap();
        assert!((last - 2.0 / 3.0).abs() < 0.01, "{last}");
    }

    #[test]
    fn derivative_acts_on_the_measurement_so_a_setpoint_jump_gives_no_kick() {
        let mut pid = Pid::new(0.0, 0.0, 1.0, 1.0, 100.0);
        assert_eq!(pid.update(0.0, 0.0, 0.01), 0.0);
        assert_eq!(
            pid.update(5.0, 0.0, 0.01),
            0.0,
            "setpoint jump: no derivative"
        );
        assert!(
            (pid.update(5.0, 0.1, 0.01) + 10.0).abs() < 1e-9,
            "−kd·dy/dt"
        );
    }

    #[test]
    fn integral_is_clamped_and_recovers_at_once_after_saturation() {
        let mut pid = Pid::new(1.0, 5.0, 0.0, 0.5, 1.0);
        // A long unreachable setpoint: the output saturates; the integral must not wind up.
        for _ in 0..1000 {
            pid.update(10.0, 0.0, 0.01);
        }
        assert!(pid.integral() <= 0.5 + 1e-12);
        // With conditional integration it stopped growing as soon as the output saturated:
        // p = 10 saturates immediately, so the integral is still 0.
        assert_eq!(pid.integral(), 0.0);
        // The error flips: the output follows at once (no unwinding delay).
        assert!(pid.update(0.0, 1.0, 0.01) < 0.0);
        // Without saturation the clamp bounds it.
        let mut pid = Pid::new(0.0, 5.0, 0.0, 0.5, 10.0);
        for _ in 0..1000 {
            pid.update(1.0, 0.0, 0.01);
        }
        assert!((pid.integral() - 0.5).abs() < 1e-12);
        pid.reset();
        assert_eq!(pid.integral(), 0.0);
    }
}
