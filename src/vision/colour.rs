//! Stage 2: which ROI pixels are road marking, one mask per [`LineKind`].
//!
//! Two modes ([`MaskMode`]):
//! * `grey`, the paper: OpenCV's `cvtColor(RGB2GRAY)` luma (fixed point, 14-bit weights
//!   4899/9617/1868) and `grey >= grey_threshold`. Grey cannot tell yellow from white, so the
//!   region each mask covers is what separates them.
//! * `hsv`: OpenCV's 8-bit `cvtColor(RGB2HSV)` (H 0..=180, exact integer port with its division
//!   tables) and `inRange` with the configured inclusive bands (dt-core's presets).
//!
//! A mask byte is 255 (marking) or 0. Only the columns of the marking's region are written; the
//! rest of the buffer stays 0 and is never read by the later stages.

use std::ops::Range;

use super::LineKind;
use crate::config::{MaskMode, VisionConfig};

/// OpenCV's `hsv_shift`: the division tables are Q12.
const HSV_SHIFT: u32 = 12;

/// The mask classifier, with OpenCV's HSV division tables built once.
#[derive(Clone, Debug)]
pub struct ColourMasks {
    mode: MaskMode,
    grey_threshold: u8,
    /// [low, high] HSV bands per [`LineKind::index`].
    bands: [[[u8; 3]; 2]; 2],
    sdiv: [i32; 256],
    hdiv: [i32; 256],
}

impl ColourMasks {
    pub fn new(cfg: &VisionConfig) -> ColourMasks {
        let mut sdiv = [0i32; 256];
        let mut hdiv = [0i32; 256];
        for i in 1..256 {
            // saturate_cast<int>(double) rounds half to even.
            sdiv[i] = ((255u32 << HSV_SHIFT) as f64 / i as f64).round_ties_even() as i32;
            hdiv[i] = ((180u32 << HSV_SHIFT) as f64 / (6.0 * i as f64)).round_ties_even() as i32;
        }
        ColourMasks {
            mode: cfg.mask,
            grey_threshold: cfg.grey_threshold,
            bands: [
                [cfg.yellow_hsv_low, cfg.yellow_hsv_high],
                [cfg.white_hsv_low, cfg.white_hsv_high],
            ],
            sdiv,
            hdiv,
        }
    }

    /// OpenCV `COLOR_RGB2HSV` of one 8-bit pixel: [H 0..=180, S, V].
    #[inline]
    pub fn hsv(&self, r: u8, g: u8, b: u8) -> [u8; 3] {
        let (r, g, b) = (r as i32, g as i32, b as i32);
        let v = r.max(g).max(b);
        let diff = v - r.min(g).min(b);
        let vr = if v == r { -1 } else { 0 };
        let vg = if v == g { -1 } else { 0 };
        let half = 1 << (HSV_SHIFT - 1);
        let s = (diff * self.sdiv[v as usize] + half) >> HSV_SHIFT;
        let h = (vr & (g - b)) + (!vr & ((vg & (b - r + 2 * diff)) + (!vg & (r - g + 4 * diff))));
        let mut h = (h * self.hdiv[diff as usize] + half) >> HSV_SHIFT;
        if h < 0 {
            h += 180;
        }
        [h as u8, s as u8, v as u8]
    }

    /// OpenCV `COLOR_RGB2GRAY` of one pixel.
    #[inline]
    pub fn grey(r: u8, g: u8, b: u8) -> u8 {
        ((r as u32 * 4899 + g as u32 * 9617 + b as u32 * 1868 + (1 << 13)) >> 14) as u8
    }

    /// Whether a pixel is `kind` marking. The V and S bands are checked before the hue is
    /// computed: most of a road is dark floor, rejected by V alone. Same result as converting
    /// and then `inRange`.
    #[inline]
    pub fn is_marking(&self, kind: LineKind, r: u8, g: u8, b: u8) -> bool {
        match self.mode {
            MaskMode::Grey => Self::grey(r, g, b) >= self.grey_threshold,
            MaskMode::Hsv => {
                let [low, high] = &self.bands[kind.index()];
                let v = r.max(g).max(b);
                if v < low[2] || v > high[2] {
                    return false;
                }
                let diff = (v - r.min(g).min(b)) as i32;
                let half = 1 << (HSV_SHIFT - 1);
                let s = ((diff * self.sdiv[v as usize] + half) >> HSV_SHIFT) as u8;
                if s < low[1] || s > high[1] {
                    return false;
                }
                let h = self.hsv(r, g, b)[0];
                h >= low[0] && h <= high[0]
            }
        }
    }

    /// Write the `kind` mask of the `columns` of an RGB image (`width` px per row) into `mask`
    /// (`width` bytes per row). Budget: ~3 ns per pixel of the region (one HSV conversion).
    pub fn apply(
        &self,
        kind: LineKind,
        rgb: &[u8],
        width: usize,
        columns: Range<usize>,
        mask: &mut [u8],
    ) {
        for (src, dst) in rgb
            .chunks_exact(width * 3)
            .zip(mask.chunks_exact_mut(width))
        {
            let src = &src[columns.start * 3..columns.end * 3];
            for (m, p) in dst[columns.clone()].iter_mut().zip(src.chunks_exact(3)) {
                *m = if self.is_marking(kind, p[0], p[1], p[2]) {
                    255
                } else {
                    0
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::hal::scene::DEFAULT_PALETTE;

    #[test]
    fn dt_core_bands_separate_the_default_tape_colours() {
        let masks = ColourMasks::new(&Config::default().vision);
        let [floor, white, yellow, ..] = DEFAULT_PALETTE;
        let is = |k, c: [u8; 3]| masks.is_marking(k, c[0], c[1], c[2]);
        assert!(is(LineKind::Yellow, yellow) && !is(LineKind::White, yellow));
        assert!(is(LineKind::White, white) && !is(LineKind::Yellow, white));
        assert!(!is(LineKind::White, floor) && !is(LineKind::Yellow, floor));
    }

    #[test]
    fn hsv_has_opencv_units() {
        let m = ColourMasks::new(&Config::default().vision);
        assert_eq!(m.hsv(255, 0, 0), [0, 255, 255]);
        assert_eq!(m.hsv(0, 255, 0), [60, 255, 255]);
        assert_eq!(m.hsv(0, 0, 255), [120, 255, 255]);
        assert_eq!(m.hsv(255, 255, 0), [30, 255, 255]);
        assert_eq!(m.hsv(0, 0, 0), [0, 0, 0]);
        assert_eq!(m.hsv(128, 128, 128), [0, 0, 128]);
    }

    #[test]
    fn the_early_exits_agree_with_convert_then_in_range() {
        let m = ColourMasks::new(&Config::default().vision);
        let mut seed = 12345u32;
        for _ in 0..20000 {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let [r, g, b, _] = seed.to_le_bytes();
            let hsv = m.hsv(r, g, b);
            for kind in LineKind::BOTH {
                let [low, high] = &m.bands[kind.index()];
                let expect = (0..3).all(|c| hsv[c] >= low[c] && hsv[c] <= high[c]);
                assert_eq!(m.is_marking(kind, r, g, b), expect, "{:?}", (r, g, b));
            }
        }
    }

    #[test]
    fn apply_writes_only_the_region() {
        let mut cfg = Config::default().vision;
        cfg.mask = MaskMode::Grey;
        let m = ColourMasks::new(&cfg);
        let rgb = [255u8; 4 * 2 * 3];
        let mut mask = [7u8; 8];
        m.apply(LineKind::White, &rgb, 4, 1..3, &mut mask);
        assert_eq!(mask, [7, 255, 255, 7, 7, 255, 255, 7]);
    }
}
