//! One simulated run and the paper's series of runs: building the world from the config, the
//! start tiles, and the run itself, which is the real [`Executor`](crate::executor::Executor)
//! (the loop that drives the robot) against the simulated camera, drive and clock, in virtual
//! time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use ducklane_hal::{Drive, Projection};

use super::world::devices::{START_NS, randomize_camera};
use super::world::map::TileKind;
use super::world::scene::Pose2;
use super::world::{
    Appearance, Effects, PhysicsParams, RunMetrics, SimParams, SimWorld, SplitMix64, Track,
};
use crate::compose::{self, FrameShape, Pace, Perception, PerceptionSource, World};
use crate::config::Config;
use crate::executor::{CycleRecord, Observer, RunLimits};
use crate::record::RecordingObserver;

/// Ends the run when the robot has left its lane, reports progress each simulated second, and
/// records the cycles when asked.
struct EpisodeObserver<'a> {
    world: SimWorld,
    stop: Arc<AtomicBool>,
    next_tick_ns: u64,
    progress: &'a mut dyn FnMut(),
    recorder: Option<RecordingObserver>,
    /// The live view's tap, to show the robot on the map.
    tap: Option<Arc<crate::view::Tap>>,
}

impl Observer for EpisodeObserver<'_> {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        if let Some(rec) = &mut self.recorder {
            rec.on_cycle(r);
        }
        if let Some(tap) = &self.tap {
            let p = self.world.pose();
            tap.offer_pose(p.x_m, p.y_m, p.yaw_rad);
        }
        while r.input.now_ns >= self.next_tick_ns {
            (self.progress)();
            self.next_tick_ns += 1_000_000_000;
        }
        if self.world.metrics().ended.is_some() {
            self.stop.store(true, Ordering::Relaxed);
        }
    }
}

/// What a series of runs is asked to do.
#[derive(Clone, Debug)]
pub struct SeriesSpec {
    pub runs: usize,
    pub seconds: f64,
    /// What is randomised per run (with `[sim] randomize = true`: everything).
    pub randomize: Effects,
    /// Overrides `[sim] actuation_delay_s`, also under [`Effects::MOTORS`].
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

impl SeriesSpec {
    /// The effects randomised: the spec's, or all of them when the config says so.
    pub fn effects(&self, config: &Config) -> Effects {
        if config.sim.randomize {
            Effects::ALL
        } else {
            self.randomize
        }
    }
}

/// The world's parameters for run `run` of a series: the config's robot and camera, randomised
/// (seeded per run) in the effects asked for. Under [`Effects::MOTORS`] the robot as built
/// differs from its calibration: motor constant ±5 %, trim ±0.03, baseline ±3 %, and its motors
/// answer like the gym's: delay 0.10-0.20 s (unless the spec sets it), time constant
/// 0.03-0.15 s.
pub fn sim_params(config: &Config, spec: &SeriesSpec, run: usize) -> SimParams {
    let s = &config.sim;
    let k = &config.kinematics;
    let effects = spec.effects(config);
    let mut rng = SplitMix64::stream(s.seed, run as u64 + 1);
    // The motors the kinematics describe: with Duckietown's u = ω·(gain ± trim)/k a wheel turns
    // k/(gain ± trim) rad/s per unit duty, so a calibrated robot's gain and trim are exact here.
    let (right, left) = (k.k / (k.gain + k.trim), k.k / (k.gain - k.trim));
    let mut physics = PhysicsParams {
        dt_s: s.physics_dt_s,
        actuation_delay_s: spec.delay_s.unwrap_or(s.actuation_delay_s),
        motor_time_constant_s: s.motor_time_constant_s,
        motor_k_radps: (right + left) / 2.0,
        motor_trim: (right - left) / (right + left),
        wheel_radius_m: k.radius_m,
        baseline_m: k.baseline_m,
        encoder_ticks_per_rev: config.hardware.encoder_ticks_per_rev,
    };
    let motors = [
        rng.range(0.95, 1.05),
        rng.range(-0.03, 0.03),
        rng.range(0.97, 1.03),
        rng.range(0.10, 0.20),
        rng.range(0.03, 0.15),
    ];
    if effects.contains(Effects::MOTORS) {
        physics.motor_k_radps *= motors[0];
        physics.motor_trim += motors[1];
        physics.baseline_m *= motors[2];
        physics.actuation_delay_s = spec.delay_s.unwrap_or(motors[3]);
        physics.motor_time_constant_s = motors[4];
    }
    // A calibrated robot's camera is the calibrated one; the lens and mount effects vary the
    // [camera] model (`sim` refuses them with a calibration).
    let model = randomize_camera(&config.camera.model(), &mut rng, effects);
    let camera = match &config.calibrated {
        Some(c) => Projection::calibrated(c.camera.clone(), config.camera.width),
        None => Projection::Model(model),
    };
    let appearance = if effects.is_empty() {
        Appearance::nominal(s.noise_std)
    } else {
        Appearance::randomized(&mut rng, s.noise_std, effects)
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

/// A world for measuring the wheels (`hw trim --simulate`): the config's map and robot, nothing
/// randomised, the right motor `1 + motor_trim` times the nominal rate and the left `1 −
/// motor_trim` times, at the first start pose of a series.
pub fn straight_world(config: &Config, motor_trim: f64) -> Result<SimWorld> {
    let track = Arc::new(Track::new(super::load_map(&config.sim.map)?));
    let spec = SeriesSpec {
        runs: 1,
        seconds: 60.0,
        randomize: Effects::NONE,
        delay_s: None,
        realtime: false,
    };
    let mut params = sim_params(config, &spec, 0);
    params.physics.motor_trim = motor_trim;
    let (start, _) = start_poses(&track, 1, config.sim.seed, false)[0];
    Ok(SimWorld::new(params, track, start))
}

/// What the robot of a run believes about itself: `config`, except that under
/// [`Effects::LENS`] its camera calibration holds the simulated lens's distortion to within
/// ±5 % per coefficient (a lens nobody calibrated is a configuration error, not a test).
pub fn robot_config(config: &Config, spec: &SeriesSpec, params: &SimParams, run: usize) -> Config {
    let mut robot = config.clone();
    let mut rng = SplitMix64::stream(config.sim.seed ^ 0xCA11B, run as u64 + 1);
    let (e1, e2) = (rng.range(0.95, 1.05), rng.range(0.95, 1.05));
    if let (true, Some(lens)) = (
        spec.effects(config).contains(Effects::LENS),
        params.camera.model(),
    ) {
        robot.camera.distortion_k1 = lens.k1 * e1;
        robot.camera.distortion_k2 = lens.k2 * e2;
    }
    robot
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

/// What one episode produced besides its metrics.
pub struct EpisodeOutcome {
    pub metrics: RunMetrics,
    pub report: crate::executor::RunReport,
    /// The recorder, when the run was recorded (finish it to flush the log).
    pub recorder: Option<RecordingObserver>,
}

/// Run one episode: the executor at `[executor] rate_hz` until the robot leaves its lane or
/// `seconds` pass. `progress` is called once per simulated second.
pub fn run_episode(
    world: &SimWorld,
    perception: Perception,
    config: &Config,
    seconds: f64,
    recorder: Option<RecordingObserver>,
    live: crate::view::Live,
    progress: &mut dyn FnMut(),
) -> Result<EpisodeOutcome> {
    let (camera, source) = match perception {
        Perception::Vision => (
            world.camera(),
            PerceptionSource::Vision(FrameShape::of_camera(config)),
        ),
        Perception::Oracle => (
            world.camera_without_rendering(),
            PerceptionSource::Oracle(world),
        ),
        Perception::Blind => (world.camera_without_rendering(), PerceptionSource::Blind),
    };
    let perceive = compose::perception(config, source).context("vision pipeline")?;
    let stop = Arc::new(AtomicBool::new(false));
    let observer = EpisodeObserver {
        world: world.clone(),
        stop: Arc::clone(&stop),
        next_tick_ns: START_NS + 1_000_000_000,
        progress,
        recorder,
        tap: live.tap.clone(),
    };
    // Virtual time: the watchdog (a wall-clock guard for the robot) has nothing to watch.
    let devices = World {
        camera,
        drive: world.drive(),
        clock: world.clock(),
        pace: Pace::External,
        stop: Some(stop),
    };
    let mut ex = compose::assemble(config, devices, perceive, observer, live);
    let end_ns = START_NS + (seconds * 1e9).round() as u64;
    let report = ex.run(RunLimits::until_ns(end_ns));
    if let crate::executor::StopReason::Fault { .. } = report.reason {
        anyhow::bail!("simulated run failed: {}", report.reason);
    }
    world.drive().stop()?;
    let mut metrics = world.metrics();
    if metrics.ended.is_none() {
        // Survived until time ran out (the per-step sum may differ from it by rounding).
        metrics.survival_s = seconds;
    }
    let recorder = ex.into_observer().0.recorder;
    Ok(EpisodeOutcome {
        metrics,
        report,
        recorder,
    })
}

/// The path of run `run`'s log when recording to `path`: `path` itself for a single run, else
/// `STEM.runK.EXT`.
pub fn run_log_path(path: &std::path::Path, run: usize, runs: usize) -> std::path::PathBuf {
    if runs <= 1 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let name = match path.extension() {
        Some(ext) => format!("{stem}.run{run}.{}", ext.to_string_lossy()),
        None => format!("{stem}.run{run}"),
    };
    path.with_file_name(name)
}

/// The paper's protocol: `spec.runs` runs from start tiles about 3 tiles apart. With `record`,
/// each run is recorded to its log ([`run_log_path`]).
pub fn run_series(
    track: &Arc<Track>,
    config: &Config,
    spec: &SeriesSpec,
    perception: Perception,
    record: Option<&std::path::Path>,
    live: &crate::view::Live,
    progress: &mut dyn FnMut(),
) -> Result<Vec<RunResult>> {
    let starts = start_poses(
        track,
        spec.runs,
        config.sim.seed,
        spec.effects(config).contains(Effects::START),
    );
    let mut out = Vec::with_capacity(spec.runs);
    for (run, (pose, start_tile)) in starts.into_iter().enumerate() {
        let params = sim_params(config, spec, run);
        let robot = robot_config(config, spec, &params, run);
        let config = &robot;
        let world = SimWorld::new(params, track.clone(), pose);
        let recorder = match record {
            Some(path) => Some(crate::record::open_recorder(
                &run_log_path(path, run + 1, spec.runs),
                config,
                1,
            )?),
            None => None,
        };
        let outcome = run_episode(
            &world,
            perception,
            config,
            spec.seconds,
            recorder,
            live.clone(),
            progress,
        )?;
        if let Some(rec) = outcome.recorder {
            rec.into_recorder().finish().context("finishing the log")?;
        }
        let c = outcome.report.monitor.counters;
        out.push(RunResult {
            run: run + 1,
            start_tile,
            metrics: outcome.metrics,
            deadline_misses: c.deadline_misses,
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
            randomize: Effects::NONE,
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
        assert_eq!(nominal.camera, Projection::Model(config.camera.model()));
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
            randomize: Effects::ALL,
            ..spec()
        };
        let (a, b) = (sim_params(&config, &r, 0), sim_params(&config, &r, 1));
        assert_ne!(a.physics.motor_k_radps, config.kinematics.k);
        assert!((0.10..=0.20).contains(&a.physics.actuation_delay_s));
        let (am, bm) = (a.camera.model().unwrap(), b.camera.model().unwrap());
        assert_ne!(am.pitch_rad, bm.pitch_rad, "each run its own");
        assert!(am.k1 < 0.0 && am.yaw_rad != 0.0);
        assert_eq!(
            a,
            sim_params(&config, &r, 0),
            "the same seed, the same world"
        );
        let delayed = SeriesSpec {
            delay_s: Some(0.3),
            ..r.clone()
        };
        assert_eq!(
            sim_params(&config, &delayed, 0).physics.actuation_delay_s,
            0.3
        );
        // The robot knows its lens from a calibration, not its mounting error.
        let robot = robot_config(&config, &r, &a, 0).camera;
        assert!((robot.distortion_k1 / am.k1 - 1.0).abs() <= 0.05);
        assert_ne!(robot.distortion_k1, am.k1);
        assert_eq!(robot.pitch_deg, config.camera.pitch_deg);
        // One effect alone leaves the others nominal.
        let lens_only = SeriesSpec {
            randomize: Effects::LENS,
            ..spec()
        };
        let l = sim_params(&config, &lens_only, 0);
        let (lm, nm) = (l.camera.model().unwrap(), nominal.camera.model().unwrap());
        assert_eq!((lm.k1, lm.pitch_rad), (am.k1, nm.pitch_rad));
        assert_eq!(l.physics, nominal.physics);
    }
}
