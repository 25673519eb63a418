//! Special functions needed by the posterior: log-gamma and digamma for positive arguments,
//! and the non-cancelling large-shape form of the Gamma entropy; the normal distribution's upper
//! tail for the joint map's clearing test.
//!
//! Both use the Stirling asymptotic series after shifting the argument above [`SHIFT`] with the
//! recurrences `ln Γ(a) = ln Γ(a+1) - ln a` and `ψ(a) = ψ(a+1) - 1/a`. With terms up to
//! `a^-12` the truncation error at `a >= 10` is about 1e-15 absolute.

/// Arguments below this are shifted up before the asymptotic series is used.
const SHIFT: f64 = 10.0;

/// `0.5 * ln(2π)`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// `ln Γ(a) - [(a - 1/2) ln a - a + ln(2π)/2]` for `a >= SHIFT`: the Stirling remainder.
#[inline]
fn stirling_remainder(a: f64) -> f64 {
    let r = 1.0 / a;
    let r2 = r * r;
    // B_2k / (2k (2k-1) a^(2k-1)), k = 1..6
    r * (1.0 / 12.0
        + r2 * (-1.0 / 360.0
            + r2 * (1.0 / 1260.0
                + r2 * (-1.0 / 1680.0 + r2 * (1.0 / 1188.0 + r2 * (-691.0 / 360_360.0))))))
}

/// `ln a - 1/(2a) - ψ(a)` for `a >= SHIFT`.
#[inline]
fn digamma_remainder(a: f64) -> f64 {
    let r2 = 1.0 / (a * a);
    // B_2k / (2k a^(2k)), k = 1..6
    r2 * (1.0 / 12.0
        + r2 * (-1.0 / 120.0
            + r2 * (1.0 / 252.0
                + r2 * (-1.0 / 240.0 + r2 * (1.0 / 132.0 + r2 * (-691.0 / 32_760.0))))))
}

/// Natural logarithm of the Gamma function for `a > 0`.
pub fn ln_gamma(a: f64) -> f64 {
    debug_assert!(a > 0.0);
    let mut shift = 0.0;
    let mut x = a;
    // Product of the shifted arguments, kept as a product and logged once.
    let mut prod = 1.0;
    while x < SHIFT {
        prod *= x;
        x += 1.0;
    }
    if prod != 1.0 {
        shift = prod.ln();
    }
    (x - 0.5) * x.ln() - x + HALF_LN_2PI + stirling_remainder(x) - shift
}

/// The digamma function `ψ(a) = d/da ln Γ(a)` for `a > 0`.
pub fn digamma(a: f64) -> f64 {
    debug_assert!(a > 0.0);
    let mut x = a;
    let mut acc = 0.0;
    while x < SHIFT {
        acc += 1.0 / x;
        x += 1.0;
    }
    x.ln() - 0.5 / x - digamma_remainder(x) - acc
}

/// Differential entropy in nats of Gamma(shape `a`, rate 1): `ln Γ(a) - (a-1) ψ(a) + a`,
/// evaluated without the cancellation of its two large terms.
pub fn gamma_entropy_unit_rate(a: f64) -> f64 {
    gamma_entropy_unit_rate_ln(a, a.ln())
}

/// [`gamma_entropy_unit_rate`] with `ln a` already at hand.
#[inline]
pub fn gamma_entropy_unit_rate_ln(a: f64, ln_a: f64) -> f64 {
    debug_assert!(a > 0.0);
    if a >= SHIFT {
        // Substituting the two Stirling series: every term below is small or O(ln a).
        HALF_LN_2PI + 0.5 * ln_a + 0.5 - 0.5 / a
            + stirling_remainder(a)
            + (a - 1.0) * digamma_remainder(a)
    } else {
        ln_gamma(a) - (a - 1.0) * digamma(a) + a
    }
}

/// Moments of the untruncated Gamma(`a`) density in `s = ln x - ln a` (rate 1), whose log is
/// `delta(s) = a s - a expm1(s)` up to a constant: returns `(ln ∫ e^delta ds, E[delta], E[s])`,
/// each without cancellation for large `a`.
#[inline]
pub fn gamma_log_moments(a: f64, ln_a: f64) -> (f64, f64, f64) {
    debug_assert!(a > 0.0);
    if a >= SHIFT {
        let es = -0.5 / a - digamma_remainder(a);
        (HALF_LN_2PI - 0.5 * ln_a + stirling_remainder(a), a * es, es)
    } else {
        let es = digamma(a) - ln_a;
        (ln_gamma(a) + a - a * ln_a, a * es, es)
    }
}

/// The complementary error function `erfc(x)`, with relative error below 1.2e-7 everywhere
/// (the Chebyshev fit of Numerical Recipes' `erfcc`: enough for a 5% tail test, and it never
/// returns a negative or non-finite number for finite `x`).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The standard normal distribution's upper tail `P(Z > x) = erfc(x / sqrt 2) / 2`.
pub fn normal_upper_tail(x: f64) -> f64 {
    0.5 * erfc(x * std::f64::consts::FRAC_1_SQRT_2)
}

/// The point `x` where the standard normal's upper tail is `p`: `P(Z > x) = p`, for `p` in
/// `(0, 1)` (`+inf` at 0, `-inf` at 1, NaN outside). Acklam's rational approximation of the
/// normal quantile (relative error below 1.2e-9), which is finer than [`erfc`] itself.
pub fn normal_upper_tail_inv(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const LOW: f64 = 0.024_25;
    if p.is_nan() || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::INFINITY;
    }
    if p == 1.0 {
        return f64::NEG_INFINITY;
    }
    // The tail of a small probability `t`: the quantile of `t` is minus this.
    let tail = |t: f64| {
        let q = (-2.0 * t.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        // Upper tail: x = -quantile(p).
        -tail(p)
    } else if p > 1.0 - LOW {
        tail(1.0 - p)
    } else {
        // x = quantile(1 - p) = -quantile(p).
        let q = p - 0.5;
        let r = q * q;
        -(((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn the_tail_inverse_matches_tabulated_quantiles() {
        // Normal quantiles from mpmath (erfinv at 50 digits) and standard tables, not this fit.
        for (p, want) in [
            (0.5, 0.0),
            (0.05, 1.644_853_626_951_472_2),
            (0.025, 1.959_963_984_540_054),
            (0.001, 3.090_232_306_167_814),
            (1e-10, 6.361_340_902_404_056),
            (0.9, -1.281_551_565_544_600_4),
            (0.99, -2.326_347_874_040_841),
        ] {
            let got = normal_upper_tail_inv(p);
            assert!(
                (got - want).abs() <= 1e-8 * want.abs().max(1.0),
                "{p}: {got} vs {want}"
            );
        }
        assert_eq!(normal_upper_tail_inv(0.0), f64::INFINITY);
        assert_eq!(normal_upper_tail_inv(1.0), f64::NEG_INFINITY);
        assert!(normal_upper_tail_inv(1.5).is_nan() && normal_upper_tail_inv(-0.1).is_nan());
        // And it undoes the tail over the range the bounds use.
        for k in 1..200 {
            let p = f64::from(k) / 200.0;
            assert_relative_eq!(
                normal_upper_tail(normal_upper_tail_inv(p)),
                p,
                max_relative = 1e-6
            );
        }
    }

    #[test]
    fn erfc_matches_tabulated_values() {
        // Abramowitz and Stegun table 7.1 and mpmath (erfc at 50 digits), not this fit.
        for (x, want) in [
            (0.0, 1.0),
            (0.5, 0.479_500_122_186_953_5),
            (1.0, 0.157_299_207_050_285_1),
            (2.0, 0.004_677_734_981_047_266),
            (3.0, 2.209_049_699_858_544e-5),
            (-1.0, 1.842_700_792_949_715),
        ] {
            assert_relative_eq!(erfc(x), want, max_relative = 2e-7);
        }
        // The normal tail at the two-sided 95% point.
        assert_relative_eq!(
            normal_upper_tail(1.959_963_984_540_054),
            0.025,
            max_relative = 2e-7
        );
    }

    #[test]
    fn ln_gamma_at_integers_matches_log_factorial() {
        // ln((n-1)!) summed directly in f64 is exact to a few ulps for these n.
        let mut lf = 0.0f64;
        for n in 1..60u32 {
            if n > 1 {
                lf += f64::from(n - 1).ln();
            }
            assert_relative_eq!(
                ln_gamma(f64::from(n)),
                lf,
                epsilon = 1e-13,
                max_relative = 1e-14
            );
        }
    }

    #[test]
    fn ln_gamma_half() {
        // Γ(1/2) = √π
        assert_relative_eq!(
            ln_gamma(0.5),
            0.5 * std::f64::consts::PI.ln(),
            epsilon = 4e-15
        );
    }

    #[test]
    fn digamma_known_values() {
        // ψ(1) = -γ, ψ(1/2) = -γ - 2 ln 2, ψ(n+1) = ψ(n) + 1/n
        let euler = 0.577_215_664_901_532_9;
        assert_relative_eq!(digamma(1.0), -euler, epsilon = 4e-15);
        assert_relative_eq!(digamma(0.5), -euler - 2.0 * 2f64.ln(), epsilon = 1e-14);
        let mut psi = -euler;
        for n in 1..40 {
            psi += 1.0 / f64::from(n);
            assert_relative_eq!(digamma(f64::from(n + 1)), psi, epsilon = 1e-14);
        }
    }

    #[test]
    fn log_moments_reproduce_the_entropy() {
        // h = ln Z - E[delta] + E[s] + ln a (rate 1), on both sides of the seam.
        for a in [1.0, 2.5, 9.9, 10.0, 37.0, 1e4, 1e7] {
            let (lz, ed, es) = gamma_log_moments(a, f64::ln(a));
            assert_relative_eq!(
                lz - ed + es + f64::ln(a),
                gamma_entropy_unit_rate(a),
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn gamma_entropy_branches_agree_at_the_seam() {
        // Just above and below the shift the two formulas must agree.
        for a in [9.5, 9.999, 10.0, 10.001, 12.0] {
            let direct = ln_gamma(a) - (a - 1.0) * digamma(a) + a;
            assert_relative_eq!(gamma_entropy_unit_rate(a), direct, epsilon = 1e-13);
        }
        // Exponential distribution: entropy 1 nat.
        assert_relative_eq!(gamma_entropy_unit_rate(1.0), 1.0, epsilon = 1e-14);
        // Large a: 0.5 ln(2πe a) - 1/(3a) to leading order.
        let a = 1e7;
        let approx =
            0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * a).ln() - 1.0 / (3.0 * a);
        assert_relative_eq!(gamma_entropy_unit_rate(a), approx, epsilon = 1e-12);
    }
}
