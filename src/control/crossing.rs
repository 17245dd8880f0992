//! Crossing an intersection. While a red stop line is in view ahead, the lane is measured on the
//! floor before it (perception cuts its fit there); once the line is too near for that (no lane
//! found) or has passed out of view, the fused controller drives on its lane filter's
//! prediction, straight on, without measurements, until `crossing_m` past the line. Where the
//! road does not go on (a white line across the path: a three-way junction met from its stem),
//! it turns left, on an arc that ends in the far lane of the crossing road, a lane's half-width
//! before that line, then follows the lane again.
//!
//! Why blind: inside an intersection tile the lane has no markings of its own; what the camera
//! sees there are the white corners that turn into the side roads and the other lanes' lines,
//! and a lane fitted through them bends into a side road or across the oncoming lane. The lane
//! before the stop line was measured up to the line, and the filter, predicted with the
//! commands, carries it across the tile (about 2 s of dead reckoning at 0.3 m/s).
//!
//! The distance is counted by [`Crossing::advance`] from the speeds acting on the wheels; each
//! sighting of the line moves the end to `crossing_m` past it, so the nearest (most exact)
//! sighting decides.
//!
//! Left, not right, because the camera sees the road's end too late for the right turn: the
//! right lane's turn (a 0.17 m radius on Duckietown's tiles) begins at the stop line, and the far
//! edge comes into view (at the default camera, 0.38 m ahead) only once the robot is 0.15-0.2 m
//! past it; the far lane lies 0.4 m past the stop line, which an arc from there still reaches.

/// Where the robot is with respect to the next intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    /// How far past a stop line's near edge the crossing ends \[m\]; 0 = crossings are off.
    length_m: f64,
    /// Half a lane's width \[m\]: from a line to the centre of the lane beside it.
    half_lane_m: f64,
    /// Distance driven since start-up \[m\].
    travelled_m: f64,
    phase: Phase,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// No intersection ahead.
    Lane,
    /// A stop line in view; the crossing ends at this `travelled_m`.
    Approach { ends_at_m: f64 },
    /// The line passed out of view: driving blind until this `travelled_m`.
    Blind { ends_at_m: f64 },
    /// The road ended ahead: turning, blind, until this `travelled_m`.
    Turn { ends_at_m: f64 },
}

/// How the lane the controller follows changes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LaneChange {
    /// The lane goes straight on from here (its curvature is 0).
    Straighten,
    /// The lane is now an arc of this curvature \[1/m\] through the robot (offset 0).
    Turn(f64),
}

/// The tightest turn taken at a road's end \[m\]: nearer than this, the road's end is taken
/// for what it is, and the crossing goes on straight (and leaves the road).
const MIN_TURN_RADIUS_M: f64 = 0.1;

impl Crossing {
    pub fn new(length_m: f64, lane_width_m: f64) -> Crossing {
        Crossing {
            length_m,
            half_lane_m: lane_width_m / 2.0,
            travelled_m: 0.0,
            phase: Phase::Lane,
        }
    }

    /// The robot moved `distance_m` along its heading. Returns [`LaneChange::Straighten`]
    /// when a turn ends.
    pub fn advance(&mut self, distance_m: f64) -> Option<LaneChange> {
        self.travelled_m += distance_m;
        match self.phase {
            Phase::Approach { ends_at_m }
            | Phase::Blind { ends_at_m }
            | Phase::Turn { ends_at_m }
                if self.travelled_m >= ends_at_m =>
            {
                let turned = matches!(self.phase, Phase::Turn { .. });
                self.phase = Phase::Lane;
                turned.then_some(LaneChange::Straighten)
            }
            _ => None,
        }
    }

    /// A new frame saw a stop line's near edge `stop_line_m` ahead, or none, a white line across
    /// the path `road_end_m` ahead, or none, and a usable lane (`lane`) or not. Returns how the
    /// lane changes: straight on when the blind part of a crossing begins (the line was in view
    /// and is not any more, or is and the lane before it is not), a turn when the road ends.
    pub fn observe(
        &mut self,
        stop_line_m: Option<f32>,
        road_end_m: Option<f32>,
        lane: bool,
    ) -> Option<LaneChange> {
        if self.length_m <= 0.0 {
            return None;
        }
        match (self.phase, stop_line_m) {
            (Phase::Lane | Phase::Approach { .. }, Some(d)) => {
                let ends_at_m = self.travelled_m + (d as f64).max(0.0) + self.length_m;
                let blind = !lane && matches!(self.phase, Phase::Approach { .. });
                self.phase = if blind {
                    Phase::Blind { ends_at_m }
                } else {
                    Phase::Approach { ends_at_m }
                };
                blind.then_some(LaneChange::Straighten)
            }
            (Phase::Approach { ends_at_m }, None) => {
                self.phase = Phase::Blind { ends_at_m };
                Some(LaneChange::Straighten)
            }
            // Inside the intersection a stop line seen ahead is another lane's (of a side road
            // met at an angle) or the next intersection's, past this one.
            (Phase::Blind { .. }, _) => {
                let radius_m = road_end_m? as f64 - self.half_lane_m;
                if radius_m < MIN_TURN_RADIUS_M {
                    return None;
                }
                self.phase = Phase::Turn {
                    ends_at_m: self.travelled_m + std::f64::consts::FRAC_PI_2 * radius_m,
                };
                Some(LaneChange::Turn(1.0 / radius_m))
            }
            (Phase::Turn { .. }, _) | (Phase::Lane, None) => None,
        }
    }

    /// Whether the robot is in the blind part of a crossing: no measurements.
    pub fn blind(&self) -> bool {
        matches!(self.phase, Phase::Blind { .. } | Phase::Turn { .. })
    }

    /// Forget the crossing (the controller stopped).
    pub fn clear(&mut self) {
        self.phase = Phase::Lane;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STRAIGHT: Option<LaneChange> = Some(LaneChange::Straighten);

    #[test]
    fn a_crossing_is_blind_from_losing_the_line_to_its_length_past_the_line() {
        let mut c = Crossing::new(0.6, 0.2);
        assert_eq!(c.observe(Some(0.3), None, true), None);
        c.advance(0.1);
        // Seen again, nearer: the end is measured from this sighting.
        assert_eq!(c.observe(Some(0.19), None, true), None);
        assert!(!c.blind(), "measuring up to the line");
        c.advance(0.05);
        assert_eq!(c.observe(None, None, true), STRAIGHT, "out of view");
        assert!(c.blind());
        assert_eq!(c.observe(Some(0.3), None, true), None, "a line inside");
        c.advance(0.72);
        assert!(c.blind(), "0.87 m of 0.1 + 0.19 + 0.6");
        assert_eq!(c.advance(0.03), None);
        assert!(!c.blind());
        assert_eq!(c.observe(None, None, true), None);
        assert_eq!(c.observe(Some(0.3), None, true), None, "the next one");
        assert_eq!(c.observe(Some(0.15), None, false), STRAIGHT, "too near");
        assert!(c.blind());
    }

    #[test]
    fn a_first_sighting_without_a_lane_is_not_yet_a_crossing() {
        // The robot may not have been driving towards it (started beside a junction).
        let mut c = Crossing::new(0.6, 0.2);
        assert_eq!(c.observe(Some(0.15), None, false), None);
        assert!(!c.blind());
    }

    #[test]
    fn where_the_road_ends_it_turns_left_into_the_far_lane_then_follows_the_lane() {
        let mut c = Crossing::new(0.6, 0.2);
        // A white line across the path before the crossing is not a road's end (a curve's
        // outer edge crosses the view).
        assert_eq!(c.observe(None, Some(0.3), true), None);
        c.observe(Some(0.2), None, true);
        c.observe(None, None, true);
        c.advance(0.15);
        // The far edge 0.35 m ahead: the far lane's centre is 0.25 m ahead.
        let Some(LaneChange::Turn(k)) = c.observe(None, Some(0.35), false) else {
            panic!("no turn");
        };
        assert!((k - 4.0).abs() < 1e-6, "{k}");
        assert!(c.blind());
        assert_eq!(c.observe(None, Some(0.2), false), None, "one turn");
        // A quarter circle of 0.25 m: 0.393 m.
        assert_eq!(c.advance(0.38), None);
        assert_eq!(c.advance(0.02), STRAIGHT);
        assert!(!c.blind());
    }

    #[test]
    fn a_zero_length_turns_crossings_off() {
        let mut c = Crossing::new(0.0, 0.2);
        assert_eq!(c.observe(Some(0.2), None, true), None);
        assert_eq!(c.observe(None, Some(0.3), true), None);
        assert!(!c.blind());
    }
}
