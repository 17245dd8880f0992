//! The paper's direction memory: one integer (left / straight / right) remembers which way the
//! lane went last, and carries the robot when the line is lost.
//!
//! While a line is seen, [`DirectionMemory::observe`] sets the direction from the angle of the
//! lane with a dead band: |angle| below `straight_band` is straight. When the line is lost,
//! [`DirectionMemory::lost`] keeps turning the remembered way at a reduced speed (what a robot
//! that drove into a curve should do: the curve goes on), and gives up after
//! `lost_line_timeout`.

/// Which way the lane went when it was last seen: the paper's single integer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(i8)]
pub enum Turn {
    Right = -1,
    Straight = 0,
    Left = 1,
}

/// Direction memory and the lost-line behaviour. A few compares per call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionMemory {
    turn: Turn,
    band_rad: f64,
    speed_fraction: f64,
    omega_radps: f64,
    timeout_ns: u64,
    last_seen_ns: Option<u64>,
}

impl DirectionMemory {
    pub fn new(band_rad: f64, speed_fraction: f64, omega_radps: f64, timeout_s: f64) -> Self {
        DirectionMemory {
            turn: Turn::Straight,
            band_rad,
            speed_fraction,
            omega_radps,
            timeout_ns: (timeout_s * 1e9) as u64,
            last_seen_ns: None,
        }
    }

    /// A line was seen at `now_ns` and the lane heads off at `angle_rad` (positive = left).
    pub fn observe(&mut self, angle_rad: f64, now_ns: u64) -> Turn {
        self.turn = if angle_rad > self.band_rad {
            Turn::Left
        } else if angle_rad < -self.band_rad {
            Turn::Right
        } else {
            Turn::Straight
        };
        self.last_seen_ns = Some(now_ns);
        self.turn
    }

    pub fn turn(&self) -> Turn {
        self.turn
    }

    /// No line at `now_ns`: (v, ω) to keep going the remembered way at a fraction of
    /// `base_speed_mps`, or `None` (stop) once no line has been seen for the timeout (or never).
    pub fn lost(&self, now_ns: u64, base_speed_mps: f64) -> Option<(f64, f64)> {
        let seen = self.last_seen_ns?;
        if now_ns.saturating_sub(seen) > self.timeout_ns {
            return None;
        }
        Some((
            base_speed_mps * self.speed_fraction,
            self.turn as i8 as f64 * self.omega_radps,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dead_band_decides_straight_and_the_sign_decides_the_side() {
        let mut m = DirectionMemory::new(5f64.to_radians(), 0.5, 2.0, 2.0);
        assert_eq!(m.observe(0.05, 0), Turn::Straight);
        assert_eq!(m.observe(0.2, 0), Turn::Left);
        assert_eq!(m.observe(-0.2, 0), Turn::Right);
        assert_eq!(m.turn() as i8, -1);
    }

    #[test]
    fn lost_line_keeps_turning_the_remembered_way_slower_then_stops() {
        let mut m = DirectionMemory::new(0.1, 0.5, 2.0, 2.0);
        assert_eq!(m.lost(0, 0.3), None, "never saw a line: stop");
        m.observe(0.3, 1_000_000_000);
        assert_eq!(m.lost(2_000_000_000, 0.3), Some((0.15, 2.0)));
        m.observe(-0.3, 1_000_000_000);
        assert_eq!(m.lost(2_900_000_000, 0.3), Some((0.15, -2.0)));
        assert_eq!(m.lost(3_000_000_001, 0.3), None, "timeout: stop");
    }
}
