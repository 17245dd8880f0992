//! # ducklane
//!
//! A lane-following autopilot for the Duckietown DB21M that runs as one static binary on the
//! robot, with no ROS and no Docker. It implements Gupta & Easwaran, *A Low-Cost Lane-Following
//! Algorithm for Cyber-Physical Robots* (NTU, arXiv:2208.10765), faithfully as the `paper` mode,
//! and improves on it in the `fused` mode (both lane markings, latency compensation).
//!
//! The library is what the binary, the integration tests and the tools share:
//! * [`cli`]: value checks shared by the subcommands' arguments.
//! * [`compose`]: the composition seam, where a config and a world's devices become the loop
//!   (the perception and control factories).
//! * [`config`]: the one typed configuration, validated with messages that name file, line,
//!   column, key, value and what is allowed.
//! * [`control`]: the controller (direction memory, PID, kinematics; `paper` and `fused`).
//! * [`executor`]: the fixed-rate loop Camera → perception → control → Drive, its monitor and
//!   its safety stops (watchdog, signals, panic hook).
//! * [`exit`]: the process exit codes, documented in one place.
//! * [`dev`]: development commands: the stage benchmark, the capture benchmark, the HIL
//!   frame feeder.
//! * [`lane`]: [`lane::LaneEstimate`], what perception hands control, and the sign convention.
//! * [`record`]: the run log: format, background writer, reader, export.
//! * [`lockstep`]: the worlds driven by a stream, one item per cycle: the pipe bridge for
//!   external simulators (protocol v1) and the replay of a log.
//! * [`stream`]: reading whole records from streams that may end anywhere.
//! * [`sim`]: `ducklane sim`, the runs against the built-in simulator and their scores.
//! * [`logging`]: the `tracing` subscriber set-up.
//! * [`robot`]: the DB21M brought up from the config (camera, motors, GPIO, encoders, LEDs),
//!   `run --dry-run` and the `hw` checks.
//! * [`vision`]: lane detection (the paper's image pipeline), zero-allocation, with `inspect`.
//!
//! Hardware, mocks and the simulator live in the `ducklane-hal` crate, behind traits.

pub mod calibration;
pub mod cli;
pub mod compose;
pub mod config;
pub mod control;
pub mod dev;
pub mod executor;
pub mod exit;
pub mod lane;
pub mod lockstep;
pub mod logging;
pub mod record;
pub mod robot;
pub mod sim;
pub mod stream;
pub mod tuning;
pub mod view;
pub mod vision;

pub use ducklane_hal as hal;
