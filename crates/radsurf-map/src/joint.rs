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
//! **Blocks and points.** Beyond the first stage the unknowns also include blocks (4 m
//! squares of uniform activity, (module `blocks`)) and the found point sources are each tested
//! against the cells and blocks that would take their counts (module `prune`), a group of
//! points close together also against one rectangle of uniform activity fitted in their
//! place (module `patch`); see [`Reconstruction::solve_then`].
//!
//! **Uncertainty.** For each cell, the one-dimensional posterior of `a_j` given the others
//! at their estimates, under the flat prior on `[0, alpha_max]` (see [`cell_posterior`] for
//! why not the sparsity prior): the cell's data log-likelihood as a single offset Poisson
//! term matched to the exact sum's first three derivatives at the estimate, integrated on
//! nodes uniform in `ln(a + eps)`. From it: the mean, the upper 95% bound, `P(a_j > L)` and
//! the entropy. This ignores the correlation between neighbouring cells: where the records
//! cannot tell two cells apart (a weak source far from a lane and a weaker one on it), the
//! marginal posteriors are wider than these conditional ones, and ground can be called
//! cleared that a closer pass would not clear.

use crate::field::ActivityField;
use crate::record::Record;
use radsurf_math::exposure::{distance_to_segment, segment_exposure, ExposureRow};
use radsurf_math::grid::Grid;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Calibration, Point};
use thiserror::Error;

mod blocks;
mod patch;
mod prune;

/// Why a reconstruction cannot be set up.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum JointError {
    /// A parameter is not a finite positive number.
    #[error("joint map: `{0}` must be a finite number > 0, got {1}")]
    Parameter(&'static str, f64),
    /// A parameter is not a finite number of zero or more.
    #[error("joint map: `{0}` must be a finite number >= 0, got {1}")]
    NonNegative(&'static str, f64),
    /// A record carries a calibration the model cannot use (its expected background is not
    /// positive, so a count of zero would have no finite likelihood).
    #[error("joint map: record {0:?} has no positive background (background {1} cps over {2} s)")]
    Background((u32, u64), f64, f64),
}

/// A point source held in the forward model, with its expected counts per record.
type HeldPoint = (KnownSource, Vec<f64>);

/// A group of held points (their indices) and the unknown of the patch fitted in their
/// place (module `patch`).
type Patch = (Vec<usize>, usize);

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
    /// The prior's spike at zero, nats: what any activity at all costs a cell, on top of
    /// the `nu` term (the prior odds of a cell holding activity are `e^-spike`). Without it
    /// the penalty's slope at zero, `nu / eps`, is all a cell's noise must beat, and a
    /// well-measured cell of empty ground beats it often: of 6 000 cells of the weak_strong
    /// triangle, 112 held 1-5 cps specks, 70 cps of phantom activity whose count rates were
    /// most of the map's count-rate error. The look-elsewhere effect sets the size: a cell's
    /// best noise gain is about half a chi-square(1), which exceeds 8 nats once in 16 000.
    pub spike: f64,
    /// Upper end of the prior's interval (the scenario's `alpha_max`), cps at 1 m.
    pub alpha_max: f64,
    /// At most this many sweeps over the cells.
    pub max_sweeps: usize,
    /// Stop when a sweep changes the activities by less than this fraction of their total
    /// (or of `eps`, if larger).
    pub tolerance: f64,
    /// Side of the blocks of uniform activity beside the cells, metres (0: none). Each block
    /// of the grid's cells (aligned to the grid) is one more unknown: one activity spread
    /// evenly over its cells, under the same prior as a cell's. Contaminated ground is then a
    /// few blocks rather than hundreds of cells that each pay the prior, which would gather
    /// it into a few strong cells (see the module `blocks`).
    pub block_m: f64,
}

impl JointConfig {
    /// What the sparsity prior charges one cell holding `x > 0` cps at 1 m, nats.
    pub fn prior_cost(&self, x: f64) -> f64 {
        prior_cost(x, self.nu, self.eps, self.spike)
    }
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
            nu: 4.0,
            eps: 1.0,
            spike: 8.0,
            alpha_max,
            max_sweeps: 60,
            tolerance: 1e-4,
            block_m: 4.0,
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
        if !(self.spike.is_finite() && self.spike >= 0.0) {
            return Err(JointError::NonNegative("spike", self.spike));
        }
        if !(self.block_m.is_finite() && self.block_m >= 0.0) {
            return Err(JointError::NonNegative("block_m", self.block_m));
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
    /// Point sources held fixed in the forward model (position, activity, its standard
    /// deviation): the cells explain what they leave (see [`Reconstruction::solve_then`]).
    sources: Vec<KnownSource>,
    /// Per record (in the order solved): its expected counts under the solution.
    expected: Vec<f64>,
    /// Every unknown's activity, the cells' then the blocks' (where the second stage's
    /// pruning starts from).
    unknowns: Vec<f64>,
}

/// What a change alarm makes the canonical solve forget ([`crate::change`]): the records
/// that started before `before_s` lose their weight for the cells within `radius_m` of
/// `center`, and hold those cells' old activity `frozen` fixed in their expected counts.
/// With `newer`, the other way round: the records from `before_s` on (how the old world's
/// activity there is estimated, from the older records alone).
#[derive(Debug, Clone, PartialEq)]
pub struct Forget {
    /// The change's time: records that started before it (or, with `newer`, from it on),
    /// simulated seconds.
    pub before_s: f64,
    /// The records from `before_s` on are the forgotten ones.
    pub newer: bool,
    /// Where the change is, metres.
    pub center: Point,
    /// Cells this close to it, metres.
    pub radius_m: f64,
    /// The old world's activity of those cells, `(grid index, activity)` (the map's before
    /// the forgetting).
    pub frozen: Vec<(usize, f64)>,
}

impl Forget {
    /// Whether record `r` is on the forgotten side of the change.
    fn older(&self, r: &Record) -> bool {
        (r.t0 < self.before_s) != self.newer
    }

    /// Whether point `q` lies in the forgotten disc.
    fn covers(&self, q: Point) -> bool {
        (q - self.center).norm() <= self.radius_m
    }
}

/// Takes the forgotten entries out of the columns: for every forget, the entries of its
/// cells (within its disc) of records older than it leave the column, and the frozen
/// activity of those cells goes into those records' `base`.
fn forget_columns(
    records: &[Record],
    grid: &Grid,
    cells: &[usize],
    cols: &mut Columns,
    base: &mut [f64],
    forget: &[Forget],
) {
    if forget.is_empty() {
        return;
    }
    let frozen: Vec<std::collections::BTreeMap<usize, f64>> = forget
        .iter()
        .map(|f| f.frozen.iter().copied().collect())
        .collect();
    let mut start = Vec::with_capacity(cols.start.len());
    let (mut out, nx) = (0usize, grid.nx());
    for (j, &g) in cells.iter().enumerate() {
        start.push(out);
        let q = grid.center(g % nx, g / nx);
        let hits: Vec<usize> = (0..forget.len()).filter(|&f| forget[f].covers(q)).collect();
        for e in cols.start[j]..cols.start[j + 1] {
            let r = cols.rows[e] as usize;
            let mut keep = true;
            for &f in &hits {
                if forget[f].older(&records[r]) {
                    keep = false;
                    base[r] += f64::from(cols.vals[e]) * frozen[f].get(&g).copied().unwrap_or(0.0);
                    break;
                }
            }
            if keep {
                cols.rows[out] = cols.rows[e];
                cols.vals[out] = cols.vals[e];
                out += 1;
            }
        }
    }
    start.push(out);
    cols.rows.truncate(out);
    cols.vals.truncate(out);
    cols.start = start;
}

/// A point source the forward model holds fixed beside the cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownSource {
    /// Position, metres.
    pub position: Point,
    /// Activity, cps at 1 m.
    pub activity: f64,
    /// Standard deviation of the activity.
    pub activity_sd: f64,
}

/// The model matrix by cell: for each unknown, `(record, A_rj)` in record order.
struct Columns {
    /// Start of each unknown's entries in `rows`/`vals`, plus one end.
    start: Vec<usize>,
    /// Record index of each entry.
    rows: Vec<u32>,
    /// `A_rj` of each entry (`f32`, as the tracker's: the model's own accuracy is coarser,
    /// and a sweep reads every entry: a third less memory to stream).
    vals: Vec<f32>,
}

/// One record's detector path, as a model row needs it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DetectorPath {
    /// Start of the segment.
    pub(crate) p0: Point,
    /// End of the segment.
    pub(crate) p1: Point,
    /// Duration, seconds.
    pub(crate) dt: f64,
    /// The detector's sensitivity.
    pub(crate) chi: f64,
    /// Height above the ground, metres.
    pub(crate) standoff: f64,
}

impl From<&Record> for DetectorPath {
    fn from(r: &Record) -> Self {
        Self {
            p0: Point::new(r.p0[0], r.p0[1]),
            p1: Point::new(r.p1[0], r.p1[1]),
            dt: r.duration(),
            chi: r.chi,
            standoff: r.standoff_m,
        }
    }
}

/// Path `o`'s row of the model: every cell of `region` whose centre is within `reach` of
/// its segment, in the grid's span order, with the exposure `chi * segment_exposure` as an
/// `f32` (positive and finite entries only). The row's shortcut ([`ExposureRow`]) gives the
/// per-point functions' bits wherever it is clear of the reach and of an `f32` rounding
/// boundary by far more than its error (1e-14), and defers to them elsewhere: the same row,
/// to the bit, at a fraction of the cost.
pub(crate) fn model_row(
    grid: &Grid,
    region: &ConvexPolygon,
    reach: f64,
    o: &DetectorPath,
) -> Vec<(u32, f32)> {
    let c = Point::new(0.5 * (o.p0.x + o.p1.x), 0.5 * (o.p0.y + o.p1.y));
    let half = 0.5 * (o.p1 - o.p0).norm();
    let nx = grid.nx();
    let mut row = Vec::new();
    let exact = |q: Point| {
        (distance_to_segment(q, o.p0, o.p1) <= reach)
            .then(|| (o.chi * segment_exposure(q, o.p0, o.p1, o.dt, o.standoff)) as f32)
    };
    let fast = ExposureRow::new(o.p0, o.p1, o.dt, o.standoff);
    let reach2 = reach * reach;
    grid.for_each_span(region, Some((c, reach + half)), |j, cols| {
        for i in cols {
            let q = grid.center(i, j);
            let v = match &fast {
                Some(f) => {
                    let (d2, exposure) = f.distance2_exposure(q);
                    if (d2 - reach2).abs() <= 1e-9 * reach2 {
                        exact(q)
                    } else if d2 > reach2 {
                        None
                    } else {
                        let e = o.chi * exposure;
                        let (lo, hi) = ((e * (1.0 - 1e-12)) as f32, (e * (1.0 + 1e-12)) as f32);
                        if lo == hi {
                            Some(lo)
                        } else {
                            exact(q)
                        }
                    }
                }
                None => exact(q),
            };
            if let Some(v) = v.filter(|v| *v > 0.0 && v.is_finite()) {
                row.push(((j * nx + i) as u32, v));
            }
        }
    });
    row
}

fn build(
    records: &[Record],
    grid: &Grid,
    region: &ConvexPolygon,
    reach: f64,
) -> (Vec<usize>, Columns) {
    // First each record's row (the region's cells within reach, in the grid's span order,
    // with their exposures), over the cores; then the rows scattered into columns, so that
    // records stay in their canonical order within a cell. Each entry is computed as one
    // record alone would, so the bits do not depend on the thread count.
    let total = grid.nx() * grid.ny();
    let rows_of: Vec<Vec<(u32, f32)>> = crate::par::map(records, 64, |r| {
        model_row(grid, region, reach, &DetectorPath::from(r))
    });
    let mut count = vec![0usize; total + 1];
    for row in &rows_of {
        for &(g, _) in row {
            count[g as usize + 1] += 1;
        }
    }
    for g in 0..total {
        count[g + 1] += count[g];
    }
    let n = count[total];
    let mut rows = vec![0u32; n];
    let mut vals = vec![0.0f32; n];
    let mut fill = count.clone();
    for (ri, row) in rows_of.into_iter().enumerate() {
        for (g, a) in row {
            let at = &mut fill[g as usize];
            rows[*at] = ri as u32;
            vals[*at] = a;
            *at += 1;
        }
    }
    let mut cells = Vec::new();
    let mut start = Vec::new();
    for g in 0..total {
        if count[g + 1] > count[g] {
            cells.push(g);
            start.push(count[g]);
        }
    }
    start.push(rows.len());
    (cells, Columns { start, rows, vals })
}

/// One unknown's column of the model matrix: its entries `(record, A_rj)` in record order.
pub(crate) trait Column: Copy {
    /// Calls `f` with each entry's record index and value, in order.
    fn each(self, f: impl FnMut(usize, f64));
}

impl<V: Copy + Into<f64>> Column for (&[u32], &[V]) {
    #[inline]
    fn each(self, mut f: impl FnMut(usize, f64)) {
        for (&r, &v) in self.0.iter().zip(self.1) {
            f(r as usize, v.into());
        }
    }
}

/// Data term of one cell: `sum_r k_r ln(o_r + A a) - A a` as (gradient, curvature) at `a`,
/// with `o_r = mu_r - A a_now`.
#[inline]
fn derivatives(col: impl Column, mu: &[f64], k: &[f64], a_now: f64, a: f64) -> (f64, f64) {
    let (mut g, mut h) = (0.0, 0.0);
    col.each(|r, v| {
        let m = mu[r] + v * (a - a_now);
        let kr = k[r];
        let q = kr / m;
        g += v * (q - 1.0);
        h += v * v * q / m;
    });
    (g, h)
}

/// The score statistic `g^2 / h` of one unknown's data term at its value `a` (0 where the
/// gradient is not positive): how strongly the records ask it for more activity.
fn score_at(col: impl Column, mu: &[f64], k: &[f64], a: f64) -> f64 {
    let (g, h) = derivatives(col, mu, k, a, a);
    if g > 0.0 && h > 0.0 {
        g * g / h
    } else {
        0.0
    }
}

/// Data term of one cell at its estimate `a` (others fixed): gradient, curvature and third
/// derivative, `(sum A (k/m - 1), sum A^2 k / m^2, 2 sum A^3 k / m^3)`.
pub(crate) fn derivatives3(col: impl Column, mu: &[f64], k: &[f64]) -> (f64, f64, f64) {
    let (mut g, mut h, mut t) = (0.0, 0.0, 0.0);
    col.each(|r, v| {
        let m = mu[r];
        let q = k[r] / m;
        g += v * (q - 1.0);
        let c = v * v * q / m;
        h += c;
        t += 2.0 * c * v / m;
    });
    (g, h, t)
}

/// Gradient alone of one cell's data term at zero: `sum_r A (k_r / o_r) - s`, with
/// `o_r = mu_r - A a_now` and `s` the column's exposure.
#[inline]
fn gradient_at_zero(col: impl Column, mu: &[f64], k: &[f64], a_now: f64, s: f64) -> f64 {
    let mut g = 0.0;
    col.each(|r, v| {
        let kr = k[r];
        if kr > 0.0 {
            g += v * kr / (mu[r] - v * a_now);
        }
    });
    g - s
}

/// `ell(c) - ell(0)` of one cell's data term, exactly.
#[inline]
fn data_gain(col: impl Column, mu: &[f64], k: &[f64], a_now: f64, c: f64) -> f64 {
    let mut s = 0.0;
    col.each(|r, v| {
        let o = mu[r] - v * a_now;
        let kr = k[r];
        if kr > 0.0 {
            s += kr * (v * c / o).ln_1p();
        }
        s -= v * c;
    });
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
        Self::stages(
            records,
            grid,
            region,
            cfg,
            detection_limit,
            &[],
            None::<fn(&ActivityField) -> Vec<KnownSource>>,
        )
    }

    /// The canonical solve in two stages: the cells alone as [`solve`](Self::solve), then
    /// `find` names point sources from that map (the source fit, started from its peaks),
    /// and the cells are solved again, from the same fixed start, with those sources held
    /// in the forward model at their exact positions (the records' exposure to each, no
    /// reach). A grid cannot hold a point source between cell centres (a source on a cell
    /// corner read as one cell overstates the count rate above that cell threefold), nor its
    /// counts beyond the reach; the sources can. The cells then hold what the sources do not
    /// explain: areas, sources too weak to fit, noise.
    ///
    /// From the second stage on, blocks of uniform activity stand beside the cells
    /// ((module `blocks`): contaminated ground is a few blocks, not a few strong cells), and each
    /// named source is tried without, its counts left to the cells and blocks around it,
    /// starting from their map without any source (module `prune`): the fit explains a strip of
    /// road as a row of points, which go where the blocks explain the records better. With
    /// no sources named (or none kept), the cells and blocks without sources are the result.
    pub fn solve_then(
        records: &[Record],
        grid: &Grid,
        region: &ConvexPolygon,
        cfg: &JointConfig,
        detection_limit: f64,
        find: impl FnOnce(&ActivityField) -> Vec<KnownSource>,
    ) -> Result<Self, JointError> {
        Self::solve_forgetting(records, grid, region, cfg, detection_limit, &[], find)
    }

    /// [`solve_then`](Self::solve_then) with what change alarms forget taken out of the
    /// model: a forgotten record's entries for the cells of a [`Forget`]'s disc leave their
    /// columns and its expected counts hold those cells' frozen old activity instead; a point
    /// source of the second stage inside a disc is seen only by the records newer than it.
    pub fn solve_forgetting(
        records: &[Record],
        grid: &Grid,
        region: &ConvexPolygon,
        cfg: &JointConfig,
        detection_limit: f64,
        forget: &[Forget],
        find: impl FnOnce(&ActivityField) -> Vec<KnownSource>,
    ) -> Result<Self, JointError> {
        Self::stages(
            records,
            grid,
            region,
            cfg,
            detection_limit,
            forget,
            Some(find),
        )
    }

    /// The stages: the cells alone; with `find`, then the cells and blocks (module `blocks`),
    /// and with the sources `find` names from the first, the cells and blocks again with
    /// those held, each tried without (module `prune`) from the blocks' map.
    fn stages(
        records: &[Record],
        grid: &Grid,
        region: &ConvexPolygon,
        cfg: &JointConfig,
        detection_limit: f64,
        forget: &[Forget],
        find: Option<impl FnOnce(&ActivityField) -> Vec<KnownSource>>,
    ) -> Result<Self, JointError> {
        cfg.validate()?;
        if !(detection_limit.is_finite() && detection_limit > 0.0) {
            return Err(JointError::Parameter("detection_limit", detection_limit));
        }
        let base = records
            .iter()
            .map(expected_background)
            .collect::<Result<Vec<f64>, _>>()?;
        let k: Vec<f64> = records.iter().map(|r| r.counts as f64).collect();
        let (cells, mut cols) = build(records, grid, region, cfg.reach_m);
        let mut base = base;
        forget_columns(records, grid, &cells, &mut cols, &mut base, forget);
        // Blocks of `block_m` on four grids shifted by half a block: ground contaminated
        // over a block's width is one row of blocks wherever it lies. (A second scale of
        // half that was tried: it held a point source between lanes as a small block, and
        // patch_and_source's patch as points.)
        let mut blocks = Vec::new();
        let side = blocks::side_cells(cfg.block_m, grid.cell());
        let h = side / 2;
        for offset in [(0, 0), (h, 0), (0, h), (h, h)] {
            blocks.extend(blocks::add(
                grid,
                &cells,
                &mut cols,
                side,
                offset,
                records.len(),
            ));
        }
        // A solve of the cells and `blocks` with no point held, its per-cell posteriors
        // computed if `summarise` (the result), not for a stage on the way.
        let unheld = |blocks: &[Vec<usize>], summarise: bool| {
            Self::solve_cells(
                records,
                grid,
                cfg,
                detection_limit,
                &k,
                base.clone(),
                (cells.clone(), &cols, blocks),
                (Vec::new(), &[]),
                &[],
                summarise,
            )
        };
        // The cells alone: the point fit's seeds. A block can hold a point source seen
        // only from lanes metres away nearly as well as a cell (and does, visited first):
        // the seeds come from the cells.
        let Some(find) = find else {
            return Ok(unheld(&[], true));
        };
        // The cells and blocks, no point held: the map where the fit names nothing, and
        // where its points are tried without from. It needs neither the cells alone nor the
        // fit: on a second thread meanwhile (the same bits as in turn: each solve is a pure
        // function of its inputs).
        let (sources, mut ground) = std::thread::scope(|scope| {
            let ground = scope.spawn(|| unheld(&blocks, false));
            let first = unheld(&[], false);
            let sources: Vec<KnownSource> = find(&first.field())
                .into_iter()
                .filter(|s| {
                    s.position.x.is_finite()
                        && s.position.y.is_finite()
                        && s.activity.is_finite()
                        && s.activity > 0.0
                })
                .collect();
            drop(first);
            let ground = ground
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            (sources, ground)
        });
        if sources.is_empty() {
            ground.summarise(&cols, &k, detection_limit);
            return Ok(ground);
        }
        let mut start = std::mem::take(&mut ground.unknowns);
        drop(ground);
        // Each source's expected counts per record, added to the records' base.
        let mut points: Vec<(KnownSource, Vec<f64>)> = sources
            .into_iter()
            .map(|s| (s, vec![0.0; records.len()]))
            .collect();
        for (ri, (b, r)) in base.iter_mut().zip(records).enumerate() {
            let (p0, p1) = (Point::new(r.p0[0], r.p0[1]), Point::new(r.p1[0], r.p1[1]));
            for (s, counts) in &mut points {
                // A record older than a change whose disc holds the source saw the old world
                // there (its frozen activity), not this source.
                if forget.iter().any(|f| f.older(r) && f.covers(s.position)) {
                    continue;
                }
                let c = s.activity
                    * r.chi
                    * segment_exposure(s.position, p0, p1, r.duration(), r.standoff_m);
                counts[ri] = c;
                *b += c;
            }
        }
        // Each group of points close together gets a rectangle of uniform activity fitted
        // in their place (module `patch`), one more block, tried instead of them.
        let mut unknown_of = vec![usize::MAX; grid.nx() * grid.ny()];
        for (u, &g) in cells.iter().enumerate() {
            unknown_of[g] = u;
        }
        let mut patches = Vec::new();
        for group in prune::groups(&points).into_iter().filter(|g| g.len() > 1) {
            let mut offset = base.clone();
            for &p in &group {
                for (o, c) in offset.iter_mut().zip(&points[p].1) {
                    *o -= c;
                }
            }
            let at: Vec<Point> = group.iter().map(|&p| points[p].0.position).collect();
            if let Some(m) = patch::fit(grid, &unknown_of, &cols, &k, &offset, &at) {
                blocks::push(&mut cols, &m, records.len());
                patches.push((group, cells.len() + blocks.len()));
                blocks.push(m);
            }
        }
        start.resize(cells.len() + blocks.len(), 0.0);
        Ok(Self::solve_cells(
            records,
            grid,
            cfg,
            detection_limit,
            &k,
            base,
            (cells, &cols, &blocks),
            (points, &patches),
            &start,
            true,
        ))
    }

    /// The cells' solve over the model `cols` of unknowns `cells` and then `blocks` (each a
    /// list of cells, (module `blocks`)), each record expecting `base` counts besides the unknowns'
    /// (its background, and any known sources'). `points` are the known sources in `base`,
    /// each with its expected counts per record: after the solve, each is tried without
    /// ([`Solver::prune`]), and the ones the cells and blocks explain better go.
    #[allow(clippy::too_many_arguments)]
    fn solve_cells(
        records: &[Record],
        grid: &Grid,
        cfg: &JointConfig,
        detection_limit: f64,
        k: &[f64],
        base: Vec<f64>,
        (cells, cols, blocks): (Vec<usize>, &Columns, &[Vec<usize>]),
        (points, patches): (Vec<HeldPoint>, &[Patch]),
        start: &[f64],
        summarise: bool,
    ) -> Self {
        let n_cells = cells.len();
        let n = n_cells + blocks.len();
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
        let score: Vec<f64> = (0..n).map(|j| score_at(col(j), &mu, k, 0.0)).collect();
        // Blocks first: in the first sweeps, without the prior, whatever is visited first
        // takes the counts, and spread ground taken by cells stays a few strong cells (the
        // prior then makes each cell's choice sticky). A block that took a point source's
        // counts loses them to the cell under it as the sweeps go on: the block explains
        // the peak badly, the cell well.
        order.sort_by(|&x, &y| {
            (x >= n_cells)
                .cmp(&(y >= n_cells))
                .reverse()
                .then(score[y].total_cmp(&score[x]))
                .then(x.cmp(&y))
        });
        let mut neighbours = four_neighbours(&cells, grid);
        neighbours.resize(n, Vec::new());
        let nx = grid.nx();
        let centre = |g: usize| grid.center(g % nx, g / nx);
        let centres: Vec<Point> = cells
            .iter()
            .map(|&g| centre(g))
            .chain(blocks.iter().map(|m| {
                let (x, y) = m.iter().fold((0.0, 0.0), |(x, y), &u| {
                    let q = centre(cells[u]);
                    (x + q.x, y + q.y)
                });
                Point::new(x / m.len() as f64, y / m.len() as f64)
            }))
            .collect();
        let mut state = Solver {
            a: vec![0.0; n],
            mu,
            k,
            cols,
            sums: (0..n)
                .map(|j| col(j).1.iter().map(|&v| f64::from(v)).sum())
                .collect(),
            caps: (0..n)
                .map(|j| {
                    amax * if j < n_cells {
                        1.0
                    } else {
                        blocks[j - n_cells].len() as f64
                    }
                })
                .collect(),
            spikes: (0..n)
                .map(|j| {
                    if j < n_cells || cfg.spike <= 0.0 {
                        1.0
                    } else {
                        (1.0 - (blocks[j - n_cells].len() as f64).ln() / cfg.spike).max(0.0)
                    }
                })
                .collect(),
            members: blocks,
            n_cells,
            eps,
            amax,
        };
        let mut sweeps = 0;
        // Graduated non-convexity: the first sweep solves the convex problem (no prior), and
        // the prior grows to its full strength over the next CONTINUATION sweeps, so that
        // where a source sits is decided by all the data before the sparsity prior makes each
        // cell's choice sticky.
        while sweeps < CONTINUATION.min(cfg.max_sweeps) {
            let w = (sweeps as f64 / CONTINUATION as f64).min(1.0);
            let (nu, spike) = (cfg.nu * w, cfg.spike * w);
            sweeps += 1;
            if sweeps <= FULL_CONTINUATION {
                state.full_sweep(&order, nu, spike);
            } else {
                for &j in &order {
                    if state.a[j] > 0.0 {
                        state.update(j, nu, spike);
                    }
                }
            }
        }
        let mut converged = state.settle(
            &order,
            &neighbours,
            &centres,
            cfg,
            &mut sweeps,
            cfg.max_sweeps,
        );
        let mut sources = Vec::new();
        if !points.is_empty() {
            let kept = state.prune(&points, patches, &centres, &order, start, cfg);
            if kept.iter().any(|&x| !x) {
                let budget = sweeps + cfg.max_sweeps;
                converged = state.settle(&order, &neighbours, &centres, cfg, &mut sweeps, budget);
            }
            sources = points
                .into_iter()
                .zip(kept)
                .filter(|(_, keep)| *keep)
                .map(|(p, _)| p.0)
                .collect();
        }
        let Solver { a, mu, .. } = state;
        let activity = blocks::per_cell(&a, n_cells, blocks);
        // Until summarised, a cell's posterior holds its estimate alone.
        let posterior = activity
            .iter()
            .map(|&x| CellPosterior {
                activity: x,
                mean: f64::NAN,
                upper95: f64::NAN,
                p_above: f64::NAN,
                entropy_bits: f64::NAN,
                exposure: f64::NAN,
            })
            .collect();
        let first = records.first();
        let mut out = Self {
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
            sources,
            expected: mu,
            unknowns: a,
        };
        if summarise {
            out.summarise(cols, k, detection_limit);
        }
        out
    }

    /// Each cell's one-dimensional posterior given the others at their estimates, from the
    /// model `cols` and counts `k` of the solve: what a stage on the way to the result does
    /// without. Over the cores, in order.
    fn summarise(&mut self, cols: &Columns, k: &[f64], detection_limit: f64) {
        let unknowns: Vec<usize> = (0..self.cells.len()).collect();
        let (mu, cfg, held) = (&self.expected, &self.cfg, &self.posterior);
        let posterior = crate::par::map(&unknowns, 256, |&j| {
            let (s, e) = (cols.start[j], cols.start[j + 1]);
            let c = (&cols.rows[s..e], &cols.vals[s..e]);
            let (g, h, t) = derivatives3(c, mu, k);
            let s: f64 = c.1.iter().map(|&v| f64::from(v)).sum();
            let x = held[j].activity;
            cell_posterior(x, DataTerm::fit(x, g, h, t, s), cfg, detection_limit)
        });
        self.posterior = posterior;
    }

    /// Every record's expected counts under the solution, in the order of the records
    /// solved (what the change test compares the counts with).
    pub fn expected_counts(&self) -> &[f64] {
        &self.expected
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

    /// Total estimated activity, the cells' and the known sources'.
    pub fn total_activity(&self) -> f64 {
        self.posterior.iter().map(|p| p.activity).sum::<f64>()
            + self.sources.iter().map(|s| s.activity).sum::<f64>()
    }

    /// The point sources held fixed in the second stage of [`solve_then`](Self::solve_then)
    /// (none after [`solve`](Self::solve)).
    pub fn sources(&self) -> &[KnownSource] {
        &self.sources
    }

    /// The estimates as an activity field, read by the records' detector out to the
    /// model's reach (the known sources at any distance).
    pub fn field(&self) -> ActivityField {
        let cal = Calibration {
            chi: self.chi,
            standoff_m: self.standoff_m,
            background_cps: self.background_cps,
        };
        ActivityField::new(
            self.grid,
            self.cells().map(|(i, j, c)| (i, j, c.activity)),
            cal,
            self.cfg.reach_m,
        )
        .with_points(self.sources.iter().map(|s| (s.position, s.activity)))
    }
}

/// The first continuation sweeps that visit every unknown (up to half the prior's strength);
/// the later ones visit those holding activity, and the settling's full sweeps then give any
/// other its chance at full strength. Measured on fourteen missions' records (the seven
/// shipped scenarios, surf and the lawnmower): the same maps and sources on the point
/// scenarios at 25-40% less time; with fewer full sweeps (1 or 2) patch_and_source's patch
/// went to six false points.
const FULL_CONTINUATION: usize = 4;
/// Sweeps over which the sparsity prior grows to its full strength.
const CONTINUATION: usize = 8;
/// Newton steps per coordinate update (the sweeps iterate anyway: a cell need not be solved
/// exactly before its neighbours move).
const NEWTON_STEPS: usize = 3;
/// Most Newton steps on the active cells between two full sweeps.
const ACTIVE_SWEEPS: usize = 50;

/// Per unknown, the unknowns among its four grid neighbours (left, right, below, above).
fn four_neighbours(cells: &[usize], grid: &Grid) -> Vec<Vec<usize>> {
    let nx = grid.nx();
    let mut unknown = vec![u32::MAX; nx * grid.ny()];
    for (j, &g) in cells.iter().enumerate() {
        unknown[g] = j as u32;
    }
    cells
        .iter()
        .map(|&g| {
            let (i, row) = (g % nx, g / nx);
            [
                (i > 0).then(|| g - 1),
                (i + 1 < nx).then(|| g + 1),
                (row > 0).then(|| g - nx),
                (row + 1 < grid.ny()).then(|| g + nx),
            ]
            .into_iter()
            .flatten()
            .filter(|&q| unknown[q] != u32::MAX)
            .map(|q| unknown[q] as usize)
            .collect()
        })
        .collect()
}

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
    /// Each unknown's exposure, the sum of its column.
    sums: Vec<f64>,
    /// The prior's scale.
    eps: f64,
    /// The prior's upper bound for a cell.
    amax: f64,
    /// Each unknown's upper bound: a cell's `amax`, a block's `amax` times its cells.
    caps: Vec<f64>,
    /// Each unknown's share of the spike: 1 for a cell, `1 - ln(n) / spike` for a block of
    /// `n` cells. The spike is the look-elsewhere price of one unknown's noise among many
    /// (about `ln` of their number); there are `n` times fewer blocks of a size than cells.
    spikes: Vec<f64>,
    /// The cells of each block (unknown indices), block `b` being unknown `n_cells + b`.
    members: &'a [Vec<usize>],
    /// How many of the unknowns are cells (the blocks follow).
    n_cells: usize,
}

impl Solver<'_> {
    /// Active-set sweeps: the unknowns holding activity until they settle, then a gather pass
    /// and a full sweep to see whether any other unknown wants activity, until a full sweep
    /// changes less than the tolerance (true) or `*sweeps` reaches `budget` (false).
    fn settle(
        &mut self,
        order: &[usize],
        neighbours: &[Vec<usize>],
        centres: &[Point],
        cfg: &JointConfig,
        sweeps: &mut usize,
        budget: usize,
    ) -> bool {
        let (nu, spike, eps) = (cfg.nu, cfg.spike, cfg.eps);
        while *sweeps < budget {
            for _ in 0..ACTIVE_SWEEPS {
                let active: Vec<usize> =
                    order.iter().copied().filter(|&j| self.a[j] > 0.0).collect();
                let mut change = 0.0;
                for &j in &active {
                    change += self.update(j, nu, spike);
                }
                let total: f64 = self.a.iter().sum();
                if change <= cfg.tolerance * total.max(eps) {
                    break;
                }
            }
            // Coordinate ascent cannot move a source to a neighbouring cell, nor join two
            // cells that split one (each cell's choice is sticky under the sparsity prior):
            // moves of a whole cell's activity to a neighbour do, where they raise the
            // posterior.
            let moved = self.gather_pass(order, neighbours, nu, spike)
                + self.dissolve_pass(order, neighbours, centres, cfg.block_m, nu, spike);
            *sweeps += 1;
            let change = self.full_sweep(order, nu, spike);
            let total: f64 = self.a.iter().sum();
            if moved == 0 && change <= cfg.tolerance * total.max(eps) {
                return true;
            }
        }
        false
    }

    /// One update of every unknown in `order`; returns the sum of how much each moved.
    ///
    /// Most unknowns hold nothing and stay at zero, which their data term's gradient there
    /// tells: `sum_r A_rj k_r / mu_r - sum_r A_rj`. Each record's `k_r / mu_r` is kept here
    /// for the sweep (exact while nothing moves, refreshed over a column whose unknown
    /// moved), so that an unknown's look costs a multiply-add per entry, not a division.
    /// Only a gradient clearly below zero (by more than `1e-9` of its terms' size, far above
    /// either sum's rounding) is taken from it; any other goes to [`Self::update`], which
    /// computes its own: the same decisions, so the same bits, as updating every unknown.
    fn full_sweep(&mut self, order: &[usize], nu: f64, spike: f64) -> f64 {
        let mut q: Vec<f64> = self
            .k
            .iter()
            .zip(&self.mu)
            .map(|(&k, &m)| if k > 0.0 { k / m } else { 0.0 })
            .collect();
        let mut change = 0.0;
        for &j in order {
            if self.a[j] == 0.0 {
                let (rows, vals) = self.col(j);
                let g: f64 = rows
                    .iter()
                    .zip(vals)
                    .map(|(&r, &v)| f64::from(v) * q[r as usize])
                    .sum();
                if g - self.sums[j] < -1e-9 * (g + self.sums[j]) {
                    continue;
                }
            }
            let d = self.update(j, nu, spike);
            if d != 0.0 {
                let (s, e) = (self.cols.start[j], self.cols.start[j + 1]);
                for &r in &self.cols.rows[s..e] {
                    let r = r as usize;
                    let k = self.k[r];
                    q[r] = if k > 0.0 { k / self.mu[r] } else { 0.0 };
                }
            }
            change += d;
        }
        change
    }

    /// Unknown `j`'s column: `(records, A_rj)`.
    fn col(&self, j: usize) -> (&[u32], &[f32]) {
        let (s, e) = (self.cols.start[j], self.cols.start[j + 1]);
        (&self.cols.rows[s..e], &self.cols.vals[s..e])
    }

    /// Sets unknown `j` to `x`, the expected counts following.
    fn set(&mut self, j: usize, x: f64) {
        let d = x - self.a[j];
        if d != 0.0 {
            for e in self.cols.start[j]..self.cols.start[j + 1] {
                self.mu[self.cols.rows[e] as usize] += f64::from(self.cols.vals[e]) * d;
            }
            self.a[j] = x;
        }
    }

    /// `sum_r k_r ln mu_r - mu_r` over records `rows`, or minus infinity where an expected
    /// count is not positive.
    fn log_likelihood(&self, rows: impl IntoIterator<Item = usize>) -> f64 {
        let mut ll = 0.0;
        for r in rows {
            let (k, m) = (self.k[r], self.mu[r]);
            if m <= 0.0 {
                return f64::NEG_INFINITY;
            }
            ll += k * m.ln() - m;
        }
        ll
    }

    /// The log prior of `unknowns` at prior strength `nu` and spike `spike`: for each that
    /// holds activity, minus its `nu` term and its share of the spike.
    fn log_prior(&self, unknowns: &[usize], nu: f64, spike: f64) -> f64 {
        -unknowns
            .iter()
            .filter(|&&u| self.a[u] > 0.0)
            .map(|&u| prior_cost(self.a[u], nu, self.eps, spike * self.spikes[u]))
            .sum::<f64>()
    }

    /// Sets unknown `j` to its best value given the others, with prior strength `nu` and
    /// spike `spike`; returns how much it moved.
    fn update(&mut self, j: usize, nu: f64, spike: f64) -> f64 {
        let (s, e) = (self.cols.start[j], self.cols.start[j + 1]);
        let col = (&self.cols.rows[s..e], &self.cols.vals[s..e]);
        let prior = SparsityPrior {
            nu,
            spike,
            eps: self.eps,
            amax: self.caps[j],
        };
        let prior = SparsityPrior {
            spike: spike * self.spikes[j],
            ..prior
        };
        let best = coordinate_update(col, &mut self.mu, self.k, self.a[j], self.sums[j], &prior);
        let d = best - self.a[j];
        self.a[j] = best;
        d.abs()
    }

    /// One pass in `order` over the cells holding activity or next to one: each tries
    /// gathering into itself all the activity of its `neighbours`, and keeps it where that
    /// raises the posterior (likelihood plus prior strength `nu` and spike `spike`: a gather
    /// that empties cells saves their spikes). A gather into an empty cell
    /// from one side moves a source by a cell; from two sides it joins a source split around
    /// its cell. Returns the gathers made.
    fn gather_pass(
        &mut self,
        order: &[usize],
        neighbours: &[Vec<usize>],
        nu: f64,
        spike: f64,
    ) -> usize {
        let mut gathers = 0;
        let mut delta = vec![0.0; self.mu.len()];
        for &c in order {
            if neighbours[c].iter().any(|&q| self.a[q] > 0.0)
                && self.try_gather(c, &neighbours[c], nu, spike, &mut delta)
            {
                gathers += 1;
            }
        }
        gathers
    }

    /// Gathers the activity of `from` into unknown `c` if that raises the posterior; whether
    /// it did. `delta` is scratch, one zero per record (left zero).
    fn try_gather(
        &mut self,
        c: usize,
        from: &[usize],
        nu: f64,
        spike: f64,
        delta: &mut [f64],
    ) -> bool {
        let moved: Vec<(usize, f64)> = from
            .iter()
            .filter(|&&q| self.a[q] > 0.0)
            .map(|&q| (q, self.a[q]))
            .collect();
        let total = self.a[c] + moved.iter().map(|m| m.1).sum::<f64>();
        if total > self.amax {
            return false;
        }
        let span = |j: usize| self.cols.start[j]..self.cols.start[j + 1];
        let (rows, vals) = (&self.cols.rows, &self.cols.vals);
        let mut touched: Vec<u32> = Vec::new();
        let mut add = |j: usize, x: f64, delta: &mut [f64]| {
            for e in span(j) {
                let r = rows[e];
                if delta[r as usize] == 0.0 {
                    touched.push(r);
                }
                delta[r as usize] += f64::from(vals[e]) * x;
            }
        };
        let gained: f64 = moved.iter().map(|m| m.1).sum();
        add(c, gained, delta);
        for &(q, x) in &moved {
            add(q, -x, delta);
        }
        // The likelihood's change over the records touched, each once, in record order.
        touched.sort_unstable();
        touched.dedup();
        let mut gain = 0.0;
        let mut feasible = true;
        for &r in &touched {
            let (old, d) = (self.mu[r as usize], delta[r as usize]);
            let new = old + d;
            if new <= 0.0 {
                feasible = false;
            }
            gain += self.k[r as usize] * (new / old).ln() - d;
        }
        let lp = |v: f64| (v / self.eps).ln_1p();
        gain += nu * (lp(self.a[c]) + moved.iter().map(|m| lp(m.1)).sum::<f64>() - lp(total));
        // Cells holding activity before, against the one after.
        let held = moved.len() + usize::from(self.a[c] > 0.0);
        gain += spike * (held as f64 - 1.0);
        let keep = feasible && gain > 1e-9;
        for &r in &touched {
            if keep {
                self.mu[r as usize] += delta[r as usize];
            }
            delta[r as usize] = 0.0;
        }
        if keep {
            for &(q, _) in &moved {
                self.a[q] = 0.0;
            }
            self.a[c] = total;
        }
        keep
    }
}

/// A record's expected background counts `b dt`; an error when they are not positive (a count
/// of zero would have no finite likelihood).
pub(crate) fn expected_background(r: &Record) -> Result<f64, JointError> {
    let b = r.background_cps * r.duration();
    if b > 0.0 && b.is_finite() {
        Ok(b)
    } else {
        Err(JointError::Background(
            r.key(),
            r.background_cps,
            r.duration(),
        ))
    }
}

/// What the sparsity prior charges an unknown holding `x > 0`: `nu ln(1 + x / eps)` and its
/// spike.
fn prior_cost(x: f64, nu: f64, eps: f64, spike: f64) -> f64 {
    nu * (x / eps).ln_1p() + spike
}

/// The sparsity prior of one coordinate update.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SparsityPrior {
    /// Strength, nats (0 during the graduated start).
    pub nu: f64,
    /// Spike at zero, nats (as `nu` during the graduated start).
    pub spike: f64,
    /// Scale, cps at 1 m.
    pub eps: f64,
    /// Upper bound, cps at 1 m.
    pub amax: f64,
}

/// One coordinate update of the MAP problem: the best activity of the cell whose column is
/// `col`, now `now` (exposure `sum`), given the others; applies the change to the expected
/// counts `mu` and returns the new activity.
pub(crate) fn coordinate_update(
    col: impl Column,
    mu: &mut [f64],
    k: &[f64],
    now: f64,
    sum: f64,
    prior: &SparsityPrior,
) -> f64 {
    let SparsityPrior {
        nu,
        spike,
        eps,
        amax,
    } = *prior;
    let c = col;
    // At zero: if the data term falls from there, zero is the optimum (the prior falls too).
    // Most cells hold nothing and the data would not have them hold anything: one pass for
    // the gradient alone tells.
    if now == 0.0 && gradient_at_zero(c, mu, k, now, sum) <= 0.0 {
        return 0.0;
    }
    let (g0, h0) = derivatives(c, mu, k, now, 0.0);
    let mut best = 0.0;
    if g0 > 0.0 && h0 > 0.0 && !below_spike(c, mu, k, now, (g0, h0), amax, spike) {
        // Newton on the interior optimum of data + prior, from the current value or the data
        // term's own Newton step from zero.
        let mut x = if now > 0.0 { now } else { (g0 / h0).min(amax) };
        for _ in 0..NEWTON_STEPS {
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
        let gain = data_gain(c, mu, k, now, x) - nu * (x / eps).ln_1p() - spike;
        if gain > 0.0 {
            best = x;
        }
    }
    if best == now {
        return now;
    }
    let d = best - now;
    c.each(|r, v| mu[r] += v * d);
    best
}

/// Whether the data term of a cell (at zero: gradient `g0`, curvature `h0`) can gain no more
/// than `spike` over `[0, amax]`, by a bound that costs one pass without logarithms: then
/// no activity pays the prior, and the Newton steps and the exact gain are saved.
///
/// The data term `D(x) = ell(x) - ell(0)` is concave and its curvature's magnitude
/// `h(x) = sum A^2 k / (o + A x)^2` falls with `x`. At `X = min(2 g0 / h0, amax)`: on
/// `[0, X]`, `D(x) <= g0 x - h(X) x^2 / 2`; beyond `X`, if `D'(X) <= 0`, `D` falls. So
/// `sup D` is at most the quadratic's largest value on `[0, X]`.
#[inline]
fn below_spike(
    col: impl Column,
    mu: &[f64],
    k: &[f64],
    now: f64,
    (g0, h0): (f64, f64),
    amax: f64,
    spike: f64,
) -> bool {
    if spike <= 0.0 {
        return false;
    }
    let x = (2.0 * g0 / h0).min(amax);
    if x.is_nan() || x <= 0.0 {
        return false;
    }
    let (g, h) = derivatives(col, mu, k, now, x);
    if x < amax && g > 0.0 {
        return false;
    }
    let peak = (g0 / h).min(x);
    let bound = g0 * peak - 0.5 * h * peak * peak;
    // A margin for rounding: the exact gain is summed in another order.
    bound.is_finite() && bound + 1e-9 * (1.0 + spike) <= spike
}

/// Nodes of the one-dimensional posterior.
const NODES: usize = 192;

/// One cell's data log-likelihood as a function of its activity (the others fixed), in the
/// form of a single Poisson term with an offset: `ell(x) = kappa ln(x + delta) - lambda x`,
/// matched to the exact sum's first three derivatives at the estimate. Exact when every
/// record sees the cell with the same offset-to-exposure ratio, and close otherwise; unlike
/// a quadratic, it keeps the Poisson likelihood's long upper tail.
#[derive(Debug, Clone, Copy)]
struct DataTerm {
    /// Count-like weight.
    kappa: f64,
    /// Offset, cps at 1 m (the others' share of the expected counts over the exposure).
    delta: f64,
    /// Exposure-like rate.
    lambda: f64,
    /// Curvature at the estimate (for the posterior's scale).
    curvature: f64,
    /// Exposure `sum_r A_rj`.
    exposure: f64,
}

impl DataTerm {
    /// From the estimate `a` and the derivatives `g`, `h`, `t` at it (`h`, `t` as positive
    /// magnitudes), and the exposure `s`.
    fn fit(a: f64, g: f64, h: f64, t: f64, s: f64) -> Self {
        if h > 0.0 && t > 0.0 {
            // Second derivative -kappa / (x + delta)^2 = -h, third 2 kappa / (x + delta)^3 = t.
            let xd = 2.0 * h / t;
            let kappa = h * xd * xd;
            Self {
                kappa,
                delta: xd - a,
                lambda: kappa / xd - g,
                curvature: h,
                exposure: s,
            }
        } else {
            // No counts at all: the likelihood is exp(-s x).
            Self {
                kappa: 0.0,
                delta: 1.0,
                lambda: s,
                curvature: 0.0,
                exposure: s,
            }
        }
    }

    /// `ell(x) - ell(a)`.
    fn relative(&self, x: f64, a: f64) -> f64 {
        let log = if self.kappa > 0.0 {
            self.kappa * ((x - a) / (a + self.delta)).ln_1p()
        } else {
            0.0
        };
        log - self.lambda * (x - a)
    }
}

/// The posterior summary of one cell from its estimate `a` and its data term `d`, under the
/// flat prior on `[0, alpha_max]`: the sparsity prior decides the estimate, but bounds it had
/// pulled toward zero would clear ground that holds activity (on one cell of 50 cps its upper
/// 95% bound covered the truth 91 times in 100; with the flat prior, 95).
fn cell_posterior(a: f64, d: DataTerm, cfg: &JointConfig, limit: f64) -> CellPosterior {
    let (eps, amax) = (cfg.eps, cfg.alpha_max);
    let (h, s) = (d.curvature, d.exposure);
    // The posterior's reach: fifteen of its scales above the estimate, where the scale is
    // 1/sqrt(h) (no counts at all: the exposure's 1/s), within the prior.
    let scale = if h > 0.0 {
        1.0 / h.sqrt()
    } else {
        1.0 / s.max(1e-12)
    };
    let hi = (a + 15.0 * scale).min(amax).max(a.min(amax));
    let (u0, u1) = (eps.ln(), (hi + eps).ln());
    let du = (u1 - u0) / (NODES - 1) as f64;
    let mut xs = [0.0; NODES];
    let mut lw = [0.0; NODES];
    let mut top = f64::NEG_INFINITY;
    for n in 0..NODES {
        let x = ((u0 + du * n as f64).exp() - eps).max(0.0);
        // Log density in u = ln(x + eps): ln p(x) + ln(x + eps).
        let l = d.relative(x, a) + (x + eps).ln();
        xs[n] = x;
        lw[n] = l;
        top = top.max(l);
    }
    // The density in u at the nodes, and its integral by the trapezoid rule.
    let f: Vec<f64> = lw.iter().map(|l| (l - top).exp()).collect();
    let mut cdf = vec![0.0; NODES];
    for n in 1..NODES {
        cdf[n] = cdf[n - 1] + 0.5 * (f[n - 1] + f[n]) * du;
    }
    let z = cdf[NODES - 1];
    // The activity at which the distribution function reaches `q` (linear in u between
    // nodes), and the distribution function at activity `x`.
    let quantile = |q: f64| -> f64 {
        let target = q * z;
        match cdf.iter().position(|&c| c >= target) {
            None => hi,
            Some(0) => 0.0,
            Some(n) => {
                let t = (target - cdf[n - 1]) / (cdf[n] - cdf[n - 1]).max(f64::MIN_POSITIVE);
                ((u0 + du * (n as f64 - 1.0 + t)).exp() - eps).max(0.0)
            }
        }
    };
    let dist = |x: f64| -> f64 {
        if x >= hi {
            return 1.0;
        }
        let pos = (((x + eps).ln() - u0) / du).max(0.0);
        let n = (pos.floor() as usize).min(NODES - 2);
        let t = pos - n as f64;
        (cdf[n] + t * (cdf[n + 1] - cdf[n])) / z
    };
    let mut mean = 0.0;
    let mut ent = 0.0;
    for n in 0..NODES {
        let w = if n == 0 || n == NODES - 1 { 0.5 } else { 1.0 } * du * f[n] / z;
        mean += w * xs[n];
        if f[n] > 0.0 {
            // p(x) = f / z / (x + eps): the entropy -E[ln p(x)].
            ent -= w * (f[n] / z / (xs[n] + eps)).ln();
        }
    }
    CellPosterior {
        activity: a,
        mean,
        upper95: quantile(0.95),
        p_above: (1.0 - dist(limit)).clamp(0.0, 1.0),
        entropy_bits: ent / std::f64::consts::LN_2,
        exposure: s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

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
    fn lanes(side: f64, spacing: f64, mut counts: impl FnMut(Point, Point) -> u64) -> Vec<Record> {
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
    fn a_known_point_source_is_held_where_it_is_and_the_cells_hold_the_rest() {
        // A source on a cell corner, which no cell can hold, and a weak one on a cell centre;
        // the first's counts reach past the model's 5 m reach (a 300 cps source 8 m away
        // still adds 4.7 cps to a 2 cps background).
        let (grid, region) = square(30.0);
        let truth = [
            (Point::new(15.0, 15.0), 300.0),
            (Point::new(6.5, 22.5), 60.0),
        ];
        let rs = lanes(30.0, 2.0, |p0, p1| {
            expected(&truth, p0, p1, 1.0).round() as u64
        });
        let mut cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        cfg.reach_m = 5.0;
        let mut first_total = 0.0;
        let r = Reconstruction::solve_then(&rs, &grid, &region, &cfg, 20.0, |first| {
            assert!(first.points().is_empty());
            first_total = first.total();
            vec![KnownSource {
                position: truth[0].0,
                activity: truth[0].1,
                activity_sd: 4.0,
            }]
        })
        .unwrap();
        assert_eq!(r.sources().len(), 1);
        let f = r.field();
        // The cells alone had to explain the strong source's far counts with more activity.
        assert!(first_total > 1.1 * 360.0, "first stage total {first_total}");
        // Nothing is left by the known source, the weak one is whole in its cell, and the
        // total is the truth's within 2% (the counts are rounded).
        let cells_near = |p: Point| -> f64 {
            f.cells()
                .filter(|&(i, j, _)| (grid.center(i, j) - p).norm() <= 3.0)
                .map(|c| c.2)
                .sum()
        };
        assert!(
            cells_near(truth[0].0) < 0.02 * 300.0,
            "{}",
            cells_near(truth[0].0)
        );
        assert_relative_eq!(cells_near(truth[1].0), 60.0, max_relative = 0.05);
        assert_relative_eq!(r.total_activity(), 360.0, max_relative = 0.02);
        // The count rate it predicts is the truth's within 2% at every cell centre.
        let cal = Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        };
        for j in 0..30 {
            for i in 0..30 {
                let q = grid.center(i, j);
                let want = cal.background_cps
                    + truth
                        .iter()
                        .map(|(p, a)| a / ((*p - q).norm_squared() + 0.25))
                        .sum::<f64>();
                assert_relative_eq!(f.count_rate(q), want, max_relative = 0.02);
            }
        }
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
        let near = r.field().activity_within(truth[0].0, 1.5);
        let mirror = r.field().activity_within(Point::new(20.5, 17.5), 1.5);
        assert!(
            (near - 400.0).abs() < 40.0,
            "{near} near the source, {mirror} at its mirror image, total {}",
            r.total_activity()
        );
    }

    /// The log posterior `sum_r (k_r ln mu_r - mu_r) - sum_j (nu ln(1 + a_j / eps) + spike
    /// [a_j > 0])`, with `eps = 1` and the default spike, computed from scratch (not from the
    /// solver's running expected counts).
    fn log_posterior(rs: &[Record], cells: &[usize], grid: &Grid, a: &[f64], nu: f64) -> f64 {
        let data: f64 = rs
            .iter()
            .map(|r| {
                let (p0, p1) = (Point::new(r.p0[0], r.p0[1]), Point::new(r.p1[0], r.p1[1]));
                let mu = 2.0 * r.duration()
                    + cells
                        .iter()
                        .zip(a)
                        .map(|(&g, &x)| {
                            let q = grid.center(g % grid.nx(), g / grid.nx());
                            x * segment_exposure(q, p0, p1, r.duration(), 0.5)
                        })
                        .sum::<f64>();
                r.counts as f64 * mu.ln() - mu
            })
            .sum();
        data - nu * a.iter().map(|x| x.ln_1p()).sum::<f64>()
            - SPIKE * a.iter().filter(|&&x| x > 0.0).count() as f64
    }

    /// The default spike.
    const SPIKE: f64 = 8.0;

    #[test]
    fn a_source_split_around_its_cell_or_one_cell_off_is_gathered_whole() {
        // Reach the whole 12 m square so that every record sees every cell (the check below
        // sums over all cells).
        let (grid, region) = square(12.0);
        let truth = [(Point::new(6.5, 6.5), 300.0)];
        let rs = lanes(12.0, 3.0, |p0, p1| {
            expected(&truth, p0, p1, 1.0).round() as u64
        });
        let k: Vec<f64> = rs.iter().map(|r| r.counts as f64).collect();
        let (cells, cols) = build(&rs, &grid, &region, 30.0);
        let n = cells.len();
        let at = |i: usize, j: usize| cells.iter().position(|&g| g == j * 12 + i).unwrap();
        let neighbours = four_neighbours(&cells, &grid);
        assert_eq!(neighbours[at(0, 0)].len(), 2);
        assert_eq!(neighbours[at(6, 6)].len(), 4);
        let nu = 4.0;
        // Starts a coordinate sweep cannot leave: the source split between its cell and the
        // one to its right, or around its cell; the whole source one cell below where it is.
        for start in [
            vec![(at(6, 6), 150.0), (at(7, 6), 150.0)],
            vec![(at(5, 6), 150.0), (at(7, 6), 150.0)],
            vec![(at(6, 5), 300.0)],
        ] {
            let mut a = vec![0.0; n];
            for &(j, x) in &start {
                a[j] = x;
            }
            let mut mu: Vec<f64> = rs.iter().map(|r| 2.0 * r.duration()).collect();
            for (j, &x) in a.iter().enumerate() {
                for e in cols.start[j]..cols.start[j + 1] {
                    mu[cols.rows[e] as usize] += f64::from(cols.vals[e]) * x;
                }
            }
            let before = log_posterior(&rs, &cells, &grid, &a, nu);
            let mut state = Solver {
                a,
                mu,
                k: &k,
                cols: &cols,
                sums: (0..n)
                    .map(|j| {
                        cols.vals[cols.start[j]..cols.start[j + 1]]
                            .iter()
                            .map(|&v| f64::from(v))
                            .sum()
                    })
                    .collect(),
                eps: 1.0,
                amax: 1000.0,
                caps: vec![1000.0; n],
                spikes: vec![1.0; n],
                members: &[],
                n_cells: n,
            };
            let order: Vec<usize> = (0..n).collect();
            assert!(
                state.gather_pass(&order, &neighbours, nu, SPIKE) >= 1,
                "{start:?}"
            );
            let after = log_posterior(&rs, &cells, &grid, &state.a, nu);
            assert!(after > before, "{start:?}: {before} -> {after}");
            // All of it is in the source's cell, and the running expected counts are right.
            let held: Vec<(usize, usize, f64)> = (0..n)
                .filter(|&j| state.a[j] > 0.0)
                .map(|j| (cells[j] % 12, cells[j] / 12, state.a[j]))
                .collect();
            assert_eq!(held, [(6, 6, 300.0)], "{start:?}");
            assert_relative_eq!(state.a.iter().sum::<f64>(), 300.0, max_relative = 1e-12);
            for (r, &m) in rs.iter().zip(&state.mu) {
                let exact = expected(
                    &truth,
                    Point::new(r.p0[0], r.p0[1]),
                    Point::new(r.p1[0], r.p1[1]),
                    1.0,
                );
                // The model's entries are `f32`.
                assert_relative_eq!(m, exact, max_relative = 1e-6);
            }
            // No further move raises it.
            assert_eq!(
                state.gather_pass(&order, &neighbours, nu, SPIKE),
                0,
                "{start:?}"
            );
        }
    }

    /// Poisson counts of mean `mean` from `rng`.
    fn poisson(rng: &mut rand::rngs::StdRng, mean: f64) -> u64 {
        use rand_distr::Distribution;
        rand_distr::Poisson::new(mean).map_or(0, |p| p.sample(rng) as u64)
    }

    /// [`lanes`] over `truth` with Poisson counts drawn from seed `seed`.
    fn noisy_lanes(side: f64, spacing: f64, truth: &[(Point, f64)], seed: u64) -> Vec<Record> {
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        lanes(side, spacing, |p0, p1| {
            poisson(&mut rng, expected(truth, p0, p1, 1.0))
        })
    }

    #[test]
    fn a_noiseless_field_of_several_cells_is_recovered() {
        let (grid, region) = square(40.0);
        let truth = [
            (Point::new(8.5, 30.5), 80.0),
            (Point::new(25.5, 12.5), 150.0),
            (Point::new(31.5, 27.5), 300.0),
        ];
        let rs = lanes(40.0, 4.0, |p0, p1| {
            expected(&truth, p0, p1, 1.0).round() as u64
        });
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let r = Reconstruction::solve(&rs, &grid, &region, &cfg, 40.0).unwrap();
        assert!(r.converged, "{} sweeps", r.sweeps);
        let mut near = 0.0;
        for (p, a) in truth {
            let got = r.field().activity_within(p, 1.5);
            assert!((got - a).abs() < 0.1 * a, "{got} for {a} at {p:?}");
            near += got;
        }
        let total = r.total_activity();
        assert!(
            total - near < 0.02 * 530.0,
            "{} of {total} away from the cells",
            total - near
        );
        // The cells holding them are not cleared; ground far from them is.
        for (p, _) in truth {
            let (i, j) = grid.cell_of(p).unwrap();
            let hot = (0..3)
                .flat_map(|d| [(i + d - 1, j), (i, j + d - 1)])
                .any(|(a, b)| r.cell(a, b).is_some_and(|c| c.p_above > 0.5));
            assert!(hot, "no cell at {p:?} above the limit");
        }
        let far = r.cell(2, 2).unwrap();
        assert!(far.p_above < 0.05 && far.upper95 < 40.0, "{far:?}");
    }

    #[test]
    fn a_noisy_point_source_is_located_and_weighed() {
        let (grid, region) = square(40.0);
        let truth = [(Point::new(18.5, 21.5), 300.0)];
        let rs = noisy_lanes(40.0, 5.0, &truth, 11);
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let r = Reconstruction::solve(&rs, &grid, &region, &cfg, 40.0).unwrap();
        let got = r.field().activity_within(truth[0].0, 3.0);
        assert!(
            (got - 300.0).abs() < 30.0,
            "{got} within 3 m, total {}, sweeps {} converged {} top {:?}",
            r.total_activity(),
            r.sweeps,
            r.converged,
            r.cells()
                .filter(|c| c.2.activity > 1.0)
                .map(|c| (c.0, c.1, c.2.activity))
                .collect::<Vec<_>>()
        );
        let far = r.total_activity() - got;
        let phantom = far / 300.0;
        assert!(phantom < 0.05, "phantom {phantom}");
    }

    #[test]
    fn the_solve_depends_on_the_set_of_records_not_their_order() {
        use crate::map::{Map, MapConfig};
        use rand::seq::SliceRandom;
        use rand::SeedableRng;
        let (grid, region) = square(30.0);
        let truth = [(Point::new(12.5, 16.5), 200.0)];
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let rs = lanes(30.0, 6.0, |p0, p1| {
            poisson(&mut rng, expected(&truth, p0, p1, 1.0))
        });
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let solve = |order: &[Record], stages: bool| {
            let mut m = Map::new(MapConfig {
                region: region.clone(),
                cell_size: 1.0,
                prior: radsurf_math::Prior::new(1.0, 1000.0).unwrap(),
                performance: radsurf_math::sensor::Performance::new(10.0).unwrap(),
                target_bits: 3.0,
            })
            .unwrap();
            m.merge_all(order);
            let held: Vec<Record> = m.records().copied().collect();
            let r = if stages {
                let held_source = KnownSource {
                    position: truth[0].0,
                    activity: 190.0,
                    activity_sd: 10.0,
                };
                Reconstruction::solve_then(&held, &grid, &region, &cfg, 40.0, |_| vec![held_source])
            } else {
                Reconstruction::solve(&held, &grid, &region, &cfg, 40.0)
            }
            .unwrap();
            r.cells()
                .map(|(i, j, c)| (i, j, c.activity.to_bits(), c.upper95.to_bits()))
                .collect::<Vec<_>>()
        };
        let a = solve(&rs, false);
        let mut shuffled = rs.clone();
        shuffled.shuffle(&mut rng);
        shuffled.extend_from_slice(&rs[..50]);
        assert_eq!(a, solve(&shuffled, false));
        // The stages with blocks and the pruning too.
        assert_eq!(solve(&rs, true), solve(&shuffled, true));
    }

    #[test]
    fn a_point_named_on_empty_ground_goes_and_a_real_one_stays() {
        let (grid, region) = square(30.0);
        let truth = [(Point::new(12.5, 16.5), 200.0)];
        let rs = noisy_lanes(30.0, 4.0, &truth, 8);
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let real = KnownSource {
            position: truth[0].0,
            activity: 200.0,
            activity_sd: 10.0,
        };
        let ghost = KnownSource {
            position: Point::new(24.0, 6.0),
            activity: 60.0,
            activity_sd: 10.0,
        };
        let r = Reconstruction::solve_then(&rs, &grid, &region, &cfg, 40.0, |_| vec![real, ghost])
            .unwrap();
        assert_eq!(r.sources(), [real]);
        assert!(
            r.field().activity_within(ghost.position, 4.0) < 1.0,
            "{} cps left where the ghost was",
            r.field().activity_within(ghost.position, 4.0)
        );
    }

    #[test]
    fn one_cells_upper_bound_covers_the_truth_95_times_in_100() {
        use rand::SeedableRng;
        // One cell of 50 cps; a detector passes 2 m from it, back and forth, 40 records.
        let region = ConvexPolygon::rectangle(Point::origin(), Point::new(1.0, 1.0)).unwrap();
        let grid = Grid::new(Point::origin(), 1.0, 1, 1).unwrap();
        let truth = [(Point::new(0.5, 0.5), 50.0)];
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(2024);
        let (mut below, mut above_limit_right) = (0, 0);
        let draws = 1000;
        for _ in 0..draws {
            let rs: Vec<Record> = (0..40u64)
                .map(|s| {
                    let x = (s % 8) as f64 - 3.5;
                    let (p0, p1) = (Point::new(x, 2.5), Point::new(x + 1.0, 2.5));
                    let k = poisson(&mut rng, expected(&truth, p0, p1, 1.0));
                    record(s, p0, p1, 1.0, k)
                })
                .collect();
            let r = Reconstruction::solve(&rs, &grid, &region, &cfg, 40.0).unwrap();
            let c = r.cell(0, 0).unwrap();
            below += usize::from(50.0 <= c.upper95);
            above_limit_right += usize::from(c.p_above > 0.5);
        }
        let coverage = below as f64 / draws as f64;
        assert!((0.93..=0.97).contains(&coverage), "coverage {coverage}");
        assert!(above_limit_right as f64 > 0.5 * draws as f64);
    }

    /// A strip of road 4 m wide and 24 m long at 3 cps per cell (288 cps), and lanes 2 m
    /// apart over a 40 m square, with Poisson counts of seed `seed`.
    fn strip(seed: u64) -> (Vec<(Point, f64)>, Vec<Record>) {
        let truth: Vec<(Point, f64)> = (8..32)
            .flat_map(|x| (14..18).map(move |y| (Point::new(x as f64 + 0.5, y as f64 + 0.5), 3.0)))
            .collect();
        let rs = noisy_lanes(40.0, 2.0, &truth, seed);
        (truth, rs)
    }

    /// Intersection over union of the cells estimated above `level` and the cells of `truth`.
    fn iou(r: &Reconstruction, truth: &[(Point, f64)], level: f64) -> f64 {
        let grid = *r.grid();
        let inside: std::collections::BTreeSet<(usize, usize)> =
            truth.iter().filter_map(|t| grid.cell_of(t.0)).collect();
        let above: std::collections::BTreeSet<(usize, usize)> = r
            .cells()
            .filter(|c| c.2.activity > level)
            .map(|c| (c.0, c.1))
            .collect();
        inside.intersection(&above).count() as f64 / inside.union(&above).count() as f64
    }

    #[test]
    fn a_strip_of_contaminated_ground_is_held_as_ground_and_points_on_it_go() {
        let (grid, region) = square(40.0);
        let (truth, rs) = strip(5);
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        // A row of points along the strip, as the point fit takes it.
        let row: Vec<KnownSource> = [12.0, 20.0, 28.0]
            .iter()
            .map(|&x| KnownSource {
                position: Point::new(x, 16.0),
                activity: 96.0,
                activity_sd: 10.0,
            })
            .collect();
        let r =
            Reconstruction::solve_then(&rs, &grid, &region, &cfg, 40.0, |_| row.clone()).unwrap();
        assert!(r.sources().is_empty(), "kept {:?}", r.sources());
        assert_relative_eq!(r.total_activity(), 288.0, max_relative = 0.15);
        let got = iou(&r, &truth, 1.5);
        assert!(got >= 0.7, "IoU {got}");
        // Without blocks, the prior gathers the same ground into fewer, stronger cells.
        let cells_only = JointConfig {
            block_m: 0.0,
            ..cfg
        };
        let r = Reconstruction::solve(&rs, &grid, &region, &cells_only, 40.0).unwrap();
        let without = iou(&r, &truth, 1.5);
        assert!(
            without < 0.5 * got,
            "IoU without blocks {without}, with {got}"
        );
    }

    /// A patch of 12 m x 10 m at 1.5 cps per cell (180 cps), cells x in 10..22, y in 14..24.
    fn patch_cells() -> Vec<(Point, f64)> {
        (10..22)
            .flat_map(|x| (14..24).map(move |y| (Point::new(x as f64 + 0.5, y as f64 + 0.5), 1.5)))
            .collect()
    }

    /// Lanes 2 m apart over the 40 m square with counts at their expectation over `truth`
    /// (not rounded: the truth is then the likelihood's maximum among rectangles), for the
    /// patch fit: the counts, the offsets (the background), the model and each grid cell's
    /// unknown.
    fn noiseless_lanes(
        grid: &Grid,
        region: &ConvexPolygon,
        truth: &[(Point, f64)],
    ) -> (Vec<f64>, Vec<f64>, Columns, Vec<usize>) {
        let rs = lanes(40.0, 2.0, |_, _| 0);
        let k: Vec<f64> = rs
            .iter()
            .map(|r| {
                let (p0, p1) = (Point::new(r.p0[0], r.p0[1]), Point::new(r.p1[0], r.p1[1]));
                expected(truth, p0, p1, 1.0)
            })
            .collect();
        let offset = vec![2.0; rs.len()];
        let (cells, cols) = build(&rs, grid, region, 31.6);
        let mut unknown_of = vec![usize::MAX; grid.nx() * grid.ny()];
        for (u, &g) in cells.iter().enumerate() {
            unknown_of[g] = u;
        }
        (k, offset, cols, unknown_of)
    }

    #[test]
    fn the_patch_fit_finds_the_rectangle_of_noiseless_ground() {
        let (grid, region) = square(40.0);
        let truth = patch_cells();
        let (k, offset, cols, unknown_of) = noiseless_lanes(&grid, &region, &truth);
        // Points where a fit of this patch put them, well inside it.
        let points = [
            Point::new(13.2, 17.0),
            Point::new(18.4, 16.1),
            Point::new(15.9, 21.3),
        ];
        let got = patch::fit(&grid, &unknown_of, &cols, &k, &offset, &points).unwrap();
        let want: Vec<usize> = truth
            .iter()
            .map(|(q, _)| {
                let (i, j) = grid.cell_of(*q).unwrap();
                unknown_of[j * grid.nx() + i]
            })
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn the_patch_fit_follows_a_strip_at_a_slant() {
        let (grid, region) = square(40.0);
        // A 26 m x 4 m strip at 30 degrees about (20, 20): the cells whose centres fall in
        // it, 1.5 cps each.
        let t = 30f64.to_radians();
        let (c, e1, e2) = (
            Point::new(20.0, 20.0),
            nalgebra::Vector2::new(t.cos(), t.sin()),
            nalgebra::Vector2::new(-t.sin(), t.cos()),
        );
        let truth: Vec<(Point, f64)> = (0..40)
            .flat_map(|i| (0..40).map(move |j| grid.center(i, j)))
            .filter(|&q| (q - c).dot(&e1).abs() <= 13.0 && (q - c).dot(&e2).abs() <= 2.0)
            .map(|q| (q, 1.5))
            .collect();
        let (k, offset, cols, unknown_of) = noiseless_lanes(&grid, &region, &truth);
        // Points along the strip, a little off its middle line, as the point fit names them.
        let points: Vec<Point> = [(-9.0, 0.4), (-3.0, -0.5), (3.0, 0.3), (9.0, -0.2)]
            .iter()
            .map(|&(u, v)| c + e1 * u + e2 * v)
            .collect();
        let got: std::collections::BTreeSet<usize> =
            patch::fit(&grid, &unknown_of, &cols, &k, &offset, &points)
                .unwrap()
                .into_iter()
                .collect();
        let want: std::collections::BTreeSet<usize> = truth
            .iter()
            .map(|(q, _)| {
                let (i, j) = grid.cell_of(*q).unwrap();
                unknown_of[j * grid.nx() + i]
            })
            .collect();
        let iou = got.intersection(&want).count() as f64 / got.union(&want).count() as f64;
        // 0.95; the best rectangle along the grid's axes alone holds 0.30.
        assert!(iou >= 0.85, "IoU {iou}");
    }

    #[test]
    fn a_patch_that_the_fit_took_for_points_is_held_as_one_patch() {
        let (grid, region) = square(40.0);
        let truth = patch_cells();
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        for seed in [3, 4] {
            let rs = noisy_lanes(40.0, 2.0, &truth, seed);
            // Five points on it, as the point fit names them on patch_and_source's patch.
            let named: Vec<KnownSource> = [
                (11.5, 15.0),
                (20.5, 15.5),
                (12.0, 22.5),
                (20.0, 22.0),
                (16.0, 19.0),
            ]
            .iter()
            .map(|&(x, y)| KnownSource {
                position: Point::new(x, y),
                activity: 36.0,
                activity_sd: 4.0,
            })
            .collect();
            let r = Reconstruction::solve_then(&rs, &grid, &region, &cfg, 40.0, |_| named.clone())
                .unwrap();
            assert!(
                r.sources().is_empty(),
                "seed {seed}: kept {:?}",
                r.sources()
            );
            assert_relative_eq!(r.total_activity(), 180.0, max_relative = 0.15);
            let got = iou(&r, &truth, 0.75);
            assert!(got >= 0.8, "seed {seed}: IoU {got}");
        }
    }

    #[test]
    fn a_point_source_seen_only_from_lanes_metres_away_stays_a_point() {
        let (grid, region) = square(40.0);
        // Lanes at y = 5, 15, 25, 35: the source is 4.8 and 5.2 m from the nearest two, and
        // a cell at its place explains the records about as well as the point (better, by
        // noise, in some draws): it must stay a point in every draw.
        let truth = [(Point::new(20.3, 20.2), 300.0)];
        let cfg = JointConfig::new(1000.0, 1.0, 0.5, 2.0).unwrap();
        for seed in 0..12 {
            let rs = noisy_lanes(40.0, 10.0, &truth, seed);
            let held = KnownSource {
                position: truth[0].0,
                activity: 300.0,
                activity_sd: 20.0,
            };
            let r = Reconstruction::solve_then(&rs, &grid, &region, &cfg, 40.0, |_| vec![held])
                .unwrap();
            assert_eq!(r.sources(), [held], "seed {seed}");
            assert_relative_eq!(r.total_activity(), 300.0, max_relative = 0.15);
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// The cheap rejection never rejects a cell whose data term can gain more than the
        /// spike: its bound against the data term's exact maximum over `[0, amax]`, found
        /// by bisection on the (decreasing) derivative, apart from the code under test.
        #[test]
        fn the_spike_bound_holds_for_any_column(
            entries in proptest::collection::vec((1e-4f64..0.5, 0.5f64..50.0, 0u32..120), 1..60),
            now in 0.0f64..50.0,
            amax in 5.0f64..5000.0,
            spike in 0.5f64..12.0,
        ) {
            let rows: Vec<u32> = (0..entries.len() as u32).collect();
            let vals: Vec<f64> = entries.iter().map(|e| e.0).collect();
            let others: Vec<f64> = entries.iter().map(|e| e.1).collect();
            let k: Vec<f64> = entries.iter().map(|e| f64::from(e.2)).collect();
            let mu: Vec<f64> = vals.iter().zip(&others).map(|(v, o)| o + v * now).collect();
            let col = (&rows[..], &vals[..]);
            let (g0, h0) = derivatives(col, &mu, &k, now, 0.0);
            proptest::prop_assume!(g0 > 0.0 && h0 > 0.0);
            if below_spike(col, &mu, &k, now, (g0, h0), amax, spike) {
                let slope = |x: f64| -> f64 {
                    entries.iter().map(|&(v, o, n)| v * f64::from(n) / (o + v * x) - v).sum()
                };
                let (mut lo, mut hi) = (0.0, amax);
                if slope(amax) < 0.0 {
                    for _ in 0..200 {
                        let m = 0.5 * (lo + hi);
                        if slope(m) > 0.0 { lo = m } else { hi = m }
                    }
                } else {
                    lo = amax;
                }
                let gain: f64 = entries
                    .iter()
                    .map(|&(v, o, n)| f64::from(n) * (v * lo / o).ln_1p() - v * lo)
                    .sum();
                proptest::prop_assert!(gain <= spike + 1e-9, "gain {gain} over spike {spike}");
            }
        }
    }
}
