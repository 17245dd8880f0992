//! `ducklane export` end to end: logs made here with the real `Recorder`, exported by the
//! binary, and the PNGs and CSV read back.

mod common;

use std::path::{Path, PathBuf};

use ducklane::hal::{PixelFormat, WheelDuty};
use ducklane::lane::{LaneEstimate, LinesFound, StopLine};
use ducklane::record::{CycleLog, LogCounters, LoggedFrame, Recorder, RecorderOptions};
use ducklane::vision::inspect::read_png_rgb;
use ducklane::vision::roi::ycbcr_limited_to_rgb;

/// The estimate of cycle `i`: none for cycle 1; no curvature, no paper angle and no stop line
/// for cycle 2.
fn estimate(i: u64) -> Option<LaneEstimate> {
    (i != 1).then(|| LaneEstimate {
        heading_rad: 0.01 * i as f32,
        offset_m: -0.003 * i as f32,
        curvature_per_m: (i != 2).then_some(0.5),
        paper_angle_rad: (i != 2).then_some(-0.125 * i as f32),
        confidence: 0.75,
        std: Default::default(),
        found: LinesFound {
            yellow: i != 2,
            white: true,
        },
        stop_line: (i != 2).then_some(StopLine {
            distance_m: 0.25,
            heading_rad: Some(-0.0625),
            road_end_m: None,
        }),
        frame_seq: 100 + i,
        frame_timestamp_ns: i * 1_000_000,
        frame_age_ns: 2_000_000,
    })
}

fn command(i: u64) -> WheelDuty {
    WheelDuty::new(0.25 + 0.01 * i as f32, -0.5)
}

/// Write a log of `pixels.len()` cycles of `w`x`h` `format` frames; cycle `no_frame` (1-based)
/// has no new frame, as `dir/run.dlog`. Returns the path.
fn make_log(
    dir: &Path,
    format: PixelFormat,
    (w, h): (u32, u32),
    pixels: &[Vec<u8>],
    no_frame: u64,
    keep_every_nth_frame: u32,
) -> PathBuf {
    let path = dir.join("run.dlog");
    let mut rec = Recorder::create(
        &path,
        "",
        RecorderOptions {
            slots: 64,
            max_frame_bytes: pixels[0].len(),
            keep_every_nth_frame,
        },
    )
    .unwrap();
    for (k, px) in pixels.iter().enumerate() {
        let i = k as u64 + 1;
        rec.record(&CycleLog {
            cycle: i,
            now_ns: i * 33_333_333,
            frame: (i != no_frame).then_some(LoggedFrame {
                sequence: 100 + i,
                timestamp_ns: i * 1_000_000,
                width: w,
                height: h,
                format,
                pixels: px,
            }),
            estimate: estimate(i),
            command: command(i),
            counters: LogCounters::default(),
        });
    }
    let stats = rec.finish().unwrap();
    assert_eq!(stats.records_dropped, 0);
    path
}

/// Six cycles of 8x4 RGB24, each frame a distinct pattern; cycle 3 has no frame.
fn rgb_log(dir: &Path) -> (PathBuf, Vec<Vec<u8>>) {
    let pixels: Vec<Vec<u8>> = (0..6u8)
        .map(|k| {
            (0..8 * 4 * 3)
                .map(|j| (j as u8).wrapping_mul(7) ^ k)
                .collect()
        })
        .collect();
    (
        make_log(dir, PixelFormat::Rgb24, (8, 4), &pixels, 3, 1),
        pixels,
    )
}

fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let mut cmd = common::ducklane();
    cmd.arg("export").args(args);
    common::finish(cmd, Vec::new())
}

fn export(log: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![log.as_os_str(), "--out".as_ref(), out.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let o = run(&args);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn pngs(out: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(out.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

fn csv(out: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(out.join("labels.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn f32_field(s: &str) -> f32 {
    s.parse().unwrap()
}

#[test]
fn an_rgb_log_exports_every_frame_with_its_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, pixels) = rgb_log(tmp.path());
    let out = tmp.path().join("out");
    export(&log, &out, &[]);
    assert_eq!(
        pngs(&out),
        [
            "000001.png",
            "000002.png",
            "000004.png",
            "000005.png",
            "000006.png"
        ]
    );
    for (cycle, name) in [(1usize, "000001.png"), (6, "000006.png")] {
        let (w, h, rgb) = read_png_rgb(&out.join("frames").join(name)).unwrap();
        assert_eq!((w, h), (8, 4));
        assert_eq!(rgb, pixels[cycle - 1], "{name}: RGB24 is exported as is");
    }
    let rows = csv(&out);
    assert_eq!(rows[0].join(","), ducklane::record::export::CSV_HEADER);
    assert_eq!(rows.len(), 1 + 5);
    assert!(rows.iter().all(|r| r.len() == 16));
    // Cycle 1: no estimate, every estimate field empty.
    let r = &rows[1];
    assert_eq!(
        r[..5],
        ["frames/000001.png", "1", "33333333", "101", "1000000"]
    );
    assert!(r[5..14].iter().all(String::is_empty), "{r:?}");
    assert_eq!(f32_field(&r[14]), command(1).left);
    assert_eq!(f32_field(&r[15]), -0.5);
    // Cycle 2: an estimate without curvature or paper angle, yellow not found.
    let r = &rows[2];
    let e = estimate(2).unwrap();
    assert_eq!(r[1], "2");
    assert_eq!(f32_field(&r[5]), e.heading_rad);
    assert_eq!(f32_field(&r[6]), e.offset_m);
    assert_eq!((r[7].as_str(), r[8].as_str()), ("", ""));
    assert_eq!(f32_field(&r[9]), 0.75);
    assert_eq!((r[10].as_str(), r[11].as_str()), ("0", "1"));
    assert!(r[12..14].iter().all(String::is_empty), "{r:?}");
    // Cycle 4 (cycle 3 had no frame, so no row): every field present.
    let r = &rows[3];
    let e = estimate(4).unwrap();
    assert_eq!(
        r[..5],
        ["frames/000004.png", "4", "133333332", "104", "4000000"]
    );
    assert_eq!(f32_field(&r[7]), 0.5);
    assert_eq!(f32_field(&r[8]), e.paper_angle_rad.unwrap());
    assert_eq!((r[10].as_str(), r[11].as_str()), ("1", "1"));
    let [stop, heading] = [12, 13].map(|i| f32_field(&r[i]));
    assert_eq!((stop, heading), (0.25, -0.0625));
    assert_eq!(f32_field(&r[14]), command(4).left);
}

#[test]
fn the_readme_shows_the_labels_header_export_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, _) = rgb_log(tmp.path());
    let out = tmp.path().join("out");
    export(&log, &out, &[]);
    let labels = std::fs::read_to_string(out.join("labels.csv")).unwrap();
    let header = labels.lines().next().unwrap();
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    assert!(
        readme.lines().any(|l| l == header),
        "README.md's labels.csv header is not `{header}`"
    );
}

#[test]
fn size_scales_and_every_keeps_every_nth_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, _) = rgb_log(tmp.path());
    let out = tmp.path().join("out");
    let o = export(&log, &out, &["--size", "4x2", "--every", "2"]);
    // Frames with pixels: cycles 1, 2, 4, 5, 6; every second from the first: 1, 4, 6.
    assert_eq!(pngs(&out), ["000001.png", "000004.png", "000006.png"]);
    for name in pngs(&out) {
        let (w, h, _) = read_png_rgb(&out.join("frames").join(name)).unwrap();
        assert_eq!((w, h), (4, 2));
    }
    let cycles: Vec<String> = csv(&out)[1..].iter().map(|r| r[1].clone()).collect();
    assert_eq!(cycles, ["1", "4", "6"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 frames skipped by --every 2"));
}

#[test]
fn a_yuyv_log_is_converted_by_the_vision_converter() {
    // 8x4 YUYV: each pair (Y0 Cb Y1 Cr) distinct per column pair and row.
    let px: Vec<u8> = (0..4u8)
        .flat_map(|y| {
            (0..4u8).flat_map(move |p| [40 + 20 * p, 90 + 10 * y, 150 + 15 * p, 160 - 10 * y])
        })
        .collect();
    let tmp = tempfile::tempdir().unwrap();
    let log = make_log(
        tmp.path(),
        PixelFormat::Yuyv,
        (8, 4),
        &[px.clone(), px.clone()],
        0,
        1,
    );
    let out = tmp.path().join("out");
    export(&log, &out, &[]);
    assert_eq!(pngs(&out), ["000001.png", "000002.png"]);
    let (w, h, rgb) = read_png_rgb(&out.join("frames/000002.png")).unwrap();
    assert_eq!((w, h), (8, 4));
    for (y, x) in [(0usize, 0usize), (1, 3), (3, 6), (2, 7)] {
        let pair = &px[y * 16 + (x & !1) * 2..][..4];
        let luma = px[y * 16 + x * 2];
        assert_eq!(
            rgb[(y * 8 + x) * 3..][..3],
            ycbcr_limited_to_rgb(luma, pair[1], pair[3]),
            "pixel ({x}, {y})"
        );
    }
}

#[test]
fn decimated_frames_are_counted_and_not_exported() {
    let px = vec![9u8; 4 * 2];
    let tmp = tempfile::tempdir().unwrap();
    let log = make_log(tmp.path(), PixelFormat::Grey, (4, 2), &vec![px; 5], 0, 2);
    let out = tmp.path().join("out");
    let o = export(&log, &out, &[]);
    assert_eq!(pngs(&out), ["000001.png", "000003.png", "000005.png"]);
    let (_, _, rgb) = read_png_rgb(&out.join("frames/000003.png")).unwrap();
    assert!(rgb.iter().all(|&v| v == 9), "grey is replicated to RGB");
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 frames were logged without pixels"));
}

#[test]
fn a_log_cut_short_exports_up_to_its_last_whole_record_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, _) = rgb_log(tmp.path());
    let full = std::fs::read(&log).unwrap();
    std::fs::write(&log, &full[..full.len() - 10]).unwrap();
    let out = tmp.path().join("out");
    let o = export(&log, &out, &[]);
    assert_eq!(
        pngs(&out),
        ["000001.png", "000002.png", "000004.png", "000005.png"]
    );
    assert_eq!(csv(&out).len(), 1 + 4);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("cut short") && stdout.contains("after 5 whole records"),
        "{stdout}"
    );
}

#[test]
fn a_file_that_is_not_a_log_is_an_input_error_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let bogus = tmp.path().join("bogus.dlog");
    std::fs::write(&bogus, b"PNG and other things, not a log").unwrap();
    let out = tmp.path().join("out");
    let o = run(&[bogus.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(ducklane::exit::INPUT));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains(&*bogus.to_string_lossy()) && stderr.contains("not a ducklane log"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing is created for a bad input");
    let missing = tmp.path().join("missing.dlog");
    let o = run(&[missing.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(ducklane::exit::INPUT));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&*missing.to_string_lossy()));
}

#[test]
fn bad_sizes_and_unwritable_outputs_are_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, _) = rgb_log(tmp.path());
    let out = tmp.path().join("out");
    for bad in ["0x0", "abc", "4097x100", "160"] {
        let o = run(&[
            log.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--size".as_ref(),
            bad.as_ref(),
        ]);
        assert_eq!(o.status.code(), Some(ducklane::exit::USAGE), "{bad}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(
            stderr.contains("WxH") && stderr.contains(bad),
            "{bad}: {stderr}"
        );
    }
    // An output directory under a regular file cannot be created.
    let under_file = log.join("dataset");
    let o = run(&[log.as_os_str(), "--out".as_ref(), under_file.as_os_str()]);
    assert_eq!(o.status.code(), Some(ducklane::exit::USAGE));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("cannot create the output directory")
            && stderr.contains(&*under_file.to_string_lossy()),
        "{stderr}"
    );
    assert!(!out.exists());
}
