//! The pipe bridge: ducklane driven by an external simulator (e.g. the Duckietown gym) over
//! stdin/stdout, frame in, command out, in lockstep. See [`protocol`] for the wire format.
//!
//! The same executor, pipeline and controller as on the robot run against a
//! [`Lockstep`] world whose items are the frames on stdin; time is
//! the frames' timestamps. Logs go to stderr; stdout carries only commands. `--record` logs the
//! cycles as on the robot, so a simulator's episode can be replayed and exported.

pub mod protocol;
pub mod stdio;

use std::io::{BufReader, BufWriter};
use std::path::Path;

use anyhow::{Context, anyhow};

use crate::compose::{self, FrameShape, PerceptionSource, World};
use crate::config::Config;
use crate::executor::{RunLimits, StopReason};
use crate::exit::{self, Failure, Outcome};
use crate::lockstep::Lockstep;
use stdio::{PipeSink, PipeSource};

/// Where `ducklane run --world pipe --record` logs the cycles, keeping every `keep_every_nth`
/// frame's pixels.
#[derive(Clone, Copy, Debug)]
pub struct Recording<'a> {
    pub path: &'a Path,
    pub keep_every_nth: u32,
}

/// `ducklane run --world pipe`: 0 at EOF, `exit::INPUT` on bad input. The report goes to
/// stderr (and to `report` as JSON when given).
pub fn run(
    config: &Config,
    report: Option<&Path>,
    record: Option<Recording<'_>>,
    live: crate::view::Live,
) -> Outcome {
    let stdin = BufReader::with_capacity(1 << 20, std::io::stdin());
    let stdout = BufWriter::new(std::io::stdout());
    let mut source = PipeSource::new(stdin);
    let mut sink = PipeSink::new(stdout);
    let first = match source.prime() {
        Ok(Some(h)) => h,
        Ok(None) => {
            tracing::warn!("stdin ended before the first frame");
            return Ok(exit::OK);
        }
        Err(e) => {
            crate::lockstep::CommandSink::abort(&mut sink);
            return Err(Failure::input(anyhow!(e)));
        }
    };
    let shape = FrameShape {
        width: first.width as u32,
        height: first.height as u32,
        format: first.format,
    };
    let pipeline = match compose::perception(config, PerceptionSource::Vision(shape)) {
        Ok(p) => p,
        Err(e) => {
            crate::lockstep::CommandSink::abort(&mut sink);
            let e = anyhow!(e).context(format!("frames of {}x{}", first.width, first.height));
            return Err(Failure::input(e));
        }
    };
    let recorder = match record
        .map(|rec| open_recorder(config, shape, rec))
        .transpose()
    {
        Ok(r) => r,
        Err(e) => {
            crate::lockstep::CommandSink::abort(&mut sink);
            return Err(Failure::usage(e));
        }
    };
    let world = Lockstep::new(source, sink);
    let (camera, clock, drive) = world.parts(first.payload_len as usize);
    // The external simulator sets the pace; a stalled simulator is not a stalled loop.
    let devices = World::external(camera, drive, clock);
    let mut ex = compose::assemble(config, devices, pipeline, recorder, live);
    let mut r = ex.run(RunLimits::forever());
    let (recorder, _) = ex.into_observer();
    let outcome = match (r.reason, world.error()) {
        (_, Some(message)) => Err(Failure::input(anyhow!(message))),
        (StopReason::EndOfStream, None) => Ok(exit::OK),
        (reason, None) => Ok(reason.exit_code()),
    };
    // Bad input ends the loop as a camera fault; the report names the exit the process takes.
    r.exit_code = outcome.as_ref().map_or_else(|f| f.code, |&code| code);
    eprint!("{}", r.to_text());
    if let Some(path) = report
        && let Err(e) = crate::executor::write_json_report(&r, path)
    {
        tracing::error!("{e:#}");
    }
    if let Some(rec) = recorder {
        match rec.into_recorder().finish() {
            Ok(stats) => eprintln!("{stats}"),
            Err(e) => tracing::error!("finishing the log: {e:#}"),
        }
    }
    outcome
}

/// The recorder of a pipe run, sized for its frames: the log's header holds the configuration
/// with the camera's size and pixel format set to those of the frames, as a replay needs them.
fn open_recorder(
    config: &Config,
    shape: FrameShape,
    rec: Recording<'_>,
) -> anyhow::Result<crate::record::RecordingObserver> {
    let mut recorded = config.clone();
    recorded.camera.width = shape.width;
    recorded.camera.height = shape.height;
    recorded.camera.pixel_format = shape.format;
    crate::record::open_recorder(rec.path, &recorded, rec.keep_every_nth)
        .with_context(|| format!("--record {}", rec.path.display()))
}
