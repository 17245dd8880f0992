//! Stage 3: 5×5 Gaussian blur, bit-exact with OpenCV `GaussianBlur(src, (5, 5), 0)` on 8-bit
//! images.
//!
//! For `ksize = 5, sigma = 0` OpenCV takes its fixed `small_gaussian_tab` kernel
//! [1 4 6 4 1]/16 and, for 8-bit data, the fixed-point path (Q8 kernel: 16 64 96 64 16): an exact
//! integer horizontal pass, then a vertical pass rounded once, `(Σ + 2^15) >> 16`. With the
//! integer kernel that is `(Σ_5×5 k_i k_j p + 128) >> 8`, which is what this computes: the
//! horizontal sums (≤ 255·16 = 4080) fit a `u16`, and so does the vertical total (≤ 65 280 + 128),
//! so both passes run on 16-bit lanes that the compiler vectorises. Border: REFLECT_101
//! (`gfedcb|abcdefgh|gfedcba`), OpenCV's default.
//!
//! The input is a marking mask, zero but near the tape (~15 % of a region at the default
//! config), and the blur of an all-zero 5×5 neighbourhood is exactly 0. So each row is only
//! computed within reach of its input's non-zero [`Span`]s, which the mask stage hands over, and
//! the output's spans go on to Canny. (An earlier attempt re-derived each intermediate row's
//! span from nine input rows and was 40 % slower than the full blur; here the intermediate
//! buffer stays all zero between calls, so the vertical pass reads zeros outside what was
//! computed.) Measured at the default config, both markings: 13 against 16 µs per frame; the
//! rest is per-row overhead (the zero fill of each output row, the spans, the reflected
//! borders), since only ~25 % of the pixels are computed.

use std::ops::Range;

use super::spans::{Span, reach_of};
use super::{GreyView, GreyViewMut};

/// The binomial kernel.
const K: [u16; 5] = [1, 4, 6, 4, 1];

/// REFLECT_101 index for `i` in `-2..n+2` (n ≥ 3).
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    if i < 0 {
        (-i) as usize
    } else if i as usize >= n {
        2 * n - 2 - i as usize
    } else {
        i as usize
    }
}

/// A 5×5 blur with its own intermediate buffer, sized for images up to `max_pixels`.
#[derive(Clone, Debug)]
pub struct Blur5 {
    /// Horizontal sums. All zero between calls: a call zeroes what it wrote.
    tmp: Vec<u16>,
}

impl Blur5 {
    pub fn new(max_pixels: usize) -> Blur5 {
        Blur5 {
            tmp: vec![0; max_pixels],
        }
    }

    /// Blur `src` into `dst` (same width and height, both at least 3×3). `spans[y]` must hold
    /// every non-zero pixel of row `y` of `src` (a wider span is fine;
    /// [`super::spans::spans_of`] finds the exact ones). Every pixel of `dst` is written, and
    /// `out_spans[y]` is set to the columns of row `y` that may be non-zero. Panics if the image
    /// is larger than the buffer this was made for.
    ///
    /// Budget: ~1 ns per pixel within two pixels of a span (two 5-tap passes), ~0.05 ns per
    /// pixel elsewhere (writing the zeros).
    pub fn run(
        &mut self,
        src: GreyView<'_>,
        spans: &[Span],
        dst: &mut GreyViewMut<'_>,
        out_spans: &mut [Span],
    ) {
        let (w, h) = (src.width, src.height);
        assert!(w >= 3 && h >= 3, "blur needs at least 3x3, got {w}x{h}");
        assert_eq!((dst.width, dst.height), (w, h));
        assert!(spans.len() >= h && out_spans.len() >= h);
        let tmp = &mut self.tmp[..w * h];
        let reach = |y: usize| spans[y].widen(2, w).range();
        for (y, t) in tmp.chunks_exact_mut(w).enumerate() {
            horizontal(src.row(y), t, reach(y));
        }
        for (y, out_span) in out_spans.iter_mut().enumerate().take(h) {
            // The union of the horizontal pass's columns over the five rows (REFLECT_101 only
            // reaches rows within two of `y`).
            *out_span = reach_of(&spans[..h], y, 2, 2, w);
            let cols = out_span.range();
            // Five rows' slices of the same length as the output's, so the loop has no bounds
            // checks and vectorises.
            let r = |k: isize| {
                let yy = reflect101(y as isize + k, h);
                &tmp[yy * w + cols.start..yy * w + cols.end]
            };
            let (a, b, c, d, e) = (r(-2), r(-1), r(0), r(1), r(2));
            let out = dst.row_mut(y);
            out.fill(0);
            for (x, o) in out[cols].iter_mut().enumerate() {
                let sum = a[x] + 4 * b[x] + 6 * c[x] + 4 * d[x] + e[x] + 128;
                *o = (sum >> 8) as u8;
            }
        }
        for (y, t) in tmp.chunks_exact_mut(w).enumerate() {
            t[reach(y)].fill(0);
        }
    }
}

/// The horizontal 5-tap sums of row `s` on columns `cols` into `t`: the interior without index
/// arithmetic, the two columns at each border reflected.
fn horizontal(s: &[u8], t: &mut [u16], cols: Range<usize>) {
    let w = s.len();
    let edge = |x: usize| -> u16 {
        (0..5)
            .map(|k| K[k] * s[reflect101(x as isize + k as isize - 2, w)] as u16)
            .sum()
    };
    let inner = cols.start.max(2)..cols.end.min(w.saturating_sub(2));
    if inner.is_empty() {
        cols.for_each(|x| t[x] = edge(x));
        return;
    }
    for x in (cols.start..inner.start).chain(inner.end..cols.end) {
        t[x] = edge(x);
    }
    for (o, win) in t[inner.clone()]
        .iter_mut()
        .zip(s[inner.start - 2..inner.end + 2].windows(5))
    {
        *o = win[0] as u16
            + 4 * win[1] as u16
            + 6 * win[2] as u16
            + 4 * win[3] as u16
            + win[4] as u16;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::spans::spans_of;

    /// The blur of `src` through its exact spans; checks that the output spans hold every
    /// non-zero output pixel.
    fn blur(src: &[u8], w: usize, h: usize) -> Vec<u8> {
        let src = GreyView {
            data: src,
            width: w,
            height: h,
            stride: w,
        };
        let spans = spans_of(src);
        let mut dst = vec![7; w * h];
        let mut out_spans = vec![Span::EMPTY; h];
        Blur5::new(w * h).run(
            src,
            &spans,
            &mut GreyViewMut {
                data: &mut dst,
                width: w,
                height: h,
                stride: w,
            },
            &mut out_spans,
        );
        for (y, s) in out_spans.iter().enumerate() {
            let row = &dst[y * w..(y + 1) * w];
            let outside = |(x, &v): (usize, &u8)| v != 0 && !s.range().contains(&x);
            assert!(
                !row.iter().enumerate().any(outside),
                "row {y}: {row:?} {s:?}"
            );
        }
        dst
    }

    #[test]
    fn flat_images_stay_flat_and_a_dot_spreads_binomially() {
        assert!(blur(&[200; 36], 6, 6).iter().all(|&v| v == 200));
        let mut dot = vec![0u8; 81];
        dot[4 * 9 + 4] = 255;
        let out = blur(&dot, 9, 9);
        // Centre weight 36/256 of 255 = 35.86 -> 36; corner of the 5x5 1/256 -> 1.
        assert_eq!(out[4 * 9 + 4], 36);
        assert_eq!(out[2 * 9 + 2], 1);
        assert_eq!(out[9 + 1], 0);
    }

    #[test]
    fn border_reflects_without_repeating_the_edge() {
        // A bright first column: REFLECT_101 mirrors column 1 (dark) into column -1.
        let mut img = vec![0u8; 5 * 5];
        for y in 0..5 {
            img[y * 5] = 255;
        }
        let out = blur(&img, 5, 5);
        assert_eq!(out[2 * 5], ((6 * 16 * 255 + 128) >> 8) as u8);
    }

    #[test]
    fn spans_change_nothing_but_the_work() {
        // Sparse blobs near every border, through their exact spans and through full rows.
        let (w, h) = (37, 23);
        let mut state = 0x2545_f491_u32;
        let mut img = vec![0u8; w * h];
        for _ in 0..40 {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let (x, y) = ((state >> 8) as usize % w, (state >> 20) as usize % h);
            img[y * w + x] = 255;
        }
        let full = vec![
            Span {
                start: 0,
                end: w as u16
            };
            h
        ];
        let mut dense = vec![0; w * h];
        let mut out_spans = vec![Span::EMPTY; h];
        Blur5::new(w * h).run(
            GreyView {
                data: &img,
                width: w,
                height: h,
                stride: w,
            },
            &full,
            &mut GreyViewMut {
                data: &mut dense,
                width: w,
                height: h,
                stride: w,
            },
            &mut out_spans,
        );
        assert_eq!(blur(&img, w, h), dense);
    }
}
