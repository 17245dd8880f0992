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
//! Uses both markings' lane estimate through the lane state filter ([`LaneFilter`]) and
//! compensates the latency the paper blames for its late turns. Each estimate describes the lane
//! at its frame's capture time: the filter is first predicted to that instant with what the
//! wheels were doing (each command acts `[kinematics] actuation_delay_s` after it was issued,
//! and the wheels follow it with the first-order lag `motor_time_constant_s`), takes the
//! estimate as a gated measurement, and is then predicted on, in a copy, to `now + delay +
//! time constant`, when the command computed now will have taken effect (a first-order lag
//! turns the robot as a step one time constant late would). The command is pure pursuit on
//! that predicted lane: the lane-centre point `lookahead_m` along the lane, and the arc through
//! it, `ω = v·2y/(x² + y²)`, which needs no heading extrapolated to the robot and tolerates
//! the delay of a heavy motor (a PD on offset and heading with gains `2v/L²`, `2v/L` and the
//! curvature feed-forward, in effect). Speed `v = base/(1 + g_e·|θ| + g_κ·|κ|)`. Without
//! measurements the filter's prediction drives for `coast_s` (a gap in the dashes); then the
//! direction memory takes over. From the moment a red stop line across the path passes out of
//! view until `crossing_m` past it ([`Crossing`]), the prediction drives straight on, taking the
//! estimates the gate admits (if as certain of the heading as the prediction) but never their
//! curvature, and never restarting from the others;
//! where perception saw the road end past the line, it turns right along the lane instead.
//!
//! `update` never allocates: the command history is a ring buffer sized in `new`.

use nalgebra::{Matrix3, Vector3};

use super::crossing::{Crossing, ROAD_END_PAST_LINE_M};
use super::direction::{DirectionMemory, Turn};
use super::kinematics::Kinematics;
use super::lane_filter::{Gate, LaneFilter, ProcessNoise};
use super::pid::Pid;
use crate::config::{Config, ControlMode};
use crate::hal::WheelDuty;
use crate::lane::LaneEstimate;
use crate::vision::lane_model::LaneArc;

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
/// The longest stretch the filter is predicted over \[s\]: a timestamp further away (a stale
/// or jumping clock) costs at most this many steps.
const MAX_PREDICT_S: f64 = 2.0;
/// Floors of a measurement's standard deviations (offset \[m\], heading \[rad\], curvature
/// \[1/m\]): the fit's own covariance ignores the ground projection's errors.
const MIN_STD: [f64; 3] = [0.01, 0.03, 0.5];
/// The standard deviation of a heading from a stop line's angle \[rad\]: its near edge traced over
/// 16 cm of floor, each point within a pixel (a few millimetres).
const STOP_LINE_HEADING_STD: f64 = 0.03;
/// The offset of a lane started from a stop line alone is not seen: its standard deviation
/// \[m\], a quarter of a lane.
const STOP_LINE_OFFSET_STD: f64 = 0.05;
/// A measurement without curvature: its curvature's standard deviation \[1/m\].
const NO_CURVATURE_STD: f64 = 100.0;

/// A command as issued, and the robot's response to the commands before it when this one began
/// to act.
#[derive(Clone, Copy, Debug)]
struct Issued {
    /// Issue time \[ns\].
    t_ns: u64,
    /// The command: (v [m/s], ω [rad/s]) in steady state.
    command: (f64, f64),
    /// (v, ω) the wheels had when it began to act, lagging behind the commands before it.
    start: (f64, f64),
}

/// Past commands, newest last, fixed capacity, and the first-order response of the wheels to
/// them: what the robot does at a given instant, not only what it was told. Times are issue
/// times; the caller shifts them by the actuation delay.
#[derive(Clone, Debug)]
struct History {
    entries: Vec<Issued>,
    head: usize,
    len: usize,
    /// The wheels' time constant \[ns\]; 0 = they follow a command at once.
    lag_ns: f64,
}

impl History {
    fn new(capacity: usize, lag_s: f64) -> History {
        let blank = Issued {
            t_ns: 0,
            command: (0.0, 0.0),
            start: (0.0, 0.0),
        };
        History {
            entries: vec![blank; capacity.max(2)],
            head: 0,
            len: 0,
            lag_ns: lag_s * 1e9,
        }
    }

    fn push(&mut self, t_ns: u64, v: f64, w: f64) {
        let start = self.newest().map_or((0.0, 0.0), |e| self.response(e, t_ns));
        let cap = self.entries.len();
        if self.len == cap {
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        self.entries[(self.head + self.len) % cap] = Issued {
            t_ns,
            command: (v, w),
            start,
        };
        self.len += 1;
    }

    fn clear(&mut self) {
        (self.head, self.len) = (0, 0);
    }

    fn newest(&self) -> Option<Issued> {
        (self.len > 0).then(|| self.entries[(self.head + self.len - 1) % self.entries.len()])
    }

    /// (v, ω) of the wheels `t_ns` into command `e`'s acting: from its start towards it.
    fn response(&self, e: Issued, t_ns: u64) -> (f64, f64) {
        let elapsed = t_ns.saturating_sub(e.t_ns) as f64;
        let left = if self.lag_ns > 0.0 {
            (-elapsed / self.lag_ns).exp()
        } else {
            0.0
        };
        let towards = |start: f64, goal: f64| goal + (start - goal) * left;
        (
            towards(e.start.0, e.command.0),
            towards(e.start.1, e.command.1),
        )
    }

    /// (v, ω) of the wheels at issue time `t_ns`, under the commands issued until then;
    /// standing still before the first.
    fn at(&self, t_ns: u64) -> (f64, f64) {
        let cap = self.entries.len();
        for i in (0..self.len).rev() {
            let e = self.entries[(self.head + i) % cap];
            if e.t_ns <= t_ns {
                return self.response(e, t_ns);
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
    speed_error_gain: f64,
    speed_curvature_gain_m: f64,
    /// From issue to the wheels' response \[ns\].
    actuation_delay_ns: u64,
    /// From issue to the command's effect: the delay and the motors' time constant \[ns\].
    effect_ns: u64,
    coast_ns: u64,
    min_confidence: f32,
    lookahead_m: f64,
    filter: LaneFilter,
    /// The instant the filter's state describes \[ns\].
    filter_ns: u64,
    /// When the filter last took a measurement \[ns, loop clock\].
    measured_ns: u64,
    last_pid_ns: Option<u64>,
    history: History,
    crossing: Crossing,
    /// The loop time of the last update \[ns\], for the distance driven.
    last_update_ns: Option<u64>,
    last: Command,
    /// The state parts as built, for [`Controller::restart`].
    initial: (DirectionMemory, Crossing, LaneFilter),
}

/// The command of a controller that has not started.
const STOPPED: Command = Command {
    v_mps: 0.0,
    omega_radps: 0.0,
    duty: WheelDuty::STOP,
    state: ControlState::Stopped,
    offset_m: 0.0,
    heading_rad: 0.0,
};

impl Controller {
    pub fn new(config: &Config) -> Controller {
        let c = &config.control;
        let k = &config.kinematics;
        // Commands needed by the prediction: from (capture − delay) to now, with the frame at
        // most `coast_s` (+ a margin) old.
        let effect_s = k.actuation_delay_s + k.motor_time_constant_s;
        let horizon_s = c.coast_s + 2.0 * effect_s + 0.5;
        let capacity = (horizon_s * config.executor.rate_hz).ceil() as usize + 4;
        let memory = DirectionMemory::new(
            c.straight_band_deg.to_radians(),
            c.lost_line_speed_fraction,
            c.lost_line_omega_radps,
            c.lost_line_timeout_s,
        );
        // A junction's right turn follows the lane centre's right bend.
        let crossing = Crossing::new(c.crossing_m, config.vision.curve_radii_m[1]);
        let filter = LaneFilter::new(ProcessNoise::default());
        Controller {
            mode: c.mode,
            kinematics: Kinematics::new(k),
            pid: Pid::new(c.kp, c.ki, c.kd, c.integral_limit_radps, k.omega_max_radps),
            memory,
            base_speed_mps: c.base_speed_mps,
            min_speed_mps: c.min_speed_mps,
            speed_error_gain: c.speed_error_gain,
            speed_curvature_gain_m: c.speed_curvature_gain_m,
            actuation_delay_ns: (k.actuation_delay_s * 1e9) as u64,
            effect_ns: (effect_s * 1e9) as u64,
            coast_ns: (c.coast_s * 1e9) as u64,
            min_confidence: c.min_confidence as f32,
            lookahead_m: config.control.lookahead_m,
            filter,
            filter_ns: 0,
            measured_ns: 0,
            last_pid_ns: None,
            history: History::new(capacity, k.motor_time_constant_s),
            crossing,
            last_update_ns: None,
            last: STOPPED,
            initial: (memory, crossing, filter),
        }
    }

    /// Forget everything seen and commanded, as a new controller with the current settings
    /// (after the wheels were held stopped). No allocation.
    pub fn restart(&mut self) {
        (self.memory, self.crossing, self.filter) = self.initial;
        (self.filter_ns, self.measured_ns) = (0, 0);
        self.last_pid_ns = None;
        self.last_update_ns = None;
        self.history.clear();
        self.pid.reset();
        self.last = STOPPED;
    }

    /// Take a live-tuning change ([`crate::tuning`]): speeds, PID gains and the look-ahead.
    /// The filter, the memory and the history keep their state. Field stores only.
    pub fn retune(&mut self, c: &crate::config::ControlConfig) {
        self.base_speed_mps = c.base_speed_mps;
        self.min_speed_mps = c.min_speed_mps;
        self.speed_error_gain = c.speed_error_gain;
        self.speed_curvature_gain_m = c.speed_curvature_gain_m;
        self.lookahead_m = c.lookahead_m;
        (self.pid.kp, self.pid.ki, self.pid.kd) = (c.kp, c.ki, c.kd);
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
            ControlMode::Fused => self.fused(estimate, fresh, now_ns),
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
            None => {
                self.filter.clear();
                self.crossing.clear();
                (0.0, 0.0, ControlState::Stopped, 0.0, 0.0)
            }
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
        estimate: Option<&LaneEstimate>,
        fresh: Option<LaneEstimate>,
        now_ns: u64,
    ) -> (f64, f64, ControlState, f64, f64) {
        self.advance_crossing(now_ns);
        if let Some(e) = estimate
            && self.filter.started()
        {
            let road_ends = e.stop_line.is_some_and(|l| {
                l.road_end_m
                    .is_some_and(|r| ROAD_END_PAST_LINE_M.contains(&(r - l.distance_m)))
            });
            self.crossing.observe(
                e.stop_line.map(|l| l.distance_m),
                road_ends,
                fresh.is_some(),
            );
        }
        if self.crossing.inside() {
            // The prediction drives on the lane the crossing gives (straight on, or the turn
            // where the road ends, from where the command computed now will act), corrected
            // while straight by the estimates the gate admits: carried to now, and counted as
            // fresh for the coast timeout (which restarts when the crossing ends).
            let lead_m = self.last.v_mps * self.effect_ns as f64 * 1e-9;
            let kappa = self.crossing.curvature(lead_m);
            self.filter.hold_curvature(kappa);
            if let Some(e) = fresh
                && kappa == 0.0
            {
                self.measure_in_crossing(&e);
            }
            self.predict_filter_to(now_ns);
            self.measured_ns = now_ns;
        } else {
            if let Some(e) = fresh {
                self.measure(&e, now_ns);
            }
            if let Some(e) = estimate
                && let Some(heading) = e.stop_line.and_then(|l| l.heading_rad)
            {
                self.measure_heading(heading as f64, e.frame_timestamp_ns, now_ns);
            }
        }
        if !self.filter.started() || now_ns.saturating_sub(self.measured_ns) > self.coast_ns {
            return self.lost(now_ns);
        }
        let mut predicted = self.filter;
        self.predict(
            &mut predicted,
            self.filter_ns,
            now_ns.saturating_add(self.effect_ns),
        );
        let lane = LaneArc {
            d: predicted.x[0],
            theta: predicted.x[1],
            kappa: predicted.x[2],
        };
        let (x, y) = lane.point_along(self.lookahead_m);
        let pursuit = 2.0 * y / (x * x + y * y).max(1e-6);
        if fresh.is_some() {
            // Where the lane goes, relative to the robot: what the direction memory remembers
            // in case the lines vanish.
            self.memory.observe(y.atan2(x), now_ns);
        }
        let v = (self.base_speed_mps
            / (1.0
                + self.speed_error_gain * lane.theta.abs()
                + self.speed_curvature_gain_m * lane.kappa.abs()))
        .clamp(
            self.min_speed_mps.min(self.base_speed_mps),
            self.base_speed_mps,
        );
        (v, v * pursuit, ControlState::Tracking, lane.d, lane.theta)
    }

    /// Count the distance driven since the last update, at the speed acting on the wheels.
    fn advance_crossing(&mut self, now_ns: u64) {
        if let Some(last) = self.last_update_ns.replace(now_ns) {
            let mid = last / 2 + now_ns / 2;
            let (v, _) = self.history.at(mid.saturating_sub(self.actuation_delay_ns));
            self.crossing
                .advance(v * now_ns.saturating_sub(last) as f64 * 1e-9);
        }
    }

    /// The filter takes estimate `e`: predicted to its capture instant, then updated.
    fn measure(&mut self, e: &LaneEstimate, now_ns: u64) {
        let (z, r) = self.measurement(e, e.curvature_per_m);
        if self.filter.update(z, r) != Gate::Refused {
            self.measured_ns = now_ns;
        }
    }

    /// Inside an intersection the filter takes estimate `e` through its gate, but never restarts
    /// from estimates it refuses, and the lane stays straight: the dead reckoning's drift (a
    /// wheel trim off by 0.03 turns the robot by ~0.2 rad/s) is corrected by the lines that
    /// continue, and neither a side road's corner, refused, nor a heading taken through the
    /// curvature's covariance can bend it into a side road.
    ///
    /// Nor is an estimate taken whose heading is less certain than the prediction's: a line
    /// that continues across is measured that sharply, a corner's or a side road's fragment is
    /// not, and many such fragments, each a small step through the gate, would add up to a
    /// turn off the road.
    fn measure_in_crossing(&mut self, e: &LaneEstimate) {
        let (z, r) = self.measurement(e, None);
        if r[(1, 1)] > self.filter.p[(1, 1)] {
            return;
        }
        self.filter.hold_curvature(0.0);
        self.filter.update_without_restart(z, r);
    }

    /// The filter predicted to `e`'s capture instant, and `e` as a measurement (z, R) with
    /// curvature `curvature_per_m` (`None`: not measured).
    fn measurement(
        &mut self,
        e: &LaneEstimate,
        curvature_per_m: Option<f32>,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        self.predict_filter_to(e.frame_timestamp_ns);
        let weight = (e.confidence as f64).clamp(0.05, 1.0);
        let std = [
            e.std.offset_m as f64,
            e.std.heading_rad as f64,
            if curvature_per_m.is_some() {
                e.std.curvature_per_m as f64
            } else {
                NO_CURVATURE_STD
            },
        ];
        let r = Matrix3::from_diagonal(&Vector3::from_fn(|i, _| {
            std[i].max(MIN_STD[i]).powi(2) / weight
        }));
        let z = Vector3::new(
            e.offset_m as f64,
            e.heading_rad as f64,
            curvature_per_m.map_or(self.filter.x[2], |k| k as f64),
        );
        (z, r)
    }

    /// The filter takes a heading seen from a stop line's angle in the frame of `frame_ns`. A
    /// filter not started yet (the robot started in front of the line, too near to see the
    /// lane before it) starts from it: the lane straight on, square to the line, centred.
    fn measure_heading(&mut self, heading_rad: f64, frame_ns: u64, now_ns: u64) {
        if !self.filter.started() {
            let std = [STOP_LINE_OFFSET_STD, STOP_LINE_HEADING_STD, MIN_STD[2]];
            let r = Matrix3::from_diagonal(&Vector3::from_fn(|i, _| std[i].powi(2)));
            self.filter.update(Vector3::new(0.0, heading_rad, 0.0), r);
            self.filter_ns = frame_ns;
            self.measured_ns = now_ns;
            return;
        }
        self.predict_filter_to(frame_ns);
        self.filter
            .update_heading(heading_rad, STOP_LINE_HEADING_STD.powi(2));
    }

    /// Predict the filter itself to `t_ns` (nothing if it describes a later instant already).
    fn predict_filter_to(&mut self, t_ns: u64) {
        let mut filter = self.filter;
        self.predict(&mut filter, self.filter_ns, t_ns);
        self.filter = filter;
        self.filter_ns = self.filter_ns.max(t_ns);
    }

    /// Predict `filter` from `from_ns` to `to_ns` with what the wheels were doing then (the
    /// response to commands issued `actuation_delay` before); at most [`MAX_PREDICT_S`] of it.
    fn predict(&self, filter: &mut LaneFilter, from_ns: u64, to_ns: u64) {
        let max_ns = (MAX_PREDICT_S * 1e9) as u64;
        let mut t = from_ns.max(to_ns.saturating_sub(max_ns));
        let step_ns = (PREDICT_STEP_S * 1e9) as u64;
        while t < to_ns {
            let h_ns = step_ns.min(to_ns - t);
            let (v, w) = self
                .history
                .at((t + h_ns / 2).saturating_sub(self.actuation_delay_ns));
            filter.predict(v, w, h_ns as f64 * 1e-9);
            t += h_ns;
        }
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

    fn retune(&mut self, change: &mut crate::tuning::Retune) {
        Controller::retune(self, &change.config.control);
    }

    fn restart(&mut self) {
        Controller::restart(self);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::lane_filter::RESET_AFTER_REFUSALS;
    use crate::lane::{LaneStd, LinesFound, StopLine};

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
            std: LaneStd {
                offset_m: 0.01,
                heading_rad: 0.03,
                curvature_per_m: 0.5,
            },
            found: LinesFound {
                yellow: true,
                white: true,
            },
            stop_line: None,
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
        // The robot has been commanded to turn left for the last 0.3 s; a frame captured now
        // says "on the centre, heading 0". By the time a new command acts, the commands already
        // sent will have turned it further left, so the controller must steer right of what the
        // frame alone asks.
        let t = 10_000_000_000u64;
        let cfg = config(ControlMode::Fused);
        let mut c = Controller::new(&cfg);
        for i in 0..10u64 {
            c.history.push(t - 300_000_000 + i * 30_000_000, 0.3, 1.5);
        }
        c.update(Some(&estimate(0.0, 0.0, t)), t);
        let predicted = c.last_command();
        assert!(
            (predicted.heading_rad - 1.5 * 0.15).abs() < 0.02,
            "predicted heading {predicted:?}"
        );
        let mut no_delay = cfg.clone();
        no_delay.kinematics.actuation_delay_s = 0.0;
        no_delay.kinematics.motor_time_constant_s = 0.0;
        let mut raw = Controller::new(&no_delay);
        raw.update(Some(&estimate(0.0, 0.0, t)), t);
        assert!(raw.last_command().omega_radps.abs() < 1e-9);
        assert!(predicted.omega_radps < -0.1, "{predicted:?}");
    }

    #[test]
    fn the_history_follows_each_command_with_the_motors_lag() {
        let mut h = History::new(8, 0.2);
        h.push(1_000_000_000, 0.3, 2.0);
        assert_eq!(
            h.at(999_999_999),
            (0.0, 0.0),
            "standing still before the first"
        );
        let (v, w) = h.at(1_200_000_000);
        let reached = 1.0 - (-1.0f64).exp();
        assert!((v - 0.3 * reached).abs() < 1e-9 && (w - 2.0 * reached).abs() < 1e-9);
        // A new command starts from where the wheels are, not from the old command.
        h.push(1_200_000_000, 0.3, 0.0);
        let (_, w) = h.at(1_400_000_000);
        assert!((w - 2.0 * reached * (-1.0f64).exp()).abs() < 1e-9, "{w}");
        let mut instant = History::new(8, 0.0);
        instant.push(1_000_000_000, 0.3, 2.0);
        assert_eq!(instant.at(1_000_000_000), (0.3, 2.0));
    }

    #[test]
    fn fused_filter_refuses_a_jump_then_follows_a_persistent_one() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        let period = 33_333_333u64;
        let mut t = 1_000_000_000u64;
        for _ in 0..5 {
            c.update(Some(&estimate(0.0, 0.0, t)), t);
            t += period;
        }
        // One frame that puts the lane 15 cm to the side (a marking mistaken for the other).
        c.update(Some(&estimate(0.15, 0.0, t)), t);
        assert!(
            c.last_command().offset_m.abs() < 0.02,
            "{:?}",
            c.last_command()
        );
        // The same again and again: the filter restarts from it.
        for _ in 0..RESET_AFTER_REFUSALS {
            t += period;
            c.update(Some(&estimate(0.15, 0.0, t)), t);
        }
        assert!(c.last_command().offset_m > 0.1, "{:?}", c.last_command());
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
        assert!(c.last_command().omega_radps > 0.5, "pursuit of a left bend");
        c.update(None, t0 + 300_000_000);
        assert_eq!(c.last_command().state, ControlState::Tracking, "coasting");
        let late = t0 + 1_600_000_000;
        let lost = EstimateLost::new(late);
        c.update(Some(&lost.0), late);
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

    const PERIOD_NS: u64 = 33_333_333;

    /// 30 frames centred on a straight lane from `t_ns`, frame `i` seeing `stop_line(i)`;
    /// returns the time after them.
    fn approach(
        c: &mut Controller,
        mut t_ns: u64,
        stop_line: impl Fn(u32) -> Option<StopLine>,
    ) -> u64 {
        for i in 0..30 {
            let mut e = estimate(0.0, 0.0, t_ns);
            e.stop_line = stop_line(i);
            c.update(Some(&e), t_ns);
            t_ns += PERIOD_NS;
        }
        t_ns
    }

    /// [`approach`] from 1 s, centred on a straight lane, the last five frames with a stop line
    /// ahead (the lane measured up to it), the last at 0.2 m, and a road end `road_end_past_m`
    /// past it.
    fn approach_line(c: &mut Controller, road_end_past_m: Option<f32>) -> u64 {
        approach(c, 1_000_000_000, |i| {
            let distance_m = 0.2 + 0.01 * (29 - i) as f32;
            (i >= 25).then_some(StopLine {
                distance_m,
                heading_rad: Some(0.0),
                road_end_m: road_end_past_m.map(|r| distance_m + r),
            })
        })
    }

    /// The stop line approached, then 30 cycles (1 s, 0.3 m) into the crossing without an
    /// estimate, so that the prediction's heading variance has grown: the time now.
    fn a_second_inside(c: &mut Controller) -> u64 {
        let t = approach_line(c, None) + 30 * PERIOD_NS;
        c.update(None, t);
        t
    }

    #[test]
    fn fused_crosses_an_intersection_on_its_prediction_refusing_a_corner() {
        let cfg = config(ControlMode::Fused);
        let mut c = Controller::new(&cfg);
        let mut t = approach_line(&mut c, None);
        // In the intersection the lines read a sharp right bend far off the lane (a side
        // road's corner): refused at first (the robot drives straight on), never a restart,
        // and the robot keeps driving past the coast timeout.
        let mut corner = estimate(-0.15, -0.6, t);
        corner.curvature_per_m = Some(-5.0);
        let mut driven = 0.0;
        let mut cycles = 0;
        while driven < 0.2 + cfg.control.crossing_m - 0.02 {
            corner.frame_timestamp_ns = t;
            c.update(Some(&corner), t);
            let cmd = c.last_command();
            assert_eq!(cmd.state, ControlState::Tracking, "{cmd:?}");
            if driven < 0.1 {
                assert!(cmd.omega_radps.abs() < 0.1, "{driven:.2} m: {cmd:?}");
            }
            driven += cmd.v_mps * PERIOD_NS as f64 * 1e-9;
            t += PERIOD_NS;
            cycles += 1;
        }
        assert!(
            cycles as f64 * PERIOD_NS as f64 * 1e-9 > cfg.control.coast_s,
            "{cycles} cycles"
        );
        // Past the intersection the estimates are taken as ever.
        for _ in 0..30 {
            corner.frame_timestamp_ns = t;
            c.update(Some(&corner), t);
            t += PERIOD_NS;
        }
        assert!(c.last_command().offset_m < -0.08, "{:?}", c.last_command());
    }

    #[test]
    fn inside_an_intersection_estimates_that_agree_correct_the_drift() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        let mut t = approach(&mut c, 1_000_000_000, |i| {
            (i >= 28).then_some(StopLine {
                distance_m: 0.15,
                heading_rad: None,
                road_end_m: None,
            })
        });
        // Inside: the lane seen 3 cm to the right, consistently (the robot drifted left).
        for _ in 0..20 {
            c.update(Some(&estimate(0.03, 0.0, t)), t);
            t += PERIOD_NS;
        }
        let cmd = c.last_command();
        assert!(cmd.offset_m > 0.02, "{cmd:?}");
        assert!(cmd.omega_radps < -0.1, "steers back right: {cmd:?}");
    }

    #[test]
    fn inside_an_intersection_estimates_less_certain_than_the_prediction_are_not_taken() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        // Inside, 1 s on: a corner's fragments read the robot pointing 9° right, each within
        // the grown gate but with a heading 0.25 rad uncertain, on every frame for 0.7 s.
        let mut t = a_second_inside(&mut c);
        let mut fragment = estimate(0.0, -0.16, t);
        fragment.std.heading_rad = 0.25;
        fragment.confidence = 0.5;
        for _ in 0..20 {
            fragment.frame_timestamp_ns = t;
            c.update(Some(&fragment), t);
            t += PERIOD_NS;
        }
        assert!(c.filter.x[1].abs() < 0.02, "{:?}", c.filter.x);
        // A line that continues across, measured sharply, is taken.
        for _ in 0..5 {
            c.update(Some(&estimate(0.0, -0.16, t)), t);
            t += PERIOD_NS;
        }
        assert!(c.filter.x[1] < -0.1, "{:?}", c.filter.x);
    }

    #[test]
    fn inside_an_intersection_a_heading_seen_off_does_not_bend_the_lane() {
        let mut c = Controller::new(&config(ControlMode::Fused));
        // Inside, 0.3 m on: the lines read the robot pointing 8° left of the lane (a corner's
        // edge), which the gate admits. The robot turns right to the lane's direction, and
        // then drives straight: the lane does not become a right bend.
        let mut t = a_second_inside(&mut c);
        for _ in 0..45 {
            c.update(Some(&estimate(0.0, 0.14, t)), t);
            t += PERIOD_NS;
        }
        let cmd = c.last_command();
        assert!(c.filter.x[2] == 0.0, "{:?}", c.filter.x);
        assert!(cmd.omega_radps.abs() < 0.5, "{cmd:?}");
    }

    #[test]
    fn where_the_road_ends_past_the_line_the_robot_turns_right_along_its_lane() {
        let cfg = config(ControlMode::Fused);
        // A white line across the path 0.55 m past the stop line, as a calibrated camera
        // measures it, and 0.3 m past, as one with its pitch a few degrees off does.
        for past_m in [0.55, 0.3] {
            let mut c = Controller::new(&cfg);
            let mut t = approach_line(&mut c, Some(past_m));
            // Inside, the lines read straight ahead: not taken while turning.
            let (mut driven, mut turned) = (0.0, 0.0);
            while driven < 0.2 + std::f64::consts::FRAC_PI_2 * 0.17 + 0.1 {
                c.update(Some(&estimate(0.0, 0.0, t)), t);
                let cmd = c.last_command();
                assert_eq!(cmd.state, ControlState::Tracking, "{cmd:?}");
                let dt = PERIOD_NS as f64 * 1e-9;
                if driven < 0.1 {
                    assert!(cmd.omega_radps.abs() < 0.1, "{driven:.2} m: {cmd:?}");
                }
                driven += cmd.v_mps * dt;
                turned += cmd.omega_radps * dt;
                t += PERIOD_NS;
            }
            assert!(
                (turned + std::f64::consts::FRAC_PI_2).abs() < 0.35,
                "{past_m} m past: a quarter turn right: {turned:.2} rad"
            );
        }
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
