//! The ducklane log format, version 4 (version 3 had no settings records, version 2 no stop
//! line in the estimate; both are still read; version 1 had no standard deviations).
//!
//! A log is a file header followed by records. All integers and floats are little-endian.
//!
//! **File header**
//!
//! | bytes | field |
//! |---|---|
//! | 0..8 | magic `DUCKLOG\0` |
//! | 8..12 | u32 format version (4) |
//! | 12..16 | u32 length N of the configuration text |
//! | 16..16+N | the configuration overrides the run used (TOML, UTF-8; empty = the defaults) |
//!
//! **Record**: u32 body length L, u32 CRC-32 (IEEE) of the body, then L body bytes. A reader
//! stops at the first record whose length runs past the end of the file or whose CRC does not
//! match, so a log cut short by power loss is readable up to its last whole record.
//!
//! **Cycle body** (kind 1), one per control cycle:
//!
//! | field | encoding |
//! |---|---|
//! | kind | u8 = 1 |
//! | cycle, now_ns | u64, u64 |
//! | frame present | u8 (0 = no new frame this cycle, 1 = frame metadata follows) |
//! | frame | u64 sequence, u64 capture t_ns, u16 width, u16 height, 4-byte fourcc, u32 byte count B (0 when the log was decimated and this frame's pixels were not kept), B bytes |
//! | estimate present | u8 |
//! | estimate | f32 heading_rad, f32 offset_m, f32 curvature_per_m (NaN = none), f32 paper_angle_rad (NaN = none), f32 confidence, f32 × 3 standard deviations of offset, heading and curvature (0 = not estimated), f32 stop line distance, f32 stop line heading (NaN = none; neither in version 2), u8 found (bit 0 yellow, bit 1 white), u64 frame_seq, u64 frame_timestamp_ns, u64 frame_age_ns |
//! | command | f32 left, f32 right |
//! | counters | u64 × [`COUNTERS`]: deadline misses, frames dropped, cycles without a frame, cycles without a line, I/O errors, records dropped from the log |
//!
//! **Settings body** (kind 2), just before the cycle record of the cycle a live-tuning change
//! was applied in ([`crate::tuning`]): u8 kind = 2, u64 cycle, u32 length T, T bytes of TOML
//! (UTF-8, at most [`MAX_SETTINGS_TEXT`]): every key tuned since the run started, laid over the
//! header's configuration.
//!
//! **Hold body** (kind 3), just before the cycle record of a cycle in which the wheels were
//! first held stopped or first released again (the live view's stop and start): u8 kind = 3,
//! u64 cycle, u8 held (1 = held).

use crate::hal::{PixelFormat, WheelDuty};
use crate::lane::{LaneEstimate, LaneStd, LinesFound, StopLine};

pub const MAGIC: [u8; 8] = *b"DUCKLOG\0";
pub const VERSION: u32 = 4;
/// The oldest version this ducklane reads.
pub const OLDEST_READABLE_VERSION: u32 = 2;
pub const KIND_CYCLE: u8 = 1;
pub const KIND_SETTINGS: u8 = 2;
pub const KIND_HOLD: u8 = 3;
/// Longest settings text a record carries \[bytes\].
pub const MAX_SETTINGS_TEXT: usize = crate::tuning::MAX_OVERLAY_BYTES;
/// Largest frame side the format allows (the pipe protocol's limit too) \[px\].
pub const MAX_FRAME_SIDE: u32 = 4096;
/// Largest frame the format allows: 4096 × 4096 at 3 bytes per pixel (RGB).
pub const MAX_FRAME_BYTES: usize = (MAX_FRAME_SIDE * MAX_FRAME_SIDE * 3) as usize;
/// Number of counters in each cycle record.
pub const COUNTERS: usize = 6;
/// Bytes of a cycle body without frame pixels.
pub const CYCLE_FIXED_LEN: usize =
    1 + 16 + 1 + (8 + 8 + 2 + 2 + 4 + 4) + 1 + (40 + 1 + 24) + 8 + 8 * COUNTERS;

/// Monitor counters carried in each record, cumulative since the run started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogCounters {
    pub deadline_misses: u64,
    pub frames_dropped: u64,
    pub cycles_without_frame: u64,
    pub cycles_without_line: u64,
    pub io_errors: u64,
    pub log_records_dropped: u64,
}

impl LogCounters {
    fn to_array(self) -> [u64; COUNTERS] {
        [
            self.deadline_misses,
            self.frames_dropped,
            self.cycles_without_frame,
            self.cycles_without_line,
            self.io_errors,
            self.log_records_dropped,
        ]
    }
    fn from_array(a: [u64; COUNTERS]) -> Self {
        LogCounters {
            deadline_misses: a[0],
            frames_dropped: a[1],
            cycles_without_frame: a[2],
            cycles_without_line: a[3],
            io_errors: a[4],
            log_records_dropped: a[5],
        }
    }
}

/// A frame as logged: metadata, and its pixels unless decimated away.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoggedFrame<'a> {
    pub sequence: u64,
    pub timestamp_ns: u64,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    /// Tightly packed rows; empty when the pixels were not kept.
    pub pixels: &'a [u8],
}

/// One control cycle as logged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleLog<'a> {
    pub cycle: u64,
    pub now_ns: u64,
    pub frame: Option<LoggedFrame<'a>>,
    pub estimate: Option<LaneEstimate>,
    pub command: WheelDuty,
    pub counters: LogCounters,
}

/// The file header for a log of a run configured by `config_text`.
pub fn encode_file_header(config_text: &str, out: &mut Vec<u8>) {
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(config_text.len() as u32).to_le_bytes());
    out.extend_from_slice(config_text.as_bytes());
}

/// Append the body of a settings record (cycle `cycle`, overlay `text`) to `out`. Does not
/// allocate when `out` has room for 13 bytes plus the text.
pub fn encode_settings(cycle: u64, text: &str, out: &mut Vec<u8>) {
    out.push(KIND_SETTINGS);
    out.extend_from_slice(&cycle.to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
}

/// Decode a settings body: (cycle, overlay text).
pub fn decode_settings(body: &[u8]) -> Result<(u64, &str), BodyError> {
    let mut c = Cursor { b: body, at: 0 };
    let kind = c.u8()?;
    if kind != KIND_SETTINGS {
        return Err(BodyError::UnknownKind(kind));
    }
    let cycle = c.u64()?;
    let len = c.u32()? as usize;
    if len > MAX_SETTINGS_TEXT {
        return Err(BodyError::SettingsLength(len));
    }
    let text = std::str::from_utf8(c.take(len)?).map_err(|_| BodyError::SettingsText)?;
    if c.at != body.len() {
        return Err(BodyError::Trailing(body.len() - c.at));
    }
    Ok((cycle, text))
}

/// Append the body of a hold record (from cycle `cycle` the wheels are `held` or not).
pub fn encode_hold(cycle: u64, held: bool, out: &mut Vec<u8>) {
    out.push(KIND_HOLD);
    out.extend_from_slice(&cycle.to_le_bytes());
    out.push(u8::from(held));
}

/// Decode a hold body: (cycle, held).
pub fn decode_hold(body: &[u8]) -> Result<(u64, bool), BodyError> {
    let mut c = Cursor { b: body, at: 0 };
    let kind = c.u8()?;
    if kind != KIND_HOLD {
        return Err(BodyError::UnknownKind(kind));
    }
    let cycle = c.u64()?;
    let held = c.u8()? != 0;
    if c.at != body.len() {
        return Err(BodyError::Trailing(body.len() - c.at));
    }
    Ok((cycle, held))
}

/// Append the body of `c` to `out`. Does not allocate when `out` has room for
/// [`CYCLE_FIXED_LEN`] plus the frame's pixels.
pub fn encode_cycle(c: &CycleLog<'_>, out: &mut Vec<u8>) {
    out.push(KIND_CYCLE);
    out.extend_from_slice(&c.cycle.to_le_bytes());
    out.extend_from_slice(&c.now_ns.to_le_bytes());
    match &c.frame {
        None => out.push(0),
        Some(f) => {
            out.push(1);
            out.extend_from_slice(&f.sequence.to_le_bytes());
            out.extend_from_slice(&f.timestamp_ns.to_le_bytes());
            out.extend_from_slice(&(f.width as u16).to_le_bytes());
            out.extend_from_slice(&(f.height as u16).to_le_bytes());
            out.extend_from_slice(&f.format.fourcc());
            out.extend_from_slice(&(f.pixels.len() as u32).to_le_bytes());
            out.extend_from_slice(f.pixels);
        }
    }
    match &c.estimate {
        None => out.push(0),
        Some(e) => {
            out.push(1);
            for v in [
                e.heading_rad,
                e.offset_m,
                e.curvature_per_m.unwrap_or(f32::NAN),
                e.paper_angle_rad.unwrap_or(f32::NAN),
                e.confidence,
                e.std.offset_m,
                e.std.heading_rad,
                e.std.curvature_per_m,
                e.stop_line.map_or(f32::NAN, |l| l.distance_m),
                e.stop_line.and_then(|l| l.heading_rad).unwrap_or(f32::NAN),
            ] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.push(e.found.yellow as u8 | (e.found.white as u8) << 1);
            for v in [e.frame_seq, e.frame_timestamp_ns, e.frame_age_ns] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    out.extend_from_slice(&c.command.left.to_le_bytes());
    out.extend_from_slice(&c.command.right.to_le_bytes());
    for v in c.counters.to_array() {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Why a record body could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BodyError {
    #[error("record ends early at byte {0} of its body")]
    Short(usize),
    #[error("unknown record kind {0}")]
    UnknownKind(u8),
    #[error("unknown frame fourcc {0:?}")]
    UnknownFormat([u8; 4]),
    #[error("{0} trailing bytes after the record")]
    Trailing(usize),
    #[error("settings text of {0} bytes; at most {MAX_SETTINGS_TEXT}")]
    SettingsLength(usize),
    #[error("settings text that is not UTF-8")]
    SettingsText,
    #[error(
        "frame of {width}x{height} with {bytes} bytes of pixels (sides 1..=4096, pixels 0 or one whole frame)"
    )]
    FrameSize {
        width: u32,
        height: u32,
        bytes: usize,
    },
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], BodyError> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or(BodyError::Short(self.at))?;
        self.at += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], BodyError> {
        Ok(self.take(N)?.try_into().expect("N bytes"))
    }
    fn u8(&mut self) -> Result<u8, BodyError> {
        Ok(self.arr::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, BodyError> {
        Ok(u16::from_le_bytes(self.arr()?))
    }
    fn u32(&mut self) -> Result<u32, BodyError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    fn u64(&mut self) -> Result<u64, BodyError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    fn f32(&mut self) -> Result<f32, BodyError> {
        Ok(f32::from_le_bytes(self.arr()?))
    }
}

fn not_nan(v: f32) -> Option<f32> {
    (!v.is_nan()).then_some(v)
}

/// Decode a cycle body of the current [`VERSION`]; frame pixels borrow from `body`.
pub fn decode_cycle(body: &[u8]) -> Result<CycleLog<'_>, BodyError> {
    decode_cycle_of_version(body, VERSION)
}

/// Decode a cycle body of a log of format `version` (from [`OLDEST_READABLE_VERSION`] to
/// [`VERSION`]).
pub fn decode_cycle_of_version(body: &[u8], version: u32) -> Result<CycleLog<'_>, BodyError> {
    let mut c = Cursor { b: body, at: 0 };
    let kind = c.u8()?;
    if kind != KIND_CYCLE {
        return Err(BodyError::UnknownKind(kind));
    }
    let cycle = c.u64()?;
    let now_ns = c.u64()?;
    let frame = match c.u8()? {
        0 => None,
        _ => {
            let sequence = c.u64()?;
            let timestamp_ns = c.u64()?;
            let width = c.u16()? as u32;
            let height = c.u16()? as u32;
            let code = c.arr::<4>()?;
            let format = PixelFormat::from_fourcc(code).ok_or(BodyError::UnknownFormat(code))?;
            let n = c.u32()? as usize;
            let whole = format.min_stride(width) * height as usize;
            let sides = 1..=MAX_FRAME_SIDE;
            if !sides.contains(&width) || !sides.contains(&height) || (n != 0 && n != whole) {
                return Err(BodyError::FrameSize {
                    width,
                    height,
                    bytes: n,
                });
            }
            let pixels = c.take(n)?;
            Some(LoggedFrame {
                sequence,
                timestamp_ns,
                width,
                height,
                format,
                pixels,
            })
        }
    };
    let estimate = match c.u8()? {
        0 => None,
        _ => {
            let heading_rad = c.f32()?;
            let offset_m = c.f32()?;
            let curvature_per_m = not_nan(c.f32()?);
            let paper_angle_rad = not_nan(c.f32()?);
            let confidence = c.f32()?;
            let std = LaneStd {
                offset_m: c.f32()?,
                heading_rad: c.f32()?,
                curvature_per_m: c.f32()?,
            };
            let stop_line = if version >= 3 {
                let distance = not_nan(c.f32()?);
                let heading_rad = not_nan(c.f32()?);
                distance.map(|distance_m| StopLine {
                    distance_m,
                    heading_rad,
                    road_end_m: None,
                })
            } else {
                None
            };
            let found = c.u8()?;
            Some(LaneEstimate {
                heading_rad,
                offset_m,
                curvature_per_m,
                paper_angle_rad,
                confidence,
                std,
                found: LinesFound {
                    yellow: found & 1 != 0,
                    white: found & 2 != 0,
                },
                stop_line,
                frame_seq: c.u64()?,
                frame_timestamp_ns: c.u64()?,
                frame_age_ns: c.u64()?,
            })
        }
    };
    let command = WheelDuty {
        left: c.f32()?,
        right: c.f32()?,
    };
    let mut counters = [0u64; COUNTERS];
    for v in &mut counters {
        *v = c.u64()?;
    }
    if c.at != body.len() {
        return Err(BodyError::Trailing(body.len() - c.at));
    }
    Ok(CycleLog {
        cycle,
        now_ns,
        frame,
        estimate,
        command,
        counters: LogCounters::from_array(counters),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample(pixels: &[u8]) -> CycleLog<'_> {
        CycleLog {
            cycle: 3,
            now_ns: 100_000_000,
            frame: Some(LoggedFrame {
                sequence: 9,
                timestamp_ns: 90_000_000,
                width: 4,
                height: 2,
                format: PixelFormat::Grey,
                pixels,
            }),
            estimate: Some(LaneEstimate {
                heading_rad: 0.1,
                offset_m: -0.02,
                curvature_per_m: None,
                paper_angle_rad: Some(0.3),
                confidence: 0.9,
                std: LaneStd {
                    offset_m: 0.01,
                    heading_rad: 0.02,
                    curvature_per_m: 0.0,
                },
                found: LinesFound {
                    yellow: true,
                    white: false,
                },
                stop_line: Some(StopLine {
                    distance_m: 0.3,
                    heading_rad: None,
                    road_end_m: None,
                }),
                frame_seq: 9,
                frame_timestamp_ns: 90_000_000,
                frame_age_ns: 10_000_000,
            }),
            command: WheelDuty::new(0.3, 0.4),
            counters: LogCounters {
                deadline_misses: 1,
                frames_dropped: 2,
                cycles_without_frame: 3,
                cycles_without_line: 4,
                io_errors: 5,
                log_records_dropped: 6,
            },
        }
    }

    #[test]
    fn cycle_records_round_trip_bit_for_bit() {
        let pixels = [1, 2, 3, 4, 5, 6, 7, 8];
        let c = sample(&pixels);
        let mut buf = Vec::new();
        encode_cycle(&c, &mut buf);
        assert_eq!(buf.len(), CYCLE_FIXED_LEN + pixels.len());
        assert_eq!(decode_cycle(&buf).unwrap(), c);
        let empty = CycleLog {
            frame: None,
            estimate: None,
            ..c
        };
        buf.clear();
        encode_cycle(&empty, &mut buf);
        assert_eq!(decode_cycle(&buf).unwrap(), empty);
    }

    #[test]
    fn encoding_into_a_presized_buffer_does_not_grow_it() {
        let pixels = [0u8; 8];
        let mut buf = Vec::with_capacity(CYCLE_FIXED_LEN + 8);
        let cap = buf.capacity();
        encode_cycle(&sample(&pixels), &mut buf);
        assert_eq!(buf.capacity(), cap);
    }

    #[test]
    fn damaged_bodies_are_errors_not_panics() {
        let pixels = [0u8; 8];
        let mut buf = Vec::new();
        encode_cycle(&sample(&pixels), &mut buf);
        for cut in 0..buf.len() {
            assert!(decode_cycle(&buf[..cut]).is_err(), "cut at {cut}");
        }
        let mut wrong = buf.clone();
        wrong[0] = 7;
        assert_eq!(decode_cycle(&wrong), Err(BodyError::UnknownKind(7)));
        let mut longer = buf.clone();
        longer.push(0);
        assert_eq!(decode_cycle(&longer), Err(BodyError::Trailing(1)));
    }

    #[test]
    fn frames_beyond_4096_or_of_the_wrong_byte_count_are_refused() {
        let pixels = [0u8; 8];
        let mut c = sample(&pixels);
        let mut buf = Vec::new();
        let mut decode = |c: &CycleLog<'_>| {
            buf.clear();
            encode_cycle(c, &mut buf);
            decode_cycle(&buf).err()
        };
        assert_eq!(decode(&c), None, "4x2 grey, 8 bytes");
        let f = c.frame.as_mut().unwrap();
        f.width = 65535;
        f.height = 65535;
        assert_eq!(
            decode(&c),
            Some(BodyError::FrameSize {
                width: 65535,
                height: 65535,
                bytes: 8
            })
        );
        let f = c.frame.as_mut().unwrap();
        (f.width, f.height, f.pixels) = (4, 3, &pixels);
        assert!(
            matches!(decode(&c), Some(BodyError::FrameSize { .. })),
            "8 bytes for 4x3"
        );
        let f = c.frame.as_mut().unwrap();
        (f.width, f.height, f.pixels) = (4096, 4096, &[]);
        assert_eq!(decode(&c), None, "pixels not kept");
    }
}
