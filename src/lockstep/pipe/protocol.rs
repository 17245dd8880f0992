//! Pipe protocol v1: frames in, wheel commands out, in lockstep.
//!
//! All integers and floats are little-endian.
//!
//! A **frame** (simulator → ducklane), 28-byte header then the payload:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `DLF1` |
//! | 4..8 | u32 sequence number |
//! | 8..16 | u64 capture time \[ns\] |
//! | 16..18 | u16 width \[px\] |
//! | 18..20 | u16 height \[px\] |
//! | 20..24 | fourcc: `RGB3`, `YUYV`, `GREY`, `RGGB` (8-bit Bayer) or `RG10` (10-bit Bayer, u16 samples) |
//! | 24..28 | u32 payload length \[bytes\] |
//! | 28.. | payload: rows top first, no padding |
//!
//! A **command** (ducklane → simulator), 24 bytes: magic `DLC1`, u32 sequence of the frame it
//! answers, u64 time \[ns\], f32 left duty, f32 right duty (in [-1, 1], what the HUT would get).
//!
//! The first frame fixes the size: the frame buffer is allocated once, for exactly that payload,
//! and every later frame must have the same size and format. Nothing is allocated per frame, and
//! nothing is ever allocated for a size above [`MAX_SIDE_PX`]×[`MAX_SIDE_PX`] or for a length that
//! does not match its header, so hostile input cannot make the process allocate arbitrarily.

use std::io::{self, Read, Write};

use crate::stream::read_full;

use crate::hal::{PixelFormat, WheelDuty};

pub const FRAME_MAGIC: [u8; 4] = *b"DLF1";
pub const COMMAND_MAGIC: [u8; 4] = *b"DLC1";
pub const FRAME_HEADER_LEN: usize = 28;
pub const COMMAND_LEN: usize = 24;
/// The largest width or height accepted \[px\].
pub const MAX_SIDE_PX: u16 = 4096;

/// Latest frame time accepted \[ns\] (2^62 ns, 146 years): far below where `t + delay` sums overflow.
pub const MAX_T_NS: u64 = 1 << 62;
/// Longest step of frame time from one frame to the next \[ns\]: 10 s of simulated time.
pub const MAX_STEP_NS: u64 = 10_000_000_000;

/// What is wrong with the input stream. Each names the frame index and byte offset where the
/// problem was found, and the offending value.
#[derive(Debug, thiserror::Error)]
pub enum PipeError {
    #[error("frame {index} at byte {offset}: bad magic {found:?}, expected \"DLF1\"")]
    BadMagic {
        index: u64,
        offset: u64,
        found: String,
    },
    #[error(
        "frame {index} at byte {offset}: stream ends inside the {part} ({got} of {need} bytes)"
    )]
    Truncated {
        index: u64,
        offset: u64,
        part: &'static str,
        got: usize,
        need: usize,
    },
    #[error(
        "frame {index} at byte {offset}: unknown fourcc {found:?}; allowed: RGB3, YUYV, GREY, RGGB, RG10"
    )]
    UnknownFormat {
        index: u64,
        offset: u64,
        found: String,
    },
    #[error("frame {index} at byte {offset}: bad size {width}x{height}: {why}")]
    BadSize {
        index: u64,
        offset: u64,
        width: u16,
        height: u16,
        why: &'static str,
    },
    #[error(
        "frame {index} at byte {offset}: payload_len {len} does not match {width}x{height} {format} ({expect} bytes)"
    )]
    LengthMismatch {
        index: u64,
        offset: u64,
        len: u32,
        width: u16,
        height: u16,
        format: PixelFormat,
        expect: usize,
    },
    #[error(
        "frame {index} at byte {offset}: {width}x{height} {format} differs from the first frame's {first_width}x{first_height} {first_format}; the size may not change"
    )]
    SizeChanged {
        index: u64,
        offset: u64,
        width: u16,
        height: u16,
        format: PixelFormat,
        first_width: u16,
        first_height: u16,
        first_format: PixelFormat,
    },
    #[error("frame {index} at byte {offset}: t_ns {t_ns} {why} (previous frame: {previous})")]
    BadTime {
        index: u64,
        offset: u64,
        t_ns: u64,
        /// The previous frame's t_ns (0 for the first frame).
        previous: u64,
        why: &'static str,
    },
    #[error("reading frame {index} at byte {offset}: {source}")]
    Io {
        index: u64,
        offset: u64,
        source: io::Error,
    },
}

/// The header fields of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameHeader {
    pub sequence: u32,
    pub t_ns: u64,
    pub width: u16,
    pub height: u16,
    pub format: PixelFormat,
    pub payload_len: u32,
}

impl FrameHeader {
    /// The 28 header bytes of this frame.
    pub fn encode(&self) -> [u8; FRAME_HEADER_LEN] {
        let mut b = [0u8; FRAME_HEADER_LEN];
        b[0..4].copy_from_slice(&FRAME_MAGIC);
        b[4..8].copy_from_slice(&self.sequence.to_le_bytes());
        b[8..16].copy_from_slice(&self.t_ns.to_le_bytes());
        b[16..18].copy_from_slice(&self.width.to_le_bytes());
        b[18..20].copy_from_slice(&self.height.to_le_bytes());
        b[20..24].copy_from_slice(&self.format.fourcc());
        b[24..28].copy_from_slice(&self.payload_len.to_le_bytes());
        b
    }
}

fn printable(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|&c| {
            if c.is_ascii_graphic() {
                (c as char).to_string()
            } else {
                format!("\\x{c:02x}")
            }
        })
        .collect()
}

/// Check and decode a header. `index` and `offset` only locate errors.
pub fn parse_header(
    b: &[u8; FRAME_HEADER_LEN],
    index: u64,
    offset: u64,
) -> Result<FrameHeader, PipeError> {
    if b[0..4] != FRAME_MAGIC {
        return Err(PipeError::BadMagic {
            index,
            offset,
            found: printable(&b[0..4]),
        });
    }
    let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let fourcc = [b[20], b[21], b[22], b[23]];
    let format = PixelFormat::from_fourcc(fourcc).ok_or_else(|| PipeError::UnknownFormat {
        index,
        offset,
        found: printable(&fourcc),
    })?;
    let (width, height) = (u16_at(16), u16_at(18));
    let bad_size = |why| PipeError::BadSize {
        index,
        offset,
        width,
        height,
        why,
    };
    if width == 0 || height == 0 {
        return Err(bad_size("empty"));
    }
    if width > MAX_SIDE_PX || height > MAX_SIDE_PX {
        return Err(bad_size("larger than 4096x4096"));
    }
    let (even_w, even_h) = format.needs_even();
    if (even_w && width % 2 != 0) || (even_h && height % 2 != 0) {
        return Err(bad_size("this format needs even dimensions"));
    }
    let payload_len = u32_at(24);
    let expect = format.min_stride(width as u32) * height as usize;
    if payload_len as usize != expect {
        return Err(PipeError::LengthMismatch {
            index,
            offset,
            len: payload_len,
            width,
            height,
            format,
            expect,
        });
    }
    Ok(FrameHeader {
        sequence: u32_at(4),
        t_ns: u64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
        width,
        height,
        format,
        payload_len,
    })
}

/// The 24 bytes of a command answering frame `sequence`.
pub fn encode_command(sequence: u32, t_ns: u64, duty: WheelDuty) -> [u8; COMMAND_LEN] {
    let mut b = [0u8; COMMAND_LEN];
    b[0..4].copy_from_slice(&COMMAND_MAGIC);
    b[4..8].copy_from_slice(&sequence.to_le_bytes());
    b[8..16].copy_from_slice(&t_ns.to_le_bytes());
    b[16..20].copy_from_slice(&duty.left.to_le_bytes());
    b[20..24].copy_from_slice(&duty.right.to_le_bytes());
    b
}

/// Decode a command (for clients and tests): (sequence, t_ns, duty), or `None` on bad magic.
pub fn decode_command(b: &[u8; COMMAND_LEN]) -> Option<(u32, u64, WheelDuty)> {
    (b[0..4] == COMMAND_MAGIC).then(|| {
        let f = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        (
            u32::from_le_bytes(b[4..8].try_into().expect("4 bytes")),
            u64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
            WheelDuty {
                left: f(16),
                right: f(20),
            },
        )
    })
}

/// Reads frames from a byte stream into one buffer allocated at the first frame.
#[derive(Debug)]
pub struct FrameReader<R> {
    input: R,
    payload: Vec<u8>,
    first: Option<FrameHeader>,
    previous_t_ns: Option<u64>,
    index: u64,
    offset: u64,
}

impl<R: Read> FrameReader<R> {
    pub fn new(input: R) -> Self {
        FrameReader {
            input,
            payload: Vec::new(),
            first: None,
            previous_t_ns: None,
            index: 0,
            offset: 0,
        }
    }

    /// The next frame's header, its payload in [`FrameReader::payload`]; `Ok(None)` at a clean
    /// end of stream (EOF exactly between frames). Allocates only at the first frame.
    pub fn next_frame(&mut self) -> Result<Option<FrameHeader>, PipeError> {
        let (index, offset) = (self.index, self.offset);
        let io_err = |source| PipeError::Io {
            index,
            offset,
            source,
        };
        let mut head = [0u8; FRAME_HEADER_LEN];
        let got = read_full(&mut self.input, &mut head).map_err(io_err)?;
        if got == 0 {
            return Ok(None);
        }
        if got < FRAME_HEADER_LEN {
            return Err(PipeError::Truncated {
                index,
                offset,
                part: "header",
                got,
                need: FRAME_HEADER_LEN,
            });
        }
        let header = parse_header(&head, index, offset)?;
        let previous = self.previous_t_ns.unwrap_or(0);
        let bad_time = |why| PipeError::BadTime {
            index,
            offset,
            t_ns: header.t_ns,
            previous,
            why,
        };
        if header.t_ns > MAX_T_NS {
            return Err(bad_time("is beyond 2^62 ns"));
        }
        if let Some(prev) = self.previous_t_ns {
            if header.t_ns < prev {
                return Err(bad_time("goes backwards"));
            }
            if header.t_ns - prev > MAX_STEP_NS {
                return Err(bad_time("jumps more than 10 s ahead"));
            }
        }
        self.previous_t_ns = Some(header.t_ns);
        match self.first {
            None => {
                self.payload = vec![0; header.payload_len as usize];
                self.first = Some(header);
            }
            Some(first)
                if (first.width, first.height, first.format)
                    != (header.width, header.height, header.format) =>
            {
                return Err(PipeError::SizeChanged {
                    index,
                    offset,
                    width: header.width,
                    height: header.height,
                    format: header.format,
                    first_width: first.width,
                    first_height: first.height,
                    first_format: first.format,
                });
            }
            Some(_) => {}
        }
        let got = read_full(&mut self.input, &mut self.payload).map_err(io_err)?;
        if got < self.payload.len() {
            return Err(PipeError::Truncated {
                index,
                offset,
                part: "payload",
                got,
                need: self.payload.len(),
            });
        }
        self.index += 1;
        self.offset += (FRAME_HEADER_LEN + self.payload.len()) as u64;
        Ok(Some(header))
    }

    /// The payload of the frame last returned by [`FrameReader::next_frame`].
    pub fn payload(&self) -> &[u8] {
        &self.payload
    }

    /// The first frame's header, which fixed the size.
    pub fn first(&self) -> Option<FrameHeader> {
        self.first
    }
}

/// Write one command and flush it, so the simulator sees it before the next frame is read.
pub fn write_command(
    out: &mut impl Write,
    sequence: u32,
    t_ns: u64,
    duty: WheelDuty,
) -> io::Result<()> {
    out.write_all(&encode_command(sequence, t_ns, duty))?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u32, w: u16, h: u16, format: PixelFormat, fill: u8) -> Vec<u8> {
        let len = format.min_stride(w as u32) * h as usize;
        let header = FrameHeader {
            sequence: seq,
            t_ns: seq as u64 * 33_000_000,
            width: w,
            height: h,
            format,
            payload_len: len as u32,
        };
        let mut v = header.encode().to_vec();
        v.extend(std::iter::repeat_n(fill, len));
        v
    }

    #[test]
    fn frames_round_trip_and_clean_eof_ends_the_stream() {
        let mut bytes = frame(7, 4, 2, PixelFormat::Yuyv, 9);
        bytes.extend(frame(8, 4, 2, PixelFormat::Yuyv, 10));
        let mut r = FrameReader::new(&bytes[..]);
        let h = r.next_frame().unwrap().unwrap();
        assert_eq!(
            (h.sequence, h.width, h.height, h.format),
            (7, 4, 2, PixelFormat::Yuyv)
        );
        assert_eq!(r.payload(), &[9; 16]);
        let h = r.next_frame().unwrap().unwrap();
        assert_eq!(h.t_ns, 8 * 33_000_000);
        assert_eq!(r.payload(), &[10; 16]);
        assert!(r.next_frame().unwrap().is_none());
    }

    #[test]
    fn commands_round_trip() {
        let b = encode_command(5, 99, WheelDuty::new(0.25, -0.5));
        assert_eq!(&b[0..4], b"DLC1");
        assert_eq!(
            decode_command(&b),
            Some((5, 99, WheelDuty::new(0.25, -0.5)))
        );
    }

    fn error_of(bytes: &[u8]) -> String {
        let mut r = FrameReader::new(bytes);
        loop {
            match r.next_frame() {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("stream accepted"),
                Err(e) => return e.to_string(),
            }
        }
    }

    #[test]
    fn bad_input_errors_name_frame_offset_and_value() {
        let mut bad = frame(0, 4, 2, PixelFormat::Grey, 0);
        bad[0..4].copy_from_slice(b"XXXX");
        assert_eq!(
            error_of(&bad),
            "frame 0 at byte 0: bad magic \"XXXX\", expected \"DLF1\""
        );

        let good = frame(0, 4, 2, PixelFormat::Grey, 0);
        assert_eq!(
            error_of(&good[..good.len() - 3]),
            "frame 0 at byte 0: stream ends inside the payload (5 of 8 bytes)"
        );
        let mut two = good.clone();
        two.extend(&good[..10]);
        assert_eq!(
            error_of(&two),
            "frame 1 at byte 36: stream ends inside the header (10 of 28 bytes)"
        );

        let mut len = frame(0, 4, 2, PixelFormat::Rgb24, 0);
        len[24..28].copy_from_slice(&100u32.to_le_bytes());
        assert_eq!(
            error_of(&len),
            "frame 0 at byte 0: payload_len 100 does not match 4x2 rgb24 (RGB3) (24 bytes)"
        );

        let mut huge = frame(0, 4, 2, PixelFormat::Grey, 0);
        huge[16..18].copy_from_slice(&5000u16.to_le_bytes());
        assert!(error_of(&huge).contains("bad size 5000x2: larger than 4096x4096"));

        let mut fourcc = frame(0, 4, 2, PixelFormat::Grey, 0);
        fourcc[20..24].copy_from_slice(b"MJPG");
        assert!(error_of(&fourcc).contains("unknown fourcc \"MJPG\""));

        let mut changed = frame(0, 4, 2, PixelFormat::Grey, 0);
        changed.extend(frame(1, 6, 2, PixelFormat::Grey, 0));
        assert!(error_of(&changed).starts_with("frame 1 at byte 36: 6x2 grey (GREY) differs"));
    }

    /// A tiny deterministic generator (xorshift) for the property test below.
    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn random_and_truncated_streams_never_panic_nor_allocate_beyond_the_first_frame() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let valid = {
            let mut v = frame(0, 8, 4, PixelFormat::BayerRggb10, 3);
            v.extend(frame(1, 8, 4, PixelFormat::BayerRggb10, 4));
            v
        };
        for case in 0..2000 {
            let mut bytes = valid.clone();
            // Mutate a few bytes, sometimes in the header, then truncate at a random point.
            for _ in 0..(xorshift(&mut seed) % 4) {
                let i = (xorshift(&mut seed) % bytes.len() as u64) as usize;
                bytes[i] = xorshift(&mut seed) as u8;
            }
            let cut = (xorshift(&mut seed) % (bytes.len() as u64 + 1)) as usize;
            if case % 3 == 0 {
                bytes.truncate(cut);
            }
            let mut r = FrameReader::new(&bytes[..]);
            while let Ok(Some(h)) = r.next_frame() {
                // Whatever was accepted was consistent, and the buffer never exceeds 4096²·3.
                assert_eq!(r.payload().len(), h.payload_len as usize);
                assert!(r.payload().len() <= 4096 * 4096 * 3);
            }
        }
    }
}
