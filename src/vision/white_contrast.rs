//! Stage 2a (`white_contrast`): a run of white mask pixels along a row stays only if it ends in
//! a sharp edge, as tape does and a glare spot does not.
//!
//! A glare spot on the road (a lamp's reflection) is bright and colourless, so it passes the
//! white band; Hough rings it with segments and the lane fit takes them for the edge line. Its
//! size is no help (near the robot it is as wide as the tape), nor is its contrast (tape inside
//! a strong glare stands out by barely a tenth). But its brightness falls off as a ramp, and
//! tape ends in a step: past the end of tape, V has dropped [`NEAR_PX`] out nearly as much as
//! [`FAR_PX`] out; past the end of a glare, the drop keeps growing with distance. So an end is
//! sharp when V drops by a tenth of the V inside (and by 12 levels, for noise) within `NEAR_PX`
//! (the darker of the pixels `NEAR_PX` and `NEAR_PX + 1` out: a Bayer cell half on the tape can
//! straddle either), that near drop is at least 3/5 of the drop at `FAR_PX`, and the drop at
//! `FAR_PX` is at least half the near one: past a tape's edge the road stays dark, past a dark
//! seam in the floor under a glare it is bright again a few pixels on.
//!
//! A run stays if either of its ends along the row is sharp, or if, from its middle column, the
//! mask's edges above and below it are both sharp (or one is and the other is past the image's
//! edge). The column test is what keeps tape that crosses the view nearly level (a far edge
//! line, a junction's crossing line): along the row, its one-pixel edge blur is stretched over
//! many pixels, and its run may end at the image border. A run that passes with no passed run
//! above or below it is dropped too: tape is continuous from row to row, and a glare's run
//! passes alone when its end meets a dark seam of the floor.

use std::ops::Range;

use super::spans::{Runs, Span};

/// Where past an end the step is measured \[ROI px\]: a blurred tape edge spreads over a pixel
/// or two...
pub const NEAR_PX: usize = 2;
/// ...and where the ramp of a glare would have gone on falling.
pub const FAR_PX: usize = 8;
/// A sharp end drops V by at least this share (1/10) of the V just inside...
const STEP_SHARE: u32 = 10;
/// ...and by at least this many levels (sensor noise).
const MIN_STEP_LEVELS: u32 = 12;
/// How far up or down from a run the column test looks for the mask's edge \[rows\], 40 % of
/// the ROI's height at the default config: a mask taller than that down the run's middle is no
/// tape crossing the view, and only the row test can keep it.
const MAX_COLUMN_REACH: usize = 48;
/// A marking pixel of the mask.
const MARKED: u8 = 255;
/// The mask value of a pixel whose run failed, until every run of the mask has been tested:
/// non-zero, so later runs' column tests still see the mask as it was classified.
const FAILED: u8 = 1;
/// The mask value of a pixel whose run passed but has no passed run above or below it, until
/// every run has been checked for that: it still counts as passed for its neighbours.
const ISOLATED: u8 = 2;

/// The sharp-edge test of white runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct WhiteContrast;

impl WhiteContrast {
    /// Clear the runs of `white` (`width` px per row; its marking in `region`, its spans in the
    /// region's columns) that pass neither the row test nor the column test above, on V of
    /// `rgb` (the ROI, RGB), and the passed runs with no passed run above or below them. Spans
    /// stay as they are (an upper bound is all the next stages need). Budget: one pass over
    /// each row's span, eight pixel reads per run along the row and up to 2 ×
    /// `MAX_COLUMN_REACH` mask reads for the column; a second pass over the spans that reads
    /// each passed run's neighbouring rows; a third to clear. No allocation.
    pub fn apply(
        &self,
        white: &mut [u8],
        rgb: &[u8],
        width: usize,
        region: &Range<usize>,
        spans: &[Span],
    ) {
        let height = spans.len().min(white.len() / width.max(1));
        let value = |row: usize, x: usize| {
            let i = (row * width + x) * 3;
            rgb[i].max(rgb[i + 1]).max(rgb[i + 2]) as u32
        };
        // A row's span, in the mask's columns.
        let row_cols = |span: &Span| {
            let cols = span.range();
            region.start + cols.start..region.start + cols.end
        };
        for (y, span) in spans.iter().enumerate().take(height) {
            let cols = row_cols(span);
            let mut runs = Runs::from(cols.start);
            while let Some(run) = runs.next_in(&white[y * width..y * width + cols.end]) {
                let mid = (run.start + run.end) / 2;
                // Each end is given as the index (column or row) of the first pixel past it, the
                // step back into the run, and the pixel the run's inside must not pass.
                let row_end = |at: usize, inward: isize, limit: usize| {
                    sharp_end(at, inward, limit, width, |x| value(y, x))
                };
                let column_end = |inward: isize| {
                    let at = mask_edge(white, width, height, mid, y, -inward)?;
                    sharp_end(at, inward, y, height, |r| value(r, mid))
                };
                let last = run.end - 1;
                let is_sharp = run.start.checked_sub(1).and_then(|at| row_end(at, 1, last))
                    == Some(true)
                    || row_end(run.end, -1, run.start) == Some(true)
                    || matches!(
                        (column_end(1), column_end(-1)),
                        (Some(true), Some(true) | None) | (None, Some(true))
                    );
                if !is_sharp {
                    white[y * width + run.start..y * width + run.end].fill(FAILED);
                }
            }
        }
        // Tape is continuous from row to row; a run that passed with none above or below it
        // passed by chance (a floor seam meeting a glare's edge).
        let passed = |m: u8| m == MARKED || m == ISOLATED;
        for (y, span) in spans.iter().enumerate().take(height) {
            let cols = row_cols(span);
            let mut runs = Runs::from(cols.start);
            while let Some(run) = runs.next_in(&white[y * width..y * width + cols.end]) {
                let row = |r: usize| &white[r * width + run.start..r * width + run.end];
                if row(y)[0] != MARKED {
                    continue;
                }
                let above = y > 0 && row(y - 1).iter().any(|&m| passed(m));
                let below = y + 1 < height && row(y + 1).iter().any(|&m| passed(m));
                if !(above || below) {
                    white[y * width + run.start..y * width + run.end].fill(ISOLATED);
                }
            }
        }
        for (y, span) in spans.iter().enumerate().take(height) {
            for m in &mut white[y * width..(y + 1) * width][row_cols(span)] {
                *m = if *m == MARKED { MARKED } else { 0 };
            }
        }
    }
}

/// Whether the edge whose first outside pixel is at index `at` (of `0..len`) is a step, reading
/// V through `v`: the run lies towards `inward` (±1) from it, and `limit` is the run's pixel at
/// its other end. `None` when the image ends within [`FAR_PX`] of the edge.
fn sharp_end(
    at: usize,
    inward: isize,
    limit: usize,
    len: usize,
    v: impl Fn(usize) -> u32,
) -> Option<bool> {
    let out = |n: usize| {
        let i = at as isize - inward * n as isize;
        (0..len as isize).contains(&i).then_some(i as usize)
    };
    let near = v(out(NEAR_PX - 1)?).min(v(out(NEAR_PX)?));
    let far = v(out(FAR_PX - 1)?);
    // One pixel within the run from its end pixel (the end pixel itself if the run is one
    // pixel long).
    let within = at as isize + 2 * inward;
    let limit = limit as isize;
    let inside = v(if inward > 0 {
        within.min(limit)
    } else {
        within.max(limit)
    } as usize);
    let (near_drop, far_drop) = (inside.saturating_sub(near), inside.saturating_sub(far));
    Some(
        near_drop >= (inside / STEP_SHARE).max(MIN_STEP_LEVELS)
            && 5 * near_drop >= 3 * far_drop
            && 2 * far_drop >= near_drop,
    )
}

/// The first row of column `x` past row `y` in direction `dir` (±1) where `mask` is zero,
/// within [`MAX_COLUMN_REACH`] rows; `None` if the mask reaches the image's edge or further.
fn mask_edge(
    mask: &[u8],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    dir: isize,
) -> Option<usize> {
    (1..=MAX_COLUMN_REACH)
        .map(|n| y as isize + dir * n as isize)
        .take_while(|&r| (0..height as isize).contains(&r))
        .map(|r| r as usize)
        .find(|&r| mask[r * width + x] == 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tape_stands_out_and_a_smooth_bright_spot_does_not() {
        let (w, h) = (320usize, 120usize);
        // The glare of `glare`, and a tape 50 px wide at 40..90 (as wide as near rows see it),
        // softened by a one-pixel ramp at each edge.
        let mut grey = glare(w, h);
        for row in grey.chunks_exact_mut(w) {
            row[40] = 130;
            row[41..89].fill(235);
            row[89] = 130;
        }
        let (rgb, mut white, spans) = bright(&grey, w);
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

    /// A mask of everything at V >= 150 in `rgb` (grey, one value per pixel), and its spans.
    fn bright(grey: &[u8], w: usize) -> (Vec<u8>, Vec<u8>, Vec<Span>) {
        let rgb = grey.iter().flat_map(|&v| [v; 3]).collect();
        let white = grey
            .iter()
            .map(|&v| if v >= 150 { 255 } else { 0 })
            .collect();
        let full = Span {
            start: 0,
            end: w as u16,
        };
        (rgb, white, vec![full; grey.len() / w])
    }

    #[test]
    fn tape_crossing_the_view_nearly_level_stays_to_the_border() {
        // A dark road and a tape 12 rows thick from column 100 to the right border, rising one
        // row every 10 columns, its top and bottom rows antialiased: along a row its left end
        // is a ramp over ten pixels and its right end is the border, so only the column test
        // sees its edges. One-pixel runs at both borders must not trip the bounds.
        let (w, h) = (320usize, 120usize);
        let mut grey = vec![40u8; w * h];
        for x in 100..w {
            let top = 90.0 - (x - 100) as f64 / 10.0;
            for y in 0..h {
                let cover = (y as f64 + 1.0 - top)
                    .clamp(0.0, 1.0)
                    .min((top + 12.0 - y as f64).clamp(0.0, 1.0));
                grey[y * w + x] = (40.0 + 190.0 * cover) as u8;
            }
        }
        grey[5 * w] = 230;
        grey[5 * w + w - 1] = 230;
        let (rgb, mut white, spans) = bright(&grey, w);
        let kept_before = white.iter().filter(|&&m| m != 0).count();
        WhiteContrast.apply(&mut white, &rgb, w, &(0..w), &spans);
        let kept = white.iter().filter(|&&m| m != 0).count();
        assert!(
            kept * 100 >= kept_before * 95,
            "{kept} of {kept_before} tape pixels kept"
        );
        assert!(white.iter().all(|&m| m == 0 || m == 255));
    }

    /// A dark road with a smooth glare spot (up to 190 over the road, 40 px in radius) centred
    /// at (220, 60), as grey values.
    fn glare(w: usize, h: usize) -> Vec<u8> {
        let mut grey = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let r2 = ((x as f64 - 220.0).powi(2) + (y as f64 - 60.0).powi(2)) / 1600.0;
                grey[y * w + x] = (30.0 + 190.0 * (-r2).exp()) as u8;
            }
        }
        grey
    }

    #[test]
    fn a_dark_seam_through_a_glare_is_not_a_tape_edge() {
        // A floor seam: a dark column 2 px wide through the glare. Right of it, each row's run
        // of the glare starts with a steep drop into the seam, but 8 px out it is bright again.
        let (w, h) = (320usize, 120usize);
        let mut grey = glare(w, h);
        for y in 0..h {
            grey[y * w + 200] /= 3;
            grey[y * w + 201] /= 3;
        }
        let (rgb, mut white, spans) = bright(&grey, w);
        assert!(white.iter().filter(|&&m| m != 0).count() > 1000);
        WhiteContrast.apply(&mut white, &rgb, w, &(0..w), &spans);
        let kept = white.iter().filter(|&&m| m != 0).count();
        assert_eq!(kept, 0, "{kept} glare pixels kept");
    }

    #[test]
    fn a_run_with_no_passed_run_above_or_below_is_dropped() {
        // A bright streak one row high: both its ends are steps, but no passed run lies above
        // or below it. A tape 3 rows high stays.
        let (w, h) = (320usize, 120usize);
        let mut grey = vec![30u8; w * h];
        grey[40 * w + 100..40 * w + 160].fill(230);
        for y in 80..83 {
            grey[y * w + 100..y * w + 160].fill(230);
        }
        let (rgb, mut white, spans) = bright(&grey, w);
        WhiteContrast.apply(&mut white, &rgb, w, &(0..w), &spans);
        assert!(
            white[40 * w..41 * w].iter().all(|&m| m == 0),
            "the streak stays"
        );
        for y in 80..83 {
            assert!(
                white[y * w + 100..y * w + 160].iter().all(|&m| m == MARKED),
                "row {y}"
            );
        }
    }
}
