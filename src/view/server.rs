//! The view's HTTP server: the accept thread, one thread per connection, and the routes.
//!
//! | route | token | what |
//! |---|---|---|
//! | `GET /` | | the page |
//! | `GET /api/state?since=N` | | estimate, command, health, the plot's samples after N |
//! | `GET /api/shot` | | the overlays of the latest frame (JSON) |
//! | `GET /api/frame.png`, `/api/mask/yellow.png`, `/api/mask/white.png` | | its images |
//! | `GET /api/settings` | | the tunable settings in effect, and the changes so far |
//! | `POST /api/settings` `{"key": K, "value": V}` | yes | change one setting |
//! | `GET /api/overlay.toml` | | the changes as a config overrides file |
//! | `POST /api/stop` | no | hold the wheels stopped (replay: end it) |
//! | `POST /api/start` | yes | release the hold |
//! | `GET /api/map` | | the simulator's map |

use std::io::{BufReader, BufWriter};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde_json::{Value, json};

use super::Shared;
use super::encode::{self, Encoded};
use super::http::{HttpError, Request, Response, read_request};
use crate::tuning::{Retune, TUNABLE_KEYS};

/// The server's threads' nice value: below the loop's weight when both run under the normal
/// scheduler (`executor_realtime` measures the difference).
const NICE: i32 = 10;

/// A connection idle this long between requests, or this slow inside one, is closed.
const READ_TIMEOUT: Duration = Duration::from_secs(10);
/// A client that takes longer than this to take a response is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the accept thread waits for the request of a connection over the limit (it
/// answers a stop, refuses the rest).
const OVERFLOW_READ_TIMEOUT: Duration = Duration::from_millis(500);

const PAGE: &str = include_str!("page.html");

pub(super) fn spawn(listener: TcpListener, shared: Arc<Shared>) -> std::io::Result<()> {
    std::thread::Builder::new()
        .name("ducklane-view".into())
        .spawn(move || {
            start_thread("view");
            for stream in listener.incoming() {
                let Ok(stream) = stream else { continue };
                accept(stream, &shared);
            }
        })?;
    Ok(())
}

/// Leave the loop's scheduling, and its core when it is pinned, and take the view's lower
/// weight.
fn start_thread(name: &str) {
    use crate::hal::sched;
    sched::start_helper(name);
    if let Err(e) = sched::set_nice(NICE).and_then(|()| sched::leave_loop_cpu()) {
        tracing::debug!("{name} thread: scheduling not lowered ({e})");
    }
}

fn accept(stream: TcpStream, shared: &Arc<Shared>) {
    let _ = stream.set_nodelay(true);
    if shared.clients.fetch_add(1, Ordering::AcqRel) >= shared.max_clients {
        shared.clients.fetch_sub(1, Ordering::AcqRel);
        overflow(stream, shared);
        return;
    }
    let shared = Arc::clone(shared);
    let spawned = std::thread::Builder::new()
        .name("ducklane-view-conn".into())
        .stack_size(256 * 1024)
        .spawn(move || {
            start_thread("view connection");
            connection(&stream, &shared);
            // The slot is free before the socket closes: a client that has read its whole
            // response (to the close) and connects again finds it free.
            shared.clients.fetch_sub(1, Ordering::AcqRel);
            drop(stream);
        });
    if spawned.is_err() {
        tracing::warn!("view: could not start a connection thread");
    }
}

/// Every slot is taken: answer a stop anyway (the stop always works), refuse anything else.
fn overflow(stream: TcpStream, shared: &Shared) {
    let _ = stream.set_read_timeout(Some(OVERFLOW_READ_TIMEOUT));
    let _ = stream.set_write_timeout(Some(OVERFLOW_READ_TIMEOUT));
    let mut reader = BufReader::new(&stream);
    let response = match read_request(&mut reader) {
        Ok(Some(r)) if r.method == "POST" && r.path == "/api/stop" => stop(shared),
        _ => Response::error(503, "too many view connections; close a tab"),
    };
    let _ = response.write_to(&mut BufWriter::new(&stream), false);
}

fn connection(stream: &TcpStream, shared: &Shared) {
    let _ = stream.set_read_timeout(Some(READ_TIMEOUT));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let mut reader = BufReader::new(stream);
    let mut writer = BufWriter::with_capacity(64 * 1024, stream);
    loop {
        let request = match read_request(&mut reader) {
            Ok(Some(r)) => r,
            Ok(None) => return,
            Err(HttpError::Bad(what)) => {
                let _ = Response::error(400, what).write_to(&mut writer, false);
                return;
            }
            Err(HttpError::Io(_)) => return,
        };
        let response = route(&request, shared);
        let keep_alive = !request.wants_close();
        shared.requests.fetch_add(1, Ordering::Relaxed);
        shared
            .bytes_sent
            .fetch_add(response.body.len() as u64, Ordering::Relaxed);
        if response.write_to(&mut writer, keep_alive).is_err() || !keep_alive {
            return;
        }
    }
}

fn route(r: &Request, shared: &Shared) -> Response {
    let authorised = r
        .header("x-ducklane-token")
        .is_some_and(|t| constant_time_eq(t.as_bytes(), shared.token.as_bytes()));
    let needs_token = || Response::error(403, "this request needs the token printed at start-up");
    match (r.method.as_str(), r.path.as_str()) {
        ("GET", "/") => Response::new(200, "text/html; charset=utf-8", PAGE),
        ("GET", "/api/state") => state(r, shared),
        ("GET", "/api/shot") => match latest(shared) {
            Some(e) => Response::json(200, &e.overlay),
            None => Response::error(404, "no frame yet"),
        },
        ("GET", "/api/frame.png" | "/api/mask/yellow.png" | "/api/mask/white.png") => {
            let Some(e) = latest(shared) else {
                return Response::error(404, "no frame yet");
            };
            let png = match r.path.as_str() {
                "/api/frame.png" => &e.frame_png,
                "/api/mask/yellow.png" => &e.mask_png[0],
                _ => &e.mask_png[1],
            };
            if png.is_empty() {
                return Response::error(404, "no mask: this perception has none");
            }
            Response::new(200, "image/png", png.clone())
        }
        ("GET", "/api/settings") => settings(shared),
        ("POST", "/api/settings") if !authorised => needs_token(),
        ("POST", "/api/settings") => change(r, shared),
        ("GET", "/api/overlay.toml") => {
            let t = shared.tuning.lock().unwrap_or_else(|p| p.into_inner());
            let mut resp = Response::new(
                200,
                "application/toml",
                format!(
                    "# ducklane live tuning: lay over the run's config with --config\n{}",
                    t.overlay.to_text()
                ),
            );
            resp.headers
                .push("Content-Disposition: attachment; filename=\"tuned.toml\"".into());
            resp
        }
        ("POST", "/api/stop") => stop(shared),
        ("POST", "/api/start") if !authorised => needs_token(),
        ("POST", "/api/start") => {
            if !shared.world.live() {
                return Response::error(409, "a replay cannot be started again");
            }
            shared.hold.store(false, Ordering::Release);
            Response::json(200, &json!({ "held": false }))
        }
        ("GET", "/api/map") => match &*shared.map.lock().unwrap_or_else(|p| p.into_inner()) {
            Some(m) => Response::json(200, m),
            None => Response::error(404, "this world has no map"),
        },
        (_, "/" | "/api/state" | "/api/shot" | "/api/settings" | "/api/stop" | "/api/start") => {
            Response::error(405, "method not allowed")
        }
        _ => Response::error(404, "no such page"),
    }
}

/// Hold the wheels stopped (live worlds) or end the run (replay).
fn stop(shared: &Shared) -> Response {
    if shared.world.live() {
        shared.hold.store(true, Ordering::Release);
    } else {
        shared.stop.store(true, Ordering::Release);
    }
    Response::json(200, &json!({ "held": true }))
}

/// The encoded latest shot: from the cache when it is current, else copied out of the tap and
/// encoded here, once for every connection (one copy of the frame whatever their number).
fn latest(shared: &Shared) -> Option<Arc<Encoded>> {
    let cached = || {
        let cache = shared.cache.lock().unwrap_or_else(|p| p.into_inner());
        cache
            .as_ref()
            .filter(|e| e.number == shared.tap.shot_number())
            .cloned()
    };
    if let Some(e) = cached() {
        return Some(e);
    }
    let mut shot = shared.scratch.lock().unwrap_or_else(|p| p.into_inner());
    // Another connection may have encoded it while this one waited for the scratch shot.
    if let Some(e) = cached() {
        return Some(e);
    }
    shared.tap.copy_shot(&mut shot);
    shot.shape?;
    let (camera, _) = shared.tap.geometry()?;
    let encoded = Arc::new(encode::encode(&shot, &camera).ok()?);
    *shared.cache.lock().unwrap_or_else(|p| p.into_inner()) = Some(Arc::clone(&encoded));
    Some(encoded)
}

fn state(r: &Request, shared: &Shared) -> Response {
    let since = r
        .query_value("since")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let mut samples = Vec::new();
    let s = shared.tap.copy_status(since, &mut samples);
    let e = &s.estimate;
    let health = shared.tap.monitor().map(|m| {
        json!({
            "counters": m.counters,
            "stages": m.summaries(),
        })
    });
    let applied = shared.exchange.collect();
    let t = shared.tuning.lock().unwrap_or_else(|p| p.into_inner());
    let body = json!({
        "world": shared.world.name(),
        "can_tune": shared.world.live() && roi_width(shared).is_some(),
        "can_start": shared.world.live(),
        "cycle": s.cycle,
        "now_s": s.now_ns as f64 * 1e-9,
        "held": s.held || shared.hold.load(Ordering::Acquire),
        "estimate": {
            "offset_m": e.offset_m,
            "heading_deg": e.heading_rad.to_degrees(),
            "curvature_per_m": e.curvature_per_m,
            "confidence": e.confidence,
            "yellow": e.found.yellow,
            "white": e.found.white,
            "stop_line_m": e.stop_line.map(|l| l.distance_m),
            "frame_age_ms": e.frame_age_ns as f64 * 1e-6,
        },
        "duty": { "left": s.duty.left, "right": s.duty.right },
        "speed_mps": speed(&t.base, s.duty),
        "times_us": {
            "capture": s.times.capture_ns / 1000,
            "vision": s.times.vision_ns / 1000,
            "control": s.times.control_ns / 1000,
            "actuation": s.times.actuation_ns / 1000,
        },
        "rate_hz": t.base.executor.rate_hz,
        "health": health,
        "samples_total": s.samples,
        "samples": samples,
        "shot": shared.tap.shot_number(),
        "changes_applied": applied,
        "pose": shared.tap.pose(),
    });
    Response::json(200, &body)
}

/// The robot's speed the duties command \[m/s\] (forward kinematics).
fn speed(c: &crate::config::Config, duty: crate::hal::WheelDuty) -> f64 {
    let k = crate::control::kinematics::Kinematics::new(&c.kinematics);
    k.forward(duty).0
}

fn settings(shared: &Shared) -> Response {
    let t = shared.tuning.lock().unwrap_or_else(|p| p.into_inner());
    let current = match t.overlay.apply_to(&t.base) {
        Ok(c) => c,
        Err(e) => return Response::error(500, e),
    };
    let table: toml::Table = toml::from_str(&current.to_toml()).expect("a config's TOML parses");
    let mut values = serde_json::Map::new();
    for key in TUNABLE_KEYS {
        let (section, name) = key.split_once('.').expect("section.key");
        if let Some(v) = table.get(section).and_then(|s| s.get(name)) {
            values.insert((*key).into(), toml_to_json(v));
        }
    }
    Response::json(
        200,
        &json!({ "values": values, "changes": t.overlay.to_text() }),
    )
}

/// `{"key": K, "value": V}`: validated as `config check` would, then handed to the loop.
fn change(r: &Request, shared: &Shared) -> Response {
    if !shared.world.live() {
        return Response::error(409, "a replay applies the log's own changes");
    }
    let Ok(body) = serde_json::from_slice::<Value>(&r.body) else {
        return Response::error(400, "expected JSON {\"key\": ..., \"value\": ...}");
    };
    let (Some(key), Some(value)) = (body.get("key").and_then(Value::as_str), body.get("value"))
    else {
        return Response::error(400, "expected JSON {\"key\": ..., \"value\": ...}");
    };
    let Some(value) = json_to_toml(value) else {
        return Response::error(400, format!("{key}: not a number, a boolean or a list"));
    };
    let Some(roi_width) = roi_width(shared) else {
        return Response::error(409, "no vision pipeline to tune yet");
    };
    let mut t = shared.tuning.lock().unwrap_or_else(|p| p.into_inner());
    let mut overlay = t.overlay.clone();
    if let Err(e) = overlay.set(key, value) {
        return Response::error(400, e);
    }
    match Retune::prepare(&t.base, &overlay, roi_width) {
        Ok(change) => {
            t.overlay = overlay;
            drop(t);
            shared.exchange.offer(Box::new(change));
            Response::json(200, &json!({ "accepted": key }))
        }
        Err(e) => Response::error(400, e),
    }
}

/// The ROI width of the loop's vision pipeline, once there is one.
fn roi_width(shared: &Shared) -> Option<usize> {
    shared.tap.geometry().and_then(|(_, w)| w)
}

fn json_to_toml(v: &Value) -> Option<toml::Value> {
    Some(match v {
        Value::Bool(b) => toml::Value::Boolean(*b),
        Value::Number(n) if n.is_i64() => toml::Value::Integer(n.as_i64()?),
        Value::Number(n) => toml::Value::Float(n.as_f64()?),
        Value::Array(a) => toml::Value::Array(a.iter().map(json_to_toml).collect::<Option<_>>()?),
        _ => return None,
    })
}

fn toml_to_json(v: &toml::Value) -> Value {
    match v {
        toml::Value::Boolean(b) => json!(b),
        toml::Value::Integer(i) => json!(i),
        toml::Value::Float(f) => json!(f),
        toml::Value::Array(a) => Value::Array(a.iter().map(toml_to_json).collect()),
        other => json!(other.to_string()),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
