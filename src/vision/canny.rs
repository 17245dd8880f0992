//! Stage 4: Canny edges, bit-exact with OpenCV `Canny(img, low, high)` (aperture 3, L1).
//!
//! Following OpenCV's `canny.cpp`:
//! * 3×3 Sobel, `dx` and `dy` as `i16`, border REPLICATE;
//! * magnitude `|dx| + |dy|` (integer; the thresholds are in the same units, 0..=2040);
//! * non-maximum suppression without `atan2`: the gradient sector is found with the fixed-point
//!   `tan 22.5° = 13573 / 2^15` compares, and the comparison is OpenCV's asymmetric one
//!   (`m > left && m >= right` across a horizontal gradient, `m > up && m >= down` across a
//!   vertical one, strict on both diagonal neighbours);
//! * a pixel is a candidate if `m > low`, strong if also `m > high`;
//! * hysteresis from the strong pixels over 8 neighbours with an explicit stack.
//!
//! The magnitude and the state map carry a one-pixel border (magnitude 0, state "not an edge")
//! so the inner loops never test for the image edge. Every buffer is sized at start-up; the
//! stack cannot overflow because a pixel is pushed only when its state changes to "edge".
//! Only pixels next to a non-zero input are computed ([`super::spans`]); at the markings' masks
//! that is ~15 % of the image.

use std::ops::Range;

use super::spans::{Span, push_nonzero, reach_of};
use super::{GreyView, GreyViewMut};

/// `tan(22.5°)` in Q15, as OpenCV's `TG22`.
const TG22: i32 = 13573;

/// State map codes, as OpenCV's.
const MAYBE: u8 = 0;
const NOT_EDGE: u8 = 1;
const EDGE: u8 = 2;

#[derive(Clone, Debug)]
pub struct Canny {
    dx: Vec<i16>,
    dy: Vec<i16>,
    /// (w+2)·(h+2) magnitudes with a zero border.
    mag: Vec<i32>,
    /// (w+2)·(h+2) states with a NOT_EDGE border.
    map: Vec<u8>,
    stack: Vec<u32>,
    /// The edge pixels, raster order ([`Canny::edge_points`]).
    points: Vec<(u16, u16)>,
    /// Per row, where the gradient can be non-zero: one pixel around the input's spans.
    active: Vec<Span>,
    /// Flat ranges of `mag` and `map` the last call wrote: set back to 0 and NOT_EDGE at the
    /// start of the next call, so both are "no gradient, not an edge" everywhere else without
    /// clearing the whole buffers.
    written: Vec<Range<usize>>,
}

impl Canny {
    /// Buffers for images up to `max_width`×`max_height`.
    pub fn new(max_width: usize, max_height: usize) -> Canny {
        let n = max_width * max_height;
        let padded = (max_width + 2) * (max_height + 2);
        Canny {
            dx: vec![0; n],
            dy: vec![0; n],
            mag: vec![0; padded],
            map: vec![NOT_EDGE; padded],
            stack: Vec::with_capacity(n),
            points: Vec::with_capacity(n),
            active: vec![Span::EMPTY; max_height],
            written: Vec::with_capacity(max_height),
        }
    }

    /// Edges of `src` into `dst` (255 edge, 0 not). `low <= high` in L1 Sobel units. `spans[y]`
    /// must hold every non-zero pixel of row `y` of `src` (a wider span is fine; the blur hands
    /// over its output's). Panics if the image is larger than the buffers.
    ///
    /// The gradient is computed only within one pixel of a non-zero input ([`super::spans`]):
    /// elsewhere it is exactly 0, below any threshold, so those pixels are not edges. Budget:
    /// ~0.1 ns per pixel to write `dst`, ~3 ns per pixel inside the spans, ~2 ns per candidate
    /// pixel in hysteresis.
    pub fn run(
        &mut self,
        src: GreyView<'_>,
        spans: &[Span],
        low: i32,
        high: i32,
        dst: &mut GreyViewMut<'_>,
    ) {
        let (w, h) = (src.width, src.height);
        assert_eq!((dst.width, dst.height), (w, h));
        assert!(w >= 1 && h >= 1 && w * h <= self.dx.len() && h <= self.active.len());
        assert!(spans.len() >= h);
        let mw = w + 2;
        for r in self.written.drain(..) {
            self.mag[r.clone()].fill(0);
            self.map[r].fill(NOT_EDGE);
        }
        let spans = &spans[..h];
        self.points.clear();
        let active = &mut self.active[..h];
        for (y, a) in active.iter_mut().enumerate() {
            *a = reach_of(spans, y, 1, 1, w);
        }
        let active = &self.active[..h];
        let mag = &mut self.mag[..mw * (h + 2)];
        let map = &mut self.map[..mw * (h + 2)];
        for (y, cols) in active.iter().enumerate() {
            let cols = cols.range();
            if cols.is_empty() {
                continue;
            }
            let base = (y + 1) * mw + 1;
            let (gx, gy) = (
                &mut self.dx[y * w..(y + 1) * w],
                &mut self.dy[y * w..(y + 1) * w],
            );
            sobel_row(src, y, cols.clone(), gx, gy);
            for ((m, &gx), &gy) in mag[base + cols.start..base + cols.end]
                .iter_mut()
                .zip(&gx[cols.clone()])
                .zip(&gy[cols.clone()])
            {
                *m = (gx as i32).abs() + (gy as i32).abs();
            }
            self.written.push(base + cols.start..base + cols.end);
        }
        let (dx, dy) = (&self.dx[..w * h], &self.dy[..w * h]);

        // Non-maximum suppression. `map` is NOT_EDGE wherever it is not written here. Most
        // active pixels fail `m > low`, and the branch skips them. (Sector and compares as
        // selects instead of branches measured the same for the candidates, and 15 % slower
        // when done for every active pixel.)
        self.stack.clear();
        for (y, cols) in active.iter().enumerate() {
            let base = (y + 1) * mw;
            for x in cols.range() {
                let p = base + x + 1;
                let m = mag[p];
                if m <= low {
                    continue;
                }
                let (xs, ys) = (dx[y * w + x] as i32, dy[y * w + x] as i32);
                let ax = xs.abs();
                let ay = ys.abs() << 15;
                let tg22x = ax * TG22;
                let is_max = if ay < tg22x {
                    m > mag[p - 1] && m >= mag[p + 1]
                } else {
                    let tg67x = tg22x + (ax << 16);
                    if ay > tg67x {
                        m > mag[p - mw] && m >= mag[p + mw]
                    } else {
                        let s: isize = if (xs ^ ys) < 0 { -1 } else { 1 };
                        let p = p as isize;
                        m > mag[(p - mw as isize - s) as usize]
                            && m > mag[(p + mw as isize + s) as usize]
                    }
                };
                if is_max {
                    if m > high {
                        map[p] = EDGE;
                        self.stack.push(p as u32);
                    } else {
                        map[p] = MAYBE;
                    }
                }
            }
        }

        // Hysteresis: grow the strong pixels through candidates, 8-connected.
        let offsets = [
            -(mw as isize) - 1,
            -(mw as isize),
            -(mw as isize) + 1,
            -1,
            1,
            mw as isize - 1,
            mw as isize,
            mw as isize + 1,
        ];
        while let Some(p) = self.stack.pop() {
            for off in offsets {
                let q = (p as isize + off) as usize;
                if map[q] == MAYBE {
                    map[q] = EDGE;
                    self.stack.push(q as u32);
                }
            }
        }
        for (y, cols) in active.iter().enumerate() {
            let out = dst.row_mut(y);
            out.fill(0);
            let cols = cols.range();
            let states = &map[(y + 1) * mw + 1 + cols.start..(y + 1) * mw + 1 + cols.end];
            for (o, &s) in out[cols.clone()].iter_mut().zip(states) {
                *o = if s == EDGE { 255 } else { 0 };
            }
            push_nonzero(out, cols, y, &mut self.points);
        }
    }

    /// The edge pixels of the last [`Canny::run`] as `(x, y)`, in raster order: what
    /// [`super::hough::Hough::run_points`] takes instead of scanning the edge image.
    pub fn edge_points(&self) -> &[(u16, u16)] {
        &self.points
    }
}

/// Row `y` of the 3×3 Sobel with REPLICATE border, on columns `cols`, into `gx`, `gy` (that
/// row's slices).
fn sobel_row(src: GreyView<'_>, y: usize, cols: Range<usize>, gx: &mut [i16], gy: &mut [i16]) {
    let (w, h) = (src.width, src.height);
    let r0 = src.row(y.saturating_sub(1));
    let r1 = src.row(y);
    let r2 = src.row((y + 1).min(h - 1));
    let at = |r: &[u8], x: isize| r[x.clamp(0, w as isize - 1) as usize] as i16;
    let mut edge = |x: usize| {
        let (l, c, rr) = (x as isize - 1, x as isize, x as isize + 1);
        gx[x] = (at(r0, rr) - at(r0, l)) + 2 * (at(r1, rr) - at(r1, l)) + (at(r2, rr) - at(r2, l));
        gy[x] = (at(r2, l) + 2 * at(r2, c) + at(r2, rr)) - (at(r0, l) + 2 * at(r0, c) + at(r0, rr));
    };
    let inner = cols.start.max(1)..cols.end.min(w.saturating_sub(1)).max(cols.start.max(1));
    for x in (cols.start..inner.start).chain(inner.end..cols.end) {
        edge(x);
    }
    for x in inner {
        let (a0, b0, c0) = (r0[x - 1] as i16, r0[x] as i16, r0[x + 1] as i16);
        let (a1, c1) = (r1[x - 1] as i16, r1[x + 1] as i16);
        let (a2, b2, c2) = (r2[x - 1] as i16, r2[x] as i16, r2[x + 1] as i16);
        gx[x] = (c0 - a0) + 2 * (c1 - a1) + (c2 - a2);
        gy[x] = (a2 + 2 * b2 + c2) - (a0 + 2 * b0 + c0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::spans::spans_of;

    fn canny(src: &[u8], w: usize, h: usize, low: i32, high: i32) -> Vec<u8> {
        let src = GreyView {
            data: src,
            width: w,
            height: h,
            stride: w,
        };
        let mut dst = vec![0; w * h];
        Canny::new(w, h).run(
            src,
            &spans_of(src),
            low,
            high,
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
    fn a_vertical_step_gives_one_thin_edge_column() {
        let (w, h) = (10, 6);
        let img: Vec<u8> = (0..w * h)
            .map(|i| if i % w >= 5 { 200 } else { 0 })
            .collect();
        let edges = canny(&img, w, h, 50, 100);
        for y in 0..h {
            let row = &edges[y * w..(y + 1) * w];
            // Gradient is equal at columns 4 and 5; `m > left && m >= right` keeps the left one.
            assert_eq!(row.iter().filter(|&&v| v == 255).count(), 1, "row {y}");
            assert_eq!(row[4], 255, "row {y}: {row:?}");
        }
    }

    #[test]
    fn weak_edges_survive_only_when_connected_to_strong_ones() {
        let (w, h) = (12, 5);
        // Rows 3-4: 200 on the left half, 40 on the right: a strong horizontal step on the
        // left (magnitude 800), a weak one on the right (160) and a corner between them.
        let mut img = vec![0u8; w * h];
        for y in 3..h {
            for x in 0..w {
                img[y * w + x] = if x < 6 { 200 } else { 40 };
            }
        }
        // What OpenCV 4/5 `cv2.Canny(img, 100, 400)` returns (as 0/1).
        let expect: [[u8; 12]; 5] = [
            [0; 12],
            [0; 12],
            [1, 1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1],
            [0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0],
        ];
        let got = canny(&img, w, h, 100, 400);
        for y in 0..h {
            let row: Vec<u8> = got[y * w..(y + 1) * w].iter().map(|&v| v / 255).collect();
            assert_eq!(row, expect[y], "row {y}");
        }
        // Only the weak step: no strong seed above 170, so no edge at all; 150 lets it through.
        let weak: Vec<u8> = (0..w * h)
            .map(|i| if i / w >= 3 { 40 } else { 0 })
            .collect();
        assert!(canny(&weak, w, h, 100, 170).iter().all(|&v| v == 0));
        assert!(canny(&weak, w, h, 100, 150).contains(&255));
    }
}
