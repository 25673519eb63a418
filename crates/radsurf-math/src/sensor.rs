//! The sensor performance function (DESIGN.md "Sensor performance function", seed eq. 12).
//!
//! `f(r) = 1` for `r <= R/2`, `0` for `r >= R`, and between them the smooth step
//! `f = g(1-s) / (g(1-s) + g(s))` with `s = (r - R/2) / (R/2)` and `g(x) = exp(-1/x)`.
//! `f` is C^∞, monotone non-increasing, and every derivative vanishes at `R/2` and `R`.

use thiserror::Error;

/// An invalid sensing range.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("sensing range must be finite and > 0, got {0}")]
pub struct InvalidRange(pub f64);

/// The soft sensing range of a detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Performance {
    /// `R`: beyond it the detector's measurements are not attributed to a cell.
    range: f64,
}

impl Performance {
    /// A performance function with sensing range `R > 0`.
    pub fn new(range: f64) -> Result<Self, InvalidRange> {
        if range.is_finite() && range > 0.0 {
            Ok(Self { range })
        } else {
            Err(InvalidRange(range))
        }
    }

    /// `R`.
    pub fn range(&self) -> f64 {
        self.range
    }

    /// `(f, 1 - f, s)` in the transition band, computed so that neither side overflows.
    #[inline]
    fn band(&self, r: f64) -> (f64, f64, f64) {
        let half = 0.5 * self.range;
        let s = (r - half) / half;
        // f = 1 / (1 + e^x), x = 1/(1-s) - 1/s
        let x = 1.0 / (1.0 - s) - 1.0 / s;
        if x > 0.0 {
            let e = (-x).exp();
            (e / (1.0 + e), 1.0 / (1.0 + e), s)
        } else {
            let e = x.exp();
            (1.0 / (1.0 + e), e / (1.0 + e), s)
        }
    }

    /// `f(r)` for a ground distance `r >= 0`.
    #[inline]
    pub fn f(&self, r: f64) -> f64 {
        if r <= 0.5 * self.range {
            1.0
        } else if r >= self.range {
            0.0
        } else {
            self.band(r).0
        }
    }

    /// `f'(r)`, in closed form.
    #[inline]
    pub fn df(&self, r: f64) -> f64 {
        if r <= 0.5 * self.range || r >= self.range {
            return 0.0;
        }
        let (f, g, s) = self.band(r);
        let fg = f * g;
        if fg == 0.0 {
            return 0.0;
        }
        // d/ds f = -f (1 - f) dx/ds, dx/ds = 1/(1-s)^2 + 1/s^2; ds/dr = 2/R.
        let dx = 1.0 / ((1.0 - s) * (1.0 - s)) + 1.0 / (s * s);
        -fg * dx * (2.0 / self.range)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn rejects_bad_range() {
        assert!(Performance::new(0.0).is_err());
        assert!(Performance::new(-1.0).is_err());
        assert!(Performance::new(f64::NAN).is_err());
    }

    #[test]
    fn limits_and_midpoint() {
        let p = Performance::new(10.0).unwrap();
        assert_eq!(p.f(0.0), 1.0);
        assert_eq!(p.f(5.0), 1.0);
        assert_eq!(p.f(10.0), 0.0);
        assert_eq!(p.f(1e9), 0.0);
        // Symmetric step: f(3R/4) = 1/2.
        assert_relative_eq!(p.f(7.5), 0.5, epsilon = 1e-15);
        // f(R/2 + x) + f(R - x) = 1.
        for i in 1..50 {
            let x = 5.0 * f64::from(i) / 50.0;
            assert_relative_eq!(p.f(5.0 + x) + p.f(10.0 - x), 1.0, epsilon = 1e-14);
        }
    }

    #[test]
    fn monotone_and_continuous() {
        let p = Performance::new(4.0).unwrap();
        let mut prev = p.f(0.0);
        for i in 0..=4000 {
            let r = 4.5 * f64::from(i) / 4000.0;
            let f = p.f(r);
            assert!(f <= prev + 1e-15, "not monotone at {r}");
            assert!((f - prev).abs() < 0.01, "jump at {r}");
            assert!(p.df(r) <= 0.0);
            prev = f;
        }
        // Continuity of f and f' at R/2 and R (both flat there).
        for edge in [2.0, 4.0] {
            for eps in [1e-3, 1e-6, 1e-9] {
                assert!((p.f(edge + eps) - p.f(edge - eps)).abs() < 1e-20f64.max(eps));
                assert!(p.df(edge + eps).abs() < 1e-100 || eps > 1e-4);
                assert!(p.df(edge - eps).abs() < 1e-100 || eps > 1e-4);
            }
        }
    }

    #[test]
    fn derivative_matches_finite_differences() {
        let p = Performance::new(10.0).unwrap();
        for i in 1..200 {
            let r = 5.0 + 5.0 * f64::from(i) / 200.0;
            let h = 1e-6;
            let fd = (p.f(r + h) - p.f(r - h)) / (2.0 * h);
            assert_relative_eq!(p.df(r), fd, epsilon = 1e-8, max_relative = 1e-6);
        }
    }
}
