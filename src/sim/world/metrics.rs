//! Scoring a run the way the paper and AIDO do (AIDO's metrics are duckietown-world's
//! `rules/in_drivable_lane.py`: survival time, distance along the lane, time out of lane).
//!
//! * **In lane**: the robot's centre (axle midpoint) is on a road tile, between the centre of the
//!   yellow line (offset +0.117 m) and the centre of the white edge (−0.129 m) of the lane it is
//!   driving along, heading within ±90° of that lane (AIDO's "valid lane pose").
//! * A run **ends** when the robot has been out of its lane for more than 0.5 s in a row, at
//!   once when its centre leaves the road (the gym's invalid pose), or when it has entered no
//!   new tile for 15 s (the Duckietown lane-following benchmark's rule: a robot that parks is
//!   not credited with survival); the runner also ends it when time runs out. Survival time is
//!   the time until then.
//! * **Tiles**: each entry into the tile that the lane leads to next (driving on). **Distance**:
//!   progress along the lane centre, ∫ v·cos θ / (1 − κ·d) dt (AIDO's `driven_lanedir`).
//! * **Mean |offset|**: time average of the lateral offset while on the road.
//!
//! `observe` runs once per physics step and never allocates.

use super::lane_graph::{LaneGraph, LanePose};
use super::map::{LANE_CENTRE_OFFSET_M, Map};
use super::road::WHITE_CENTRE_OFFSET_M;
use crate::sim::world::scene::Pose2;

/// How long the robot may be out of its lane before the run ends \[s\].
pub const OUT_OF_LANE_LIMIT_S: f64 = 0.5;
/// How long the robot may go without entering a new tile before the run ends \[s\].
pub const NO_PROGRESS_LIMIT_S: f64 = 15.0;

/// Why a run ended before its time was up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndReason {
    /// Out of its lane for more than 0.5 s.
    LeftLane,
    /// The centre left the road tiles.
    OffRoad,
    /// No new tile entered for 15 s: parked or stuck.
    NoProgress,
}

/// The scores of one run so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunMetrics {
    pub survival_s: f64,
    pub tiles: u32,
    pub distance_m: f64,
    pub out_of_lane_s: f64,
    pub mean_abs_offset_m: f64,
    pub ended: Option<EndReason>,
}

/// Accumulates [`RunMetrics`] step by step.
#[derive(Clone, Debug, Default)]
pub struct MetricsState {
    m: RunMetrics,
    out_streak_s: f64,
    /// Time since the last tile was entered (or since the start).
    since_tile_s: f64,
    on_road_s: f64,
    abs_offset_integral: f64,
    last_piece: Option<usize>,
    last_tile: Option<(usize, usize)>,
    lane: Option<LanePose>,
}

impl MetricsState {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a lane pose counts as "in the lane".
    pub fn in_lane(lp: &LanePose) -> bool {
        let lane_right = -(WHITE_CENTRE_OFFSET_M - LANE_CENTRE_OFFSET_M);
        lp.offset_m <= LANE_CENTRE_OFFSET_M
            && lp.offset_m >= lane_right
            && lp.heading_rad.abs() < std::f64::consts::FRAC_PI_2
    }

    /// Account for one step of `dt_s` ending at `pose`, moving at forward speed `v_mps`.
    /// Budget: one lane-pose query (a tile lookup and at most 12 pieces), well under 1 µs.
    pub fn observe(&mut self, map: &Map, graph: &LaneGraph, pose: Pose2, v_mps: f64, dt_s: f64) {
        if self.m.ended.is_some() {
            self.lane = graph.lane_pose_along(map, pose, self.last_piece);
            return;
        }
        self.m.survival_s += dt_s;
        let lane = graph.lane_pose_along(map, pose, self.last_piece);
        self.lane = lane;
        let Some(lp) = lane else {
            self.m.out_of_lane_s += dt_s;
            self.m.ended = Some(EndReason::OffRoad);
            return;
        };
        self.on_road_s += dt_s;
        self.abs_offset_integral += lp.offset_m.abs() * dt_s;
        self.m.mean_abs_offset_m = self.abs_offset_integral / self.on_road_s;
        let denom = (1.0 - lp.curvature_per_m * lp.offset_m).max(0.1);
        self.m.distance_m += v_mps * lp.heading_rad.cos() / denom * dt_s;
        let piece = &graph.pieces[lp.piece];
        let tile = (piece.col, piece.row);
        if self.last_tile != Some(tile) {
            if let Some(prev) = self.last_piece
                && graph.next(prev) == lp.piece
            {
                self.m.tiles += 1;
                self.since_tile_s = 0.0;
            }
            self.last_tile = Some(tile);
        }
        self.since_tile_s += dt_s;
        if self.since_tile_s > NO_PROGRESS_LIMIT_S + 1e-9 {
            self.m.ended = Some(EndReason::NoProgress);
        }
        self.last_piece = Some(lp.piece);
        if Self::in_lane(&lp) {
            self.out_streak_s = 0.0;
        } else {
            self.m.out_of_lane_s += dt_s;
            self.out_streak_s += dt_s;
            if self.out_streak_s > OUT_OF_LANE_LIMIT_S + 1e-9 {
                self.m.ended = Some(EndReason::LeftLane);
            }
        }
    }

    pub fn metrics(&self) -> RunMetrics {
        self.m
    }

    /// The lane pose at the last observed step (`None` off the road or before the first).
    pub fn lane(&self) -> Option<LanePose> {
        self.lane
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track() -> (Map, LaneGraph) {
        // A 3x2 loop: bottom row heading east, top row heading west.
        let m = Map::parse(
            "tiles:\n- [curve_left/W, straight/W, curve_left/N]\n- [curve_left/S, straight/E, curve_left/E]\n",
        )
        .unwrap();
        let g = LaneGraph::new(&m);
        (m, g)
    }

    #[test]
    fn driving_the_lane_centre_scores_tiles_and_distance_and_stays_in_lane() {
        let (m, g) = track();
        let start = g.piece_entering(1, 1, super::super::map::Dir::E).unwrap();
        let mut st = MetricsState::new();
        let (mut piece, mut along) = (start, 0.0);
        let dt = 0.01;
        for _ in 0..1000 {
            (piece, along) = g.advance(piece, along, 0.3 * dt);
            st.observe(&m, &g, g.pieces[piece].point_at(along), 0.3, dt);
        }
        let r = st.metrics();
        assert_eq!(r.ended, None);
        assert!((r.survival_s - 10.0).abs() < 1e-6);
        assert!((r.distance_m - 3.0).abs() < 0.01, "{}", r.distance_m);
        assert!(r.mean_abs_offset_m < 1e-6 && r.out_of_lane_s == 0.0);
        // 3 m along a loop of 0.585-m straights and 0.643-m left curves: 4 or 5 tile entries.
        assert!((4..=5).contains(&r.tiles), "{}", r.tiles);
    }

    #[test]
    fn a_robot_that_enters_no_new_tile_for_15_s_has_stopped_surviving() {
        let (m, g) = track();
        let start = g.piece_entering(1, 1, super::super::map::Dir::E).unwrap();
        let parked = g.pieces[start].point_at(0.1);
        let mut st = MetricsState::new();
        for _ in 0..1500 {
            st.observe(&m, &g, parked, 0.0, 0.01);
        }
        assert_eq!(st.metrics().ended, None, "15 s is still allowed");
        st.observe(&m, &g, parked, 0.0, 0.01);
        assert_eq!(st.metrics().ended, Some(EndReason::NoProgress));
        assert!((st.metrics().survival_s - 15.01).abs() < 1e-6);
    }

    #[test]
    fn out_of_lane_for_more_than_half_a_second_ends_the_run() {
        let (m, g) = track();
        let start = g.piece_entering(1, 1, super::super::map::Dir::E).unwrap();
        let p = g.pieces[start].point_at(0.1);
        // 15 cm left of the lane centre: on the yellow line's far side, in the other lane.
        let (s, c) = p.yaw_rad.sin_cos();
        let left = Pose2 {
            x_m: p.x_m - s * 0.15,
            y_m: p.y_m + c * 0.15,
            ..p
        };
        let mut st = MetricsState::new();
        for _ in 0..50 {
            st.observe(&m, &g, left, 0.0, 0.01);
        }
        assert_eq!(st.metrics().ended, None, "0.5 s is still allowed");
        st.observe(&m, &g, left, 0.0, 0.01);
        assert_eq!(st.metrics().ended, Some(EndReason::LeftLane));
        let mut st = MetricsState::new();
        st.observe(&m, &g, Pose2 { x_m: -0.5, ..p }, 0.0, 0.01);
        assert_eq!(st.metrics().ended, Some(EndReason::OffRoad));
    }
}
