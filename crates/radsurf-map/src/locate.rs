//! Finding the sources (DESIGN.md "Finding the sources"): candidates from local maxima of the
//! per-cell activity estimate, then point sources plus the known background fitted to the
//! measurement records by maximum Poisson likelihood, jointly, adding a source (or splitting
//! one in two) only while the likelihood ratio is significant.
//!
//! Model: record `r` expects `mu_r = background_r dt_r + chi_r Σ_s alpha_s E_r(x_s)` counts,
//! with `E_r` the closed-form exposure of the point `x_s` to the record's segment. The fit is
//! Levenberg-Marquardt on Fisher scoring in `(x, y, ln alpha)` per source; uncertainties come
//! from the inverse Fisher information.

use crate::joint::DetectorPath;
use crate::map::Map;
use crate::par;
use crate::record::Record;
use nalgebra::{DMatrix, DVector};
use radsurf_math::exposure::{
    distance_to_segment, segment_exposure, segment_exposure_grad, ExposureRow,
};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::Point;
use serde::Serialize;

/// A source the fit found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FoundSource {
    /// Estimated position.
    pub position: [f64; 2],
    /// Estimated activity, counts/s at 1 m for `chi = 1`.
    pub activity: f64,
    /// Standard deviation of the position estimate along x and y, metres.
    pub position_sd: [f64; 2],
    /// Standard deviation of the activity estimate.
    pub activity_sd: f64,
}

/// Tuning of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocateConfig {
    /// Twice the log-likelihood gain a new source (three parameters) must bring. 30 is far
    /// beyond the chi-square(3) 99.99% point (21), because the best of many proposals with
    /// free positions is tried (the look-elsewhere effect).
    pub min_lr: f64,
    /// Every source must also have `activity / sd(activity)` at least this (a Wald test):
    /// a weak source smeared over metres of uncertainty is noise, not a source.
    pub min_z: f64,
    /// Most sources reported.
    pub max_sources: usize,
    /// Candidates taken from the map's local maxima.
    pub max_candidates: usize,
    /// Cells with less exposure than this are not candidates.
    pub min_exposure: f64,
}

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            min_lr: 30.0,
            min_z: 4.0,
            max_sources: 8,
            max_candidates: 24,
            min_exposure: 0.05,
        }
    }
}

/// One record, as the likelihood needs it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Obs {
    /// Where and how it was measured.
    path: DetectorPath,
    /// Its expected background counts.
    background: f64,
    /// Its counts.
    k: f64,
    /// Its segment's quantities for the exposure, computed once (`None` for a detector at
    /// rest or without standoff): the fits evaluate every record's exposure to every
    /// source at every step.
    row: Option<ExposureRow>,
}

impl Obs {
    pub(crate) fn from(r: &Record) -> Self {
        let path = DetectorPath::from(r);
        Self {
            path,
            background: r.background_cps * r.duration(),
            k: r.counts as f64,
            row: ExposureRow::new(path.p0, path.p1, path.dt, path.standoff),
        }
    }
    #[inline]
    fn exposure(&self, x: Point) -> f64 {
        let o = &self.path;
        match &self.row {
            Some(row) => o.chi * row.exposure(x),
            None => o.chi * segment_exposure(x, o.p0, o.p1, o.dt, o.standoff),
        }
    }
    /// The exposure and its gradient in the source's position.
    #[inline]
    fn exposure_grad(&self, x: Point) -> (f64, [f64; 2]) {
        let o = &self.path;
        let (e, g) = match &self.row {
            Some(row) => row.exposure_grad(x),
            None => segment_exposure_grad(x, o.p0, o.p1, o.dt, o.standoff),
        };
        (o.chi * e, [o.chi * g[0], o.chi * g[1]])
    }
}

/// Parameters: per source `(x, y, ln alpha)`.
pub(crate) type Params = Vec<[f64; 3]>;

/// The sources `ps` as `(position, activity)`: the activities' exponentials once per
/// evaluation over the records, not once per record.
fn placed(ps: &Params) -> Vec<(Point, f64)> {
    ps.iter()
        .map(|p| (Point::new(p[0], p[1]), p[2].exp()))
        .collect()
}

/// The counts record `obs` expects from the sources `placed` alone.
fn from_sources(obs: &Obs, placed: &[(Point, f64)]) -> f64 {
    placed
        .iter()
        .map(|&(x, a)| a * obs.exposure(x))
        .sum::<f64>()
}

/// Each record's expected counts from the background and the sources `ps`: what the
/// records expect besides the sources fitted while `ps` are held ([`fit_beside`]).
fn base_counts(obs: &[Obs], ps: &Params) -> Vec<f64> {
    let placed = placed(ps);
    obs.iter()
        .map(|o| o.background + from_sources(o, &placed))
        .collect()
}

/// The sources `ps` but source `s`, in order.
fn without(ps: &Params, s: usize) -> Params {
    let mut rest = ps.clone();
    rest.remove(s);
    rest
}

/// Negative log-likelihood, up to a constant (`Σ mu - k ln mu`).
pub(crate) fn nll(obs: &[Obs], ps: &Params) -> f64 {
    nll_on(obs, None, ps)
}

/// [`nll`] with each record expecting `base` (default: its background) besides `ps`.
fn nll_on(obs: &[Obs], base: Option<&[f64]>, ps: &Params) -> f64 {
    let placed = placed(ps);
    obs.iter()
        .enumerate()
        .map(|(r, o)| {
            let mu = match base {
                None => o.background + from_sources(o, &placed),
                Some(b) => b[r] + from_sources(o, &placed),
            }
            .max(1e-300);
            mu - o.k * mu.ln()
        })
        .sum()
}

/// Gradient and Fisher information of the NLL.
fn fisher(obs: &[Obs], ps: &Params) -> (DVector<f64>, DMatrix<f64>) {
    fisher_on(obs, None, ps)
}

/// [`fisher`] with each record expecting `base` (default: its background) besides `ps`.
fn fisher_on(obs: &[Obs], base: Option<&[f64]>, ps: &Params) -> (DVector<f64>, DMatrix<f64>) {
    let n = 3 * ps.len();
    let mut g = DVector::zeros(n);
    let mut f = DMatrix::zeros(n, n);
    let mut jac = vec![0.0; n];
    let placed = placed(ps);
    for (r, o) in obs.iter().enumerate() {
        let mut mu = base.map_or(o.background, |b| b[r]);
        for (s, &(x, a)) in placed.iter().enumerate() {
            let (e, [ex, ey]) = o.exposure_grad(x);
            mu += a * e;
            jac[3 * s] = a * ex;
            jac[3 * s + 1] = a * ey;
            jac[3 * s + 2] = a * e;
        }
        let mu = mu.max(1e-300);
        let w = 1.0 - o.k / mu;
        for i in 0..n {
            g[i] += w * jac[i];
            let ji = jac[i] / mu;
            if ji == 0.0 {
                continue;
            }
            for j in i..n {
                f[(i, j)] += ji * jac[j];
            }
        }
    }
    for i in 0..n {
        for j in 0..i {
            f[(i, j)] = f[(j, i)];
        }
    }
    (g, f)
}

/// Levenberg-Marquardt from `ps`; returns the fitted parameters and their NLL.
pub(crate) fn fit(obs: &[Obs], ps: Params, iterations: usize) -> (Params, f64) {
    fit_on(obs, None, ps, iterations)
}

/// [`fit`] of the sources `ps` alone, each record expecting `base` besides them (the other
/// sources held): a trial that moves or adds one source costs one source's exposures per
/// record and step, not every source's.
fn fit_beside(obs: &[Obs], base: &[f64], ps: Params, iterations: usize) -> (Params, f64) {
    fit_on(obs, Some(base), ps, iterations)
}

/// Records farther than this from a source take no part in the polish's short fits of its
/// moves ([`Near`]), in sensing ranges. At three ranges a source is seen at most a ninth
/// as strongly as at one, and its position's information (falling as the distance's sixth
/// power) is nearly all nearer.
const RANK_REACH_RANGES: f64 = 3.0;

/// The records within `reach` of a point `at`, each expecting its `base` counts, for short
/// fits of sources there ([`Near::fit`]). A move's gain is nearly all in the records near
/// it: ranking the polish's moves by it costs each a fraction of a fit over every record.
/// Only a ranking: the best move is then fitted over every record, and kept only if that
/// fits better.
///
/// The search's proposals are not ranked this way. Ranked over the records within three
/// ranges, long_strip seed 4's look at 840 s took a split of the 400 cps source: it put
/// the source 7.6 m off at 207 cps, where the ranking over every record keeps it 0.6 m off.
pub(crate) struct Near {
    /// The records near, in order.
    obs: Vec<Obs>,
    /// What each of them expects besides the sources fitted.
    base: Vec<f64>,
    /// Their NLL with no source fitted.
    before: f64,
}

impl Near {
    pub(crate) fn new(obs: &[Obs], base: &[f64], at: Point, reach: f64) -> Self {
        let (obs, base): (Vec<Obs>, Vec<f64>) = obs
            .iter()
            .zip(base)
            .filter(|(o, _)| {
                radsurf_math::exposure::distance_to_segment(at, o.path.p0, o.path.p1) <= reach
            })
            .map(|(o, b)| (*o, *b))
            .unzip();
        let before = nll_on(&obs, Some(&base), &Vec::new());
        Self { obs, base, before }
    }

    /// A short fit of the sources `ps` alone over these records: the fitted sources and the
    /// change of the NLL from no source to them.
    pub(crate) fn fit(&self, ps: Params, iterations: usize) -> (Params, f64) {
        let (t, v) = fit_on(&self.obs, Some(&self.base), ps, iterations);
        (t, v - self.before)
    }
}

fn fit_on(obs: &[Obs], base: Option<&[f64]>, mut ps: Params, iterations: usize) -> (Params, f64) {
    let mut cur = nll_on(obs, base, &ps);
    if ps.is_empty() {
        return (ps, cur);
    }
    let mut nu = 1e-3;
    for _ in 0..iterations {
        let (g, f) = fisher_on(obs, base, &ps);
        let mut improved = false;
        for _ in 0..12 {
            let mut a = f.clone();
            for i in 0..a.nrows() {
                a[(i, i)] += nu * a[(i, i)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                nu *= 10.0;
                continue;
            };
            let mut trial = ps.clone();
            for (s, p) in trial.iter_mut().enumerate() {
                // Bounded steps: a metre or two per iteration and a factor e in activity.
                p[0] += step[3 * s].clamp(-2.0, 2.0);
                p[1] += step[3 * s + 1].clamp(-2.0, 2.0);
                p[2] += step[3 * s + 2].clamp(-1.0, 1.0);
            }
            let t = nll_on(obs, base, &trial);
            if t.is_finite() && t < cur {
                let gain = cur - t;
                ps = trial;
                cur = t;
                nu = (nu / 3.0).max(1e-9);
                improved = true;
                if gain < 1e-7 * (1.0 + cur.abs()) {
                    return (ps, cur);
                }
                break;
            }
            nu *= 4.0;
        }
        if !improved {
            break;
        }
    }
    (ps, cur)
}

/// Moves each source in turn to points around it (rings of 0.75, 1.5 and 3 m) and keeps a
/// move that fits better, until none does. The likelihood of a source seen from a robot's
/// stops is not unimodal: a fit started from a candidate settled 0.9 m from the source,
/// 170 nats worse than the fit from the truth, with a position uncertainty of 0.02 m.
fn polish(obs: &[Obs], mut ps: Params, mut cur: f64, reach: f64) -> (Params, f64) {
    for _ in 0..4 {
        let mut moved = false;
        for s in 0..ps.len() {
            // The moves are short fits of source `s` alone, the others held, over the
            // records near it ([`Near`]); the best is then fitted with all of them over
            // every record.
            let others = without(&ps, s);
            let base = base_counts(obs, &others);
            let from = ps[s];
            let near = Near::new(obs, &base, Point::new(from[0], from[1]), reach);
            let (_, here) = near.fit(vec![from], 0);
            let trials: Vec<[f64; 3]> = [0.75, 1.5, 3.0]
                .into_iter()
                .flat_map(|radius| {
                    (0..8).map(move |k| {
                        let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
                        let mut trial = from;
                        trial[0] += radius * a.cos();
                        trial[1] += radius * a.sin();
                        trial
                    })
                })
                .collect();
            let fitted = par::map(&trials, 2, |trial| near.fit(vec![*trial], 8));
            let mut best: Option<([f64; 3], f64)> = None;
            for (t, v) in fitted {
                if v < best.as_ref().map_or(here, |b| b.1) {
                    best = Some((t[0], v));
                }
            }
            if let Some((t, _)) = best {
                let mut all = ps.clone();
                all[s] = t;
                let (t, v) = fit(obs, all, 60);
                // Only a clear gain counts: a nat is far above the fit's own tolerance.
                if v < cur - 1.0 {
                    ps = t;
                    cur = v;
                    moved = true;
                }
            }
        }
        if !moved {
            break;
        }
    }
    (ps, cur)
}

/// Local maxima of the activity estimate `(max(0, n) + 1) / lambda` over cells with enough
/// exposure, best first. The neighbourhood is half the sensing range, so that the noisy halo
/// of a strong source yields few candidates and a weak source elsewhere still gets one.
fn candidates(map: &Map, cfg: &LocateConfig) -> Vec<(Point, f64)> {
    let g = *map.grid();
    let alpha_min = map.config().prior.alpha_min();
    let alpha_max = map.config().prior.alpha_max();
    let est = |i: usize, j: usize| -> Option<f64> {
        let c = map.cell(i, j)?;
        (c.exposure >= cfg.min_exposure)
            .then(|| ((c.counts.max(0.0) + 1.0) / c.exposure).clamp(alpha_min, alpha_max))
    };
    let mut out = Vec::new();
    let r = ((0.5 * map.config().performance.range() / g.cell()).round() as isize).max(2);
    for j in 0..g.ny() {
        for i in 0..g.nx() {
            let Some(v) = est(i, j) else { continue };
            if v < 2.0 * alpha_min {
                continue;
            }
            let mut is_max = true;
            'nb: for dj in -r..=r {
                for di in -r..=r {
                    if di == 0 && dj == 0 {
                        continue;
                    }
                    let (ni, nj) = (i as isize + di, j as isize + dj);
                    if ni < 0 || nj < 0 {
                        continue;
                    }
                    if let Some(w) = est(ni as usize, nj as usize) {
                        // Ties broken by index so a plateau yields one candidate.
                        if w > v || (w == v && (nj, ni) < (j as isize, i as isize)) {
                            is_max = false;
                            break 'nb;
                        }
                    }
                }
            }
            if is_max {
                out.push((g.center(i, j), v));
            }
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out.truncate(cfg.max_candidates);
    out
}

/// The best start for a new source near candidate `c`, the others held at `ps`: a 9 x 9 grid
/// of positions a metre apart around `c`, each with its maximum-likelihood activity (Newton
/// on the one-dimensional likelihood), over the records within reach. A local fit from the
/// candidate alone can settle between two survey lanes, metres from the source.
fn init_source(obs: &[Obs], ps: &Params, c: Point, reach: f64, v: f64) -> [f64; 3] {
    let placed = placed(ps);
    let near: Vec<(&Obs, f64)> = obs
        .iter()
        .filter(|o| radsurf_math::exposure::distance_to_segment(c, o.path.p0, o.path.p1) < reach)
        .map(|o| (o, o.background + from_sources(o, &placed)))
        .collect();
    let mut best = (f64::INFINITY, [c.x, c.y, v.max(1.0).ln()]);
    for dj in -4..=4 {
        for di in -4..=4 {
            let x = Point::new(c.x + f64::from(di), c.y + f64::from(dj));
            let e: Vec<f64> = near.iter().map(|(o, _)| o.exposure(x)).collect();
            let (mut num, mut den) = (0.0, 0.0);
            for ((o, base), ei) in near.iter().zip(&e) {
                num += o.k - base;
                den += ei;
            }
            let mut a = if den > 0.0 { (num / den).max(1.0) } else { 1.0 };
            for _ in 0..8 {
                let (mut g, mut hess) = (0.0, 0.0);
                for ((o, base), ei) in near.iter().zip(&e) {
                    let mu = (base + a * ei).max(1e-300);
                    g += ei * (1.0 - o.k / mu);
                    hess += o.k * ei * ei / (mu * mu);
                }
                if hess <= 0.0 {
                    break;
                }
                a = (a - g / hess).max(0.5 * a).max(1e-3);
            }
            let cost: f64 = near
                .iter()
                .zip(&e)
                .map(|((o, base), ei)| {
                    let mu = (base + a * ei).max(1e-300);
                    mu - o.k * mu.ln()
                })
                .sum();
            if cost < best.0 {
                best = (cost, [x.x, x.y, a.ln()]);
            }
        }
    }
    best.1
}

/// Whether every source's activity is at least `min_z` standard deviations from zero.
fn significant(obs: &[Obs], ps: &Params, min_z: f64) -> bool {
    let (_, f) = fisher(obs, ps);
    let Some(cov) = f.try_inverse() else {
        return false;
    };
    // sd(ln alpha) = sd(alpha) / alpha, so the Wald ratio is 1 / sd(ln alpha).
    (0..ps.len()).all(|s| {
        let v = cov[(3 * s + 2, 3 * s + 2)];
        v > 0.0 && 1.0 / v.sqrt() >= min_z
    })
}

/// Finds the sources in `map` from its records, the candidates taken from the per-cell map.
pub fn locate(map: &mut Map, cfg: &LocateConfig) -> Vec<FoundSource> {
    locate_seeded(map, cfg, &[])
}

/// A proposal of the search for sources: a candidate (by index) as a new source, or a
/// source (by index) split in two along one of [`SPLITS`].
#[derive(Debug, Clone, Copy)]
enum Proposal {
    /// Candidate `.0` as a new source.
    New(usize),
    /// Source `.0` split along `SPLITS[.1]`.
    Split(usize, usize),
}

/// The offsets of a split's two halves from the source, one each way, metres.
const SPLITS: [(f64, f64); 4] = [(1.5, 0.0), (0.0, 1.5), (1.06, 1.06), (1.06, -1.06)];

/// The proposals fitted fully each round, best short fit first, until one passes.
const RANKED: usize = 4;

/// The fully fitted proposals tested at a time, over the cores: a fixed number, as
/// [`LAZY_BATCH`].
const ACCEPT_BATCH: usize = 2;

/// Proposals fitted again a round at a time, in the search's lazy ranking: a fixed number,
/// so that which are fitted does not depend on the machine's cores.
const LAZY_BATCH: usize = 4;

/// A split's earlier gain stands for a source that has moved at most this, metres.
const STALE_SPLIT_M: f64 = 0.25;

/// Candidates closer than this to a seed are the seed's.
const SEED_SPACING_M: f64 = 2.0;

/// Finds the sources in `map` from its records, the candidates taken first from `seeds`
/// (`(position, activity)`, strongest first: the peaks of a joint reconstruction, which
/// keeps a weak source metres from a strong one apart where the per-cell map smears both
/// into one blob), then from the per-cell map's local maxima not within 2 m of a seed, at
/// most [`LocateConfig::max_candidates`] in all. Each candidate only proposes a source:
/// the likelihood-ratio and Wald tests decide, as without seeds.
pub fn locate_seeded(
    map: &mut Map,
    cfg: &LocateConfig,
    seeds: &[(Point, f64)],
) -> Vec<FoundSource> {
    search(map, cfg, seeds, true)
}

/// [`locate_seeded`], its proposals ranked lazily (`lazy`) or each fitted every round (the
/// reference the lazy ranking is tested against).
pub(crate) fn search(
    map: &mut Map,
    cfg: &LocateConfig,
    seeds: &[(Point, f64)],
    lazy: bool,
) -> Vec<FoundSource> {
    map.refresh();
    let obs: Vec<Obs> = map.records().map(Obs::from).collect();
    if obs.is_empty() {
        return Vec::new();
    }
    let mut cands: Vec<(Point, f64)> = seeds
        .iter()
        .filter(|(p, v)| p.x.is_finite() && p.y.is_finite() && v.is_finite())
        .copied()
        .take(cfg.max_candidates)
        .collect();
    let held = cands.len();
    for c in candidates(map, cfg) {
        if cands.len() >= cfg.max_candidates {
            break;
        }
        if cands[..held]
            .iter()
            .all(|(p, _)| (p - c.0).norm() >= SEED_SPACING_M)
        {
            cands.push(c);
        }
    }
    let region = map.config().region.clone();
    let reach = map.config().performance.range();
    let mut ps: Params = Vec::new();
    let mut cur = nll(&obs, &ps);
    // Each proposal's gain when last fitted: candidates by index, splits by where the source
    // was.
    let mut stale_new: Vec<Option<f64>> = vec![None; cands.len()];
    let mut stale_split: Vec<(Point, [Option<f64>; SPLITS.len()])> = Vec::new();
    loop {
        if ps.len() >= cfg.max_sources {
            break;
        }
        // Proposals: each candidate not already explained, and each source split in two.
        // Each is ranked by a short fit of what it adds (the new source, or the split's two
        // halves) with the other sources held, then the best are fitted fully in that
        // order until one passes.
        let held = base_counts(&obs, &ps);
        let others: Vec<(Params, Vec<f64>)> = (0..ps.len())
            .map(|s| {
                let others = without(&ps, s);
                let base = base_counts(&obs, &others);
                (others, base)
            })
            .collect();
        let mut proposals: Vec<(Proposal, Option<f64>)> = Vec::new();
        for (ci, (c, _)) in cands.iter().enumerate() {
            if ps
                .iter()
                .all(|p| (Point::new(p[0], p[1]) - c).norm() >= 2.0)
            {
                proposals.push((Proposal::New(ci), stale_new[ci]));
            }
        }
        for (s, p) in ps.iter().enumerate() {
            let at = Point::new(p[0], p[1]);
            let known = stale_split
                .iter()
                .find(|(q, _)| (q - at).norm() <= STALE_SPLIT_M)
                .map(|(_, g)| *g);
            for d in 0..SPLITS.len() {
                proposals.push((Proposal::Split(s, d), known.and_then(|g| g[d])));
            }
        }
        // Lazily, as greedy selection does with a submodular gain: a proposal's gain in an
        // earlier round is taken to bound its gain now (a source added since explains some
        // of what it would), so the proposals are fitted again best bound first, a fixed
        // batch at a time (over the cores, in order: the bits do not depend on the thread
        // count), until the best `RANKED` fitted beat every bound left. Not a proof: the
        // sources refitted after an acceptance can leave a proposal more to explain.
        // Against fitting every proposal every round, on the canonical maps of 92 record
        // sets (docs/strategies.md, session 23): the same bits on 88, the same sources to
        // 0.1 m and 1 cps on the others, and 7.5% less time in all.
        proposals.sort_by(|a, b| {
            let (ga, gb) = (a.1.unwrap_or(f64::INFINITY), b.1.unwrap_or(f64::INFINITY));
            gb.total_cmp(&ga)
        });
        let propose = |&(p, _): &(Proposal, Option<f64>)| -> (Params, f64) {
            match p {
                Proposal::New(ci) => {
                    let (c, v) = cands[ci];
                    let new = init_source(&obs, &ps, c, 2.0 * reach, v);
                    let (t, score) = fit_beside(&obs, &held, vec![new], 8);
                    let mut trial = ps.clone();
                    trial.extend(t);
                    (trial, score)
                }
                Proposal::Split(s, d) => {
                    let (dx, dy) = SPLITS[d];
                    let p = ps[s];
                    let half = p[2] - std::f64::consts::LN_2;
                    let halves = vec![[p[0] - dx, p[1] - dy, half], [p[0] + dx, p[1] + dy, half]];
                    let (t, score) = fit_beside(&obs, &others[s].1, halves, 8);
                    let mut trial = others[s].0.clone();
                    trial.extend(t);
                    (trial, score)
                }
            }
        };
        let mut ranked: Vec<(Params, f64)> = Vec::new();
        let mut next = 0;
        while next < proposals.len() {
            if lazy && ranked.len() >= RANKED {
                let bound = proposals[next].1.unwrap_or(f64::INFINITY);
                if cur - ranked[RANKED - 1].1 >= bound {
                    break;
                }
            }
            // Every proposal never fitted goes in one batch: the first round fits them all.
            let fresh = proposals[next..]
                .iter()
                .take_while(|p| p.1.is_none())
                .count();
            let batch = fresh.max(LAZY_BATCH).min(proposals.len() - next);
            let fitted = par::map(&proposals[next..next + batch], 1, propose);
            for (&(p, _), (trial, score)) in proposals[next..next + batch].iter().zip(fitted) {
                let gain = cur - score;
                match p {
                    Proposal::New(ci) => stale_new[ci] = Some(gain),
                    Proposal::Split(s, d) => {
                        let at = Point::new(ps[s][0], ps[s][1]);
                        match stale_split
                            .iter_mut()
                            .find(|(q, _)| (*q - at).norm() <= STALE_SPLIT_M)
                        {
                            Some((_, g)) => g[d] = Some(gain),
                            None => {
                                let mut g = [None; SPLITS.len()];
                                g[d] = Some(gain);
                                stale_split.push((at, g));
                            }
                        }
                    }
                }
                ranked.push((trial, score));
            }
            next += batch;
            // The best first, ties in the proposals' order.
            ranked.sort_by(|a, b| a.1.total_cmp(&b.1));
        }
        // The best `RANKED` fitted fully and tested in their order, the first that passes
        // taken: a fixed `ACCEPT_BATCH` at a time over the cores (each fit and test is a
        // pure function of its trial, so the one taken does not depend on the thread
        // count). The round that adds nothing tests all of them.
        let top: Vec<Params> = ranked.into_iter().take(RANKED).map(|r| r.0).collect();
        let passes = |trial: &Params| -> Option<(Params, f64)> {
            let (fitted, v) = fit(&obs, trial.clone(), 60);
            let inside = fitted
                .iter()
                .all(|p| region.contains(Point::new(p[0], p[1])));
            (inside && 2.0 * (cur - v) > cfg.min_lr && significant(&obs, &fitted, cfg.min_z))
                .then_some((fitted, v))
        };
        let accepted = top
            .chunks(ACCEPT_BATCH)
            .find_map(|batch| par::map(batch, 1, passes).into_iter().flatten().next());
        let Some((fitted, v)) = accepted else { break };
        ps = fitted;
        cur = v;
    }
    if ps.is_empty() {
        return Vec::new();
    }
    let (ps, _) = polish(&obs, ps, cur, RANK_REACH_RANGES * reach);
    let (ps, cur) = fit(&obs, ps, 60);
    let (ps, cur) = drop_unneeded(&obs, ps, cur, cfg.min_lr);
    let (ps, mirrors) = mirrored(&obs, &region, ps, cur);
    let mut found = sources_of(&obs, &ps);
    for (f, m) in found.iter_mut().zip(mirrors) {
        if let Some((at, worse)) = m {
            // Two modes, weights `1 - w` and `w`: the mixture's variance adds `w (1 - w) d^2`
            // per axis to the main mode's.
            let w = 1.0 / (1.0 + worse.exp());
            let spread = w * (1.0 - w);
            let d = [at.x - f.position[0], at.y - f.position[1]];
            for (sd, d) in f.position_sd.iter_mut().zip(d) {
                *sd = (*sd * *sd + spread * d * d).sqrt();
            }
        }
    }
    found
}

/// Drops, one at a time, each source that the others, refitted without it, explain within
/// the test it passed when it was added (twice the NLL's rise below `min_lr`), the one
/// costing least first. Sources are added one at a time and moved later: a source added to
/// make up for another one's wrong place is not needed once the polish has moved that one
/// (close_pair seed 3: an 11.9 cps source 1.5 m from a 300 cps one, the pair fitted 3 nats
/// better than the one alone).
pub(crate) fn drop_unneeded(
    obs: &[Obs],
    mut ps: Params,
    mut cur: f64,
    min_lr: f64,
) -> (Params, f64) {
    while ps.len() > 1 {
        let indices: Vec<usize> = (0..ps.len()).collect();
        let without_each = par::map(&indices, 1, |&s| fit(obs, without(&ps, s), 60));
        let Some((t, v)) = without_each
            .into_iter()
            .filter(|(_, v)| v.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            break;
        };
        if 2.0 * (v - cur) >= min_lr {
            break;
        }
        ps = t;
        cur = v;
    }
    (ps, cur)
}

/// Records within this of a source show where it was seen from, for [`mirrored`], metres.
const MIRROR_REACH_M: f64 = 15.0;

/// A track this much longer than wide (the ratio of its weighted spread along and across,
/// as variances) is a line that a source cannot be told to lie left or right of.
const MIRROR_LINE_RATIO: f64 = 20.0;

/// A mirror image fitting worse than the source by at least this, nats, is no second mode
/// (its weight below `e^-20`).
const MIRROR_NATS: f64 = 20.0;

/// Each source seen from one straight track alone (the records within [`MIRROR_REACH_M`],
/// weighted by their exposure to it, spread along a line) fits nearly as well at its mirror
/// image across that line: a single pass cannot tell the two sides apart, and the Fisher
/// information at either describes that mode alone (long_strip seed 3 at 300 s: a 600 cps
/// source fitted 15 m off on the far side of a lane at a claimed 0.8 m, its mirror image, the
/// truth, 4 nats worse). The source is fitted again from its image, the others held: where
/// that fits better by a nat, the source moves there (and all are fitted again); where it
/// fits worse by less than [`MIRROR_NATS`], the image is a second mode, returned with how
/// much worse it fits, for the position's standard deviation. Returns the sources and, per
/// source, its second mode if any.
pub(crate) fn mirrored(
    obs: &[Obs],
    region: &ConvexPolygon,
    mut ps: Params,
    mut cur: f64,
) -> (Params, Vec<Option<(Point, f64)>>) {
    let mut modes = vec![None; ps.len()];
    for s in 0..ps.len() {
        let x = Point::new(ps[s][0], ps[s][1]);
        // Where the source was seen from: the records' midpoints, weighted by exposure.
        let (mut w, mut c) = (0.0, nalgebra::Vector2::zeros());
        let mut near = Vec::new();
        for o in obs {
            if distance_to_segment(x, o.path.p0, o.path.p1) <= MIRROR_REACH_M {
                let m = nalgebra::Vector2::new(
                    0.5 * (o.path.p0.x + o.path.p1.x),
                    0.5 * (o.path.p0.y + o.path.p1.y),
                );
                let e = o.exposure(x);
                w += e;
                c += m * e;
                near.push((m, e));
            }
        }
        if w.is_nan() || w <= 0.0 {
            continue;
        }
        c /= w;
        let mut cov = nalgebra::Matrix2::zeros();
        for (m, e) in &near {
            let d = m - c;
            cov += d * d.transpose() * (*e / w);
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let (big, small) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
            (0, 1)
        } else {
            (1, 0)
        };
        let line = eig.eigenvalues[big] > MIRROR_LINE_RATIO * eig.eigenvalues[small].max(0.0);
        if !line {
            continue;
        }
        let across = eig.eigenvectors.column(small).into_owned();
        let offset = (x.coords - c).dot(&across);
        let image = Point::from(x.coords - across * (2.0 * offset));
        if (image - x).norm() < 2.0 || !region.contains(image) {
            continue;
        }
        let others = without(&ps, s);
        let base = base_counts(obs, &others);
        let here = nll_on(obs, Some(&base), &vec![ps[s]]);
        let (t, there) = fit_beside(obs, &base, vec![[image.x, image.y, ps[s][2]]], 60);
        let at = Point::new(t[0][0], t[0][1]);
        if !(there.is_finite() && region.contains(at)) || (at - x).norm() < 2.0 {
            continue;
        }
        if there < here - 1.0 {
            let mut trial = ps.clone();
            trial[s] = t[0];
            let (fitted, v) = fit(obs, trial, 60);
            if v < cur {
                ps = fitted;
                cur = v;
                modes[s] = Some((x, here - there));
            }
        } else if there - here < MIRROR_NATS {
            modes[s] = Some((at, there - here));
        }
    }
    (ps, modes)
}

/// Records farther than this from every seed take no part in [`refine`]: a source's
/// Fisher information falls as the sixth power of the distance.
const REFINE_REACH_M: f64 = 20.0;

/// The point-source fit of the sources `seeds` (`(position, activity)`) to `records`, with
/// no search and no test: the seeds are fitted jointly from where they are (the likelihood
/// of [`locate_seeded`], without its polish: a seed must start near its maximum, as a
/// robot's map's clusters of cells do), over the records within 20 m of a seed. For a live
/// picture of sources found elsewhere, at a fraction of a search's cost. A seed whose fit
/// leaves `region` or does not converge to a finite activity is left out.
pub fn refine<'a>(
    records: impl IntoIterator<Item = &'a Record>,
    seeds: &[(Point, f64)],
    region: &ConvexPolygon,
) -> Vec<FoundSource> {
    let seeds: Vec<(Point, f64)> = seeds
        .iter()
        .filter(|(p, a)| p.x.is_finite() && p.y.is_finite() && a.is_finite() && *a > 0.0)
        .copied()
        .collect();
    let obs: Vec<Obs> = records
        .into_iter()
        .map(Obs::from)
        .filter(|o| {
            seeds
                .iter()
                .any(|(p, _)| distance_to_segment(*p, o.path.p0, o.path.p1) <= REFINE_REACH_M)
        })
        .collect();
    if obs.is_empty() || seeds.is_empty() {
        return Vec::new();
    }
    let ps: Params = seeds.iter().map(|(p, a)| [p.x, p.y, a.ln()]).collect();
    let (ps, _) = fit(&obs, ps, 60);
    sources_of(&obs, &ps)
        .into_iter()
        .filter(|f| {
            f.activity.is_finite() && region.contains(Point::new(f.position[0], f.position[1]))
        })
        .collect()
}

/// The sources `ps` with their standard deviations from the Fisher information.
fn sources_of(obs: &[Obs], ps: &Params) -> Vec<FoundSource> {
    let (_, f) = fisher(obs, ps);
    let cov = f.clone().try_inverse();
    ps.iter()
        .enumerate()
        .map(|(s, p)| {
            let sd = |i: usize| {
                cov.as_ref()
                    .map_or(f64::NAN, |c| c[(3 * s + i, 3 * s + i)].max(0.0).sqrt())
            };
            let a = p[2].exp();
            FoundSource {
                position: [p[0], p[1]],
                activity: a,
                position_sd: [sd(0), sd(1)],
                activity_sd: a * sd(2),
            }
        })
        .collect()
}

/// Records farther than this from a source do not take part in [`diffuse`]'s comparison.
const DIFFUSE_REACH_M: f64 = 15.0;

/// How much better, nats, the square must explain the records for [`diffuse`]: seen only
/// from afar, a point and a square are alike, and a real source must not be lost to noise.
const DIFFUSE_MARGIN: f64 = 1.0;

/// Sub-points per side of the square [`diffuse`] spreads a source over.
const DIFFUSE_NODES: usize = 8;

/// The best activity of one source whose records expect `o` besides it and `e` per unit of
/// it, with counts `k` (Newton on the one-dimensional Poisson likelihood, from the moment
/// estimate), and the log-likelihood there (up to a constant).
fn profile(near: &[(f64, f64, f64)]) -> (f64, f64) {
    let (mut num, mut den) = (0.0, 0.0);
    for &(k, o, e) in near {
        num += k - o;
        den += e;
    }
    let mut a = if den > 0.0 {
        (num / den).max(1e-3)
    } else {
        1e-3
    };
    for _ in 0..30 {
        let (mut g, mut h) = (0.0, 0.0);
        for &(k, o, e) in near {
            let mu = (o + a * e).max(1e-300);
            g += e * (k / mu - 1.0);
            h += k * e * e / (mu * mu);
        }
        if h <= 0.0 {
            break;
        }
        let next = (a + g / h).max(0.1 * a).max(1e-6);
        let done = (next - a).abs() <= 1e-10 * a.max(1e-6);
        a = next;
        if done {
            break;
        }
    }
    let ll = near
        .iter()
        .map(|&(k, o, e)| {
            let mu = (o + a * e).max(1e-300);
            k * mu.ln() - mu
        })
        .sum();
    (a, ll)
}

/// For each of `found` (fitted to `map`'s records), whether the same activity spread evenly
/// over a square of side `side_m` centred on it explains the records within 15 m better than
/// the point does, by 2 nats (each with its own best activity, the other sources held): a
/// stretch of contaminated ground that the fit took for a point. A point source seen from a
/// metre or two is far better explained as a point (hundreds of nats for a 400 cps source).
///
/// Not part of the source finding: seen only from lanes metres away, a real source can pass
/// for a square by more than the margin (patch_and_source's 300 cps source, lawnmower seed
/// 1), and losing a source is worse than a false one on contaminated ground.
pub fn diffuse(map: &Map, found: &[FoundSource], side_m: f64) -> Vec<bool> {
    let obs: Vec<Obs> = map.records().map(Obs::from).collect();
    let at = |f: &FoundSource| Point::new(f.position[0], f.position[1]);
    found
        .iter()
        .enumerate()
        .map(|(s, f)| {
            let c = at(f);
            let mut point = Vec::new();
            let mut square = Vec::new();
            for o in &obs {
                if radsurf_math::exposure::distance_to_segment(c, o.path.p0, o.path.p1)
                    > DIFFUSE_REACH_M
                {
                    continue;
                }
                let others: f64 = found
                    .iter()
                    .enumerate()
                    .filter(|&(t, _)| t != s)
                    .map(|(_, g)| g.activity * o.exposure(at(g)))
                    .sum();
                let offset = o.background + others;
                point.push((o.k, offset, o.exposure(c)));
                let step = side_m / DIFFUSE_NODES as f64;
                let mut e = 0.0;
                for a in 0..DIFFUSE_NODES {
                    for b in 0..DIFFUSE_NODES {
                        let q = Point::new(
                            c.x - 0.5 * side_m + (a as f64 + 0.5) * step,
                            c.y - 0.5 * side_m + (b as f64 + 0.5) * step,
                        );
                        e += o.exposure(q);
                    }
                }
                square.push((o.k, offset, e / (DIFFUSE_NODES * DIFFUSE_NODES) as f64));
            }
            if point.is_empty() {
                return false;
            }
            profile(&square).1 > profile(&point).1 + DIFFUSE_MARGIN
        })
        .collect()
}

/// How well found sources match the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Score {
    /// True sources.
    #[serde(rename = "true")]
    pub truth: usize,
    /// Sources found.
    pub found: usize,
    /// Found sources matched to a true one within the radius.
    pub matched: usize,
    /// `matched / found` (1 when nothing was found).
    pub precision: f64,
    /// `matched / truth` (1 when there is nothing to find).
    pub recall: f64,
    /// Mean distance of matched pairs, metres (NaN when none matched).
    pub mean_position_error_m: f64,
    /// Mean `|found - true| / true` activity of matched pairs, percent.
    pub mean_activity_error_pct: f64,
}

/// Matches found to true sources greedily by distance within `radius` metres.
pub fn score(found: &[FoundSource], truth: &[(Point, f64)], radius: f64) -> Score {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, f) in found.iter().enumerate() {
        for (j, t) in truth.iter().enumerate() {
            let d = (Point::new(f.position[0], f.position[1]) - t.0).norm();
            if d <= radius {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_f, mut used_t) = (vec![false; found.len()], vec![false; truth.len()]);
    let (mut n, mut pos, mut act) = (0usize, 0.0, 0.0);
    for (d, i, j) in pairs {
        if used_f[i] || used_t[j] {
            continue;
        }
        used_f[i] = true;
        used_t[j] = true;
        n += 1;
        pos += d;
        act += (found[i].activity - truth[j].1).abs() / truth[j].1 * 100.0;
    }
    Score {
        truth: truth.len(),
        found: found.len(),
        matched: n,
        precision: if found.is_empty() {
            1.0
        } else {
            n as f64 / found.len() as f64
        },
        recall: if truth.is_empty() {
            1.0
        } else {
            n as f64 / truth.len() as f64
        },
        mean_position_error_m: if n == 0 { f64::NAN } else { pos / n as f64 },
        mean_activity_error_pct: if n == 0 { f64::NAN } else { act / n as f64 },
    }
}
