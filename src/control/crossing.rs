//! Crossing an intersection. While a red stop line is in view ahead, the lane is measured on the
//! floor before it (perception cuts its fit there); once the line is too near for that (no lane
//! found) or has passed out of view, the fused controller drives on its lane filter's
//! prediction, straight on, until `crossing_m` past the line, taking the estimates its gate
//! admits that are as certain of the heading as the prediction, but never restarting from the
//! others, the lane held straight.
//!
//! Why: inside an intersection tile the lane has no markings of its own; what the camera
//! sees there are the white corners that turn into the side roads and the other lanes' lines,
//! and a lane fitted through them bends into a side road or across the oncoming lane. The lane
//! before the stop line was measured up to the line, and the filter, predicted with the
//! commands, carries it across the tile (about 2 s at 0.3 m/s); the lines that agree with it (a
//! continuous edge on the far side) correct the dead reckoning's drift (a wheel trim off by 0.03
//! turns the robot by ~0.2 rad/s).
//!
//! Where the road does not go on (a three-way junction met from its stem: perception sees a
//! white line across the path a road's width past the stop line, [`StopLine::road_end_m`]),
//! the robot turns along its lane instead: a quarter circle of the right bend's radius from the
//! stop line, on the prediction alone (the lines in view during the turn are the junction's,
//! in every direction), then lane following again just past it.
//!
//! The distance is counted by [`Crossing::advance`] from the speeds acting on the wheels; each
//! sighting of the line moves its place, so the nearest (most exact) sighting decides.
//!
//! [`StopLine::road_end_m`]: crate::lane::StopLine::road_end_m

use std::f64::consts::FRAC_PI_2;

/// A road end this far past the stop line's near edge is the far side of the crossing road
/// \[m\]: a Duckietown tile (0.585 m) less the line's place on it (gym-duckietown: 0.52-0.56),
/// or less, as a camera whose pitch or field of view is off measures it (the gym randomises
/// both by ±20 %): far floor shrinks more than near floor. With the pitch 2.7° low, 0.55 m past
/// a line seen at 0.30 m was measured as 0.31 m.
pub const ROAD_END_PAST_LINE_M: std::ops::Range<f32> = 0.25..0.7;
/// Sightings of a road end past the line that commit the approach to the turn: one frame can
/// be a glint.
pub const ROAD_END_SIGHTINGS: u32 = 3;
/// Lane following resumes this far past the turn's end \[m\].
const TURN_EXIT_M: f64 = 0.05;
/// A stop line seen from inside an intersection, before the robot reached it, within this of
/// where it was is the same line (the next ones are a lane or a tile further) \[m\].
const SAME_LINE_M: f64 = 0.1;

/// Where the robot is with respect to the next intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    /// How far past a stop line's near edge the crossing ends \[m\]; 0 = crossings are off.
    length_m: f64,
    /// Radius of the lane centre's turn where the road ends \[m\] (the right bend's).
    turn_radius_m: f64,
    /// Distance driven since start-up \[m\].
    travelled_m: f64,
    phase: Phase,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// No intersection ahead.
    Lane,
    /// A stop line in view, its near edge at `line_at_m` of `travelled_m`; the road seen to
    /// end past it `road_ends` times.
    Approach { line_at_m: f64, road_ends: u32 },
    /// The line passed out of view, or the lane before it did: inside the intersection,
    /// turning if the road was seen to end [`ROAD_END_SIGHTINGS`] times.
    Inside { line_at_m: f64, road_ends: u32 },
}

impl Crossing {
    pub fn new(length_m: f64, turn_radius_m: f64) -> Crossing {
        Crossing {
            length_m,
            turn_radius_m,
            travelled_m: 0.0,
            phase: Phase::Lane,
        }
    }

    /// The robot moved `distance_m` along its heading.
    pub fn advance(&mut self, distance_m: f64) {
        self.travelled_m += distance_m;
        if let Some(ends_at_m) = self.ends_at_m()
            && self.travelled_m >= ends_at_m
        {
            self.phase = Phase::Lane;
        }
    }

    /// Where (of `travelled_m`) the crossing ends: `length_m` past the line, or just past the
    /// turn.
    fn ends_at_m(&self) -> Option<f64> {
        match self.phase {
            Phase::Lane => None,
            Phase::Inside { line_at_m, .. } if self.turns() => {
                Some(line_at_m + self.turn_length_m() + TURN_EXIT_M)
            }
            Phase::Approach { line_at_m, .. } | Phase::Inside { line_at_m, .. } => {
                Some(line_at_m + self.length_m)
            }
        }
    }

    /// Whether the robot is inside an intersection where the road ends, turning along its
    /// lane.
    fn turns(&self) -> bool {
        matches!(self.phase, Phase::Inside { road_ends, .. } if road_ends >= ROAD_END_SIGHTINGS)
    }

    fn turn_length_m(&self) -> f64 {
        FRAC_PI_2 * self.turn_radius_m
    }

    /// A new frame saw a stop line's near edge `stop_line_m` ahead (and, with `road_ends`, a
    /// road end past it), or none, and a usable lane (`lane`) or not. The robot enters the
    /// intersection when the line was in view and is not any more, or is and the lane before it
    /// is not; the line, while still in view before the robot, goes on counting the road's end
    /// (the lane before it is lost first when the robot meets the line at an angle).
    pub fn observe(&mut self, stop_line_m: Option<f32>, road_ends: bool, lane: bool) {
        if self.length_m <= 0.0 {
            return;
        }
        let Some(d) = stop_line_m else {
            if let Phase::Approach {
                line_at_m,
                road_ends,
            } = self.phase
            {
                self.phase = Phase::Inside {
                    line_at_m,
                    road_ends,
                };
            }
            return;
        };
        let seen_at_m = self.travelled_m + (d as f64).max(0.0);
        let seen = road_ends as u32;
        self.phase = match self.phase {
            Phase::Lane => Phase::Approach {
                line_at_m: seen_at_m,
                road_ends: seen,
            },
            Phase::Approach { road_ends, .. } if lane => Phase::Approach {
                line_at_m: seen_at_m,
                road_ends: road_ends + seen,
            },
            Phase::Approach { road_ends, .. } => Phase::Inside {
                line_at_m: seen_at_m,
                road_ends: road_ends + seen,
            },
            Phase::Inside {
                line_at_m,
                road_ends,
            } if self.travelled_m < line_at_m && (seen_at_m - line_at_m).abs() <= SAME_LINE_M => {
                Phase::Inside {
                    line_at_m: seen_at_m,
                    road_ends: road_ends + seen,
                }
            }
            // Any other stop line seen ahead inside the intersection is another lane's (of a
            // side road met at an angle) or the next intersection's, past this one.
            inside @ Phase::Inside { .. } => inside,
        };
    }

    /// Whether the robot is inside an intersection (on the prediction, not the estimates).
    pub fn inside(&self) -> bool {
        matches!(self.phase, Phase::Inside { .. })
    }

    /// The lane's curvature inside the intersection where the robot will be `lead_m` further
    /// on \[1/m\]: the right turn's from the stop line for a quarter circle where the road
    /// ends, else straight (0).
    pub fn curvature(&self, lead_m: f64) -> f64 {
        match self.phase {
            Phase::Inside { line_at_m, .. }
                if self.turns()
                    && (0.0..self.turn_length_m())
                        .contains(&(self.travelled_m + lead_m - line_at_m)) =>
            {
                -1.0 / self.turn_radius_m
            }
            _ => 0.0,
        }
    }

    /// Forget the crossing (the controller stopped).
    pub fn clear(&mut self) {
        self.phase = Phase::Lane;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crossing_is_inside_from_losing_the_line_to_its_length_past_the_line() {
        let mut c = Crossing::new(0.6, 0.17);
        c.observe(Some(0.3), false, true);
        assert!(!c.inside());
        c.advance(0.1);
        // Seen again, nearer: the end is measured from this sighting.
        c.observe(Some(0.19), false, true);
        assert!(!c.inside(), "measuring up to the line");
        c.advance(0.05);
        c.observe(None, false, true);
        assert!(c.inside(), "the line passed out of view");
        c.observe(Some(0.3), false, true);
        assert!(c.inside(), "a line seen inside");
        c.advance(0.72);
        assert!(c.inside(), "0.87 m of 0.1 + 0.19 + 0.6");
        c.advance(0.03);
        assert!(!c.inside());
        c.observe(None, false, true);
        assert!(!c.inside());
        c.observe(Some(0.3), false, true);
        assert!(!c.inside(), "the next intersection");
        c.observe(Some(0.15), false, false);
        assert!(c.inside(), "too near to see the lane before it");
    }

    #[test]
    fn a_first_sighting_without_a_lane_is_not_yet_a_crossing() {
        // The robot may not have been driving towards it (started beside a junction).
        let mut c = Crossing::new(0.6, 0.17);
        c.observe(Some(0.15), false, false);
        assert!(!c.inside());
    }

    #[test]
    fn the_line_still_in_view_inside_goes_on_counting_the_road_end() {
        // Met at an angle, the lane before the line is lost first (0.25 m before it); the road
        // end comes into view only then.
        let mut c = Crossing::new(0.6, 0.2);
        c.observe(Some(0.35), false, true);
        c.advance(0.1);
        c.observe(Some(0.25), false, false);
        assert!(c.inside());
        for _ in 0..ROAD_END_SIGHTINGS {
            c.advance(0.03);
            c.observe(Some(0.22), true, false);
        }
        // The nearest sighting: the line 0.22 m ahead after 0.19 m.
        assert_eq!(c.curvature(0.0), 0.0, "before the line");
        c.advance(0.25);
        assert_eq!(c.curvature(0.0), -5.0, "turning past the line");
        // A line seen past this one, or once the robot is past it, is not this one.
        let mut c = Crossing::new(0.6, 0.2);
        c.observe(Some(0.35), false, true);
        c.observe(None, false, true);
        for d in [0.5, 0.5, 0.5] {
            c.observe(Some(d), true, true);
        }
        c.advance(0.4);
        for d in [0.0, 0.0, 0.0] {
            c.observe(Some(d), true, true);
        }
        assert_eq!(c.curvature(0.0), 0.0);
        assert!(c.inside());
    }

    #[test]
    fn a_zero_length_turns_crossings_off() {
        let mut c = Crossing::new(0.0, 0.17);
        c.observe(Some(0.2), false, true);
        assert!(!c.inside());
        c.observe(None, false, true);
        assert!(!c.inside());
    }

    #[test]
    fn where_the_road_ends_the_crossing_is_a_quarter_turn_right_from_the_line() {
        let mut c = Crossing::new(0.6, 0.2);
        // Two sightings of the road's end are not enough, three are.
        c.observe(Some(0.3), true, true);
        assert!(!c.inside());
        c.advance(0.05);
        c.observe(Some(0.25), true, true);
        assert!(!c.inside());
        c.advance(0.05);
        c.observe(Some(0.2), false, true);
        assert!(!c.inside());
        c.observe(None, false, true);
        assert!(c.inside());
        assert_eq!(c.curvature(0.0), 0.0, "no turn on two sightings");
        let mut c = Crossing::new(0.6, 0.2);
        for d in [0.3, 0.25, 0.2] {
            c.observe(Some(d), true, true);
            assert!(!c.inside());
            c.advance(0.05);
        }
        c.observe(None, false, true);
        assert!(c.inside());
        // The line's near edge was 0.2 m ahead after 0.1 m: at 0.3 m of the 0.15 m driven.
        assert_eq!(c.curvature(0.0), 0.0, "before the line");
        assert_eq!(
            c.curvature(0.16),
            -5.0,
            "the command acts 0.16 m on: past the line"
        );
        c.advance(0.2);
        assert_eq!(c.curvature(0.0), -5.0);
        c.advance(0.3);
        assert_eq!(c.curvature(0.0), 0.0, "past the quarter circle (0.314 m)");
        assert!(c.inside());
        c.advance(0.05);
        assert!(!c.inside(), "lane following again past the turn");
    }
}
