//! Mutation fuzzing of the parsers that read untrusted bytes: the pipe protocol's frame reader,
//! the log reader, the configuration loader, the map parser and the Duckietown calibration
//! reader. Each starts from valid
//! inputs (a seed corpus built here) and mutates them with a seeded generator (bit flips, byte
//! sets, inserts, deletes, splices, interesting integers), for `DUCKLANE_FUZZ_SECONDS` per target
//! (default 2: CI; run it for 600 to meet the ten minutes). A panic, or one input taking
//! longer than a second, fails the test and prints the input as hex.
//!
//! Each target's corpus also holds the files in `tests/fixtures/fuzz/TARGET/`: hand-made edge
//! cases and any input that once failed (save it there when a run finds one). Every file is fed
//! as it is before the mutations start, so they are regression tests on every run.

use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::time::{Duration, Instant};

use ducklane::config::{Config, DEFAULT_TOML};
use ducklane::hal::PixelFormat;
use ducklane::lockstep::pipe::protocol::{FrameHeader, FrameReader};
use ducklane::record::{LogReader, Recorder, RecorderOptions};
use ducklane::sim::world::{Map, SplitMix64};

fn budget() -> Duration {
    let s = std::env::var("DUCKLANE_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(2.0);
    Duration::from_secs_f64(s)
}

/// One mutation of `input` (never empty unless the input is), drawn from `rng`.
fn mutate(input: &[u8], corpus: &[Vec<u8>], rng: &mut SplitMix64) -> Vec<u8> {
    let mut v = input.to_vec();
    let rounds = 1 + rng.next_u64() % 4;
    for _ in 0..rounds {
        let n = v.len().max(1);
        let at = (rng.next_u64() as usize) % n;
        match rng.next_u64() % 7 {
            0 if !v.is_empty() => v[at] ^= 1 << (rng.next_u64() % 8),
            1 if !v.is_empty() => v[at] = rng.next_u64() as u8,
            2 => v.insert(at.min(v.len()), rng.next_u64() as u8),
            3 if !v.is_empty() => {
                let len = (1 + rng.next_u64() as usize % 16).min(v.len() - at);
                v.drain(at..at + len);
            }
            4 if at + 4 <= v.len() => {
                let word: u32 = match rng.next_u64() % 5 {
                    0 => 0,
                    1 => u32::MAX,
                    2 => 0x7FFF_FFFF,
                    3 => 4097,
                    _ => rng.next_u64() as u32,
                };
                v[at..at + 4].copy_from_slice(&word.to_le_bytes());
            }
            5 => {
                let other = &corpus[(rng.next_u64() as usize) % corpus.len()];
                if !other.is_empty() {
                    let from = (rng.next_u64() as usize) % other.len();
                    let len = (rng.next_u64() as usize % 64).min(other.len() - from);
                    let at = at.min(v.len());
                    v.splice(at..at, other[from..from + len].iter().copied());
                }
            }
            _ => v.truncate(at),
        }
    }
    v
}

/// The files of `tests/fixtures/fuzz/<name>/`, in name order (the directory must exist).
fn corpus_files(name: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/fuzz")
        .join(name);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect()
}

/// Run `target` on one input: a panic or a second's work fails, naming `what` and the input.
fn check(what: &str, input: &[u8], target: &mut impl FnMut(&[u8])) {
    let t = Instant::now();
    let result = catch_unwind(AssertUnwindSafe(|| target(input)));
    let hex = || -> String { input.iter().take(256).map(|b| format!("{b:02x}")).collect() };
    assert!(result.is_ok(), "{what}: panicked on input {}", hex());
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "{what}: {:?} on input {}",
        t.elapsed(),
        hex()
    );
}

/// Feed the files of the target's corpus directory as they are, then mutations of them and of
/// `corpus` for the budget; panics name the input.
fn fuzz(name: &str, mut corpus: Vec<Vec<u8>>, seed: u64, mut target: impl FnMut(&[u8])) {
    let files = corpus_files(name);
    for (path, input) in &files {
        check(path, input, &mut target);
    }
    corpus.extend(files.into_iter().map(|(_, input)| input));
    let mut rng = SplitMix64::new(seed);
    let start = Instant::now();
    let mut runs = 0u64;
    while start.elapsed() < budget() || runs < 100 {
        let base = &corpus[(rng.next_u64() as usize) % corpus.len()];
        let input = mutate(base, &corpus, &mut rng);
        check(name, &input, &mut target);
        runs += 1;
    }
    println!(
        "{name}: {runs} inputs in {:.1} s",
        start.elapsed().as_secs_f64()
    );
}

#[test]
fn the_pipe_frame_reader_never_panics_or_hangs() {
    let frame = |seq: u32, t: u64, w: u16, h: u16, format: PixelFormat| {
        let len = format.min_stride(w as u32) * h as usize;
        let mut v = FrameHeader {
            sequence: seq,
            t_ns: t,
            width: w,
            height: h,
            format,
            payload_len: len as u32,
        }
        .encode()
        .to_vec();
        v.extend((0..len).map(|i| i as u8));
        v
    };
    let two = [
        frame(0, 1_000, 8, 4, PixelFormat::Grey),
        frame(1, 2_000, 8, 4, PixelFormat::Grey),
    ]
    .concat();
    let corpus = vec![
        two,
        frame(0, 5, 4, 2, PixelFormat::Rgb24),
        frame(7, 9, 4, 2, PixelFormat::Yuyv),
    ];
    fuzz("pipe", corpus, 1, |input| {
        let mut r = FrameReader::new(Cursor::new(input));
        while let Ok(Some(_)) = r.next_frame() {}
    });
}

#[test]
fn the_log_reader_never_panics_or_hangs() {
    let tmp = tempfile::tempdir().unwrap();
    let sim_log = tmp.path().join("seed.dlog");
    write_seed_log(&sim_log);
    let corpus = vec![std::fs::read(&sim_log).unwrap()];
    let path = tmp.path().join("input.dlog");
    fuzz("log", corpus, 2, |input| {
        std::fs::write(&path, input).unwrap();
        if let Ok(mut r) = LogReader::open(&path) {
            while let Ok(Some(_)) = r.next_record() {}
        }
    });
}

fn write_seed_log(path: &Path) {
    use ducklane::record::{CycleLog, LoggedFrame};
    let pixels = [3u8; 8];
    let mut rec = Recorder::create(
        path,
        "[control]\nmode = \"paper\"\n",
        RecorderOptions {
            slots: 8,
            max_frame_bytes: 8,
            keep_every_nth_frame: 1,
        },
    )
    .unwrap();
    for i in 1..=3 {
        rec.record(&CycleLog {
            cycle: i,
            now_ns: i * 1_000,
            frame: Some(LoggedFrame {
                sequence: i,
                timestamp_ns: i * 1_000 - 5,
                width: 4,
                height: 2,
                format: PixelFormat::Grey,
                pixels: &pixels,
            }),
            estimate: None,
            command: ducklane::hal::WheelDuty::new(0.1, 0.2),
            counters: Default::default(),
        });
        if i == 2 {
            rec.record_settings(i, "[vision]\ncanny_low = 40\n");
            rec.record_hold(i, true);
        }
    }
    rec.finish().unwrap();
}

#[test]
fn the_config_loader_never_panics_or_hangs() {
    let corpus = vec![
        DEFAULT_TOML.as_bytes().to_vec(),
        include_bytes!("../config/db21m.toml").to_vec(),
        include_bytes!("../config/gym.toml").to_vec(),
        include_bytes!("../config/paper.toml").to_vec(),
    ];
    fuzz("config", corpus, 3, |input| {
        if let Ok(text) = std::str::from_utf8(input) {
            let _ = Config::from_str_named(Path::new("fuzz.toml"), text);
        }
    });
}

#[test]
fn the_map_parser_never_panics_or_hangs() {
    let corpus = ducklane::sim::BUILTIN_MAPS
        .iter()
        .map(|(_, text)| text.as_bytes().to_vec())
        .collect();
    fuzz("map", corpus, 4, |input| {
        if let Ok(text) = std::str::from_utf8(input)
            && let Ok(map) = Map::parse(text)
        {
            let _ = ducklane::sim::world::LaneGraph::new(&map);
        }
    });
}

/// An input is one calibration file: its first byte picks the kind (intrinsic, extrinsic,
/// kinematics), the rest is the file; the other file of a camera is a valid one.
#[test]
fn the_calibration_reader_never_panics_or_hangs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration");
    let read = |kind: &str, robot: &str| {
        std::fs::read_to_string(dir.join(kind).join(format!("{robot}.yaml"))).unwrap()
    };
    let intrinsic = read("camera_intrinsic", "default");
    let extrinsic = read("camera_extrinsic", "default");
    let mut corpus = Vec::new();
    for (tag, kind, robots) in [
        (
            0u8,
            "camera_intrinsic",
            &["default", "anas", "backseatdriver"][..],
        ),
        (
            1,
            "camera_extrinsic",
            &["default", "anas", "backseatdriver"][..],
        ),
        (2, "kinematics", &["default", "backseatdriver"][..]),
    ] {
        for robot in robots {
            let mut input = vec![tag];
            input.extend_from_slice(read(kind, robot).as_bytes());
            corpus.push(input);
        }
    }
    let name = Path::new("fuzz.yaml");
    fuzz("calibration", corpus, 5, |input| {
        let Some((&tag, rest)) = input.split_first() else {
            return;
        };
        let Ok(text) = std::str::from_utf8(rest) else {
            return;
        };
        let _ =
            match tag % 3 {
                0 => ducklane::calibration::camera((name, text), (name, &extrinsic), 640, 480)
                    .map(drop),
                1 => ducklane::calibration::camera((name, &intrinsic), (name, text), 640, 480)
                    .map(drop),
                _ => ducklane::calibration::kinematics(name, text).map(drop),
            };
    });
}
