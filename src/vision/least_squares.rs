//! A least-squares straight line `x = p + q·y` from running sums, for the image line of a
//! marking's segments, the image angle of a straight marking at start-up, and the floor line of
//! a stop line's near edge. Fitting x on y keeps the slope insensitive to points spread across
//! the line (the ends of yellow dashes). No allocation.

/// The sums n, Σy, Σy², Σx, Σxy, Σx² of the points added so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct XOnY {
    n: f64,
    sy: f64,
    syy: f64,
    sx: f64,
    sxy: f64,
    sxx: f64,
}

impl XOnY {
    pub fn add(&mut self, x: f64, y: f64) {
        self.n += 1.0;
        self.sy += y;
        self.syy += y * y;
        self.sx += x;
        self.sxy += x * y;
        self.sxx += x * x;
    }

    /// How many points were added.
    pub fn count(&self) -> usize {
        self.n as usize
    }

    /// The line's (p, q), or `None` when the points do not spread in y.
    pub fn line(&self) -> Option<(f64, f64)> {
        let det = self.n * self.syy - self.sy * self.sy;
        if det.abs() < 1e-9 {
            return None;
        }
        let q = (self.n * self.sxy - self.sy * self.sx) / det;
        Some(((self.sx - q * self.sy) / self.n, q))
    }

    /// The standard deviation of slope `q` (this fit's) from the residuals about the line;
    /// needs more than two points.
    pub fn slope_std(&self, q: f64) -> f64 {
        let n = self.n;
        let y_var = self.syy - self.sy * self.sy / n;
        let x_var = self.sxx - self.sx * self.sx / n;
        let xy_cov = self.sxy - self.sx * self.sy / n;
        let residual_var = (x_var - q * xy_cov).max(0.0) / (n - 2.0);
        (residual_var / y_var).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_a_line_give_it_with_no_spread_and_scatter_gives_a_spread() {
        let mut fit = XOnY::default();
        for y in 0..5 {
            fit.add(2.0 + 0.5 * y as f64, y as f64);
        }
        let (p, q) = fit.line().unwrap();
        assert!(
            (p - 2.0).abs() < 1e-12 && (q - 0.5).abs() < 1e-12,
            "{p} {q}"
        );
        assert!(fit.slope_std(q) < 1e-6);
        fit.add(10.0, 2.0);
        let (_, q) = fit.line().unwrap();
        assert!(fit.slope_std(q) > 0.1);
        let mut level = XOnY::default();
        level.add(1.0, 3.0);
        level.add(2.0, 3.0);
        assert_eq!(level.line(), None, "all at one y");
        assert_eq!(level.count(), 2);
    }
}
