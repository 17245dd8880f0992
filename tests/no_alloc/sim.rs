//! The simulated world and the controller allocate nothing per cycle once started: a counting
//! global allocator watches 300 cycles of physics, capture, rendering + encoding (Bayer RG10,
//! with randomised appearance: blur, noise, lighting), control and actuation.

use ducklane::config::Config;
use ducklane::control::Controller;
use ducklane::sim::episode::{SeriesSpec, sim_params, start_poses};
use ducklane::sim::load_map;
use ducklane::sim::oracle::OraclePerception;
use ducklane::sim::world::devices::START_NS;
use ducklane::sim::world::{Capture, SimWorld, Track};
use ducklane_hal::{Camera, Clock, Drive, Encoders, PixelFormat};

use crate::common::counting_alloc::count_everywhere;

#[test]
fn a_cycle_allocates_nothing_after_start() {
    let _one_at_a_time = crate::one_at_a_time();
    let mut config = Config::default();
    config.camera.pixel_format = PixelFormat::BayerRggb10;
    let track = std::sync::Arc::new(Track::new(load_map("zigzag").unwrap()));
    let spec = SeriesSpec {
        runs: 1,
        seconds: 20.0,
        randomize: ducklane::sim::world::Effects::ALL,
        delay_s: None,
        realtime: false,
    };
    let (start, _) = start_poses(&track, 1, 1, true)[0];
    let mut params = sim_params(&config, &spec, 0);
    params.appearance.blur = true;
    let world = SimWorld::new(params, track.clone(), start);
    let mut camera = world.camera();
    let mut drive = world.drive();
    let clock = world.clock();
    let encoders = world.encoders();
    let mut controller = Controller::new(&config);
    let oracle = OraclePerception { lookahead_m: 0.25 };
    let period = 33_333_333u64;
    let mut frames = 0u64;
    let mut cycle = |k: u64| {
        clock.sleep_until_ns(START_NS + k * period);
        let now = clock.now_ns();
        if let Some(frame) = camera.latest().unwrap() {
            std::hint::black_box(frame.data()[0]);
            frames += 1;
        }
        let capture = Capture {
            sequence: k,
            timestamp_ns: now,
            pose: world.pose(),
            lane: world.lane_pose(),
        };
        let estimate = oracle.estimate(&track, &capture, now);
        drive.set(controller.update(Some(&estimate), now)).unwrap();
        encoders.ticks()
    };
    for k in 1..=30 {
        cycle(k);
    }
    let ((), counts) = count_everywhere(|| {
        for k in 31..=330 {
            cycle(k);
        }
    });
    assert_eq!(counts.allocs, 0, "allocations in 300 cycles");
    assert!(frames > 250, "frames were rendered: {frames}");
    assert_eq!(world.metrics().ended, None);
}
