//! **Oracle perception: for tests and controller tuning only.** It reads the simulated robot's
//! true pose at each capture instant and turns it into the [`LaneEstimate`] a perfect vision
//! pipeline would produce, without rendering a pixel. It exists to validate the controller,
//! the physics and the metrics on their own, and it is never what `ducklane sim` should score a
//! release with: that is the real vision pipeline on rendered frames.

use std::sync::Arc;

use ducklane_hal::Frame;

use super::world::lane_graph::wrap_angle;
use super::world::scene::Pose2;
use super::world::{Capture, SimWorld, Track};
use crate::executor::Perceive;
use crate::lane::{LaneEstimate, LinesFound};

/// The oracle as the loop's perception stage: the ground truth of the capture whose (blank)
/// frame the loop got.
pub struct OracleStage {
    world: SimWorld,
    track: Arc<Track>,
    oracle: OraclePerception,
}

impl OracleStage {
    pub fn new(world: &SimWorld, lookahead_m: f64) -> OracleStage {
        OracleStage {
            world: world.clone(),
            track: world.track(),
            oracle: OraclePerception { lookahead_m },
        }
    }
}

impl Perceive for OracleStage {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        match self.world.delivered_capture() {
            Some(c) if c.sequence == frame.sequence => {
                self.oracle.estimate(&self.track, &c, now_ns)
            }
            // Cannot happen: the frame is the capture just delivered.
            _ => LaneEstimate::default(),
        }
    }
}

/// Ground truth → [`LaneEstimate`]. Allocation-free.
#[derive(Clone, Copy, Debug)]
pub struct OraclePerception {
    /// Where the paper's centre-line angle is measured, ahead of the robot \[m\].
    pub lookahead_m: f64,
}

impl OraclePerception {
    /// The estimate for a capture: offset and heading of the robot in its lane, the mean
    /// curvature over the lookahead, and the paper's angle (the lane's direction at the lookahead
    /// relative to the robot). Off the road nothing is found.
    pub fn estimate(&self, track: &Track, capture: &Capture, now_ns: u64) -> LaneEstimate {
        let base = LaneEstimate::nothing_found(capture.sequence, capture.timestamp_ns, now_ns);
        let Some(lp) = capture.lane else {
            return base;
        };
        let g = &track.graph;
        const SAMPLES: usize = 5;
        let mut kappa = 0.0;
        for i in 0..SAMPLES {
            let ds = self.lookahead_m * i as f64 / (SAMPLES - 1) as f64;
            let (p, _) = g.advance(lp.piece, lp.along_m.max(0.0), ds);
            kappa += g.pieces[p].curvature_per_m() / SAMPLES as f64;
        }
        let (p, s) = g.advance(lp.piece, lp.along_m.max(0.0), self.lookahead_m);
        let ahead: Pose2 = g.pieces[p].point_at(s);
        LaneEstimate {
            heading_rad: lp.heading_rad as f32,
            offset_m: lp.offset_m as f32,
            curvature_per_m: Some(kappa as f32),
            paper_angle_rad: Some(wrap_angle(ahead.yaw_rad - capture.pose.yaw_rad) as f32),
            confidence: 1.0,
            found: LinesFound {
                yellow: true,
                white: true,
            },
            ..base
        }
    }
}
