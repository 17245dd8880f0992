//! The built-in simulator: a Duckietown map, its road rendered by the shared [`crate::scene`]
//! renderer, differential-drive physics, and AIDO-style metrics, behind the same
//! [`crate::Camera`], [`crate::Drive`], [`crate::Clock`] and [`crate::Encoders`] traits as the
//! robot. One file per job:
//! * [`map`]: the map YAML, tile connectivity, the lane graph and lane poses;
//! * [`road`]: the map as a [`crate::scene::Scene`] (tape geometry of db21m-hardware.md §7);
//! * [`physics`]: motors, delay, body motion, encoders;
//! * [`appearance`]: how the image looks (palette, grain, uneven light, noise, blur);
//! * [`effects`]: which of those, and of the robot, a randomisation varies;
//! * [`world`]: the devices and virtual time;
//! * [`metrics`]: survival, tiles, distance, time out of lane, offset;
//! * [`rng`]: the seeded generator behind every random choice.

pub mod appearance;
pub mod effects;
pub mod map;
pub mod metrics;
pub mod physics;
pub mod rng;
pub mod road;
pub mod world;

pub use appearance::{Appearance, Glare, Light};
pub use effects::Effects;
pub use map::{Dir, LaneGraph, LanePose, Map, MapError};
pub use metrics::{EndReason, RunMetrics};
pub use physics::{Physics, PhysicsParams};
pub use rng::SplitMix64;
pub use world::{Capture, SimCamera, SimClock, SimDrive, SimEncoders, SimParams, SimWorld, Track};
