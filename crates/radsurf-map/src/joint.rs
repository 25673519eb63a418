//! The model-driven map (DESIGN.md "The model-driven map"): every cell's activity estimated
//! jointly from every record by the forward model
//!
//! ```text
//! E[k_r] = b dt_r + sum_j A_rj a_j,    A_rj = chi * integral over record r of dt / (|q_j - p(t)|^2 + standoff^2)
//! ```
//!
//! `A_rj` is physics: no performance weight, and it reaches every cell whose activity could
//! add a noticeable share of the background ([`JointConfig::reach_for`]).
//!
//! **Estimate.** The maximum a posteriori activities under a prior that says most ground
//! holds nothing: each cell's log-prior is `-nu * ln(1 + a / eps)`, a heavy-tailed
//! sparsity prior (the log penalty of reweighted-L1 methods): an activity of `eps` or less
//! costs almost nothing to leave out, a cell needs about `nu * ln(a / eps)` nats of evidence
//! to hold activity `a`, and a strong source is hardly shrunk at all (the penalty's slope
//! falls as `nu / a`). The solve is coordinate ascent: cells in grid order, each a
//! one-dimensional problem (Poisson with a known offset per record) solved by safeguarded
//! Newton steps on the interior optimum, then compared with zero by the exact objective
//! (the penalty makes the one-dimensional problem non-concave, so both candidates are
//! tried). Start at zero, fixed order, fixed stopping rule: two robots holding the same
//! records compute the same bits.
//!
//! **Uncertainty.** For each cell, the one-dimensional posterior of `a_j` given the others
//! at their estimates: the cell's exact data log-likelihood replaced by its second-order
//! expansion at the estimate, times the prior, on the prior's interval, integrated on nodes
//! uniform in `ln(a + eps)` (fine near zero, where the prior peaks, and coarse far up). From
//! it: the mean, the upper 95% bound, `P(a_j > L)` and the entropy. This ignores the
//! correlation between neighbouring cells (their marginal posteriors are wider).

use crate::record::Record;
use radsurf_math::exposure::{distance_to_segment, segment_exposure};
use radsurf_math::grid::Grid;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::Point;
use thiserror::Error;

/// Why a reconstruction cannot be set up.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum JointError {
    /// A parameter is not a finite positive number.
    #[error("joint map: `{0}` must be a finite number > 0, got {1}")]
    Parameter(&'static str, f64),
    /// A record carries a calibration the model cannot use (its expected background is not
    /// positive, so a count of zero would have no finite likelihood).
    #[error("joint map: record {0:?} has no positive background (background {1} cps over {2} s)")]
    Background((u32, u64), f64, f64),
}

/// The joint model's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointConfig {
    /// Cells farther than this from a record's segment are left out of its expected counts.
    pub reach_m: f64,
    /// Strength of the sparsity prior, nats: about how much evidence a cell needs, per
    /// e-fold of activity above `eps`, to hold activity.
    pub nu: f64,
    /// Scale of the sparsity prior, cps at 1 m: activities below it cost almost nothing.
    pub eps: f64,
    /// Upper end of the prior's interval (the scenario's `alpha_max`), cps at 1 m.
    pub alpha_max: f64,
    /// At most this many sweeps over the cells.
    pub max_sweeps: usize,
    /// Stop when a sweep changes the activities by less than this fraction of their total
    /// (or of `eps`, if larger).
    pub tolerance: f64,
}

impl JointConfig {
    /// The defaults for a detector of efficiency `chi` at `standoff_m` over a background of
    /// `background_cps`, with the prior's upper bound `alpha_max`.
    pub fn new(
        alpha_max: f64,
        chi: f64,
        standoff_m: f64,
        background_cps: f64,
    ) -> Result<Self, JointError> {
        for (name, v) in [
            ("alpha_max", alpha_max),
            ("chi", chi),
            ("standoff_m", standoff_m),
            ("background_cps", background_cps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(JointError::Parameter(name, v));
            }
        }
        Ok(Self {
            reach_m: Self::reach_for(alpha_max, chi, standoff_m, background_cps),
            nu: 1.0,
            eps: 1.0,
            alpha_max,
            max_sweeps: 60,
            tolerance: 1e-4,
        })
    }

    /// The reach of the forward model: the distance at which a cell holding the prior's
    /// largest activity adds half the background rate to a detector at rest,
    /// `chi * alpha_max / (r^2 + standoff^2) = background / 2`, between 5 m and 100 m. Beyond
    /// it, even the strongest cell adds less than the background's own Poisson noise over a
    /// second (sd `sqrt(b)`, above `b / 2` for `b < 4` cps); inside it, the model must
    /// explain those counts (cut shorter, it explains a strong source's far counts with
    /// phantom activity near the robot). The default scenario (1000 cps, 0.5 m, 2 cps) gives
    /// 31.6 m.
    pub fn reach_for(alpha_max: f64, chi: f64, standoff_m: f64, background_cps: f64) -> f64 {
        let r2 = 2.0 * chi * alpha_max / background_cps.max(1e-9) - standoff_m * standoff_m;
        r2.max(0.0).sqrt().clamp(5.0, 100.0)
    }

    fn validate(&self) -> Result<(), JointError> {
        for (name, v) in [
            ("reach_m", self.reach_m),
            ("nu", self.nu),
            ("eps", self.eps),
            ("alpha_max", self.alpha_max),
            ("tolerance", self.tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(JointError::Parameter(name, v));
            }
        }
        Ok(())
    }
}

/// One cell's posterior summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellPosterior {
    /// The estimate (MAP), cps at 1 m.
    pub activity: f64,
    /// Posterior mean.
    pub mean: f64,
    /// Upper 95% credible bound.
    pub upper95: f64,
    /// Posterior probability that the activity exceeds the detection limit asked for.
    pub p_above: f64,
    /// Differential entropy, bits.
    pub entropy_bits: f64,
    /// Exposure `sum_r A_rj`, seconds per square metre.
    pub exposure: f64,
}

/// The joint reconstruction of a set of records over a region.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The cell grid (the map's).
    grid: Grid,
    /// Grid index (`j * nx + i`) of every unknown cell: the cells of the region within reach
    /// of some record, in grid order.
    cells: Vec<usize>,
    /// Per unknown: its posterior.
    posterior: Vec<CellPosterior>,
    /// The settings.
    cfg: JointConfig,
    /// Sweeps run, and whether the stopping rule was met.
    pub sweeps: usize,
    /// Whether the last sweep changed less than the tolerance.
    pub converged: bool,
    /// Non-zero entries of the model matrix.
    pub nonzeros: usize,
    /// Detector standoff used for count rates (of the first record; all agree in practice).
    standoff_m: f64,
    /// Detector efficiency used for count rates.
    chi: f64,
    /// Background rate used for count rates.
    background_cps: f64,
}

/// The model matrix by cell: for each unknown, `(record, A_rj)` in record order.
struct Columns {
    /// Start of each unknown's entries in `rows`/`vals`, plus one end.
    start: Vec<usize>,
    /// Record index of each entry.
    rows: Vec<u32>,
    /// `A_rj` of each entry.
    vals: Vec<f64>,
}

fn build(
    records: &[Record],
    grid: &Grid,
    region: &ConvexPolygon,
    reach: f64,
) -> (Vec<usize>, Columns) {
    // Triplets (cell, record, value), cells of the region within reach of each record.
    let mut trip: Vec<(u32, u32, f64)> = Vec::new();
    for (ri, r) in records.iter().enumerate() {
        let p0 = Point::new(r.p0[0], r.p0[1]);
        let p1 = Point::new(r.p1[0], r.p1[1]);
        let c = Point::new(0.5 * (p0.x + p1.x), 0.5 * (p0.y + p1.y));
        let half = 0.5 * (p1 - p0).norm();
        let dt = r.duration();
        grid.for_each_span(region, Some((c, reach + half)), |j, cols| {
            for i in cols {
                let q = grid.center(i, j);
                if distance_to_segment(q, p0, p1) > reach {
                    continue;
                }
                let a = r.chi * segment_exposure(q, p0, p1, dt, r.standoff_m);
                if a > 0.0 && a.is_finite() {
                    trip.push(((j * grid.nx() + i) as u32, ri as u32, a));
                }
            }
        });
    }
    // Stable by cell: records stay in their (canonical) order within a cell.
    trip.sort_by_key(|t| t.0);
    let mut cells = Vec::new();
    let mut start = Vec::new();
    let mut rows = Vec::with_capacity(trip.len());
    let mut vals = Vec::with_capacity(trip.len());
    for (k, &(cell, r, a)) in trip.iter().enumerate() {
        if k == 0 || trip[k - 1].0 != cell {
            cells.push(cell as usize);
            start.push(rows.len());
        }
        rows.push(r);
        vals.push(a);
    }
    start.push(rows.len());
    (cells, Columns { start, rows, vals })
}

/// Data term of one cell: `sum_r k_r ln(o_r + A a) - A a` as (gradient, curvature) at `a`,
/// with `o_r = mu_r - A a_now`.
#[inline]
fn derivatives(col: (&[u32], &[f64]), mu: &[f64], k: &[f64], a_now: f64, a: f64) -> (f64, f64) {
    let (mut g, mut h) = (0.0, 0.0);
    for (&r, &v) in col.0.iter().zip(col.1) {
        let m = mu[r as usize] + v * (a - a_now);
        let kr = k[r as usize];
        let q = kr / m;
        g += v * (q - 1.0);
        h += v * v * q / m;
    }
    (g, h)
}

/// `ell(c) - ell(0)` of one cell's data term, exactly.
#[inline]
fn data_gain(col: (&[u32], &[f64]), mu: &[f64], k: &[f64], a_now: f64, c: f64) -> f64 {
    let mut s = 0.0;
    for (&r, &v) in col.0.iter().zip(col.1) {
        let o = mu[r as usize] - v * a_now;
        let kr = k[r as usize];
        if kr > 0.0 {
            s += kr * (v * c / o).ln_1p();
        }
        s -= v * c;
    }
    s
}

impl Reconstruction {
    /// The canonical solve of `records` (in the map's key order) on `grid` over `region`,
    /// with posterior summaries against `detection_limit` (cps at 1 m).
    pub fn solve(
        records: &[Record],
        grid: &Grid,
        region: &ConvexPolygon,
        cfg: &JointConfig,
        detection_limit: f64,
    ) -> Result<Self, JointError> {
        cfg.validate()?;
        if !(detection_limit.is_finite() && detection_limit > 0.0) {
            return Err(JointError::Parameter("detection_limit", detection_limit));
        }
        let mut base = Vec::with_capacity(records.len());
        for r in records {
            let b = r.background_cps * r.duration();
            if !(b > 0.0 && b.is_finite()) {
                return Err(JointError::Background(
                    r.key(),
                    r.background_cps,
                    r.duration(),
                ));
            }
            base.push(b);
        }
        let k: Vec<f64> = records.iter().map(|r| r.counts as f64).collect();
        let (cells, cols) = build(records, grid, region, cfg.reach_m);
        let n = cells.len();
        let mu = base;
        let col = |j: usize| {
            let (s, e) = (cols.start[j], cols.start[j + 1]);
            (&cols.rows[s..e], &cols.vals[s..e])
        };
        let (eps, amax) = (cfg.eps, cfg.alpha_max);
        // Visit the cells with the most evidence of activity first: by the score statistic
        // g^2 / h of the data term at zero (positive gradient only), ties by grid order. A
        // source seen from lanes on both sides is explained by the cell the far lanes point
        // to, before a cell on the wrong side of the nearest lane can take its counts.
        let mut order: Vec<usize> = (0..n).collect();
        let score: Vec<f64> = (0..n)
            .map(|j| {
                let (g, h) = derivatives(col(j), &mu, &k, 0.0, 0.0);
                if g > 0.0 && h > 0.0 {
                    g * g / h
                } else {
                    0.0
                }
            })
            .collect();
        order.sort_by(|&x, &y| score[y].total_cmp(&score[x]).then(x.cmp(&y)));
        let mut state = Solver {
            a: vec![0.0; n],
            mu,
            k: &k,
            cols: &cols,
            eps,
            amax,
        };
        let mut sweeps = 0;
        let mut converged = false;
        // Graduated non-convexity: the first sweep solves the convex problem (no prior), and
        // the prior grows to its full strength over the next CONTINUATION sweeps, so that
        // where a source sits is decided by all the data before the sparsity prior makes each
        // cell's choice sticky.
        while sweeps < CONTINUATION.min(cfg.max_sweeps) {
            let nu = cfg.nu * (sweeps as f64 / CONTINUATION as f64).min(1.0);
            sweeps += 1;
            for &j in &order {
                state.update(j, nu);
            }
        }
        // Then active-set sweeps: the cells holding activity until they settle, and a full
        // sweep to see whether any other cell wants activity, until a full sweep changes
        // less than the tolerance (or the budget of full sweeps is spent).
        let nu = cfg.nu;
        while sweeps < cfg.max_sweeps {
            for _ in 0..ACTIVE_SWEEPS {
                let active: Vec<usize> = order
                    .iter()
                    .copied()
                    .filter(|&j| state.a[j] > 0.0)
                    .collect();
                let mut change = 0.0;
                for &j in &active {
                    change += state.update(j, nu);
                }
                let total: f64 = state.a.iter().sum();
                if change <= cfg.tolerance * total.max(eps) {
                    break;
                }
            }
            sweeps += 1;
            let mut change = 0.0;
            for &j in &order {
                change += state.update(j, nu);
            }
            let total: f64 = state.a.iter().sum();
            if change <= cfg.tolerance * total.max(eps) {
                converged = true;
                break;
            }
        }
        let Solver { a, mu, .. } = state;
        let posterior = (0..n)
            .map(|j| {
                let c = col(j);
                let (g, h) = derivatives(c, &mu, &k, a[j], a[j]);
                let s: f64 = c.1.iter().sum();
                cell_posterior(a[j], g, h, s, cfg, detection_limit)
            })
            .collect();
        let first = records.first();
        Ok(Self {
            grid: *grid,
            nonzeros: cols.rows.len(),
            cells,
            posterior,
            cfg: *cfg,
            sweeps,
            converged,
            standoff_m: first.map_or(0.5, |r| r.standoff_m),
            chi: first.map_or(1.0, |r| r.chi),
            background_cps: first.map_or(0.0, |r| r.background_cps),
        })
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The settings it was solved with.
    pub fn config(&self) -> &JointConfig {
        &self.cfg
    }

    /// Every unknown cell: `(i, j, posterior)`, in grid order.
    pub fn cells(&self) -> impl Iterator<Item = (usize, usize, &CellPosterior)> + '_ {
        let nx = self.grid.nx();
        self.cells
            .iter()
            .zip(&self.posterior)
            .map(move |(&g, p)| (g % nx, g / nx, p))
    }

    /// Cell `(i, j)`'s posterior, if it is an unknown (within reach of a record).
    pub fn cell(&self, i: usize, j: usize) -> Option<&CellPosterior> {
        let g = j * self.grid.nx() + i;
        self.cells
            .binary_search(&g)
            .ok()
            .map(|k| &self.posterior[k])
    }

    /// Total estimated activity.
    pub fn total_activity(&self) -> f64 {
        self.posterior.iter().map(|p| p.activity).sum()
    }

    /// The count rate the model predicts for this reconstruction's detector at rest at `q`:
    /// the background plus every estimated cell within reach.
    pub fn count_rate(&self, q: Point) -> f64 {
        let h2 = self.standoff_m * self.standoff_m;
        let reach2 = self.cfg.reach_m * self.cfg.reach_m;
        let mut rate = self.background_cps;
        for (i, j, p) in self.cells() {
            if p.activity <= 0.0 {
                continue;
            }
            let d2 = (self.grid.center(i, j) - q).norm_squared();
            if d2 <= reach2 {
                rate += self.chi * p.activity / (d2 + h2);
            }
        }
        rate
    }

    /// The fraction of the true total activity that the estimate puts more than `radius`
    /// metres from every true source (DESIGN.md's `phantom_activity_fraction`, point
    /// sources only).
    pub fn phantom_fraction(&self, truth: &[(Point, f64)], radius: f64) -> f64 {
        let total: f64 = truth.iter().map(|t| t.1).sum();
        let far: f64 = self
            .cells()
            .filter(|(i, j, _)| {
                let q = self.grid.center(*i, *j);
                truth.iter().all(|t| (t.0 - q).norm() > radius)
            })
            .map(|(_, _, p)| p.activity)
            .sum();
        far / total.max(1e-12)
    }

    /// The estimated activity within `radius` metres of `p`.
    pub fn activity_within(&self, p: Point, radius: f64) -> f64 {
        self.cells()
            .filter(|(i, j, _)| (self.grid.center(*i, *j) - p).norm() <= radius)
            .map(|(_, _, c)| c.activity)
            .sum()
    }
}

/// Sweeps over which the sparsity prior grows to its full strength.
const CONTINUATION: usize = 8;
/// Most sweeps over the active cells between two full sweeps.
const ACTIVE_SWEEPS: usize = 50;

/// The coordinate-ascent state: activities and expected counts.
struct Solver<'a> {
    /// Activity of each unknown.
    a: Vec<f64>,
    /// Expected counts of each record.
    mu: Vec<f64>,
    /// Counts of each record.
    k: &'a [f64],
    /// The model matrix.
    cols: &'a Columns,
    /// The prior's scale.
    eps: f64,
    /// The prior's upper bound.
    amax: f64,
}

impl Solver<'_> {
    /// Unknown `j`'s entries.
    fn col(&self, j: usize) -> (&[u32], &[f64]) {
        let (s, e) = (self.cols.start[j], self.cols.start[j + 1]);
        (&self.cols.rows[s..e], &self.cols.vals[s..e])
    }

    /// Sets unknown `j` to its best value given the others, with prior strength `nu`;
    /// returns how much it moved.
    fn update(&mut self, j: usize, nu: f64) -> f64 {
        let (eps, amax) = (self.eps, self.amax);
        let c = self.col(j);
        let (mu, k) = (&self.mu, self.k);
        let now = self.a[j];
        // At zero: if the data term falls from there, zero is the optimum (the prior falls
        // too).
        let (g0, h0) = derivatives(c, mu, k, now, 0.0);
        let mut best = 0.0;
        if g0 > 0.0 && h0 > 0.0 {
            // Newton on the interior optimum of data + prior, from the current value or the
            // data term's own Newton step from zero.
            let mut x = if now > 0.0 { now } else { (g0 / h0).min(amax) };
            for _ in 0..8 {
                let (g, h) = derivatives(c, mu, k, now, x);
                let gp = g - nu / (x + eps);
                let hp = h - nu / ((x + eps) * (x + eps));
                let step = if hp > 0.0 {
                    gp / hp
                } else {
                    gp.signum() * x.max(eps)
                };
                // Halve toward zero rather than jump below it.
                let next = (x + step).clamp(0.5 * x, amax.max(x));
                let done = (next - x).abs() <= 1e-9 * x.max(eps);
                x = next.min(amax);
                if done {
                    break;
                }
            }
            let gain = data_gain(c, mu, k, now, x) - nu * (x / eps).ln_1p();
            if gain > 0.0 {
                best = x;
            }
        }
        if best == now {
            return 0.0;
        }
        let d = best - now;
        let (s, e) = (self.cols.start[j], self.cols.start[j + 1]);
        for (&r, &v) in self.cols.rows[s..e].iter().zip(&self.cols.vals[s..e]) {
            self.mu[r as usize] += v * d;
        }
        self.a[j] = best;
        d.abs()
    }
}

/// Nodes of the one-dimensional posterior.
const NODES: usize = 192;

/// The posterior summary of one cell from its estimate `a`, the data term's gradient `g`
/// and curvature `h` at `a` (`ell(x) ~ g (x - a) - h (x - a)^2 / 2`), its exposure `s`.
fn cell_posterior(a: f64, g: f64, h: f64, s: f64, cfg: &JointConfig, limit: f64) -> CellPosterior {
    let (nu, eps, amax) = (cfg.nu, cfg.eps, cfg.alpha_max);
    // The posterior's reach: ten of its scales above the estimate, where the quadratic's
    // scale is 1/sqrt(h) (no counts at all: the exposure's 1/s), within the prior.
    let scale = if h > 0.0 {
        1.0 / h.sqrt()
    } else {
        1.0 / s.max(1e-12)
    };
    let hi = (a + 10.0 * scale).min(amax).max(a.min(amax));
    let (u0, u1) = (eps.ln(), (hi + eps).ln());
    let du = (u1 - u0) / (NODES - 1) as f64;
    let mut xs = [0.0; NODES];
    let mut lw = [0.0; NODES];
    let mut top = f64::NEG_INFINITY;
    for n in 0..NODES {
        let x = ((u0 + du * n as f64).exp() - eps).max(0.0);
        let d = x - a;
        // Density in u = ln(x + eps): p(x) (x + eps).
        let l = g * d - 0.5 * h * d * d - nu * (x / eps).ln_1p() + (x + eps).ln();
        xs[n] = x;
        lw[n] = l;
        top = top.max(l);
    }
    // Trapezoid weights in u.
    let w: Vec<f64> = (0..NODES)
        .map(|n| {
            let t = if n == 0 || n == NODES - 1 { 0.5 } else { 1.0 };
            t * du * (lw[n] - top).exp()
        })
        .collect();
    let z: f64 = w.iter().sum();
    let mean = xs.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>() / z;
    let mut cdf = 0.0;
    let mut upper95 = hi;
    let mut p_below = 0.0;
    let mut crossed = false;
    for n in 0..NODES {
        let prev = cdf;
        cdf += w[n] / z;
        if !crossed && cdf >= 0.95 {
            // Interpolate within the node's share.
            let f = if cdf > prev {
                (0.95 - prev) / (cdf - prev)
            } else {
                1.0
            };
            let x_prev = if n == 0 { 0.0 } else { xs[n - 1] };
            upper95 = x_prev + f * (xs[n] - x_prev);
            crossed = true;
        }
        if xs[n] <= limit {
            p_below = cdf;
        }
    }
    let p_above = if hi <= limit {
        0.0
    } else {
        (1.0 - p_below).clamp(0.0, 1.0)
    };
    // Entropy of the density in x: -sum p(x) ln p(x) dx, with p(x) dx = w / z and
    // p(x) = w / z / (dx), dx = (x + eps) du.
    let mut ent = 0.0;
    for n in 0..NODES {
        let pw = w[n] / z;
        if pw > 0.0 {
            let dens = pw / ((xs[n] + eps) * du * if n == 0 || n == NODES - 1 { 0.5 } else { 1.0 });
            ent -= pw * dens.ln();
        }
    }
    CellPosterior {
        activity: a,
        mean,
        upper95,
        p_above,
        entropy_bits: ent / std::f64::consts::LN_2,
        exposure: s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(side: f64) -> (Grid, ConvexPolygon) {
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(side, side)).unwrap();
        let n = side as usize;
        (Grid::new(Point::origin(), 1.0, n, n).unwrap(), region)
    }

    /// The exact expected counts of a detector moving `p0 -> p1` in `dt` over `cells`.
    fn expected(cells: &[(Point, f64)], p0: Point, p1: Point, dt: f64) -> f64 {
        2.0 * dt
            + cells
                .iter()
                .map(|(q, a)| a * segment_exposure(*q, p0, p1, dt, 0.5))
                .sum::<f64>()
    }

    fn record(seq: u64, p0: Point, p1: Point, dt: f64, counts: u64) -> Record {
        Record {
            origin: 1,
            seq,
            t0: seq as f64 * dt,
            t1: (seq + 1) as f64 * dt,
            p0: [p0.x, p0.y],
            p1: [p1.x, p1.y],
            counts,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    /// Lanes `spacing` apart over a square of `side`, one record per metre at 1 m/s.
    fn lanes(side: f64, spacing: f64, counts: impl Fn(Point, Point) -> u64) -> Vec<Record> {
        let mut out = Vec::new();
        let mut y = spacing / 2.0;
        let mut seq = 0;
        while y < side {
            for x in 0..side as usize {
                let (p0, p1) = (Point::new(x as f64, y), Point::new(x as f64 + 1.0, y));
                out.push(record(seq, p0, p1, 1.0, counts(p0, p1)));
                seq += 1;
            }
            y += spacing;
        }
        out
    }

    #[test]
    fn a_noiseless_point_source_between_lanes_is_found_on_the_right_side() {
        let (grid, region) = square(40.0);
        let truth = [(Point::new(20.5, 22.5), 400.0)];
        // Lanes at 4, 12, 20, 28, 36: the source is 2.5 m above the lane at 20.
        let rs = lanes(40.0, 8.0, |p0, p1| {
            expected(&truth, p0, p1, 1.0).round() as u64
        });
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let r = Reconstruction::solve(&rs, &grid, &region, &cfg, 40.0).unwrap();
        let near = r.activity_within(truth[0].0, 1.5);
        let mirror = r.activity_within(Point::new(20.5, 17.5), 1.5);
        assert!(
            (near - 400.0).abs() < 40.0,
            "{near} near the source, {mirror} at its mirror image, total {}",
            r.total_activity()
        );
    }
}
