//! Stage 2a (`white_contrast`): a run of white mask pixels along a row stays only if one of its
//! ends is a sharp edge, as tape's are and a glare spot's are not.
//!
//! A glare spot on the road (a lamp's reflection) is bright and colourless, so it passes the
//! white band; Hough rings it with segments and the lane fit takes them for the edge line. Its
//! size is no help (near the robot it is as wide as the tape), nor is its contrast (tape inside
//! a strong glare stands out by barely a tenth). But its brightness falls off as a ramp, and
//! tape ends in a step: past the end of a tape's run, V has dropped [`NEAR_PX`] out nearly as
//! much as [`FAR_PX`] out; past the end of a glare's run, the drop keeps growing with distance.
//! So an end is sharp when V drops by a tenth of the run's V (and by 12 levels, for noise)
//! within `NEAR_PX` (the darker of the pixels `NEAR_PX` and `NEAR_PX + 1` out: a Bayer cell
//! half on the tape can straddle either), and that near drop is at least 3/5 of the drop at
//! `FAR_PX`.

use std::ops::Range;

use super::spans::{Runs, Span};

/// Where past a run's end the step is measured \[ROI px\]: a blurred tape edge spreads over a
/// pixel or two...
pub const NEAR_PX: usize = 2;
/// ...and where the ramp of a glare would have gone on falling.
pub const FAR_PX: usize = 8;
/// A sharp end drops V by at least this share (1/10) of the V just inside the run...
const STEP_SHARE: u32 = 10;
/// ...and by at least this many levels (sensor noise).
const MIN_STEP_LEVELS: u32 = 12;

/// The sharp-edge test of white runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct WhiteContrast;

impl WhiteContrast {
    /// Clear the runs of `white` (`width` px per row; its marking in `region`, its spans in the
    /// region's columns) neither of whose ends is a sharp edge in `rgb` (the ROI, RGB). Spans
    /// stay as they are (an upper bound is all the next stages need). Budget: one pass over
    /// each row's span and eight pixel reads per run, ≤ 10 µs per frame at the default config.
    /// No allocation.
    pub fn apply(
        &self,
        white: &mut [u8],
        rgb: &[u8],
        width: usize,
        region: &Range<usize>,
        spans: &[Span],
    ) {
        let value = |row: usize, x: usize| {
            let i = (row * width + x) * 3;
            rgb[i].max(rgb[i + 1]).max(rgb[i + 2]) as u32
        };
        // `inside` is V one pixel within the run's end, `near` and `far` V past it.
        let sharp = |inside: u32, near: u32, far: u32| {
            let (near_drop, far_drop) = (inside.saturating_sub(near), inside.saturating_sub(far));
            near_drop >= (inside / STEP_SHARE).max(MIN_STEP_LEVELS) && 5 * near_drop >= 3 * far_drop
        };
        for (y, (row, span)) in white.chunks_exact_mut(width).zip(spans).enumerate() {
            let cols = span.range();
            let (from, to) = (region.start + cols.start, region.start + cols.end);
            let mut runs = Runs::from(from);
            while let Some(run) = runs.next_in(&row[..to]) {
                let (start, last) = (run.start, run.end - 1);
                // Near: the darker of the pixels NEAR_PX and NEAR_PX + 1 out, since a pixel that
                // straddles the edge (a Bayer cell half on the tape) can sit at either.
                let left_sharp = start >= FAR_PX
                    && sharp(
                        value(y, (start + 1).min(last)),
                        value(y, start - NEAR_PX).min(value(y, start - NEAR_PX - 1)),
                        value(y, start - FAR_PX),
                    );
                let right_sharp = last + FAR_PX < width
                    && sharp(
                        value(y, last.saturating_sub(1).max(start)),
                        value(y, last + NEAR_PX).min(value(y, last + NEAR_PX + 1)),
                        value(y, last + FAR_PX),
                    );
                if !(left_sharp || right_sharp) {
                    row[run].fill(0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tape_stands_out_and_a_smooth_bright_spot_does_not() {
        let (w, h) = (320usize, 120usize);
        // A dark road with a tape 50 px wide at 40..90 (as wide as near rows see it), softened
        // by a one-pixel ramp at each edge, and a glare spot (a smooth bump of up to 190 over
        // the road, 40 px in radius) centred at (220, 60).
        let mut rgb = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let r2 = ((x as f64 - 220.0).powi(2) + (y as f64 - 60.0).powi(2)) / 1600.0;
                let road = 30.0 + 190.0 * (-r2).exp();
                let v = match x {
                    40 | 89 => 130.0,
                    41..89 => 235.0,
                    _ => road,
                };
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].fill(v as u8);
            }
        }
        // The white band's verdict: everything at V >= 150.
        let mut white: Vec<u8> = rgb
            .chunks(3)
            .map(|p| if p[0] >= 150 { 255 } else { 0 })
            .collect();
        let spans = vec![
            Span {
                start: 0,
                end: w as u16
            };
            h
        ];
        let spot = |white: &[u8]| {
            white[60 * w + 160..60 * w + 280]
                .iter()
                .filter(|&&m| m != 0)
                .count()
        };
        assert!(spot(&white) > 40, "{}", spot(&white));
        WhiteContrast.apply(&mut white, &rgb, w, &(0..w), &spans);
        for y in 0..h {
            assert!(
                white[y * w + 41..y * w + 89].iter().all(|&m| m != 0),
                "tape row {y}"
            );
        }
        assert_eq!(
            spot(&white),
            0,
            "the glare's widest row keeps {} px",
            spot(&white)
        );
    }
}
