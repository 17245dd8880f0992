//! `ducklane export`: a run log turned into a dataset for learning (the paper's further work):
//! one PNG per kept frame and one CSV row of labels (timestamps, the lane estimate the loop made
//! from that frame, the wheel command it sent) per PNG.
//!
//! Layout of the output directory:
//! * `frames/NNNNNN.png`: the frame of control cycle NNNNNN (six digits or more), RGB, 8 bit.
//!   Named by cycle rather than by export index so a file leads straight back to its record and
//!   the names do not change with `--every`.
//! * `labels.csv`: the header [`CSV_HEADER`], then one row per PNG in log order; a missing value
//!   (no estimate this cycle, no curvature, no paper angle) is an empty field. Floats are written
//!   in Rust's shortest round-trip form, so they read back bit-exact.
//!
//! Frames are converted to RGB by the vision stage's own converter
//! ([`RoiGeometry::convert`] with no ROI cut and decimation 1), so the dataset sees the colours
//! the pipeline saw, for every camera format. A Bayer frame (RGGB8, RG10) thereby becomes one RGB
//! colour per 2×2 cell, repeated over the cell's four pixels: half the real resolution, no
//! demosaicing artefacts, and the same picture the pipeline works on.
//!
//! `--size WxH` scales (stretches: the aspect is not kept unless the size keeps it) with
//! `fast_image_resize`'s bilinear convolution through one reused `Resizer`. That crate allocates
//! on every call even with a reused `Resizer` (measured by the vision engineer with a counting
//! allocator: 446 allocations per call for Bilinear and Box at 640×240 → 320×120, 1 for
//! Nearest; 286 at 640×480 → 160×120), which is why it is never used in
//! the control loop (see `src/vision/roi.rs`). Here, off the loop, a few hundred allocations per
//! frame beside a PNG encode are harmless.
//!
//! A log cut short (power loss) is exported up to its last whole record and the report says
//! where it stopped. Frames whose pixels were decimated away by `--record-every` have no PNG and
//! no row; they are counted.

use std::fs::File;
use std::io::{self, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};

use super::format::CycleLog;
use super::reader::{LogError, LogReader, Truncation};
use crate::exit::{self, Failure, Outcome};
use crate::hal::{Frame, FrameError};
use crate::vision::roi::RoiGeometry;

/// Largest width or height `--size` accepts \[px\] (the same bound as the camera's).
pub const MAX_SIDE_PX: u32 = 4096;

/// The first line of `labels.csv`.
pub const CSV_HEADER: &str = "frame_file,cycle,now_ns,frame_seq,frame_timestamp_ns,heading_rad,\
offset_m,curvature_per_m,paper_angle_rad,confidence,yellow,white,stop_line_m,stop_line_heading_rad,left_duty,right_duty";

/// Size of the exported images \[px\].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExportSize {
    pub width_px: u32,
    pub height_px: u32,
}

/// Parse `WxH` (e.g. `160x120`), each side in 1..=[`MAX_SIDE_PX`]. Used as clap's value parser
/// for `--size`, so a bad size is a usage error before anything is read.
pub fn parse_size(text: &str) -> Result<ExportSize, String> {
    let bad = || format!("{text:?} is not WxH with both sides in 1..={MAX_SIDE_PX} (e.g. 160x120)");
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let side = |s: &str| {
        s.parse::<u32>()
            .ok()
            .filter(|v| (1..=MAX_SIDE_PX).contains(v))
    };
    match (side(w), side(h)) {
        (Some(width_px), Some(height_px)) => Ok(ExportSize {
            width_px,
            height_px,
        }),
        _ => Err(bad()),
    }
}

/// What to export.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExportOptions {
    /// Output directory (created, with `frames/`, if missing; existing files are overwritten).
    pub out: PathBuf,
    /// Scale every frame to this size; `None` keeps each frame's own size.
    pub size: Option<ExportSize>,
    /// Export every Nth frame that has pixels (1 = all), counting from the first.
    pub every: u32,
}

/// What an export did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExportReport {
    /// Whole records read.
    pub cycles_read: u64,
    /// PNGs written (= CSV rows).
    pub frames_exported: u64,
    /// Frames with pixels skipped by `--every`.
    pub frames_skipped: u64,
    /// Frames logged without pixels (the log was decimated).
    pub frames_without_pixels: u64,
    /// Cycles in which no new frame arrived.
    pub cycles_without_frame: u64,
    /// Where the log was cut short, if it was.
    pub truncated: Option<Truncation>,
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("{path}: the frame of cycle {cycle} is malformed: {source}")]
    Frame {
        path: PathBuf,
        cycle: u64,
        source: FrameError,
    },
    #[error("cannot create the output directory {path}: {source}; choose another --out")]
    OutDir { path: PathBuf, source: io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: io::Error },
    #[error("cannot encode {path}: {source}")]
    Png {
        path: PathBuf,
        source: png::EncodingError,
    },
}

impl ExportError {
    /// The process exit code: bad input data for a bad log, usage for an unwritable output.
    pub fn exit_code(&self) -> i32 {
        match self {
            ExportError::Log(_) | ExportError::Frame { .. } => exit::INPUT,
            ExportError::OutDir { .. } | ExportError::Write { .. } | ExportError::Png { .. } => {
                exit::USAGE
            }
        }
    }
}

/// Buffers and outputs reused from frame to frame.
struct Exporter {
    log_path: PathBuf,
    frames_dir: PathBuf,
    size: Option<ExportSize>,
    every: u64,
    resizer: Resizer,
    resize_options: ResizeOptions,
    rgb: Vec<u8>,
    scaled: Option<Image<'static>>,
    csv: BufWriter<File>,
    csv_path: PathBuf,
    frames_with_pixels: u64,
    report: ExportReport,
}

impl Exporter {
    fn cycle(&mut self, c: &CycleLog<'_>) -> Result<(), ExportError> {
        self.report.cycles_read += 1;
        let Some(f) = c.frame else {
            self.report.cycles_without_frame += 1;
            return Ok(());
        };
        if f.pixels.is_empty() {
            self.report.frames_without_pixels += 1;
            return Ok(());
        }
        let index = self.frames_with_pixels;
        self.frames_with_pixels += 1;
        if !index.is_multiple_of(self.every) {
            self.report.frames_skipped += 1;
            return Ok(());
        }
        let (w, h) = (f.width, f.height);
        let frame = Frame::new(
            f.pixels,
            w,
            h,
            f.format.min_stride(w),
            f.format,
            f.sequence,
            f.timestamp_ns,
        )
        .map_err(|source| ExportError::Frame {
            path: self.log_path.clone(),
            cycle: c.cycle,
            source,
        })?;
        self.rgb.resize(w as usize * h as usize * 3, 0);
        RoiGeometry::new(w, h, f.format, 0.0, 1).convert(&frame, &mut self.rgb);
        let (out_w, out_h, image): (u32, u32, &[u8]) = match self.size {
            Some(s) if (s.width_px, s.height_px) != (w, h) => {
                let src = ImageRef::new(w, h, &self.rgb, PixelType::U8x3)
                    .expect("the RGB buffer is sized for the frame");
                let dst = self
                    .scaled
                    .get_or_insert_with(|| Image::new(s.width_px, s.height_px, PixelType::U8x3));
                self.resizer
                    .resize(&src, dst, &self.resize_options)
                    .expect("U8x3 to U8x3, no cropping: nothing to refuse");
                (s.width_px, s.height_px, dst.buffer())
            }
            _ => (w, h, &self.rgb),
        };
        let name = format!("{:06}.png", c.cycle);
        write_png(&self.frames_dir.join(&name), out_w, out_h, image)?;
        self.write_row(&name, c)
            .map_err(|source| ExportError::Write {
                path: self.csv_path.clone(),
                source,
            })?;
        self.report.frames_exported += 1;
        Ok(())
    }

    fn write_row(&mut self, name: &str, c: &CycleLog<'_>) -> io::Result<()> {
        let f = c.frame.expect("only frames are exported");
        write!(
            self.csv,
            "frames/{name},{},{},{},{},",
            c.cycle, c.now_ns, f.sequence, f.timestamp_ns
        )?;
        match &c.estimate {
            Some(e) => write!(
                self.csv,
                "{},{},{},{},{},{},{},{},{},",
                e.heading_rad,
                e.offset_m,
                Maybe(e.curvature_per_m),
                Maybe(e.paper_angle_rad),
                e.confidence,
                u8::from(e.found.yellow),
                u8::from(e.found.white),
                Maybe(e.stop_line.map(|l| l.distance_m)),
                Maybe(e.stop_line.and_then(|l| l.heading_rad))
            )?,
            None => self.csv.write_all(b",,,,,,,,,")?,
        }
        writeln!(self.csv, "{},{}", c.command.left, c.command.right)
    }
}

/// An optional value as a CSV field: empty when missing.
struct Maybe(Option<f32>);

impl std::fmt::Display for Maybe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v}"),
            None => Ok(()),
        }
    }
}

fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ExportError> {
    let png_err = |source| ExportError::Png {
        path: path.to_path_buf(),
        source,
    };
    let file = File::create(path).map_err(|source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    // Fast: a dataset is written once and read many times by tools that do not care about
    // the last 10% of file size; Balanced takes several times longer per frame.
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)
}

/// Export the log at `file` into `options.out`, advancing `progress` (in bytes of the log).
/// The log is opened first, so a file that is not a log creates nothing.
pub fn export(
    file: &Path,
    options: &ExportOptions,
    progress: &indicatif::ProgressBar,
) -> Result<ExportReport, ExportError> {
    let mut reader = LogReader::open(file)?;
    let frames_dir = options.out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|source| ExportError::OutDir {
        path: frames_dir.clone(),
        source,
    })?;
    let csv_path = options.out.join("labels.csv");
    let write_err = |source| ExportError::Write {
        path: csv_path.clone(),
        source,
    };
    let mut csv = BufWriter::new(File::create(&csv_path).map_err(write_err)?);
    writeln!(csv, "{CSV_HEADER}").map_err(write_err)?;
    let mut ex = Exporter {
        log_path: file.to_path_buf(),
        frames_dir,
        size: options.size,
        every: options.every.max(1) as u64,
        resizer: Resizer::new(),
        resize_options: ResizeOptions::new()
            .resize_alg(ResizeAlg::Convolution(FilterType::Bilinear)),
        rgb: Vec::new(),
        scaled: None,
        csv,
        csv_path: csv_path.clone(),
        frames_with_pixels: 0,
        report: ExportReport::default(),
    };
    while let Some(c) = reader.next_cycle()? {
        ex.cycle(&c)?;
        progress.set_position(reader.offset());
    }
    ex.csv.flush().map_err(write_err)?;
    ex.report.truncated = reader.truncated();
    Ok(ex.report)
}

/// `ducklane export FILE --out DIR [--size WxH] [--every N]`: export, print a summary, return
/// the exit code (0; 3 for a log that cannot be read; 2 for an output that cannot be written).
pub fn run(file: &Path, out: &Path, size: Option<ExportSize>, every: u32) -> Outcome {
    let bar = if std::io::stdout().is_terminal() {
        let total = std::fs::metadata(file).map(|m| m.len()).unwrap_or(0);
        indicatif::ProgressBar::new(total).with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
            )
            .expect("a valid template"),
        )
    } else {
        indicatif::ProgressBar::hidden()
    };
    let options = ExportOptions {
        out: out.to_path_buf(),
        size,
        every,
    };
    let started = Instant::now();
    let result = export(file, &options, &bar);
    bar.finish_and_clear();
    let r = result.map_err(|e| Failure::new(e.exit_code(), e))?;
    let wall_s = started.elapsed().as_secs_f64();
    println!(
        "exported {} frames of {} cycles from {} to {} in {wall_s:.2} s ({:.0} frames/s)",
        r.frames_exported,
        r.cycles_read,
        file.display(),
        out.display(),
        r.frames_exported as f64 / wall_s.max(1e-9)
    );
    if r.frames_skipped > 0 {
        println!("  {} frames skipped by --every {every}", r.frames_skipped);
    }
    if r.frames_without_pixels > 0 {
        println!(
            "  {} frames were logged without pixels (decimated): not exported",
            r.frames_without_pixels
        );
    }
    if r.frames_exported == 0 {
        println!("  the log holds no frame with pixels: labels.csv has only its header");
    }
    if let Some(t) = r.truncated {
        println!(
            "  the log was cut short at byte {} after {} whole records: exported up to its last whole record",
            t.offset, t.records
        );
    }
    Ok(exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_within_bounds_and_bad_ones_are_refused() {
        assert_eq!(
            parse_size("160x120"),
            Ok(ExportSize {
                width_px: 160,
                height_px: 120
            })
        );
        assert_eq!(parse_size("4096X1").map(|s| s.width_px), Ok(4096));
        for bad in [
            "0x0", "0x10", "abc", "160", "160x", "x120", "4097x10", "-1x5", " 1x1",
        ] {
            let e = parse_size(bad).unwrap_err();
            assert!(e.contains("WxH"), "{bad}: {e}");
        }
    }

    #[test]
    fn missing_values_are_empty_fields() {
        assert_eq!(Maybe(None).to_string(), "");
        assert_eq!(Maybe(Some(-0.25)).to_string(), "-0.25");
    }

    #[test]
    fn log_errors_are_input_errors_and_output_errors_usage_errors() {
        let log = ExportError::Log(LogError::NotALog {
            path: "x".into(),
            found: "abc".into(),
        });
        assert_eq!(log.exit_code(), exit::INPUT);
        let out = ExportError::OutDir {
            path: "y".into(),
            source: io::Error::other("no"),
        };
        assert_eq!(out.exit_code(), exit::USAGE);
    }
}
