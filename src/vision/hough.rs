//! Stage 5: probabilistic Hough transform with OpenCV `HoughLinesP` semantics.
//!
//! A port of OpenCV's `HoughLinesProbabilistic` (Matas' progressive PPHT), including its
//! random point order: OpenCV visits the edge points in the order drawn by `cv::RNG` seeded with
//! `(uint64)-1`, so porting that generator ([`CvRng`]) gives the *same* segments, not just
//! similar ones. Per point: vote in every angle (trig table pre-scaled by 1/ρ, `f32`, rounded
//! half-to-even like `cvRound`), and if the best bin reaches the threshold, walk the line both
//! ways with 16-bit fixed-point steps until a gap longer than `max_gap`; keep the segment if its
//! Chebyshev length reaches `min_length`, then remove its points from the mask (and, for a kept
//! segment, their votes).
//!
//! All buffers (accumulator, mask copy, point list) are sized at start-up; the segments go into
//! a fixed-capacity `heapless::Vec`.

use std::ops::RangeInclusive;

use crate::config::MAX_SEGMENTS;

use super::GreyView;
use super::spans::push_nonzero;

/// One segment, endpoints in pixels of the image it was found in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Segment {
    pub x1: i32,
    pub y1: i32,
    pub x2: i32,
    pub y2: i32,
}

/// The segments of one marking in one frame.
pub type Segments = heapless::Vec<Segment, MAX_SEGMENTS>;

/// OpenCV's `cv::RNG`: multiply-with-carry, `state = lo32(state)·4164903690 + hi32(state)`.
#[derive(Clone, Copy, Debug)]
pub struct CvRng {
    state: u64,
}

impl CvRng {
    /// `cv::RNG(state)`; 0 becomes 0xffffffff as in OpenCV.
    pub fn new(state: u64) -> CvRng {
        CvRng {
            state: if state == 0 { 0xffff_ffff } else { state },
        }
    }

    /// `RNG::next()`.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        self.state = (self.state as u32 as u64)
            .wrapping_mul(4_164_903_690)
            .wrapping_add(self.state >> 32);
        self.state as u32
    }

    /// `RNG::uniform(a, b)` for ints: `a + next() % (b - a)`.
    #[inline]
    pub fn uniform(&mut self, a: i32, b: i32) -> i32 {
        if a == b {
            a
        } else {
            (self.next_u32() % (b - a) as u32) as i32 + a
        }
    }
}

/// `HoughLinesP` parameters, in OpenCV's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoughParams {
    pub rho_px: f64,
    pub theta_rad: f64,
    pub threshold: i32,
    pub min_line_length: i32,
    pub max_line_gap: i32,
    /// OpenCV's `linesMax`: stop after this many segments.
    pub max_lines: usize,
}

/// OpenCV's `computeNumangle(0, π, θ)`.
fn num_angles(theta: f64) -> usize {
    let mut n = (std::f64::consts::PI / theta).floor() as i64 + 1;
    if n > 1 && (std::f64::consts::PI - (n - 1) as f64 * theta).abs() < theta / 2.0 {
        n -= 1;
    }
    n.max(1) as usize
}

/// `cvRound` of a float: round half to even, for |v| < 2^22 (every ρ bin and fixed-point step
/// here is far smaller). Adding 1.5·2^23 puts `v` where the float's unit in the last place is 1,
/// so the FPU's default round-to-nearest-even rounds it and the integer sits in the low mantissa
/// bits: one add and one integer subtract, which the compiler vectorises. `f32::round_ties_even`
/// is a libm call on baseline x86-64 (no SSE4.1), and `as i32` is a saturating conversion that
/// keeps the voting loop scalar.
#[inline(always)]
fn cv_round(v: f32) -> i32 {
    (v + ROUND_MAGIC).to_bits() as i32 - ROUND_MAGIC_BITS
}

/// The smallest box holding `points`: (x range, y range); `None` if there are none.
fn bounds(points: &[(u16, u16)]) -> Option<(RangeInclusive<u16>, RangeInclusive<u16>)> {
    let &(x, y) = points.first()?;
    let (mut xs, mut ys) = ((x, x), (y, y));
    for &(x, y) in points {
        xs = (xs.0.min(x), xs.1.max(x));
        ys = (ys.0.min(y), ys.1.max(y));
    }
    Some((xs.0..=xs.1, ys.0..=ys.1))
}

/// Independent running maxima in the voting loop.
const LANES: usize = 4;

/// 1.5·2^23 and its bit pattern (see [`cv_round`]).
const ROUND_MAGIC: f32 = 12_582_912.0;
const ROUND_MAGIC_BITS: i32 = 0x4B40_0000;

pub struct Hough {
    params: HoughParams,
    /// cos·(1/ρ) and sin·(1/ρ) per angle.
    cos: Vec<f32>,
    sin: Vec<f32>,
    /// Accumulator index per angle of the point being voted.
    bins: Vec<u32>,
    /// Accumulator index of ρ bin 0 per angle, for the current points' box, less
    /// [`ROUND_MAGIC_BITS`] (so that one add turns the rounding's bits into the index).
    bases: Vec<i32>,
    /// Votes per (angle, ρ) bin, angle-major, each angle holding only the ρ range the box of
    /// this frame's points can reach ([`Hough::layout`]): at most ~1/3 of OpenCV's
    /// `numangle × numrho` at the default ROI, so the bins a point touches stay in L1/L2 and the
    /// per-frame clear is small. OpenCV's bin values are unchanged; only where they are stored
    /// differs. The length is rounded up to a power of two (see `locate` in [`Hough::find`]).
    /// `i16`: a bin collects the points of one 1-px strip across the image, at most its
    /// diagonal (checked in `new`).
    accum: Vec<i16>,
    mask: Vec<u8>,
    points: Vec<(u16, u16)>,
}

impl Hough {
    /// Buffers for images up to `max_width`×`max_height`.
    /// Change the vote threshold, the shortest segment and the longest gap (live tuning); the
    /// resolution, which sizes the tables, stays.
    pub fn set_thresholds(&mut self, threshold: i32, min_line_length: i32, max_line_gap: i32) {
        self.params.threshold = threshold;
        self.params.min_line_length = min_line_length;
        self.params.max_line_gap = max_line_gap;
    }

    pub fn new(params: HoughParams, max_width: usize, max_height: usize) -> Hough {
        // OpenCV passes ρ and θ on as `float`.
        let irho = 1.0f32 / params.rho_px as f32;
        let theta = params.theta_rad as f32;
        let num_angles = num_angles(theta as f64);
        let angle = |n: usize| n as f64 * theta as f64;
        let cos: Vec<f32> = (0..num_angles)
            .map(|n| (angle(n).cos() * irho as f64) as f32)
            .collect();
        let sin: Vec<f32> = (0..num_angles)
            .map(|n| (angle(n).sin() * irho as f64) as f32)
            .collect();
        assert!(
            (max_width + max_height) * 2 < i16::MAX as usize,
            "Hough image {max_width}x{max_height} too large for 16-bit votes"
        );
        let mut bases = vec![0; num_angles];
        let (xm, ym) = (max_width.max(1) - 1, max_height.max(1) - 1);
        let bins_needed = Self::layout(&cos, &sin, 0..=xm as u16, 0..=ym as u16, &mut bases);
        Hough {
            params,
            cos,
            sin,
            bins: vec![0; num_angles],
            bases,
            accum: vec![0; bins_needed.next_power_of_two()],
            mask: vec![0; max_width * max_height],
            points: Vec::with_capacity(max_width * max_height),
        }
    }

    /// Lay the accumulator out for points with x in `xs` and y in `ys`: angle `n`'s bins hold ρ
    /// from the smallest to the largest `cv_round(x·cos + y·sin)` of those points, which are
    /// those of the box's corners (the float products and sum are monotonic in x and y). Sets
    /// `bases` (biased, see the field) and returns the number of bins.
    fn layout(
        cos: &[f32],
        sin: &[f32],
        xs: RangeInclusive<u16>,
        ys: RangeInclusive<u16>,
        bases: &mut [i32],
    ) -> usize {
        let (x0, x1) = (*xs.start() as f32, *xs.end() as f32);
        let (y0, y1) = (*ys.start() as f32, *ys.end() as f32);
        let mut next = 0i32;
        for ((b, &c), &s) in bases.iter_mut().zip(cos).zip(sin) {
            let corners =
                [(x0, y0), (x1, y0), (x0, y1), (x1, y1)].map(|(x, y)| cv_round(x * c + y * s));
            let lo = corners.iter().min().copied().unwrap_or(0);
            let hi = corners.iter().max().copied().unwrap_or(0);
            *b = next - lo - ROUND_MAGIC_BITS;
            next += hi - lo + 1;
        }
        next as usize
    }

    /// Find the segments of the non-zero pixels of `edges` and push them onto `out` (which is
    /// cleared first).
    pub fn run(&mut self, edges: GreyView<'_>, out: &mut Segments) {
        assert!(edges.width * edges.height <= self.mask.len());
        self.points.clear();
        for y in 0..edges.height {
            push_nonzero(edges.row(y), 0..edges.width, y, &mut self.points);
        }
        self.find(edges.width, edges.height, out);
    }

    /// [`Hough::run`] given the edge pixels of a `width`×`height` image as `(x, y)` points in
    /// raster order (the order OpenCV collects them in, which its random visiting order
    /// depends on), as [`super::canny::Canny::edge_points`] gives them: the image is not
    /// scanned again (that scan of both markings' edge images was ~10 % of the stage).
    pub fn run_points(
        &mut self,
        points: &[(u16, u16)],
        width: usize,
        height: usize,
        out: &mut Segments,
    ) {
        assert!(width * height <= self.mask.len() && points.len() <= width * height);
        self.points.clear();
        self.points.extend_from_slice(points);
        self.find(width, height, out);
    }

    /// The segments of `self.points` in a `width`×`height` image.
    ///
    /// Budget: OpenCV's algorithm visits every edge point once, votes it in all `numangle` (180)
    /// angles unless a segment took it first, and un-votes every point of a kept segment in all
    /// angles: ~1.2 × 180 accumulator updates per edge point (the bins computed 4 or 8 wide,
    /// then a scatter of increments). Measured at the default config: 566 edge points, 118 000
    /// updates, ~80 µs per frame (both markings) on the development VM, ~0.7 ns per update.
    ///
    /// The mask is all zero between calls: only the points' pixels are set, and cleared again
    /// at the end, instead of clearing the whole image (two byte writes per point, ~570 per
    /// marking, instead of 23 KB, at the default config).
    fn find(&mut self, width: usize, height: usize, out: &mut Segments) {
        out.clear();
        let Some(bounds) = bounds(&self.points) else {
            return;
        };
        self.mark_points(width, height, 1);
        self.find_set(bounds, width, height, out);
        self.mark_points(width, height, 0);
    }

    /// Set the mask pixel of every point to `value`.
    fn mark_points(&mut self, width: usize, height: usize, value: u8) {
        let mask = &mut self.mask[..width * height];
        for &(x, y) in &self.points {
            mask[y as usize * width + x as usize] = value;
        }
    }

    /// [`Hough::find`] once the mask holds the points, which lie within `bounds` (x, y ranges).
    /// The accumulator only covers the ρ range of that box, so fewer bins are cleared (with the
    /// mask change above: the bench's memset instructions halve under callgrind); the counts
    /// themselves do not depend on the layout.
    fn find_set(
        &mut self,
        (xs, ys): (RangeInclusive<u16>, RangeInclusive<u16>),
        width: usize,
        height: usize,
        out: &mut Segments,
    ) {
        let bins_needed = Self::layout(&self.cos, &self.sin, xs, ys, &mut self.bases);
        self.accum[..bins_needed].fill(0);
        let accum = &mut self.accum[..];
        let mask = &mut self.mask[..width * height];
        let p = self.params;
        let max_lines = p.max_lines.min(MAX_SEGMENTS);
        let (cos, sin, bases) = (&self.cos[..], &self.sin[..], &self.bases[..]);
        let index_mask = accum.len() as u32 - 1;
        let bins = &mut self.bins[..];
        // The accumulator index of (x, y) in every angle: `cv_round` with the bias folded into
        // `bases`, vectorised. The mask never changes an index ([`Hough::layout`] covers every
        // pixel, and the accumulator's length is a power of two above that) but makes the
        // unchecked scatter below sound on its own, for one AND per four or eight lanes.
        let locate = |bins: &mut [u32], x: i32, y: i32| {
            let (xf, yf) = (x as f32, y as f32);
            let n = bins.len();
            let (cos, sin, bases) = (&cos[..n], &sin[..n], &bases[..n]);
            for k in 0..n {
                let i =
                    ((xf * cos[k] + yf * sin[k] + ROUND_MAGIC).to_bits() as i32 + bases[k]) as u32;
                debug_assert!(i < bins_needed as u32);
                bins[k] = i & index_mask;
            }
        };
        // Vote for (x, y) in every angle and return the best angle if its count reaches
        // `threshold`: OpenCV's loop keeps the first angle reaching a new maximum, i.e. the first
        // angle holding the largest count. The increments are independent (one bin per angle);
        // the maximum is kept in `LANES` running maxima (no chain of compare-and-select across
        // all angles, no store of each count) and its first angle is looked up only when it
        // reaches the threshold. Measured against storing the counts and taking their maximum in
        // a vectorised pass: 105 against 122 µs per frame.
        let vote = |accum: &mut [i16], bins: &mut [u32], x, y| {
            locate(bins, x, y);
            let mut bump = |m: &mut i16, i: u32| {
                // SAFETY: `locate` masked every index to `0..accum.len()` (a power of two).
                let val = unsafe { accum.get_unchecked_mut(i as usize) };
                *val += 1;
                *m = (*m).max(*val);
            };
            let mut most = [i16::MIN; LANES];
            let mut groups = bins.chunks_exact(LANES);
            for group in groups.by_ref() {
                most.iter_mut().zip(group).for_each(|(m, &i)| bump(m, i));
            }
            most.iter_mut()
                .zip(groups.remainder())
                .for_each(|(m, &i)| bump(m, i));
            let most = most.into_iter().fold(i16::MIN, i16::max);
            if (most as i32) < p.threshold {
                return None;
            }
            // Each angle has its own bins, so an angle's count is still in its bin.
            // SAFETY: as in `bump`.
            bins.iter()
                .position(|&i| unsafe { *accum.get_unchecked(i as usize) } == most)
        };
        let unvote = |accum: &mut [i16], bins: &mut [u32], x: i32, y: i32| {
            locate(bins, x, y);
            for &i in bins.iter() {
                // SAFETY: as in `vote`.
                unsafe { *accum.get_unchecked_mut(i as usize) -= 1 };
            }
        };
        const SHIFT: i32 = 16;
        // OpenCV's visiting order: draw a point among the `count` left, move the last one into
        // its place. The draws depend on nothing but the count, so the order is settled first,
        // as a shuffle (the drawn point swapped to the end, where OpenCV drops it): the
        // divisions of `uniform` then overlap one another instead of each stalling a vote
        // (94–97 against 98–102 µs per frame for the stage).
        let mut rng = CvRng::new(u64::MAX);
        for count in (1..=self.points.len()).rev() {
            let idx = rng.uniform(0, count as i32) as usize;
            self.points.swap(idx, count - 1);
        }
        for &(px, py) in self.points.iter().rev() {
            let (j, i) = (px as i32, py as i32);
            if mask[i as usize * width + j as usize] == 0 {
                continue;
            }
            let Some(best) = vote(accum, bins, j, i) else {
                continue;
            };
            let a = -sin[best];
            let b = cos[best];
            let (mut x0, mut y0, dx0, dy0, xflag);
            x0 = j;
            y0 = i;
            if a.abs() > b.abs() {
                xflag = true;
                dx0 = if a > 0.0 { 1 } else { -1 };
                dy0 = cv_round(b * (1 << SHIFT) as f32 / a.abs());
                y0 = (y0 << SHIFT) + (1 << (SHIFT - 1));
            } else {
                xflag = false;
                dy0 = if b > 0.0 { 1 } else { -1 };
                dx0 = cv_round(a * (1 << SHIFT) as f32 / b.abs());
                x0 = (x0 << SHIFT) + (1 << (SHIFT - 1));
            }
            let at = |x: i32, y: i32| {
                if xflag {
                    (x, y >> SHIFT)
                } else {
                    (x >> SHIFT, y)
                }
            };
            let mut line_end = [(j, i); 2];
            for (k, end) in line_end.iter_mut().enumerate() {
                let (mut x, mut y, mut gap) = (x0, y0, 0);
                let (dx, dy) = if k == 0 { (dx0, dy0) } else { (-dx0, -dy0) };
                loop {
                    let (j1, i1) = at(x, y);
                    if j1 < 0 || j1 >= width as i32 || i1 < 0 || i1 >= height as i32 {
                        break;
                    }
                    if mask[i1 as usize * width + j1 as usize] != 0 {
                        gap = 0;
                        *end = (j1, i1);
                    } else {
                        gap += 1;
                        if gap > p.max_line_gap {
                            break;
                        }
                    }
                    x += dx;
                    y += dy;
                }
            }
            let good = (line_end[1].0 - line_end[0].0).abs() >= p.min_line_length
                || (line_end[1].1 - line_end[0].1).abs() >= p.min_line_length;
            for (k, end) in line_end.iter().enumerate() {
                let (mut x, mut y) = (x0, y0);
                let (dx, dy) = if k == 0 { (dx0, dy0) } else { (-dx0, -dy0) };
                loop {
                    let (j1, i1) = at(x, y);
                    let m = &mut mask[i1 as usize * width + j1 as usize];
                    if *m != 0 {
                        if good {
                            unvote(accum, bins, j1, i1);
                        }
                        *m = 0;
                    }
                    if (j1, i1) == *end {
                        break;
                    }
                    x += dx;
                    y += dy;
                }
            }
            if good {
                // Capacity is MAX_SEGMENTS >= max_lines, so this push cannot fail.
                let _ = out.push(Segment {
                    x1: line_end[0].0,
                    y1: line_end[0].1,
                    x2: line_end[1].0,
                    y2: line_end[1].1,
                });
                if out.len() >= max_lines {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cv_round_rounds_half_to_even() {
        for (v, r) in [
            (0.5, 0),
            (1.5, 2),
            (2.5, 2),
            (-0.5, 0),
            (-1.5, -2),
            (3.49, 3),
            (-7.6, -8),
        ] {
            assert_eq!(cv_round(v), r, "{v}");
            assert_eq!(cv_round(v), v.round_ties_even() as i32);
        }
    }

    #[test]
    fn rng_matches_opencv_first_draws() {
        // cv::RNG(-1): the first next() values, computed by hand from the recurrence.
        let mut r = CvRng::new(u64::MAX);
        let s1 = 0xffff_ffffu64 * 4_164_903_690 + 0xffff_ffff;
        assert_eq!(r.next_u32(), s1 as u32);
        let s2 = (s1 as u32 as u64) * 4_164_903_690 + (s1 >> 32);
        assert_eq!(r.next_u32(), s2 as u32);
        assert_eq!(CvRng::new(0).state, 0xffff_ffff);
    }

    #[test]
    fn one_diagonal_line_is_one_segment() {
        let (w, h) = (40, 30);
        let mut img = vec![0u8; w * h];
        for t in 0..25 {
            img[(t + 2) * w + (t + 5)] = 255;
        }
        let params = HoughParams {
            rho_px: 1.0,
            theta_rad: 1f64.to_radians(),
            threshold: 10,
            min_line_length: 8,
            max_line_gap: 4,
            max_lines: 100,
        };
        let mut hough = Hough::new(params, w, h);
        let mut segs = Segments::new();
        hough.run(
            GreyView {
                data: &img,
                width: w,
                height: h,
                stride: w,
            },
            &mut segs,
        );
        assert_eq!(segs.len(), 1, "{segs:?}");
        let s = segs[0];
        let (lo, hi) = (
            (s.x1.min(s.x2), s.y1.min(s.y2)),
            (s.x1.max(s.x2), s.y1.max(s.y2)),
        );
        assert_eq!((lo, hi), ((5, 2), (29, 26)));
    }

    /// Lines and noise in one corner of an image: laid out over the points' box or over the
    /// whole image, the accumulator gives the same segments, and the mask is left all zero, also
    /// when `max_lines` ends the search early.
    #[test]
    fn the_accumulator_layout_changes_nothing_and_the_mask_is_left_clear() {
        let (w, h) = (90, 70);
        let mut rng = CvRng::new(7);
        for max_lines in [100, 2] {
            let mut img = vec![0u8; w * h];
            for _ in 0..6 {
                let (x0, y0) = (rng.uniform(40, 85), rng.uniform(30, 65));
                let (dx, dy) = (rng.uniform(-3, 4), rng.uniform(-3, 4));
                for t in 0..20 {
                    let (x, y) = (x0 + dx * t / 3, y0 + dy * t / 3);
                    if (40..w as i32).contains(&x) && (30..h as i32).contains(&y) {
                        img[y as usize * w + x as usize] = 255;
                    }
                }
            }
            for _ in 0..40 {
                img[rng.uniform(30, h as i32) as usize * w + rng.uniform(40, w as i32) as usize] =
                    255;
            }
            let params = HoughParams {
                rho_px: 1.0,
                theta_rad: 1f64.to_radians(),
                threshold: 6,
                min_line_length: 5,
                max_line_gap: 3,
                max_lines,
            };
            let view = GreyView {
                data: &img,
                width: w,
                height: h,
                stride: w,
            };
            let mut boxed = Hough::new(params, w, h);
            let mut got = Segments::new();
            boxed.run(view, &mut got);
            assert!(boxed.mask.iter().all(|&m| m == 0), "max_lines {max_lines}");
            assert!(got.len() >= 2, "{got:?}");

            let mut whole = Hough::new(params, w, h);
            for y in 0..h {
                push_nonzero(view.row(y), 0..w, y, &mut whole.points);
            }
            whole.mark_points(w, h, 1);
            let mut want = Segments::new();
            let all = (0..=(w - 1) as u16, 0..=(h - 1) as u16);
            whole.find_set(all, w, h, &mut want);
            assert_eq!(got, want, "max_lines {max_lines}");
        }
    }
}
