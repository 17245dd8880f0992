//! `ducklane hw trim`: Duckietown's wheel trim, measured with the encoders instead of by eye.
//!
//! The robot drives straight ahead (as the kinematics with the current trim command it) at a
//! low speed for a few seconds. Each wheel's encoder ticks over the run, divided by its duty,
//! are that motor's rate per duty, m_l and m_r. Duckietown's kinematics give the right wheel
//! duty ∝ gain + trim and the left ∝ gain − trim, so the trim that turns both wheels alike is
//! gain·(m_l − m_r)/(m_l + m_r). A motor's rate is not quite proportional to its duty (dead
//! zone, PWM offset), so the next run drives with that trim and measures again; two runs in a
//! row that agree within [`AGREEMENT`] confirm it. The result is written as the robot's
//! Duckietown `kinematics/ROBOT.yaml`, its other keys kept as they were.
//!
//! Equal wheel rotation is straight driving only if both wheels have the same radius: a worn
//! tyre still drifts, and Duckietown's visual check (drive along a line) shows it.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};

use crate::config::{Config, KinematicsConfig};
use crate::control::kinematics::Kinematics;
use crate::hal::{Clock, Drive, EncoderTicks, Encoders};

/// Time for the motors to reach their speed before counting \[s\].
const SETTLE_S: f64 = 0.3;
/// Two successive trims within this of each other confirm the result.
pub const AGREEMENT: f64 = 0.005;
/// Runs before giving up on agreement.
pub const MAX_RUNS: usize = 3;
/// Fewest ticks per wheel and run for a trim to mean anything (one tick is then 2 %).
const MIN_TICKS: i64 = 50;

/// How each run drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimDrive {
    pub speed_mps: f64,
    /// Counting time of each run \[s\].
    pub seconds: f64,
}

/// One straight run: the trim it drove with, the ticks counted and the trim they call for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimRun {
    pub trim: f64,
    pub ticks: EncoderTicks,
    pub next_trim: f64,
}

/// Drive one straight run with `trim`. `None` if `stop` was set (wheels stopped).
pub fn measure(
    drive: &mut dyn Drive,
    clock: &dyn Clock,
    encoders: &dyn Encoders,
    kinematics: &KinematicsConfig,
    trim: f64,
    how: TrimDrive,
    stop: &AtomicBool,
) -> Result<Option<TrimRun>> {
    let duty = Kinematics::new(&KinematicsConfig {
        trim,
        ..kinematics.clone()
    })
    .inverse(how.speed_mps, 0.0);
    let wait =
        |seconds: f64| super::checks::wait(clock, clock.now_ns() + (seconds * 1e9) as u64, stop);
    let counted = super::checks::run_then_stop(drive, clock, stop, |drive| {
        drive.set(duty).context("straight run")?;
        if !wait(SETTLE_S) {
            return Ok(None);
        }
        let before = encoders.ticks();
        if !wait(how.seconds) {
            return Ok(None);
        }
        let after = encoders.ticks();
        Ok(Some(EncoderTicks {
            left: after.left - before.left,
            right: after.right - before.right,
        }))
    })?;
    let Some(ticks) = counted else {
        return Ok(None);
    };
    if ticks.left < MIN_TICKS || ticks.right < MIN_TICKS {
        bail!(
            "the wheels turned too little to measure (ticks left {}, right {}; at least {MIN_TICKS} \
             forward each): are the wheels on the floor, the encoders connected, the speed high \
             enough?",
            ticks.left,
            ticks.right
        );
    }
    let m_l = ticks.left as f64 / duty.left as f64;
    let m_r = ticks.right as f64 / duty.right as f64;
    Ok(Some(TrimRun {
        trim,
        ticks,
        next_trim: kinematics.gain * (m_l - m_r) / (m_l + m_r),
    }))
}

/// Runs until two trims agree (at most [`MAX_RUNS`]); each run is reported to `report`.
/// `Ok(None)` if interrupted; an error if the runs do not agree.
pub fn calibrate(
    drive: &mut dyn Drive,
    clock: &dyn Clock,
    encoders: &dyn Encoders,
    kinematics: &KinematicsConfig,
    how: TrimDrive,
    stop: &AtomicBool,
    mut report: impl FnMut(usize, &TrimRun),
) -> Result<Option<f64>> {
    let mut trim = kinematics.trim;
    for run in 1..=MAX_RUNS {
        let Some(r) = measure(drive, clock, encoders, kinematics, trim, how, stop)? else {
            return Ok(None);
        };
        report(run, &r);
        if run > 1 && (r.next_trim - r.trim).abs() <= AGREEMENT {
            return Ok(Some(r.next_trim));
        }
        trim = r.next_trim;
    }
    bail!(
        "{MAX_RUNS} runs did not agree within {AGREEMENT} (last trim {trim:.4}): the wheels may \
         slip, or the floor may not be level"
    )
}

/// The robot's kinematics file with `trim` in it: `existing` (the robot's own file, or
/// Duckietown's default) with its `trim` line replaced and every other line kept; without a
/// file, the six keys of `kinematics`.
pub fn kinematics_yaml(existing: Option<&str>, kinematics: &KinematicsConfig, trim: f64) -> String {
    let line = format!("trim: {trim:.6}");
    match existing {
        Some(text) => {
            let mut out = String::new();
            let mut replaced = false;
            for l in text.lines() {
                if l.starts_with("trim:") {
                    out.push_str(&line);
                    replaced = true;
                } else {
                    out.push_str(l);
                }
                out.push('\n');
            }
            if !replaced {
                out.push_str(&line);
                out.push('\n');
            }
            out
        }
        None => format!(
            "baseline: {}\ngain: {}\nk: {}\nlimit: {}\nradius: {}\n{line}\n",
            kinematics.baseline_m,
            kinematics.gain,
            kinematics.k,
            kinematics.limit,
            kinematics.radius_m
        ),
    }
}

/// Where the result goes: `out`, else the robot's own `kinematics/ROBOT.yaml` under
/// `[calibration] directory`; and the text it starts from (that file, else Duckietown's
/// `default.yaml` beside it).
pub fn destination(c: &Config, out: Option<&Path>) -> Result<(PathBuf, Option<String>)> {
    let (path, fallback) = match (out, c.calibration.files()) {
        (Some(p), _) => (p.to_path_buf(), None),
        (None, Some((dir, robot))) => (
            dir.join("kinematics").join(format!("{robot}.yaml")),
            Some(dir.join("kinematics/default.yaml")),
        ),
        (None, None) => bail!(
            "nowhere to write the trim: set [calibration] directory (Duckietown's \
             /data/config/calibrations) or give --out FILE"
        ),
    };
    let read = |p: &Path| std::fs::read_to_string(p).ok();
    let existing = read(&path).or_else(|| fallback.as_deref().and_then(read));
    Ok((path, existing))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::episode::straight_world;

    const HOW: TrimDrive = TrimDrive {
        speed_mps: 0.15,
        seconds: 2.0,
    };

    fn calibrate_in_sim(motor_trim: f64, stop: &AtomicBool) -> Result<Option<f64>> {
        let c = Config::default();
        let world = straight_world(&c, motor_trim).unwrap();
        let runs = std::cell::Cell::new(0);
        let found = calibrate(
            &mut world.drive(),
            &world.clock(),
            &world.encoders(),
            &c.kinematics,
            HOW,
            stop,
            |_, _| runs.set(runs.get() + 1),
        );
        assert!(runs.get() <= MAX_RUNS);
        found
    }

    /// The simulated motors run `1 ± m` times the nominal rate; the kinematics' right duty is
    /// ∝ gain + trim, so the trim that drives straight is −gain·m (gain 1 here).
    #[test]
    fn recovers_a_simulated_mismatch_of_a_tenth_within_a_hundredth() {
        let go = AtomicBool::new(false);
        for m in [0.1, -0.1, 0.0, 0.04] {
            let trim = calibrate_in_sim(m, &go).unwrap().unwrap();
            assert!((trim + m).abs() < 0.01, "mismatch {m}: trim {trim}");
        }
    }

    #[test]
    fn an_interrupted_run_writes_nothing_and_a_stalled_wheel_is_an_error() {
        assert_eq!(calibrate_in_sim(0.1, &AtomicBool::new(true)).unwrap(), None);
        let e = calibrate_in_sim(0.98, &AtomicBool::new(false))
            .unwrap_err()
            .to_string();
        assert!(e.contains("the wheels turned too little to measure"), "{e}");
    }

    #[test]
    fn the_kinematics_file_keeps_every_other_line() {
        let k = Config::default().kinematics;
        let text = "calibration_time: 2018-05-02\ngain: 0.54\ntrim: -0.06\nbaseline: 0.1\n";
        assert_eq!(
            kinematics_yaml(Some(text), &k, 0.0321),
            "calibration_time: 2018-05-02\ngain: 0.54\ntrim: 0.032100\nbaseline: 0.1\n"
        );
        assert_eq!(
            kinematics_yaml(Some("gain: 1\n"), &k, -0.5),
            "gain: 1\ntrim: -0.500000\n"
        );
        let fresh = kinematics_yaml(None, &k, 0.01);
        assert!(
            fresh.contains("radius: 0.0318\ntrim: 0.010000\n"),
            "{fresh}"
        );
    }
}
