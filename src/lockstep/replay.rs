//! Replay: the recorded frames fed back through the real executor, pipeline and controller in
//! the recorded cycle times, with every command compared to the recorded one.
//!
//! With the same configuration and an undecimated log the replay is bit-exact: perception and
//! control are deterministic functions of the frames and the cycle times, and the log holds
//! both exactly. A cycle whose frame pixels were decimated away is replayed as a cycle without a
//! new frame (the controller coasts) and counted, so such a log is compared honestly but is not
//! expected to match.

use std::path::Path;

use anyhow::{Context, anyhow};

use crate::exit::{self, Failure, OrExit, Outcome};
use crate::hal::{Frame, PixelFormat, WheelDuty};
use crate::lockstep::{CommandSink, Item, ItemSource};
use crate::record::{LogError, LogReader, Record, Truncation};
use crate::tuning::{Overlay, Retune, TuningExchange};

/// Where a replay sends the live-tuning changes its log recorded: rebuilt over the replay's
/// configuration and offered to the loop, which applies them in the cycle they were applied in.
pub struct ReplayTuning {
    pub exchange: std::sync::Arc<TuningExchange>,
    pub base: crate::config::Config,
    pub roi_width: usize,
}

/// The cycles of a log as lockstep items.
pub struct LogSource {
    reader: LogReader,
    pixels: Vec<u8>,
    frame: Option<(u64, u64, u32, u32, PixelFormat)>,
    /// Size and format of the first frame with pixels: the pipeline is built for it.
    geometry: Option<(u32, u32, PixelFormat)>,
    /// Cycles read so far.
    pub cycles: u64,
    /// Cycles whose frame was logged without pixels (decimated), replayed without a frame.
    pub frames_without_pixels: u64,
    /// Settings records are replayed through this (without it they are skipped).
    pub tuning: Option<ReplayTuning>,
    /// Settings records replayed.
    pub settings_applied: u64,
    /// Held stopped as the log's hold records say (the loop's hold flag in a replay).
    pub hold: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl LogSource {
    pub fn open(path: &Path) -> Result<LogSource, LogError> {
        Ok(LogSource {
            reader: LogReader::open(path)?,
            pixels: Vec::new(),
            frame: None,
            geometry: None,
            cycles: 0,
            frames_without_pixels: 0,
            tuning: None,
            settings_applied: 0,
            hold: Default::default(),
        })
    }

    /// The configuration overrides the recorded run used.
    pub fn config_text(&self) -> &str {
        self.reader.config_text()
    }

    /// Where the log was cut short, if it was.
    pub fn truncated(&self) -> Option<Truncation> {
        self.reader.truncated()
    }
}

impl ItemSource for LogSource {
    fn advance(&mut self) -> Result<Option<Item>, String> {
        let c = loop {
            match self.reader.next_record().map_err(|e| e.to_string())? {
                None => return Ok(None),
                Some(Record::Cycle(c)) => break c,
                Some(Record::Settings { cycle, overlay }) => {
                    let Some(t) = &self.tuning else { continue };
                    // Off the real-time path: a replay is paced by its log.
                    let change = Overlay::from_text(overlay)
                        .and_then(|o| Retune::prepare(&t.base, &o, t.roi_width))
                        .map_err(|e| format!("cycle {cycle}: the settings recorded: {e}"))?;
                    t.exchange.offer(Box::new(change));
                    self.settings_applied += 1;
                }
                Some(Record::Hold { held, .. }) => {
                    self.hold.store(held, std::sync::atomic::Ordering::Release);
                }
            }
        };
        self.cycles += 1;
        self.frame = None;
        let mut sequence = c.cycle;
        if let Some(f) = c.frame {
            sequence = f.sequence;
            if f.pixels.is_empty() {
                self.frames_without_pixels += 1;
            } else {
                let geometry = (f.width, f.height, f.format);
                let first = *self.geometry.get_or_insert(geometry);
                if geometry != first {
                    return Err(format!(
                        "cycle {}: a {}x{} {} frame in a log that began with {}x{} {} frames: \
                         the pipeline replays one frame size",
                        c.cycle,
                        f.width,
                        f.height,
                        f.format.config_name(),
                        first.0,
                        first.1,
                        first.2.config_name()
                    ));
                }
                // Grows once, to the log's frame size.
                self.pixels.clear();
                self.pixels.extend_from_slice(f.pixels);
                self.frame = Some((f.sequence, f.timestamp_ns, f.width, f.height, f.format));
            }
        }
        Ok(Some(Item {
            now_ns: c.now_ns,
            has_frame: self.frame.is_some(),
            sequence,
            recorded_command: Some(c.command),
        }))
    }

    fn frame(&self) -> Option<Frame<'_>> {
        let (seq, t, w, h, format) = self.frame?;
        Frame::new(&self.pixels, w, h, format.min_stride(w), format, seq, t).ok()
    }
}

/// How the replayed commands compare with the recorded ones.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    pub cycles: u64,
    /// Cycles whose command matched the recorded one bit for bit.
    pub identical: u64,
    pub differing: u64,
    /// The first differing cycles (at most 10): (cycle index, recorded, replayed).
    pub first_differences: Vec<(u64, [f32; 2], [f32; 2])>,
    /// Largest |replayed − recorded| over both wheels.
    pub max_abs_difference: f32,
}

/// Compares each command with the recorded one.
#[derive(Default)]
pub struct CompareSink {
    pub comparison: Comparison,
}

impl CommandSink for CompareSink {
    fn command(&mut self, item: &Item, duty: WheelDuty) -> Result<(), String> {
        let Some(rec) = item.recorded_command else {
            return Ok(());
        };
        let c = &mut self.comparison;
        let index = c.cycles;
        c.cycles += 1;
        let same = rec.left.to_bits() == duty.left.to_bits()
            && rec.right.to_bits() == duty.right.to_bits();
        if same {
            c.identical += 1;
        } else {
            c.differing += 1;
            let d = (rec.left - duty.left)
                .abs()
                .max((rec.right - duty.right).abs());
            c.max_abs_difference = c.max_abs_difference.max(d);
            if c.first_differences.len() < 10 {
                c.first_differences
                    .push((index, [rec.left, rec.right], [duty.left, duty.right]));
            }
        }
        Ok(())
    }

    /// A damaged log ends the replay; there is no other side to tell.
    fn abort(&mut self) {}
}

/// The size and format of the first frame with pixels in the log at `path`.
fn first_frame_geometry(path: &Path) -> Result<Option<(u32, u32, PixelFormat)>, LogError> {
    let mut reader = LogReader::open(path)?;
    while let Some(c) = reader.next_cycle()? {
        if let Some(f) = c.frame
            && !f.pixels.is_empty()
        {
            return Ok(Some((f.width, f.height, f.format)));
        }
    }
    Ok(None)
}

/// What a replay found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReplayReport {
    pub log: String,
    /// "log header" or the --config path.
    pub config: String,
    pub cycles_read: u64,
    pub frames_without_pixels: u64,
    /// Live-tuning changes the log recorded, applied where they were.
    pub settings_applied: u64,
    /// Byte offset where the log was cut short, if it was.
    pub truncated_at: Option<u64>,
    pub comparison: Comparison,
    /// What perception learned of the camera and the road over the log, at the replay's
    /// configuration: how a change to the pitch or lane-width estimates is judged on recorded
    /// frames without driving.
    pub adaptation: Option<crate::lane::Adaptation>,
}

/// `ducklane replay FILE [--config F] [--json OUT]`: returns the exit code (0 when replayed,
/// whether or not commands differ: the report says; `exit::INPUT` for an unreadable log,
/// `exit::USAGE` for a bad configuration).
pub fn run(
    file: &Path,
    config: Option<&Path>,
    json: Option<&Path>,
    view: &crate::view::ViewArgs,
) -> Outcome {
    use crate::compose::{self, FrameShape, PerceptionSource, World};
    use crate::config::Config;
    use crate::executor::RunLimits;
    use crate::lockstep::Lockstep;

    let source = LogSource::open(file).or_exit(exit::INPUT)?;
    let (c, config_name) = match config {
        Some(p) => (Config::load(p), p.display().to_string()),
        None => (
            Config::from_str_named(&file.with_extension("header.toml"), source.config_text()),
            "the log header".into(),
        ),
    };
    let c = c.or_exit(exit::USAGE)?;
    let geometry = first_frame_geometry(file)
        .or_exit(exit::INPUT)?
        .ok_or_else(|| {
            Failure::input(anyhow!(
                "{}: no frame with pixels in the log",
                file.display()
            ))
        })?;
    let (w, h, format) = geometry;
    let shape = FrameShape {
        width: w,
        height: h,
        format,
    };
    let pipeline = compose::perception(&c, PerceptionSource::Vision(shape))
        .map_err(|e| Failure::usage(anyhow!(e).context(format!("frames of {w}x{h}"))))?;
    let mut source = source;
    let exchange = std::sync::Arc::new(TuningExchange::default());
    source.tuning = pipeline.pipeline().map(|p| ReplayTuning {
        exchange: std::sync::Arc::clone(&exchange),
        base: c.clone(),
        roi_width: p.roi().width as usize,
    });
    let session = crate::robot::cli::start_view(&c, view, crate::view::WorldKind::Replay)?;
    let mut live = crate::robot::cli::live(&session);
    live.tuning = Some(exchange);
    live.hold = Some(std::sync::Arc::clone(&source.hold));
    let world = Lockstep::new(source, CompareSink::default());
    let (camera, clock, drive) = world.parts(format.min_stride(w) * h as usize);
    let devices = World::external(camera, drive, clock);
    let mut ex = compose::assemble(&c, devices, pipeline, (), live);
    let run = ex.run(RunLimits::forever());
    if !matches!(run.reason, crate::executor::StopReason::EndOfStream) {
        tracing::warn!("the replay ended early: {}", run.reason);
    }
    let (cycles_read, frames_without_pixels, truncated, settings_applied) =
        world.with_source(|s| {
            (
                s.cycles,
                s.frames_without_pixels,
                s.truncated(),
                s.settings_applied,
            )
        });
    let report = ReplayReport {
        log: file.display().to_string(),
        config: config_name,
        cycles_read,
        frames_without_pixels,
        settings_applied,
        truncated_at: truncated.map(|t| t.offset),
        comparison: world.with_sink(|s| s.comparison.clone()),
        adaptation: run.adaptation,
    };
    let cmp = &report.comparison;
    println!(
        "replayed {} cycles of {} with {}: {} identical, {} differ (max |difference| {:.6})",
        cmp.cycles, report.log, report.config, cmp.identical, cmp.differing, cmp.max_abs_difference
    );
    for (cycle, rec, got) in &cmp.first_differences {
        println!(
            "  cycle {cycle}: recorded ({:.6}, {:.6}), replayed ({:.6}, {:.6})",
            rec[0], rec[1], got[0], got[1]
        );
    }
    if let Some(a) = &report.adaptation {
        println!("  learned from the lane: {a}");
    }
    if report.frames_without_pixels > 0 {
        println!(
            "  {} frames were logged without pixels (decimated): replayed as cycles without a frame",
            report.frames_without_pixels
        );
    }
    if report.settings_applied > 0 {
        println!(
            "  {} live-tuning changes replayed in the cycles they were made",
            report.settings_applied
        );
    }
    if let Some(at) = report.truncated_at {
        println!("  the log was cut short at byte {at}: replayed up to its last whole record");
    }
    if let Some(err) = world.error() {
        return Err(Failure::input(anyhow!(err)));
    }
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report).expect("serialisable") + "\n";
        std::fs::write(path, text)
            .with_context(|| format!("writing {}", path.display()))
            .or_exit(exit::USAGE)?;
    }
    Ok(exit::OK)
}
