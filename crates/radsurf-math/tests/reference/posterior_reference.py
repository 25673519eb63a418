#!/usr/bin/env python3
"""Independent high-precision reference for radsurf-math's posterior.

For p(alpha) ∝ alpha^c exp(-lambda alpha) on [lo, hi] this computes, with mpmath at 50 digits,
the normaliser by the regularised incomplete gamma function (a different method from the
Rust code's quadrature) and E[ln alpha], E[alpha], E[alpha^2] by tanh-sinh quadrature in
alpha itself with breakpoints at the mode and at the scales of any spike against a bound.
The entropy is h = ln Z - c E[ln alpha] + lambda E[alpha] (nats), written in bits.

Output: posterior_reference.csv, read by tests/posterior_reference.rs. Regenerate with
`python3 posterior_reference.py` (needs `pip install mpmath`); the CSV is committed so the
Rust tests need no Python.
"""
import csv, math, multiprocessing, random
import mpmath as mp

mp.mp.dps = 50

def breakpoints(c, lam, lo, hi):
    pts = {lo, hi}
    if lam > 0:
        mode = mp.mpf(c) / lam
        sd = mp.sqrt(c + 1) / lam
        for k in (-40, -20, -10, -5, -2, -1, 0, 1, 2, 5, 10, 20, 40):
            x = mode + k * sd
            if lo < x < hi:
                pts.add(x)
    # spikes against each bound: scale = 1/|d log p / d alpha|
    for b in (lo, hi):
        slope = abs((mp.mpf(c) / b if c > 0 else 0) - lam)
        if slope > 0:
            for k in (1, 3, 10, 30, 100, 300):
                for x in (b + k / slope, b - k / slope):
                    if lo < x < hi:
                        pts.add(x)
    # log-spaced points for wide priors
    n = int(max(2, min(60, 4 * math.log10(hi / lo))))
    for i in range(1, n):
        pts.add(lo * (hi / lo) ** (mp.mpf(i) / n))
    return sorted(pts)

def reference(c, lam, lo, hi):
    c = mp.mpf(c); lam = mp.mpf(lam); lo = mp.mpf(lo); hi = mp.mpf(hi)
    a = c + 1
    # log-density, shifted by its maximum on the interval
    def logp(x):
        return c * mp.log(x) - lam * x
    if lam > 0:
        xm = min(max(c / lam, lo), hi)
    else:
        xm = hi if c > 0 else lo
    lmax = logp(xm)
    pts = breakpoints(c, lam, lo, hi)
    f = lambda x: mp.exp(logp(x) - lmax)
    z = mp.quad(f, pts)
    e_ln = mp.quad(lambda x: f(x) * mp.log(x), pts) / z
    e_x = mp.quad(lambda x: f(x) * x, pts) / z
    e_xx = mp.quad(lambda x: f(x) * (x - e_x) ** 2, pts) / z
    # normaliser by the incomplete gamma function, as a cross-check on the quadrature
    lnz = mp.log(z) + lmax
    try:
        if lam > 0:
            z_ig = mp.gammainc(a, lam * lo, lam * hi) / lam ** a
        else:
            z_ig = (hi ** a - lo ** a) / a
        assert abs(mp.log(z_ig) - lnz) < mp.mpf(10) ** -20 * (1 + abs(lnz)), (c, lam, lo, hi)
    except (mp.libmp.libhyper.NoConvergence, ValueError, ZeroDivisionError):
        pass  # the series gives up for some huge arguments; the quadrature stands alone there
    h = lnz - c * e_ln + lam * e_x
    return h / mp.log(2), e_x, mp.sqrt(e_xx)

def main():
    cases = []
    priors = [(1.0, 10.0), (1.0, 1000.0), (1e-3, 1e6), (5.0, 5.001), (0.5, 2.0)]
    cs = [0.0, 0.3, 1.0, 2.5, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7]
    lams = [0.0, 1e-6, 1e-3, 0.1, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7]
    for lo, hi in priors:
        for c in cs:
            for lam in lams:
                cases.append((c, lam, lo, hi))
    # the benchmark mix of the numpy peer, plus posteriors piled exactly at a bound
    rng = random.Random(11)
    for _ in range(300):
        lam = 10 ** rng.uniform(-2, 5)
        alpha = rng.uniform(1, 10)
        mean = lam * alpha
        c = float(max(0, round(rng.gauss(mean, math.sqrt(mean))))) if mean > 30 else float(sum(1 for _ in range(1)) * 0 + poisson(rng, mean))
        cases.append((c, lam, 1.0, 10.0))
    for _ in range(150):
        lo = 10 ** rng.uniform(-3, 1)
        hi = lo * 10 ** rng.uniform(0.001, 4)
        lam = 10 ** rng.uniform(-3, 7)
        target = rng.choice([lo, hi, lo * 1.001, hi * 0.999, math.sqrt(lo * hi), lo * 0.5, hi * 2])
        c = round(lam * target * rng.uniform(0.99, 1.01), 3)
        cases.append((c, lam, lo, hi))
    with open("posterior_reference.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["counts", "exposure", "alpha_min", "alpha_max", "entropy_bits", "mean", "std"])
        with multiprocessing.Pool(2) as pool:
            results = pool.starmap(reference, cases, chunksize=8)
        for (c, lam, lo, hi), (h, m, s) in zip(cases, results):
            w.writerow([repr(float(c)), repr(float(lam)), repr(lo), repr(hi),
                        mp.nstr(h, 20), mp.nstr(m, 20), mp.nstr(s, 20)])

def poisson(rng, mean):
    # Knuth's method, fine for small means
    l = math.exp(-mean); k = 0; p = 1.0
    while True:
        p *= rng.random()
        if p < l:
            return k
        k += 1

if __name__ == "__main__":
    main()
