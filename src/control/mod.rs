//! The control half of the paper, and the fused controller that improves on it. One job per
//! file:
//! * [`kinematics`]: Duckietown's inverse/forward kinematics (v, ω) ↔ wheel duties;
//! * [`pid`]: PID with anti-windup and derivative on measurement;
//! * [`direction`]: the paper's one-integer direction memory and lost-line behaviour;
//! * [`crossing`]: when the fused mode crosses an intersection on its prediction;
//! * [`controller`]: the two modes, `paper` and `fused` (latency-compensated).

pub mod controller;
pub mod crossing;
pub mod direction;
pub mod kinematics;
pub mod lane_filter;
pub mod pid;

pub use controller::{Command, ControlState, Controller};
pub use direction::{DirectionMemory, Turn};
pub use kinematics::Kinematics;
pub use pid::Pid;
