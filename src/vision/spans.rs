//! Where each row of a mostly-empty image has non-zero pixels.
//!
//! The blurred marking masks are zero except near the tape (~15 % of a marking's region at the
//! default config). A 3×3 Sobel of an all-zero neighbourhood is exactly zero, so Canny only
//! computes inside each row's span of non-zero input, widened by the kernel's reach, and writes
//! plain zeros elsewhere: bit for bit what the full computation gives
//! (`tests/vision_opencv_parity.rs` checks it against OpenCV), at a third of the cost. The
//! blur works the same way (zero in, zero out), so the mask stage records each mask row's span
//! as it classifies, the blur widens them for its output, and Canny takes those: no stage scans
//! for them (Canny: 36 against 44 µs per frame at the default config, when it found its own).
//! Canny in turn collects its edge points for Hough with [`push_nonzero`] over the same spans
//! (~5 µs more in Canny, ~15 µs less in Hough, which scanned both whole edge images).

use super::GreyView;

/// Columns `start..end` of one row (`start >= end` when the row has nothing).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Span {
    pub start: u16,
    pub end: u16,
}

impl Span {
    pub const EMPTY: Span = Span { start: 0, end: 0 };

    pub fn is_empty(self) -> bool {
        self.start >= self.end
    }

    /// The smallest span holding both.
    pub fn union(self, other: Span) -> Span {
        match (self.is_empty(), other.is_empty()) {
            (true, _) => other,
            (_, true) => self,
            _ => Span {
                start: self.start.min(other.start),
                end: self.end.max(other.end),
            },
        }
    }

    /// Widened by `reach` on both sides, within `0..width`.
    pub fn widen(self, reach: u16, width: usize) -> Span {
        if self.is_empty() {
            return Span::EMPTY;
        }
        Span {
            start: self.start.saturating_sub(reach),
            end: (self.end as usize + reach as usize).min(width) as u16,
        }
    }

    pub fn range(self) -> std::ops::Range<usize> {
        self.start as usize..(self.end as usize).max(self.start as usize)
    }
}

/// The maximal runs of non-zero bytes of a row, left to right, as a cursor: each step is given
/// the row again, so the caller may clear a run before it asks for the next (the white-mask
/// steps do). O(pixels scanned); no allocation.
#[derive(Clone, Copy, Debug)]
pub struct Runs {
    at: usize,
}

impl Runs {
    /// Runs at or after column `start`.
    pub fn from(start: usize) -> Runs {
        Runs { at: start }
    }

    /// The next run of `row`, or `None` when the row has no more.
    pub fn next_in(&mut self, row: &[u8]) -> Option<std::ops::Range<usize>> {
        let start = self.at + row.get(self.at..)?.iter().position(|&b| b != 0)?;
        let end = row[start..]
            .iter()
            .position(|&b| b == 0)
            .map_or(row.len(), |n| start + n);
        self.at = end;
        Some(start..end)
    }
}

/// The span of the non-zero bytes of `row`. Budget: ~0.1 ns per byte (zero runs are skipped
/// eight bytes at a time from both ends).
pub fn nonzero_span(row: &[u8]) -> Span {
    let zero = |c: &[u8]| u64::from_ne_bytes(c.try_into().unwrap_or_default()) == 0;
    let lead = 8 * row.chunks_exact(8).take_while(|c| zero(c)).count();
    let Some(start) = row[lead..].iter().position(|&b| b != 0).map(|i| lead + i) else {
        return Span::EMPTY;
    };
    let trail = 8 * row.rchunks_exact(8).take_while(|c| zero(c)).count();
    let end = row[..row.len() - trail]
        .iter()
        .rposition(|&b| b != 0)
        .map_or(start + 1, |i| i + 1);
    Span {
        start: start as u16,
        end: end as u16,
    }
}

/// Push `(x, y)` for each non-zero byte of `row[cols]` onto `out`, in column order (`x` is the
/// column in `row`), skipping zero bytes eight at a time. `out` must have the capacity (the
/// callers size theirs for a whole image at start-up). Budget: ~0.1 ns per byte, ~1 ns per point.
pub fn push_nonzero(row: &[u8], cols: std::ops::Range<usize>, y: usize, out: &mut Vec<(u16, u16)>) {
    let start = cols.start;
    let row = &row[cols];
    let mut words = row.chunks_exact(8);
    for (k, chunk) in words.by_ref().enumerate() {
        if u64::from_ne_bytes(chunk.try_into().unwrap_or_default()) != 0 {
            out.extend(
                (0..8)
                    .filter(|&i| chunk[i] != 0)
                    .map(|i| ((start + k * 8 + i) as u16, y as u16)),
            );
        }
    }
    let tail = row.len() - words.remainder().len();
    out.extend(
        (tail..row.len())
            .filter(|&x| row[x] != 0)
            .map(|x| ((start + x) as u16, y as u16)),
    );
}

/// The exact span of every row of `img`: for tests and tools, not the loop (it allocates; the
/// pipeline's stages hand their spans on instead).
pub fn spans_of(img: GreyView<'_>) -> Vec<Span> {
    (0..img.height).map(|y| nonzero_span(img.row(y))).collect()
}

/// The union of `spans[y - rows ..= y + rows]` (clamped to the image), widened by `cols`:
/// where a kernel reaching `rows` up and down and `cols` sideways can see a non-zero input when
/// centred on row `y`.
pub fn reach_of(spans: &[Span], y: usize, rows: usize, cols: u16, width: usize) -> Span {
    let lo = y.saturating_sub(rows);
    let hi = (y + rows).min(spans.len() - 1);
    spans[lo..=hi]
        .iter()
        .fold(Span::EMPTY, |acc, &s| acc.union(s))
        .widen(cols, width)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_are_the_maximal_nonzero_stretches_and_survive_clearing() {
        let mut row = [0u8, 7, 7, 0, 0, 9, 0, 1, 1, 1];
        let mut runs = Runs::from(0);
        assert_eq!(runs.next_in(&row), Some(1..3));
        row[1..3].fill(0);
        assert_eq!(runs.next_in(&row), Some(5..6));
        assert_eq!(runs.next_in(&row), Some(7..10));
        assert_eq!(runs.next_in(&row), None);
        assert_eq!(Runs::from(6).next_in(&row), Some(7..10));
        assert_eq!(Runs::from(2).next_in(&[0, 0, 5, 5]), Some(2..4));
        assert_eq!(Runs::from(11).next_in(&row), None);
    }

    #[test]
    fn spans_cover_exactly_the_nonzero_bytes() {
        assert!(nonzero_span(&[0; 20]).is_empty());
        assert!(nonzero_span(&[]).is_empty());
        for (row, want) in [
            (vec![0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 7, 0], (2, 11)),
            (vec![1; 3], (0, 3)),
            (vec![0, 0, 0, 0, 0, 0, 0, 0, 0, 9], (9, 10)),
            (
                vec![0, 0, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0],
                (8, 9),
            ),
        ] {
            let s = nonzero_span(&row);
            assert_eq!((s.start, s.end), want, "{row:?}");
        }
    }

    #[test]
    fn nonzero_points_come_in_column_order_within_the_columns() {
        let mut row = [0u8; 21];
        for x in [0, 3, 9, 10, 17, 20] {
            row[x] = 1;
        }
        let mut out = Vec::with_capacity(21);
        push_nonzero(&row, 3..20, 7, &mut out);
        assert_eq!(out, [(3, 7), (9, 7), (10, 7), (17, 7)]);
    }

    #[test]
    fn reach_unions_neighbour_rows_and_widens_within_the_image() {
        let spans = [
            Span { start: 3, end: 5 },
            Span::EMPTY,
            Span { start: 8, end: 9 },
        ];
        assert_eq!(reach_of(&spans, 1, 1, 1, 10), Span { start: 2, end: 10 });
        assert_eq!(reach_of(&spans, 0, 0, 0, 10), Span { start: 3, end: 5 });
        assert!(reach_of(&spans, 1, 0, 3, 10).is_empty());
        assert_eq!(reach_of(&spans, 2, 2, 2, 10), Span { start: 1, end: 10 });
        assert_eq!(reach_of(&spans, 2, 0, 4, 10), Span { start: 4, end: 10 });
    }
}
