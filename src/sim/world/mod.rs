//! The simulated world: a Duckietown map, its road rendered by [`scene`], differential-drive
//! physics and AIDO-style metrics, behind the same [`Camera`](crate::hal::Camera),
//! [`Drive`](crate::hal::Drive), [`Clock`](crate::hal::Clock) and
//! [`Encoders`](crate::hal::Encoders) traits as the robot. One file per job:
//! * [`map`]: the map YAML and its tiles;
//! * [`lane_graph`]: the right-hand lane through the tiles, and lane poses;
//! * [`road`]: the map as a [`scene::Scene`] (Duckietown's tape geometry);
//! * [`physics`]: motors, delay, body motion, encoders;
//! * [`appearance`]: how the image looks (palette, grain, uneven light, noise, blur);
//! * [`effects`]: which of those, and of the robot, a randomisation varies;
//! * [`devices`]: the camera, drive, clock and encoders over the world, in virtual time;
//! * [`scene`]: the road renderer (also what the vision tests render their frames with);
//! * [`metrics`]: survival, tiles, distance, time out of lane, offset;
//! * [`rng`]: the seeded generator behind every random choice.

pub mod appearance;
pub mod devices;
pub mod effects;
pub mod lane_graph;
pub mod map;
pub mod metrics;
pub mod physics;
pub mod rng;
pub mod road;
pub mod scene;

pub use appearance::{Appearance, Glare, Light};
pub use devices::{
    Capture, SimCamera, SimClock, SimDrive, SimEncoders, SimParams, SimWorld, Track,
};
pub use effects::Effects;
pub use lane_graph::{LaneGraph, LanePose};
pub use map::{Dir, Map, MapError};
pub use metrics::{EndReason, RunMetrics};
pub use physics::{Physics, PhysicsParams};
pub use rng::SplitMix64;
