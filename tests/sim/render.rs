//! The simulated camera on the shipped maps: from every start pose the robot sees the dashed
//! yellow centre line on its left and the white edge on its right, in the bottom half of the
//! frame that perception works on.

use std::sync::Arc;

use ducklane::config::Config;
use ducklane::sim::episode::{SeriesSpec, sim_params, start_poses};
use ducklane::sim::world::devices::START_NS;
use ducklane::sim::world::scene::{DEFAULT_PALETTE, Paint};
use ducklane::sim::world::{SimWorld, Track};
use ducklane::sim::{BUILTIN_MAPS, load_map};
use ducklane_hal::{Camera, Clock, PixelFormat};

#[test]
fn yellow_left_white_right_from_every_start_pose_on_every_map() {
    let mut config = Config::default();
    config.camera.pixel_format = PixelFormat::Rgb24;
    config.sim.noise_std = 0.0;
    let spec = SeriesSpec {
        runs: 5,
        seconds: 1.0,
        randomize: ducklane::sim::world::Effects::NONE,
        delay_s: None,
        realtime: false,
    };
    for (name, _) in BUILTIN_MAPS {
        let track = Arc::new(Track::new(load_map(name).unwrap()));
        for (run, (pose, tile)) in start_poses(&track, 5, 1, false).into_iter().enumerate() {
            let world = SimWorld::new(sim_params(&config, &spec, run), track.clone(), pose);
            let mut cam = world.camera();
            world.clock().sleep_until_ns(START_NS + 40_000_000);
            let frame = cam.latest().unwrap().expect("a frame after 40 ms");
            let (w, h) = (frame.width() as usize, frame.height() as usize);
            let count = |paint: Paint, left: bool| {
                (h / 2..h)
                    .flat_map(|y| {
                        let xs = if left { 0..w / 2 } else { w / 2..w };
                        xs.map(move |x| (y, x))
                    })
                    .filter(|&(y, x)| {
                        frame.row(y as u32)[x * 3..x * 3 + 3] == DEFAULT_PALETTE[paint as usize]
                    })
                    .count()
            };
            let at = format!("{name}, start tile {tile:?}");
            assert!(count(Paint::Yellow, true) > 500, "yellow on the left: {at}");
            assert_eq!(
                count(Paint::Yellow, false),
                0,
                "no yellow on the right: {at}"
            );
            assert!(
                count(Paint::White, false) > 2000,
                "white on the right: {at}"
            );
        }
    }
}
