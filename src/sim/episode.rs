//! One simulated run and the paper's series of runs: building the world from the config, the
//! start tiles, and the fixed-rate loop around one [`Pilot`] cycle.
//!
//! The loop here is deliberately small: sleep (advance virtual time) to the next period's
//! deadline, run one cycle, stop when the run ended or time is up. The executor will replace it
//! by plugging its own per-cycle step in as a [`Pilot`]; the world, the starts and the scoring
//! stay the same.

use std::sync::Arc;

use anyhow::Result;
use ducklane_hal::scene::Pose2;
use ducklane_hal::sim::map::TileKind;
use ducklane_hal::sim::world::{START_NS, randomize_camera};
use ducklane_hal::sim::{
    Appearance, PhysicsParams, RunMetrics, SimParams, SimWorld, SplitMix64, Track,
};
use ducklane_hal::{Clock, Drive, HalError};

use super::oracle::OraclePerception;
use crate::config::Config;
use crate::control::Controller;

/// One control cycle against the simulated devices it owns.
pub trait Pilot {
    /// Perceive, decide, actuate, at loop time `now_ns`.
    fn cycle(&mut self, now_ns: u64) -> Result<(), HalError>;
    /// Cycles that missed their deadline (virtual time: only a pilot that measures its compute
    /// time against a budget can miss).
    fn deadline_misses(&self) -> u64 {
        0
    }
}

/// Builds the pilot of one run from its world.
pub type PilotFactory<'a> = dyn Fn(&SimWorld, &Config) -> Box<dyn Pilot> + 'a;

/// The controller driven by [`OraclePerception`] (tests and tuning only; see its doc).
pub struct OraclePilot {
    camera: ducklane_hal::sim::SimCamera,
    drive: ducklane_hal::sim::SimDrive,
    track: Arc<Track>,
    oracle: OraclePerception,
    controller: Controller,
}

impl OraclePilot {
    pub fn new(world: &SimWorld, config: &Config) -> OraclePilot {
        OraclePilot {
            camera: world.camera(),
            drive: world.drive(),
            track: world.track(),
            oracle: OraclePerception {
                lookahead_m: config.vision.lookahead_m,
            },
            controller: Controller::new(config),
        }
    }

    /// The factory for [`run_series`].
    pub fn factory() -> Box<PilotFactory<'static>> {
        Box::new(|w, c| Box::new(OraclePilot::new(w, c)))
    }
}

impl Pilot for OraclePilot {
    fn cycle(&mut self, now_ns: u64) -> Result<(), HalError> {
        let estimate = self
            .camera
            .latest_capture()
            .map(|c| self.oracle.estimate(&self.track, &c, now_ns));
        let duty = self.controller.update(estimate.as_ref(), now_ns);
        self.drive.set(duty)
    }
}

/// What a series of runs is asked to do.
#[derive(Clone, Debug)]
pub struct SeriesSpec {
    pub runs: usize,
    pub seconds: f64,
    pub randomize: bool,
    /// Overrides `[sim] actuation_delay_s`.
    pub delay_s: Option<f64>,
    pub realtime: bool,
}

/// The outcome of one run.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub run: usize,
    /// (column, row) of the start tile.
    pub start_tile: (usize, usize),
    pub metrics: RunMetrics,
    pub deadline_misses: u64,
    pub frames_dropped: u64,
    pub trajectory: Vec<Pose2>,
}

/// The world's parameters for run `run` of a series: the config's robot and camera, randomised
/// (seeded per run) when asked.
pub fn sim_params(config: &Config, spec: &SeriesSpec, run: usize) -> SimParams {
    let s = &config.sim;
    let k = &config.kinematics;
    let mut rng = SplitMix64::stream(s.seed, run as u64 + 1);
    let mut physics = PhysicsParams {
        dt_s: s.physics_dt_s,
        actuation_delay_s: spec.delay_s.unwrap_or(s.actuation_delay_s),
        motor_time_constant_s: s.motor_time_constant_s,
        motor_k_radps: k.k,
        motor_trim: 0.0,
        wheel_radius_m: k.radius_m,
        baseline_m: k.baseline_m,
        encoder_ticks_per_rev: config.hardware.encoder_ticks_per_rev,
    };
    let mut camera = config.camera.model();
    let randomize = spec.randomize || s.randomize;
    let appearance = if randomize {
        // The robot as built differs from its calibration: motor constant ±5 %, trim ±0.03,
        // baseline ±3 %; and the camera's mounting a little.
        physics.motor_k_radps *= rng.range(0.95, 1.05);
        physics.motor_trim = rng.range(-0.03, 0.03);
        physics.baseline_m *= rng.range(0.97, 1.03);
        camera = randomize_camera(&camera, &mut rng);
        Appearance::randomized(&mut rng, s.noise_std)
    } else {
        Appearance::nominal(s.noise_std)
    };
    SimParams {
        physics,
        camera,
        fps: config.camera.fps as f64,
        pixel_format: config.camera.pixel_format,
        appearance,
        seed: rng.next_u64(),
        realtime: spec.realtime,
        trajectory_capacity: (spec.seconds * 10.0).ceil() as usize + 2,
    }
}

/// The start pose of each run: start tiles about 3 tiles apart along the route, straight tiles
/// preferred (AIDO starts on straights), in the middle of the tile on the lane centre; with
/// randomisation ±3 cm and ±10° off it.
pub fn start_poses(
    track: &Track,
    runs: usize,
    seed: u64,
    randomize: bool,
) -> Vec<(Pose2, (usize, usize))> {
    let g = &track.graph;
    let map = &track.map;
    // The first straight tile in reading order, entered in its own direction of travel.
    let first = (0..map.rows)
        .flat_map(|r| (0..map.cols).map(move |c| (c, r)))
        .find_map(|(c, r)| match map.tile(c, r) {
            TileKind::Straight(d) => g.piece_entering(c, r, d),
            _ => None,
        })
        .or_else(|| (!g.pieces.is_empty()).then_some(0))
        .expect("a checked map has road");
    let route = g.route(first, g.pieces.len());
    let n = route.len();
    let spacing = if n >= 3 * runs {
        3
    } else {
        (n / runs.max(1)).max(1)
    };
    let mut rng = SplitMix64::stream(seed, 0x57A27);
    (0..runs)
        .map(|i| {
            let base = (i * spacing) % n;
            let idx = (0..n)
                .map(|k| (base + k) % n)
                .find(|&j| {
                    let p = &g.pieces[route[j]];
                    p.entry == p.exit
                })
                .unwrap_or(base);
            let piece = &g.pieces[route[idx]];
            let mut pose = piece.point_at(piece.length_m / 2.0);
            if randomize {
                let off = rng.range(-0.03, 0.03);
                let (s, c) = pose.yaw_rad.sin_cos();
                pose.x_m -= s * off;
                pose.y_m += c * off;
                pose.yaw_rad += rng.range(-10.0, 10.0f64).to_radians();
            }
            (pose, (piece.col, piece.row))
        })
        .collect()
}

/// Run one episode: the pilot at `[executor] rate_hz` until the run ends or `seconds` pass.
/// `progress` is called once per simulated second.
pub fn run_episode(
    world: &SimWorld,
    pilot: &mut dyn Pilot,
    config: &Config,
    seconds: f64,
    progress: &mut dyn FnMut(),
) -> Result<(RunMetrics, u64)> {
    let clock = world.clock();
    let period_ns = (1e9 / config.executor.rate_hz).round() as u64;
    let end_ns = START_NS + (seconds * 1e9).round() as u64;
    let second = 1_000_000_000u64;
    let mut next_tick = START_NS + second;
    let mut deadline = START_NS;
    loop {
        deadline += period_ns;
        let target = deadline.min(end_ns);
        clock.sleep_until_ns(target);
        let now = clock.now_ns();
        while now >= next_tick {
            progress();
            next_tick += second;
        }
        if world.metrics().ended.is_some() || target >= end_ns {
            break;
        }
        pilot.cycle(now)?;
    }
    let mut drive = world.drive();
    drive.stop()?;
    let mut m = world.metrics();
    if m.ended.is_none() {
        // Survived until time ran out (the per-step sum may differ from it by rounding).
        m.survival_s = seconds;
    }
    Ok((m, pilot.deadline_misses()))
}

/// The paper's protocol: `spec.runs` runs from start tiles about 3 tiles apart.
pub fn run_series(
    track: &Arc<Track>,
    config: &Config,
    spec: &SeriesSpec,
    factory: &PilotFactory<'_>,
    progress: &mut dyn FnMut(),
) -> Result<Vec<RunResult>> {
    let starts = start_poses(
        track,
        spec.runs,
        config.sim.seed,
        spec.randomize || config.sim.randomize,
    );
    let mut out = Vec::with_capacity(spec.runs);
    for (run, (pose, start_tile)) in starts.into_iter().enumerate() {
        let world = SimWorld::new(sim_params(config, spec, run), track.clone(), pose);
        let mut pilot = factory(&world, config);
        let (metrics, deadline_misses) =
            run_episode(&world, pilot.as_mut(), config, spec.seconds, progress)?;
        out.push(RunResult {
            run: run + 1,
            start_tile,
            metrics,
            deadline_misses,
            frames_dropped: world.camera_stats().dropped,
            trajectory: world.trajectory(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::load_map;

    fn spec() -> SeriesSpec {
        SeriesSpec {
            runs: 5,
            seconds: 60.0,
            randomize: false,
            delay_s: None,
            realtime: false,
        }
    }

    #[test]
    fn starts_are_distinct_straight_tiles_three_tiles_apart_on_the_lane_centre() {
        let track = Track::new(load_map("loop").unwrap());
        let starts = start_poses(&track, 5, 1, false);
        let g = &track.graph;
        let route = g.route(track.lane_pose(starts[0].0).unwrap().piece, g.pieces.len());
        let mut positions = Vec::new();
        for (pose, tile) in &starts {
            let lp = track.lane_pose(*pose).unwrap();
            assert!(lp.offset_m.abs() < 1e-9 && lp.heading_rad.abs() < 1e-9);
            let p = &g.pieces[lp.piece];
            assert_eq!((p.col, p.row), *tile);
            assert_eq!(p.entry, p.exit, "a straight tile");
            positions.push(route.iter().position(|&r| r == lp.piece).unwrap());
        }
        // 20 tiles: 0, 3, 6, 9, 12 along the route, moved on to the next straight if needed.
        for w in positions.windows(2) {
            assert!((3..=4).contains(&(w[1] - w[0])), "{positions:?}");
        }
        let randomized = start_poses(&track, 5, 1, true);
        assert_ne!(randomized[0].0, starts[0].0);
        assert_eq!(randomized, start_poses(&track, 5, 1, true), "seeded");
    }

    #[test]
    fn sim_params_follow_the_config_and_randomise_per_run_and_seed() {
        let config = Config::default();
        let nominal = sim_params(&config, &spec(), 0);
        assert_eq!(
            nominal.physics.actuation_delay_s,
            config.sim.actuation_delay_s
        );
        assert_eq!(nominal.physics.motor_k_radps, config.kinematics.k);
        assert_eq!(nominal.camera, config.camera.model());
        let delayed = sim_params(
            &config,
            &SeriesSpec {
                delay_s: Some(0.15),
                ..spec()
            },
            0,
        );
        assert_eq!(delayed.physics.actuation_delay_s, 0.15);
        let r = SeriesSpec {
            randomize: true,
            ..spec()
        };
        let (a, b) = (sim_params(&config, &r, 0), sim_params(&config, &r, 1));
        assert_ne!(a.physics.motor_k_radps, config.kinematics.k);
        assert_ne!(a.camera.pitch_rad, b.camera.pitch_rad, "each run its own");
        assert_eq!(
            a,
            sim_params(&config, &r, 0),
            "the same seed, the same world"
        );
    }
}
