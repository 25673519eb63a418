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

use crate::fastmath as fm;
use crate::gauss::{self, FixedRule};
use thiserror::Error;

/// Nats below the peak at which the quadrature window ends. The mass left out is about
/// `e^-22 / (2 sqrt(22 π)) < 2e-11` of the total, which moves the entropy by less than
/// `5e-10` nats: three orders of magnitude inside the 1e-6 bit target.
pub const WINDOW_NATS: f64 = 22.0;

/// The untruncated closed form is used when both prior bounds lie at least this many nats
/// below the peak: the truncated mass is then below ~1e-9, which changes the entropy by less
/// than `mass * (nats + 1) < 3e-8` nats (the `tails_far_below_the_peak_are_negligible` test
/// checks it against the quadrature).
pub const CLOSED_FORM_NATS: f64 = 18.0;

/// Node counts by the drop in nats across a panel, from the `node_error_by_drop` tuning
/// run (errors relative to the panel's mass, worst of 200 000 random posteriors): each tier
/// stays below 2e-9, which even multiplied by the ~23 nats of `E[delta]` is a factor of 15
/// inside the 1e-6 bit target. Beyond the last tier (up to the window's 23 nats) 20 nodes
/// give 5e-11.
const TIERS: [(f64, usize); 5] = [(0.5, 6), (1.0, 8), (2.0, 10), (4.0, 12), (14.0, 16)];

/// Panels narrower than this in `s` evaluate `expm1(s) - s` by its series, so that a
/// posterior with `c` up to 1e11 keeps full precision near its peak.
const SERIES_HALF_WIDTH: f64 = 0.35;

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

    /// Entropies in bits of many cells at once (`out[i]` for `counts[i]`, `exposure[i]`),
    /// for inputs already validated as in [`Prior::entropy_bits_unchecked`].
    ///
    /// # Panics
    /// If the three slices differ in length.
    pub fn entropy_bits_batch(&self, counts: &[f64], exposure: &[f64], out: &mut [f64]) {
        assert!(
            counts.len() == exposure.len() && counts.len() == out.len(),
            "slices differ in length"
        );
        batch(self, counts, exposure, out);
    }

    /// Mutual information in bits between the activity and the data: prior entropy minus
    /// posterior entropy.
    pub fn mutual_information_bits(&self, c: f64, lambda: f64) -> Result<f64, PosteriorError> {
        Ok(self.max_entropy_bits() - self.entropy_bits(c, lambda)?)
    }

    #[inline(always)]
    fn entropy_nats(&self, c: f64, lambda: f64) -> f64 {
        let a = c + 1.0;
        if lambda <= 0.0 {
            return self.power_law_entropy(c);
        }
        let ln_a = fm::ln(a);
        let ln_lambda = fm::ln(lambda);
        let v_star = ln_a - ln_lambda;
        let s1 = self.ln_min - v_star;
        let s2 = self.ln_max - v_star;
        if s1 < 0.0 && s2 > 0.0 {
            let far1 = far_below_peak(a, s1);
            let far2 = far_below_peak(a, s2);
            if far1 && far2 {
                return crate::special::gamma_entropy_unit_rate_ln(a, ln_a) - ln_lambda;
            }
            if far1 || far2 {
                return one_sided(a, ln_a, v_star, if far1 { s2 } else { s1 });
            }
        }
        let w = self.full_window(a, lambda);
        let m = w.entropy_moments();
        fm::ln(m.s0) - m.sd / m.s0 + w.v0 + m.ss / m.s0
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
    #[inline(always)]
    fn window(&self, a: f64, lambda: f64, v_star: f64) -> Option<Window> {
        let s1 = self.ln_min - v_star;
        let s2 = self.ln_max - v_star;
        let (v0, b) = if s1 < 0.0 && s2 > 0.0 {
            // Peak inside: are both bounds far enough below it?
            if far_below_peak(a, s1) && far_below_peak(a, s2) {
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

    /// Posterior mean and standard deviation, fast enough to fill a map layer (one pass of
    /// 64 nodes on each side of the peak where the truncation matters, closed form where it
    /// does not); for validated inputs as in [`Prior::entropy_bits_unchecked`].
    pub fn mean_std_unchecked(&self, c: f64, lambda: f64) -> (f64, f64) {
        let a = c + 1.0;
        if lambda > 0.0 && self.window(a, lambda, a.ln() - lambda.ln()).is_none() {
            return (a / lambda, a.sqrt() / lambda);
        }
        self.full_window(a, lambda).mean_std_quick()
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

fn batch(prior: &Prior, counts: &[f64], exposure: &[f64], out: &mut [f64]) {
    for ((o, &c), &l) in out.iter_mut().zip(counts).zip(exposure) {
        *o = prior.entropy_nats(c, l) * std::f64::consts::LOG2_E;
    }
}

/// Entropy in nats when the peak is inside the prior and only the bound at `s_near` (relative
/// to the peak) truncates: the untruncated Gamma's sums in closed form, less those of the
/// tail cut away beyond `s_near`, which one quadrature panel gives. The tail holds at most
/// about half the mass (the peak is inside), so the subtraction costs no precision.
#[inline(always)]
fn one_sided(a: f64, ln_a: f64, v_star: f64, s_near: f64) -> f64 {
    let (ln_z, e_delta, e_s) = crate::special::gamma_log_moments(a, ln_a);
    let z = fm::exp(ln_z);
    let (l, r, drop) = if s_near > 0.0 {
        let (edge, d_edge) = Window::edge(a, a, 709.0, 1.0);
        (s_near, edge, Window::delta(a, a, s_near) - d_edge)
    } else {
        let (edge, d_edge) = Window::edge(a, a, -1e10, -1.0);
        (edge, s_near, Window::delta(a, a, s_near) - d_edge)
    };
    let w = Window {
        a,
        b: a,
        v0: v_star,
        lo: l,
        hi: r,
        dlo: 0.0,
        dhi: 0.0,
    };
    let t = if r > l {
        w.panel(l, r, drop)
    } else {
        Moments::default()
    };
    let s0 = z - t.s0;
    let sd = z * e_delta - t.sd;
    let ss = z * e_s - t.ss;
    fm::ln(s0) - sd / s0 + v_star + ss / s0
}

/// Whether `delta(s) = a (s - expm1(s)) < -CLOSED_FORM_NATS` for an interior peak. The
/// cubic bound `s - expm1(s) <= -s^2/2 - s^3/6` (valid for all `s`, positive for `s > -3`)
/// decides most cases without an exponential.
#[inline(always)]
fn far_below_peak(a: f64, s: f64) -> bool {
    let cubic = s * s * (0.5 + s * (1.0 / 6.0));
    if s > -3.0 && a * cubic > CLOSED_FORM_NATS {
        return true;
    }
    a * (s - (fm::exp(s) - 1.0)) < -CLOSED_FORM_NATS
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
    /// `delta(lo)`: how far the density has dropped at the left end, in nats.
    dlo: f64,
    /// `delta(hi)`.
    dhi: f64,
}

/// Weighted sums over the window: `∫ e^delta`, `∫ e^delta delta`, `∫ e^delta s`.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    s0: f64,
    sd: f64,
    ss: f64,
}

impl Moments {
    #[inline(always)]
    fn add(&mut self, o: Moments) {
        self.s0 += o.s0;
        self.sd += o.sd;
        self.ss += o.ss;
    }
}

impl Window {
    #[inline(always)]
    fn new(a: f64, b: f64, v0: f64, s_min: f64, s_max: f64) -> Self {
        let (lo, dlo) = if s_min < 0.0 {
            Self::edge(a, b, s_min, -1.0)
        } else {
            (0.0, 0.0)
        };
        let (hi, dhi) = if s_max > 0.0 {
            Self::edge(a, b, s_max, 1.0)
        } else {
            (0.0, 0.0)
        };
        Self {
            a,
            b,
            v0,
            lo,
            hi,
            dlo,
            dhi,
        }
    }

    #[inline(always)]
    fn delta(a: f64, b: f64, s: f64) -> f64 {
        if s.abs() < SERIES_HALF_WIDTH {
            (a - b) * s - b * fm::expm1_minus_x_small(s)
        } else {
            a * s - b * (fm::exp(s) - 1.0)
        }
    }

    /// The point on side `dir` where `delta = -WINDOW_NATS` (or `bound`, if the density is
    /// still above that there), with `delta` at it.
    ///
    /// Since `e^s - 1 >= s + s^2/2 + s^3/6` for every `s`, the cubic
    /// `P(s) = (a - b) s - b (s^2/2 + s^3/6)` bounds `delta` from above, so a root of
    /// `P = -WINDOW_NATS` is outside the window's true edge, by about `b s^4 / 24` nats. On
    /// `s > -1` the cubic is concave and monotone on each side of the peak, so Newton's
    /// method on it from an outside point stays outside and converges without a single
    /// exponential. Where the cubic is too loose (small `b`) or its root lies beyond
    /// `s = -1`, Newton runs on `delta` itself, again from outside (`delta` is concave).
    /// Either way it stops within a nat of the root, on the outside.
    #[inline(always)]
    fn edge(a: f64, b: f64, bound: f64, dir: f64) -> (f64, f64) {
        let db = Self::delta(a, b, bound);
        if db >= -WINDOW_NATS {
            return (bound, db);
        }
        let v = WINDOW_NATS;
        if b >= 100.0 {
            let p = |s: f64| (a - b) * s - b * s * s * (0.5 + s * (1.0 / 6.0));
            let dp = |s: f64| (a - b) - b * s * (1.0 + 0.5 * s);
            // Outside starting points (see above): b s^2/2 >= V on the right (where b >= a);
            // on the left, b s^2 (3 + s)/6 >= V at s = -sqrt(3V/b) if that is >= -1, and
            // (a - b) s <= -V at s = -V/(a - b) when a > b.
            let start = if dir > 0.0 {
                Some((2.0 * v / b).sqrt())
            } else {
                let mut s0 = -(3.0 * v / b).sqrt();
                if a > b {
                    s0 = s0.max(-v / (a - b));
                }
                (s0 >= -1.0).then_some(s0)
            };
            if let Some(mut s) = start {
                for _ in 0..30 {
                    let d = p(s) + v;
                    if d > -0.5 {
                        break;
                    }
                    s -= d / dp(s);
                }
                // Never beyond the bound; the cubic root is where the density is already
                // below the window's floor.
                let s = if dir < 0.0 {
                    s.max(bound)
                } else {
                    s.min(bound)
                };
                return (s, Self::delta(a, b, s));
            }
        }
        // Small b, or the left edge beyond s = -1: Newton on delta from outside points:
        // delta <= a s + b on the left, and delta <= -a (e^s - 1 - s) with b >= a on the right.
        let start = if dir < 0.0 {
            -(v + b) / a
        } else {
            (2.0 * (1.0 + v / a)).ln()
        };
        let mut s = if dir < 0.0 {
            start.max(bound)
        } else {
            start.min(bound)
        };
        let mut ds = Self::delta(a, b, s);
        for _ in 0..60 {
            let d = ds + v;
            if d > -1.0 {
                break;
            }
            let slope = a - b * fm::exp(s);
            s -= d / slope;
            ds = Self::delta(a, b, s);
        }
        (s, ds)
    }

    /// Panels of the window, each with the drop in nats across it: split at the peak when
    /// it is inside.
    #[inline(always)]
    fn panels(&self) -> ([(f64, f64, f64); 2], usize) {
        if self.lo < 0.0 && self.hi > 0.0 {
            ([(self.lo, 0.0, -self.dlo), (0.0, self.hi, -self.dhi)], 2)
        } else {
            (
                [(self.lo, self.hi, -self.dlo.min(self.dhi)), (0.0, 0.0, 0.0)],
                1,
            )
        }
    }

    /// Entropy sums over the window, panel by panel (see [`TIERS`]).
    #[inline(always)]
    fn entropy_moments(&self) -> Moments {
        let (panels, n) = self.panels();
        let mut m = Moments::default();
        for &(l, r, drop) in &panels[..n] {
            m.add(self.panel(l, r, drop));
        }
        m
    }

    /// One panel with the tier's rule.
    #[inline(always)]
    fn panel(&self, l: f64, r: f64, drop: f64) -> Moments {
        if drop < TIERS[0].0 {
            self.panel_with(gauss::gl6(), l, r)
        } else if drop < TIERS[1].0 {
            self.panel_with(gauss::gl8(), l, r)
        } else if drop < TIERS[2].0 {
            self.panel_with(gauss::gl10(), l, r)
        } else if drop < TIERS[3].0 {
            self.panel_with(gauss::gl12(), l, r)
        } else if drop < TIERS[4].0 {
            self.panel_with(gauss::gl16(), l, r)
        } else {
            self.panel_with(gauss::gl20(), l, r)
        }
    }

    /// One panel `[l, r]` with the given rule, scaled by its half-width.
    #[inline(always)]
    fn panel_with<const N: usize>(&self, rule: &FixedRule<N>, l: f64, r: f64) -> Moments {
        let half = 0.5 * (r - l);
        let mid = 0.5 * (r + l);
        let m = if l.abs().max(r.abs()) < SERIES_HALF_WIDTH {
            self.sums::<N, true>(rule, mid, half)
        } else {
            self.sums::<N, false>(rule, mid, half)
        };
        Moments {
            s0: m.s0 * half,
            sd: m.sd * half,
            ss: m.ss * half,
        }
    }

    /// The three sums at the nodes of one rule, in array passes the compiler can vectorise.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn sums<const N: usize, const SERIES: bool>(
        &self,
        rule: &FixedRule<N>,
        mid: f64,
        half: f64,
    ) -> Moments {
        let mut s = [0.0; N];
        let mut d = [0.0; N];
        let mut w = [0.0; N];
        for i in 0..N {
            s[i] = mid + half * rule.nodes[i];
        }
        let slope = self.a - self.b;
        if SERIES {
            for i in 0..N {
                // delta = a s - b expm1(s) = (a - b) s - b (expm1(s) - s): no cancellation
                // however close to the peak.
                d[i] = slope * s[i] - self.b * fm::expm1_minus_x_small(s[i]);
            }
        } else {
            // e^s at symmetric nodes mid ± half t: one exponential per pair and a division.
            // The window keeps delta in [-WINDOW_NATS - 1, 0] and s below 709 for any
            // representable prior ratio.
            debug_assert!(N % 2 == 0, "rules here have an even node count");
            let em = fm::exp(mid.min(709.0));
            let mut e = [0.0; N];
            for i in 0..N / 2 {
                e[i] = fm::exp_in_range(half * rule.nodes[i]);
            }
            for i in 0..N / 2 {
                let x = e[i];
                e[i] = em * x;
                e[N - 1 - i] = em / x;
            }
            for i in 0..N {
                d[i] = self.a * s[i] - self.b * (e[i] - 1.0);
            }
        }
        for i in 0..N {
            w[i] = rule.weights[i] * fm::exp_in_range(d[i].max(-700.0));
        }
        let mut m = Moments::default();
        for i in 0..N {
            m.s0 += w[i];
            m.sd += w[i] * d[i];
            m.ss += w[i] * s[i];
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

    /// [`Window::mean_std`] with one 64-node panel per side and the three sums in one pass.
    fn mean_std_quick(&self) -> (f64, f64) {
        let rule = gauss::gl64();
        let (mut z, mut m1, mut m2) = (0.0, 0.0, 0.0);
        let halves = if self.lo < 0.0 && self.hi > 0.0 {
            [(self.lo, 0.0), (0.0, self.hi)]
        } else {
            [(self.lo, self.hi), (0.0, 0.0)]
        };
        for (l, r) in halves {
            if r <= l {
                continue;
            }
            let (half, mid) = (0.5 * (r - l), 0.5 * (r + l));
            for (&t, &wt) in rule.nodes.iter().zip(&rule.weights) {
                let s = mid + half * t;
                let w = wt * half * Self::delta(self.a, self.b, s).exp();
                let e = s.exp_m1();
                z += w;
                m1 += w * e;
                m2 += w * e * e;
            }
        }
        let (m1, m2) = (m1 / z, m2 / z);
        let scale = self.v0.exp();
        (scale * (1.0 + m1), scale * (m2 - m1 * m1).max(0.0).sqrt())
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
            let quad = m.s0.ln() - m.sd / m.s0 + w.v0 + m.ss / m.s0;
            let direct = p.entropy_nats(c, lam);
            if p.window(a, lam, v_star).is_none() {
                assert_relative_eq!(quad, direct, epsilon = 3e-8);
            }
        }
    }

    #[test]
    fn credible_intervals_match_closed_form_quantiles() {
        // c = 0: a truncated exponential, F(x) = (e^{-l lo} - e^{-l x}) / (e^{-l lo} - e^{-l hi}).
        let (lo, hi) = (1.0f64, 10.0f64);
        let p = prior(lo, hi);
        for lam in [0.01f64, 0.3, 2.0, 40.0] {
            let (el, eh) = ((-lam * lo).exp(), (-lam * hi).exp());
            let q = |u: f64| -(el - u * (el - eh)).ln() / lam;
            let (a, b) = p.credible_interval(0.0, lam, 0.9).unwrap();
            assert_relative_eq!(a, q(0.05), max_relative = 1e-9);
            assert_relative_eq!(b, q(0.95), max_relative = 1e-9);
        }
        // lambda = 0: a power law, F(x) = (x^a - lo^a) / (hi^a - lo^a).
        for c in [0.5f64, 3.0, 30.0] {
            let a = c + 1.0;
            let q = |u: f64| (lo.powf(a) + u * (hi.powf(a) - lo.powf(a))).powf(1.0 / a);
            let s = p.summary(c, 0.0).unwrap();
            assert_relative_eq!(s.ci95_low, q(0.025), max_relative = 1e-9);
            assert_relative_eq!(s.ci95_high, q(0.975), max_relative = 1e-9);
        }
    }

    /// Entropy by the slow composite rule (4 panels of 64 nodes on each side of the peak),
    /// for comparison with the tiered fast path.
    fn slow_entropy_bits(p: &Prior, c: f64, lam: f64) -> f64 {
        let w = p.full_window(c + 1.0, lam);
        let z = w.integrate_split(w.lo, w.hi, |_| 1.0);
        let ed = w.integrate_split(w.lo, w.hi, |s| Window::delta(w.a, w.b, s)) / z;
        let es = w.integrate_split(w.lo, w.hi, |s| s) / z;
        (z.ln() - ed + w.v0 + es) / std::f64::consts::LN_2
    }

    proptest::proptest! {
        #[test]
        fn fast_entropy_agrees_with_slow_quadrature(
            lc in -3.0f64..7.0, ll in -6.0f64..7.0, llo in -3.0f64..3.0, lw in -3.0f64..4.0, zero_c in proptest::bool::weighted(0.1),
        ) {
            let c = if zero_c { 0.0 } else { 10f64.powf(lc) };
            let lam = 10f64.powf(ll);
            let lo = 10f64.powf(llo);
            let p = prior(lo, lo * (1.0 + 10f64.powf(lw)));
            let fast = p.entropy_bits(c, lam).unwrap();
            let slow = slow_entropy_bits(&p, c, lam);
            proptest::prop_assert!((fast - slow).abs() < 1e-7, "c={c} lam={lam} prior={p:?}: {fast} vs {slow}");
            // Data never adds entropy beyond the prior's (within rounding).
            proptest::prop_assert!(fast <= p.max_entropy_bits() + 1e-9);
        }
    }
}
#[cfg(test)]
mod tuning {
    use super::*;
    #[test]
    #[ignore]
    fn node_error_by_drop() {
        let mut x: u64 = 88172645463325252;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let ns = [4usize, 6, 8, 10, 12, 16, 20, 24];
        let buckets = [0.25, 0.5, 1.0, 2.0, 4.0, 7.0, 10.0, 14.0, 18.0, 24.0];
        let mut err = vec![vec![0.0f64; ns.len()]; buckets.len()];
        for _ in 0..200_000 {
            let lo = 10f64.powf(-3.0 + 4.0 * rnd());
            let hi = lo * 10f64.powf(0.01 + 4.0 * rnd());
            let p = Prior::new(lo, hi).unwrap();
            let lam = 10f64.powf(-4.0 + 11.0 * rnd());
            let alpha = lo * (hi / lo).powf(-0.3 + 1.6 * rnd());
            let c = (lam * alpha * (0.8 + 0.4 * rnd())).max(0.0);
            let a = c + 1.0;
            let Some(w) = p.window(a, lam, a.ln() - lam.ln()) else {
                continue;
            };
            let (panels, k) = w.panels();
            for &(l, r, drop) in &panels[..k] {
                let bi = buckets
                    .iter()
                    .position(|&b| drop < b)
                    .unwrap_or(buckets.len() - 1);
                let exact_z = w.integrate(l, r, 8, |_| 1.0);
                let exact_d = w.integrate(l, r, 8, |s| Window::delta(w.a, w.b, s));
                let exact_s = w.integrate(l, r, 8, |s| s);
                for (ni, &n) in ns.iter().enumerate() {
                    let m = match n {
                        4 => w.panel_with(gauss::gl4(), l, r),
                        6 => w.panel_with(gauss::gl6(), l, r),
                        8 => w.panel_with(gauss::gl8(), l, r),
                        10 => w.panel_with(gauss::gl10(), l, r),
                        12 => w.panel_with(gauss::gl12(), l, r),
                        16 => w.panel_with(gauss::gl16(), l, r),
                        20 => w.panel_with(gauss::gl20(), l, r),
                        _ => w.panel_with(gauss::gl24(), l, r),
                    };
                    // error in the entropy contributions, relative to this panel's mass
                    let e =
                        ((m.s0 - exact_z).abs() + (m.sd - exact_d).abs() + (m.ss - exact_s).abs())
                            / exact_z;
                    err[bi][ni] = err[bi][ni].max(e);
                }
            }
        }
        for (bi, b) in buckets.iter().enumerate() {
            let row: Vec<String> = err[bi].iter().map(|e| format!("{e:.1e}")).collect();
            println!("drop < {b:5}: {}", row.join(" "));
        }
    }
}
