//! The posterior against an independent high-precision reference: mpmath at 50 digits,
//! normaliser by the incomplete gamma function, moments by tanh-sinh quadrature in alpha
//! (see `reference/posterior_reference.py`, which writes the CSV read here).

use radsurf_math::Prior;

struct Row {
    c: f64,
    lam: f64,
    lo: f64,
    hi: f64,
    h: f64,
    mean: f64,
    std: f64,
}

fn rows() -> Vec<Row> {
    let text = include_str!("reference/posterior_reference.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("number")).collect();
            Row {
                c: v[0],
                lam: v[1],
                lo: v[2],
                hi: v[3],
                h: v[4],
                mean: v[5],
                std: v[6],
            }
        })
        .collect()
}

#[test]
fn entropy_within_1e6_bits_everywhere() {
    let rows = rows();
    assert!(rows.len() > 1000);
    let mut worst = (0.0f64, 0usize);
    for (i, r) in rows.iter().enumerate() {
        let p = Prior::new(r.lo, r.hi).unwrap();
        let h = p.entropy_bits(r.c, r.lam).unwrap();
        let err = (h - r.h).abs();
        if err > worst.0 {
            worst = (err, i);
        }
    }
    let r = &rows[worst.1];
    eprintln!(
        "worst entropy error {:.3e} bits at c={} lambda={} prior=[{}, {}]",
        worst.0, r.c, r.lam, r.lo, r.hi
    );
    assert!(
        worst.0 < 1e-6,
        "entropy off by {:.3e} bits at c={} lambda={} prior=[{}, {}]",
        worst.0,
        r.c,
        r.lam,
        r.lo,
        r.hi
    );
}

#[test]
fn mean_and_std_within_1e6_relative() {
    let mut worst = (0.0f64, 0.0f64);
    for r in rows() {
        let p = Prior::new(r.lo, r.hi).unwrap();
        let s = p.summary(r.c, r.lam).unwrap();
        let em = ((s.mean - r.mean) / r.mean).abs();
        let es = ((s.std - r.std) / r.std).abs();
        worst = (worst.0.max(em), worst.1.max(es));
        assert!(
            em < 1e-6,
            "mean {} vs {} at c={} lambda={} prior=[{}, {}]",
            s.mean,
            r.mean,
            r.c,
            r.lam,
            r.lo,
            r.hi
        );
        assert!(
            es < 1e-6,
            "std {} vs {} at c={} lambda={} prior=[{}, {}]",
            s.std,
            r.std,
            r.c,
            r.lam,
            r.lo,
            r.hi
        );
        assert!(s.ci95_low <= s.mean && s.mean <= s.ci95_high);
        // The fast layer path is held to the same bar.
        let (m, sd) = p.mean_std_unchecked(r.c, r.lam);
        assert!(
            ((m - r.mean) / r.mean).abs() < 1e-6,
            "fast mean {m} vs {} at c={} lambda={} prior=[{}, {}]",
            r.mean,
            r.c,
            r.lam,
            r.lo,
            r.hi
        );
        assert!(
            ((sd - r.std) / r.std).abs() < 1e-6,
            "fast std {sd} vs {} at c={} lambda={} prior=[{}, {}]",
            r.std,
            r.c,
            r.lam,
            r.lo,
            r.hi
        );
        assert!(r.lo <= s.ci95_low && s.ci95_high <= r.hi);
    }
    eprintln!(
        "worst relative error: mean {:.3e}, std {:.3e}",
        worst.0, worst.1
    );
}
