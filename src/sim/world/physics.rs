//! Differential-drive physics of a simulated DB21M.
//!
//! A command takes effect `actuation_delay_s` after it was set (the gym models 0.15 s of delay;
//! the default is 0.1 s): commands wait in a ring buffer sized at start-up, one slot per physics
//! step of delay, so setting a command never allocates. Each motor then follows its commanded
//! wheel rate `duty · motor_k_radps · (1 ± motor_trim)` with a first-order lag of time constant
//! `motor_time_constant_s`, and the body moves by the forward kinematics of a differential drive:
//! v = r (ω_r + ω_l) / 2, ω = r (ω_r − ω_l) / b. These are the *true* constants of the simulated
//! robot; the controller's `[kinematics]` are its calibration of them, and randomisation makes
//! the two differ. Encoders count 135 rising edges per wheel turn, signed by the command (as
//! on the robot, which senses no direction).
//!
//! Integration is exact for the body motion over a step with constant v and ω (arc, not Euler),
//! so a straight command drives a straight line and a constant turn a circle, at any step.

use crate::hal::{EncoderTicks, WheelDuty};
use crate::sim::world::scene::Pose2;

/// True physical constants of the simulated robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhysicsParams {
    /// Physics step \[s\].
    pub dt_s: f64,
    /// Delay from `set` to the motor \[s\].
    pub actuation_delay_s: f64,
    /// First-order motor lag \[s\]; 0 = instantaneous.
    pub motor_time_constant_s: f64,
    /// Wheel rate at duty 1 [rad/s] (Duckietown's `k`).
    pub motor_k_radps: f64,
    /// Asymmetry of the motors: the right runs `1 + trim` times, the left `1 − trim` times the
    /// nominal rate (the thing Duckietown's calibration `trim` compensates).
    pub motor_trim: f64,
    pub wheel_radius_m: f64,
    pub baseline_m: f64,
    pub encoder_ticks_per_rev: u32,
}

impl PhysicsParams {
    /// The DB21M with Duckietown's default calibration being exact.
    pub const DB21M: PhysicsParams = PhysicsParams {
        dt_s: 0.002,
        actuation_delay_s: 0.1,
        motor_time_constant_s: 0.05,
        motor_k_radps: 27.0,
        motor_trim: 0.0,
        wheel_radius_m: 0.0318,
        baseline_m: 0.1,
        encoder_ticks_per_rev: 135,
    };
}

/// The robot body, its motors and the commands in flight.
#[derive(Clone, Debug)]
pub struct Physics {
    params: PhysicsParams,
    pose: Pose2,
    /// Wheel angular rates now [rad/s].
    rate_left: f64,
    rate_right: f64,
    /// Wheel rotation since start \[rad\], for the encoders.
    angle_left: f64,
    angle_right: f64,
    ticks: EncoderTicks,
    /// Ring of (step at which to apply, duty); `len` entries starting at `head`.
    pending: Vec<(u64, WheelDuty)>,
    head: usize,
    len: usize,
    delay_steps: u64,
    applied: WheelDuty,
    step: u64,
}

impl Physics {
    pub fn new(params: PhysicsParams, start: Pose2) -> Physics {
        let delay_steps = (params.actuation_delay_s / params.dt_s).round() as u64;
        Physics {
            params,
            pose: start,
            rate_left: 0.0,
            rate_right: 0.0,
            angle_left: 0.0,
            angle_right: 0.0,
            ticks: EncoderTicks::default(),
            // At most one pending command per step of delay (later ones in the same step
            // replace earlier ones), plus the one that applies now.
            pending: vec![(0, WheelDuty::STOP); delay_steps as usize + 2],
            head: 0,
            len: 0,
            delay_steps,
            applied: WheelDuty::STOP,
            step: 0,
        }
    }

    /// Command the wheels now; it takes effect after the actuation delay. O(1), no allocation.
    pub fn command(&mut self, duty: WheelDuty) {
        let at = self.step + self.delay_steps;
        let cap = self.pending.len();
        if self.len > 0 {
            let last = (self.head + self.len - 1) % cap;
            if self.pending[last].0 == at {
                self.pending[last].1 = duty;
                return;
            }
        }
        if self.len == cap {
            // Cannot happen (one entry per step of delay), but never panic in the loop: drop
            // the oldest.
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        self.pending[(self.head + self.len) % cap] = (at, duty);
        self.len += 1;
    }

    /// Stop at once, bypassing the delay (an emergency stop cuts the motor power).
    pub fn stop_now(&mut self) {
        self.len = 0;
        self.applied = WheelDuty::STOP;
        self.rate_left = 0.0;
        self.rate_right = 0.0;
    }

    /// Advance one physics step. Budget: well under 0.1 µs (a few dozen flops, one `exp`).
    pub fn step(&mut self) {
        let p = &self.params;
        let cap = self.pending.len();
        while self.len > 0 && self.pending[self.head].0 <= self.step {
            self.applied = self.pending[self.head].1;
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        let target_l = self.applied.left as f64 * p.motor_k_radps * (1.0 - p.motor_trim);
        let target_r = self.applied.right as f64 * p.motor_k_radps * (1.0 + p.motor_trim);
        let alpha = if p.motor_time_constant_s > 0.0 {
            1.0 - (-p.dt_s / p.motor_time_constant_s).exp()
        } else {
            1.0
        };
        self.rate_left += (target_l - self.rate_left) * alpha;
        self.rate_right += (target_r - self.rate_right) * alpha;
        let (v, w) = self.body_velocity();
        let dt = p.dt_s;
        let yaw = self.pose.yaw_rad;
        let dyaw = w * dt;
        // Exact arc over the step.
        let (dx, dy) = if dyaw.abs() < 1e-9 {
            (v * dt * yaw.cos(), v * dt * yaw.sin())
        } else {
            let r = v / w;
            (
                r * ((yaw + dyaw).sin() - yaw.sin()),
                -r * ((yaw + dyaw).cos() - yaw.cos()),
            )
        };
        self.pose.x_m += dx;
        self.pose.y_m += dy;
        self.pose.yaw_rad = super::lane_graph::wrap_angle(yaw + dyaw);
        // Encoders: count whole ticks of |rotation|, signed by the commanded direction.
        let per_tick = std::f64::consts::TAU / p.encoder_ticks_per_rev as f64;
        let count = |angle: &mut f64, rate: f64, ticks: &mut i64, duty: f32| {
            let before = (angle.abs() / per_tick).floor();
            *angle += rate.abs() * dt;
            let after = (angle.abs() / per_tick).floor();
            let n = (after - before) as i64;
            *ticks += if duty >= 0.0 { n } else { -n };
        };
        count(
            &mut self.angle_left,
            self.rate_left,
            &mut self.ticks.left,
            self.applied.left,
        );
        count(
            &mut self.angle_right,
            self.rate_right,
            &mut self.ticks.right,
            self.applied.right,
        );
        self.step += 1;
    }

    /// Forward speed [m/s] and yaw rate [rad/s] of the body now.
    pub fn body_velocity(&self) -> (f64, f64) {
        let p = &self.params;
        (
            p.wheel_radius_m * (self.rate_right + self.rate_left) / 2.0,
            p.wheel_radius_m * (self.rate_right - self.rate_left) / p.baseline_m,
        )
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }
    pub fn ticks(&self) -> EncoderTicks {
        self.ticks
    }
    /// The duty acting on the motors now (after the delay).
    pub fn applied(&self) -> WheelDuty {
        self.applied
    }
    /// Steps taken since start.
    pub fn steps(&self) -> u64 {
        self.step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(p: &mut Physics, seconds: f64) {
        let n = (seconds / p.params.dt_s).round() as usize;
        for _ in 0..n {
            p.step();
        }
    }

    #[test]
    fn equal_duties_drive_a_straight_line_at_r_k_duty() {
        let mut p = Physics::new(PhysicsParams::DB21M, Pose2::default());
        p.command(WheelDuty::new(0.5, 0.5));
        run(&mut p, 3.0);
        let (v, w) = p.body_velocity();
        assert!((v - 0.0318 * 27.0 * 0.5).abs() < 1e-6, "{v}");
        assert_eq!(w, 0.0);
        let pose = p.pose();
        assert!(pose.y_m.abs() < 1e-12 && pose.yaw_rad == 0.0);
        // 3 s minus the 0.1 s delay and about one time constant of lag.
        let expect = 0.4293 * (3.0 - 0.1 - 0.05);
        assert!((pose.x_m - expect).abs() < 0.01, "{} vs {expect}", pose.x_m);
    }

    #[test]
    fn the_command_waits_for_the_actuation_delay() {
        let mut p = Physics::new(PhysicsParams::DB21M, Pose2::default());
        p.command(WheelDuty::new(1.0, 1.0));
        run(&mut p, 0.098);
        assert_eq!(p.applied(), WheelDuty::STOP);
        run(&mut p, 0.004);
        assert_eq!(p.applied(), WheelDuty::new(1.0, 1.0));
    }

    #[test]
    fn unequal_duties_turn_on_the_radius_of_the_forward_kinematics() {
        let mut p = Physics::new(PhysicsParams::DB21M, Pose2::default());
        p.command(WheelDuty::new(0.2, 0.4));
        run(&mut p, 2.0);
        let (v, w) = p.body_velocity();
        // R = v/ω = (b/2)(u_r + u_l)/(u_r − u_l) = 0.05 · 0.6 / 0.2 = 0.15 m.
        assert!((v / w - 0.15).abs() < 1e-6, "{}", v / w);
        // Steady state: the robot stays on a circle of that radius about its centre.
        let c0 = {
            let q = p.pose();
            (
                q.x_m - 0.15 * q.yaw_rad.sin(),
                q.y_m + 0.15 * q.yaw_rad.cos(),
            )
        };
        run(&mut p, 1.3);
        let q = p.pose();
        let d = (q.x_m - c0.0).hypot(q.y_m - c0.1);
        assert!((d - 0.15).abs() < 1e-6, "{d}");
    }

    #[test]
    fn encoders_count_135_ticks_per_turn_signed_by_the_command() {
        let params = PhysicsParams {
            motor_time_constant_s: 0.0,
            actuation_delay_s: 0.0,
            ..PhysicsParams::DB21M
        };
        let mut p = Physics::new(params, Pose2::default());
        p.command(WheelDuty::new(-0.5, 0.5));
        // One wheel turn at 13.5 rad/s takes 2π/13.5 s.
        run(&mut p, std::f64::consts::TAU / 13.5 + 1e-9);
        let t = p.ticks();
        assert!(
            (t.right - 135).abs() <= 1 && (t.left + 135).abs() <= 1,
            "{t:?}"
        );
    }
}
