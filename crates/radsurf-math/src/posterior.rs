//! The per-cell activity posterior (DESIGN.md "The per-cell posterior").
//!
//! A cell holds attributed counts `c >= 0` and exposure `lambda >= 0`; with a uniform prior on
//! `[alpha_min, alpha_max]` its posterior is `p(alpha) ∝ alpha^c exp(-lambda alpha)` on that
//! interval, a Gamma(`c + 1`, `lambda`) truncated to the prior.
//!
//! # How it is evaluated
//! Everything is computed in `v = ln alpha`, where the density (Jacobian included) is
//! `exp(g(v))` with `g(v) = a v - lambda e^v`, `a = c + 1`: strictly concave, with its peak at
//! `v* = ln(a / lambda)` and curvature `a` there. The peak `v0` is `v*` clamped to the prior.
//! Writing `s = v - v0` and `b = lambda e^v0`, the log-density relative to the peak is
//! `delta(s) = a s - b expm1(s) <= 0`, of order one over the region that holds the mass, so
//! nothing large cancels even at `c = 1e7`. The entropy in nats is
//! `h = ln ∫ e^delta ds - E[delta] + v0 + E[s]`.
//!
//! - Peak inside the prior and both bounds more than [`WINDOW_NATS`] below it: the truncation
//!   is negligible (below 1e-13 of the mass) and the untruncated Gamma entropy is used in
//!   closed form (`ln Γ(a) - c ψ(a) + a - ln lambda`, in a non-cancelling Stirling form for
//!   large `a`).
//! - `lambda = 0`: a power law on the interval, in closed form.
//! - Otherwise: Gauss-Legendre quadrature in `s` over the window where `delta >= -WINDOW_NATS`,
//!   clipped to the prior and found by Newton's method from the outside (which, `delta` being
//!   concave, never undershoots). The window is split at the peak when the peak is inside, and
//!   the node count follows the drop in nats across each panel. A posterior piled against a
//!   bound is thereby resolved however narrow the spike, which a fixed window cannot do.

use crate::gauss;
use thiserror::Error;

/// Nats below the peak at which the window ends; the mass beyond is below ~1e-13.
pub const WINDOW_NATS: f64 = 30.0;

/// Invalid inputs to the posterior.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PosteriorError {
    /// Counts must be finite and non-negative.
    #[error("counts must be finite and >= 0, got {0}")]
    InvalidCounts(f64),
    /// Exposure must be finite and non-negative.
    #[error("exposure must be finite and >= 0, got {0}")]
    InvalidExposure(f64),
    /// The prior interval must satisfy `0 < alpha_min < alpha_max < inf`.
    #[error("prior interval must satisfy 0 < alpha_min < alpha_max < inf, got [{min}, {max}]")]
    InvalidPrior {
        /// The lower bound given.
        min: f64,
        /// The upper bound given.
        max: f64,
    },
    /// A credible level must lie strictly between 0 and 1.
    #[error("credible level must be in (0, 1), got {0}")]
    InvalidLevel(f64),
}

/// The uniform prior on `[alpha_min, alpha_max]`, with the logarithms the hot path needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Lower bound of the activity, counts/s at 1 m for `chi = 1`.
    alpha_min: f64,
    /// Upper bound of the activity.
    alpha_max: f64,
    /// `ln alpha_min`, the lower bound in the quadrature variable.
    ln_min: f64,
    /// `ln alpha_max`, the upper bound in the quadrature variable.
    ln_max: f64,
    /// `ln(alpha_max - alpha_min)`: the prior's entropy in nats.
    ln_width: f64,
}

/// Everything the map shows about one cell's posterior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Differential entropy in bits.
    pub entropy_bits: f64,
    /// Posterior mean activity.
    pub mean: f64,
    /// Posterior standard deviation.
    pub std: f64,
    /// Lower end of the central 95% credible interval.
    pub ci95_low: f64,
    /// Upper end of the central 95% credible interval.
    pub ci95_high: f64,
    /// `log2(alpha_max - alpha_min) - entropy_bits`.
    pub mutual_information_bits: f64,
}

impl Prior {
    /// A prior on `[alpha_min, alpha_max]`; requires `0 < alpha_min < alpha_max < inf`.
    pub fn new(alpha_min: f64, alpha_max: f64) -> Result<Self, PosteriorError> {
        let ok = alpha_min.is_finite()
            && alpha_max.is_finite()
            && alpha_min > 0.0
            && alpha_max > alpha_min;
        if !ok {
            return Err(PosteriorError::InvalidPrior {
                min: alpha_min,
                max: alpha_max,
            });
        }
        let ln_min = alpha_min.ln();
        let ln_max = alpha_max.ln();
        // ln(max - min) without cancellation when the bounds are close.
        let ln_width = ln_max + (-(ln_min - ln_max).exp_m1()).ln();
        Ok(Self {
            alpha_min,
            alpha_max,
            ln_min,
            ln_max,
            ln_width,
        })
    }

    /// Lower bound.
    pub fn alpha_min(&self) -> f64 {
        self.alpha_min
    }

    /// Upper bound.
    pub fn alpha_max(&self) -> f64 {
        self.alpha_max
    }

    /// The prior's entropy in bits, the most any posterior can have.
    pub fn max_entropy_bits(&self) -> f64 {
        self.ln_width / std::f64::consts::LN_2
    }

    /// Entropy in bits of the posterior with counts `c` and exposure `lambda`, validated.
    pub fn entropy_bits(&self, c: f64, lambda: f64) -> Result<f64, PosteriorError> {
        check(c, lambda)?;
        Ok(self.entropy_bits_unchecked(c, lambda))
    }

    /// Entropy in bits for inputs the caller has already validated (`c`, `lambda` finite and
    /// `>= 0`): the hot path. Invalid inputs give an unspecified value, never a panic.
    #[inline]
    pub fn entropy_bits_unchecked(&self, c: f64, lambda: f64) -> f64 {
        self.entropy_nats(c, lambda) / std::f64::consts::LN_2
    }

    /// Mutual information in bits between the activity and the data: prior entropy minus
    /// posterior entropy.
    pub fn mutual_information_bits(&self, c: f64, lambda: f64) -> Result<f64, PosteriorError> {
        Ok(self.max_entropy_bits() - self.entropy_bits(c, lambda)?)
    }

    fn entropy_nats(&self, c: f64, lambda: f64) -> f64 {
        let a = c + 1.0;
        if lambda <= 0.0 {
            return self.power_law_entropy(c);
        }
        let v_star = a.ln() - lambda.ln();
        let Some(w) = self.window(a, lambda, v_star) else {
            return crate::special::gamma_entropy_unit_rate(a) - lambda.ln();
        };
        let m = w.entropy_moments();
        (m.s0 * w.scale).ln() - m.sd / m.s0 + w.v0 + m.ss / m.s0
    }

    /// Closed-form entropy of `p ∝ alpha^c` on the prior (exposure zero).
    fn power_law_entropy(&self, c: f64) -> f64 {
        let a = c + 1.0;
        let d = a * (self.ln_max - self.ln_min);
        // ln Z - c E[ln alpha], rearranged so that nothing of size a ln(alpha_max) cancels.
        let q = d / d.exp_m1() - 1.0;
        let q = if q.is_finite() { q } else { -1.0 };
        self.ln_max - a.ln() + (-(-d).exp_m1()).ln() - (c / a) * q
    }

    /// The quadrature window, or `None` when the truncation is negligible.
    #[inline]
    fn window(&self, a: f64, lambda: f64, v_star: f64) -> Option<Window> {
        let s1 = self.ln_min - v_star;
        let s2 = self.ln_max - v_star;
        let (v0, b) = if s1 < 0.0 && s2 > 0.0 {
            // Peak inside: are both bounds far enough below it?
            let d1 = a * (s1 - s1.exp_m1());
            let d2 = a * (s2 - s2.exp_m1());
            if d1 < -WINDOW_NATS && d2 < -WINDOW_NATS {
                return None;
            }
            (v_star, a)
        } else if s1 >= 0.0 {
            (self.ln_min, lambda * self.alpha_min)
        } else {
            (self.ln_max, lambda * self.alpha_max)
        };
        Some(Window::new(a, b, v0, self.ln_min - v0, self.ln_max - v0))
    }

    /// All layers of the posterior, validated.
    pub fn summary(&self, c: f64, lambda: f64) -> Result<Summary, PosteriorError> {
        check(c, lambda)?;
        let entropy_bits = self.entropy_bits_unchecked(c, lambda);
        let a = c + 1.0;
        let w = self.full_window(a, lambda);
        let (mean, std) = if lambda > 0.0 && self.window(a, lambda, a.ln() - lambda.ln()).is_none()
        {
            (a / lambda, a.sqrt() / lambda)
        } else {
            w.mean_std()
        };
        let (ci95_low, ci95_high) = (w.quantile(0.025), w.quantile(0.975));
        Ok(Summary {
            entropy_bits,
            mean,
            std,
            ci95_low,
            ci95_high,
            mutual_information_bits: self.max_entropy_bits() - entropy_bits,
        })
    }

    /// Central credible interval at `level` (e.g. 0.95).
    pub fn credible_interval(
        &self,
        c: f64,
        lambda: f64,
        level: f64,
    ) -> Result<(f64, f64), PosteriorError> {
        check(c, lambda)?;
        if !(level > 0.0 && level < 1.0) {
            return Err(PosteriorError::InvalidLevel(level));
        }
        let w = self.full_window(c + 1.0, lambda);
        let tail = 0.5 * (1.0 - level);
        Ok((w.quantile(tail), w.quantile(1.0 - tail)))
    }

    /// The window even when the truncation is negligible (for moments and quantiles).
    fn full_window(&self, a: f64, lambda: f64) -> Window {
        if lambda <= 0.0 {
            return Window::new(a, 0.0, self.ln_max, self.ln_min - self.ln_max, 0.0);
        }
        let v_star = a.ln() - lambda.ln();
        let s1 = self.ln_min - v_star;
        let s2 = self.ln_max - v_star;
        let (v0, b) = if s1 < 0.0 && s2 > 0.0 {
            (v_star, a)
        } else if s1 >= 0.0 {
            (self.ln_min, lambda * self.alpha_min)
        } else {
            (self.ln_max, lambda * self.alpha_max)
        };
        Window::new(a, b, v0, self.ln_min - v0, self.ln_max - v0)
    }
}

fn check(c: f64, lambda: f64) -> Result<(), PosteriorError> {
    if !(c.is_finite() && c >= 0.0) {
        return Err(PosteriorError::InvalidCounts(c));
    }
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(PosteriorError::InvalidExposure(lambda));
    }
    Ok(())
}

/// The region of `s = ln alpha - v0` that holds the posterior mass, and its density.
#[derive(Debug, Clone, Copy)]
struct Window {
    /// Shape `c + 1`: the coefficient of `s` in `delta`.
    a: f64,
    /// `lambda e^v0`: the coefficient of `expm1(s)` in `delta`.
    b: f64,
    /// The peak (or the bound it is clamped to), in `ln alpha`.
    v0: f64,
    /// Left end of the window, relative to `v0`.
    lo: f64,
    /// Right end of the window, relative to `v0`.
    hi: f64,
    /// Jacobian of the map from `[-1, 1]` per panel; carried so `∫ e^delta` has its scale.
    scale: f64,
}

/// Weighted sums over the window: `∫ e^delta`, `∫ e^delta delta`, `∫ e^delta s`, without the
/// common Jacobian factor (in `scale`).
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    s0: f64,
    sd: f64,
    ss: f64,
}

impl Window {
    fn new(a: f64, b: f64, v0: f64, s_min: f64, s_max: f64) -> Self {
        let lo = if s_min < 0.0 {
            Self::edge(a, b, s_min, -1.0)
        } else {
            0.0
        };
        let hi = if s_max > 0.0 {
            Self::edge(a, b, s_max, 1.0)
        } else {
            0.0
        };
        Self {
            a,
            b,
            v0,
            lo,
            hi,
            scale: 1.0,
        }
    }

    #[inline]
    fn delta(a: f64, b: f64, s: f64) -> f64 {
        a * s - b * s.exp_m1()
    }

    /// The point on side `dir` where `delta = -WINDOW_NATS`, or `bound` if the density is
    /// still above that there. Newton from a point outside the root converges monotonically
    /// because `delta` is concave; we stop within a nat of the root, on the outside.
    fn edge(a: f64, b: f64, bound: f64, dir: f64) -> f64 {
        if Self::delta(a, b, bound) >= -WINDOW_NATS {
            return bound;
        }
        // A starting point that is provably outside the root (see the module notes).
        let start = if dir < 0.0 {
            -(WINDOW_NATS + b) / a
        } else {
            // Here b >= a (peak inside or clamped to the lower bound).
            (2.0 * (1.0 + WINDOW_NATS / a)).ln()
        };
        let mut s = if dir < 0.0 {
            start.max(bound)
        } else {
            start.min(bound)
        };
        for _ in 0..60 {
            let d = Self::delta(a, b, s) + WINDOW_NATS;
            if d > -1.0 {
                break;
            }
            let slope = a - b * s.exp();
            s -= d / slope;
        }
        s
    }

    /// Panels of the window: split at the peak when it is inside.
    fn panels(&self) -> ([(f64, f64); 2], usize) {
        if self.lo < 0.0 && self.hi > 0.0 {
            ([(self.lo, 0.0), (0.0, self.hi)], 2)
        } else {
            ([(self.lo, self.hi), (0.0, 0.0)], 1)
        }
    }

    /// Entropy sums with the node count chosen per panel by the drop in nats across it.
    fn entropy_moments(&self) -> Moments {
        let (panels, n) = self.panels();
        let mut m = Moments::default();
        for &(l, r) in &panels[..n] {
            let drop = -Self::delta(self.a, self.b, l).min(Self::delta(self.a, self.b, r));
            let half = 0.5 * (r - l);
            let mid = 0.5 * (r + l);
            let p = if drop < 0.5 {
                self.sums(&gauss::gl8().nodes, &gauss::gl8().weights, mid, half)
            } else if drop < 4.0 {
                self.sums(&gauss::gl12().nodes, &gauss::gl12().weights, mid, half)
            } else if drop < 14.0 {
                self.sums(&gauss::gl16().nodes, &gauss::gl16().weights, mid, half)
            } else {
                self.sums(&gauss::gl24().nodes, &gauss::gl24().weights, mid, half)
            };
            m.s0 += p.s0 * half;
            m.sd += p.sd * half;
            m.ss += p.ss * half;
        }
        m
    }

    #[inline]
    fn sums(&self, nodes: &[f64], weights: &[f64], mid: f64, half: f64) -> Moments {
        let mut m = Moments::default();
        for (&t, &wt) in nodes.iter().zip(weights) {
            let s = mid + half * t;
            let d = self.a * s - self.b * (s.exp() - 1.0);
            let w = wt * d.exp();
            m.s0 += w;
            m.sd += w * d;
            m.ss += w * s;
        }
        m
    }

    /// Integrates `e^delta * f(s)` over `[l, r]` with a 64-node rule on each of `k` panels.
    fn integrate(&self, l: f64, r: f64, k: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
        let rule = gauss::gl64();
        let width = (r - l) / k as f64;
        let mut total = 0.0;
        for j in 0..k {
            let pl = l + width * j as f64;
            let half = 0.5 * width;
            let mid = pl + half;
            let mut acc = 0.0;
            for (&t, &wt) in rule.nodes.iter().zip(&rule.weights) {
                let s = mid + half * t;
                acc += wt * Self::delta(self.a, self.b, s).exp() * f(s);
            }
            total += acc * half;
        }
        total
    }

    /// Integral over `[l, r]` split at the peak, for accuracy on both flanks.
    fn integrate_split(&self, l: f64, r: f64, f: impl FnMut(f64) -> f64 + Copy) -> f64 {
        if l < 0.0 && r > 0.0 {
            self.integrate(l, 0.0, 4, f) + self.integrate(0.0, r, 4, f)
        } else {
            self.integrate(l, r, 4, f)
        }
    }

    /// Mean and standard deviation of alpha by quadrature, centred at the peak.
    fn mean_std(&self) -> (f64, f64) {
        let z = self.integrate_split(self.lo, self.hi, |_| 1.0);
        // e^s - 1 keeps its relative precision near the peak.
        let m1 = self.integrate_split(self.lo, self.hi, |s| s.exp_m1()) / z;
        let m2 = self.integrate_split(self.lo, self.hi, |s| s.exp_m1().powi(2)) / z;
        let scale = self.v0.exp();
        let var = (m2 - m1 * m1).max(0.0);
        (scale * (1.0 + m1), scale * var.sqrt())
    }

    /// The `p`-quantile of alpha, by bisection on the quadrature CDF.
    fn quantile(&self, p: f64) -> f64 {
        let z = self.integrate_split(self.lo, self.hi, |_| 1.0);
        let (mut l, mut r) = (self.lo, self.hi);
        for _ in 0..200 {
            let m = 0.5 * (l + r);
            if m <= l || m >= r {
                break;
            }
            let cdf = self.integrate_split(self.lo, m, |_| 1.0) / z;
            if cdf < p {
                l = m;
            } else {
                r = m;
            }
            if (r - l) <= 1e-15 * (1.0 + self.v0.abs()) {
                break;
            }
        }
        (self.v0 + 0.5 * (l + r)).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn prior(a: f64, b: f64) -> Prior {
        Prior::new(a, b).unwrap()
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            Prior::new(0.0, 1.0),
            Err(PosteriorError::InvalidPrior { .. })
        ));
        assert!(matches!(
            Prior::new(2.0, 1.0),
            Err(PosteriorError::InvalidPrior { .. })
        ));
        assert!(matches!(
            Prior::new(1.0, 1.0),
            Err(PosteriorError::InvalidPrior { .. })
        ));
        assert!(matches!(
            Prior::new(f64::NAN, 1.0),
            Err(PosteriorError::InvalidPrior { .. })
        ));
        assert!(matches!(
            Prior::new(1.0, f64::INFINITY),
            Err(PosteriorError::InvalidPrior { .. })
        ));
        let p = prior(1.0, 10.0);
        assert_eq!(
            p.entropy_bits(-1.0, 1.0),
            Err(PosteriorError::InvalidCounts(-1.0))
        );
        assert!(matches!(
            p.entropy_bits(f64::NAN, 1.0),
            Err(PosteriorError::InvalidCounts(_))
        ));
        assert_eq!(
            p.entropy_bits(1.0, -0.5),
            Err(PosteriorError::InvalidExposure(-0.5))
        );
        assert!(matches!(
            p.summary(1.0, f64::INFINITY),
            Err(PosteriorError::InvalidExposure(_))
        ));
        assert!(matches!(
            p.credible_interval(1.0, 1.0, 1.0),
            Err(PosteriorError::InvalidLevel(_))
        ));
    }

    #[test]
    fn no_data_is_the_prior() {
        let p = prior(1.0, 1000.0);
        let s = p.summary(0.0, 0.0).unwrap();
        assert_relative_eq!(s.entropy_bits, 999f64.log2(), epsilon = 1e-12);
        assert_relative_eq!(s.mutual_information_bits, 0.0, epsilon = 1e-12);
        assert_relative_eq!(s.mean, 500.5, max_relative = 1e-10);
        assert_relative_eq!(s.std, 999.0 / 12f64.sqrt(), max_relative = 1e-10);
        assert_relative_eq!(s.ci95_low, 1.0 + 0.025 * 999.0, max_relative = 1e-9);
        assert_relative_eq!(s.ci95_high, 1.0 + 0.975 * 999.0, max_relative = 1e-9);
    }

    #[test]
    fn power_law_closed_form_matches_quadrature() {
        // Exposure zero, counts c: p ∝ alpha^c. Analytic entropy by antiderivatives.
        let (lo, hi) = (2.0f64, 7.0f64);
        let p = prior(lo, hi);
        for c in [0.5f64, 1.0, 3.0, 40.0] {
            let a = c + 1.0;
            let z = (hi.powf(a) - lo.powf(a)) / a;
            let e_ln = (hi.powf(a) * hi.ln() - lo.powf(a) * lo.ln()) / (a * z) - 1.0 / a;
            let h = z.ln() - c * e_ln;
            assert_relative_eq!(p.entropy_nats(c, 0.0), h, epsilon = 1e-12);
        }
    }

    #[test]
    fn untruncated_is_the_gamma_entropy() {
        // Concentrated well inside the prior: Gamma(a, lambda) entropy.
        let p = prior(1.0, 1000.0);
        let (c, lam) = (5000.0, 100.0);
        let a = c + 1.0;
        let h = crate::special::ln_gamma(a) - c * crate::special::digamma(a) + a - f64::ln(lam);
        assert_relative_eq!(p.entropy_nats(c, lam), h, epsilon = 1e-9);
        let s = p.summary(c, lam).unwrap();
        assert_relative_eq!(s.mean, a / lam, max_relative = 1e-14);
        assert_relative_eq!(s.std, a.sqrt() / lam, max_relative = 1e-14);
    }

    #[test]
    fn closed_form_and_quadrature_agree_at_the_switch() {
        // Just where the truncation becomes negligible both paths must give the same value.
        let p = prior(1.0, 10.0);
        let lam: f64 = 1000.0;
        for i in 0..400 {
            let c = 1000.0 + 20.0 * f64::from(i);
            let a = c + 1.0;
            let v_star = a.ln() - lam.ln();
            let w = p.full_window(a, lam);
            let m = w.entropy_moments();
            let quad = (m.s0 * w.scale).ln() - m.sd / m.s0 + w.v0 + m.ss / m.s0;
            let direct = p.entropy_nats(c, lam);
            if p.window(a, lam, v_star).is_none() {
                assert_relative_eq!(quad, direct, epsilon = 2e-9);
            }
        }
    }
}
