//! `ducklane inspect FRAME.png --out DIR`: every stage's image of one frame, and its
//! [`LaneEstimate`] as JSON on stdout. This is how a user tunes the masks and thresholds for
//! their light: run it on a frame from the robot, look at `mask-yellow.png`, change
//! `[vision]` in a config file, run it again with `--config`.
//!
//! Files written:
//! * `roi.png`: the converted region of interest;
//! * `balanced.png`: the region of interest in the colours the HSV bands classify (`adaptive`
//!   masks: balanced against the frame's road; the same as `roi.png` in the other modes);
//! * `mask-yellow.png`, `mask-white.png`: the colour masks (each only over its region);
//! * `blurred-*.png`, `edges-*.png`: after the Gaussian blur and Canny;
//! * `segments.png`: the frame with the Hough segments (blue over yellow, red over white);
//! * `lines.png`: the frame with each marking's fitted line and the lane centre (green, from the
//!   floor model), and the paper's angle and the heading written in degrees
//!   (`P` paper angle, `H` heading, `O` offset in cm) with a built-in 3×5 pixel font.
//!
//! Not part of the control loop: allocates freely.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use super::lane_model::LaneArc;
use super::{LineKind, Pipeline};
use crate::config::Config;
use crate::hal::{Frame, PixelFormat};
use crate::lane::LaneEstimate;

/// An RGB image being drawn on.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> Canvas {
        assert_eq!(rgb.len(), width * height * 3);
        Canvas { width, height, rgb }
    }

    pub fn put(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// A line `thickness` px wide (Bresenham-style stepping along the longer axis).
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), colour: [u8; 3], thickness: i64) {
        let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            for dy in 0..thickness {
                for dx in 0..thickness {
                    let h = thickness / 2;
                    self.put(x.round() as i64 + dx - h, y.round() as i64 + dy - h, colour);
                }
            }
        }
    }

    /// `text` in the 3×5 font, each font pixel `scale`² image pixels, top-left at (x, y).
    pub fn text(&mut self, x: i64, y: i64, text: &str, colour: [u8; 3], scale: i64) {
        for (n, ch) in text.chars().enumerate() {
            let glyph = glyph(ch);
            let x0 = x + n as i64 * 4 * scale;
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.put(
                                    x0 + col * scale + sx,
                                    y + row as i64 * scale + sy,
                                    colour,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        write_png(
            path,
            self.width,
            self.height,
            png::ColorType::Rgb,
            &self.rgb,
        )
    }
}

/// 3×5 glyphs, one row per byte (bit 2 = left column). Unknown characters are blank.
fn glyph(ch: char) -> [u8; 5] {
    match ch {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b010, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        'P' => [0b111, 0b101, 0b111, 0b100, 0b100],
        'H' => [0b101, 0b101, 0b111, 0b101, 0b101],
        'O' => [0b111, 0b101, 0b101, 0b101, 0b111],
        'Y' => [0b101, 0b101, 0b010, 0b010, 0b010],
        'W' => [0b101, 0b101, 0b101, 0b111, 0b101],
        'R' => [0b110, 0b101, 0b110, 0b101, 0b101],
        _ => [0; 5],
    }
}

/// Write `data` (rows top first, tightly packed) as an 8-bit PNG of `colour`.
pub(crate) fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    colour: png::ColorType,
    data: &[u8],
) -> anyhow::Result<()> {
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    encode_png(
        BufWriter::new(file),
        width,
        height,
        colour,
        data,
        png::Compression::Balanced,
    )
    .with_context(|| format!("cannot write {}", path.display()))
}

/// Encode `data` (rows top first, tightly packed) as an 8-bit PNG of `colour` into `out`.
pub(crate) fn encode_png(
    out: impl std::io::Write,
    width: usize,
    height: usize,
    colour: png::ColorType,
    data: &[u8],
    compression: png::Compression,
) -> anyhow::Result<()> {
    let mut enc = png::Encoder::new(out, width as u32, height as u32);
    enc.set_color(colour);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(compression);
    enc.write_header()?.write_image_data(data)?;
    Ok(())
}

/// A PNG file as tightly packed RGB24 (grey and alpha are converted), with its size.
pub fn read_png_rgb(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .with_context(|| format!("{} is not a PNG file", path.display()))?;
    let size = reader.output_buffer_size().context("PNG image too large")?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .with_context(|| format!("cannot decode {}", path.display()))?;
    let (w, h) = (info.width, info.height);
    let px = (w * h) as usize;
    let rgb = match info.color_type {
        png::ColorType::Rgb => buf[..px * 3].to_vec(),
        png::ColorType::Rgba => buf[..px * 4]
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf[..px].iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf[..px * 2]
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        other => bail!("{}: unsupported PNG colour type {other:?}", path.display()),
    };
    Ok((w, h, rgb))
}

/// Write every stage's image of the pipeline's last frame into `dir`; `frame_rgb` is that
/// frame as RGB24 (`width`×`height`).
pub fn write_stage_images(
    pipeline: &Pipeline,
    estimate: &LaneEstimate,
    frame_rgb: &[u8],
    width: usize,
    height: usize,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let roi = *pipeline.roi();
    let (rw, rh) = (roi.width as usize, roi.height as usize);
    let mut written = Vec::new();
    let mut save_grey = |name: String, data: &[u8]| -> anyhow::Result<()> {
        let path = dir.join(name);
        write_png(&path, rw, rh, png::ColorType::Grayscale, data)?;
        written.push(path);
        Ok(())
    };
    for kind in LineKind::BOTH {
        save_grey(format!("mask-{}.png", kind.name()), pipeline.mask(kind))?;
        save_grey(
            format!("blurred-{}.png", kind.name()),
            pipeline.blurred(kind),
        )?;
        save_grey(format!("edges-{}.png", kind.name()), pipeline.edges(kind))?;
    }
    let roi_path = dir.join("roi.png");
    write_png(&roi_path, rw, rh, png::ColorType::Rgb, pipeline.roi_rgb())?;
    written.push(roi_path);
    let balance = pipeline.balance();
    let balanced: Vec<u8> = pipeline
        .roi_rgb()
        .chunks_exact(3)
        .flat_map(|p| balance.apply(p[0], p[1], p[2]))
        .collect();
    let balanced_path = dir.join("balanced.png");
    write_png(&balanced_path, rw, rh, png::ColorType::Rgb, &balanced)?;
    written.push(balanced_path);

    // ROI pixel → frame pixel, for drawing on the frame.
    let to_frame = |x: f64, y: f64| {
        let d = roi.decimation as f64;
        (x * d, roi.top_row as f64 + y * d)
    };
    let colours = [[0, 90, 255], [255, 30, 30]];
    let mut segs = Canvas::new(width, height, frame_rgb.to_vec());
    for kind in LineKind::BOTH {
        for s in pipeline.segments(kind) {
            segs.line(
                to_frame(s.x1 as f64, s.y1 as f64),
                to_frame(s.x2 as f64, s.y2 as f64),
                colours[kind.index()],
                2,
            );
        }
    }
    let path = dir.join("segments.png");
    segs.save(&path)?;
    written.push(path);

    let mut lines = Canvas::new(width, height, frame_rgb.to_vec());
    for kind in LineKind::BOTH {
        let fit = pipeline.fit(kind);
        if fit.image_y_bottom > fit.image_y_top {
            let at = |y: f64| to_frame(fit.image_p + fit.image_q * y, y);
            lines.line(
                at(fit.image_y_top),
                at(fit.image_y_bottom),
                colours[kind.index()],
                3,
            );
        }
    }
    // The lane centre from the lane arc, sampled every centimetre along the lane.
    if estimate.found.any() {
        let arc = LaneArc {
            d: estimate.offset_m as f64,
            theta: estimate.heading_rad as f64,
            kappa: estimate.curvature_per_m.unwrap_or(0.0) as f64,
        };
        let mut prev = None;
        for i in 5..=60 {
            let (x, y) = arc.point_along(i as f64 * 0.01);
            let p = pipeline
                .fitter()
                .ground_to_roi(x, y)
                .map(|(u, v)| to_frame(u, v));
            if let (Some(a), Some(b)) = (prev, p) {
                lines.line(a, b, [40, 220, 40], 3);
            }
            prev = p;
        }
    }
    let scale = (width / 160).max(2) as i64;
    let mut row = 2 * scale;
    if let Some(a) = estimate.paper_angle_rad {
        lines.text(
            2 * scale,
            row,
            &format!("P{:.1}", a.to_degrees()),
            [255, 220, 0],
            scale,
        );
        row += 7 * scale;
    }
    if estimate.found.any() {
        let h = format!("H{:.1}", estimate.heading_rad.to_degrees());
        lines.text(2 * scale, row, &h, [40, 220, 40], scale);
        row += 7 * scale;
        let o = format!("O{:.1}", estimate.offset_m * 100.0);
        lines.text(2 * scale, row, &o, [40, 220, 40], scale);
    }
    if let Some(d) = estimate.stop_line.map(|l| l.distance_m) {
        // The stop line's near edge across the path, and its distance.
        let half = crate::vision::across_path::PATH_HALF_WIDTH_M;
        let ends = [half, -half].map(|y| {
            pipeline
                .fitter()
                .ground_to_roi(d as f64, y)
                .map(|(u, v)| to_frame(u, v))
        });
        if let [Some(a), Some(b)] = ends {
            lines.line(a, b, [255, 0, 255], 3);
        }
        row += 7 * scale;
        let s = format!("R{:.1}", d * 100.0);
        lines.text(2 * scale, row, &s, [255, 0, 255], scale);
    }
    let path = dir.join("lines.png");
    lines.save(&path)?;
    written.push(path);
    Ok(written)
}

/// The estimate as JSON (every field of [`LaneEstimate`]).
pub fn estimate_json(e: &LaneEstimate) -> serde_json::Value {
    serde_json::json!({
        "heading_rad": e.heading_rad,
        "offset_m": e.offset_m,
        "curvature_per_m": e.curvature_per_m,
        "paper_angle_rad": e.paper_angle_rad,
        "confidence": e.confidence,
        "found": { "yellow": e.found.yellow, "white": e.found.white },
        "stop_line_m": e.stop_line.map(|l| l.distance_m),
        "stop_line_heading_rad": e.stop_line.and_then(|l| l.heading_rad),
        "road_end_m": e.stop_line.and_then(|l| l.road_end_m),
        "frame_seq": e.frame_seq,
        "frame_timestamp_ns": e.frame_timestamp_ns,
        "frame_age_ns": e.frame_age_ns,
    })
}

/// The `inspect` command: process `frame_png` with `config` and write the stage images to `out`.
pub fn run(frame_png: &Path, config: Option<&Path>, out: &Path) -> anyhow::Result<()> {
    let config = Config::load_or_default(config)?;
    let (w, h, rgb) = read_png_rgb(frame_png)?;
    let mut pipeline = Pipeline::for_frame(&config, w, h, PixelFormat::Rgb24)
        .with_context(|| format!("cannot process a {w}x{h} frame"))?;
    let frame = Frame::new(&rgb, w, h, w as usize * 3, PixelFormat::Rgb24, 0, 0)?;
    let estimate = pipeline.process(&frame, 0)?;
    let files = write_stage_images(&pipeline, &estimate, &rgb, w as usize, h as usize, out)?;
    println!(
        "{}",
        serde_json::to_string_pretty(&estimate_json(&estimate))?
    );
    eprintln!("wrote {} images into {}", files.len(), out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_png_shows_the_colours_the_bands_classify() {
        // A blue-tinted road with a pale blue stripe, as under a cool lamp.
        let (w, h) = (640u32, 480u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for (i, p) in rgb.chunks_exact_mut(3).enumerate() {
            let x = i as u32 % w;
            let c = if (400..440).contains(&x) {
                [150, 170, 230]
            } else {
                [40, 55, 90]
            };
            p.copy_from_slice(&c);
        }
        let config = Config::default();
        let mut pipeline = Pipeline::for_frame(&config, w, h, PixelFormat::Rgb24).unwrap();
        let frame = Frame::new(&rgb, w, h, w as usize * 3, PixelFormat::Rgb24, 0, 0).unwrap();
        let estimate = pipeline.process(&frame, 0).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("stages");
        let files =
            write_stage_images(&pipeline, &estimate, &rgb, w as usize, h as usize, &dir).unwrap();
        assert!(files.contains(&dir.join("balanced.png")), "{files:?}");
        let (bw, bh, balanced) = read_png_rgb(&dir.join("balanced.png")).unwrap();
        let (_, _, roi) = read_png_rgb(&dir.join("roi.png")).unwrap();
        let r = pipeline.roi();
        assert_eq!((bw, bh), (r.width, r.height));
        // The road, blue in the ROI, is grey after the balance.
        let road = |img: &[u8]| [0, 1, 2].map(|c| img[c] as i32);
        let [rr, _, rb] = road(&roi);
        let [br, _, bb] = road(&balanced);
        assert!(rb - rr > 40, "{:?}", road(&roi));
        assert!((bb - br).abs() <= 4, "{:?}", road(&balanced));
    }
}
