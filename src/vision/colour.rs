//! Stage 2: which ROI pixels are road marking, one mask per [`LineKind`](super::LineKind).
//!
//! Two modes ([`MaskMode`]):
//! * `grey`, the paper: OpenCV's `cvtColor(RGB2GRAY)` luma (fixed point, 14-bit weights
//!   4899/9617/1868) and `grey >= grey_threshold`. Grey cannot tell yellow from white, so the
//!   region each mask covers is what separates them.
//! * `hsv`: OpenCV's 8-bit `cvtColor(RGB2HSV)` (H 0..=180, exact integer port with its division
//!   tables) and `inRange` with the configured inclusive bands (dt-core's presets).
//!
//! * `adaptive` (the default): the same HSV bands, on colours first balanced against the
//!   frame's own road ([`Balance`]), and a pixel yellow enough for the yellow band is never
//!   white (pale yellow dashes pass a white band's low saturation).
//!
//! A mask byte is 255 (marking) or 0. Only the columns of the marking's region are written; the
//! rest of the buffer stays 0 and is never read by the later stages.

use std::ops::Range;

use super::spans::{Span, nonzero_span};
use crate::config::{MaskMode, VisionConfig};

/// `adaptive` mode: a pixel of the yellow band's hue with at least this saturation is not
/// white (a grey tape reads S ≤ ~25 after balancing; the gym's palest dashes S ≈ 70).
const YELLOWISH_S: u8 = 40;

/// OpenCV's `hsv_shift`: the division tables are Q12.
const HSV_SHIFT: u32 = 12;

/// The mask classifier, with OpenCV's HSV division tables built once.
#[derive(Clone, Debug)]
pub struct ColourMasks {
    mode: MaskMode,
    grey_threshold: u8,
    /// [low, high] HSV bands per [`LineKind::index`](super::LineKind::index).
    bands: [[[u8; 3]; 2]; 2],
    /// Per `V << 8 | (V − min(R, G, B))`: bit [`LineKind::index`](super::LineKind::index) set
    /// when that marking's S and V bands hold the pixel. S is a function of V and that
    /// difference alone (`(diff · sdiv[V] + 2^11) >> 12`), so one load replaces the saturation's
    /// multiply and four compares per pixel (the mask stage: 30 against 43 µs per frame at the
    /// default config, against two per-V ranges of the difference). 64 KiB, of which a frame
    /// touches the few hundred bytes of its colours; an array, so the `u8`-built index needs no
    /// bounds check.
    sv_kinds: Box<[u8; 1 << 16]>,
    /// No pixel darker than this (V = max(R, G, B)) is any marking: the lowest V band, or the
    /// grey threshold (grey ≤ V). The dark floor, most of every frame, is rejected on it alone.
    v_floor: u8,
    /// Bit [`LineKind::index`](super::LineKind::index) set for each marking whose hue band is
    /// not all hues (dt-core's white is): only those need the hue computed.
    needs_hue: u8,
    sdiv: [i32; 256],
    hdiv: [i32; 256],
    /// `adaptive` mode: this frame's colour balance.
    balance: Balance,
    /// The V floor of the bands, before balancing (the balanced floor, see `v_floor`).
    band_v_floor: u8,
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
        let bands = [
            [cfg.yellow_hsv_low, cfg.yellow_hsv_high],
            [cfg.white_hsv_low, cfg.white_hsv_high],
        ];
        let v_floor = match cfg.mask {
            MaskMode::Grey => cfg.grey_threshold,
            MaskMode::Hsv | MaskMode::Adaptive => bands[0][0][2].min(bands[1][0][2]),
        };
        let saturation =
            |diff: usize, v: usize| (diff as i32 * sdiv[v] + (1 << (HSV_SHIFT - 1))) >> HSV_SHIFT;
        let mut sv_kinds = Box::new([0u8; 1 << 16]);
        for v in 0..256 {
            for diff in 0..=v {
                let sv = [saturation(diff, v), v as i32];
                for (k, [low, high]) in bands.iter().enumerate() {
                    if (0..2).all(|c| sv[c] >= low[c + 1] as i32 && sv[c] <= high[c + 1] as i32) {
                        sv_kinds[v << 8 | diff] |= 1 << k;
                    }
                }
            }
        }
        ColourMasks {
            mode: cfg.mask,
            grey_threshold: cfg.grey_threshold,
            v_floor,
            bands,
            sv_kinds,
            needs_hue: (0..2)
                .filter(|&k| !(bands[k][0][0] == 0 && bands[k][1][0] >= 180))
                .fold(0, |bits, k| bits | 1 << k),
            sdiv,
            hdiv,
            balance: Balance::identity([bands[0][0][0], bands[0][1][0]]),
            band_v_floor: v_floor,
        }
    }

    /// The colour balance of the last frame (`adaptive` mode; the identity in the others).
    pub fn balance(&self) -> &Balance {
        &self.balance
    }

    /// OpenCV `COLOR_RGB2HSV` of one 8-bit pixel: [H 0..=180, S, V].
    #[inline]
    pub fn hsv(&self, r: u8, g: u8, b: u8) -> [u8; 3] {
        let (r, g, b) = (r as i32, g as i32, b as i32);
        let v = r.max(g).max(b);
        let diff = v - r.min(g).min(b);
        let half = 1 << (HSV_SHIFT - 1);
        let s = (diff * self.sdiv[v as usize] + half) >> HSV_SHIFT;
        [self.hue(r, g, b, v, diff), s as u8, v as u8]
    }

    /// OpenCV's 8-bit hue, from V and `diff = V − min`.
    #[inline]
    fn hue(&self, r: i32, g: i32, b: i32, v: i32, diff: i32) -> u8 {
        let vr = if v == r { -1 } else { 0 };
        let vg = if v == g { -1 } else { 0 };
        let half = 1 << (HSV_SHIFT - 1);
        let h = (vr & (g - b)) + (!vr & ((vg & (b - r + 2 * diff)) + (!vg & (r - g + 4 * diff))));
        let mut h = (h * self.hdiv[diff as usize] + half) >> HSV_SHIFT;
        if h < 0 {
            h += 180;
        }
        h as u8
    }

    /// OpenCV `COLOR_RGB2GRAY` of one pixel.
    #[inline]
    pub fn grey(r: u8, g: u8, b: u8) -> u8 {
        ((r as u32 * 4899 + g as u32 * 9617 + b as u32 * 1868 + (1 << 13)) >> 14) as u8
    }

    /// Which markings a pixel can be: bit [`LineKind::index`](super::LineKind::index) set for
    /// each. In HSV mode, V and S are checked through one load from `sv_kinds` and the hue only
    /// for a pixel that passed them (most of a road is dark floor, out of both V bands). Same
    /// result as converting and then `inRange` (tested against exactly that).
    #[inline]
    pub fn classify(&self, r: u8, g: u8, b: u8) -> u8 {
        match self.mode {
            MaskMode::Grey => {
                if Self::grey(r, g, b) >= self.grey_threshold {
                    0b11
                } else {
                    0
                }
            }
            MaskMode::Adaptive => {
                let [r, g, b] = self.balance.apply(r, g, b);
                let kinds = self.classify_hsv(r, g, b);
                if kinds & 0b10 == 0 {
                    return kinds;
                }
                // A pale yellow dash passes the white band's low saturation: a pixel of yellow
                // hue that is not grey is never white.
                let [h, s, _] = self.hsv(r, g, b);
                let [low, high] = self.bands[0];
                if is_yellowish([low[0], high[0]], h as f32, s as f32) || kinds & 1 != 0 {
                    kinds & 1
                } else {
                    kinds
                }
            }
            MaskMode::Hsv => self.classify_hsv(r, g, b),
        }
    }

    /// The HSV bands' verdict on one pixel (see [`Self::classify`]).
    #[inline]
    fn classify_hsv(&self, r: u8, g: u8, b: u8) -> u8 {
        let v = r.max(g).max(b);
        let diff = v - r.min(g).min(b);
        let mut kinds = self.sv_kinds[(v as usize) << 8 | diff as usize];
        if kinds & self.needs_hue != 0 {
            let h = self.hue(r as i32, g as i32, b as i32, v as i32, diff as i32);
            for (k, [low, high]) in self.bands.iter().enumerate() {
                if self.needs_hue & (1 << k) != 0 && (h < low[0] || h > high[0]) {
                    kinds &= !(1 << k);
                }
            }
        }
        kinds
    }

    /// Write both markings' masks of an RGB image (`width` px per row): each mask gets its
    /// marking's `regions` columns (255 marking, 0 not; `width` bytes per row). `row` is the
    /// working buffer, for at least `width` pixels. One pass over the union of the regions
    /// classifies each pixel once for both markings. `spans[k][y]` is set to the span of the
    /// marking pixels of mask `k`'s row `y`, relative to the region's first column (what the
    /// blur and Canny need to skip the rest). Budget: ~1 ns per pixel of that union.
    pub fn apply(
        &mut self,
        rgb: &[u8],
        width: usize,
        regions: [Range<usize>; 2],
        masks: [&mut [u8]; 2],
        row: &mut MaskRow,
        spans: [&mut [Span]; 2],
    ) {
        if self.mode == MaskMode::Adaptive {
            self.balance.estimate(rgb, width);
            self.v_floor = self.balance.raw_floor(self.band_v_floor);
        }
        let union = regions[0].start.min(regions[1].start)..regions[0].end.max(regions[1].end);
        let [yellow, white] = masks;
        let [yellow_spans, white_spans] = spans;
        let rows = rgb.chunks_exact(width * 3).zip(
            yellow
                .chunks_exact_mut(width)
                .zip(white.chunks_exact_mut(width)),
        );
        let kinds = &mut row.kinds[..width];
        let over_floor = &mut row.over_floor[..union.len() * 3];
        for ((src, (y_row, w_row)), row_spans) in
            rows.zip(yellow_spans.iter_mut().zip(white_spans.iter_mut()))
        {
            let src = &src[union.start * 3..union.end * 3];
            // Only the 8-pixel groups holding a byte bright enough for some marking are
            // classified: the brightest byte bounds every pixel's V. On a dark floor that leaves
            // the tape and little else. The test is a saturating subtract over the row (16 bytes
            // an instruction) and an OR of each group's three words: a vectorised `max` fold per
            // group, with its horizontal reduction, was half the stage's time.
            for (o, &v) in over_floor.iter_mut().zip(src) {
                *o = v.saturating_sub(self.v_floor.wrapping_sub(1)) | (self.v_floor == 0) as u8;
            }
            let in_union = &mut kinds[union.clone()];
            in_union.fill(0);
            // Per marking, the first and one past the last group (of the union) it is found in.
            let mut found = [(usize::MAX, 0usize); 2];
            // Within a group, a pixel none of whose bytes reaches the floor is no marking
            // (its `kinds` stays 0): at the tape's edges half a group's pixels are floor.
            let mut classify_group = |g: usize, px: &[u8], over: &[u8]| {
                let mut any = 0;
                let pixels = px.chunks_exact(3).zip(over.chunks_exact(3));
                for (k, (p, o)) in in_union[g * 8..].iter_mut().zip(pixels) {
                    if o[0] | o[1] | o[2] != 0 {
                        *k = self.classify(p[0], p[1], p[2]);
                        any |= *k;
                    }
                }
                for (bit, (lo, hi)) in found.iter_mut().enumerate() {
                    if (any >> bit) & 1 != 0 {
                        *lo = (*lo).min(g);
                        *hi = g + 1;
                    }
                }
            };
            let word = |b: &[u8], k: usize| {
                u64::from_ne_bytes(b[k * 8..k * 8 + 8].try_into().unwrap_or_default())
            };
            let groups = over_floor.chunks_exact(24);
            let tail = groups.remainder();
            for (g, over) in groups.enumerate() {
                if word(over, 0) | word(over, 1) | word(over, 2) != 0 {
                    classify_group(g, &src[g * 24..g * 24 + 24], over);
                }
            }
            if tail.iter().any(|&o| o != 0) {
                let g = src.len() / 24;
                classify_group(g, &src[g * 24..], tail);
            }
            let targets = [(y_row, row_spans.0), (w_row, row_spans.1)];
            for (bit, ((row, span), cols)) in targets.into_iter().zip(&regions).enumerate() {
                for (m, &k) in row[cols.clone()].iter_mut().zip(&kinds[cols.clone()]) {
                    *m = ((k >> bit) & 1).wrapping_neg();
                }
                let (lo, hi) = found[bit];
                if lo >= hi {
                    *span = Span::EMPTY;
                    continue;
                }
                // The mask row's exact span, looked for only from the first to the last group
                // holding the marking (the region's columns of them).
                let region_col = |g: usize| (union.start + g * 8).clamp(cols.start, cols.end);
                let window = region_col(lo)..region_col(hi);
                let offset = (window.start - cols.start) as u16;
                let marked = nonzero_span(&row[window]);
                *span = if marked.is_empty() {
                    Span::EMPTY
                } else {
                    Span {
                        start: marked.start + offset,
                        end: marked.end + offset,
                    }
                };
            }
        }
    }
}

/// The `adaptive` mode's colour balance, estimated from each frame before its masks: per
/// channel, a gain that makes the road's median colour grey (a coloured light tints the road as
/// much as the tape; the road is most of the region of interest), unless those gains would take
/// the frame's brightest pale samples (white tape, glare; yellow tape is bright but saturated
/// under any light) out of white while they are neutral or only faintly tinted and not yellow:
/// then the road is coloured paint (a dark blue, green or purple mat), or the camera sees it far
/// more coloured than the tape (a cool lamp on a blue-grey mat), so the gains keep those brights
/// white instead. Then one contrast stretch of all channels that puts the road at
/// [`Balance::ROAD_LEVEL`] and the frame's brightest percentile at [`Balance::BRIGHT_LEVEL`]
/// (a dark room's white tape becomes as bright as a lit one's). The bands then hold in any
/// light. Three 256-byte tables applied per pixel; estimated from a 1-in-16 sample of the pixels
/// (~2400 at the default config, a few µs, one pass). As
/// dt-core's anti-instagram, but per frame and without its k-means.
#[derive(Clone, Debug)]
pub struct Balance {
    /// Per channel, raw byte → balanced byte.
    tables: [[u8; 256]; 3],
    /// Sample histograms per channel, of the brightest channel, and of the brightest channel
    /// of the pale samples.
    histograms: [[u32; 256]; 5],
    /// The yellow band's hues (OpenCV units), for [`Balance::whitens`].
    yellow_hue: [u8; 2],
    /// Per brightest-channel value, the channel sums of the pale samples with that value.
    pale_sums: [[u32; 3]; 256],
}

impl Balance {
    /// Where the road's median lands after balancing.
    pub const ROAD_LEVEL: f32 = 40.0;
    /// Where the brightest [`Balance::BRIGHT_FRACTION`] of the samples begins after balancing.
    pub const BRIGHT_LEVEL: f32 = 230.0;
    /// The brightest fraction of the samples taken as the markings' level.
    pub const BRIGHT_FRACTION: f32 = 0.01;
    /// Largest contrast stretch: a frame with nothing bright is not stretched into noise.
    pub const MAX_STRETCH: f32 = 4.0;
    /// Channel gains are kept within [1/MAX_GAIN, MAX_GAIN].
    pub const MAX_GAIN: f32 = 2.5;
    /// The brightest pale samples are neutral (white tape under a white light, or clipped)
    /// below this HSV saturation of their mean colour.
    pub const NEUTRAL_SATURATION: f32 = 0.2;
    /// Road gains that would raise neutral brights to this saturation are taken for coloured
    /// paint, not light: the white band ends at 100 of 255 (0.39).
    pub const WHITE_SATURATION: f32 = 0.35;
    /// Pale brights up to this saturation, not yellow, are taken for white tape under a tinted
    /// light when the road's gains would take them out of white (a cool lamp on a blue-grey
    /// mat: the road reads far bluer than the tape, and its gains tint the tape yellow). More
    /// strongly tinted brights are left to the road's gains: a coloured light tints both alike.
    pub const TINTED_WHITE_SATURATION: f32 = 0.25;
    /// The fewest pale bright samples that tell the light's colour (of ~2400 at the default
    /// config; the brightest percentile is ~24).
    pub const MIN_PALE_BRIGHTS: u32 = 8;

    /// The identity balance, for masks whose yellow band spans the hues `yellow_hue`.
    pub fn identity(yellow_hue: [u8; 2]) -> Balance {
        let mut id = [0u8; 256];
        for (i, v) in id.iter_mut().enumerate() {
            *v = i as u8;
        }
        Balance {
            tables: [id; 3],
            histograms: [[0; 256]; 5],
            yellow_hue,
            pale_sums: [[0; 3]; 256],
        }
    }

    #[inline]
    pub fn apply(&self, r: u8, g: u8, b: u8) -> [u8; 3] {
        [
            self.tables[0][r as usize],
            self.tables[1][g as usize],
            self.tables[2][b as usize],
        ]
    }

    /// The smallest raw byte that some channel balances to at least `floor`: a raw pixel
    /// none of whose bytes reaches it is below `floor` after balancing too.
    pub fn raw_floor(&self, floor: u8) -> u8 {
        (0..3)
            .filter_map(|c| self.tables[c].iter().position(|&v| v >= floor))
            .min()
            .unwrap_or(255) as u8
    }

    /// Estimate the balance of an RGB image of `width` px per row from every 4th pixel of
    /// every 4th row. Allocation-free.
    pub fn estimate(&mut self, rgb: &[u8], width: usize) {
        for h in self.histograms.iter_mut() {
            h.fill(0);
        }
        self.pale_sums.fill([0; 3]);
        let mut n = 0u32;
        for row in rgb.chunks_exact(width * 3).step_by(4) {
            for p in row.chunks_exact(3).step_by(4) {
                for (h, &v) in self.histograms.iter_mut().zip(p) {
                    h[v as usize] += 1;
                }
                let max = p[0].max(p[1]).max(p[2]) as usize;
                self.histograms[3][max] += 1;
                if is_pale(p) {
                    self.histograms[4][max] += 1;
                    for (s, &v) in self.pale_sums[max].iter_mut().zip(p) {
                        *s += v as u32;
                    }
                }
                n += 1;
            }
        }
        if n == 0 {
            return;
        }
        let percentile = |h: &[u32; 256], q: f32| percentile_of(h, n, q);
        let road = [0, 1, 2].map(|c| percentile(&self.histograms[c], 0.5));
        let bright = percentile(&self.histograms[3], 1.0 - Self::BRIGHT_FRACTION);
        let grey = road.iter().map(|&v| v as f32).sum::<f32>() / 3.0;
        let gains_to_grey = |colour: [f32; 3]| {
            let mean = colour.iter().sum::<f32>() / 3.0;
            colour.map(|v| (mean.max(1.0) / v.max(1.0)).clamp(1.0 / Self::MAX_GAIN, Self::MAX_GAIN))
        };
        let road_gains = gains_to_grey(road.map(|v| v as f32));
        // The light's colour shows in the brightest of the samples that are not strongly
        // coloured: yellow tape is bright and saturated under any light.
        let pale = self.histograms[4].iter().sum::<u32>();
        let pale_bright = percentile_of(&self.histograms[4], pale, 1.0 - Self::BRIGHT_FRACTION);
        let brights = self.pale_mean_at_least(pale_bright);
        let gains = match brights {
            Some(brights)
                if !self.whitens([0, 1, 2].map(|c| brights[c] * road_gains[c]))
                    && (saturation(brights) < Self::NEUTRAL_SATURATION
                        || self.whitish(brights, Self::TINTED_WHITE_SATURATION)) =>
            {
                gains_to_grey(brights)
            }
            _ => road_gains,
        };
        let span = (bright as f32 - grey).max(1.0);
        let stretch = ((Self::BRIGHT_LEVEL - Self::ROAD_LEVEL) / span).min(Self::MAX_STRETCH);
        for (table, gain) in self.tables.iter_mut().zip(gains) {
            for (x, out) in table.iter_mut().enumerate() {
                let v = (x as f32 * gain - grey) * stretch + Self::ROAD_LEVEL;
                *out = v.clamp(0.0, 255.0) as u8;
            }
        }
    }

    /// Whether the masks would take a balanced `colour` for white: below the white band's
    /// saturation, and not tinted towards yellow (which [`ColourMasks::classify`] never takes
    /// for white).
    fn whitens(&self, colour: [f32; 3]) -> bool {
        self.whitish(colour, Self::WHITE_SATURATION)
    }

    /// Whether `colour` is below `max_saturation` and not tinted towards yellow.
    fn whitish(&self, colour: [f32; 3], max_saturation: f32) -> bool {
        let s = saturation(colour);
        s < max_saturation && !is_yellowish(self.yellow_hue, hue(colour), s * 255.0)
    }

    /// Mean colour of the pale samples of [`Balance::estimate`] whose brightest channel
    /// reaches `level`, or `None` if there are fewer than [`Balance::MIN_PALE_BRIGHTS`].
    fn pale_mean_at_least(&self, level: u8) -> Option<[f32; 3]> {
        let (mut sum, mut count) = ([0u32; 3], 0u32);
        for v in level as usize..256 {
            count += self.histograms[4][v];
            for (s, &add) in sum.iter_mut().zip(&self.pale_sums[v]) {
                *s += add;
            }
        }
        (count >= Self::MIN_PALE_BRIGHTS).then(|| sum.map(|s| s as f32 / count as f32))
    }
}

/// Whether a colour of hue `h` (OpenCV units, 0..180) and saturation `s` (0..255) is tinted
/// towards yellow: within the yellow band's hues `yellow_hue` and at least [`YELLOWISH_S`]
/// saturated. The adaptive masks never take such a pixel for white.
fn is_yellowish(yellow_hue: [u8; 2], h: f32, s: f32) -> bool {
    (yellow_hue[0] as f32..=yellow_hue[1] as f32).contains(&h) && s >= YELLOWISH_S as f32
}

/// Whether an RGB sample is pale: HSV saturation below 0.5.
fn is_pale(p: &[u8]) -> bool {
    let max = p[0].max(p[1]).max(p[2]) as u32;
    let min = p[0].min(p[1]).min(p[2]) as u32;
    2 * (max - min) < max
}

/// The smallest value at or below which a share `q` of the `n` samples of `h` lie.
fn percentile_of(h: &[u32; 256], n: u32, q: f32) -> u8 {
    let target = (q * n as f32).ceil().max(1.0) as u32;
    let mut sum = 0;
    for (v, &count) in h.iter().enumerate() {
        sum += count;
        if sum >= target {
            return v as u8;
        }
    }
    255
}

/// HSV hue of a colour in OpenCV's units (0..180).
fn hue(c: [f32; 3]) -> f32 {
    let [r, g, b] = c;
    let max = r.max(g).max(b);
    let diff = max - r.min(g).min(b);
    if diff <= 0.0 {
        return 0.0;
    }
    let degrees = if max == r {
        60.0 * (g - b) / diff
    } else if max == g {
        120.0 + 60.0 * (b - r) / diff
    } else {
        240.0 + 60.0 * (r - g) / diff
    };
    degrees.rem_euclid(360.0) / 2.0
}

/// HSV saturation of a colour, 0..=1: (max − min) / max.
fn saturation(c: [f32; 3]) -> f32 {
    let max = c.iter().cloned().fold(0.0, f32::max);
    let min = c.iter().cloned().fold(f32::MAX, f32::min);
    if max > 0.0 { (max - min) / max } else { 0.0 }
}

/// One ROI row's working buffers for [`ColourMasks::apply`], sized at start-up.
#[derive(Clone, Debug)]
pub struct MaskRow {
    /// [`ColourMasks::classify`] of each pixel.
    kinds: Vec<u8>,
    /// Each RGB byte less `v_floor − 1`, saturating: non-zero exactly where a byte reaches the
    /// floor.
    over_floor: Vec<u8>,
}

impl MaskRow {
    /// Buffers for rows of up to `width` pixels.
    pub fn new(width: usize) -> MaskRow {
        MaskRow {
            kinds: vec![0; width],
            over_floor: vec![0; width * 3],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::sim::world::scene::DEFAULT_PALETTE;
    use crate::vision::LineKind;

    impl ColourMasks {
        fn is_marking(&self, kind: LineKind, r: u8, g: u8, b: u8) -> bool {
            self.classify(r, g, b) & (1 << kind.index()) != 0
        }
    }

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
    fn classify_agrees_with_convert_then_in_range() {
        // The default bands and dt-core's default.yaml yellow (S and V bands that do not start
        // at 0), over every colour on a 3-level-step grid (5.6 M colours) plus the extremes.
        let mut hsv = Config::default().vision;
        hsv.mask = MaskMode::Hsv;
        let mut tight = hsv.clone();
        tight.yellow_hsv_low = [25, 140, 100];
        tight.yellow_hsv_high = [45, 255, 255];
        tight.white_hsv_low = [0, 0, 150];
        tight.white_hsv_high = [180, 60, 250];
        for cfg in [hsv, tight] {
            let m = ColourMasks::new(&cfg);
            let levels = (0..=255u8).step_by(3).chain([254, 255]);
            for r in levels.clone() {
                for g in levels.clone() {
                    for b in levels.clone() {
                        let hsv = m.hsv(r, g, b);
                        for kind in LineKind::BOTH {
                            let [low, high] = &m.bands[kind.index()];
                            let expect = (0..3).all(|c| hsv[c] >= low[c] && hsv[c] <= high[c]);
                            assert_eq!(m.is_marking(kind, r, g, b), expect, "{:?}", (r, g, b));
                        }
                    }
                }
            }
        }
    }

    /// A 64x32 road of `road` colour with white tape in columns 0..8 and yellow in 8..16, as
    /// balanced by the adaptive mode: the (white, yellow) verdicts of the masks on the tape.
    fn balanced_tape(road: [u8; 3], white: [u8; 3], yellow: [u8; 3]) -> (u8, u8) {
        let mut rgb = Vec::new();
        for _ in 0..32 {
            for x in 0..64 {
                rgb.extend_from_slice(match x {
                    0..8 => &white,
                    8..16 => &yellow,
                    _ => &road,
                });
            }
        }
        let mut m = ColourMasks::new(&Config::default().vision);
        m.balance.estimate(&rgb, 64);
        let is = |c: [u8; 3]| m.classify(c[0], c[1], c[2]);
        (is(white), is(yellow))
    }

    #[test]
    fn a_light_cast_on_road_and_tape_is_taken_out() {
        // A blue light: the road and the white tape alike are bluish.
        let tint = |c: [f32; 3]| [c[0] * 0.8, c[1] * 0.9, (c[2] * 1.3).min(255.0)].map(|v| v as u8);
        let (white, yellow) = balanced_tape(
            tint([30.0; 3]),
            tint([200.0; 3]),
            tint([220.0, 200.0, 40.0]),
        );
        assert_eq!((white, yellow), (0b10, 0b01));
    }

    #[test]
    fn a_coloured_road_under_white_light_keeps_white_tape_white() {
        // Green paint under a white light: neutral tape. Balancing the road to grey would turn
        // the white magenta and the yellow orange (seen in the randomised simulator).
        let (white, yellow) = balanced_tape([22, 50, 22], [250, 250, 250], [228, 223, 29]);
        assert_eq!((white, yellow), (0b10, 0b01));
    }

    #[test]
    fn a_faintly_coloured_road_does_not_tint_white_tape_yellow() {
        // A pale purple mat (simulator seed 2, run 5): its gains would only tint the tape
        // (saturation ~0.2, within the white band) but towards yellow, which is never white.
        let (white, yellow) = balanced_tape([95, 92, 126], [220, 221, 221], [210, 200, 40]);
        assert_eq!((white, yellow), (0b10, 0b01));
    }

    #[test]
    fn white_tape_under_a_cool_light_on_a_bluer_road_stays_white() {
        // A cool lamp on a blue-grey mat (the real frame lx_03): the tape is faintly blue
        // (saturation 0.22), the road far bluer. The road's gains would tint the tape yellow.
        let (white, yellow) = balanced_tape([61, 65, 100], [180, 180, 232], [205, 180, 70]);
        assert_eq!((white, yellow), (0b10, 0b01));
    }

    #[test]
    fn yellow_tape_brighter_than_the_white_does_not_hide_a_white_light() {
        // A purple mat; the yellow tape is the brightest thing in view. The light is told by the
        // brightest pale samples (the white tape), not by the yellow: balancing to the road
        // would turn the yellow green.
        let (white, yellow) = balanced_tape([56, 30, 46], [210, 210, 208], [253, 241, 6]);
        assert_eq!((white, yellow), (0b10, 0b01));
        assert!(is_pale(&[210, 210, 208]) && is_pale(&[56, 30, 46]));
        assert!(!is_pale(&[253, 241, 6]), "no overflow in 2 · (max − min)");
    }

    #[test]
    fn apply_writes_only_each_region() {
        let mut cfg = Config::default().vision;
        cfg.mask = MaskMode::Grey;
        let mut m = ColourMasks::new(&cfg);
        let mut rgb = [255u8; 4 * 2 * 3];
        rgb[3..6].fill(0);
        rgb[15..18].fill(0);
        let (mut yellow, mut white, mut row) = ([7u8; 8], [7u8; 8], MaskRow::new(4));
        let (mut y_spans, mut w_spans) = ([Span::EMPTY; 2], [Span::EMPTY; 2]);
        m.apply(
            &rgb,
            4,
            [0..2, 1..3],
            [&mut yellow, &mut white],
            &mut row,
            [&mut y_spans, &mut w_spans],
        );
        assert_eq!(yellow, [255, 0, 7, 7, 255, 0, 7, 7]);
        assert_eq!(white, [7, 0, 255, 7, 7, 0, 255, 7]);
        // Region-relative and exact: yellow's marking at column 0, white's at 2 (region column
        // 1), though the marking pixels of the union run from 0 to 3.
        let span = |start, end| Span { start, end };
        assert_eq!(y_spans, [span(0, 1), span(0, 1)]);
        assert_eq!(w_spans, [span(1, 2), span(1, 2)]);
    }
}
