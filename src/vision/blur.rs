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
    tmp: Vec<u16>,
}

impl Blur5 {
    pub fn new(max_pixels: usize) -> Blur5 {
        Blur5 {
            tmp: vec![0; max_pixels],
        }
    }

    /// Blur `src` into `dst` (same width and height, both at least 3×3). Panics if the image is
    /// larger than the buffer this was made for. Budget: ~1 ns per pixel (two 5-tap passes).
    pub fn run(&mut self, src: GreyView<'_>, dst: &mut GreyViewMut<'_>) {
        let (w, h) = (src.width, src.height);
        assert!(w >= 3 && h >= 3, "blur needs at least 3x3, got {w}x{h}");
        assert_eq!((dst.width, dst.height), (w, h));
        let tmp = &mut self.tmp[..w * h];
        // Horizontal pass: interior without index arithmetic, the two columns at each border
        // reflected.
        for (y, t) in tmp.chunks_exact_mut(w).enumerate() {
            let s = src.row(y);
            let edge = |x: usize| -> u16 {
                (0..5)
                    .map(|k| K[k] * s[reflect101(x as isize + k as isize - 2, w)] as u16)
                    .sum()
            };
            if w >= 5 {
                for (o, win) in t[2..w - 2].iter_mut().zip(s.windows(5)) {
                    *o = win[0] as u16
                        + 4 * win[1] as u16
                        + 6 * win[2] as u16
                        + 4 * win[3] as u16
                        + win[4] as u16;
                }
            }
            for x in [0, 1, w.saturating_sub(2), w - 1] {
                if x < 2 || x >= w - 2 {
                    t[x] = edge(x);
                }
            }
        }
        // Vertical pass over five row slices at a time.
        for y in 0..h {
            let r = |k: isize| {
                let yy = reflect101(y as isize + k, h);
                &tmp[yy * w..yy * w + w]
            };
            let (a, b, c, d, e) = (r(-2), r(-1), r(0), r(1), r(2));
            let out = dst.row_mut(y);
            for x in 0..w {
                let sum = a[x] + 4 * b[x] + 6 * c[x] + 4 * d[x] + e[x] + 128;
                out[x] = (sum >> 8) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blur(src: &[u8], w: usize, h: usize) -> Vec<u8> {
        let mut dst = vec![0; w * h];
        Blur5::new(w * h).run(
            GreyView {
                data: src,
                width: w,
                height: h,
                stride: w,
            },
            &mut GreyViewMut {
                data: &mut dst,
                width: w,
                height: h,
                stride: w,
            },
        );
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
}
