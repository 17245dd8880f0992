//! `ducklane bench`: how long each stage and the whole pipeline take per frame, beside the
//! memory floor.
//!
//! One process, one pipeline, `--frames-count` frames (default 1000, cycling over the input
//! frames) after 20 warm-up frames. Each stage is timed through the pipeline's
//! [`StageTimer`] hook (so the loop's own `process` carries no timing code), the whole call
//! separately with its own clock reads. The **memory floor** is the time to read the ROI's
//! bytes of the frame once (a word-wise sum, measured the same way, per frame): no pipeline that
//! looks at every ROI pixel can beat it, so `pipeline / floor` says how far from the memory
//! bound the compute is.
//!
//! The floor reads its own copy of each frame, last touched as many frames ago as the frame the
//! pipeline just read, so both come from the same level of the memory hierarchy (here the
//! frames cycle through a few MB, so that level is the last-level cache). Reading the
//! pipeline's frame again right after it (the **re-read**, also reported) finds the rows the
//! pipeline touched still in L1/L2: how much faster that is depends on how many rows the ROI
//! stage read (every `decimation`-th), which would make a ratio against it depend on the
//! decimation as much as on the compute.
//!
//! On the robot every frame arrives cold: the camera writes it by DMA, and no CPU cache holds
//! it. So each frame is also run **cold** (`evict` flushes the frame and the floor's copy out
//! of every cache level first), and both the pipeline and the floor are reported again in that
//! state, with their own ratio. The pipeline's own buffers stay warm, as they do on the robot
//! from one frame to the next. The cold runs come after the warm ones (see `measure`).
//!
//! Frames: every PNG in `--frames DIR` (sorted by name, as RGB24), or rendered with the shared
//! renderer (`sim::world::scene`) at the configured camera: a straight lane and left and right curves,
//! at a few poses, encoded in the configured pixel format. `--save-frames DIR` writes the rendered
//! frames as PNG (what `tools/bench-vs-opencv` feeds to both sides).

use std::f64::consts::FRAC_PI_2;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};

use crate::config::Config;
use crate::hal::{Frame, PixelFormat};
use crate::sim::world::scene::{
    DEFAULT_PALETTE, FloorTexture, Pose2, Renderer, Scene, encode, frame_len,
};
use crate::vision::inspect::read_png_rgb;
use crate::vision::{Pipeline, Stage, StageTimer};

/// What `ducklane bench` was asked for.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub frames_dir: Option<PathBuf>,
    pub save_frames: Option<PathBuf>,
    pub config: Option<PathBuf>,
    pub frames_count: usize,
    pub json: bool,
}

/// Records the time of each stage of one `process_timed` call.
struct ClockTimer {
    last: Instant,
    /// Nanoseconds per [`Stage`] of the current frame (summed over the two markings).
    ns: [u64; 6],
}

impl StageTimer for ClockTimer {
    fn start(&mut self) {
        self.ns = [0; 6];
        self.last = Instant::now();
    }
    fn done(&mut self, stage: Stage) {
        let now = Instant::now();
        self.ns[stage as usize] += (now - self.last).as_nanos() as u64;
        self.last = now;
    }
}

/// Median, 99th percentile and maximum of a sample \[ns\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    pub median_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

impl Summary {
    pub fn of(samples: &mut [u64]) -> Summary {
        samples.sort_unstable();
        let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Summary {
            median_ns: at(0.5),
            p99_ns: at(0.99),
            max_ns: *samples.last().unwrap_or(&0),
        }
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "median_ns": self.median_ns, "p99_ns": self.p99_ns, "max_ns": self.max_ns,
        })
    }
}

/// One input frame, owned.
struct OwnedFrame {
    data: Vec<u8>,
    width: u32,
    height: u32,
    format: PixelFormat,
}

fn rendered_frames(config: &Config) -> Vec<(OwnedFrame, Vec<u8>)> {
    let cam = config.camera.model();
    let renderer = Renderer::new(&cam);
    // A straight lane and left and right curves of 0.6 m from ~19° behind the robot to a
    // quarter turn ahead.
    let curve = |left| Scene::curved_lane(0.6, left, 1.9 - FRAC_PI_2, FRAC_PI_2);
    let straight = Scene::straight_lane(-1.0, 3.0);
    let format = config.camera.pixel_format;
    let mut out = Vec::new();
    for scene in [straight, curve(true), curve(false)] {
        let texture = FloorTexture::rasterize(&scene, 0.005, 0.2);
        for (y_m, yaw_deg) in [(0.0, 0.0), (0.03, 8.0), (-0.03, -8.0)] {
            let mut rgb = vec![0; (cam.width * cam.height * 3) as usize];
            let pose = Pose2 {
                x_m: 0.0,
                y_m,
                yaw_rad: f64::to_radians(yaw_deg),
            };
            renderer.render_rgb(&texture, pose, &DEFAULT_PALETTE, &mut rgb);
            let mut data = vec![0; frame_len(format, cam.width, cam.height)];
            encode(&rgb, cam.width, cam.height, format, &mut data);
            out.push((
                OwnedFrame {
                    data,
                    width: cam.width,
                    height: cam.height,
                    format,
                },
                rgb,
            ));
        }
    }
    out
}

fn png_frames(dir: &Path) -> anyhow::Result<Vec<OwnedFrame>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the frames directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("{} holds no .png frames", dir.display());
    }
    let mut frames = Vec::new();
    for p in &paths {
        let (width, height, data) = read_png_rgb(p)?;
        if let Some(first) = frames.first().map(|f: &OwnedFrame| (f.width, f.height))
            && first != (width, height)
        {
            bail!(
                "{} is {width}x{height} but the first frame is {}x{}: one size per run",
                p.display(),
                first.0,
                first.1
            );
        }
        frames.push(OwnedFrame {
            data,
            width,
            height,
            format: PixelFormat::Rgb24,
        });
    }
    Ok(frames)
}

/// What one benchmark run measured.
#[derive(Clone, Debug)]
pub struct BenchReport {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    pub roi_width: u32,
    pub roi_height: u32,
    pub stages: Vec<(Stage, Summary)>,
    pub pipeline: Summary,
    /// The memory floor: the ROI's bytes read from a copy of the frame in the same cache state.
    pub floor: Summary,
    /// The ROI's bytes of the pipeline's frame read again right after the pipeline.
    pub reread: Summary,
    /// The pipeline and the floor with their frame flushed from the caches first (see the
    /// module doc); `None` where `evict` has no implementation for the CPU.
    pub cold: Option<ColdReport>,
    /// Frames in which any marking was found.
    pub found: usize,
    pub floor_table: FloorTableCost,
}

/// What the floor table costs: lookups per frame (counted over the warm frames) and the time of
/// one lookup beside one projection through the camera itself, at the same ROI points.
#[derive(Clone, Copy, Debug)]
pub struct FloorTableCost {
    pub lookups_per_frame: f64,
    pub lookup_ns: f64,
    pub projection_ns: f64,
}

impl FloorTableCost {
    /// Points looked up per timing round, at deterministic pseudo-random places in the ROI.
    const POINTS: usize = 4096;
    const ROUNDS: usize = 50;

    fn measure(
        config: &Config,
        pipeline: &Pipeline,
        (width, height): (u32, u32),
        lookups_per_frame: f64,
    ) -> FloorTableCost {
        let roi = *pipeline.roi();
        let table = pipeline.floor_table();
        let projection = config.camera_projection(width, height);
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let points: Vec<(f64, f64)> = (0..Self::POINTS)
            .map(|_| (next() * roi.width as f64, next() * roi.height as f64))
            .collect();
        let time = |f: &dyn Fn(f64, f64) -> Option<(f64, f64)>| {
            let t0 = Instant::now();
            for _ in 0..Self::ROUNDS {
                for &(x, y) in &points {
                    black_box(f(black_box(x), black_box(y)));
                }
            }
            t0.elapsed().as_nanos() as f64 / (Self::ROUNDS * Self::POINTS) as f64
        };
        let lookup_ns = time(&|x, y| table.ground(x, y));
        let projection_ns = time(&|x, y| {
            let (u, v) = roi.frame_point(x, y);
            projection.pixel_to_ground(u, v)
        });
        FloorTableCost {
            lookups_per_frame,
            lookup_ns,
            projection_ns,
        }
    }

    /// The table's time per frame over the pipeline's median.
    pub fn share_of(&self, pipeline: &Summary) -> f64 {
        self.lookups_per_frame * self.lookup_ns / pipeline.median_ns.max(1) as f64
    }
}

/// The cold-frame half of a [`BenchReport`].
#[derive(Clone, Copy, Debug)]
pub struct ColdReport {
    /// The ROI stage, the one that reads the frame.
    pub roi: Summary,
    pub pipeline: Summary,
    pub floor: Summary,
}

impl ColdReport {
    /// Median pipeline time over median floor time, frames cold.
    pub fn floor_ratio(&self) -> f64 {
        ratio(&self.pipeline, &self.floor)
    }
}

/// Median pipeline time over median floor time.
fn ratio(pipeline: &Summary, floor: &Summary) -> f64 {
    pipeline.median_ns as f64 / floor.median_ns.max(1) as f64
}

impl BenchReport {
    /// Median pipeline time over median floor time, frames in cache.
    pub fn floor_ratio(&self) -> f64 {
        ratio(&self.pipeline, &self.floor)
    }

    pub fn json(&self) -> serde_json::Value {
        let stages: serde_json::Map<String, serde_json::Value> = self
            .stages
            .iter()
            .map(|(s, sum)| (s.name().to_string(), sum.json()))
            .collect();
        serde_json::json!({
            "frames": self.frames,
            "width": self.width,
            "height": self.height,
            "pixel_format": self.format.config_name(),
            "roi": [self.roi_width, self.roi_height],
            "stages": stages,
            "pipeline": self.pipeline.json(),
            "memory_floor": self.floor.json(),
            "reread_after_pipeline": self.reread.json(),
            "pipeline_over_floor": self.floor_ratio(),
            "cold": self.cold.map(|c| serde_json::json!({
                "roi": c.roi.json(),
                "pipeline": c.pipeline.json(),
                "memory_floor": c.floor.json(),
                "pipeline_over_floor": c.floor_ratio(),
            })),
            "frames_with_lines": self.found,
            "floor_table": {
                "lookups_per_frame": self.floor_table.lookups_per_frame,
                "lookup_ns": self.floor_table.lookup_ns,
                "projection_ns": self.floor_table.projection_ns,
                "share_of_pipeline": self.floor_table.share_of(&self.pipeline),
            },
        })
    }

    pub fn table(&self) -> String {
        let us = |ns: u64| ns as f64 / 1000.0;
        let mut s = format!(
            "{} frames of {}x{} {}, ROI {}x{} (median / p99 / max, us per frame)\n",
            self.frames, self.width, self.height, self.format, self.roi_width, self.roi_height
        );
        let mut row = |name: &str, m: &Summary| {
            s.push_str(&format!(
                "  {name:<12} {:>9.1} {:>9.1} {:>9.1}\n",
                us(m.median_ns),
                us(m.p99_ns),
                us(m.max_ns)
            ));
        };
        for (stage, m) in &self.stages {
            row(stage.name(), m);
        }
        row("pipeline", &self.pipeline);
        row("memory floor", &self.floor);
        row("re-read", &self.reread);
        if let Some(cold) = &self.cold {
            row("roi-cold", &cold.roi);
            row("pipeline-cold", &cold.pipeline);
            row("floor-cold", &cold.floor);
        }
        s.push_str(&format!(
            "  pipeline / floor = {:.1}x (median, frames in cache)",
            self.floor_ratio()
        ));
        match self.cold.map(|c| c.floor_ratio()) {
            Some(r) => s.push_str(&format!(", {r:.1}x (frames cold, as from DMA)\n")),
            None => s.push_str(", cold frames not measured on this CPU\n"),
        }
        s.push_str(&format!(
            "  lines found in {} of {} frames\n",
            self.found, self.frames
        ));
        let t = &self.floor_table;
        s.push_str(&format!(
            "  floor table: {:.0} lookups per frame, {:.1} ns each (projecting through the camera: \
             {:.1} ns, {:.1}x), {:.1} us per frame = {:.2} % of the pipeline\n",
            t.lookups_per_frame,
            t.lookup_ns,
            t.projection_ns,
            t.projection_ns / t.lookup_ns.max(1e-3),
            t.lookups_per_frame * t.lookup_ns / 1000.0,
            100.0 * t.share_of(&self.pipeline)
        ));
        s
    }
}

/// Run the benchmark: `count` timed frames after 20 warm-up frames.
pub fn measure(
    config: &Config,
    frames: &[(&[u8], u32, u32, PixelFormat)],
    count: usize,
) -> anyhow::Result<BenchReport> {
    let (_, width, height, format) = frames[0];
    let mut pipeline = Pipeline::for_frame(config, width, height, format)?;
    let roi = *pipeline.roi();
    let stride = format.min_stride(width);
    let frame_at = |i: usize| -> anyhow::Result<Frame<'_>> {
        let (data, w, h, f) = frames[i % frames.len()];
        Ok(Frame::new(data, w, h, stride, f, i as u64, 0)?)
    };
    let mut timer = ClockTimer {
        last: Instant::now(),
        ns: [0; 6],
    };
    for i in 0..20 {
        pipeline.process_timed(&frame_at(i)?, 0, &mut timer)?;
    }
    let count = count.max(1);
    let mut per_stage: Vec<Vec<u64>> = vec![Vec::with_capacity(count); Stage::ALL.len()];
    let mut total = Vec::with_capacity(count);
    let mut floor = Vec::with_capacity(count);
    let mut reread = Vec::with_capacity(count);
    let mut found = 0;
    let lookups_before = pipeline.floor_table().lookups();
    let roi_bytes = roi.top_row as usize * stride..height as usize * stride;
    let copies: Vec<Vec<u8>> = frames
        .iter()
        .map(|f| f.0[roi_bytes.clone()].to_vec())
        .collect();
    for i in 0..count {
        let frame = frame_at(i)?;
        let t0 = Instant::now();
        let est = pipeline.process_timed(&frame, 0, &mut timer)?;
        total.push(t0.elapsed().as_nanos() as u64);
        found += est.found.any() as usize;
        for (s, v) in per_stage.iter_mut().zip(timer.ns) {
            s.push(v);
        }
        floor.push(read_once_ns(&copies[i % copies.len()]));
        reread.push(read_once_ns(&frame.data()[roi_bytes.clone()]));
    }
    let lookups_per_frame =
        (pipeline.floor_table().lookups() - lookups_before) as f64 / count as f64;
    // The cold runs come after all the warm ones, not between them: lines flushed and read
    // again do not come back to the last-level cache the way lines evicted from L2 do, and the
    // flushes themselves disturb the caches, so interleaving made the warm runs partly cold
    // (floor 46 -> 66 µs, Hough 86 -> 92 µs in one interleaved A/B). Their sample vectors are
    // made here too: made before the floor's copies, they moved the copies on the heap, and
    // the cached floor read 22-24 instead of 16-18 µs with the pipeline unchanged. The cached
    // floor depends on where its bytes lie (here, on the VM's share of the last-level cache);
    // this layout gives the lowest, i.e. the strictest ratio.
    let mut cold_total = Vec::with_capacity(count);
    let mut cold_floor = Vec::with_capacity(count);
    let mut cold_roi = Vec::with_capacity(count);
    for i in 0..count {
        let frame = frame_at(i)?;
        let copy = &copies[i % copies.len()];
        if !(evict(frame.data()) && evict(copy)) {
            break;
        }
        let t0 = Instant::now();
        black_box(pipeline.process_timed(&frame, 0, &mut timer)?);
        cold_total.push(t0.elapsed().as_nanos() as u64);
        cold_roi.push(timer.ns[Stage::Roi as usize]);
        cold_floor.push(read_once_ns(copy));
    }
    Ok(BenchReport {
        frames: count,
        width,
        height,
        format,
        roi_width: roi.width,
        roi_height: roi.height,
        stages: Stage::ALL
            .iter()
            .zip(per_stage.iter_mut())
            .map(|(&s, v)| (s, Summary::of(v)))
            .collect(),
        pipeline: Summary::of(&mut total),
        floor: Summary::of(&mut floor),
        reread: Summary::of(&mut reread),
        cold: (!cold_total.is_empty()).then(|| ColdReport {
            roi: Summary::of(&mut cold_roi),
            pipeline: Summary::of(&mut cold_total),
            floor: Summary::of(&mut cold_floor),
        }),
        found,
        floor_table: FloorTableCost::measure(config, &pipeline, (width, height), lookups_per_frame),
    })
}

/// Flush `bytes` out of every level of the CPU's caches (written back, then invalidated), so
/// that the next read comes from DRAM, as the first read of a frame the camera wrote by DMA
/// does. Returns false where it is not implemented (the cold measurement is then skipped).
/// Not for the control loop: it only models a cost.
fn evict(bytes: &[u8]) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_clflush, _mm_mfence};
        // 64 B: the line of every x86-64 CPU so far (a longer one would only be flushed twice).
        for line in line_starts(bytes, 64) {
            // SAFETY: `line` lies in a cache line holding part of `bytes`, so in a mapped page;
            // CLFLUSH (SSE2, part of x86-64) writes the line back and invalidates it without
            // changing its contents.
            unsafe { _mm_clflush(line) };
        }
        // SAFETY: a fence has no operands.
        unsafe { _mm_mfence() };
        true
    }
    #[cfg(target_arch = "aarch64")]
    {
        let ctr: u64;
        // SAFETY: CTR_EL0 is readable at EL0 under Linux (trapped and emulated if need be).
        unsafe { std::arch::asm!("mrs {}, ctr_el0", out(reg) ctr, options(nomem, nostack)) };
        // DminLine: the smallest data cache line, so that stepping by it misses none.
        for line in line_starts(bytes, 4 << ((ctr >> 16) & 0xf)) {
            // SAFETY: as on x86-64; DC CIVAC (allowed at EL0 under Linux) cleans and
            // invalidates the line to the point of coherency, contents unchanged.
            unsafe { std::arch::asm!("dc civac, {}", in(reg) line, options(nostack)) };
        }
        // SAFETY: a barrier has no operands.
        unsafe { std::arch::asm!("dsb sy", options(nostack)) };
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        let _ = bytes;
        false
    }
}

/// The start of every `line`-byte cache line (`line` a power of two) holding part of `bytes`:
/// from the line of the first byte, so that the last byte's line is not missed when `bytes`
/// does not start on a line.
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code, reason = "only evict and its test use it")
)]
fn line_starts(bytes: &[u8], line: usize) -> impl Iterator<Item = *const u8> {
    let ptr = bytes.as_ptr();
    let first = ptr.addr() & !(line - 1);
    let end = if bytes.is_empty() {
        first
    } else {
        ptr.addr() + bytes.len()
    };
    (first..end).step_by(line).map(move |a| ptr.with_addr(a))
}

/// Time to read `bytes` once, a word-wise sum (vectorised) \[ns\].
fn read_once_ns(bytes: &[u8]) -> u64 {
    let t0 = Instant::now();
    let sum = bytes.chunks_exact(8).fold(0u64, |acc, c| {
        acc.wrapping_add(u64::from_le_bytes(c.try_into().unwrap()))
    });
    black_box(sum);
    t0.elapsed().as_nanos() as u64
}

/// The `bench` command.
pub fn run(opts: &BenchOptions) -> anyhow::Result<()> {
    let config = Config::load_or_default(opts.config.as_deref())?;
    let owned: Vec<OwnedFrame> = match &opts.frames_dir {
        Some(dir) => png_frames(dir)?,
        None => {
            let rendered = rendered_frames(&config);
            if let Some(dir) = &opts.save_frames {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create {}", dir.display()))?;
                for (i, (f, rgb)) in rendered.iter().enumerate() {
                    crate::vision::inspect::Canvas::new(
                        f.width as usize,
                        f.height as usize,
                        rgb.clone(),
                    )
                    .save(&dir.join(format!("frame-{i:03}.png")))?;
                }
            }
            rendered.into_iter().map(|(f, _)| f).collect()
        }
    };
    let frames: Vec<(&[u8], u32, u32, PixelFormat)> = owned
        .iter()
        .map(|f| (f.data.as_slice(), f.width, f.height, f.format))
        .collect();
    let report = measure(&config, &frames, opts.frames_count)?;
    if opts.json {
        println!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summaries_pick_the_right_ranks() {
        let mut v: Vec<u64> = (1..=100).rev().collect();
        let s = Summary::of(&mut v);
        assert_eq!((s.median_ns, s.p99_ns, s.max_ns), (51, 99, 100));
    }

    #[test]
    fn line_starts_cover_every_line_of_unaligned_bytes() {
        let buf = [0u8; 512];
        let base = buf.as_ptr() as usize;
        for (offset, len) in [(60, 70), (0, 64), (1, 1), (63, 2), (5, 0)] {
            let bytes = &buf[offset..offset + len];
            let starts: Vec<usize> = line_starts(bytes, 64).map(|p| p as usize).collect();
            let lines = |a: usize| a & !63;
            let want: Vec<usize> =
                (base + offset..base + offset + len)
                    .map(lines)
                    .fold(Vec::new(), |mut v, l| {
                        if v.last() != Some(&l) {
                            v.push(l);
                        }
                        v
                    });
            assert_eq!(starts, want, "offset {offset}, len {len}");
        }
    }

    #[test]
    fn a_short_run_reports_every_stage_and_finds_lines() {
        let config = Config::default();
        let rendered = rendered_frames(&config);
        let frames: Vec<_> = rendered
            .iter()
            .map(|(f, _)| (f.data.as_slice(), f.width, f.height, f.format))
            .collect();
        let report = measure(&config, &frames, 9).unwrap();
        assert_eq!(report.stages.len(), 6);
        assert_eq!(report.found, 9, "every rendered frame shows a lane");
        assert!(report.pipeline.max_ns >= report.pipeline.median_ns);
        let json = report.json();
        assert!(json["stages"]["canny"]["median_ns"].is_u64());
        if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
            let cold = report.cold.expect("cold frames are measured on this CPU");
            assert!(cold.pipeline.median_ns > 0 && cold.floor.median_ns > 0);
            assert!(json["cold"]["pipeline_over_floor"].is_f64());
        }
        assert_eq!(json["roi"], serde_json::json!([320, 120]));
    }
}
