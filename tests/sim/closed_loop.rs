//! Closed-loop tests of the simulator: the controller drives the simulated DB21M on every shipped
//! map, in virtual time, and must stay in its lane.
//!
//! Most tests here use `OraclePerception` (ground truth; tests and tuning only), which validates
//! control, physics, map geometry and metrics on their own and runs far faster than rendering.
//! `real_vision_*` drive with the vision pipeline on rendered frames, as `ducklane sim` does.

use std::sync::Arc;

use ducklane::config::{Config, ControlMode};
use ducklane::sim::world::{Effects, Track};
use ducklane::sim::{BUILTIN_MAPS, Perception, SeriesSpec, load_map, run_series};

/// The randomisation of the first milestone: colours, camera mounting, motors and start poses,
/// without the harder world's textures, uneven light, bright floors and lens.
const FIRST_RANDOMISATION: Effects = Effects::COLOUR
    .union(Effects::MOUNT)
    .union(Effects::MOTORS)
    .union(Effects::START);

fn series(map: &str, config: &Config, spec: &SeriesSpec) -> Vec<ducklane::sim::RunResult> {
    series_with(map, config, spec, Perception::Oracle)
}

fn series_with(
    map: &str,
    config: &Config,
    spec: &SeriesSpec,
    perception: Perception,
) -> Vec<ducklane::sim::RunResult> {
    let track = Arc::new(Track::new(load_map(map).unwrap()));
    run_series(
        &track,
        config,
        spec,
        perception,
        None,
        &Default::default(),
        &mut || {},
    )
    .unwrap()
}

fn spec(runs: usize, seconds: f64) -> SeriesSpec {
    SeriesSpec {
        runs,
        seconds,
        randomize: Effects::NONE,
        delay_s: None,
        realtime: false,
    }
}

fn assert_stays_in_lane(map: &str, results: &[ducklane::sim::RunResult], seconds: f64) {
    for r in results {
        let m = &r.metrics;
        assert_eq!(m.ended, None, "{map} run {}: ended early: {m:?}", r.run);
        assert!(
            (m.survival_s - seconds).abs() < 1e-6,
            "{map} run {}: {m:?}",
            r.run
        );
        assert_eq!(m.out_of_lane_s, 0.0, "{map} run {}: {m:?}", r.run);
        assert!(m.mean_abs_offset_m < 0.04, "{map} run {}: {m:?}", r.run);
        // At ~0.29 m/s a tile takes ~2 s.
        assert!(
            m.tiles as f64 >= seconds / 2.6,
            "{map} run {}: {m:?}",
            r.run
        );
    }
}

#[test]
fn fused_stays_in_its_lane_on_every_shipped_map() {
    let config = Config::default();
    assert_eq!(config.control.mode, ControlMode::Fused);
    for (map, _) in BUILTIN_MAPS {
        let results = series(map, &config, &spec(3, 25.0));
        assert_stays_in_lane(map, &results, 25.0);
    }
}

#[test]
fn real_vision_stays_in_its_lane_on_every_shipped_map() {
    let config = Config::default();
    for (map, _) in BUILTIN_MAPS {
        let results = series_with(map, &config, &spec(1, 15.0), Perception::Vision);
        assert_stays_in_lane(map, &results, 15.0);
    }
}

#[test]
fn real_vision_stays_in_lane_with_randomisation_and_the_gyms_delay() {
    let config = Config::default();
    let s = SeriesSpec {
        randomize: FIRST_RANDOMISATION,
        delay_s: Some(0.15),
        ..spec(2, 12.0)
    };
    let results = series_with("zigzag", &config, &s, Perception::Vision);
    assert_stays_in_lane("zigzag", &results, 12.0);
}

#[test]
fn real_vision_in_the_harder_world_holds_its_measured_baseline() {
    // Every effect on (textures, uneven light and glare, bright floors, a calibrated lens,
    // mounting errors, gym-like motors). Measured with seed 1, 5 x 60 s on each built-in map:
    // every run holds its lane for 60 s on every map but `crossings`, where run 2 leaves it at
    // 14 s in the 4-way junction. The baseline asserted here: all five runs hold 20 s on `town`
    // (junctions and stop lines too), run 4 among them (a dark, green-painted road under white
    // light, which balancing to the road's median turned magenta).
    let config = Config::default();
    let s = SeriesSpec {
        randomize: Effects::ALL,
        ..spec(5, 20.0)
    };
    let results = series_with("town", &config, &s, Perception::Vision);
    assert_stays_in_lane("town", &results, 20.0);
}

#[test]
fn fused_stays_in_lane_with_randomisation_and_the_gyms_delay() {
    let config = Config::default();
    for (map, _) in BUILTIN_MAPS {
        let s = SeriesSpec {
            randomize: FIRST_RANDOMISATION,
            delay_s: Some(0.15),
            ..spec(2, 20.0)
        };
        let results = series(map, &config, &s);
        assert_stays_in_lane(map, &results, 20.0);
    }
}

#[test]
fn without_latency_compensation_a_long_delay_hurts_more() {
    // The fused mode's prediction is what makes a long delay tolerable: the same controller
    // assuming no delay tracks visibly worse on the zigzag.
    let s = SeriesSpec {
        delay_s: Some(0.5),
        ..spec(1, 30.0)
    };
    let mut compensated = Config::default();
    compensated.kinematics.actuation_delay_s = 0.5;
    let mut naive = Config::default();
    naive.kinematics.actuation_delay_s = 0.0;
    naive.kinematics.motor_time_constant_s = 0.0;
    let a = series("zigzag", &compensated, &s)[0].metrics;
    let b = series("zigzag", &naive, &s)[0].metrics;
    let score = |m: &ducklane::sim::world::RunMetrics| m.mean_abs_offset_m + m.out_of_lane_s;
    assert!(score(&a) < score(&b), "compensated {a:?} vs naive {b:?}");
}

#[test]
fn a_heavy_motor_lag_is_tracked_better_when_the_kinematics_describe_it() {
    // A robot whose wheels follow a command with a 0.5 s time constant, after 0.15 s of delay.
    // The controller told of that lag predicts what the commands in flight still do and keeps
    // its offset; the one assuming the DB21M's lighter motors (0.05 s) overshoots and weaves.
    let mut heavy = Config::default();
    heavy.sim.motor_time_constant_s = 0.5;
    let s = SeriesSpec {
        delay_s: Some(0.15),
        ..spec(1, 30.0)
    };
    let mut told = heavy.clone();
    told.kinematics.actuation_delay_s = 0.15;
    told.kinematics.motor_time_constant_s = 0.5;
    let a = series("zigzag", &told, &s)[0].metrics;
    let b = series("zigzag", &heavy, &s)[0].metrics;
    assert!(
        a.out_of_lane_s == 0.0 && a.mean_abs_offset_m < 0.5 * b.mean_abs_offset_m,
        "told {a:?} vs untold {b:?}"
    );
}

#[test]
fn the_same_seed_gives_the_same_trajectory() {
    let config = Config::default();
    let s = SeriesSpec {
        randomize: FIRST_RANDOMISATION,
        ..spec(2, 10.0)
    };
    let a = series("zigzag", &config, &s);
    let b = series("zigzag", &config, &s);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.trajectory, y.trajectory);
        assert_eq!(x.metrics, y.metrics);
    }
    let mut other = config.clone();
    other.sim.seed = 2;
    let c = series("zigzag", &other, &s);
    assert_ne!(
        a[0].trajectory, c[0].trajectory,
        "another seed, another run"
    );
}

#[test]
fn paper_mode_scores_what_it_was_measured_to_score() {
    // The paper's whole algorithm (greyscale mask, its controller) on the default `loop`, 5 runs
    // of 60 s from the protocol's start tiles, vision on rendered frames: measured 13.8 s and
    // 5 tiles in all (2.0-3.2 s per run, each leaving the lane within its first tile: the
    // centre-line angle alone reacts too late to the first curve). The margins allow a change
    // of about a third either way before this fails and the README's figure must be re-measured.
    let mut config = Config::default();
    config.use_paper_mode();
    let results = series_with("loop", &config, &spec(5, 60.0), Perception::Vision);
    let survived: f64 = results.iter().map(|r| r.metrics.survival_s).sum();
    let tiles: u64 = results.iter().map(|r| r.metrics.tiles as u64).sum();
    assert!((9.0..=19.0).contains(&survived), "{survived} s");
    assert!((3..=8).contains(&tiles), "{tiles} tiles");
    for r in &results {
        assert!(r.metrics.ended.is_some(), "{:?}", r.metrics);
    }
}

#[test]
fn a_ring_through_three_way_tiles_goes_straight_on_and_stays_in_lane() {
    // Eight ring tiles, four of them 3-way junctions towards a central 4-way crossing.
    let tmp = tempfile::tempdir().unwrap();
    let map = tmp.path().join("crossing.yaml");
    std::fs::write(
        &map,
        "tiles:\n- [curve_left/W, 3way_left/W, curve_left/N]\n- [3way_left/S, 4way, 3way_left/N]\n- [curve_left/S, 3way_left/E, curve_left/E]\n",
    )
    .unwrap();
    let results = series(map.to_str().unwrap(), &Config::default(), &spec(2, 20.0));
    assert_stays_in_lane("crossing", &results, 20.0);
}

#[test]
fn real_vision_learns_how_far_the_camera_is_pitched_off_its_configuration() {
    // The simulated camera looks 6.5° further down than the robot's configuration says (a
    // bumped mount, as far off as gym-duckietown's steepest and narrowest cameras are); the lane
    // fit's pitch correction should find that from the straight lanes' markings, and the run's
    // report should say so. A small error upwards as well.
    use ducklane::sim::episode::{sim_params, start_poses};
    use ducklane::sim::world::SimWorld;
    let world_config = Config::default();
    let track = Arc::new(Track::new(load_map("loop").unwrap()));
    let (start, _) = start_poses(&track, 1, world_config.sim.seed, false)[0];
    for error_deg in [6.5, -2.0] {
        let world = SimWorld::new(
            sim_params(&world_config, &spec(1, 20.0), 0),
            Arc::clone(&track),
            start,
        );
        let mut robot = world_config.clone();
        robot.camera.pitch_deg -= error_deg;
        let outcome = ducklane::sim::run_episode(
            &world,
            Perception::Vision,
            &robot,
            20.0,
            None,
            Default::default(),
            &mut || {},
        )
        .unwrap();
        let m = &outcome.metrics;
        assert_eq!(
            (m.ended, m.out_of_lane_s),
            (None, 0.0),
            "{error_deg}°: {m:?}"
        );
        let a = outcome.report.adaptation.expect("the pipeline learns");
        assert!(a.pitch_frames >= 100, "{error_deg}°: {a:?}");
        let learned = a.pitch_correction_rad.expect("a camera model").to_degrees();
        assert!((learned - error_deg).abs() < 0.4, "{error_deg}°: {a:?}");
        assert!(
            outcome
                .report
                .to_text()
                .contains("learned from the lane: camera pitch"),
            "{}",
            outcome.report.to_text()
        );
    }
}
