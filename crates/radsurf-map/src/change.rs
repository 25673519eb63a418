//! The change test of a map whose world may change (issue #14): do the recent records of a
//! neighbourhood agree with what its older records said, under one fitted map?
//!
//! **Blocks and epochs.** The plane is cut into square blocks ([`ChangeConfig::block_m`],
//! anchored at the origin) and time into epochs ([`ChangeConfig::epoch_s`], from time 0). A
//! record belongs to the epoch of its start and to the neighbourhood of every block whose
//! centre lies within [`ChangeConfig::reach_m`] of its segment's midpoint.
//!
//! **The test.** Let `K` be a set of records' counts and `M` their expected counts under the
//! map fitted to all the records held. For a block, epoch `e` (`K_new`, `M_new`) is compared
//! with the block's epochs before it since its last change (`K_old`, `M_old`). Whatever the
//! map, if the world did not change, both groups are Poisson with the map's means up to the
//! map's own error, so given `n = K_new + K_old`, `K_new` is binomial with
//! `p = M_new / (M_new + M_old)`. A change makes the map a compromise between the two, too high for one group and
//! too low for the other. The statistic is the likelihood ratio `G` of that binomial (a
//! chi-squared of one degree of freedom under no change). An alarm needs `G` at least
//! [`ChangeConfig::min_g`], the ratio of the two groups' observed-to-expected ratios beyond
//! [`ChangeConfig::min_ratio`] (either way), and at least [`ChangeConfig::min_excess`] counts
//! more or fewer than expected. Near a strong source a grid map is off by tens of per cent
//! at close range, which thousands of counts make "significant" without any change.
//!
//! **What an alarm does.** For the cells of the alarm's neighbourhood (within
//! [`ChangeConfig::forget_m`] of where the change is), the records that started before the
//! alarm's epoch lose their weight: those cells are estimated from the newer records alone,
//! and are uncleared until those say enough. The older records keep what the map held there
//! as a fixed part of their expected counts (the old world as last seen), so they go on
//! explaining their counts and clearing the ground around: retiring them whole would leave
//! the ground farther out (where a strong source is still felt, over hundreds of records)
//! pulling the new estimate down, or, for a removed source, phantoms around it. The record
//! set stays grow-only: what counts is a function of the records and their times.

use radsurf_math::Point;
use std::collections::BTreeMap;

mod onset;
pub use onset::{onsets, Segment};

/// The change test's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeConfig {
    /// Length of an epoch, seconds.
    pub epoch_s: f64,
    /// Side of a block, metres.
    pub block_m: f64,
    /// A block's neighbourhood: the records whose midpoint lies this close to its centre,
    /// metres. Wider than the block: a robot passing a new source a few metres off leaves
    /// its records in the blocks beside it, and the older records of one block are few
    /// where lanes ran between blocks.
    pub reach_m: f64,
    /// The cells this close to where a change is are estimated from the records after the
    /// alarm's epoch only, metres.
    pub forget_m: f64,
    /// The least likelihood-ratio statistic of an alarm (chi-squared, one degree of freedom).
    pub min_g: f64,
    /// The least factor between the two groups' observed-to-expected ratios.
    pub min_ratio: f64,
    /// The least difference between the new epoch's counts and what the old epochs' ratio
    /// would make of them, counts.
    pub min_excess: f64,
}

impl Default for ChangeConfig {
    /// One-minute epochs, 5 m blocks, forgetting within 8 m (a block's half diagonal, the
    /// reach of a record that sees a source strongly, and a metre). `G >= 40` is a chance of
    /// about 2e-10 per test: a 1 km² region of 40 000 blocks tested every minute would raise
    /// one false alarm in about four years if the map were exact. The ratio (3) and the
    /// excess (20 counts) stand for its error: a robot's own map read a close pass by
    /// long_strip's static 400 cps source at 0.41 of what it predicted (G 55), where a
    /// removal reads the background, a tenth or less of it.
    fn default() -> Self {
        Self {
            epoch_s: 60.0,
            block_m: 5.0,
            reach_m: 7.5,
            forget_m: 8.0,
            min_g: 40.0,
            min_ratio: 3.0,
            min_excess: 20.0,
        }
    }
}

/// Which way the counts went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ChangeKind {
    /// More counts than the older records said: something appeared or came near.
    Rise,
    /// Fewer: something was removed or went away.
    Fall,
}

impl ChangeKind {
    /// Lower-case name for people.
    pub fn name(self) -> &'static str {
        match self {
            ChangeKind::Rise => "rise",
            ChangeKind::Fall => "fall",
        }
    }
}

/// A change alarm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// The block's centre, metres (where forgetting is centred until the map holds activity
    /// near it: see the tracker's and the canonical map's use).
    pub center: Point,
    /// Start of the epoch whose records disagreed with the older ones, seconds: the change
    /// happened before the epoch ended.
    pub t_s: f64,
    /// Which way.
    pub kind: ChangeKind,
    /// The likelihood-ratio statistic.
    pub g: f64,
    /// The new records' observed-to-expected ratio over the old ones'.
    pub ratio: f64,
}

impl Change {
    /// Whether this alarm, forgetting within `radius_m` of its centre, takes the weight of
    /// a record with segment midpoint `mid` that started at `t0`.
    pub fn retires(&self, mid: Point, t0: f64, radius_m: f64) -> bool {
        t0 < self.t_s && (mid - self.center).norm() <= radius_m
    }
}

/// One record as the test sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// Midpoint of its segment.
    pub mid: Point,
    /// Start time, seconds.
    pub t0: f64,
    /// Counts.
    pub k: f64,
    /// Expected counts under the fitted map.
    pub mu: f64,
}

/// Sums of one block's records in one epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Sums {
    k: f64,
    m: f64,
    /// Records whose midpoint lies in the block itself.
    own: f64,
}

impl Sums {
    fn add(&mut self, o: Sums) {
        self.k += o.k;
        self.m += o.m;
        self.own += o.own;
    }
}

/// `x ln(x / y)`, with `0 ln 0 = 0`.
fn xlog(x: f64, y: f64) -> f64 {
    if x > 0.0 {
        x * (x / y).ln()
    } else {
        0.0
    }
}

/// The test of new against old counts (`k`, expected `m` each): an alarm's kind, `G` and
/// ratio, or `None`.
pub fn test(
    old: (f64, f64),
    new: (f64, f64),
    cfg: &ChangeConfig,
) -> Option<(ChangeKind, f64, f64)> {
    let (k_old, m_old) = old;
    let (k_new, m_new) = new;
    if !(m_old > 0.0 && m_new > 0.0) {
        return None;
    }
    let n = k_old + k_new;
    let p = m_new / (m_new + m_old);
    let g = 2.0 * (xlog(k_new, n * p) + xlog(k_old, n * (1.0 - p)));
    // Half a count on each side keeps an empty group's ratio finite.
    let ratio = ((k_new + 0.5) / m_new) / ((k_old + 0.5) / m_old);
    let excess = k_new - m_new * (k_old / m_old);
    let kind = if ratio > 1.0 {
        ChangeKind::Rise
    } else {
        ChangeKind::Fall
    };
    let strong = ratio >= cfg.min_ratio || ratio <= 1.0 / cfg.min_ratio;
    (g >= cfg.min_g && strong && excess.abs() >= cfg.min_excess).then_some((kind, g, ratio))
}

/// The block of point `p`.
fn block_of(p: Point, cfg: &ChangeConfig) -> (i64, i64) {
    (
        (p.x / cfg.block_m).floor() as i64,
        (p.y / cfg.block_m).floor() as i64,
    )
}

/// The epoch of time `t`.
pub fn epoch_of(t: f64, cfg: &ChangeConfig) -> i64 {
    (t / cfg.epoch_s).floor() as i64
}

/// The sums of every block's neighbourhood per epoch, through epoch `last`, keyed by
/// (block, epoch) in order.
fn bins(evidence: &[Evidence], last: i64, cfg: &ChangeConfig) -> Bins {
    let mut bins: BTreeMap<((i64, i64), i64), Sums> = BTreeMap::new();
    let span = (cfg.reach_m / cfg.block_m).ceil() as i64;
    for e in evidence {
        if !(e.mid.x.is_finite() && e.mid.y.is_finite() && e.t0.is_finite()) {
            continue;
        }
        let epoch = epoch_of(e.t0, cfg);
        if epoch > last {
            continue;
        }
        // Every block whose centre lies within the neighbourhood's reach of the record.
        let home = block_of(e.mid, cfg);
        for bx in home.0 - span..=home.0 + span {
            for by in home.1 - span..=home.1 + span {
                let c = Point::new(
                    (bx as f64 + 0.5) * cfg.block_m,
                    (by as f64 + 0.5) * cfg.block_m,
                );
                if (c - e.mid).norm() <= cfg.reach_m {
                    let own = f64::from(u8::from((bx, by) == home));
                    bins.entry(((bx, by), epoch)).or_default().add(Sums {
                        k: e.k,
                        m: e.mu,
                        own,
                    });
                }
            }
        }
    }
    bins
}

/// The alarms of `evidence` (the records still weighted, with their expected counts under
/// one fitted map) in epochs `epochs` (inclusive range; older epochs are the reference only).
/// Per block, each epoch is judged against all the block's epochs before it, and the
/// strongest alarm stands (the map must be solved again with what it forgets before later
/// epochs can be judged).
/// Alarms of one epoch closer than [`ChangeConfig::forget_m`] plus [`ChangeConfig::reach_m`]
/// to a stronger one are one change seen from two neighbourhoods: only the stronger is kept. The result is ordered by time,
/// then by place, and is a function of the set of records, not of their order.
pub fn detect(
    evidence: &[Evidence],
    epochs: std::ops::RangeInclusive<i64>,
    cfg: &ChangeConfig,
) -> Vec<Change> {
    detect_in(&bins(evidence, *epochs.end(), cfg), epochs, cfg)
}

/// Every block's sums per epoch, as [`bins`] makes them.
type Bins = BTreeMap<((i64, i64), i64), Sums>;

/// [`detect`] on the sums `bins` of its evidence.
fn detect_in(
    bins: &Bins,
    epochs: std::ops::RangeInclusive<i64>,
    cfg: &ChangeConfig,
) -> Vec<Change> {
    // Per block, its strongest alarm: under a map that compromises between two worlds, the
    // old world's epochs differ among themselves too (their records lie nearer or farther
    // from where the fit put the compromise), weakly; the change itself stands out.
    let mut alarms: Vec<(f64, Change)> = Vec::new();
    let mut block: Option<(i64, i64)> = None;
    let mut old = Sums::default();
    let mut best: Option<(f64, Change)> = None;
    for (&(b, epoch), &sums) in bins {
        if block != Some(b) {
            alarms.extend(best.take());
            block = Some(b);
            old = Sums::default();
        }
        if epochs.contains(&epoch) {
            if let Some((kind, g, ratio)) = test((old.k, old.m), (sums.k, sums.m), cfg) {
                if best.is_none_or(|(_, c)| g > c.g) {
                    let center = Point::new(
                        (b.0 as f64 + 0.5) * cfg.block_m,
                        (b.1 as f64 + 0.5) * cfg.block_m,
                    );
                    let t_s = epoch as f64 * cfg.epoch_s;
                    best = Some((
                        sums.own,
                        Change {
                            center,
                            t_s,
                            kind,
                            g,
                            ratio,
                        },
                    ));
                }
            }
        }
        old.add(sums);
    }
    alarms.extend(best.take());
    // One change seen from several blocks of one epoch: the strongest stands for it (of
    // equals, the one holding most of the new records itself).
    alarms.sort_by(|(oa, a), (ob, b)| {
        b.g.total_cmp(&a.g)
            .then(ob.total_cmp(oa))
            .then(a.t_s.total_cmp(&b.t_s))
            .then(a.center.x.total_cmp(&b.center.x))
            .then(a.center.y.total_cmp(&b.center.y))
    });
    one_per_place(alarms.into_iter().map(|(_, a)| a), cfg)
}

/// Of `strongest_first`, the alarms with no stronger one of the same epoch closer than
/// [`ChangeConfig::forget_m`] plus [`ChangeConfig::reach_m`] (one change seen from several
/// neighbourhoods), in [`by_time_then_place`] order.
fn one_per_place(
    strongest_first: impl IntoIterator<Item = Change>,
    cfg: &ChangeConfig,
) -> Vec<Change> {
    let mut kept: Vec<Change> = Vec::new();
    for a in strongest_first {
        if !kept
            .iter()
            .any(|k| k.t_s == a.t_s && (k.center - a.center).norm() <= cfg.forget_m + cfg.reach_m)
        {
            kept.push(a);
        }
    }
    kept.sort_by(by_time_then_place);
    kept
}

/// Alarms in order of time, then of place.
fn by_time_then_place(a: &Change, b: &Change) -> std::cmp::Ordering {
    a.t_s
        .total_cmp(&b.t_s)
        .then(a.center.x.total_cmp(&b.center.x))
        .then(a.center.y.total_cmp(&b.center.y))
}

/// What the map sees to judge change by: the records, the sources it holds, its activity
/// and its prior (the onset test's).
#[derive(Debug, Clone, Copy)]
pub struct Judged<'a> {
    /// The records still weighted, with their expected counts under the fitted map.
    pub segments: &'a [Segment],
    /// The weakest source that must not be missed, cps at 1 m.
    pub detection_limit: f64,
    /// Where the map holds sources.
    pub held: &'a [Point],
    /// The map's activities: `(place, cps at 1 m)` of every cell (or point) holding some.
    pub activity: &'a [(Point, f64)],
    /// The map's model and prior (what one unknown holding activity costs).
    pub prior: &'a crate::JointConfig,
}

/// Both change tests of epochs `epochs`: the block test ([`detect`]) and the onset test
/// ([`onsets`]); an onset that a block alarm already stands for ([`echoes`]) is one change.
/// Ordered by time, then place.
pub fn judge(
    map: &Judged<'_>,
    epochs: std::ops::RangeInclusive<i64>,
    cfg: &ChangeConfig,
) -> Vec<Change> {
    let evidence: Vec<Evidence> = map.segments.iter().map(Segment::evidence).collect();
    let bins = bins(&evidence, *epochs.end(), cfg);
    let mut found = detect_in(&bins, epochs.clone(), cfg);
    let blocks = found.len();
    for c in onset::onsets_in(
        &bins,
        map.segments,
        epochs,
        cfg,
        map.detection_limit,
        map.held,
        map.activity,
        map.prior,
    ) {
        if !echoes(&c, &found[..blocks], cfg) {
            found.push(c);
        }
    }
    found.sort_by(by_time_then_place);
    found
}

/// Whether alarm `c` is an echo of an earlier change in `known`: of the same epoch and
/// within [`ChangeConfig::forget_m`] of one (the same change seen again), or of the same kind
/// within twice that of one from an earlier epoch (what the forgetting itself leaves
/// unexplained around a change: a new source's first fit is a little off, and the records
/// around it then read above it). A change of the other kind there (a source that came and
/// went) is not an echo.
pub fn echoes(c: &Change, known: &[Change], cfg: &ChangeConfig) -> bool {
    known.iter().any(|o| {
        let d = (o.center - c.center).norm();
        (o.t_s == c.t_s && d <= cfg.forget_m)
            || (o.kind == c.kind && o.t_s <= c.t_s && d <= 2.0 * cfg.forget_m)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ChangeConfig {
        ChangeConfig::default()
    }

    /// `n` records a second apart from `t0` at `p`, `k` counts each, expected `mu`.
    fn run(p: Point, t0: f64, n: usize, k: f64, mu: f64) -> Vec<Evidence> {
        (0..n)
            .map(|i| Evidence {
                mid: p,
                t0: t0 + i as f64,
                k,
                mu,
            })
            .collect()
    }

    #[test]
    fn the_statistic_is_the_binomial_likelihood_ratio() {
        // Reference by hand: K_new = 30 of n = 40 where p = 0.25 (M_new = 10, M_old = 30):
        // G = 2 (30 ln(30 / 10) + 10 ln(10 / 30)) = 2 (30 - 10) ln 3 = 40 ln 3 = 43.94.
        let c = ChangeConfig {
            min_g: 0.0,
            min_ratio: 1.0,
            min_excess: 0.0,
            ..cfg()
        };
        let (kind, g, ratio) = test((10.0, 30.0), (30.0, 10.0), &c).unwrap();
        assert_eq!(kind, ChangeKind::Rise);
        approx::assert_relative_eq!(g, 40.0 * 3f64.ln(), max_relative = 1e-12);
        approx::assert_relative_eq!(ratio, (30.5 / 10.0) / (10.5 / 30.0), max_relative = 1e-12);
        // Agreement is no alarm: G = 0.
        let (_, g, _) = test((30.0, 30.0), (10.0, 10.0), &c).unwrap();
        assert!(g.abs() < 1e-12);
    }

    #[test]
    fn an_appearance_in_cleared_ground_raises_a_rise_and_nothing_else_does() {
        let p = Point::new(52.0, 18.0);
        // Ten minutes of background read as the map said (2 counts expected per record),
        // then a minute over a new source the map, fitted to all, explains only in part.
        let mut ev = run(p, 0.0, 600, 2.0, 2.0);
        ev.extend(run(p, 600.0, 20, 30.0, 8.0));
        // Elsewhere, a block where nothing happened.
        ev.extend(run(Point::new(12.0, 12.0), 0.0, 620, 2.0, 2.0));
        let alarms = detect(&ev, 1..=10, &cfg());
        assert_eq!(alarms.len(), 1, "{alarms:?}");
        let a = alarms[0];
        assert_eq!(a.kind, ChangeKind::Rise);
        assert_eq!(a.t_s, 600.0);
        assert_eq!(a.center, Point::new(52.5, 17.5));
        let r = cfg().forget_m;
        assert!(a.retires(p, 10.0, r));
        assert!(!a.retires(p, 600.0, r), "the new epoch's records stay");
        assert!(!a.retires(Point::new(30.0, 18.0), 10.0, r));
    }

    #[test]
    fn a_removal_raises_a_fall() {
        let p = Point::new(20.0, 20.0);
        let mut ev = run(p, 0.0, 300, 40.0, 30.0);
        ev.extend(run(p, 300.0, 30, 2.0, 20.0));
        let alarms = detect(&ev, 0..=5, &cfg());
        assert_eq!(alarms.len(), 1, "{alarms:?}");
        assert_eq!(alarms[0].kind, ChangeKind::Fall);
        assert_eq!(alarms[0].t_s, 300.0);
    }

    #[test]
    fn a_map_off_by_a_fifth_at_thousands_of_counts_is_no_alarm() {
        // Near a strong source the fitted map is off by tens of per cent where the robot
        // passes close: significant by G, but below the ratio that stands for a change.
        let p = Point::new(20.0, 20.0);
        let mut ev = run(p, 0.0, 300, 100.0, 100.0);
        ev.extend(run(p, 300.0, 30, 300.0, 250.0));
        let c = cfg();
        let (_, g, _) = test(
            (30000.0, 30000.0),
            (9000.0, 7500.0),
            &ChangeConfig {
                min_ratio: 1.0,
                ..c
            },
        )
        .unwrap();
        assert!(g > 40.0, "the premise: G alone would call it ({g})");
        assert!(detect(&ev, 0..=5, &c).is_empty());
    }

    #[test]
    fn epochs_outside_the_range_are_reference_only_and_order_does_not_matter() {
        let p = Point::new(52.0, 18.0);
        let mut ev = run(p, 0.0, 600, 2.0, 2.0);
        ev.extend(run(p, 600.0, 20, 30.0, 8.0));
        assert!(detect(&ev, 11..=20, &cfg()).is_empty());
        assert!(detect(&ev, 1..=9, &cfg()).is_empty());
        let forward = detect(&ev, 1..=10, &cfg());
        ev.reverse();
        assert_eq!(detect(&ev, 1..=10, &cfg()), forward);
    }

    #[test]
    fn a_later_alarm_of_the_same_kind_near_a_change_is_its_echo_and_the_other_kind_is_not() {
        let c = cfg();
        let first = Change {
            center: Point::new(10.0, 31.0),
            t_s: 1440.0,
            kind: ChangeKind::Rise,
            g: 700.0,
            ratio: 24.0,
        };
        let later = |kind, x| Change {
            center: Point::new(x, 37.5),
            t_s: 2040.0,
            kind,
            g: 42.0,
            ratio: 3.3,
        };
        assert!(echoes(&later(ChangeKind::Rise, 7.5), &[first], &c));
        assert!(!echoes(&later(ChangeKind::Fall, 7.5), &[first], &c));
        assert!(!echoes(&later(ChangeKind::Rise, 40.0), &[first], &c));
        assert!(echoes(
            &Change {
                center: Point::new(12.0, 31.0),
                ..first
            },
            &[first],
            &c
        ));
    }

    #[test]
    fn one_change_seen_from_neighbouring_blocks_is_one_alarm() {
        let mut ev = Vec::new();
        for p in [Point::new(51.0, 18.0), Point::new(56.0, 18.0)] {
            ev.extend(run(p, 0.0, 600, 2.0, 2.0));
            ev.extend(run(p, 600.0, 20, 30.0, 8.0));
        }
        assert_eq!(detect(&ev, 1..=10, &cfg()).len(), 1);
    }
}
