//! The onset test: did a point source appear where the older records said there was none?
//!
//! The block test ([`super::detect`]) compares sums of counts per neighbourhood. A new source
//! that the robots pass only at 5-10 m (a patrol's lanes beside it) raises the counts of many
//! neighbourhoods a little, and a map fitted to all the records can explain most of that
//! with faint activity near the new tracks, below what the older records would have
//! noticed cell by cell: the sums then agree (measured on appearing_patrol seed 2: block `G`
//! about 25, ratio 1.9, no alarm, the map holding 18 of the new 300 cps).
//!
//! This test uses the point-source model instead, which admits no such compromise. For a
//! candidate onset epoch `e` (time `tau`) and a candidate place `X`, with `s_r` the exposure
//! of record `r` to a unit source at `X` and `mu_r` its expected counts under the map:
//!
//! - *change*: a source at `X` of activity `a_N` (fitted to the records from `tau` on alone)
//!   that the older records did not see: `gain_N(X) = max_a sum_new [k ln(1 + a s / mu) - a s]`;
//! - *static*: a source present all along at the best place `X'` among the candidates, fitted
//!   to all the records: `gain_all(X')`.
//!
//! `G = 2 (max_X gain_N(X) - max_X' gain_all(X'))` is the likelihood ratio of a change over
//! the best static explanation of the same kind, both with the position free. A static source
//! first seen in the new epoch fits as well as a change (the old records did not reach it),
//! so it gives `G` near zero; an appearance on ground the older records passed over gives a
//! large `G`, since any static source that explains the new counts also predicts counts the
//! older records did not get. The alarm also needs the same checks as the block test: the
//! change's activity at least the detection limit, at least [`ChangeConfig::min_excess`]
//! counts that the older records would have seen from it, and at most
//! `1 / ChangeConfig::min_ratio` of those seen.
//!
//! **Removals** are the same test with the groups' roles swapped: a source fitted to the
//! records before `tau` alone, that the newer ones passing over its ground did not see,
//! against the same static explanations; the alarm is a fall. A map fitted to all the records
//! can talk itself out of a removed source (the newer records outnumber the older ones near
//! it) and then hold nothing there, so that the block test's sums agree: measured on carried
//! seed 1, where the source left its start at 600 s, no robot raised a fall in the hour, and
//! the canonical map, which keeps the older records, held a phantom of the source there
//! (count-rate error 0.37 at the end).
//!
//! Candidates: only where the block test's sums already lean up, or down for a removal (a
//! `G` of at least [`SCREEN_G`] in a neighbourhood), on a lattice of [`LATTICE_M`] around those blocks; not
//! within [`EXCLUDE_M`] of a source the map already holds (its own error at close range is
//! the block test's business).

use super::{bins, epoch_of, one_per_place, test, Bins, ChangeConfig, ChangeKind, Evidence};
use crate::change::Change;
use radsurf_math::exposure::segment_exposure;
use radsurf_math::Point;
use std::collections::BTreeMap;

/// Candidates lie on a square lattice of this spacing, metres.
pub const LATTICE_M: f64 = 2.0;
/// Records whose midpoint lies farther than this from a candidate are left out of its fit,
/// metres: a source's counts there are below a tenth of the background (`300 / 16^2`
/// against 2 cps) and its Fisher information negligible.
pub const RECORD_REACH_M: f64 = 16.0;
/// A neighbourhood's sums must lean up by at least this `G` for its surroundings to be
/// searched: cheap, and well below the alarm's own threshold.
pub const SCREEN_G: f64 = 10.0;
/// Candidates this close to a source the map holds are not searched, metres.
pub const EXCLUDE_M: f64 = 4.0;

/// The map's activity `activity` within `r` of `p`, away from the sources it holds (`held`):
/// the ground the test takes out of the expected counts, and the ground whose activity says
/// it is not empty.
fn ground_near<'a>(
    activity: &'a [(Point, f64)],
    held: &'a [Point],
    p: Point,
    r: f64,
) -> impl Iterator<Item = (Point, f64)> + 'a {
    activity.iter().copied().filter(move |&(q, a)| {
        a > 0.0 && (q - p).norm() <= r && !held.iter().any(|h| (*h - q).norm() <= EXCLUDE_M)
    })
}

/// One record as the onset test sees it: its segment, counts and expected counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start of the segment.
    pub p0: Point,
    /// End of the segment.
    pub p1: Point,
    /// Start time, seconds.
    pub t0: f64,
    /// Duration, seconds.
    pub duration: f64,
    /// Detector efficiency.
    pub chi: f64,
    /// Detector height, metres.
    pub standoff: f64,
    /// Counts.
    pub k: f64,
    /// Expected counts under the fitted map.
    pub mu: f64,
}

impl Segment {
    /// Midpoint of the segment.
    pub fn mid(&self) -> Point {
        Point::new(0.5 * (self.p0.x + self.p1.x), 0.5 * (self.p0.y + self.p1.y))
    }

    /// What the block test sees of it.
    pub fn evidence(&self) -> Evidence {
        Evidence {
            mid: self.mid(),
            t0: self.t0,
            k: self.k,
            mu: self.mu,
        }
    }
}

/// `max_{0 <= a <= amax} sum [k ln(1 + a s / mu) - a s]` over `(k, mu, s)`: the activity and
/// the gain in log likelihood of a source of exposures `s` over the map alone, within the
/// prior's interval (a candidate that the records barely reach would otherwise take any
/// activity at all to explain their excess).
fn fit(rows: &[(f64, f64, f64)], amax: f64) -> (f64, f64) {
    let (kk, ss): (f64, f64) = rows
        .iter()
        .fold((0.0, 0.0), |(a, b), &(k, _, s)| (a + k, b + s));
    let slope = |a: f64| -> (f64, f64) {
        let mut d1 = -ss;
        let mut d2 = 0.0;
        for &(k, mu, s) in rows {
            let m = mu + a * s;
            d1 += k * s / m;
            d2 -= k * s * s / (m * m);
        }
        (d1, d2)
    };
    if ss <= 0.0 || slope(0.0).0 <= 0.0 {
        return (0.0, 0.0);
    }
    // Concave: the root of the slope lies in (0, K / S] (the slope is below K / a - S).
    let (mut lo, mut hi) = (0.0, (kk / ss).min(amax));
    let mut a = hi / 2.0;
    if slope(hi).0 >= 0.0 {
        a = hi;
        lo = hi;
    }
    for _ in 0..60 {
        if lo == hi {
            break;
        }
        let (d1, d2) = slope(a);
        if d1 > 0.0 {
            lo = a;
        } else {
            hi = a;
        }
        let newton = a - d1 / d2;
        a = if d2 < 0.0 && newton > lo && newton < hi {
            newton
        } else {
            (lo + hi) / 2.0
        };
        if hi - lo <= 1e-9 * hi.max(1.0) || d1.abs() <= 1e-9 * ss {
            break;
        }
    }
    let gain = rows
        .iter()
        .map(|&(k, mu, s)| k * (a * s / mu).ln_1p() - a * s)
        .sum();
    (a, gain)
}

/// What one candidate's fits say for one onset epoch. "New" is the group the change's source
/// is fitted to (the records from the onset on; for a removal, those before it) and "old" the
/// group it must not have been seen by.
#[derive(Debug, Clone, Copy)]
struct Fits {
    /// Activity fitted to the newer records alone, and its gain over the map there.
    a_new: f64,
    gain_new: f64,
    /// Activity and gain of a source present all along, fitted to all.
    a_all: f64,
    gain_all: f64,
    /// Counts the older records would have had from the change's source, and what they had
    /// over the map.
    old_predicted: f64,
    old_excess: f64,
    /// The new records' observed and expected counts, the old ones' (with the change's
    /// source counted in both), for the ratio.
    new_k: f64,
    new_m: f64,
    old_k: f64,
    old_m: f64,
}

/// The fits at one candidate of its records `(k, base, exposure, in the "new" group)`.
fn fits(rows: &[(f64, f64, f64, bool)], amax: f64) -> Fits {
    let new: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter(|r| r.3)
        .map(|&(k, mu, e, _)| (k, mu, e))
        .collect();
    let all: Vec<(f64, f64, f64)> = rows.iter().map(|&(k, mu, e, _)| (k, mu, e)).collect();
    let (a_new, gain_new) = fit(&new, amax);
    let (a_all, gain_all) = fit(&all, amax);
    let mut f = Fits {
        a_new,
        gain_new,
        a_all,
        gain_all,
        old_predicted: 0.0,
        old_excess: 0.0,
        new_k: 0.0,
        new_m: 0.0,
        old_k: 0.0,
        old_m: 0.0,
    };
    for &(k, mu, e, is_new) in rows {
        let m = mu + a_new * e;
        if is_new {
            f.new_k += k;
            f.new_m += m;
        } else {
            f.old_k += k;
            f.old_m += m;
            f.old_excess += k - mu;
            f.old_predicted += a_new * e;
        }
    }
    f
}

/// The onset alarms of `segments` (the records still weighted, expected counts under one
/// fitted map) in epochs `epochs` (older ones are the reference only), of sources of at
/// least `min_activity`, away from the sources the map holds (`held`). At most one per
/// epoch and place, as the block test's; ordered by time, then place.
pub fn onsets(
    segments: &[Segment],
    epochs: std::ops::RangeInclusive<i64>,
    cfg: &ChangeConfig,
    min_activity: f64,
    held: &[Point],
    activity: &[(Point, f64)],
    prior: &crate::JointConfig,
) -> Vec<Change> {
    let evidence: Vec<Evidence> = segments.iter().map(Segment::evidence).collect();
    let bins = bins(&evidence, *epochs.end(), cfg);
    onsets_in(
        &bins,
        segments,
        epochs,
        cfg,
        min_activity,
        held,
        activity,
        prior,
    )
}

/// [`onsets`] with the block test's sums `bins` of the same records.
#[allow(clippy::too_many_arguments)]
pub(super) fn onsets_in(
    bins: &Bins,
    segments: &[Segment],
    epochs: std::ops::RangeInclusive<i64>,
    cfg: &ChangeConfig,
    min_activity: f64,
    held: &[Point],
    activity: &[(Point, f64)],
    prior: &crate::JointConfig,
) -> Vec<Change> {
    let cost = |x: f64| prior.prior_cost(x);
    let segments: Vec<&Segment> = segments
        .iter()
        .filter(|s| {
            let m = s.mid();
            m.x.is_finite()
                && m.y.is_finite()
                && s.t0.is_finite()
                && s.mu > 0.0
                && epoch_of(s.t0, cfg) <= *epochs.end()
        })
        .collect();
    // The screen: neighbourhoods whose epoch's sums lean up, per epoch.
    let screen = ChangeConfig {
        min_g: SCREEN_G,
        min_ratio: 1.0,
        ..*cfg
    };
    let mut leaning: BTreeMap<(i64, ChangeKind), Vec<Point>> = BTreeMap::new();
    let mut block = None;
    let mut old = (0.0, 0.0);
    for (&(b, epoch), sums) in bins {
        if block != Some(b) {
            block = Some(b);
            old = (0.0, 0.0);
        }
        if epochs.contains(&epoch) {
            if let Some((kind, _, _)) = test(old, (sums.k, sums.m), &screen) {
                leaning.entry((epoch, kind)).or_default().push(Point::new(
                    (b.0 as f64 + 0.5) * cfg.block_m,
                    (b.1 as f64 + 0.5) * cfg.block_m,
                ));
            }
        }
        old.0 += sums.k;
        old.1 += sums.m;
    }
    if leaning.is_empty() {
        return Vec::new();
    }
    // The records by the square of side RECORD_REACH_M their midpoint is in.
    let mut by_square: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    let square = |p: Point| {
        (
            (p.x / RECORD_REACH_M).floor() as i64,
            (p.y / RECORD_REACH_M).floor() as i64,
        )
    };
    for (i, s) in segments.iter().enumerate() {
        by_square.entry(square(s.mid())).or_default().push(i);
    }
    let near = |c: Point, r: f64| -> Vec<usize> {
        let span = (r / RECORD_REACH_M).ceil() as i64;
        let (sx, sy) = square(c);
        let mut out = Vec::new();
        for qx in sx - span..=sx + span {
            for qy in sy - span..=sy + span {
                for &i in by_square.get(&(qx, qy)).map_or(&[][..], |v| &v[..]) {
                    if (segments[i].mid() - c).norm() <= r {
                        out.push(i);
                    }
                }
            }
        }
        out.sort_unstable();
        out
    };
    let around = cfg.reach_m + cfg.block_m;
    let steps = (around / LATTICE_M).ceil() as i64;
    let mut base = vec![0.0; segments.len()];
    let mut alarms: Vec<Change> = Vec::new();
    for (&(epoch, kind), centres) in &leaning {
        let tau = epoch as f64 * cfg.epoch_s;
        // A removal is the same test with the two groups' roles swapped: a source that the
        // records before the onset saw and the newer ones, passing over its ground, did not.
        let fall = kind == ChangeKind::Fall;
        for &c in centres {
            // The disc around the block without the map's activity in it (but the sources it
            // holds): what the older records said of it, if nothing was there before.
            let disc: Vec<(Point, f64)> = ground_near(activity, held, c, around).collect();
            let records = near(c, around + RECORD_REACH_M);
            // Per record of `records` (by its index): expected counts without the disc.
            // The map's disc, as a gain over the disc left empty.
            let mut disc_gain = 0.0;
            for &i in &records {
                let s = segments[i];
                let inside: f64 = disc
                    .iter()
                    .map(|&(q, a)| {
                        a * s.chi * segment_exposure(q, s.p0, s.p1, s.duration, s.standoff)
                    })
                    .sum();
                // The model's own cells are these exposures; a little is kept, as a
                // background never reads zero.
                let b = (s.mu - inside).max(1e-3 * s.mu);
                disc_gain += s.k * (s.mu / b).ln() - (s.mu - b);
                base[i] = b;
            }
            // Gains are posterior: each unknown holding activity pays the prior.
            let disc_gain = disc_gain - disc.iter().map(|&(_, a)| cost(a)).sum::<f64>();
            let mut best_static = disc_gain.max(0.0);
            let rows_at = |x: Point| -> Vec<(f64, f64, f64, bool)> {
                records
                    .iter()
                    .filter(|&&i| (segments[i].mid() - x).norm() <= RECORD_REACH_M)
                    .map(|&i| {
                        let s = segments[i];
                        let e = s.chi * segment_exposure(x, s.p0, s.p1, s.duration, s.standoff);
                        (s.k, base[i], e, (s.t0 >= tau) != fall)
                    })
                    .collect()
            };
            // A source the map holds may be stronger than it holds it (a strong one first
            // approached, before the map has caught up): more of it is a static explanation
            // too, wherever the lattice lies.
            for &h in held {
                if (h - c).norm() <= around + RECORD_REACH_M {
                    let f = fits(&rows_at(h), prior.alpha_max);
                    if f.a_all > 0.0 {
                        best_static = best_static.max(f.gain_all - cost(f.a_all));
                    }
                }
            }
            let mut best: Option<(f64, Point, Fits)> = None;
            let (cx, cy) = (
                (c.x / LATTICE_M).round() as i64,
                (c.y / LATTICE_M).round() as i64,
            );
            for nx in cx - steps..=cx + steps {
                for ny in cy - steps..=cy + steps {
                    let x = Point::new(nx as f64 * LATTICE_M, ny as f64 * LATTICE_M);
                    if (x - c).norm() > around {
                        continue;
                    }
                    let f = fits(&rows_at(x), prior.alpha_max);
                    if f.a_all > 0.0 {
                        best_static = best_static.max(f.gain_all - cost(f.a_all));
                    }
                    // The test's premise is ground the map counts as empty: where it holds
                    // the detection limit or more (away from its sources) within the
                    // neighbourhood's reach, the older records said something is there, and
                    // changes of it are the block test's. On extended ground, a point fitted
                    // to new lanes across it beats every static point (measured: road_spill
                    // with the lawnmower, seeds 1 and 2, one and two false alarms, the first
                    // one's canonical map then at a count-rate error of 1.98, not 0.07).
                    let admissible = f.a_new >= min_activity
                        && f.old_predicted >= cfg.min_excess
                        && f.old_excess <= f.old_predicted / cfg.min_ratio
                        && !held.iter().any(|h| (*h - x).norm() <= EXCLUDE_M)
                        && ground_near(activity, held, x, around)
                            .map(|g| g.1)
                            .sum::<f64>()
                            < min_activity;
                    let gain = f.gain_new - cost(f.a_new);
                    if admissible && best.is_none_or(|(g, _, _)| gain > g) {
                        best = Some((gain, x, f));
                    }
                }
            }
            if let Some((gain, x, f)) = best {
                let g = 2.0 * (gain - best_static);
                if g >= cfg.min_g {
                    let ratio = ((f.new_k + 0.5) / f.new_m) / ((f.old_k + 0.5) / f.old_m);
                    alarms.push(Change {
                        center: x,
                        t_s: tau,
                        kind,
                        g,
                        ratio: if fall { 1.0 / ratio } else { ratio },
                    });
                }
            }
        }
    }
    // One change seen from several neighbourhoods: the strongest stands, as in the block test.
    alarms.sort_by(|a, b| {
        b.g.total_cmp(&a.g)
            .then(a.t_s.total_cmp(&b.t_s))
            .then(a.center.x.total_cmp(&b.center.x))
            .then(a.center.y.total_cmp(&b.center.y))
    });
    one_per_place(alarms, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BG: f64 = 2.0;

    /// One-second records along the lane from `a` to `b` at 1 m/s from `t0`, reading the
    /// background plus the sources `world` (those present at each record's time) exactly.
    fn lane(a: Point, b: Point, t0: f64, world: &dyn Fn(f64) -> Vec<(Point, f64)>) -> Vec<Segment> {
        let n = (b - a).norm().round() as usize;
        (0..n)
            .map(|i| {
                let p0 = a + (b - a) * (i as f64 / n as f64);
                let p1 = a + (b - a) * ((i + 1) as f64 / n as f64);
                let t = t0 + i as f64;
                let k = BG
                    + world(t)
                        .iter()
                        .map(|&(q, s)| s * segment_exposure(q, p0, p1, 1.0, 0.5))
                        .sum::<f64>();
                Segment {
                    p0,
                    p1,
                    t0: t,
                    duration: 1.0,
                    chi: 1.0,
                    standoff: 0.5,
                    k,
                    mu: BG,
                }
            })
            .collect()
    }

    /// A survey of the square [0, 40]^2 by lanes 10 m apart from time 0 (200 records), then
    /// from 600 s two lanes beside (20, 20): y = 24 and x = 27.
    fn records(world: &dyn Fn(f64) -> Vec<(Point, f64)>) -> Vec<Segment> {
        let mut out = Vec::new();
        for (n, y) in [0.0, 10.0, 20.0, 30.0, 40.0].into_iter().enumerate() {
            let t0 = 40.0 * n as f64;
            out.extend(lane(Point::new(0.0, y), Point::new(40.0, y), t0, world));
        }
        out.extend(lane(
            Point::new(0.0, 24.0),
            Point::new(40.0, 24.0),
            600.0,
            world,
        ));
        out.extend(lane(
            Point::new(27.0, 0.0),
            Point::new(27.0, 40.0),
            640.0,
            world,
        ));
        out
    }

    fn judge(segments: &[Segment], held: &[Point]) -> Vec<Change> {
        onsets(
            segments,
            1..=11,
            &ChangeConfig::default(),
            40.0,
            held,
            &[],
            &crate::JointConfig::new(1000.0, 1.0, 0.5, BG).unwrap(),
        )
    }

    #[test]
    fn a_source_appearing_beside_the_new_lanes_on_ground_the_survey_crossed_is_an_onset() {
        let x = Point::new(20.0, 20.0);
        let world = |t: f64| if t >= 600.0 { vec![(x, 300.0)] } else { vec![] };
        let alarms = judge(&records(&world), &[]);
        assert_eq!(alarms.len(), 1, "{alarms:?}");
        let a = alarms[0];
        assert_eq!((a.kind, a.t_s), (ChangeKind::Rise, 600.0));
        assert!((a.center - x).norm() <= LATTICE_M * 1.5, "{a:?}");
        assert!(a.g >= 40.0 && a.ratio > 3.0, "{a:?}");
        // The records' order changes no more than the sums' last bits.
        let mut reversed = records(&world);
        reversed.reverse();
        let b = judge(&reversed, &[]);
        assert_eq!((b.len(), b[0].center, b[0].t_s), (1, a.center, a.t_s));
        approx::assert_relative_eq!(b[0].g, a.g, max_relative = 1e-9);
    }

    #[test]
    fn a_source_removed_before_the_new_lanes_passed_beside_it_is_a_fall() {
        // The mirror image: the survey read a source at (20, 20) that was gone by 600 s,
        // and the map holds nothing there (a robot's map that the newer records talked out
        // of it: carried, seed 1, whose canonical map then kept a phantom at the start).
        // Judged as the tracker judges, an epoch at a time once it is complete, with the
        // records held by then (judged all at once, an epoch of the survey would count the
        // lanes of 600 s among its newer records, and find the fall too).
        let x = Point::new(20.0, 20.0);
        let world = |t: f64| if t < 600.0 { vec![(x, 300.0)] } else { vec![] };
        let segments = records(&world);
        let first = |held: &[Point]| {
            (1..=11).find_map(|e: i64| {
                let known: Vec<Segment> = segments
                    .iter()
                    .copied()
                    .filter(|s| s.t0 < (e + 1) as f64 * 60.0)
                    .collect();
                let cfg = ChangeConfig::default();
                let prior = crate::JointConfig::new(1000.0, 1.0, 0.5, BG).unwrap();
                let alarms = onsets(&known, e..=e, &cfg, 40.0, held, &[], &prior);
                (!alarms.is_empty()).then_some(alarms)
            })
        };
        let alarms = first(&[]).expect("a fall");
        assert_eq!(alarms.len(), 1, "{alarms:?}");
        let a = alarms[0];
        assert_eq!((a.kind, a.t_s), (ChangeKind::Fall, 600.0));
        assert!((a.center - x).norm() <= LATTICE_M * 1.5, "{a:?}");
        assert!(a.g >= 40.0 && a.ratio < 1.0 / 3.0, "{a:?}");
        // A source the map holds there is the block test's business.
        assert_eq!(first(&[x]), None);
    }

    #[test]
    fn a_static_source_first_seen_up_close_is_no_onset() {
        // The same lanes, and a source that was there all along where the survey passed
        // 6-8 m off (it read it, weakly); the new lanes pass 4 and 7 m from it.
        let world = |_t: f64| {
            vec![
                (Point::new(20.0, 28.0), 300.0),
                (Point::new(34.0, 15.0), 100.0),
            ]
        };
        assert!(judge(&records(&world), &[]).is_empty());
    }

    #[test]
    fn where_the_map_holds_the_limit_or_more_the_onset_test_is_silent() {
        // The appearance above, on ground where the map holds 45 cps spread over nine cells
        // (at least the 40 cps limit): the older records said something is there, and
        // changes of it are the block test's (a point fitted to new lanes across extended
        // ground beats every static point: road_spill's false alarms). With 35 cps there,
        // below the limit, the appearance is still an onset.
        let x = Point::new(20.0, 20.0);
        let world = |t: f64| if t >= 600.0 { vec![(x, 300.0)] } else { vec![] };
        let spread = |total: f64| -> Vec<(Point, f64)> {
            (-1..=1)
                .flat_map(|i| {
                    (-1..=1).map(move |j| {
                        (
                            Point::new(20.5 + f64::from(i), 20.5 + f64::from(j)),
                            total / 9.0,
                        )
                    })
                })
                .collect()
        };
        for (total, onsets_expected) in [(45.0, 0), (35.0, 1)] {
            let held = spread(total);
            let mut segments = records(&world);
            // Held all along: the records read it, and the map expects it.
            for s in &mut segments {
                let e: f64 = held
                    .iter()
                    .map(|&(q, a)| a * segment_exposure(q, s.p0, s.p1, s.duration, s.standoff))
                    .sum();
                s.mu += e;
                s.k += e;
            }
            let alarms = onsets(
                &segments,
                1..=11,
                &ChangeConfig::default(),
                40.0,
                &[],
                &held,
                &crate::JointConfig::new(1000.0, 1.0, 0.5, BG).unwrap(),
            );
            assert_eq!(
                alarms.len(),
                onsets_expected,
                "{total} cps held: {alarms:?}"
            );
        }
    }

    #[test]
    fn the_fit_is_the_poisson_maximum_with_an_offset() {
        // One record: k s / (mu + a s) = s gives a = (k - mu) / s.
        let (a, gain) = fit(&[(10.0, 2.0, 0.5)], 1000.0);
        approx::assert_relative_eq!(a, 16.0, max_relative = 1e-9);
        approx::assert_relative_eq!(gain, 10.0 * 5f64.ln() - 8.0, max_relative = 1e-9);
        // Two: k1 s1 / (m1 + a s1) + k2 s2 / (m2 + a s2) = s1 + s2 is a quadratic in a.
        let (k1, m1, s1, k2, m2, s2): (f64, f64, f64, f64, f64, f64) =
            (7.0, 2.0, 0.3, 3.0, 1.0, 0.1);
        let s = s1 + s2;
        // s (m1 + a s1)(m2 + a s2) = k1 s1 (m2 + a s2) + k2 s2 (m1 + a s1).
        let qa = s * s1 * s2;
        let qb = s * (m1 * s2 + m2 * s1) - k1 * s1 * s2 - k2 * s2 * s1;
        let qc = s * m1 * m2 - k1 * s1 * m2 - k2 * s2 * m1;
        let root = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        let (a, _) = fit(&[(k1, m1, s1), (k2, m2, s2)], 1000.0);
        approx::assert_relative_eq!(a, root, max_relative = 1e-8);
        // Fewer counts than the offset: no source.
        assert_eq!(fit(&[(1.0, 2.0, 0.5)], 1000.0), (0.0, 0.0));
        // At most the prior's upper bound: there the gain is the bound's.
        let (a, gain) = fit(&[(10.0, 2.0, 0.5)], 4.0);
        assert_eq!(a, 4.0);
        approx::assert_relative_eq!(gain, 10.0 * 2f64.ln() - 2.0, max_relative = 1e-12);
    }
}
