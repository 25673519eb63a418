//! Exposure of a point to a detector moving along a straight segment at constant speed
//! (DESIGN.md "Detector and exposure", seed eqs. 2-3).
//!
//! `E = ∫_0^T dt / (|q - p(t)|^2 + standoff^2)`, with `p(t) = p0 + (p1 - p0) t / T`. Along the
//! segment, with `l0` the projection of `q` and `b^2 = h^2 + standoff^2` (`h` the distance to
//! the segment's line), `E = T / (L b) * [atan((L - l0)/b) + atan(l0/b)]`, written as one
//! `atan2` so that it tends smoothly to the stationary value `T / (|q - p0|^2 + standoff^2)`.

use crate::Point;

/// Exposure (seconds per square metre) of point `q` to a detector that moved from `p0` to `p1`
/// in `duration` seconds at `standoff` metres above the ground. A zero-length segment is a
/// detector at rest (turning in place).
#[inline]
pub fn segment_exposure(q: Point, p0: Point, p1: Point, duration: f64, standoff: f64) -> f64 {
    let d = p1 - p0;
    let w = q - p0;
    let len2 = d.norm_squared();
    let s2 = standoff * standoff;
    if len2 == 0.0 {
        return duration / (w.norm_squared() + s2);
    }
    let len = len2.sqrt();
    let l0 = w.dot(&d) / len;
    let h = (d.x * w.y - d.y * w.x) / len;
    let b2 = h * h + s2;
    if b2 == 0.0 {
        // On the segment with no standoff: the integral diverges (or is finite if q is off
        // the segment's extent, handled by the closed form of 1/x^2).
        let (x0, x1) = (-l0, len - l0);
        return if x0 < 0.0 && x1 > 0.0 || x0 == 0.0 || x1 == 0.0 {
            f64::INFINITY
        } else {
            duration / len * (1.0 / x0 - 1.0 / x1)
        };
    }
    let b = b2.sqrt();
    let x = (len - l0) / b;
    let y = -l0 / b;
    // atan(x) - atan(y) for x > y, without catastrophic loss when the segment is short.
    let angle = angle(len / b, 1.0 + x * y);
    duration / (len * b) * angle
}

/// The arctangent's odd series `sum (-1)^k t^(2k+1) / (2k+1)`, `k = 0..=11`: for `t <= 1/4`
/// the first term left out is below `4^-24 / 25` of the sum, under an ulp.
const ATAN_SERIES: [f64; 12] = [
    1.0,
    -1.0 / 3.0,
    1.0 / 5.0,
    -1.0 / 7.0,
    1.0 / 9.0,
    -1.0 / 11.0,
    1.0 / 13.0,
    -1.0 / 15.0,
    1.0 / 17.0,
    -1.0 / 19.0,
    1.0 / 21.0,
    -1.0 / 23.0,
];

/// `atan2(y, x)` for `y >= 0`: by [`ATAN_SERIES`] where `y <= x / 4` (every point more than
/// about four segment lengths away: most of a record's model row), else by `atan2`. Within
/// an ulp or two of `atan2`, at a fraction of its cost.
#[inline]
fn angle(y: f64, x: f64) -> f64 {
    if x > 0.0 && (0.0..=0.25 * x).contains(&y) {
        let t = y / x;
        let t2 = t * t;
        let p = ATAN_SERIES.iter().rev().fold(0.0, |acc, c| acc * t2 + c);
        t * p
    } else {
        f64::atan2(y, x)
    }
}

/// [`segment_exposure`] and its gradient with respect to `q`, from the same arctangent: along
/// the segment, `dF/dl0 = 1/(l0^2 + b^2) - 1/((L - l0)^2 + b^2)`, and across it
/// `dF/dh = -2 h I2` with `I2 = ∫ du / (u^2 + b^2)^2` in closed form (`F` the integral
/// over the segment's length, `E = T F / L`). One arctangent instead of the five a central
/// difference needs.
#[inline]
pub fn segment_exposure_grad(
    q: Point,
    p0: Point,
    p1: Point,
    duration: f64,
    standoff: f64,
) -> (f64, [f64; 2]) {
    let d = p1 - p0;
    let w = q - p0;
    let len2 = d.norm_squared();
    let s2 = standoff * standoff;
    if len2 == 0.0 {
        let r2 = w.norm_squared() + s2;
        let e = duration / r2;
        let k = -2.0 * e / r2;
        return (e, [k * w.x, k * w.y]);
    }
    let len = len2.sqrt();
    let (ux, uy) = (d.x / len, d.y / len);
    // As segment_exposure computes them, so that the value is the same to the bit.
    let l0 = w.dot(&d) / len;
    let h = (d.x * w.y - d.y * w.x) / len;
    let b2 = h * h + s2;
    if b2 == 0.0 {
        // On the segment's line with no standoff: no finite gradient to speak of.
        let e = segment_exposure(q, p0, p1, duration, standoff);
        return (e, [f64::NAN; 2]);
    }
    let b = b2.sqrt();
    let x = (len - l0) / b;
    let y = -l0 / b;
    let angle = angle(len / b, 1.0 + x * y);
    let (a0, a1) = (l0 * l0 + b2, (len - l0) * (len - l0) + b2);
    let df_dl0 = 1.0 / a0 - 1.0 / a1;
    let i2 = ((len - l0) / a1 + l0 / a0) / (2.0 * b2) + angle / (2.0 * b2 * b);
    let df_dh = -2.0 * h * i2;
    let k = duration / len;
    // dl0/dq = u, dh/dq = (-uy, ux).
    (
        duration / (len * b) * angle,
        [
            k * (df_dl0 * ux - df_dh * uy),
            k * (df_dl0 * uy + df_dh * ux),
        ],
    )
}

/// One moving detector's exposure to many points (a record's row of a model matrix): what
/// [`segment_exposure`] and [`distance_to_segment`] compute per point from the segment alone,
/// computed once, and each point's exposure with two divisions and a square root (against
/// seven and two). The value is [`segment_exposure`]'s to within `1e-14` relative, not to the
/// bit: `atan2(L / b, 1 + x y)` is taken as `atan2(L b, b^2 - l0 (L - l0))`, the same angle.
/// `None` for a detector at rest or without standoff (no such shortcut: use the functions).
#[derive(Debug, Clone, Copy)]
pub struct ExposureRow {
    /// Start of the segment.
    p0: Point,
    /// End of the segment.
    p1: Point,
    /// `p1 - p0`.
    d: nalgebra::Vector2<f64>,
    /// The segment's length `L`.
    len: f64,
    /// `1 / L`.
    inv_len: f64,
    /// The standoff squared.
    s2: f64,
    /// The record's duration, seconds.
    duration: f64,
}

impl ExposureRow {
    /// The row of a detector that moved from `p0` to `p1` in `duration` seconds at
    /// `standoff` metres; `None` if it did not move or has no standoff.
    pub fn new(p0: Point, p1: Point, duration: f64, standoff: f64) -> Option<Self> {
        let d = p1 - p0;
        let len = d.norm();
        (len > 0.0 && len.is_finite() && standoff > 0.0).then(|| Self {
            p0,
            p1,
            d,
            len,
            inv_len: 1.0 / len,
            s2: standoff * standoff,
            duration,
        })
    }

    /// The squared distance from `q` to the segment.
    #[inline]
    pub fn distance2(&self, q: Point) -> f64 {
        let w = q - self.p0;
        let along = w.dot(&self.d) * self.inv_len;
        self.distance2_from(q, along, || {
            (self.d.x * w.y - self.d.y * w.x) * self.inv_len
        })
    }

    /// The squared distance from `q` to the segment, given how far along it `q`'s foot lies
    /// and (needed only between the ends) its signed distance across.
    #[inline]
    fn distance2_from(&self, q: Point, along: f64, across: impl FnOnce() -> f64) -> f64 {
        if along <= 0.0 {
            (q - self.p0).norm_squared()
        } else if along >= self.len {
            (q - self.p1).norm_squared()
        } else {
            let h = across();
            h * h
        }
    }

    /// Point `q` against the segment: `(l0, h, b^2, L b, angle)`, with `l0` the distance
    /// along it from `p0` to `q`'s foot, `h` the signed distance across, `b^2 = h^2 + s^2` and
    /// `angle = atan(x) - atan(y)` taken as `atan2(L b, b^2 - l0 (L - l0))`.
    #[inline]
    fn geometry(&self, q: Point) -> (f64, f64, f64, f64, f64) {
        let w = q - self.p0;
        let l0 = w.dot(&self.d) * self.inv_len;
        let h = (self.d.x * w.y - self.d.y * w.x) * self.inv_len;
        let b2 = h * h + self.s2;
        let num = self.len * b2.sqrt();
        let den = b2 - l0 * (self.len - l0);
        (l0, h, b2, num, angle(num, den))
    }

    /// [`distance2`](Self::distance2) and [`exposure`](Self::exposure) of point `q` together,
    /// the same bits as each, from one projection of `q` onto the segment (a model row
    /// wants both for every cell near the segment).
    #[inline]
    pub fn distance2_exposure(&self, q: Point) -> (f64, f64) {
        let (l0, h, _, num, ang) = self.geometry(q);
        (self.distance2_from(q, l0, || h), self.duration * ang / num)
    }

    /// The exposure of point `q`, seconds per square metre.
    #[inline]
    pub fn exposure(&self, q: Point) -> f64 {
        let (_, _, _, num, ang) = self.geometry(q);
        self.duration * ang / num
    }

    /// The exposure of point `q` and its gradient in `q`, as [`segment_exposure_grad`]
    /// computes them (to within `1e-12` relative, not to the bit), with the segment's
    /// quantities computed once: four divisions and a square root a point.
    #[inline]
    pub fn exposure_grad(&self, q: Point) -> (f64, [f64; 2]) {
        let (l0, h, b2, num, ang) = self.geometry(q);
        // `F / L` with `F` the integral over the segment's length: `angle / (L b)`.
        let f_over_len = ang / num;
        let rest = self.len - l0;
        let (inv_a0, inv_a1) = (1.0 / (l0 * l0 + b2), 1.0 / (rest * rest + b2));
        let inv_b2 = 1.0 / b2;
        let df_dl0 = inv_a0 - inv_a1;
        // `I2 = ((L - l0) / a1 + l0 / a0) / (2 b^2) + angle / (2 b^3)`, `angle / b = F`.
        let i2 = 0.5 * inv_b2 * (rest * inv_a1 + l0 * inv_a0 + f_over_len * self.len);
        let df_dh = -2.0 * h * i2;
        let k = self.duration * self.inv_len;
        let (ux, uy) = (self.d.x * self.inv_len, self.d.y * self.inv_len);
        (
            // As `exposure` computes it, to the bit.
            self.duration * ang / num,
            [
                k * (df_dl0 * ux - df_dh * uy),
                k * (df_dl0 * uy + df_dh * ux),
            ],
        )
    }
}

/// Distance from `q` to the segment `[p0, p1]`.
#[inline]
pub fn distance_to_segment(q: Point, p0: Point, p1: Point) -> f64 {
    let d = p1 - p0;
    let len2 = d.norm_squared();
    if len2 == 0.0 {
        return (q - p0).norm();
    }
    let t = ((q - p0).dot(&d) / len2).clamp(0.0, 1.0);
    (q - (p0 + d * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    proptest::proptest! {
        #[test]
        fn the_series_angle_is_atan2_within_two_ulps(y in 0.0f64..10.0, x in -10.0f64..10.0) {
            let (a, b) = (angle(y, x), f64::atan2(y, x));
            proptest::prop_assert!((a - b).abs() <= 4.5e-16 * b.abs(), "{} vs {}", a, b);
        }

        /// The row's exposure and distance against the per-point functions, which compute
        /// them another way (`atan2` of other arguments; the projection clamped); and the two
        /// together (`distance2_exposure`) are each alone, to the bit.
        #[test]
        fn a_rows_exposure_is_the_functions_within_1e_14(
            qx in -60.0f64..60.0, qy in -60.0f64..60.0,
            x0 in -10.0f64..10.0, y0 in -10.0f64..10.0,
            dx in -3.0f64..3.0, dy in -3.0f64..3.0,
            short in proptest::bool::weighted(0.2),
            standoff in 0.05f64..2.0, duration in 0.01f64..3.0,
        ) {
            let scale = if short { 1e-4 } else { 1.0 };
            let (p0, q) = (Point::new(x0, y0), Point::new(qx, qy));
            let p1 = Point::new(x0 + scale * dx, y0 + scale * dy);
            proptest::prop_assume!(p1 != p0);
            let row = ExposureRow::new(p0, p1, duration, standoff).unwrap();
            let (fast, exact) = (row.exposure(q), segment_exposure(q, p0, p1, duration, standoff));
            proptest::prop_assert!((fast - exact).abs() <= 1e-14 * exact, "{} vs {}", fast, exact);
            let (d2, d) = (row.distance2(q), distance_to_segment(q, p0, p1));
            proptest::prop_assert!((d2.sqrt() - d).abs() <= 1e-12 * d.max(1e-6), "{} vs {}", d2.sqrt(), d);
            let (together_d2, together_e) = row.distance2_exposure(q);
            proptest::prop_assert_eq!(together_d2.to_bits(), d2.to_bits());
            proptest::prop_assert_eq!(together_e.to_bits(), fast.to_bits());
        }

        /// The row's gradient against the per-point function's, which computes it from
        /// other quantities (per-point lengths and seven divisions).
        #[test]
        fn a_rows_gradient_is_the_functions_within_1e_12(
            qx in -60.0f64..60.0, qy in -60.0f64..60.0,
            x0 in -10.0f64..10.0, y0 in -10.0f64..10.0,
            dx in -3.0f64..3.0, dy in -3.0f64..3.0,
            standoff in 0.05f64..2.0, duration in 0.01f64..3.0,
        ) {
            let (p0, q) = (Point::new(x0, y0), Point::new(qx, qy));
            let p1 = Point::new(x0 + dx, y0 + dy);
            proptest::prop_assume!((p1 - p0).norm() > 1e-3);
            let row = ExposureRow::new(p0, p1, duration, standoff).unwrap();
            let (e, g) = row.exposure_grad(q);
            let (e0, g0) = segment_exposure_grad(q, p0, p1, duration, standoff);
            proptest::prop_assert!((e - e0).abs() <= 1e-14 * e0, "{} vs {}", e, e0);
            proptest::prop_assert_eq!(e, row.exposure(q));
            let scale = g0[0].hypot(g0[1]).max(1e-300);
            for (a, b) in g.iter().zip(g0) {
                proptest::prop_assert!((a - b).abs() <= 1e-12 * scale, "{:?} vs {:?}", g, g0);
            }
        }

        #[test]
        fn the_gradient_is_the_central_difference(
            qx in -20.0f64..20.0, qy in -20.0f64..20.0,
            x0 in -10.0f64..10.0, y0 in -10.0f64..10.0,
            dx in -3.0f64..3.0, dy in -3.0f64..3.0,
            standoff in 0.2f64..2.0, still in proptest::bool::weighted(0.2),
        ) {
            let (p0, q) = (Point::new(x0, y0), Point::new(qx, qy));
            let p1 = if still { p0 } else { Point::new(x0 + dx, y0 + dy) };
            let (e, g) = segment_exposure_grad(q, p0, p1, 1.3, standoff);
            proptest::prop_assert_eq!(e, segment_exposure(q, p0, p1, 1.3, standoff));
            // Central differences with a step small against every length in play, in
            // higher precision than the gradient needs.
            let hstep = 1e-5;
            let fd = |ex: f64, ey: f64| {
                (segment_exposure(Point::new(qx + ex, qy + ey), p0, p1, 1.3, standoff)
                    - segment_exposure(Point::new(qx - ex, qy - ey), p0, p1, 1.3, standoff))
                    / (2.0 * hstep)
            };
            let scale = g[0].abs().max(g[1].abs()).max(e);
            proptest::prop_assert!((g[0] - fd(hstep, 0.0)).abs() <= 1e-6 * scale, "{:?} vs {}", g, fd(hstep, 0.0));
            proptest::prop_assert!((g[1] - fd(0.0, hstep)).abs() <= 1e-6 * scale, "{:?} vs {}", g, fd(0.0, hstep));
        }
    }

    #[test]
    fn the_series_angle_at_its_seam_and_below() {
        // Reference arctangents from mpmath (atan at 50 digits), not this series.
        for (t, want) in [
            (0.25, 0.244_978_663_126_864_15),
            (0.1, 0.099_668_652_491_162_03),
            (1e-3, 9.999_996_666_668_666e-4),
        ] {
            assert_relative_eq!(angle(t, 1.0), want, max_relative = 3e-16);
        }
        assert_eq!(angle(0.0, 1.0), 0.0);
    }

    /// Composite Simpson's rule on the time integral, independent of the closed form.
    fn numeric(q: Point, p0: Point, p1: Point, t: f64, s: f64) -> f64 {
        let n = 200_000;
        let hstep = t / f64::from(n);
        let g = |tt: f64| {
            let p = p0 + (p1 - p0) * (tt / t);
            1.0 / ((q - p).norm_squared() + s * s)
        };
        let mut acc = g(0.0) + g(t);
        for i in 1..n {
            let w = if i % 2 == 1 { 4.0 } else { 2.0 };
            acc += w * g(hstep * f64::from(i));
        }
        acc * hstep / 3.0
    }

    #[test]
    fn matches_numerical_integration() {
        let cases = [
            (
                Point::new(3.0, 4.0),
                Point::new(0.0, 0.0),
                Point::new(10.0, 0.0),
                10.0,
                0.5,
            ),
            (
                Point::new(5.0, 0.0),
                Point::new(0.0, 0.0),
                Point::new(10.0, 0.0),
                10.0,
                0.5,
            ),
            (
                Point::new(-7.0, 2.0),
                Point::new(0.0, 0.0),
                Point::new(1.0, 1.0),
                1.0,
                0.3,
            ),
            (
                Point::new(0.0, 0.0),
                Point::new(-2.0, -3.0),
                Point::new(2.0, 3.0),
                4.0,
                1.0,
            ),
            (
                Point::new(50.0, 50.0),
                Point::new(0.0, 0.0),
                Point::new(0.5, 0.0),
                1.0,
                0.5,
            ),
        ];
        for (q, p0, p1, t, s) in cases {
            assert_relative_eq!(
                segment_exposure(q, p0, p1, t, s),
                numeric(q, p0, p1, t, s),
                max_relative = 1e-9
            );
        }
    }

    #[test]
    fn stationary_limit_is_continuous() {
        let q = Point::new(2.0, 1.0);
        let p0 = Point::new(0.0, 0.0);
        let at_rest = segment_exposure(q, p0, p0, 2.0, 0.5);
        assert_relative_eq!(at_rest, 2.0 / (5.0 + 0.25), max_relative = 1e-15);
        for eps in [1e-3, 1e-6, 1e-9, 1e-12] {
            let moving = segment_exposure(q, p0, Point::new(eps, eps), 2.0, 0.5);
            assert_relative_eq!(moving, at_rest, max_relative = 2.0 * eps);
        }
    }

    #[test]
    fn symmetric_in_direction() {
        let q = Point::new(1.0, 2.0);
        let (a, b) = (Point::new(-3.0, 0.0), Point::new(4.0, 1.0));
        assert_relative_eq!(
            segment_exposure(q, a, b, 3.0, 0.5),
            segment_exposure(q, b, a, 3.0, 0.5),
            max_relative = 1e-14
        );
    }

    #[test]
    fn distance_to_segment_cases() {
        let (a, b) = (Point::new(0.0, 0.0), Point::new(10.0, 0.0));
        assert_relative_eq!(distance_to_segment(Point::new(5.0, 3.0), a, b), 3.0);
        assert_relative_eq!(distance_to_segment(Point::new(-3.0, 4.0), a, b), 5.0);
        assert_relative_eq!(distance_to_segment(Point::new(13.0, 4.0), a, b), 5.0);
        assert_relative_eq!(distance_to_segment(Point::new(1.0, 1.0), a, a), 2f64.sqrt());
    }
}
