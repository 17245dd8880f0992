//! The live view costs the loop no allocation: the whole assembled loop (simulated world,
//! vision pipeline, controller) with a view's tap, its tuning exchange and its hold, with a
//! browser-like client pulling state, overlays and frames from the server on another thread,
//! and two live-tuning changes (colour bands, thresholds, gains) applied and handed back inside
//! the counted cycles, allocates nothing on the loop's thread.

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use ducklane::compose::{self, FrameShape, Pace, PerceptionSource, World};
use ducklane::config::Config;
use ducklane::sim::episode::{SeriesSpec, sim_params, start_poses};
use ducklane::sim::load_map;
use ducklane::sim::world::{Effects, SimWorld, Track};
use ducklane::tuning::{Overlay, Retune};
use ducklane::view::{Session, WorldKind};

use crate::common::counting_alloc::count_here;

/// Pull what the page pulls until `done`; returns the responses read.
fn client(addr: std::net::SocketAddr, done: Arc<AtomicBool>) -> u64 {
    let mut n = 0;
    while !done.load(Ordering::Relaxed) {
        for path in [
            "/api/state",
            "/api/shot",
            "/api/frame.png",
            "/api/mask/white.png",
        ] {
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            s.write_all(format!("GET {path} HTTP/1.1\r\nConnection: close\r\n\r\n").as_bytes())
                .unwrap();
            let mut out = Vec::new();
            s.read_to_end(&mut out).unwrap();
            n += u64::from(out.starts_with(b"HTTP/1.1 200"));
        }
    }
    n
}

#[test]
fn a_viewed_and_tuned_loop_allocates_nothing_on_its_thread() {
    let _one_at_a_time = crate::one_at_a_time();
    let config = Config::default();
    let track = Arc::new(Track::new(load_map("loop").unwrap()));
    let spec = SeriesSpec {
        runs: 1,
        seconds: 20.0,
        randomize: Effects::NONE,
        delay_s: None,
        realtime: false,
    };
    let (start, _) = start_poses(&track, 1, 1, false)[0];
    let world = SimWorld::new(sim_params(&config, &spec, 0), track, start);
    let view = Session::start(&config, "127.0.0.1:0", WorldKind::Sim).unwrap();
    let live = view.live();
    let exchange = Arc::clone(live.tuning.as_ref().unwrap());
    let perceive = compose::perception(
        &config,
        PerceptionSource::Vision(FrameShape::of_camera(&config)),
    )
    .unwrap();
    let roi_width = perceive.pipeline().unwrap().roi().width as usize;
    let devices = World {
        camera: world.camera(),
        drive: world.drive(),
        clock: world.clock(),
        pace: Pace::External,
        stop: None,
    };
    let mut ex = compose::assemble(&config, devices, perceive, (), live);
    let done = Arc::new(AtomicBool::new(false));
    let puller = {
        let (addr, done) = (view.addr(), Arc::clone(&done));
        std::thread::spawn(move || client(addr, done))
    };
    for _ in 0..60 {
        ex.step().unwrap();
    }
    let mut overlay = Overlay::default();
    let mut change = |key: &str, value: toml::Value| {
        overlay.set(key, value).unwrap();
        Box::new(Retune::prepare(&config, &overlay, roi_width).unwrap())
    };
    let first = change(
        "vision.yellow_hsv_low",
        toml::Value::Array([20, 90, 90].map(toml::Value::Integer).to_vec()),
    );
    let second = change("control.kp", toml::Value::Float(3.0));
    // The view's side offers (and frees what the loop handed back) on its own thread, between
    // two barriers, before cycles 0 and 150.
    let barrier = Arc::new(std::sync::Barrier::new(2));
    let offering = {
        let (barrier, exchange) = (Arc::clone(&barrier), Arc::clone(&exchange));
        std::thread::spawn(move || {
            for change in [first, second] {
                barrier.wait();
                exchange.offer(change);
                barrier.wait();
            }
        })
    };
    let ((), counts) = count_here(|| {
        for k in 0..300 {
            if k == 0 || k == 150 {
                barrier.wait();
                barrier.wait();
            }
            ex.step().unwrap();
        }
    });
    done.store(true, Ordering::Relaxed);
    let responses = puller.join().unwrap();
    offering.join().unwrap();
    assert_eq!(
        exchange.collect(),
        2,
        "both changes applied and handed back"
    );
    assert_eq!(
        (counts.allocs, counts.frees),
        (0, 0),
        "heap operations on the loop's thread in 300 viewed cycles"
    );
    assert_eq!(ex.monitor().counters.retunes, 2);
    assert!(
        responses > 4,
        "the client was served meanwhile: {responses}"
    );
}
