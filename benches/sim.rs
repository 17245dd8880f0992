//! Simulator throughput (run with `cargo bench --bench sim`): how much faster than real time a
//! run is with oracle perception, and what one rendered camera frame costs per pixel format and
//! appearance (the budget the real-vision simulation spends per frame before perception).
//! Times are this thread's CPU time, so other processes on a shared machine do not inflate them.

use std::sync::Arc;

/// CPU time of this thread \[s\].
fn cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid, writable timespec; the thread CPU clock exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

use ducklane::config::Config;
use ducklane::sim::episode::{SeriesSpec, sim_params, start_poses};
use ducklane::sim::world::devices::START_NS;
use ducklane::sim::world::{Effects, SimWorld, Track};
use ducklane::sim::{Perception, load_map, run_series};
use ducklane_hal::{Camera, Clock, PixelFormat};

fn main() {
    let config = Config::default();
    let track = Arc::new(Track::new(load_map("town").unwrap()));
    let spec = SeriesSpec {
        runs: 5,
        seconds: 60.0,
        randomize: Effects::NONE,
        delay_s: None,
        realtime: false,
    };
    let t = cpu_s();
    let runs = run_series(
        &track,
        &config,
        &spec,
        Perception::Oracle,
        None,
        &Default::default(),
        &mut || {},
    )
    .unwrap();
    let wall = cpu_s() - t;
    let simulated: f64 = runs.iter().map(|r| r.metrics.survival_s).sum();
    println!(
        "oracle series, town, 5 x 60 s: {wall:.3} s CPU, {:.0}x real time",
        simulated / wall
    );

    let (start, _) = start_poses(&track, 1, 1, false)[0];
    for randomize in [Effects::NONE, Effects::ALL] {
        for format in PixelFormat::ALL {
            let mut c = config.clone();
            c.camera.pixel_format = format;
            let s = SeriesSpec {
                randomize,
                ..spec.clone()
            };
            let mut params = sim_params(&c, &s, 0);
            if randomize == Effects::ALL {
                params.appearance.blur = true;
            }
            let world = SimWorld::new(params, track.clone(), start);
            let mut cam = world.camera();
            let clock = world.clock();
            let n = 200u64;
            let mut total = 0.0;
            for k in 1..=n {
                clock.sleep_until_ns(START_NS + k * 40_000_000);
                let t = cpu_s();
                let f = cam.latest().unwrap().expect("a frame per period");
                std::hint::black_box(f.data()[0]);
                total += cpu_s() - t;
            }
            println!(
                "render+encode 640x480 {:<6} {}: {:.2} ms/frame",
                format.config_name(),
                if randomize == Effects::ALL {
                    "randomized (all)+blur"
                } else {
                    "nominal"
                },
                total / n as f64 * 1e3
            );
        }
    }
}
