//! # The live view: a page in the browser, served by the binary, off the real-time path
//!
//! ```text
//!  loop thread ──try_lock──▶ Tap (latest shot ≤ frame_hz, status every cycle, plot ring)
//!       ▲                          │ copied out under the lock
//!       │ take(): try_lock          ▼
//!  TuningExchange ◀── offer ── server threads (normal priority): HTTP, PNG, JSON
//!  hold flag      ◀── stop/start    ▲
//!                                   └── the browser: GET /, /api/state, /api/shot, …
//! ```
//!
//! `--view ADDR` on `run` (robot or pipe), `sim --realtime` and `replay` starts a [`Session`]:
//! a listener and a thread per browser connection (at most `[view] max_clients`), each
//! connection's reads and writes under a timeout. Nothing the server does can make the loop
//! wait: the loop writes the [`tap::Tap`] with `try_lock` and takes tuning changes with
//! `try_lock`; the server copies out under the lock and encodes after it. A stalled browser
//! stalls only its own thread, and its memory is one response.
//!
//! Security: the listener binds to loopback unless `[view] allow_remote = true`; every request
//! that changes a setting or moves the robot needs the token printed at start-up (header
//! `X-Ducklane-Token`; the page takes it from its URL's `#token=`, which browsers never send to
//! the server). The stop needs no token and is answered even when every connection slot is
//! taken.
//!
//! No HTTP crate: what the page needs is small ([`http`]), and the Nano's 2 GB are better spent
//! than on an async runtime. PNG through the `png` crate the binary already has.

pub mod encode;
pub mod http;
mod server;
pub mod tap;

use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail};

use crate::config::Config;
use crate::tuning::{Overlay, TuningExchange};
pub use tap::{Tap, TapObserver};

/// `--view ADDR`, shared by the subcommands that drive.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ViewArgs {
    /// Serve the live view at ADDR (e.g. 127.0.0.1:8090; a non-loopback address needs
    /// `[view] allow_remote = true`). The URL with its token is printed at start-up.
    #[arg(long, value_name = "ADDR")]
    pub view: Option<String>,
}

/// Which world the view watches: what its buttons may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorldKind {
    Robot,
    Sim,
    Pipe,
    Replay,
}

impl WorldKind {
    fn name(self) -> &'static str {
        match self {
            WorldKind::Robot => "robot",
            WorldKind::Sim => "sim",
            WorldKind::Pipe => "pipe",
            WorldKind::Replay => "replay",
        }
    }

    /// A replay applies the log's own tuning and has no wheels: its stop ends it.
    fn live(self) -> bool {
        self != WorldKind::Replay
    }
}

/// What the loop is given of a view (or of nothing): see [`crate::compose::assemble`].
#[derive(Clone, Default)]
pub struct Live {
    pub tap: Option<Arc<Tap>>,
    pub tuning: Option<Arc<TuningExchange>>,
    pub hold: Option<Arc<AtomicBool>>,
    /// Ends the run when set.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What the server threads share.
pub(crate) struct Shared {
    pub tap: Arc<Tap>,
    pub token: String,
    pub world: WorldKind,
    pub exchange: Arc<TuningExchange>,
    pub hold: Arc<AtomicBool>,
    pub stop: Arc<AtomicBool>,
    pub tuning: Mutex<TuneState>,
    /// The simulator's map as JSON, for the page to draw.
    pub map: Mutex<Option<serde_json::Value>>,
    pub clients: std::sync::atomic::AtomicUsize,
    pub max_clients: usize,
    /// The latest shot, encoded.
    pub cache: Mutex<Option<Arc<encode::Encoded>>>,
    /// The shot being encoded, copied out of the tap (one for all connections).
    pub scratch: Mutex<tap::Shot>,
    /// Requests answered (for the benchmark's report).
    pub requests: std::sync::atomic::AtomicU64,
    pub bytes_sent: std::sync::atomic::AtomicU64,
}

/// The tuning state: the run's configuration and every change so far.
pub(crate) struct TuneState {
    pub base: Config,
    pub overlay: Overlay,
}

/// A running view. Dropping it leaves the server threads to end with the process.
pub struct Session {
    shared: Arc<Shared>,
    addr: SocketAddr,
}

impl Session {
    /// Bind `addr` (checked against `[view] allow_remote`) and start serving the view of a
    /// `world` run with `config`. Prints the URL with its token on stderr.
    pub fn start(config: &Config, addr: &str, world: WorldKind) -> Result<Session> {
        let wanted: SocketAddr = addr.parse().with_context(|| {
            format!("--view {addr:?}: expected IP:PORT, for example 127.0.0.1:8090")
        })?;
        if !wanted.ip().is_loopback() && !config.view.allow_remote {
            bail!(
                "--view {addr}: not a loopback address; binding the view to a network needs \
                 [view] allow_remote = true (or reach 127.0.0.1 over `ssh -L`, see the README)"
            );
        }
        let listener =
            TcpListener::bind(wanted).with_context(|| format!("--view {addr}: cannot listen"))?;
        let addr = listener.local_addr()?;
        let shared = Arc::new(Shared {
            tap: Tap::new(config.view.frame_period_ns()),
            token: new_token()?,
            world,
            exchange: Arc::new(TuningExchange::default()),
            hold: Arc::new(AtomicBool::new(false)),
            stop: Arc::new(AtomicBool::new(false)),
            tuning: Mutex::new(TuneState {
                base: config.clone(),
                overlay: Overlay::default(),
            }),
            map: Mutex::new(None),
            clients: Default::default(),
            max_clients: config.view.max_clients as usize,
            cache: Mutex::new(None),
            scratch: Mutex::new(tap::Shot::default()),
            requests: Default::default(),
            bytes_sent: Default::default(),
        });
        server::spawn(listener, Arc::clone(&shared))?;
        eprintln!(
            "view: http://{addr}/#token={} (the token is needed to change settings or start)",
            shared.token
        );
        Ok(Session { shared, addr })
    }

    /// The address the view listens on (with the port the system chose for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The token that changing requests need.
    pub fn token(&self) -> &str {
        &self.shared.token
    }

    /// What to hand the loop.
    pub fn live(&self) -> Live {
        let s = &self.shared;
        Live {
            tap: Some(Arc::clone(&s.tap)),
            tuning: s.world.live().then(|| Arc::clone(&s.exchange)),
            hold: s.world.live().then(|| Arc::clone(&s.hold)),
            stop: Some(Arc::clone(&s.stop)),
        }
    }

    /// The simulator's map, for the page to draw the robot on.
    pub fn set_map(&self, map: &crate::sim::world::map::Map) {
        let tiles: Vec<_> = map.tiles.iter().map(|t| t.open_sides()).collect();
        *self.shared.map.lock().unwrap_or_else(|p| p.into_inner()) = Some(serde_json::json!({
            "cols": map.cols,
            "rows": map.rows,
            "tile_size_m": map.tile_size_m,
            "open": tiles,
        }));
    }

    /// Requests answered and bytes sent so far.
    pub fn traffic(&self) -> (u64, u64) {
        (
            self.shared.requests.load(Ordering::Relaxed),
            self.shared.bytes_sent.load(Ordering::Relaxed),
        )
    }
}

/// 128 random bits as hex, from the kernel.
fn new_token() -> Result<String> {
    let mut bytes = [0u8; 16];
    std::io::Read::read_exact(
        &mut std::fs::File::open("/dev/urandom").context("opening /dev/urandom for the token")?,
        &mut bytes,
    )
    .context("reading /dev/urandom")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}
