//! A fixed-size, log-linear latency histogram: no heap, `Copy`, O(1) record.
//!
//! Values are nanoseconds. Below 2^[`SUB_BITS`] ns every value has its own bucket; above, each
//! power of two is split into 2^[`SUB_BITS`] equal buckets (the HdrHistogram layout with one
//! significant binary digit group), so a reported quantile is never more than 1/32 ≈ 3 % above
//! the true sample. Values above 2^[`MAX_EXP`] ns (≈ 17 s) land in the last bucket; the exact
//! minimum, maximum and sum are kept besides the buckets, so `max` is always exact.
//!
//! Why not the `hdrhistogram` crate: it needs a heap allocation at construction and its type is
//! not `Copy`, while the monitor's snapshot is published to the reporter thread by plain copy.

/// Linear sub-buckets per power of two: 2^5 = 32, a 3 % bucket width.
pub const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Largest exponent with its own buckets: 2^34 ns ≈ 17.2 s.
pub const MAX_EXP: u32 = 34;
/// Number of buckets: the linear range, then `SUB` per exponent from `SUB_BITS` to `MAX_EXP`.
pub const BUCKETS: usize = SUB + (MAX_EXP - SUB_BITS + 1) as usize * SUB;

/// Counts of nanosecond values in [`BUCKETS`] fixed buckets.
#[derive(Clone, Copy, Debug)]
pub struct Histogram {
    counts: [u32; BUCKETS],
    count: u64,
    sum_ns: u64,
    min_ns: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: [0; BUCKETS],
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }
}

/// The bucket of value `v`.
fn index(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let exp = 63 - v.leading_zeros(); // >= SUB_BITS
    if exp > MAX_EXP {
        return BUCKETS - 1;
    }
    let mantissa = ((v >> (exp - SUB_BITS)) as usize) & (SUB - 1);
    SUB + (exp - SUB_BITS) as usize * SUB + mantissa
}

/// The largest value that falls in bucket `i`.
fn upper_bound(i: usize) -> u64 {
    if i < SUB {
        return i as u64;
    }
    let exp = ((i - SUB) / SUB) as u32 + SUB_BITS;
    let mantissa = ((i - SUB) % SUB) as u64;
    let step = 1u64 << (exp - SUB_BITS);
    (1u64 << exp) + (mantissa + 1) * step - 1
}

impl Histogram {
    /// Count one value. Budget: a few ns, no allocation, no branch on the heap.
    #[inline]
    pub fn record(&mut self, v_ns: u64) {
        let c = &mut self.counts[index(v_ns)];
        *c = c.saturating_add(1);
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(v_ns);
        self.min_ns = self.min_ns.min(v_ns);
        self.max_ns = self.max_ns.max(v_ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// Smallest value, 0 when empty.
    pub fn min_ns(&self) -> u64 {
        if self.count == 0 { 0 } else { self.min_ns }
    }

    /// Largest value (exact), 0 when empty.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Mean value, 0 when empty.
    pub fn mean_ns(&self) -> u64 {
        self.sum_ns.checked_div(self.count).unwrap_or(0)
    }

    /// The value at quantile `q` in [0, 1]: the upper edge of the bucket holding the
    /// ⌈q·n⌉-th smallest sample, capped by the exact maximum. 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                if i == BUCKETS - 1 {
                    return self.max_ns; // the overflow bucket has no upper edge
                }
                return upper_bound(i).min(self.max_ns).max(self.min_ns);
            }
        }
        self.max_ns
    }

    /// The summary the reports print.
    pub fn summary(&self) -> Quantiles {
        Quantiles {
            count: self.count,
            min_ns: self.min_ns(),
            p50_ns: self.quantile_ns(0.50),
            p90_ns: self.quantile_ns(0.90),
            p99_ns: self.quantile_ns(0.99),
            max_ns: self.max_ns(),
            mean_ns: self.mean_ns(),
        }
    }
}

/// Quantiles of one histogram, in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Quantiles {
    pub count: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub mean_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_tile_the_range_without_gaps_or_overlaps() {
        assert_eq!(index(0), 0);
        for i in 0..BUCKETS - 1 {
            let hi = upper_bound(i);
            assert_eq!(index(hi), i, "upper edge of bucket {i}");
            assert_eq!(index(hi + 1), i + 1, "value after bucket {i}");
        }
        assert_eq!(index(u64::MAX), BUCKETS - 1);
        assert_eq!(index(1 << (MAX_EXP + 1)), BUCKETS - 1);
    }

    #[test]
    fn quantiles_are_within_one_bucket_of_the_truth() {
        let mut h = Histogram::default();
        // 1..=10_000 µs: p50 = 5 ms, p99 = 9.9 ms exactly in the samples.
        for us in 1..=10_000u64 {
            h.record(us * 1_000);
        }
        let s = h.summary();
        assert_eq!(s.count, 10_000);
        assert_eq!(s.min_ns, 1_000);
        assert_eq!(s.max_ns, 10_000_000);
        assert_eq!(s.mean_ns, 5_000_500);
        for (got, want) in [
            (s.p50_ns, 5_000_000u64),
            (s.p90_ns, 9_000_000),
            (s.p99_ns, 9_900_000),
        ] {
            assert!(got >= want, "{got} below the true quantile {want}");
            assert!(
                (got - want) as f64 <= want as f64 / 32.0,
                "{got} more than one bucket above {want}"
            );
        }
    }

    #[test]
    fn small_values_are_exact_and_empty_is_zero() {
        let mut h = Histogram::default();
        assert_eq!(h.summary(), Quantiles::default());
        for v in [3, 3, 3, 7] {
            h.record(v);
        }
        assert_eq!(h.quantile_ns(0.5), 3);
        assert_eq!(h.quantile_ns(0.75), 3);
        assert_eq!(h.quantile_ns(1.0), 7);
        assert_eq!(h.min_ns(), 3);
    }

    #[test]
    fn huge_values_saturate_into_the_last_bucket_but_max_stays_exact() {
        let mut h = Histogram::default();
        h.record(1 << 40);
        h.record(5);
        assert_eq!(h.max_ns(), 1 << 40);
        assert_eq!(h.quantile_ns(1.0), 1 << 40);
        assert_eq!(h.quantile_ns(0.5), 5);
    }
}
