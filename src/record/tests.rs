//! Writer and reader together: round trips, decimation, truncation, drops.

use std::path::PathBuf;

use super::*;
use crate::hal::{PixelFormat, WheelDuty};

/// A log path in a fresh temporary directory, removed with the returned guard (on panics too).
fn temp_log(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.dlog"));
    (dir, path)
}

fn cycle(i: u64, pixels: &[u8]) -> CycleLog<'_> {
    CycleLog {
        cycle: i,
        now_ns: i * 33_333_333,
        frame: Some(LoggedFrame {
            sequence: i,
            timestamp_ns: i * 33_333_333 - 5_000_000,
            width: 4,
            height: 2,
            format: PixelFormat::Grey,
            pixels,
        }),
        estimate: None,
        command: WheelDuty::new(0.1 * i as f32, -0.1),
        counters: LogCounters::default(),
    }
}

fn options(slots: usize, nth: u32) -> RecorderOptions {
    RecorderOptions {
        slots,
        max_frame_bytes: 8,
        keep_every_nth_frame: nth,
    }
}

#[test]
fn a_recorded_run_reads_back_identically_with_its_config_text() {
    let (_dir, path) = temp_log("roundtrip");
    let pixels: Vec<[u8; 8]> = (0..20u8).map(|i| [i; 8]).collect();
    let mut rec = Recorder::create(&path, "[control]\nmode = \"paper\"\n", options(64, 1)).unwrap();
    for (i, p) in pixels.iter().enumerate() {
        rec.record(&cycle(i as u64 + 1, p));
    }
    let stats = rec.finish().unwrap();
    assert_eq!((stats.records_written, stats.records_dropped), (20, 0));
    let mut r = LogReader::open(&path).unwrap();
    assert_eq!(r.config_text(), "[control]\nmode = \"paper\"\n");
    let mut n = 0;
    while let Some(c) = r.next_cycle().unwrap() {
        assert_eq!(c, cycle(n + 1, &pixels[n as usize]));
        n += 1;
    }
    assert_eq!(n, 20);
    assert_eq!(r.truncated(), None);
    assert_eq!(r.offset(), std::fs::metadata(&path).unwrap().len());
}

#[test]
fn decimation_keeps_metadata_of_every_frame_and_pixels_of_every_nth() {
    let (_dir, path) = temp_log("decimate");
    let px = [7u8; 8];
    let mut rec = Recorder::create(&path, "", options(64, 3)).unwrap();
    for i in 1..=9 {
        rec.record(&cycle(i, &px));
    }
    rec.finish().unwrap();
    let mut r = LogReader::open(&path).unwrap();
    let mut kept = Vec::new();
    while let Some(c) = r.next_cycle().unwrap() {
        let f = c.frame.unwrap();
        kept.push(!f.pixels.is_empty());
    }
    assert_eq!(
        kept,
        [true, false, false, true, false, false, true, false, false]
    );
}

/// Write a log of five one-frame records to `path`: (its bytes, header length, record length).
fn five_record_log(path: &std::path::Path) -> (Vec<u8>, usize, usize) {
    let px = [1u8; 8];
    let mut rec = Recorder::create(path, "", options(64, 1)).unwrap();
    for i in 1..=5 {
        rec.record(&cycle(i, &px));
    }
    rec.finish().unwrap();
    let full = std::fs::read(path).unwrap();
    let mut body = Vec::new();
    super::format::encode_cycle(&cycle(1, &px), &mut body);
    let record_len = 8 + body.len();
    let header_len = full.len() - 5 * record_len;
    (full, header_len, record_len)
}

#[test]
fn a_log_cut_short_reads_up_to_its_last_whole_record() {
    let (_dir, path) = temp_log("cut");
    let (full, header_len, record_len) = five_record_log(&path);
    for cut in [
        full.len() - 1,
        full.len() - record_len + 3,
        header_len + record_len + 5,
    ] {
        std::fs::write(&path, &full[..cut]).unwrap();
        let mut r = LogReader::open(&path).unwrap();
        let mut n = 0;
        while r.next_cycle().unwrap().is_some() {
            n += 1;
        }
        let whole = ((cut - header_len) / record_len) as u64;
        assert_eq!(n, whole, "cut at {cut}");
        assert_eq!(
            r.truncated(),
            Some(Truncation {
                offset: (header_len + whole as usize * record_len) as u64,
                records: whole
            })
        );
    }
    // A flipped bit inside the last record ends the log there too (CRC), as does a tail of
    // zero-filled blocks (what a file system may leave after power loss).
    let mut flipped = full.clone();
    flipped[header_len + 4 * record_len + 20] ^= 0x40;
    let mut zero_tail = full[..header_len + 2 * record_len].to_vec();
    zero_tail.extend(std::iter::repeat_n(0u8, 3 * record_len + 100));
    for (what, bytes, whole) in [("flipped", &flipped, 4), ("zero tail", &zero_tail, 2)] {
        std::fs::write(&path, bytes).unwrap();
        let mut r = LogReader::open(&path).unwrap();
        let mut n = 0;
        while r.next_cycle().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(
            (n, r.truncated().unwrap().records),
            (whole, whole),
            "{what}"
        );
    }
}

#[test]
fn damage_in_the_middle_of_a_log_is_an_error_naming_its_byte_offset() {
    let (_dir, path) = temp_log("corrupt");
    let (full, header_len, record_len) = five_record_log(&path);
    let second = header_len + record_len;
    let mut flipped = full.clone();
    flipped[second + 20] ^= 0x40;
    let mut huge = full.clone();
    huge[second..second + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    for (bytes, what) in [(flipped, "CRC mismatch"), (huge, "length 4294967295")] {
        std::fs::write(&path, &bytes).unwrap();
        let mut r = LogReader::open(&path).unwrap();
        assert!(r.next_cycle().unwrap().is_some());
        let err = r.next_cycle().unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, LogError::Corrupt { index: 1, .. }), "{text}");
        assert!(
            text.contains(&format!("at byte {second}")) && text.contains(what),
            "{text}"
        );
    }
    // A header claiming an absurd configuration text is refused before any allocation.
    let mut header = full[..16].to_vec();
    header[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&path, &header).unwrap();
    let err = LogReader::open(&path).err().expect("refused");
    assert!(err.to_string().contains("4294967295 bytes"), "{err}");
}

#[test]
fn when_no_slot_is_free_records_are_dropped_and_counted_not_blocked_on() {
    let (_dir, path) = temp_log("drops");
    let px = [1u8; 8];
    // One slot: recording faster than a thread can write must drop some (and never block).
    let mut rec = Recorder::create(&path, "", options(1, 1)).unwrap();
    for i in 1..=2000 {
        rec.record(&cycle(i, &px));
    }
    let dropped_before_finish = rec.dropped();
    let stats = rec.finish().unwrap();
    assert_eq!(stats.records_written + stats.records_dropped, 2000);
    assert_eq!(stats.records_dropped, dropped_before_finish);
    // The last record written carries the drop count as it was when it was queued.
    let mut r = LogReader::open(&path).unwrap();
    let mut last_counter = 0;
    let mut n = 0;
    while let Some(c) = r.next_cycle().unwrap() {
        assert!(c.counters.log_records_dropped >= last_counter);
        last_counter = c.counters.log_records_dropped;
        n += 1;
    }
    assert_eq!(n, stats.records_written);
}

#[test]
fn not_a_log_and_wrong_version_are_clear_errors() {
    let (_dir, path) = temp_log("notalog");
    std::fs::write(&path, b"hello, this is not a log").unwrap();
    let e = LogReader::open(&path).err().unwrap().to_string();
    assert!(
        e.ends_with("not a ducklane log (magic \"hello, t\")"),
        "{e}"
    );
    let mut v1 = b"DUCKLOG\0".to_vec();
    v1.extend(1u32.to_le_bytes());
    v1.extend(0u32.to_le_bytes());
    std::fs::write(&path, &v1).unwrap();
    let e = LogReader::open(&path).err().unwrap().to_string();
    assert!(
        e.ends_with("log format version 1; this ducklane reads versions 2 to 4"),
        "{e}"
    );
}

#[test]
fn a_version_2_log_reads_with_no_stop_line() {
    let estimate = crate::lane::LaneEstimate {
        offset_m: 0.02,
        stop_line: Some(crate::lane::StopLine {
            distance_m: 0.3,
            heading_rad: Some(0.1),
            road_end_m: None,
        }),
        ..Default::default()
    };
    let c = CycleLog {
        frame: None,
        estimate: Some(estimate),
        ..cycle(1, &[])
    };
    let mut body = Vec::new();
    format::encode_cycle(&c, &mut body);
    // Version 2's estimate has no stop line: the 9th and 10th f32 after kind, cycle, now, the
    // absent frame's byte and the estimate's byte.
    let at = 1 + 16 + 1 + 1 + 8 * 4;
    assert_eq!(body[at..at + 4], 0.3f32.to_le_bytes());
    body.drain(at..at + 8);
    let mut log = b"DUCKLOG\0".to_vec();
    log.extend(2u32.to_le_bytes());
    log.extend(0u32.to_le_bytes());
    log.extend((body.len() as u32).to_le_bytes());
    log.extend(crc32fast::hash(&body).to_le_bytes());
    log.extend(&body);
    let (_dir, path) = temp_log("version2");
    std::fs::write(&path, &log).unwrap();
    let mut r = LogReader::open(&path).unwrap();
    let read = r.next_cycle().unwrap().unwrap();
    let expected = crate::lane::LaneEstimate {
        stop_line: None,
        ..estimate
    };
    assert_eq!(read.estimate, Some(expected));
    assert_eq!(read.command, c.command);
}

#[test]
fn settings_records_read_back_in_place_and_cycles_skip_them() {
    let (_dir, path) = temp_log("settings");
    let px = [7u8; 8];
    let mut rec = Recorder::create(&path, "", options(8, 1)).unwrap();
    rec.record(&cycle(1, &px));
    rec.record_settings(2, "[vision]\ncanny_low = 40\n");
    rec.record_hold(2, true);
    rec.record(&cycle(2, &px));
    // Longer than a record may carry: dropped and counted, never cut.
    rec.record_settings(3, &"x".repeat(format::MAX_SETTINGS_TEXT + 1));
    let stats = rec.finish().unwrap();
    assert_eq!((stats.records_written, stats.records_dropped), (4, 1));

    let mut r = LogReader::open(&path).unwrap();
    assert_eq!(r.next_record().unwrap(), Some(Record::Cycle(cycle(1, &px))));
    assert_eq!(
        r.next_record().unwrap(),
        Some(Record::Settings {
            cycle: 2,
            overlay: "[vision]\ncanny_low = 40\n"
        })
    );
    assert_eq!(
        r.next_record().unwrap(),
        Some(Record::Hold {
            cycle: 2,
            held: true
        })
    );
    assert_eq!(r.next_record().unwrap(), Some(Record::Cycle(cycle(2, &px))));
    assert_eq!(r.next_record().unwrap(), None);
    let mut r = LogReader::open(&path).unwrap();
    let mut cycles = 0;
    while r.next_cycle().unwrap().is_some() {
        cycles += 1;
    }
    assert_eq!(cycles, 2);
}

#[test]
fn a_malformed_settings_body_is_an_error_that_says_so() {
    let mut body = Vec::new();
    format::encode_settings(5, "abc", &mut body);
    assert_eq!(format::decode_settings(&body).unwrap(), (5, "abc"));
    let mut long = body.clone();
    long.push(0);
    assert!(matches!(
        format::decode_settings(&long),
        Err(format::BodyError::Trailing(1))
    ));
    let mut bad = body.clone();
    bad[13] = 0xff;
    assert!(matches!(
        format::decode_settings(&bad),
        Err(format::BodyError::SettingsText)
    ));
    let mut huge = body[..9].to_vec();
    huge.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        format::decode_settings(&huge),
        Err(format::BodyError::SettingsLength(_))
    ));
    assert!(format::decode_settings(&body[..10]).is_err());
    let mut hold = Vec::new();
    format::encode_hold(9, true, &mut hold);
    assert_eq!(format::decode_hold(&hold).unwrap(), (9, true));
    assert!(format::decode_hold(&hold[..9]).is_err());
    assert!(format::decode_settings(&hold).is_err());
}
