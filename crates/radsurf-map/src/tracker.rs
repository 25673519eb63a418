//! The joint map a robot carries (DESIGN.md "The model-driven map"): the same forward model
//! and MAP problem as [`Reconstruction`](crate::Reconstruction), kept up to date record by
//! record with bounded work, and read by the controller (density, cleared ground, found
//! sources, completion).
//!
//! **Incremental.** A new record's row of the model matrix is computed once (every cell of
//! the region within the model's reach) and appended to those cells' columns; its expected
//! counts start from the current activities. Each cell keeps its data term's gradient `g`
//! and curvature `h` at its estimate, updated by every new record at once and made exact
//! again when the cell is revisited. A cell whose statistics say it could hold activity
//! (or that holds some) is queued; [`Tracker::step`] spends a fixed budget of matrix entries
//! on the queue (one warm-started coordinate update each, the canonical solve's update) and
//! then on a round-robin pass that recomputes every cell's `g` and `h` exactly in turn, since
//! an update moves the expected counts of every record that sees the cell.
//!
//! **Not canonical.** Robots hear records in different orders, so their trackers differ in
//! the last bits (and, between revisits, in more). Snapshots and every reported map use the
//! canonical solve; the tracker steers and decides when a robot's work is done.
//!
//! **Clearing.** A cell's activity given the others at their estimates is, to second order,
//! normal with mean `a + g / h` and variance `1 / h`, truncated at zero (flat prior, as the
//! canonical solve's uncertainty). The cell is *cleared* when the probability that it holds
//! more than the detection limit `L` is below 5%. A cell is *explained* when it lies within
//! [`ATTRIBUTION_RADIUS_M`] of a *found source*: a cluster of cells holding at least `L` in
//! all, whose point-source fit at the cluster's centroid is localised to the target's
//! position and activity standard deviations (Fisher information of `(x, y, alpha)` over the
//! records within reach, the other cells fixed). A robot is done when every cell of the
//! region is cleared or explained.

use crate::change::{self, Change, ChangeConfig, Segment};
use crate::footprint::{Fingerprint, Memo};
use crate::joint::{
    coordinate_update, expected_background, model_row, Column, DetectorPath, JointConfig,
    JointError, SparsityPrior,
};
use crate::record::Record;
use nalgebra::{Matrix3, Vector3};
use radsurf_math::exposure::{distance_to_segment, segment_exposure};
use radsurf_math::grid::Grid;
use radsurf_math::measurement::splitmix64;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::special::{normal_upper_tail, normal_upper_tail_inv};
use radsurf_math::Point;
use std::collections::VecDeque;

mod columns;
use columns::Columns;

/// Cells this close to a found source's centroid are explained by it, metres (the same
/// radius as the scoring's "near a true source").
pub const ATTRIBUTION_RADIUS_M: f64 = 3.0;
/// The clearing test's level: a cell is cleared when `P(a > L) < CLEARED_BELOW`.
pub const CLEARED_BELOW: f64 = 0.05;
/// `z` with a standard normal upper tail of [`CLEARED_BELOW`]: `P(Z > z) = 0.05`.
const Z_AT_LEVEL: f64 = 1.644_853_626_951_472_2;
/// `z` with an upper tail of half [`CLEARED_BELOW`], `P(Z > z) = 0.025`.
const Z_AT_HALF_LEVEL: f64 = 1.959_963_984_540_054;
/// How far from those a `z` must be for the comparison on `z` to stand for the tail's (the
/// tail's relative error is below 1e-14; a millionth in `z` moves it by 1e-7 of itself).
const Z_MARGIN: f64 = 1e-6;
/// The information a cell should reach before it can clear, in standard deviations of the
/// limit: `L sqrt(h) >= PLANNING_Z` clears a cell whose data put it `1.645` sd above zero (95%
/// of empty cells) at the 5% level (`1.96 + 1.645`).
pub const PLANNING_Z: f64 = 3.605;
/// The found sources are recomputed after this many changes (records added, estimates moved):
/// each time a few milliseconds, and a source's precision hardly moves with one record.
pub const SOURCES_STALE_AFTER: usize = 16;
/// Records farther than this from a source add nothing noticeable to its precision (its
/// Fisher information falls as the sixth power of the distance), metres.
const PRECISION_REACH_M: f64 = 15.0;
/// The density of a cell with enough information that is neither cleared nor explained (it
/// holds activity that no localised source accounts for yet), bits.
const UNEXPLAINED_BITS: f64 = 0.5;

/// The tracker's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// The model and prior (the canonical solve's).
    pub joint: JointConfig,
    /// The detection limit `L`, cps at 1 m.
    pub detection_limit: f64,
    /// A found source must be localised to this standard deviation in x and in y, metres.
    pub position_sd_m: f64,
    /// A found source's activity must be known to this relative standard deviation.
    pub activity_rel_sd: f64,
    /// Matrix entries visited per [`Tracker::step`]: the bounded work per tick.
    pub work_per_step: usize,
    /// The change test ([`crate::change`]): run on every epoch completed, its alarms retire
    /// the older records of their neighbourhood. `None`: every record counts for good.
    pub change: Option<ChangeConfig>,
    /// Records that ended more than this long before the newest one count no more, seconds
    /// (`map.memory_s`); `None`: never.
    pub memory_s: Option<f64>,
    /// A record whose exposure to a cell is at least a detector at rest this far away would
    /// get counts as a visit of the cell, for persistent monitoring's ages of the ground,
    /// metres: the sensing range `R`, since the patrol's revisit period is the time lanes
    /// `2 R` apart take (a pass sees ground within `R` of it). At 5 m, half of what lanes at
    /// that period pass over never counted as visited and stayed at full staleness:
    /// appearing_patrol's new source was found within 300 s on three seeds of seven, with
    /// `R` on five.
    pub visit_m: f64,
}

impl TrackerConfig {
    fn validate(&self) -> Result<(), JointError> {
        if self.work_per_step == 0 {
            return Err(JointError::Parameter("work_per_step", 0.0));
        }
        // Every setting that must be a finite number above zero, the optional ones when set.
        let mut positive = vec![
            ("detection_limit", self.detection_limit),
            ("position_sd_m", self.position_sd_m),
            ("activity_rel_sd", self.activity_rel_sd),
            ("visit_m", self.visit_m),
        ];
        positive.extend(self.memory_s.map(|m| ("memory_s", m)));
        if let Some(c) = self.change {
            positive.extend([
                ("change.epoch_s", c.epoch_s),
                ("change.block_m", c.block_m),
                ("change.reach_m", c.reach_m),
                ("change.forget_m", c.forget_m),
            ]);
        }
        match positive
            .into_iter()
            .find(|(_, v)| !(v.is_finite() && *v > 0.0))
        {
            Some((name, v)) => Err(JointError::Parameter(name, v)),
            None => Ok(()),
        }
    }

    /// The information `h*` at which an empty cell clears with margin ([`PLANNING_Z`]),
    /// per (cps at 1 m) squared.
    pub fn target_information(&self) -> f64 {
        (PLANNING_Z / self.detection_limit).powi(2)
    }

    /// The widest lane spacing at which one straight pass each way, at `speed` m/s, gives a
    /// cell midway between two lanes the information [`target_information`](Self::target_information),
    /// at most `max_m`. A pass at perpendicular distance `d` gives an empty cell
    /// `integral (chi / (v^2 t^2 + D^2))^2 / b dt = pi chi^2 / (2 b v D^3)`, `D^2 = d^2 +
    /// standoff^2` (records short against `D / v`); two lanes give twice that, and farther
    /// lanes are left out (the spacing errs narrow).
    pub fn lane_spacing(
        &self,
        chi: f64,
        standoff_m: f64,
        background_cps: f64,
        speed: f64,
        max_m: f64,
    ) -> f64 {
        let d3 = std::f64::consts::PI * chi * chi
            / (background_cps.max(1e-9) * speed.max(1e-9) * self.target_information());
        let d2 = d3.cbrt().powi(2) - standoff_m * standoff_m;
        (2.0 * d2.max(0.0).sqrt()).clamp(f64::MIN_POSITIVE, max_m)
    }
}

/// What the tracker says of one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedCell {
    /// The estimate, cps at 1 m.
    pub activity: f64,
    /// Exposure `sum_r A_rj`, seconds per square metre.
    pub exposure: f64,
    /// Curvature of the data term at the estimate (the information about the cell).
    pub information: f64,
    /// `P(a > L)` under the cell's conditional posterior.
    pub p_above: f64,
    /// The upper 95% bound of that posterior (at most the prior's upper bound), cps at 1 m.
    pub upper95: f64,
    /// `P(a > L) < 5%`.
    pub cleared: bool,
    /// Within the attribution radius of a found source.
    pub explained: bool,
}

/// A source the tracker found: a cluster of active cells and its point-source precision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedSource {
    /// Activity-weighted centroid of the cluster.
    pub position: Point,
    /// Total activity of the cluster, cps at 1 m.
    pub activity: f64,
    /// Standard deviations of x and y of a point source there, metres.
    pub position_sd: [f64; 2],
    /// Standard deviation of its activity.
    pub activity_sd: f64,
    /// Localised to the target's standard deviations.
    pub localised: bool,
}

/// A record's row of the joint model: `(grid index, A_rj)` of every cell it sees.
#[derive(Debug)]
pub struct Row(Vec<(u32, f32)>);

/// The memo of rows shared by the trackers of one process (the lockstep simulator's robots
/// hear the same records).
pub type RowCache = Memo<Row>;

/// One record as the tracker keeps it.
#[derive(Debug, Clone, Copy)]
struct Obs {
    /// Where and how it was measured.
    path: DetectorPath,
    /// Start and end times, seconds (what the change test and the memory go by).
    t0: f64,
    t1: f64,
}

impl Obs {
    fn mid(&self) -> Point {
        let DetectorPath { p0, p1, .. } = self.path;
        Point::new(0.5 * (p0.x + p1.x), 0.5 * (p0.y + p1.y))
    }
}

/// A change alarm the tracker raised, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alarm {
    /// The change.
    pub change: Change,
    /// The newest record's end time when it was raised, seconds.
    pub raised_s: f64,
    /// Entries of the model it took out (record, cell).
    pub masked: usize,
    /// Where its forgetting is centred: the activity near the block when it was raised (a
    /// removed source), then the activity the new records put there (a new source).
    pub focus: Point,
}

/// What persistent monitoring adds to the density: ground not measured for a while.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patrol {
    /// Now, seconds.
    pub now: f64,
    /// Ground not measured for this long is worth as much as unmeasured ground, and counts
    /// as work left for escapes, seconds.
    pub revisit_s: f64,
}

/// A trial move whose first-order gain is below minus this loses without its exact gain
/// being computed ([`Tracker::try_moves`]), nats: the sums' rounding is below 1e-7 nats for
/// columns of a million entries.
const MOVE_BOUND_NATS: f64 = 1e-3;

/// Epochs before the newest complete one that the change test judges again each time.
const RETEST_EPOCHS: i64 = 4;

/// The incremental joint map.
#[derive(Debug, Clone)]
pub struct Tracker {
    /// The map's grid.
    grid: Grid,
    /// The plan's region.
    region: ConvexPolygon,
    /// Settings.
    cfg: TrackerConfig,
    /// Per grid cell: whether its centre is in the region.
    inside: Vec<bool>,
    /// How many cells are in the region (`inside`'s count).
    region_cells: usize,
    /// Records' geometry, in arrival order.
    obs: Vec<Obs>,
    /// Records' counts.
    k: Vec<f64>,
    /// Records' expected counts under the current activities.
    mu: Vec<f64>,
    /// Records' `k / mu`, the data term's ratio, as its derivatives divide it: kept with `mu`
    /// (set again wherever `mu` changes), so that the exact refresh of a cell's statistics,
    /// most of the bounded work, divides once per entry rather than twice.
    ratio: Vec<f64>,
    /// Per grid cell: the records that see it and its `A_rj` of each, in arrival order.
    cols: Columns,
    /// Per grid cell: the estimate.
    a: Vec<f64>,
    /// Per grid cell: exposure, the column's sum.
    s: Vec<f64>,
    /// Per grid cell: the data term's gradient at the estimate.
    g: Vec<f64>,
    /// Per grid cell: the data term's curvature at the estimate.
    h: Vec<f64>,
    /// Cells waiting for a coordinate update, each once.
    queue: VecDeque<u32>,
    /// Per grid cell: whether it is in `queue`.
    queued: Vec<bool>,
    /// Next cell of the round-robin refresh.
    sweep_at: usize,
    /// Found sources, if ever computed.
    sources: Option<Vec<TrackedSource>>,
    /// Changes since they were computed.
    sources_stale: usize,
    /// Coordinate updates that changed an estimate, ever (for `settle`).
    changes: u64,
    /// The cell [`Tracker::complete`] last found undone: where it looks first.
    undone_hint: usize,
    /// The memo of rows, if shared, and this tracker's key into it (grid, region, reach).
    rows_memo: Option<(RowCache, Fingerprint)>,
    /// Per record: whether it lost its weight (an alarm's, or the memory's).
    retired: Vec<bool>,
    /// Records retired so far.
    retired_count: usize,
    /// Per grid cell: end time of the latest record that came within [`TrackerConfig::visit_m`] of it.
    last_seen: Vec<f64>,
    /// End time of the newest record held.
    latest_t: f64,
    /// The last epoch the change test has judged (and the memory has been applied to).
    tested_through: i64,
    /// Every alarm raised, in order.
    alarms: Vec<Alarm>,
    /// Persistent monitoring's share of the density, if on (the robot sets it every tick).
    patrol: Option<Patrol>,
}

impl Tracker {
    /// An empty tracker over `region` on `grid`.
    pub fn new(grid: Grid, region: ConvexPolygon, cfg: TrackerConfig) -> Result<Self, JointError> {
        cfg.validate()?;
        let n = grid.nx() * grid.ny();
        let mut inside = vec![false; n];
        grid.for_each_span(&region, None, |j, cols| {
            for i in cols {
                inside[j * grid.nx() + i] = true;
            }
        });
        let region_cells = inside.iter().filter(|&&x| x).count();
        Ok(Self {
            grid,
            region,
            cfg,
            inside,
            region_cells,
            obs: Vec::new(),
            k: Vec::new(),
            mu: Vec::new(),
            ratio: Vec::new(),
            cols: Columns::new(n),
            a: vec![0.0; n],
            s: vec![0.0; n],
            g: vec![0.0; n],
            h: vec![0.0; n],
            queue: VecDeque::new(),
            queued: vec![false; n],
            sweep_at: 0,
            sources: None,
            sources_stale: 0,
            changes: 0,
            undone_hint: 0,
            rows_memo: None,
            retired: Vec::new(),
            retired_count: 0,
            last_seen: vec![f64::NEG_INFINITY; n],
            latest_t: f64::NEG_INFINITY,
            tested_through: 0,
            alarms: Vec::new(),
            patrol: None,
        })
    }

    /// Shares a memo of rows with other trackers (on the same grid, region and reach, or
    /// not: the key tells them apart).
    pub fn share_rows(&mut self, memo: RowCache) {
        let g = &self.grid;
        let mut shape = self.cfg.joint.reach_m.to_bits();
        for v in self.region.vertices() {
            shape = splitmix64(shape ^ v.x.to_bits());
            shape = splitmix64(shape ^ v.y.to_bits());
        }
        let fp = [
            g.origin().x.to_bits(),
            g.origin().y.to_bits(),
            g.cell().to_bits(),
            g.nx() as u64 ^ ((g.ny() as u64) << 32),
            shape,
        ];
        self.rows_memo = Some((memo, fp));
    }

    /// The memo of rows this tracker shares, if any.
    pub fn rows_memo(&self) -> Option<RowCache> {
        self.rows_memo.as_ref().map(|m| m.0.clone())
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.k.len()
    }

    /// Whether no record is held.
    pub fn is_empty(&self) -> bool {
        self.k.is_empty()
    }

    /// Non-zero entries of the model matrix held.
    pub fn nonzeros(&self) -> usize {
        self.cols.nonzeros()
    }

    /// Adds a record new to the map: its row of the model, its expected counts under the
    /// current activities, and its share of every cell's statistics.
    pub fn add(&mut self, r: &Record) -> Result<(), JointError> {
        let base = expected_background(r)?;
        let o = Obs {
            path: DetectorPath::from(r),
            t0: r.t0,
            t1: r.t1,
        };
        let row = match &self.rows_memo {
            Some((memo, fp)) => memo.get_or_insert(*fp, r, || self.row(&o)),
            None => std::sync::Arc::new(self.row(&o)),
        };
        let ri = self.k.len() as u32;
        let k = r.counts as f64;
        // The cells holding nothing add nothing: skipped (adding `+0.0` is exact), the sum is
        // the same to the bit at a fraction of its dependent additions.
        let m = base
            + row
                .0
                .iter()
                .filter(|&&(g, _)| self.a[g as usize] != 0.0)
                .map(|&(g, v)| f64::from(v) * self.a[g as usize])
                .sum::<f64>();
        self.obs.push(o);
        self.k.push(k);
        self.mu.push(m);
        self.ratio.push(k / m);
        self.retired.push(false);
        self.latest_t = self.latest_t.max(o.t1);
        let prior = self.prior();
        let reach = self.cfg.visit_m;
        let DetectorPath {
            chi, dt, standoff, ..
        } = o.path;
        let visit = chi * dt / (reach * reach + standoff * standoff);
        for &(g, v32) in &row.0 {
            let (g, v) = (g as usize, f64::from(v32));
            if v >= visit {
                self.last_seen[g] = self.last_seen[g].max(o.t1);
            }
            self.cols.push(g, ri, v32);
            self.s[g] += v;
            self.g[g] += v * (k / m - 1.0);
            self.h[g] += v * v * k / (m * m);
            // A queued cell stays queued: the test would change nothing.
            if !self.queued[g] && (self.a[g] > 0.0 || wants_activity(self.g[g], self.h[g], &prior))
            {
                self.enqueue(g);
            }
        }
        self.sources_stale += 1;
        Ok(())
    }

    /// Record `o`'s row: every cell of the region within the model's reach of its segment
    /// ([`model_row`], as the canonical solve's).
    fn row(&self, o: &Obs) -> Row {
        Row(model_row(
            &self.grid,
            &self.region,
            self.cfg.joint.reach_m,
            &o.path,
        ))
    }

    fn prior(&self) -> SparsityPrior {
        SparsityPrior {
            nu: self.cfg.joint.nu,
            // Without the canonical solve's spike: see the module's documentation.
            spike: 0.0,
            eps: self.cfg.joint.eps,
            amax: self.cfg.joint.alpha_max,
        }
    }

    fn enqueue(&mut self, g: usize) {
        if !self.queued[g] {
            self.queued[g] = true;
            self.queue.push_back(g as u32);
        }
    }

    /// Recomputes cell `g`'s statistics exactly from its column; returns the entries read.
    fn refresh_cell(&mut self, g: usize) -> usize {
        // `derivatives3`'s gradient and curvature, to the bit, with its `k / mu` read.
        let (mut grad, mut h) = (0.0, 0.0);
        let (mu, ratio) = (&self.mu, &self.ratio);
        self.cols.col(g).each(|r, v| {
            let q = ratio[r];
            grad += v * (q - 1.0);
            h += v * v * q / mu[r];
        });
        self.g[g] = grad;
        self.h[g] = h;
        self.cols.len(g)
    }

    /// Sets `ratio` again for the records of cell `g`'s column, after their `mu` changed.
    fn rerate(&mut self, g: usize) {
        for (r, _) in self.cols.col(g).iter() {
            let r = r as usize;
            self.ratio[r] = self.k[r] / self.mu[r];
        }
    }

    /// Spends the bounded budget of work: queued coordinate updates first, then the
    /// round-robin refresh. Returns the matrix entries visited.
    pub fn step(&mut self) -> usize {
        self.forget_due();
        self.work(self.cfg.work_per_step)
    }

    /// Records held that still count (not retired).
    pub fn weighted(&self) -> usize {
        self.k.len() - self.retired_count
    }

    /// Every change alarm raised so far, in order.
    pub fn alarms(&self) -> &[Alarm] {
        &self.alarms
    }

    /// Turns persistent monitoring's share of the density on (`Some`) or off. Completion
    /// does not change: it is the map's, not the patrol's.
    pub fn set_patrol(&mut self, patrol: Option<Patrol>) {
        self.patrol = patrol;
    }

    /// How stale cell `g` is for the patrol, from 0 (just visited) to 1 (not visited for a
    /// revisit period or more); 0 without a patrol.
    fn staleness(&self, g: usize) -> f64 {
        match self.patrol {
            Some(p) if p.revisit_s > 0.0 => {
                ((p.now - self.last_seen[g]) / p.revisit_s).clamp(0.0, 1.0)
            }
            _ => 0.0,
        }
    }

    /// End time of the latest record that came within a few metres of cell `(i, j)`, if any.
    pub fn last_visit(&self, i: usize, j: usize) -> Option<f64> {
        let g = self.index(i, j)?;
        self.last_seen[g].is_finite().then_some(self.last_seen[g])
    }

    /// Once per epoch completed: the memory's retirements, then the change test of the
    /// epochs completed since the last look. An alarm is confirmed after the map has
    /// settled (the incremental estimate lags new records; its lag is not a change).
    fn forget_due(&mut self) {
        let Some(epoch_s) = self
            .cfg
            .change
            .map(|c| c.epoch_s)
            .or(self.cfg.memory_s.map(|_| 60.0))
        else {
            return;
        };
        if !self.latest_t.is_finite() {
            return;
        }
        // Judge the epochs before the one the newest record is in: they are complete.
        let through = (self.latest_t / epoch_s).floor() as i64 - 1;
        if through <= self.tested_through {
            return;
        }
        // The last few epochs are judged again each time: records of an epoch keep arriving
        // from peers after it ends, and the map around a change moves as they do (an alarm
        // missed under one estimate may stand under the next; one already raised is an
        // echo and not raised again).
        let from = (self.tested_through + 1)
            .min(through - RETEST_EPOCHS)
            .max(1);
        self.tested_through = through;
        if let Some(m) = self.cfg.memory_s {
            let before = self.latest_t - m;
            let old: Vec<usize> = (0..self.obs.len())
                .filter(|&r| !self.retired[r] && self.obs[r].t1 < before)
                .collect();
            self.retire(&old);
        }
        let Some(cfg) = self.cfg.change else {
            return;
        };
        // Alarms seen so far follow the activity the new records put near them.
        for k in 0..self.alarms.len() {
            self.recenter(k, &cfg);
        }
        if self.detect(from..=through, &cfg).is_empty() {
            return;
        }
        self.settle(3);
        let first = self.alarms.len();
        let mut known: Vec<Change> = self
            .alarms
            .iter()
            .map(|a| Change {
                center: a.focus,
                ..a.change
            })
            .collect();
        let mut fresh: Vec<Change> = Vec::new();
        // Oldest first: a later alarm near an earlier one is its echo.
        for c in self.detect(from..=through, &cfg) {
            if !change::echoes(&c, &known, &cfg) {
                known.push(c);
                fresh.push(c);
            }
        }
        for change in fresh {
            // Centred on the activity the map holds near the block, if any (a removed
            // source), else on the block.
            let (_, at) = self.activity_near(change.center, &cfg);
            let masked = self.mask(change.t_s, at, cfg.forget_m);
            self.alarms.push(Alarm {
                change,
                raised_s: self.latest_t,
                masked,
                focus: at,
            });
        }
        if self.alarms.len() > first {
            // Then on what the new records alone put there (a new source).
            self.settle(3);
            for k in first..self.alarms.len() {
                self.recenter(k, &cfg);
            }
        }
    }

    /// The activity the tracker holds within a block's reach of `c` (the block's half
    /// diagonal and the attribution radius), and its centroid (`c` if none).
    fn activity_near(&self, c: Point, cfg: &ChangeConfig) -> (f64, Point) {
        let r = ATTRIBUTION_RADIUS_M + cfg.block_m * std::f64::consts::FRAC_1_SQRT_2;
        let (mut total, mut x, mut y) = (0.0, 0.0, 0.0);
        for g in 0..self.a.len() {
            let q = self.center_of(g);
            if self.a[g] > 0.0 && (q - c).norm() <= r {
                total += self.a[g];
                x += self.a[g] * q.x;
                y += self.a[g] * q.y;
            }
        }
        if total > 0.0 {
            (total, Point::new(x / total, y / total))
        } else {
            (0.0, c)
        }
    }

    /// Moves alarm `k`'s focus to the activity now near it, when that lies more than a
    /// metre off, and forgets around the new focus too.
    fn recenter(&mut self, k: usize, cfg: &ChangeConfig) {
        let a = self.alarms[k];
        let (alpha, at) = self.activity_near(a.focus, cfg);
        if alpha <= 0.0 || (at - a.focus).norm() <= 1.0 {
            return;
        }
        let n = self.mask(a.change.t_s, at, cfg.forget_m);
        let a = &mut self.alarms[k];
        a.focus = at;
        a.masked += n;
    }

    /// Forgets, for the cells within `radius` of `c`, what the records that started before
    /// `t_s` said of them: those records leave these cells' columns. Their expected counts
    /// keep the cells' activity as it is now, frozen (the old world as the map last saw it),
    /// so they go on explaining their counts and clearing the ground around, while these
    /// cells start again from zero and are estimated from the newer records alone, uncleared
    /// until those say enough. Returns the entries taken out.
    fn mask(&mut self, t_s: f64, c: Point, radius: f64) -> usize {
        let mut taken = 0;
        let grid = self.grid;
        let nx = grid.nx();
        let mut cells = Vec::new();
        grid.for_each_span(&self.region, Some((c, radius)), |j, cols| {
            for i in cols {
                if (grid.center(i, j) - c).norm() <= radius {
                    cells.push(j * nx + i);
                }
            }
        });
        for g in cells {
            let obs = &self.obs;
            let gone = self.cols.retain(g, |r| obs[r as usize].t0 >= t_s);
            if gone == 0 {
                continue;
            }
            taken += gone;
            // The newer records start these cells afresh from zero, as on first sight:
            // from the old world's estimate, coordinate ascent would keep its shape (a
            // source split over two cells, or a phantom beside it).
            let a = std::mem::replace(&mut self.a[g], 0.0);
            if a > 0.0 {
                for (r, v) in self.cols.col(g).iter() {
                    self.mu[r as usize] -= f64::from(v) * a;
                }
                self.rerate(g);
            }
            self.s[g] = self.cols.col(g).sum();
            self.refresh_cell(g);
            self.enqueue(g);
        }
        self.sources_stale = SOURCES_STALE_AFTER;
        taken
    }

    /// The change tests of epochs `epochs` on the records that still count: the block test
    /// and the onset test ([`change::onsets`]), away from the sources the map holds.
    fn detect(&self, epochs: std::ops::RangeInclusive<i64>, cfg: &ChangeConfig) -> Vec<Change> {
        // The sources as last found (not refreshed here: the test does not move the map).
        let held: Vec<Point> = self.sources.iter().flatten().map(|s| s.position).collect();
        // Records forgotten near an alarm are not evidence any more: their expected counts
        // hold the old world there by construction.
        let forgotten = |r: usize| {
            let (o, m) = (&self.obs[r], self.obs[r].mid());
            self.alarms
                .iter()
                .any(|a| o.t0 < a.change.t_s && (m - a.focus).norm() <= cfg.forget_m)
        };
        let segments: Vec<Segment> = (0..self.obs.len())
            .filter(|&r| !self.retired[r] && !forgotten(r))
            .map(|r| {
                let o = &self.obs[r];
                Segment {
                    p0: o.path.p0,
                    p1: o.path.p1,
                    t0: o.t0,
                    duration: o.path.dt,
                    chi: o.path.chi,
                    standoff: o.path.standoff,
                    k: self.k[r],
                    mu: self.mu[r],
                }
            })
            .collect();
        let activity: Vec<(Point, f64)> = (0..self.a.len())
            .filter(|&g| self.a[g] > 0.0)
            .map(|g| (self.center_of(g), self.a[g]))
            .collect();
        let judged = change::Judged {
            segments: &segments,
            detection_limit: self.cfg.detection_limit,
            held: &held,
            activity: &activity,
            prior: &self.cfg.joint,
        };
        change::judge(&judged, epochs, cfg)
    }

    /// Takes the weight of records `which` (indices, not yet retired): out of every column
    /// they are in, the statistics of those cells recomputed, the cells queued. Returns how
    /// many were retired.
    fn retire(&mut self, which: &[usize]) -> usize {
        if which.is_empty() {
            return 0;
        }
        let mut touched = vec![false; self.a.len()];
        for &r in which {
            debug_assert!(!self.retired[r]);
            self.retired[r] = true;
            let row = self.row(&self.obs[r]);
            for &(g, _) in &row.0 {
                touched[g as usize] = true;
            }
        }
        self.retired_count += which.len();
        for (g, &hit) in touched.iter().enumerate() {
            if !hit {
                continue;
            }
            let retired = &self.retired;
            self.cols.retain(g, |r| !retired[r as usize]);
            self.s[g] = self.cols.col(g).sum();
            self.refresh_cell(g);
            self.enqueue(g);
        }
        self.sources_stale = SOURCES_STALE_AFTER;
        which.len()
    }

    /// Works until the queue is empty and a whole round-robin pass found nothing to queue
    /// (at most `max_passes` passes): the state a long quiet spell would bring.
    pub fn settle(&mut self, max_passes: usize) {
        let n = self.a.len();
        let prior = self.prior();
        // Coordinate ascent raises the objective at every change, so the queue empties; the
        // bound only guards against a cycle of changes too small to matter.
        let bound = 100usize.saturating_mul(self.nonzeros()).max(1);
        for _ in 0..max_passes {
            self.drain(bound);
            // One full pass of exact refreshes, queueing as it goes; done when working off
            // what it queued changes nothing.
            let before = self.changes;
            for g in 0..n {
                if self.inside[g] && !self.cols.is_empty(g) {
                    self.refresh_cell(g);
                    if self.a[g] > 0.0 || wants_activity(self.g[g], self.h[g], &prior) {
                        self.enqueue(g);
                    }
                }
            }
            self.drain(bound);
            if self.changes == before {
                break;
            }
        }
    }

    fn work(&mut self, budget: usize) -> usize {
        let mut spent = self.drain(budget);
        let prior = self.prior();
        // Round-robin refresh with what is left.
        let n = self.a.len();
        let mut visited = 0;
        while spent < budget && visited < n {
            let g = self.sweep_at;
            self.sweep_at = (self.sweep_at + 1) % n;
            visited += 1;
            if !self.inside[g] || self.cols.is_empty(g) {
                continue;
            }
            spent += self.refresh_cell(g);
            if self.a[g] > 0.0 || wants_activity(self.g[g], self.h[g], &prior) {
                self.enqueue(g);
            }
        }
        spent
    }

    /// Coordinate updates of queued cells until the queue is empty or `budget` entries are
    /// spent; returns the entries visited.
    fn drain(&mut self, budget: usize) -> usize {
        let mut spent = 0usize;
        let prior = self.prior();
        let nx = self.grid.nx();
        while spent < budget {
            let Some(g) = self.queue.pop_front() else {
                break;
            };
            let g = g as usize;
            self.queued[g] = false;
            let now = self.a[g];
            let col = self.cols.col(g);
            let next = coordinate_update(col, &mut self.mu, &self.k, now, self.s[g], &prior);
            if next != now {
                self.rerate(g);
            }
            self.a[g] = next;
            spent += 2 * self.cols.len(g);
            spent += self.refresh_cell(g);
            if next >= self.cfg.detection_limit {
                // A source's cell: coordinate ascent cannot move it to a neighbour (each
                // cell's choice is sticky under the sparsity prior), and the first records
                // of a lane cannot tell which side of it the source lies on.
                spent += self.try_moves(g);
            }
            let next = self.a[g];
            if next != now {
                self.sources_stale += 1;
                if (next - now).abs() > 1e-6 * now.max(prior.eps) {
                    self.changes += 1;
                }
                // The neighbours' statistics moved most: refresh them now, and queue those
                // that could now want activity (or hold some).
                if (next - now).abs() > 0.01 * now.max(prior.eps) {
                    let (i, j) = (g % nx, g / nx);
                    for jj in j.saturating_sub(2)..(j + 3).min(self.grid.ny()) {
                        for ii in i.saturating_sub(2)..(i + 3).min(nx) {
                            let q = jj * nx + ii;
                            if q != g && self.inside[q] {
                                spent += self.refresh_cell(q);
                                if self.a[q] > 0.0 || wants_activity(self.g[q], self.h[q], &prior) {
                                    self.enqueue(q);
                                }
                            }
                        }
                    }
                }
            }
        }
        spent
    }

    /// Tries moving all of cell `g`'s activity to each of its four neighbours in the region,
    /// and keeps the first move that raises the likelihood (the prior does not change); the
    /// cell moved to is queued. Returns the entries counted: a trial counts both columns
    /// three times over (applying, ranking, undoing, as it once did in place), also when the
    /// bound below settles it, so that the bounded work and its order are as they were.
    ///
    /// `ln x <= x - 1` bounds a move's gain by its first-order change, `a (G_q - G_g)` with
    /// `G` the data term's gradient at the estimates (`sum_r v (k / mu - 1)` over a column):
    /// where that is below `-MOVE_BOUND_NATS` the move loses, and the exact gain (a logarithm
    /// per record of both columns) is not needed. The margin is far above the sums' rounding.
    /// `g`'s statistics must be exact (the drain refreshes the cell just before), its
    /// neighbours' need not be.
    fn try_moves(&mut self, g: usize) -> usize {
        let nx = self.grid.nx();
        let (i, j) = (g % nx, g / nx);
        let a = self.a[g];
        let mut spent = 0;
        let grad_g = self.g[g];
        debug_assert_eq!(grad_g.to_bits(), self.gradient(g).to_bits());
        let mut neighbours = Vec::with_capacity(4);
        if i > 0 {
            neighbours.push(g - 1);
        }
        if i + 1 < nx {
            neighbours.push(g + 1);
        }
        if j > 0 {
            neighbours.push(g - nx);
        }
        if j + 1 < self.grid.ny() {
            neighbours.push(g + nx);
        }
        for q in neighbours {
            if !self.inside[q] || self.a[q] > 0.0 {
                continue;
            }
            // The work as counted when the move was applied and undone in place.
            spent += 3 * (self.cols.len(g) + self.cols.len(q));
            if a * (self.gradient(q) - grad_g) < -MOVE_BOUND_NATS {
                continue;
            }
            let gain = self.move_gain(g, q, a);
            if gain > 0.0 {
                for (r, v) in self.cols.col(g).iter() {
                    self.mu[r as usize] -= f64::from(v) * a;
                }
                for (r, v) in self.cols.col(q).iter() {
                    self.mu[r as usize] += f64::from(v) * a;
                }
                self.rerate(g);
                self.rerate(q);
                self.a[g] = 0.0;
                self.a[q] = a;
                spent += self.refresh_cell(g) + self.refresh_cell(q);
                self.enqueue(q);
                self.sources_stale += 1;
                self.changes += 1;
                return spent;
            }
        }
        spent
    }

    /// The data term's gradient of cell `g` at the estimates, from the kept ratios.
    fn gradient(&self, g: usize) -> f64 {
        let mut grad = 0.0;
        self.cols
            .col(g)
            .each(|r, v| grad += v * (self.ratio[r] - 1.0));
        grad
    }

    /// The log-likelihood change of moving activity `a` from cell `g` to cell `q`, over the
    /// records either column holds, each once and in record order (both columns are in
    /// arrival order): a merge of the two, with each record's new expected counts as applying
    /// the move computes them (`g`'s share taken off first, then `q`'s added).
    fn move_gain(&self, g: usize, q: usize, a: f64) -> f64 {
        let mut cg = self.cols.col(g).iter().peekable();
        let mut cq = self.cols.col(q).iter().peekable();
        let mut gain = 0.0;
        loop {
            let (r, new) = match (cg.peek().copied(), cq.peek().copied()) {
                (None, None) => break,
                (Some((rg, vg)), Some((rq, vq))) if rg == rq => {
                    cg.next();
                    cq.next();
                    let old = self.mu[rg as usize];
                    (rg, (old - f64::from(vg) * a) + f64::from(vq) * a)
                }
                (Some((rg, vg)), Some((rq, _))) if rg < rq => {
                    cg.next();
                    (rg, self.mu[rg as usize] - f64::from(vg) * a)
                }
                (Some((rg, vg)), None) => {
                    cg.next();
                    (rg, self.mu[rg as usize] - f64::from(vg) * a)
                }
                (_, Some((rq, vq))) => {
                    cq.next();
                    (rq, self.mu[rq as usize] + f64::from(vq) * a)
                }
            };
            let old = self.mu[r as usize];
            gain += self.k[r as usize] * (new / old).ln() - (new - old);
        }
        gain
    }

    /// `P(a > L)` of cell `g` under its conditional posterior.
    fn p_above(&self, g: usize) -> f64 {
        let h = self.h[g];
        if h.is_nan() || h <= 0.0 {
            return 1.0;
        }
        let sd = 1.0 / h.sqrt();
        let m = self.a[g] + self.g[g] / h;
        let l = self.cfg.detection_limit;
        let z = (l - m) / sd;
        // Far out in either tail the answer is plain without the error function: above
        // eight sd the top is below 1e-15 (and the mass is at least half of it since m < l).
        if z > 8.0 && m >= 0.0 {
            return 0.0;
        }
        let top = normal_upper_tail(z);
        let mass = normal_upper_tail(-m / sd);
        if mass > 0.0 {
            (top / mass).clamp(0.0, 1.0)
        } else {
            // The whole normal lies far below zero: the truncated one sits at zero.
            0.0
        }
    }

    /// The found sources: recomputed once [`SOURCES_STALE_AFTER`] changes (records added,
    /// estimates moved) have accumulated since the last time, or when never computed
    /// ([`complete`](Self::complete) recomputes them before it says yes).
    pub fn sources(&mut self) -> &[TrackedSource] {
        if self.sources.is_none() || self.sources_stale >= SOURCES_STALE_AFTER {
            self.refresh_sources();
        }
        self.sources.as_deref().unwrap_or(&[])
    }

    /// Recomputes the found sources now.
    pub fn refresh_sources(&mut self) {
        self.sources = Some(self.find_sources());
        self.sources_stale = 0;
    }

    fn find_sources(&self) -> Vec<TrackedSource> {
        let active: Vec<(usize, f64)> = (0..self.a.len())
            .filter(|&g| self.a[g] > 0.0)
            .map(|g| (g, self.a[g]))
            .collect();
        crate::field::peaks(
            &self.grid,
            &active,
            ATTRIBUTION_RADIUS_M,
            self.cfg.detection_limit,
        )
        .into_iter()
        .map(|pk| {
            let (position_sd, activity_sd) =
                self.point_precision(pk.seed, pk.position, pk.activity);
            let localised = position_sd[0] <= self.cfg.position_sd_m
                && position_sd[1] <= self.cfg.position_sd_m
                && activity_sd <= self.cfg.activity_rel_sd * pk.activity;
            TrackedSource {
                position: pk.position,
                activity: pk.activity,
                position_sd,
                activity_sd,
                localised,
            }
        })
        .collect()
    }

    /// Standard deviations of `(x, y)` and of the activity of a point source of activity
    /// `alpha` at `p`, from the Fisher information of the records that see cell `seed`.
    fn point_precision(&self, seed: usize, p: Point, alpha: f64) -> ([f64; 2], f64) {
        const D: f64 = 1e-3;
        let mut f = Matrix3::<f64>::zeros();
        for (r, _) in self.cols.col(seed).iter() {
            let o = &self.obs[r as usize].path;
            if distance_to_segment(p, o.p0, o.p1) > PRECISION_REACH_M {
                continue;
            }
            let e = |q: Point| o.chi * segment_exposure(q, o.p0, o.p1, o.dt, o.standoff);
            let ex = (e(Point::new(p.x + D, p.y)) - e(Point::new(p.x - D, p.y))) / (2.0 * D);
            let ey = (e(Point::new(p.x, p.y + D)) - e(Point::new(p.x, p.y - D))) / (2.0 * D);
            let grad = Vector3::new(alpha * ex, alpha * ey, e(p));
            let m = self.mu[r as usize].max(1e-12);
            f += grad * grad.transpose() / m;
        }
        match f.try_inverse() {
            Some(c) => (
                [c[(0, 0)].max(0.0).sqrt(), c[(1, 1)].max(0.0).sqrt()],
                c[(2, 2)].max(0.0).sqrt(),
            ),
            None => ([f64::INFINITY; 2], f64::INFINITY),
        }
    }

    /// The grid index of cell `(i, j)`, if its centre is in the region.
    fn index(&self, i: usize, j: usize) -> Option<usize> {
        let g = j * self.grid.nx() + i;
        (i < self.grid.nx() && j < self.grid.ny() && self.inside[g]).then_some(g)
    }

    /// The centre of grid cell `g`.
    fn center_of(&self, g: usize) -> Point {
        self.grid.center(g % self.grid.nx(), g / self.grid.nx())
    }

    /// The localised sources as found now (recomputed if stale).
    fn found(&mut self) -> Found {
        self.sources();
        self.found_cached()
    }

    /// The localised sources as last computed.
    fn found_cached(&self) -> Found {
        Found(
            self.sources
                .as_deref()
                .unwrap_or(&[])
                .iter()
                .filter(|s| s.localised)
                .map(|s| s.position)
                .collect(),
        )
    }

    /// Whether cell `g` is done: cleared, or explained by one of `found`.
    fn done(&self, g: usize, found: &Found) -> bool {
        self.cleared(g) || found.explains(self.center_of(g))
    }

    /// Whether cell `g` is cleared, `p_above(g) < CLEARED_BELOW`, mostly without the
    /// truncation's mass (a second error function, and these tests run over every cell of
    /// a robot's Voronoi cell each tick): `P = top / mass` with `mass <= 1`, so `top` at or
    /// above the level is not cleared; and `mass >= 1/2` when the normal's mean is not
    /// negative, so `top` below half the level is cleared. The same answer as `p_above`.
    fn cleared(&self, g: usize) -> bool {
        let h = self.h[g];
        if h.is_nan() || h <= 0.0 {
            return false;
        }
        let sd = 1.0 / h.sqrt();
        let m = self.a[g] + self.g[g] / h;
        let z = (self.cfg.detection_limit - m) / sd;
        if z > 8.0 && m >= 0.0 {
            return true;
        }
        // The same two tests on `z` itself, without the error function, where `z` is clear of
        // the tail's thresholds by far more than the tail's error.
        if z < Z_AT_LEVEL - Z_MARGIN {
            return false;
        }
        if m >= 0.0 && z > Z_AT_HALF_LEVEL + Z_MARGIN {
            return true;
        }
        // With the mean below zero, `P = Q(c + z0) / Q(z0)` (`c = L / sd`, `z0 = -m / sd > 0`)
        // falls with `z0` (`Q` is log-concave): at most `2 Q(c)`, below the level where `c`
        // is above the half level's threshold.
        if m < 0.0 && self.cfg.detection_limit / sd > Z_AT_HALF_LEVEL + Z_MARGIN {
            return true;
        }
        let top = normal_upper_tail(z);
        if top >= CLEARED_BELOW {
            return false;
        }
        if m >= 0.0 && top < 0.5 * CLEARED_BELOW {
            return true;
        }
        self.p_above(g) < CLEARED_BELOW
    }

    /// Cell `(i, j)`, if its centre is in the region.
    pub fn cell(&mut self, i: usize, j: usize) -> Option<TrackedCell> {
        let g = self.index(i, j)?;
        let explained = self.found().explains(self.center_of(g));
        Some(self.cell_with(g, explained))
    }

    fn cell_with(&self, g: usize, explained: bool) -> TrackedCell {
        let p_above = self.p_above(g);
        TrackedCell {
            activity: self.a[g],
            exposure: self.s[g],
            information: self.h[g],
            p_above,
            upper95: self.upper95(g),
            cleared: p_above < CLEARED_BELOW,
            explained,
        }
    }

    /// Every grid cell, row-major, `None` outside the region: what a picture of this map
    /// draws. The found sources are brought up to date first.
    pub fn cells(&mut self) -> Vec<Option<TrackedCell>> {
        let mut out = vec![None; self.a.len()];
        self.for_each_cell(|g, c| out[g] = Some(c));
        out
    }

    /// Calls `f(grid index, cell)` for every cell of the region, row-major, with the found
    /// sources brought up to date first ([`cells`](Self::cells) without the vector).
    pub fn for_each_cell(&mut self, mut f: impl FnMut(usize, TrackedCell)) {
        let found = self.found();
        for g in 0..self.a.len() {
            if self.inside[g] {
                f(g, self.cell_with(g, found.explains(self.center_of(g))));
            }
        }
    }

    /// The upper 95% bound of cell `g`'s conditional posterior: the prior's upper bound
    /// when nothing is known of it.
    fn upper95(&self, g: usize) -> f64 {
        let h = self.h[g];
        let top = self.cfg.joint.alpha_max;
        if h.is_nan() || h <= 0.0 {
            return top;
        }
        let sd = 1.0 / h.sqrt();
        truncated_normal_upper(self.a[g] + self.g[g] / h, sd, 0.05).min(top)
    }

    /// Whether cell `(i, j)` is in the region and still has work: neither cleared nor
    /// explained. With its exposure.
    pub fn unfinished(&mut self, i: usize, j: usize) -> Option<(bool, f64)> {
        self.sources();
        self.unfinished_cached(i, j)
    }

    /// The exposure of cell `(i, j)`, if its centre is in the region: what
    /// [`unfinished_cached`](Self::unfinished_cached) returns beside whether work is left,
    /// without that test, for scans that want the exposure first.
    pub fn exposure(&self, i: usize, j: usize) -> Option<f64> {
        self.index(i, j).map(|g| self.s[g])
    }

    /// [`unfinished`](Self::unfinished) with the found sources as last computed (none if
    /// they were not computed since the last change): for scans that call
    /// [`sources`](Self::sources) once first.
    pub fn unfinished_cached(&self, i: usize, j: usize) -> Option<(bool, f64)> {
        let g = self.index(i, j)?;
        // The sources as last computed, read in place: the controller's scans call this for
        // every cell of a Voronoi cell, and collecting them was an allocation a call.
        let c = self.center_of(g);
        let r2 = ATTRIBUTION_RADIUS_M * ATTRIBUTION_RADIUS_M;
        let explained = self
            .sources
            .as_deref()
            .unwrap_or(&[])
            .iter()
            .any(|s| s.localised && (s.position - c).norm_squared() <= r2);
        let stale = self.staleness(g) >= 1.0;
        Some((!(explained || self.cleared(g)) || stale, self.s[g]))
    }

    /// The density of the information still to gather at cell `g`, bits: none when cleared
    /// or explained; else the bits from the cell's information to the target information
    /// ([`TrackerConfig::target_information`]), at most [`phi_max`](Self::phi_max), and at
    /// least a floor for cells that hold activity no localised source explains.
    fn phi(&self, g: usize, explained: bool) -> f64 {
        if explained || self.cleared(g) {
            // Persistent monitoring: done ground comes back as its visit ages.
            return self.phi_max() * self.staleness(g);
        }
        let floor = self.prior_information();
        let bits = 0.5 * (self.cfg.target_information() / self.h[g].max(floor)).log2();
        bits.clamp(UNEXPLAINED_BITS, self.phi_max())
    }

    /// The information the flat prior holds: one over its variance, `12 / alpha_max^2`.
    fn prior_information(&self) -> f64 {
        12.0 / (self.cfg.joint.alpha_max * self.cfg.joint.alpha_max)
    }

    /// The largest density: an unmeasured cell's, bits.
    pub fn phi_max(&self) -> f64 {
        (0.5 * (self.cfg.target_information() / self.prior_information()).log2())
            .max(UNEXPLAINED_BITS)
    }

    /// The density over a window of cells, row-major, `0` outside the region; `weight(q)`
    /// is the operator's focus weight.
    pub fn density(
        &mut self,
        cols: std::ops::Range<usize>,
        rows: std::ops::Range<usize>,
        weight: impl Fn(Point) -> f64,
    ) -> Vec<f64> {
        let found = self.found();
        let mut out = Vec::with_capacity(cols.len() * rows.len());
        for j in rows {
            for i in cols.clone() {
                out.push(self.index(i, j).map_or(0.0, |g| {
                    let q = self.center_of(g);
                    self.phi(g, found.explains(q)) * weight(q)
                }));
            }
        }
        out
    }

    /// How many cells the region has.
    pub fn region_cells(&self) -> usize {
        self.region_cells
    }

    /// How many of the region's cells are cleared or explained, and how many cells it has.
    pub fn progress(&mut self) -> (usize, usize) {
        let found = self.found();
        let region = (0..self.a.len()).filter(|&g| self.inside[g]);
        let (done, all) = region.fold((0, 0), |(d, n), g| {
            (d + usize::from(self.done(g, &found)), n + 1)
        });
        (done, all)
    }

    /// Whether every cell of the region is cleared or explained. Starts at the cell found
    /// undone last time, so that while work remains the answer costs one cell.
    pub fn complete(&mut self) -> bool {
        if !self.complete_with_sources() {
            return false;
        }
        // Say yes only with the sources as they are now.
        if self.sources_stale > 0 {
            self.refresh_sources();
            return self.complete_with_sources();
        }
        true
    }

    fn complete_with_sources(&mut self) -> bool {
        let found = self.found();
        let n = self.a.len();
        for step in 0..n {
            let g = (self.undone_hint + step) % n;
            if self.inside[g] && !self.done(g, &found) {
                self.undone_hint = g;
                return false;
            }
        }
        true
    }

    /// The estimates of the region's cells with activity, `(i, j, a)`.
    pub fn activities(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let nx = self.grid.nx();
        (0..self.a.len())
            .filter(|&g| self.a[g] > 0.0)
            .map(move |g| (g % nx, g / nx, self.a[g]))
    }
}

/// The positions of the localised found sources: cells within [`ATTRIBUTION_RADIUS_M`] of
/// one are explained.
struct Found(Vec<Point>);

impl Found {
    /// Whether `q` is explained by one of them.
    fn explains(&self, q: Point) -> bool {
        let r2 = ATTRIBUTION_RADIUS_M * ATTRIBUTION_RADIUS_M;
        self.0.iter().any(|p| (*p - q).norm_squared() <= r2)
    }
}

/// The point above which the normal `N(m, sd^2)` truncated to `[0, inf)` puts `q` of its
/// mass: `Q((x - m) / sd) = q Q(-m / sd)`. Where the whole normal lies so far below zero that
/// its mass there underflows, the truncated one is exponential with rate `-m / sd^2`.
fn truncated_normal_upper(m: f64, sd: f64, q: f64) -> f64 {
    let mass = normal_upper_tail(-m / sd);
    let x = if mass > 0.0 {
        m + sd * normal_upper_tail_inv(q * mass)
    } else {
        -q.ln() * sd * sd / -m
    };
    x.max(0.0)
}

/// Whether a cell at zero whose data term has gradient `g` and curvature `h` there could
/// gain by holding activity: the data term's quadratic gain at its Newton step `x = g / h`,
/// `g^2 / 2h`, beats the prior's cost `nu ln(1 + x / eps)`.
fn wants_activity(g: f64, h: f64, prior: &SparsityPrior) -> bool {
    if g.is_nan() || h.is_nan() || g <= 0.0 || h <= 0.0 {
        return false;
    }
    let (gain, y) = (g * g / (2.0 * h), g / (h * prior.eps));
    // ln(1 + y) >= y / (1 + y): most cells fail this bound without a logarithm.
    gain > prior.spike + prior.nu * y / (1.0 + y) && gain > prior.spike + prior.nu * y.ln_1p()
}

#[cfg(test)]
mod tests;
