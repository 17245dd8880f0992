//! Stage 2b (`nearest_white_only`): in each ROI row, the white mask keeps only the first run of
//! marking met going right from the lane, and drops whatever lies beyond it.
//!
//! Past the right-hand white edge there is no more road: a tile's dark margin (~1.5 cm on
//! Duckietown's tiles), then the room's floor. A light floor (wood, white tiles, concrete)
//! passes the white band as well as tape does, and its grain gives Hough dozens of short
//! segments that outvote the tape's few in the lane fit. Seen from the lane, the white edge is
//! the first white a row meets right of the yellow line; after it and a gap of dark, nothing in
//! that row is the lane's. Where the margin is too thin for the row's resolution (far rows),
//! tape and floor merge into one run and are kept, as before.
//!
//! A row's scan starts where its yellow ends (or the nearest lower row's, for the gaps between
//! dashes), so the other lane's white edge left of the yellow is never taken for the first run.
//! Runs shorter than half the tape's width at that row (noise, a glint on the road) do not count
//! as the first.

use std::ops::Range;

use super::roi::RoiGeometry;
use super::spans::{Runs, Span};
use crate::hal::Projection;

/// The fewest pixels a run needs to be taken for the tape, and the fewest dark pixels that end
/// it, whatever the row's resolution.
const MIN_RUN_PX: u16 = 2;
const MIN_GAP_PX: u16 = 2;

/// Per ROI row, how long a run must be to be the tape, and how much dark ends it.
#[derive(Clone, Debug)]
pub struct NearestWhite {
    /// Per row: (fewest pixels of the tape's run, fewest dark pixels after it).
    rows: Vec<(u16, u16)>,
}

impl NearestWhite {
    /// The per-row thresholds from the tape's width seen across the middle of each row:
    /// half of it for a run, a fifth (about the tile margin) for the gap. Start-up only.
    pub fn new(camera: &Projection, roi: &RoiGeometry, white_width_m: f64) -> NearestWhite {
        let d = roi.decimation as f64;
        let centre = roi.width as f64 / 2.0;
        let rows = (0..roi.height)
            .map(|y| {
                let (u, v) = roi.frame_point(centre, y as f64);
                let tape_px = camera
                    .pixel_to_ground(u, v)
                    .and_then(|(x, y_m)| camera.ground_to_pixel(x, y_m - white_width_m))
                    .map_or(0.0, |(u2, _)| (u2 - u).abs() / d);
                (
                    ((tape_px / 2.0) as u16).max(MIN_RUN_PX),
                    ((tape_px / 5.0) as u16).max(MIN_GAP_PX),
                )
            })
            .collect();
        NearestWhite { rows }
    }

    /// Clear, in each row of `white` (`width` px per row), every pixel past the first run right
    /// of the row's yellow, and shrink the row's span to match. Each marking's spans are in its
    /// region's columns (`regions` by [`LineKind::index`](super::LineKind::index)), as the mask
    /// stage records them. Budget: one pass over each row's span, ≤ 10 µs per frame at the
    /// default config. No allocation.
    pub fn apply(
        &self,
        white: &mut [u8],
        width: usize,
        regions: &[Range<usize>; 2],
        white_spans: &mut [Span],
        yellow_spans: &[Span],
    ) {
        let [yellow_cols, white_cols] = regions;
        // The scan's first column in the white region's columns.
        let mut origin = 0;
        let rows = white.chunks_exact_mut(width).zip(white_spans.iter_mut());
        for (y, (row, span)) in rows.enumerate().rev() {
            if let Some(yellow) = yellow_spans.get(y)
                && !yellow.is_empty()
            {
                origin = (yellow_cols.start + yellow.end as usize).saturating_sub(white_cols.start);
            }
            let (min_run, min_gap) = self.rows[y];
            let row = &mut row[white_cols.clone()][..span.end as usize];
            if let Some(end) = first_run_end(row, origin, min_run, min_gap) {
                row[end..].fill(0);
                span.end = end as u16;
                if span.start >= span.end {
                    *span = Span::EMPTY;
                }
            }
        }
    }
}

/// Where the first run of at least `min_run` non-zero bytes at or after `origin` is followed by
/// `min_gap` zero bytes: the column after that run, or `None` if no such run ends in `row`.
fn first_run_end(row: &[u8], origin: usize, min_run: u16, min_gap: u16) -> Option<usize> {
    let (min_run, min_gap) = (min_run as usize, min_gap as usize);
    let mut runs = Runs::from(origin);
    // The runs seen since the last gap of `min_gap`, merged.
    let mut group: Option<Range<usize>> = None;
    let ends_a_tape = |g: &Range<usize>, next: usize| next - g.end >= min_gap && g.len() >= min_run;
    while let Some(run) = runs.next_in(row) {
        group = match group {
            Some(g) if run.start - g.end < min_gap => Some(g.start..run.end),
            Some(g) if ends_a_tape(&g, run.start) => return Some(g.end),
            _ => Some(run),
        };
    }
    group.filter(|g| ends_a_tape(g, row.len())).map(|g| g.end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(s: &str) -> Vec<u8> {
        s.bytes().map(|c| if c == b'#' { 255 } else { 0 }).collect()
    }

    #[test]
    fn the_first_long_run_ends_the_row() {
        //          0123456789012345678901
        let r = row("..#...####...##.#####.");
        // The lone pixel at 2 is too short; the run 6..10 is the tape.
        assert_eq!(first_run_end(&r, 0, 3, 2), Some(10));
        // A gap of one dark pixel does not end a run.
        let r = row("..####.###...###");
        assert_eq!(first_run_end(&r, 0, 3, 2), Some(10));
        // Nothing after the run: nothing to clear.
        assert_eq!(first_run_end(&row("...#####"), 0, 3, 2), None);
        // The scan starts at the origin.
        assert_eq!(first_run_end(&row("###....###...#"), 5, 3, 2), Some(10));
    }

    #[test]
    fn a_row_keeps_its_tape_and_loses_the_floor_beyond() {
        let camera = crate::config::Config::default().camera_projection(640, 480);
        let roi = RoiGeometry::new(640, 480, crate::hal::PixelFormat::Rgb24, 0.5, 2);
        let nearest = NearestWhite::new(&camera, &roi, 0.048);
        let (w, h) = (roi.width as usize, roi.height as usize);
        // Near rows see the tape wider than far rows.
        assert!(
            nearest.rows[h - 1].0 > nearest.rows[0].0,
            "{:?}",
            nearest.rows
        );
        let (run, gap) = nearest.rows[h - 1];
        let (run, gap) = (run as usize, gap as usize);
        let mut mask = vec![0u8; w * h];
        let tape = 200..200 + 2 * run;
        let floor = tape.end + gap + 1..w;
        let last = &mut mask[(h - 1) * w..];
        last[tape.clone()].fill(255);
        last[floor].fill(255);
        // Yellow at 100..110 in the last row, white marks in 128..w; the spans are in each
        // region's columns. The scan starts after the yellow.
        let regions = [0..192, 128..w];
        let mut yellow = vec![Span::EMPTY; h];
        yellow[h - 1] = Span {
            start: 100,
            end: 110,
        };
        let mut spans = vec![Span::EMPTY; h];
        spans[h - 1] = Span {
            start: (tape.start - 128) as u16,
            end: (w - 128) as u16,
        };
        nearest.apply(&mut mask, w, &regions, &mut spans, &yellow);
        let last = &mask[(h - 1) * w..];
        assert!(last[tape.clone()].iter().all(|&b| b == 255));
        assert!(last[tape.end..].iter().all(|&b| b == 0));
        assert_eq!(spans[h - 1].range(), tape.start - 128..tape.end - 128);
    }
}
