//! The live view over HTTP, against a simulated run in this process: the token guards every
//! changing request, a bad value is refused with the config's own message, the stop works
//! without a token and with every connection taken, a slow client holds up neither the loop
//! nor other clients, and a recorded tuning session replays bit for bit.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ducklane::compose::{self, FrameShape, Pace, PerceptionSource, World};
use ducklane::config::Config;
use ducklane::executor::RunLimits;
use ducklane::sim::episode::{SeriesSpec, sim_params, start_poses};
use ducklane::sim::load_map;
use ducklane::sim::world::devices::START_NS;
use ducklane::sim::world::{Effects, SimWorld, Track};
use ducklane::tuning::{Overlay, Retune, TuningExchange};
use ducklane::view::{Live, Session, WorldKind};
use serde_json::Value;

fn world(config: &Config, realtime: bool) -> SimWorld {
    let track = Arc::new(Track::new(load_map("loop").unwrap()));
    let spec = SeriesSpec {
        runs: 1,
        seconds: 60.0,
        randomize: Effects::NONE,
        delay_s: None,
        realtime,
    };
    let (start, _) = start_poses(&track, 1, 1, false)[0];
    SimWorld::new(sim_params(config, &spec, 0), track, start)
}

/// A real-time simulated run of `seconds` with a view, on its own thread.
fn start(config: &Config, seconds: f64) -> (Session, JoinHandle<()>) {
    let session = Session::start(config, "127.0.0.1:0", WorldKind::Sim).unwrap();
    let live = session.live();
    let config = config.clone();
    let run = std::thread::spawn(move || {
        let w = world(&config, true);
        let perceive = compose::perception(
            &config,
            PerceptionSource::Vision(FrameShape::of_camera(&config)),
        )
        .unwrap();
        let devices = World {
            camera: w.camera(),
            drive: w.drive(),
            clock: w.clock(),
            pace: Pace::External,
            stop: None,
        };
        let mut ex = compose::assemble(&config, devices, perceive, (), live);
        ex.run(RunLimits::until_ns(START_NS + (seconds * 1e9) as u64));
    });
    (session, run)
}

/// One request on a new connection: (status, body).
fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let token = token.map_or(String::new(), |t| format!("X-Ducklane-Token: {t}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: x\r\n{token}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text[9..12].parse().unwrap();
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}

fn json(body: &str) -> Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"))
}

fn state(addr: SocketAddr) -> Value {
    let (status, body) = request(addr, "GET", "/api/state", None, "");
    assert_eq!(status, 200, "{body}");
    json(&body)
}

/// Poll the state until `ok` holds (at most 30 s: the aarch64 suite runs under emulation). A
/// refusal while connection slots are still being freed is polled again.
fn wait_for(addr: SocketAddr, what: &str, ok: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let (status, body) = request(addr, "GET", "/api/state", None, "");
        if status == 200 {
            let s = json(&body);
            if ok(&s) {
                return s;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{what}: {status} {body}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn setting(key: &str, value: &str) -> String {
    format!("{{\"key\": \"{key}\", \"value\": {value}}}")
}

#[test]
fn every_changing_request_needs_the_token() {
    let (view, run) = start(&Config::default(), 6.0);
    let addr = view.addr();
    wait_for(addr, "a frame", |s| s["shot"].as_u64() > Some(0));
    let change = setting("vision.canny_low", "60");
    for token in [None, Some("0123"), Some(&"f".repeat(32)[..])] {
        assert_eq!(
            request(addr, "POST", "/api/settings", token, &change).0,
            403
        );
        assert_eq!(request(addr, "POST", "/api/start", token, "").0, 403);
    }
    let (status, body) = request(addr, "POST", "/api/settings", Some(view.token()), &change);
    assert_eq!(status, 200, "{body}");
    wait_for(addr, "the change applied", |s| {
        s["changes_applied"].as_u64() == Some(1)
            && s["health"]["counters"]["retunes"].as_u64() == Some(1)
    });
    let (_, settings) = request(addr, "GET", "/api/settings", None, "");
    assert_eq!(json(&settings)["values"]["vision.canny_low"], 60);
    let (status, overlay) = request(addr, "GET", "/api/overlay.toml", None, "");
    assert_eq!(status, 200);
    assert!(overlay.contains("canny_low = 60"), "{overlay}");
    // The saved overlay is an overrides file `config check` accepts.
    let saved = Config::from_str_named(std::path::Path::new("tuned.toml"), &overlay).unwrap();
    assert_eq!(saved.vision.canny_low, 60);
    assert_eq!(
        request(addr, "POST", "/api/start", Some(view.token()), "").0,
        200
    );
    run.join().unwrap();
}

#[test]
fn a_bad_value_is_refused_with_the_configs_message() {
    let (view, run) = start(&Config::default(), 4.0);
    let addr = view.addr();
    wait_for(addr, "the loop", |s| s["can_tune"] == true);
    let t = Some(view.token());
    let (status, body) = request(
        addr,
        "POST",
        "/api/settings",
        t,
        &setting("vision.canny_low", "-5"),
    );
    assert_eq!(status, 400);
    let expected =
        Config::from_str_named(std::path::Path::new("f.toml"), "[vision]\ncanny_low = -5\n")
            .unwrap_err();
    let message = json(&body)["error"].as_str().unwrap().to_string();
    assert!(message.contains("vision.canny_low"), "{message}");
    assert!(
        message.contains(&expected.problems[0].message),
        "{message} vs {expected}"
    );

    let (status, body) = request(
        addr,
        "POST",
        "/api/settings",
        t,
        &setting("vision.decimation", "1"),
    );
    assert_eq!(status, 400);
    assert!(
        body.contains("vision.decimation: not a setting that can change"),
        "{body}"
    );
    let (status, body) = request(
        addr,
        "POST",
        "/api/settings",
        t,
        &setting("control.base_speed_mps", "[1, 2]"),
    );
    assert_eq!(status, 400, "{body}");
    assert_eq!(
        request(addr, "POST", "/api/settings", t, "{not json").0,
        400
    );
    // Nothing was applied.
    assert_eq!(state(addr)["health"]["counters"]["retunes"], 0);
    run.join().unwrap();
}

#[test]
fn the_stop_works_without_a_token_and_with_every_connection_taken() {
    let mut config = Config::default();
    config.view.max_clients = 2;
    let (view, run) = start(&config, 8.0);
    let addr = view.addr();
    wait_for(addr, "driving", |s| s["duty"]["left"].as_f64() > Some(0.05));
    // Two idle connections take both slots: a third request is refused…
    let idle: Vec<_> = (0..2).map(|_| TcpStream::connect(addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(request(addr, "GET", "/api/state", None, "").0, 503);
    // …but not the stop.
    let (status, body) = request(addr, "POST", "/api/stop", None, "");
    assert_eq!(status, 200, "{body}");
    drop(idle);
    let s = wait_for(addr, "the wheels held stopped", |s| {
        s["held"] == true && s["duty"]["left"] == 0.0 && s["duty"]["right"] == 0.0
    });
    assert_eq!(s["world"], "sim");
    // Released with the token, it drives again.
    assert_eq!(
        request(addr, "POST", "/api/start", Some(view.token()), "").0,
        200
    );
    wait_for(addr, "driving again", |s| {
        s["held"] == false && s["duty"]["left"].as_f64() > Some(0.05)
    });
    run.join().unwrap();
}

#[test]
fn a_slow_client_holds_up_neither_the_loop_nor_other_clients() {
    let (view, run) = start(&Config::default(), 12.0);
    let addr = view.addr();
    wait_for(addr, "a frame", |s| s["shot"].as_u64() > Some(0));
    // Forty frames asked for at once, read one byte a second: the server's thread for this
    // connection blocks in its writes (megabytes against the socket's buffers).
    let mut slow = TcpStream::connect(addr).unwrap();
    for _ in 0..40 {
        write!(slow, "GET /api/frame.png HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    }
    let before = state(addr);
    let mut byte = [0u8; 1];
    for _ in 0..3 {
        slow.read_exact(&mut byte).unwrap();
        std::thread::sleep(Duration::from_secs(1));
    }
    let after = state(addr);
    let cycles = |s: &Value| s["cycle"].as_u64().unwrap();
    let shots = |s: &Value| s["shot"].as_u64().unwrap();
    assert!(cycles(&after) >= cycles(&before) + 5, "{before}\n{after}");
    assert!(
        shots(&after) > shots(&before),
        "frames still reach the view"
    );
    drop(slow);
    run.join().unwrap();
}

/// A virtual-time run of 300 cycles, recorded to `log`, with `changes` (cycle, key, TOML
/// value) offered to the loop just before those cycles, and the wheels held stopped over
/// `held` (the stop and start buttons); the commands it sent.
fn tuned_run(
    log: &std::path::Path,
    changes: &[(u64, &str, toml::Value)],
    held: std::ops::Range<u64>,
) -> Vec<[f32; 2]> {
    let mut config = Config::default();
    // YUYV at a quarter of the pixels: every frame is logged for the replay, and two logs of
    // 300 full 640x480 frames would take 370 MB of the test machine's disk.
    config.camera.pixel_format = ducklane::hal::PixelFormat::Yuyv;
    (config.camera.width, config.camera.height) = (320, 240);
    let w = world(&config, false);
    let exchange = Arc::new(TuningExchange::default());
    let perceive = compose::perception(
        &config,
        PerceptionSource::Vision(FrameShape::of_camera(&config)),
    )
    .unwrap();
    let roi_width = perceive.pipeline().unwrap().roi().width as usize;
    let recorder = ducklane::record::open_recorder(log, &config, 1).unwrap();
    let devices = World {
        camera: w.camera(),
        drive: w.drive(),
        clock: w.clock(),
        pace: Pace::External,
        stop: None,
    };
    let hold = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let live = Live {
        tuning: Some(Arc::clone(&exchange)),
        hold: Some(Arc::clone(&hold)),
        ..Live::default()
    };
    let mut ex = compose::assemble(&config, devices, perceive, recorder, live);
    let mut overlay = Overlay::default();
    for cycle in 0..300u64 {
        for (_, key, value) in changes.iter().filter(|c| c.0 == cycle) {
            overlay.set(key, value.clone()).unwrap();
            exchange.offer(Box::new(
                Retune::prepare(&config, &overlay, roi_width).unwrap(),
            ));
        }
        hold.store(held.contains(&cycle), std::sync::atomic::Ordering::Relaxed);
        ex.step().unwrap();
    }
    // Changes offered before the same cycle arrive as one (the overlay holds them all).
    let mut cycles: Vec<u64> = changes.iter().map(|c| c.0).collect();
    cycles.dedup();
    assert_eq!(ex.monitor().counters.retunes, cycles.len() as u64);
    let (recorder, _) = ex.into_observer();
    recorder.into_recorder().finish().unwrap();
    let mut reader = ducklane::record::LogReader::open(log).unwrap();
    let mut commands = Vec::new();
    while let Some(c) = reader.next_cycle().unwrap() {
        commands.push([c.command.left, c.command.right]);
    }
    commands
}

#[test]
fn a_recorded_tuning_session_replays_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (tuned, plain, report) = (
        dir.join("tuned.dlog"),
        dir.join("plain.dlog"),
        dir.join("r.json"),
    );
    let changes = [
        (40, "vision.canny_low", toml::Value::Integer(40)),
        (40, "control.kp", toml::Value::Float(2.5)),
        (150, "control.base_speed_mps", toml::Value::Float(0.2)),
    ];
    let with = tuned_run(&tuned, &changes, 200..230);
    let without = tuned_run(&plain, &[], 0..0);
    assert_eq!(with.len(), 300);
    assert_eq!(
        with[..40],
        without[..40],
        "the same run until the first change"
    );
    assert_ne!(with[40..], without[40..], "the changes change the commands");
    assert!(
        with[200..230].iter().all(|c| *c == [0.0, 0.0]),
        "held stopped"
    );
    assert!(
        with[235][0] > 0.05,
        "driving again after the hold: {:?}",
        with[235]
    );

    let code = ducklane::lockstep::replay::run(
        &tuned,
        None,
        Some(&report),
        &ducklane::view::ViewArgs::default(),
    )
    .unwrap_or_else(|f| panic!("{}", f.message()));
    assert_eq!(code, 0);
    let r = json(&std::fs::read_to_string(&report).unwrap());
    // Both changes, and the hold with its release (the controller restarts there), replayed.
    assert_eq!(r["settings_applied"], 2, "{r}");
    assert_eq!(r["comparison"]["cycles"], 300, "{r}");
    assert_eq!(r["comparison"]["differing"], 0, "{r}");
}
