//! `exp` and `ln` for the posterior's hot path.
//!
//! The platform's `libm` calls cost about 8 ns each here and cannot be inlined or vectorised;
//! these are branch-light polynomial versions, accurate to a few ulps (tested against `std`
//! below), that the compiler can inline into the quadrature loops.

/// `log2(e)`.
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// `ln 2` split in a high part with trailing zero bits and a low part.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: adding it rounds a double of magnitude below 2^51 to an integer in its low bits.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `1/k!` for `k` = 15 down to 0: the Taylor coefficients of both series below.
const INV_FACT: [f64; 16] = [
    1.0 / 1_307_674_368_000.0,
    1.0 / 87_178_291_200.0,
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    1.0 / 2.0,
    1.0,
    1.0,
];

/// `e^x`. Exact limits: `0` below -708, `+inf` above 709.78, NaN propagates.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x <= -708.0 {
        return 0.0;
    }
    if x > 709.78 {
        return f64::INFINITY;
    }
    exp_in_range(x)
}

/// `e^x` for `-708 < x < 709.78`, without the range checks.
#[inline(always)]
pub fn exp_in_range(x: f64) -> f64 {
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Taylor series of e^r on |r| <= ln2/2, to r^13 (remainder below 1e-17 relative),
    // by Horner's rule from the top coefficient.
    let mut p = INV_FACT[2];
    for &c in &INV_FACT[3..] {
        p = c + r * p;
    }
    // 2^n by building the exponent bits; n is in the low bits of t's mantissa. Two factors
    // so that n down to -1022 - 52 stays representable.
    let ni = (t.to_bits() as i64).wrapping_sub(ROUND.to_bits() as i64);
    let half = ni >> 1;
    let s1 = f64::from_bits(((half + 1023) as u64) << 52);
    let s2 = f64::from_bits(((ni - half + 1023) as u64) << 52);
    p * s1 * s2
}

/// `expm1(x) - x = x^2/2 + x^3/6 + ...` for `|x| <= 0.35`, by its series to `x^15`
/// (remainder below 1e-16 relative): no cancellation however small `x` is.
#[inline(always)]
pub fn expm1_minus_x_small(x: f64) -> f64 {
    let mut p = INV_FACT[0];
    for &c in &INV_FACT[1..14] {
        p = c + x * p;
    }
    x * x * p
}

/// `ln x` for finite `x > 0`; `ln 0 = -inf`, negative or NaN gives NaN.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::NEG_INFINITY;
    }
    if x == f64::INFINITY {
        return x;
    }
    let mut bits = x.to_bits();
    let mut e: i64 = 0;
    if bits < (1u64 << 52) {
        // Subnormal: scale up by 2^54 first.
        bits = (x * 18_014_398_509_481_984.0).to_bits();
        e = -54;
    }
    // Split x = m 2^k with m in [sqrt(1/2), sqrt(2)).
    let mut k = ((bits >> 52) as i64) - 1023 + e;
    let mut m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        k += 1;
    }
    // ln m = 2 atanh(f), f = (m - 1)/(m + 1), |f| < 0.1716.
    let f = (m - 1.0) / (m + 1.0);
    let f2 = f * f;
    // 1/3 + f2/5 + f2^2/7 + ... + f2^9/21, by Horner's rule.
    const INV_ODD: [f64; 9] = [
        1.0 / 19.0,
        1.0 / 17.0,
        1.0 / 15.0,
        1.0 / 13.0,
        1.0 / 11.0,
        1.0 / 9.0,
        1.0 / 7.0,
        1.0 / 5.0,
        1.0 / 3.0,
    ];
    let mut q = 1.0 / 21.0;
    for c in INV_ODD {
        q = c + f2 * q;
    }
    let series = f2 * q;
    let kf = k as f64;
    // 2f + 2f·series, with the large part added last to keep precision.
    kf * LN2_LO + 2.0 * f * series + 2.0 * f + kf * LN2_HI
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ulps(a: f64, b: f64) -> f64 {
        ((a - b) / b.abs().max(f64::MIN_POSITIVE)).abs() / f64::EPSILON
    }

    #[test]
    fn exp_limits() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-1000.0), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(1000.0), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        assert!(ulps(exp(709.0), 709f64.exp()) < 4.0);
        assert!(ulps(exp(-707.0), (-707f64).exp()) < 4.0);
    }

    #[test]
    fn ln_limits() {
        assert_eq!(ln(1.0), 0.0);
        assert_eq!(ln(0.0), f64::NEG_INFINITY);
        assert!(ln(-1.0).is_nan());
        assert!(ln(f64::NAN).is_nan());
        assert_eq!(ln(f64::INFINITY), f64::INFINITY);
        assert!(ulps(ln(f64::MIN_POSITIVE / 1e5), (f64::MIN_POSITIVE / 1e5).ln()) < 4.0);
        assert!(ulps(ln(f64::MAX), f64::MAX.ln()) < 4.0);
        assert!((ln(1.0 + 1e-15) - (1.0f64 + 1e-15).ln()).abs() < 1e-30);
    }

    proptest! {
        #[test]
        fn expm1_minus_x_matches_std(x in -0.35f64..0.35) {
            let want = x.exp_m1() - x;
            // The reference itself loses digits to the subtraction: compare absolutely, at the
            // scale of expm1(x).
            prop_assert!((expm1_minus_x_small(x) - want).abs() <= 4.0 * f64::EPSILON * x.abs(), "x = {x}");
            // And against the series' leading terms for tiny x, where the subtraction is useless.
            let tiny = x * 1e-6;
            let lead = tiny * tiny * (0.5 + tiny / 6.0);
            prop_assert!((expm1_minus_x_small(tiny) - lead).abs() <= 1e-13 * lead.abs());
        }

        #[test]
        fn exp_matches_std(x in -700.0f64..700.0) {
            prop_assert!(ulps(exp(x), x.exp()) < 4.0, "x = {x}");
        }

        #[test]
        fn exp_matches_std_near_zero(x in -1.0f64..1.0) {
            prop_assert!(ulps(exp(x), x.exp()) < 3.0, "x = {x}");
        }

        #[test]
        fn ln_matches_std(e in -300i32..300, m in 1.0f64..10.0) {
            let x = m * 10f64.powi(e);
            let want = x.ln();
            prop_assert!((ln(x) - want).abs() <= 4.0 * f64::EPSILON * want.abs().max(1.0), "x = {x}");
        }

        #[test]
        fn ln_matches_std_near_one(d in -0.3f64..0.3) {
            let x = 1.0 + d;
            let want = x.ln();
            prop_assert!((ln(x) - want).abs() <= 3.0 * f64::EPSILON * want.abs().max(f64::MIN_POSITIVE) + 1e-300, "x = {x}");
        }
    }
}
