//! Development commands: what measures ducklane and feeds its test rigs, as opposed to what
//! drives the robot.
//!
//! * [`bench`](mod@bench): `ducklane bench`, each lane-detection stage timed beside the memory floor;
//! * [`capture_bench`]: `ducklane hil-capture-bench`, the two V4L2 capture modes side by side
//!   (in the HIL VM);
//! * [`hil_feed`]: `ducklane hil-feed`, the frame feeder of the HIL VM (`tools/hil/`).

pub mod bench;
pub mod capture_bench;
pub mod hil_feed;
