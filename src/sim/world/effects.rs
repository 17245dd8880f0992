//! Which parts of the simulated world a domain randomisation varies: the set behind
//! `ducklane sim --randomize[=LIST]`. Each effect can be switched on alone, so that a failure
//! can be traced to one of them; the random draws are made whether or not an effect is on, so
//! switching one off leaves every other one as it was for the same seed.

use std::fmt;

/// A set of randomised effects.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Effects(u16);

impl Effects {
    /// Nothing randomised: the nominal world.
    pub const NONE: Effects = Effects(0);
    /// Exposure, colour cast, paint colours, sensor noise, blur, slow lighting drift.
    pub const COLOUR: Effects = Effects(1);
    /// Grain, mottling, worn patches and seams of the foam mats.
    pub const TEXTURE: Effects = Effects(1 << 1);
    /// Uneven light: vignetting, a brightness gradient across the image, a glare spot.
    pub const LIGHT: Effects = Effects(1 << 2);
    /// A bright floor beyond the road edge (wood, concrete, white tiles, carpet).
    pub const FLOOR: Effects = Effects(1 << 3);
    /// A barrel-distorting lens, which perception knows only from a calibration (±5 %).
    pub const LENS: Effects = Effects(1 << 4);
    /// The camera mounted a little off its calibration: pitch, yaw, height, forward offset.
    pub const MOUNT: Effects = Effects(1 << 5);
    /// Motors as built: constant, trim, baseline, and a gym-like actuation delay and lag.
    pub const MOTORS: Effects = Effects(1 << 6);
    /// Start poses off the lane centre and heading.
    pub const START: Effects = Effects(1 << 7);
    /// Every effect.
    pub const ALL: Effects = Effects((1 << 8) - 1);

    /// The name of each effect on the command line, with what it varies.
    pub const NAMES: [(&'static str, Effects, &'static str); 8] = [
        (
            "colour",
            Effects::COLOUR,
            "exposure, colour cast, paint colours, noise, blur, lighting drift",
        ),
        (
            "texture",
            Effects::TEXTURE,
            "mat grain, mottling, worn patches, seams",
        ),
        (
            "light",
            Effects::LIGHT,
            "vignetting, a brightness gradient, a glare spot",
        ),
        (
            "floor",
            Effects::FLOOR,
            "a bright floor beyond the road edge",
        ),
        (
            "lens",
            Effects::LENS,
            "barrel distortion, calibrated to within 5 %",
        ),
        (
            "mount",
            Effects::MOUNT,
            "camera pitch, yaw, height and offset off calibration",
        ),
        (
            "motors",
            Effects::MOTORS,
            "motor constant, trim, baseline, delay 0.1-0.2 s, lag",
        ),
        ("start", Effects::START, "start pose off the lane centre"),
    ];

    pub const fn contains(self, other: Effects) -> bool {
        self.0 & other.0 == other.0
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    pub const fn union(self, other: Effects) -> Effects {
        Effects(self.0 | other.0)
    }

    /// Parse a comma-separated list of effect names, `all` or `none`.
    pub fn parse(list: &str) -> Result<Effects, String> {
        let mut set = Effects::NONE;
        for name in list.split(',').map(str::trim) {
            match name {
                "all" => {
                    set = Effects::ALL;
                    continue;
                }
                "none" => continue,
                _ => {}
            }
            match Effects::NAMES.iter().find(|(n, _, _)| *n == name) {
                Some(&(_, e, _)) => set = set.union(e),
                None => {
                    let known: Vec<&str> = Effects::NAMES.iter().map(|(n, _, _)| *n).collect();
                    return Err(format!(
                        "unknown randomisation {name:?}; allowed: all, none, {}",
                        known.join(", ")
                    ));
                }
            }
        }
        Ok(set)
    }
}

/// `all`, `none`, or the names in the order of [`Effects::NAMES`], comma-separated.
impl fmt::Display for Effects {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if *self == Effects::ALL {
            return f.write_str("all");
        }
        if self.is_empty() {
            return f.write_str("none");
        }
        let names: Vec<&str> = Effects::NAMES
            .iter()
            .filter(|(_, e, _)| self.contains(*e))
            .map(|(n, _, _)| *n)
            .collect();
        f.write_str(&names.join(","))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_combine_and_print_back() {
        let e = Effects::parse("texture, lens").unwrap();
        assert!(e.contains(Effects::TEXTURE) && e.contains(Effects::LENS));
        assert!(!e.contains(Effects::LIGHT));
        assert_eq!(e.to_string(), "texture,lens");
        assert_eq!(Effects::parse("all").unwrap(), Effects::ALL);
        assert_eq!(Effects::ALL.to_string(), "all");
        let every = Effects::NAMES
            .iter()
            .fold(Effects::NONE, |acc, &(_, e, _)| acc.union(e));
        assert_eq!(every, Effects::ALL, "the names cover every bit");
    }

    #[test]
    fn an_unknown_name_is_an_error_that_lists_the_known_ones() {
        let err = Effects::parse("colour,glitter").unwrap_err();
        assert!(
            err.contains("\"glitter\"") && err.contains("texture"),
            "{err}"
        );
    }
}
