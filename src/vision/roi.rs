//! Stage 1: region of interest, decimation and pixel-format conversion in one pass.
//!
//! The top `roi_top_fraction` of the frame is dropped (the paper drops half: above it there is
//! mostly the horizon and the far road), and every `decimation`-th pixel of every
//! `decimation`-th row is converted to RGB (nearest-neighbour, as dt-core's `INTER_NEAREST`
//! resize). Only the bytes that are used are read; nothing is copied before conversion.
//!
//! Per format:
//! * RGB24: copied; GREY: the luma is replicated into R, G and B (a grey frame has no colour,
//!   so the HSV yellow band can never match it, which is the honest answer).
//! * YUYV: BT.601 *limited* range (Y 16..=235), the exact integer inverse of
//!   `sim::world::scene::encode`, with the chroma of the pixel's pair.
//! * Bayer RGGB (8 and 10 bit): the 2×2 cell containing the sampled pixel becomes one RGB pixel
//!   (R, mean of the two G, B), so no demosaicing pass exists. RG10 samples are 16-bit
//!   little-endian with 10-bit values; `>> 2` brings them to 8 bit.
//!
//! ## Why not `fast_image_resize`
//! Measured with a counting allocator (`tests/no_alloc/fast_image_resize.rs`, fast_image_resize
//! 6.1, U8x3 640×240 → 320×120, the second call on a warmed-up `Resizer`): `Nearest` allocates
//! once per call, `Convolution(Bilinear)` and `Convolution(Box)` 446 times per call (the
//! coefficient tables are rebuilt every call; 286 at 640×480 → 160×120).
//! Either breaks the loop's no-allocation rule, and it would also need the frame converted to
//! RGB at full resolution first, the very copy this stage exists to avoid. Integer nearest
//! decimation is a strided read, which is what this stage does.

use std::ops::Range;

use crate::hal::{Frame, PixelFormat};

/// Where the ROI lies in the frame and how it is sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoiGeometry {
    pub format: PixelFormat,
    /// First frame row of the ROI.
    pub top_row: u32,
    pub decimation: u32,
    /// Size of the converted ROI \[px\].
    pub width: u32,
    pub height: u32,
}

impl RoiGeometry {
    /// The ROI of a `frame_width`×`frame_height` frame of `format`.
    pub fn new(
        frame_width: u32,
        frame_height: u32,
        format: PixelFormat,
        top_fraction: f64,
        decimation: u32,
    ) -> RoiGeometry {
        let mut top_row = ((frame_height as f64 * top_fraction).round() as u32).min(frame_height);
        if matches!(format, PixelFormat::BayerRggb8 | PixelFormat::BayerRggb10) {
            top_row &= !1;
        }
        let d = decimation.max(1);
        RoiGeometry {
            format,
            top_row,
            decimation: d,
            width: frame_width / d,
            height: (frame_height - top_row) / d,
        }
    }

    /// The frame rows `rows` of this ROI's frame, in its format, at full resolution (a Bayer
    /// cell per pixel, so the first row is rounded down to a cell's): a band of the frame read
    /// apart from the ROI.
    pub fn band(&self, rows: Range<u32>) -> RoiGeometry {
        let decimation = if self.is_bayer() { 2 } else { 1 };
        let top_row = rows.start - rows.start % decimation;
        RoiGeometry {
            format: self.format,
            top_row,
            decimation,
            width: self.width * self.decimation / decimation,
            height: rows.end.saturating_sub(top_row) / decimation,
        }
    }

    fn is_bayer(&self) -> bool {
        matches!(
            self.format,
            PixelFormat::BayerRggb8 | PixelFormat::BayerRggb10
        )
    }

    /// The frame point whose light ROI point (x, y) shows (pixel units, sub-pixel allowed): the
    /// centre of the sampled pixel, or of the sampled Bayer cell (exact for even decimation;
    /// within half a pixel for odd). For projecting to the floor.
    pub fn frame_point(&self, x: f64, y: f64) -> (f64, f64) {
        let d = self.decimation as f64;
        let centre = if self.is_bayer() { 1.0 } else { 0.5 };
        (x * d + centre, self.top_row as f64 + y * d + centre)
    }

    /// Convert the ROI of `frame` into `rgb` (`width·height·3` bytes, rows top first).
    /// The frame must have the size and format this geometry was made for (the pipeline checks).
    ///
    /// Budget: one read of the sampled bytes and ~1 ns per output pixel; at the default
    /// 320×120 output, ≤ 60 µs on a Cortex-A57.
    pub fn convert(&self, frame: &Frame<'_>, rgb: &mut [u8]) {
        let (w, h, d) = (
            self.width as usize,
            self.height as usize,
            self.decimation as usize,
        );
        debug_assert_eq!(rgb.len(), w * h * 3);
        for (y, out) in rgb.chunks_exact_mut(w * 3).enumerate().take(h) {
            let fy = self.top_row + (y * d) as u32;
            match self.format {
                PixelFormat::Rgb24 => {
                    let row = frame.row(fy);
                    match d {
                        1 => out.copy_from_slice(&row[..w * 3]),
                        2 => every_second_rgb(row, out),
                        _ => every_nth_rgb(row, d, out),
                    }
                }
                PixelFormat::Grey => {
                    let row = frame.row(fy);
                    for (o, &g) in out.chunks_exact_mut(3).zip(row.iter().step_by(d)) {
                        o.copy_from_slice(&[g, g, g]);
                    }
                }
                PixelFormat::Yuyv => {
                    let row = frame.row(fy);
                    for (x, o) in out.chunks_exact_mut(3).enumerate() {
                        let xs = x * d;
                        let pair = &row[(xs & !1) * 2..(xs & !1) * 2 + 4];
                        let luma = row[xs * 2];
                        o.copy_from_slice(&ycbcr_limited_to_rgb(luma, pair[1], pair[3]));
                    }
                }
                PixelFormat::BayerRggb8 => {
                    let fy = fy & !1;
                    let (r0, r1) = (frame.row(fy), frame.row(fy + 1));
                    for (x, o) in out.chunks_exact_mut(3).enumerate() {
                        let xc = (x * d) & !1;
                        let g = (r0[xc + 1] as u16 + r1[xc] as u16).div_ceil(2) as u8;
                        o.copy_from_slice(&[r0[xc], g, r1[xc + 1]]);
                    }
                }
                PixelFormat::BayerRggb10 => {
                    let fy = fy & !1;
                    let (r0, r1) = (frame.row(fy), frame.row(fy + 1));
                    let sample = |row: &[u8], i: usize| {
                        (u16::from_le_bytes([row[2 * i], row[2 * i + 1]]) & 0x3ff) >> 2
                    };
                    for (x, o) in out.chunks_exact_mut(3).enumerate() {
                        let xc = (x * d) & !1;
                        let g = (sample(r0, xc + 1) + sample(r1, xc)).div_ceil(2);
                        o.copy_from_slice(&[
                            sample(r0, xc) as u8,
                            g as u8,
                            sample(r1, xc + 1) as u8,
                        ]);
                    }
                }
            }
        }
    }
}

/// Every `d`-th RGB24 pixel of `row` into `out` (`out.len() / 3` pixels).
fn every_nth_rgb(row: &[u8], d: usize, out: &mut [u8]) {
    for (o, s) in out.chunks_exact_mut(3).zip(row.chunks_exact(3 * d)) {
        o.copy_from_slice(&s[..3]);
    }
}

/// [`every_nth_rgb`] at `d = 2`, the default config's decimation of the simulator's and a
/// webcam's RGB24, 16 pixels per step with byte shuffles where the CPU has them (NEON on
/// aarch64, SSSE3 on x86-64: checked at run time, as baseline x86-64 lacks it), the rest one
/// pixel at a time. Why: the 3-byte copy per pixel was ~6 instructions, and at 38 400 pixels a
/// frame the ROI stage was compute-bound, not memory-bound. With SSSE3 on the development VM:
/// 260k against 81k instructions a frame (callgrind), 32 against 17 µs (interleaved runs).
/// `row` must hold at least `2 · out.len()` bytes.
fn every_second_rgb(row: &[u8], out: &mut [u8]) {
    assert!(row.len() >= 2 * out.len() && out.len().is_multiple_of(3));
    let done = simd_every_second_rgb(row, out);
    every_nth_rgb(&row[done * 6..], 2, &mut out[done * 3..]);
}

/// The shuffle controls of [`simd_every_second_rgb`] on x86-64: output vector `o` (bytes
/// `16o..16o + 16` of 16 pixels) takes byte `b` from input vector `k` (bytes `16k..16k + 16` of
/// 32 pixels) at `[o][k][b]`, or nothing (`-1`). Output byte `c` is channel `c % 3` of
/// output pixel `c / 3`, which is input byte `6 (c / 3) + c % 3`.
#[cfg(target_arch = "x86_64")]
const SECOND_RGB_SHUFFLES: [[[i8; 16]; 6]; 3] = {
    let mut masks = [[[-1i8; 16]; 6]; 3];
    let mut c = 0;
    while c < 48 {
        let src = 6 * (c / 3) + c % 3;
        masks[c / 16][src / 16][c % 16] = (src % 16) as i8;
        c += 1;
    }
    masks
};

/// The input vectors each output vector draws on (where its [`SECOND_RGB_SHUFFLES`] are not
/// all `-1`; the unit test checks that).
#[cfg(target_arch = "x86_64")]
const SECOND_RGB_SOURCES: [&[usize]; 3] = [&[0, 1], &[1, 2, 3], &[3, 4, 5]];

/// The vectorised part of [`every_second_rgb`]: whole groups of 16 output pixels; returns how
/// many pixels it wrote (0 without SSSE3).
#[cfg(target_arch = "x86_64")]
fn simd_every_second_rgb(row: &[u8], out: &mut [u8]) -> usize {
    if !std::arch::is_x86_feature_detected!("ssse3") {
        return 0;
    }
    // SAFETY: SSSE3 is present (checked above).
    unsafe { every_second_rgb_ssse3(row, out) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "ssse3")]
fn every_second_rgb_ssse3(row: &[u8], out: &mut [u8]) -> usize {
    use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_or_si128, _mm_setzero_si128};
    use std::arch::x86_64::{_mm_shuffle_epi8, _mm_storeu_si128};
    let groups = out.len() / 48;
    assert!(row.len() >= groups * 96);
    // SAFETY (all loads and stores below): group `g` reads `row[96g..96g + 96]` and writes
    // `out[48g..48g + 48]`, in bounds by the assert above and `groups`' definition. Raw
    // pointers, because a bounds check per vector was half the loop's instructions.
    let load = |p: *const u8| unsafe { _mm_loadu_si128(p as *const __m128i) };
    let shuffles = SECOND_RGB_SHUFFLES.map(|o| o.map(|k| load(k.as_ptr() as *const u8)));
    let (src, dst) = (row.as_ptr(), out.as_mut_ptr());
    for g in 0..groups {
        let input: [__m128i; 6] =
            std::array::from_fn(|k| load(unsafe { src.add(g * 96 + 16 * k) }));
        for (o, sources) in SECOND_RGB_SOURCES.iter().enumerate() {
            let mut v = _mm_setzero_si128();
            for &k in *sources {
                v = _mm_or_si128(v, _mm_shuffle_epi8(input[k], shuffles[o][k]));
            }
            unsafe { _mm_storeu_si128(dst.add(g * 48 + 16 * o) as *mut __m128i, v) };
        }
    }
    groups * 16
}

/// The vectorised part of [`every_second_rgb`] on aarch64: two de-interleaving loads of 16
/// pixels each, the even lanes of each channel, one interleaving store.
#[cfg(target_arch = "aarch64")]
fn simd_every_second_rgb(row: &[u8], out: &mut [u8]) -> usize {
    use std::arch::aarch64::{uint8x16x3_t, vld3q_u8, vst3q_u8, vuzp1q_u8};
    let groups = out.len() / 48;
    assert!(row.len() >= groups * 96);
    for g in 0..groups {
        // SAFETY: reads `row[96g..96g + 96]` and writes `out[48g..48g + 48]`, in bounds by the
        // assert above; NEON is part of aarch64.
        unsafe {
            let a = vld3q_u8(row[g * 96..].as_ptr());
            let b = vld3q_u8(row[g * 96 + 48..].as_ptr());
            let even = uint8x16x3_t(
                vuzp1q_u8(a.0, b.0),
                vuzp1q_u8(a.1, b.1),
                vuzp1q_u8(a.2, b.2),
            );
            vst3q_u8(out[g * 48..].as_mut_ptr(), even);
        }
    }
    groups * 16
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn simd_every_second_rgb(_row: &[u8], _out: &mut [u8]) -> usize {
    0
}

/// BT.601 limited-range Y'CbCr to RGB, integer (the inverse of
/// `sim::world::scene::rgb_to_ycbcr_limited`: 298/256 = 255/219 on luma, 409, 100, 208 and 516 on chroma).
#[inline]
pub fn ycbcr_limited_to_rgb(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let c = 298 * (y as i32 - 16);
    let (d, e) = (cb as i32 - 128, cr as i32 - 128);
    let clip = |v: i32| ((v + 128) >> 8).clamp(0, 255) as u8;
    [
        clip(c + 409 * e),
        clip(c - 100 * d - 208 * e),
        clip(c + 516 * d),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::scene::{encode, frame_len, rgb_to_ycbcr_limited};

    #[test]
    fn a_band_is_at_full_resolution_and_starts_on_a_bayer_cell() {
        let roi = RoiGeometry::new(640, 480, PixelFormat::Rgb24, 0.5, 2);
        let band = roi.band(171..233);
        assert_eq!(
            (band.top_row, band.decimation, band.width, band.height),
            (171, 1, 640, 62)
        );
        let roi = RoiGeometry::new(640, 480, PixelFormat::BayerRggb10, 0.5, 2);
        let band = roi.band(171..233);
        assert_eq!(
            (band.top_row, band.decimation, band.width, band.height),
            (170, 2, 320, 31)
        );
    }

    #[test]
    fn ycbcr_inverts_the_hal_encoder_within_two_levels() {
        for &(r, g, b) in &[
            (0, 0, 0),
            (255, 255, 255),
            (230, 190, 20),
            (28, 28, 30),
            (200, 30, 30),
            (12, 200, 77),
        ] {
            let (y, cb, cr) = rgb_to_ycbcr_limited(r, g, b);
            let back = ycbcr_limited_to_rgb(y, cb, cr);
            for (a, e) in back.iter().zip([r, g, b]) {
                assert!(
                    (*a as i32 - e as i32).abs() <= 2,
                    "{:?} -> {back:?}",
                    (r, g, b)
                );
            }
        }
    }

    /// A 4×4 image of distinct colours, in every format: each ROI pixel must be the colour of
    /// the pixel (or Bayer cell) it samples.
    #[test]
    fn every_format_samples_the_right_pixel() {
        let (w, h) = (8u32, 8u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h {
            for x in 0..w {
                // Constant over each 2x2 cell so that Bayer sees one colour per cell.
                let i = ((y * w + x) * 3) as usize;
                rgb[i..i + 3].copy_from_slice(&[
                    (x / 2 * 60) as u8,
                    (y / 2 * 60) as u8,
                    200 - (x / 2 * 40) as u8,
                ]);
            }
        }
        for format in PixelFormat::ALL {
            let mut raw = vec![0u8; frame_len(format, w, h)];
            encode(&rgb, w, h, format, &mut raw);
            let frame = Frame::new(&raw, w, h, format.min_stride(w), format, 0, 0).unwrap();
            let roi = RoiGeometry::new(w, h, format, 0.5, 2);
            assert_eq!((roi.top_row, roi.width, roi.height), (4, 4, 2));
            let mut out = vec![0u8; 4 * 2 * 3];
            roi.convert(&frame, &mut out);
            for y in 0..2u32 {
                for x in 0..4u32 {
                    let (fx, fy) = (x * 2, 4 + y * 2);
                    let src = &rgb[((fy * w + fx) * 3) as usize..][..3];
                    let got = &out[((y * 4 + x) * 3) as usize..][..3];
                    let tol = match format {
                        PixelFormat::Grey => {
                            let l = crate::sim::world::scene::luma(src[0], src[1], src[2]);
                            assert_eq!(got, [l, l, l], "{format}");
                            continue;
                        }
                        PixelFormat::Yuyv => 3,
                        _ => 0,
                    };
                    for c in 0..3 {
                        assert!(
                            (got[c] as i32 - src[c] as i32).abs() <= tol,
                            "{format} ({x},{y}): {got:?} vs {src:?}"
                        );
                    }
                }
            }
        }
    }

    /// The vectorised copy and the pixel-by-pixel one agree at every width around the 16-pixel
    /// group size, with the row's bytes all distinct in their neighbourhood.
    #[test]
    fn every_second_rgb_is_every_nth_at_two() {
        for px in (0..=70).chain([320, 333]) {
            let row: Vec<u8> = (0..px * 6 + 5).map(|i| (i * 7 % 251) as u8).collect();
            let (mut fast, mut plain) = (vec![0u8; px * 3], vec![1u8; px * 3]);
            every_second_rgb(&row[..px * 6], &mut fast);
            every_nth_rgb(&row, 2, &mut plain);
            assert_eq!(fast, plain, "{px} px");
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn second_rgb_sources_are_the_vectors_the_shuffles_use() {
        for (o, masks) in SECOND_RGB_SHUFFLES.iter().enumerate() {
            let used: Vec<usize> = (0..6).filter(|&k| masks[k] != [-1; 16]).collect();
            assert_eq!(used, SECOND_RGB_SOURCES[o], "output vector {o}");
        }
    }

    #[test]
    fn frame_points_are_sample_centres() {
        let rgb = RoiGeometry::new(640, 480, PixelFormat::Rgb24, 0.5, 2);
        assert_eq!(rgb.frame_point(10.0, 3.0), (20.5, 246.5));
        let bayer = RoiGeometry::new(640, 480, PixelFormat::BayerRggb10, 0.5, 2);
        assert_eq!(bayer.frame_point(10.0, 3.0), (21.0, 247.0));
    }
}
