//! The controller: a [`LaneEstimate`] (or none, when no new frame arrived) in, [`WheelDuty`] out.
//!
//! ## `paper` mode (faithful to Gupta & Easwaran)
//! Only the centre line's angle is used. The angle updates the direction memory; inside the
//! dead band the steering input is zero ("straight"), outside it the angle itself; a PID turns it
//! into ω at the constant base speed. With no yellow line the direction memory drives (turn the
//! remembered way at reduced speed, stop after the timeout). Cycles without a new frame repeat
//! the last command, as a frame-driven loop would.
//!
//! ## `fused` mode (the default)
//! Uses the lateral offset and heading measured from both lines, and compensates the latency the
//! paper blames for its late turns. The estimate describes the lane at the frame's capture time;
//! the wheels will act on the command computed now only after `actuation_delay_s`. So the pose is
//! first predicted from the capture instant to `now + actuation_delay_s` in lane coordinates
//! (ḋ = v·sin θ, θ̇ = ω − v·κ), replaying the commands in flight through the forward kinematics
//! (a command issued at t acts from t + delay). Then the PID acts on
//! e = θ + atan(offset_gain · d) (a Stanley-like error that bounds the approach angle for large
//! offsets), with curvature feed-forward ω = PID + v·κ, and speed v = base/(1 + g_e·|e| + g_κ·|κ|).
//! Cycles without a new frame coast on the same prediction from the last estimate; after
//! `coast_s` without a usable estimate the direction memory takes over.
//!
//! `update` never allocates: the command history is a ring buffer sized in `new`.

use super::direction::{DirectionMemory, Turn};
use super::kinematics::Kinematics;
use super::pid::Pid;
use crate::config::{Config, ControlMode};
use crate::hal::WheelDuty;
use crate::lane::LaneEstimate;

/// What the controller is doing this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlState {
    /// No estimate yet, or the line was lost for longer than the timeout.
    Stopped,
    /// Following the lane from a fresh or predicted estimate.
    Tracking,
    /// The line is lost: the direction memory drives.
    LostLine,
}

/// The last command, for logs and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub v_mps: f64,
    pub omega_radps: f64,
    pub duty: WheelDuty,
    pub state: ControlState,
    /// The lane pose the command was computed from (fused: predicted) [m, rad].
    pub offset_m: f64,
    pub heading_rad: f64,
}

/// Prediction step [s]: small against the lane dynamics (≈ 1 s), cheap (≤ 30 steps per cycle).
const PREDICT_STEP_S: f64 = 0.01;

/// (issue time \[ns\], v [m/s], ω [rad/s]) of past commands, newest last, fixed capacity.
#[derive(Clone, Debug)]
struct History {
    entries: Vec<(u64, f64, f64)>,
    head: usize,
    len: usize,
}

impl History {
    fn new(capacity: usize) -> History {
        History {
            entries: vec![(0, 0.0, 0.0); capacity.max(2)],
            head: 0,
            len: 0,
        }
    }

    fn push(&mut self, t_ns: u64, v: f64, w: f64) {
        let cap = self.entries.len();
        if self.len == cap {
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        self.entries[(self.head + self.len) % cap] = (t_ns, v, w);
        self.len += 1;
    }

    /// The command in force (issued last) at time `t_ns`; standing still before the first.
    fn at(&self, t_ns: u64) -> (f64, f64) {
        let cap = self.entries.len();
        for i in (0..self.len).rev() {
            let (t, v, w) = self.entries[(self.head + i) % cap];
            if t <= t_ns {
                return (v, w);
            }
        }
        (0.0, 0.0)
    }
}

/// The lane-following controller of either mode.
#[derive(Clone, Debug)]
pub struct Controller {
    mode: ControlMode,
    kinematics: Kinematics,
    pid: Pid,
    memory: DirectionMemory,
    base_speed_mps: f64,
    min_speed_mps: f64,
    offset_gain_rad_per_m: f64,
    speed_error_gain: f64,
    speed_curvature_gain_m: f64,
    actuation_delay_ns: u64,
    coast_ns: u64,
    min_confidence: f32,
    lookahead_m: f64,
    last_good: Option<LaneEstimate>,
    last_pid_ns: Option<u64>,
    history: History,
    last: Command,
}

impl Controller {
    pub fn new(config: &Config) -> Controller {
        let c = &config.control;
        let k = &config.kinematics;
        // Commands needed by the prediction: from (capture − delay) to now, with the frame at
        // most `coast_s` (+ a margin) old.
        let horizon_s = c.coast_s + 2.0 * c.actuation_delay_s + 0.5;
        let capacity = (horizon_s * config.executor.rate_hz).ceil() as usize + 4;
        Controller {
            mode: c.mode,
            kinematics: Kinematics::new(k),
            pid: Pid::new(c.kp, c.ki, c.kd, c.integral_limit_radps, k.omega_max_radps),
            memory: DirectionMemory::new(
                c.straight_band_deg.to_radians(),
                c.lost_line_speed_fraction,
                c.lost_line_omega_radps,
                c.lost_line_timeout_s,
            ),
            base_speed_mps: c.base_speed_mps,
            min_speed_mps: c.min_speed_mps,
            offset_gain_rad_per_m: c.offset_gain_rad_per_m,
            speed_error_gain: c.speed_error_gain,
            speed_curvature_gain_m: c.speed_curvature_gain_m,
            actuation_delay_ns: (c.actuation_delay_s * 1e9) as u64,
            coast_ns: (c.coast_s * 1e9) as u64,
            min_confidence: c.min_confidence as f32,
            lookahead_m: config.control.lookahead_m,
            last_good: None,
            last_pid_ns: None,
            history: History::new(capacity),
            last: Command {
                v_mps: 0.0,
                omega_radps: 0.0,
                duty: WheelDuty::STOP,
                state: ControlState::Stopped,
                offset_m: 0.0,
                heading_rad: 0.0,
            },
        }
    }

    /// The last command computed.
    pub fn last_command(&self) -> Command {
        self.last
    }

    /// Which way the direction memory remembers.
    pub fn remembered_turn(&self) -> Turn {
        self.memory.turn()
    }

    fn usable(&self, e: &LaneEstimate) -> bool {
        let lines = match self.mode {
            ControlMode::Paper => e.paper_angle_rad.is_some(),
            ControlMode::Fused => e.found.any(),
        };
        lines && e.confidence >= self.min_confidence
    }

    /// One control step at `now_ns` (loop clock). `estimate` is this cycle's new perception
    /// result, or `None` when no new frame arrived (the estimate's own capture timestamp gives
    /// the frame age the prediction compensates). Budget: a few microseconds; no allocation.
    pub fn update(&mut self, estimate: Option<&LaneEstimate>, now_ns: u64) -> WheelDuty {
        let fresh = estimate.filter(|e| self.usable(e)).copied();
        let command = match self.mode {
            ControlMode::Paper => self.paper(estimate.is_some(), fresh, now_ns),
            ControlMode::Fused => self.fused(fresh, now_ns),
        };
        self.finish(command, now_ns)
    }

    fn dt_s(&mut self, now_ns: u64) -> f64 {
        let dt = self
            .last_pid_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
            .min(0.2);
        self.last_pid_ns = Some(now_ns);
        dt
    }

    fn lost(&mut self, now_ns: u64) -> (f64, f64, ControlState, f64, f64) {
        self.pid.reset();
        self.last_pid_ns = None;
        match self.memory.lost(now_ns, self.base_speed_mps) {
            Some((v, w)) => (v, w, ControlState::LostLine, 0.0, 0.0),
            None => (0.0, 0.0, ControlState::Stopped, 0.0, 0.0),
        }
    }

    fn paper(
        &mut self,
        new_frame: bool,
        fresh: Option<LaneEstimate>,
        now_ns: u64,
    ) -> (f64, f64, ControlState, f64, f64) {
        if !new_frame {
            let l = self.last;
            return (l.v_mps, l.omega_radps, l.state, l.offset_m, l.heading_rad);
        }
        let Some(e) = fresh else {
            return self.lost(now_ns);
        };
        let angle = e.paper_angle_rad.unwrap_or(0.0) as f64;
        let steer = match self.memory.observe(angle, now_ns) {
            Turn::Straight => 0.0,
            Turn::Left | Turn::Right => angle,
        };
        let dt = self.dt_s(now_ns);
        // The robot's heading relative to the line is −angle; the setpoint is 0.
        let omega = self.pid.update(0.0, -steer, dt);
        (
            self.base_speed_mps,
            omega,
            ControlState::Tracking,
            0.0,
            -angle,
        )
    }

    fn fused(
        &mut self,
        fresh: Option<LaneEstimate>,
        now_ns: u64,
    ) -> (f64, f64, ControlState, f64, f64) {
        if let Some(e) = fresh {
            self.last_good = Some(e);
        }
        let Some(e) = self.last_good else {
            return self.lost(now_ns);
        };
        if now_ns.saturating_sub(e.frame_timestamp_ns) > self.coast_ns + self.actuation_delay_ns
            && fresh.is_none()
        {
            return self.lost(now_ns);
        }
        let kappa = e.curvature_per_m.unwrap_or(0.0) as f64;
        let (d, theta) = self.predict(&e, kappa, now_ns + self.actuation_delay_ns);
        let error = theta + (self.offset_gain_rad_per_m * d).atan();
        if fresh.is_some() {
            // The lane's direction a lookahead ahead, relative to the robot: what the direction
            // memory remembers in case the lines vanish.
            self.memory
                .observe(-error + kappa * self.lookahead_m, now_ns);
        }
        let v = (self.base_speed_mps
            / (1.0
                + self.speed_error_gain * error.abs()
                + self.speed_curvature_gain_m * kappa.abs()))
        .clamp(
            self.min_speed_mps.min(self.base_speed_mps),
            self.base_speed_mps,
        );
        let dt = self.dt_s(now_ns);
        let omega = self.pid.update(0.0, error, dt) + v * kappa;
        (v, omega, ControlState::Tracking, d, theta)
    }

    /// Lane pose (offset, heading) at `target_ns`, from the estimate at its capture time and the
    /// commands in force in between (each acting `actuation_delay` after it was issued).
    fn predict(&self, e: &LaneEstimate, kappa: f64, target_ns: u64) -> (f64, f64) {
        let (mut d, mut theta) = (e.offset_m as f64, e.heading_rad as f64);
        let mut t = e.frame_timestamp_ns;
        let step_ns = (PREDICT_STEP_S * 1e9) as u64;
        while t < target_ns {
            let h_ns = step_ns.min(target_ns - t);
            let h = h_ns as f64 * 1e-9;
            let (v, w) = self
                .history
                .at((t + h_ns / 2).saturating_sub(self.actuation_delay_ns));
            d += v * theta.sin() * h;
            theta += (w - v * kappa) * h;
            t += h_ns;
        }
        (d, theta)
    }

    fn finish(&mut self, c: (f64, f64, ControlState, f64, f64), now_ns: u64) -> WheelDuty {
        let (v, omega, state, offset_m, heading_rad) = c;
        let duty = self.kinematics.inverse(v, omega);
        // Remember what the wheels will really be asked for (after clamping), for prediction.
        let (v_real, w_real) = self.kinematics.forward(duty);
        self.history.push(now_ns, v_real, w_real);
        self.last = Command {
            v_mps: v,
            omega_radps: omega,
            duty,
            state,
            offset_m,
            heading_rad,
        };
        duty
    }
}

/// The controller as the executor's control stage.
impl crate::executor::Decide for Controller {
    fn decide(&mut self, input: &crate::executor::ControlInput) -> WheelDuty {
        self.update(input.estimate.as_ref(), input.now_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lane::LinesFound;

    fn config(mode: ControlMode) -> Config {
        let mut c = Config::default();
        c.control.mode = mode;
        c
    }

    fn estimate(offset_m: f32, heading_rad: f32, t_ns: u64) -> LaneEstimate {
        LaneEstimate {
            heading_rad,
            offset_m,
            curvature_per_m: Some(0.0),
            paper_angle_rad: Some(-heading_rad),
            confidence: 1.0,
            found: LinesFound {
                yellow: true,
                white: true,
            },
            frame_seq: 0,
            frame_timestamp_ns: t_ns,
            frame_age_ns: 0,
        }
    }

    #[test]
    fn stops_until_the_first_estimate() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        assert_eq!(c.update(None, 1_000), WheelDuty::STOP);
        assert_eq!(c.last_command().state, ControlState::Stopped);
    }

    #[test]
    fn fused_steers_back_towards_the_lane_centre_with_the_documented_signs() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        // Left of the centre: turn right (ω < 0, the left wheel faster).
        let d = c.update(Some(&estimate(0.05, 0.0, 1_000_000_000)), 1_000_000_000);
        assert!(
            c.last_command().omega_radps < 0.0 && d.left > d.right,
            "{d:?}"
        );
        let mut c = Controller::new(&config(ControlMode::Fused));
        c.update(Some(&estimate(0.0, -0.3, 1_000_000_000)), 1_000_000_000);
        assert!(
            c.last_command().omega_radps > 0.0,
            "pointing right: turn left"
        );
        // Curvature feed-forward: on the centre of a left bend, turn left at v·κ.
        let mut c = Controller::new(&config(ControlMode::Fused));
        let mut e = estimate(0.0, 0.0, 1_000_000_000);
        e.curvature_per_m = Some(2.0);
        c.update(Some(&e), 1_000_000_000);
        let cmd = c.last_command();
        assert!((cmd.omega_radps - cmd.v_mps * 2.0).abs() < 1e-9, "{cmd:?}");
        assert!(cmd.v_mps < 0.3, "slower in the bend");
    }

    #[test]
    fn fused_prediction_accounts_for_the_commands_in_flight() {
        // Turning left for a while, then a frame that says "heading 0": by the time the new
        // command acts, the commands already sent will have turned the robot further left, so
        // the controller must steer right of what the raw estimate alone would ask.
        let cfg = config(ControlMode::Fused);
        let mut c = Controller::new(&cfg);
        let mut t = 1_000_000_000;
        let period = 33_333_333;
        let e_left = estimate(0.0, -0.4, t);
        for _ in 0..6 {
            c.update(
                Some(&LaneEstimate {
                    frame_timestamp_ns: t,
                    ..e_left
                }),
                t,
            );
            t += period;
        }
        assert!(c.last_command().omega_radps > 0.5);
        c.update(Some(&estimate(0.0, 0.0, t - period)), t);
        let predicted = c.last_command();
        assert!(
            predicted.heading_rad > 0.05,
            "predicted heading {predicted:?}"
        );
        let mut no_delay = cfg.clone();
        no_delay.control.actuation_delay_s = 0.0;
        let mut raw = Controller::new(&no_delay);
        raw.update(Some(&estimate(0.0, 0.0, t)), t);
        assert!(predicted.omega_radps < raw.last_command().omega_radps);
    }

    #[test]
    fn fused_coasts_then_falls_back_to_the_direction_memory_then_stops() {
        let cfg = config(ControlMode::Fused);
        let mut c = Controller::new(&cfg);
        let t0 = 1_000_000_000u64;
        let mut e = estimate(0.0, 0.0, t0);
        e.curvature_per_m = Some(3.0);
        c.update(Some(&e), t0);
        assert_eq!(c.remembered_turn(), Turn::Left);
        c.update(None, t0 + 300_000_000);
        assert_eq!(c.last_command().state, ControlState::Tracking, "coasting");
        let lost = EstimateLost::new(t0 + 1_000_000_000);
        c.update(Some(&lost.0), t0 + 1_000_000_000);
        let cmd = c.last_command();
        assert_eq!(cmd.state, ControlState::LostLine);
        assert!(
            (cmd.v_mps - 0.15).abs() < 1e-9 && cmd.omega_radps == 2.0,
            "{cmd:?}"
        );
        c.update(None, t0 + 3_100_000_000);
        assert_eq!(c.last_command().state, ControlState::Stopped);
        assert_eq!(c.last_command().duty, WheelDuty::STOP);
    }

    /// A frame in which nothing was found.
    struct EstimateLost(LaneEstimate);
    impl EstimateLost {
        fn new(t: u64) -> Self {
            EstimateLost(LaneEstimate {
                frame_timestamp_ns: t,
                ..LaneEstimate::default()
            })
        }
    }

    #[test]
    fn paper_mode_uses_only_the_angle_with_a_dead_band_and_constant_speed() {
        let mut c = Controller::new(&config(ControlMode::Paper));
        let t = 1_000_000_000;
        let mut e = estimate(0.1, 0.0, t);
        e.paper_angle_rad = Some(0.3);
        c.update(Some(&e), t);
        let cmd = c.last_command();
        assert!(
            cmd.omega_radps > 0.0 && cmd.v_mps == 0.3,
            "line heads left: turn left"
        );
        assert_eq!(c.remembered_turn(), Turn::Left);
        // Offset alone does nothing in paper mode; inside the dead band: straight.
        e.paper_angle_rad = Some(0.03);
        e.offset_m = 0.1;
        c.update(Some(&e), t + 33_000_000);
        assert_eq!(c.remembered_turn(), Turn::Straight);
        // No new frame: the last command again.
        let before = c.last_command();
        c.update(None, t + 50_000_000);
        assert_eq!(c.last_command().duty, before.duty);
        // No yellow line: the remembered direction drives.
        e.paper_angle_rad = Some(-0.3);
        c.update(Some(&e), t + 66_000_000);
        e.paper_angle_rad = None;
        c.update(Some(&e), t + 99_000_000);
        let cmd = c.last_command();
        assert_eq!(cmd.state, ControlState::LostLine);
        assert_eq!(cmd.omega_radps, -2.0);
    }
}
