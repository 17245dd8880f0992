//! Crossing an intersection. While a red stop line is in view ahead, the lane is measured on the
//! floor before it (perception cuts its fit there); once the line is too near for that (no lane
//! found) or has passed out of view, the fused controller drives on its lane filter's
//! prediction, straight on, until `crossing_m` past the line, taking the estimates its gate
//! admits but never restarting from the others, and never their curvature.
//!
//! Why: inside an intersection tile the lane has no markings of its own; what the camera
//! sees there are the white corners that turn into the side roads and the other lanes' lines,
//! and a lane fitted through them bends into a side road or across the oncoming lane. The lane
//! before the stop line was measured up to the line, and the filter, predicted with the
//! commands, carries it across the tile (about 2 s at 0.3 m/s); the lines that agree with it (a
//! continuous edge on the far side) correct the dead reckoning's drift (a wheel trim off by 0.03
//! turns the robot by ~0.2 rad/s).
//!
//! The distance is counted by [`Crossing::advance`] from the speeds acting on the wheels; each
//! sighting of the line moves the end to `crossing_m` past it, so the nearest (most exact)
//! sighting decides.

/// Where the robot is with respect to the next intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    /// How far past a stop line's near edge the crossing ends \[m\]; 0 = crossings are off.
    length_m: f64,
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
    /// The line passed out of view: inside the intersection until this `travelled_m`.
    Inside { ends_at_m: f64 },
}

impl Crossing {
    pub fn new(length_m: f64) -> Crossing {
        Crossing {
            length_m,
            travelled_m: 0.0,
            phase: Phase::Lane,
        }
    }

    /// The robot moved `distance_m` along its heading.
    pub fn advance(&mut self, distance_m: f64) {
        self.travelled_m += distance_m;
        if let Phase::Approach { ends_at_m } | Phase::Inside { ends_at_m } = self.phase
            && self.travelled_m >= ends_at_m
        {
            self.phase = Phase::Lane;
        }
    }

    /// A new frame saw a stop line's near edge `stop_line_m` ahead, or none, and a usable lane
    /// (`lane`) or not. Returns whether the robot enters the intersection with it: the line was
    /// in view and is not any more, or is and the lane before it is not.
    pub fn observe(&mut self, stop_line_m: Option<f32>, lane: bool) -> bool {
        if self.length_m <= 0.0 {
            return false;
        }
        match (self.phase, stop_line_m) {
            (Phase::Lane | Phase::Approach { .. }, Some(d)) => {
                let ends_at_m = self.travelled_m + (d as f64).max(0.0) + self.length_m;
                let inside = !lane && matches!(self.phase, Phase::Approach { .. });
                self.phase = if inside {
                    Phase::Inside { ends_at_m }
                } else {
                    Phase::Approach { ends_at_m }
                };
                inside
            }
            (Phase::Approach { ends_at_m }, None) => {
                self.phase = Phase::Inside { ends_at_m };
                true
            }
            // Inside the intersection a stop line seen ahead is another lane's (of a side road
            // met at an angle) or the next intersection's, past this one.
            (Phase::Inside { .. }, _) | (Phase::Lane, None) => false,
        }
    }

    /// Whether the robot is inside an intersection (on the prediction, not the estimates).
    pub fn inside(&self) -> bool {
        matches!(self.phase, Phase::Inside { .. })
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
        let mut c = Crossing::new(0.6);
        assert!(!c.observe(Some(0.3), true));
        c.advance(0.1);
        // Seen again, nearer: the end is measured from this sighting.
        assert!(!c.observe(Some(0.19), true));
        assert!(!c.inside(), "measuring up to the line");
        c.advance(0.05);
        assert!(c.observe(None, true), "the line passed out of view");
        assert!(c.inside());
        assert!(!c.observe(Some(0.3), true), "a line seen inside");
        c.advance(0.72);
        assert!(c.inside(), "0.87 m of 0.1 + 0.19 + 0.6");
        c.advance(0.03);
        assert!(!c.inside());
        assert!(!c.observe(None, true));
        assert!(!c.observe(Some(0.3), true), "the next intersection");
        assert!(
            c.observe(Some(0.15), false),
            "too near to see the lane before it"
        );
        assert!(c.inside());
    }

    #[test]
    fn a_first_sighting_without_a_lane_is_not_yet_a_crossing() {
        // The robot may not have been driving towards it (started beside a junction).
        let mut c = Crossing::new(0.6);
        assert!(!c.observe(Some(0.15), false));
        assert!(!c.inside());
    }

    #[test]
    fn a_zero_length_turns_crossings_off() {
        let mut c = Crossing::new(0.0);
        assert!(!c.observe(Some(0.2), true));
        assert!(!c.observe(None, true));
        assert!(!c.inside());
    }
}
