//! Logging set-up: `tracing` events to stderr, filtered like `RUST_LOG`, as human-readable text
//! or as one JSON object per line for machines.
//!
//! In the control loop only events are used (no spans: a `tracing` span allocates on enter and
//! exit, about 4 allocations each, where an event allocates nothing after warm-up); summaries come from a reporter thread.

use clap::ValueEnum;
use tracing_subscriber::EnvFilter;

/// How log lines are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    /// Human-readable, one line per event.
    Pretty,
    /// One JSON object per line.
    Json,
}

/// Install the global subscriber. `filter` uses `RUST_LOG` syntax (e.g. `info,ducklane=debug`);
/// when it is `None` the `RUST_LOG` environment variable is read, defaulting to `info`.
pub fn init(format: LogFormat, filter: Option<&str>) -> anyhow::Result<()> {
    let filter = match filter {
        Some(f) => {
            EnvFilter::try_new(f).map_err(|e| anyhow::anyhow!("bad --log filter {f:?}: {e}"))?
        }
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let result = match format {
        LogFormat::Pretty => builder.with_target(false).try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
    result.map_err(|e| anyhow::anyhow!("cannot install the logger: {e}"))
}
