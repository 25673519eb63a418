//! The joint (model-driven) map of a scenario, and its score against the scenario's truth
//! (DESIGN.md's scoring keys `phantom_activity_fraction`, `count_rate_rel_rmse`, `areas`).

use crate::HarnessError;
use radsurf_map::change::{Change, ChangeConfig, Judged, Segment};
use radsurf_map::tracker::ATTRIBUTION_RADIUS_M;
use radsurf_map::{
    locate_seeded, ActivityField, Forget, FoundSource, JointConfig, KnownSource, LocateConfig, Map,
    Reconstruction, Record,
};
use radsurf_math::grid::Grid;
use radsurf_math::Point;
use radsurf_sim::Scenario;
use serde::Serialize;

/// The joint model's settings for a scenario's prior and detector.
pub fn joint_config(s: &Scenario) -> Result<JointConfig, HarnessError> {
    let f = &s.file;
    Ok(JointConfig::new(
        s.prior.alpha_max(),
        f.sensor.chi,
        f.sensor.standoff_m,
        f.sensor.background_cps,
    )?)
}

/// The canonical joint solve of `records` over the scenario's region and grid, with settings
/// `cfg` (usually [`joint_config`]'s).
pub fn reconstruct_with(
    s: &Scenario,
    records: &[Record],
    cfg: &JointConfig,
) -> Result<Reconstruction, HarnessError> {
    let grid = crate::config::map_config(s)?.grid()?;
    let mut sorted = records.to_vec();
    sorted.sort_by_key(Record::key);
    Ok(Reconstruction::solve(
        &sorted,
        &grid,
        &s.region,
        cfg,
        s.file.target.detection_limit_cps,
    )?)
}

/// The canonical joint map of a set of records, and the sources found on the way.
#[derive(Debug)]
pub struct Canonical {
    /// The reconstruction, its found sources held as points ([`Reconstruction::solve_then`]).
    pub map: Reconstruction,
    /// The sources found: the point-source fit of the records, started from the peaks of
    /// the first stage's map.
    pub found: Vec<FoundSource>,
    /// Wall seconds of the whole (both stages and the source fit between): not
    /// deterministic, reported only.
    pub solve_s: f64,
    /// The end of the latest record, simulated s: the time the map describes (and is
    /// scored at).
    pub t_s: f64,
    /// The changes the change test found, each centred where it forgot (oldest first by
    /// discovery).
    pub changes: Vec<Change>,
}

/// The canonical joint map of every record `map` holds (the per-cell map `map` gives the
/// source fit its records and its second set of candidates), with settings `cfg` (usually
/// [`joint_config`]'s): the same records give the same bits, whatever their order.
///
/// A world that changes (DESIGN.md, issue #14): records older than `map.memory_s` before the
/// newest count no more, and with `map.change_test` the solve is judged by the change test
/// ([`radsurf_map::change`]) on its own expected counts. Each alarm makes the next solve
/// forget, for the cells near the change, what the older records said ([`Forget`]), those
/// records holding the old world's activity there (from a solve of the older records alone
/// there) in their expected counts; the source fit leaves those older records out near it.
/// At most [`MAX_CHANGES`] changes are taken; the result is a function of the records.
pub fn canonical_with(
    s: &Scenario,
    map: &mut Map,
    cfg: &JointConfig,
) -> Result<Canonical, HarnessError> {
    let clock = std::time::Instant::now();
    let grid = crate::config::map_config(s)?.grid()?;
    let mut sorted: Vec<Record> = map.records().copied().collect();
    sorted.sort_by_key(Record::key);
    let t_s = sorted.iter().map(|r| r.t1).fold(0.0, f64::max);
    let mut source_map: Option<Map> = None;
    if let Some(m) = s.file.map.memory_s {
        let before = sorted.len();
        sorted.retain(|r| r.t1 >= t_s - m);
        if sorted.len() < before {
            source_map = Some(map_of(s, &sorted)?);
        }
    }
    let limit = s.file.target.detection_limit_cps;
    let change = s.file.map.change_test.then(ChangeConfig::default);
    let mut forget: Vec<Forget> = Vec::new();
    let mut changes: Vec<Change> = Vec::new();
    loop {
        let mut found = Vec::new();
        let m = source_map.as_mut().unwrap_or(&mut *map);
        let r = Reconstruction::solve_forgetting(
            &sorted,
            &grid,
            &s.region,
            cfg,
            limit,
            &forget,
            |first| {
                found = find_sources(s, m, Some(first));
                found
                    .iter()
                    .map(|f| KnownSource {
                        position: Point::new(f.position[0], f.position[1]),
                        activity: f.activity,
                        activity_sd: f.activity_sd,
                    })
                    .collect()
            },
        )?;
        // The sources the second stage held: the ones its cells and blocks did not explain
        // better without (`radsurf_map::joint`'s pruning), in the fit's order.
        found.retain(|f| {
            let at = Point::new(f.position[0], f.position[1]);
            r.sources().iter().any(|k| k.position == at)
        });
        let fresh = match change {
            Some(cc) if changes.len() < MAX_CHANGES => {
                // Records forgotten near a change are not evidence any more: their expected
                // counts hold the old world there by construction.
                let discs: Vec<(f64, Point, f64)> = forget
                    .iter()
                    .map(|f| (f.before_s, f.center, f.radius_m))
                    .collect();
                let segments: Vec<Segment> = sorted
                    .iter()
                    .zip(r.expected_counts())
                    .filter(|(rec, _)| !forgotten(rec, &discs))
                    .map(|(rec, &mu)| Segment {
                        p0: Point::new(rec.p0[0], rec.p0[1]),
                        p1: Point::new(rec.p1[0], rec.p1[1]),
                        t0: rec.t0,
                        duration: rec.t1 - rec.t0,
                        chi: rec.chi,
                        standoff: rec.standoff_m,
                        k: rec.counts as f64,
                        mu,
                    })
                    .collect();
                let held: Vec<Point> = found
                    .iter()
                    .map(|f| Point::new(f.position[0], f.position[1]))
                    .collect();
                let activity = cell_and_point_activity(&r.field(), &grid);
                let judged = Judged {
                    segments: &segments,
                    detection_limit: limit,
                    held: &held,
                    activity: &activity,
                    prior: cfg,
                };
                let last = radsurf_map::change::epoch_of(t_s, &cc);
                let mut known = changes.clone();
                let mut fresh = Vec::new();
                // Oldest first: a later alarm near an earlier one of this look is its echo.
                for c in radsurf_map::change::judge(&judged, 1..=last, &cc) {
                    if fresh.len() + changes.len() < MAX_CHANGES
                        && !radsurf_map::change::echoes(&c, &known, &cc)
                    {
                        known.push(c);
                        fresh.push((c, cc));
                    }
                }
                fresh
            }
            _ => Vec::new(),
        };
        if fresh.is_empty() {
            return Ok(Canonical {
                map: r,
                found,
                solve_s: clock.elapsed().as_secs_f64(),
                t_s,
                changes,
            });
        }
        // Where each change is: the activity this solve holds near its block, if any.
        let field = r.field();
        let discs: Vec<(Change, Point, f64)> = fresh
            .iter()
            .map(|&(c, cc)| (c, focus_of(&field, &grid, c.center, &cc), cc.forget_m))
            .collect();
        // The old world there, from the older records alone (the newer ones forget it).
        let mut mirror = forget.clone();
        for &(c, at, radius) in &discs {
            mirror.push(Forget {
                before_s: c.t_s,
                newer: true,
                center: at,
                radius_m: radius,
                frozen: disc_activity(&field, &grid, at, radius),
            });
        }
        let old = Reconstruction::solve_forgetting(
            &sorted,
            &grid,
            &s.region,
            cfg,
            limit,
            &mirror,
            |_| Vec::new(),
        )?;
        let old_field = old.field();
        drop(old);
        for (c, at, radius) in discs {
            forget.push(Forget {
                before_s: c.t_s,
                newer: false,
                center: at,
                radius_m: radius,
                frozen: disc_activity(&old_field, &grid, at, radius),
            });
            changes.push(Change { center: at, ..c });
        }
        // The source fit without the older records near a change, out to where they would
        // still hold a new source's activity down (or keep a removed one).
        let discs: Vec<(f64, Point, f64)> = forget
            .iter()
            .map(|f| (f.before_s, f.center, SOURCE_FIT_FORGET * f.radius_m))
            .collect();
        source_map = Some(map_of(s, &not_forgotten(&sorted, &discs))?);
    }
}

/// The most changes the canonical solve takes from the change test (each costs two more
/// solves).
pub const MAX_CHANGES: usize = 8;

/// The source fit leaves out the records older than a change this many times its
/// forgetting radius from it: with only the forgotten disc left out, the older records
/// around it, which the new source would still have reached, fitted it a fifth low.
pub const SOURCE_FIT_FORGET: f64 = 2.5;

/// The records a source fit may use after changes `discs` (`(since_s, centre, radius)`):
/// all but those that started before a change with their midpoint within its radius.
pub fn not_forgotten(records: &[Record], discs: &[(f64, Point, f64)]) -> Vec<Record> {
    records
        .iter()
        .filter(|rec| !forgotten(rec, discs))
        .copied()
        .collect()
}

/// Whether record `rec` started before one of the changes `discs` with its midpoint within
/// that change's radius.
fn forgotten(rec: &Record, discs: &[(f64, Point, f64)]) -> bool {
    let mid = midpoint(rec);
    discs
        .iter()
        .any(|&(t, c, r)| rec.t0 < t && (mid - c).norm() <= r)
}

/// The midpoint of a record's segment.
fn midpoint(rec: &Record) -> Point {
    Point::new(0.5 * (rec.p0[0] + rec.p1[0]), 0.5 * (rec.p0[1] + rec.p1[1]))
}

/// A per-cell map of the scenario holding `records`.
pub fn map_of(s: &Scenario, records: &[Record]) -> Result<Map, HarnessError> {
    let mut m = Map::new(crate::config::map_config(s)?)?;
    m.merge_all(records);
    Ok(m)
}

/// The activity-weighted centroid of `field`'s activity (cells and points) within a block's
/// reach of `c` (the attribution radius and the block's half diagonal), or `c` if none.
fn focus_of(field: &ActivityField, grid: &Grid, c: Point, cc: &ChangeConfig) -> Point {
    let r = ATTRIBUTION_RADIUS_M + cc.block_m * std::f64::consts::FRAC_1_SQRT_2;
    let (mut w, mut x, mut y) = (0.0, 0.0, 0.0);
    for (q, a) in cell_and_point_activity(field, grid) {
        if (q - c).norm() <= r {
            w += a;
            x += a * q.x;
            y += a * q.y;
        }
    }
    if w > 0.0 {
        Point::new(x / w, y / w)
    } else {
        c
    }
}

/// Every activity of `field` with its position: cells at their centres, points where they
/// are.
fn cell_and_point_activity(field: &ActivityField, grid: &Grid) -> Vec<(Point, f64)> {
    let mut out: Vec<(Point, f64)> = field
        .cells()
        .map(|(i, j, a)| (grid.center(i, j), a))
        .collect();
    out.extend(field.points().iter().map(|p| (p.0, p.1)));
    out
}

/// `field`'s activity of the cells within `radius` of `c`, by grid index (a point source
/// counts in the cell that holds it).
fn disc_activity(field: &ActivityField, grid: &Grid, c: Point, radius: f64) -> Vec<(usize, f64)> {
    let mut by_cell = std::collections::BTreeMap::<usize, f64>::new();
    for (q, a) in cell_and_point_activity(field, grid) {
        if let Some((i, j)) = grid.cell_of(q) {
            if (grid.center(i, j) - c).norm() <= radius {
                *by_cell.entry(j * grid.nx() + i).or_default() += a;
            }
        }
    }
    by_cell.into_iter().collect()
}

/// [`canonical_with`] the scenario's own settings.
pub fn canonical(s: &Scenario, map: &mut Map) -> Result<Canonical, HarnessError> {
    canonical_with(s, map, &joint_config(s)?)
}

/// The seeds a joint map gives the source fit: its clusters (cells within
/// [`ATTRIBUTION_RADIUS_M`] of the strongest untaken one) of at least half the scenario's
/// detection limit, strongest first.
pub fn seeds(s: &Scenario, field: &ActivityField) -> Vec<(Point, f64)> {
    field
        .peaks(
            ATTRIBUTION_RADIUS_M,
            0.5 * s.file.target.detection_limit_cps,
        )
        .into_iter()
        .map(|p| (p.position, p.activity))
        .collect()
}

/// The sources of `map`'s records: the point-source fit started from the peaks of the joint
/// map `joint` when there is one (then from the per-cell map's maxima), else from the
/// per-cell map's alone.
pub fn find_sources(
    s: &Scenario,
    map: &mut Map,
    joint: Option<&ActivityField>,
) -> Vec<FoundSource> {
    let seeds = joint.map(|f| seeds(s, f)).unwrap_or_default();
    // Not filtered by `radsurf_map::diffuse`: on patch_and_source (lawnmower, seed 1) it took
    // the real 300 cps source, seen from lanes metres away, for spread ground. A false source
    // on contaminated ground costs less than a lost one.
    locate_seeded(map, &LocateConfig::default(), &seeds)
}

/// The positions of the found sources localised to the scenario's target standard
/// deviations (`target.position_sd_m` in x and y, `target.activity_rel_sd`): the sources
/// whose surroundings the joint map's `cleared` layer counts as explained.
pub fn localised(s: &Scenario, found: &[FoundSource]) -> Vec<Point> {
    let t = &s.file.target;
    found
        .iter()
        .filter(|f| {
            f.position_sd[0] <= t.position_sd_m
                && f.position_sd[1] <= t.position_sd_m
                && f.activity_sd <= t.activity_rel_sd * f.activity
        })
        .map(|f| Point::new(f.position[0], f.position[1]))
        .collect()
}

/// One true point source against the reconstruction.
#[derive(Debug, Clone, Serialize)]
pub struct SourceScore {
    /// True position.
    pub position: [f64; 2],
    /// True activity.
    pub activity: f64,
    /// Estimated activity within 3 m of it.
    pub activity_within_3m: f64,
    /// The activity-weighted centroid of those cells, its distance to the truth.
    pub centroid_error_m: f64,
}

/// One true area against the reconstruction.
#[derive(Debug, Clone, Serialize)]
pub struct AreaScore {
    /// True total activity.
    pub total: f64,
    /// Estimated activity of the cells within half a cell of the area, over the true total,
    /// minus one.
    pub total_rel_error: f64,
    /// Intersection over union of the cells inside the area and the cells (away from point
    /// sources) estimated above half the area's activity per cell.
    pub iou: f64,
}

/// The reconstruction's score against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct JointScore {
    /// Estimated activity more than 3 m from every true source and every true area, over
    /// the true total.
    pub phantom_activity_fraction: f64,
    /// Root mean square of the relative error of the predicted count rate of a detector at
    /// rest over the cells of the region (every cell up to 10 000 of them, a regular stride
    /// beyond).
    pub count_rate_rel_rmse: f64,
    /// Per true point source.
    pub sources: Vec<SourceScore>,
    /// Per true area.
    pub areas: Vec<AreaScore>,
}

/// The per-cell model's map as an activity field: every region cell's posterior mean (the
/// prior's mean where nothing was measured), read by the scenario's detector out to the joint
/// model's reach.
pub fn cell_field(s: &Scenario, map: &mut Map) -> Result<ActivityField, HarnessError> {
    map.refresh();
    let g = *map.grid();
    let prior = map.config().prior;
    let mut cells = Vec::new();
    g.for_each_span(&s.region, None, |j, cols| {
        for i in cols {
            if let Some(c) = map.cell(i, j) {
                let (m, _) = prior.mean_std_unchecked(c.counts.max(0.0), c.exposure.max(0.0));
                cells.push((i, j, m));
            }
        }
    });
    Ok(ActivityField::new(
        g,
        cells,
        s.calibration(),
        joint_config(s)?.reach_m,
    ))
}

/// At most this many cells are sampled for the count-rate error (a regular stride over
/// larger regions).
const RATE_SAMPLES: usize = 10_000;

/// Scores field `f` against scenario `s`'s truth after every change of its world (the
/// world at the end of time; for a world that does not change, the world).
pub fn score(s: &Scenario, f: &ActivityField) -> JointScore {
    score_at(s, f, f64::INFINITY)
}

/// Scores field `f` against scenario `s`'s truth as it is at simulated time `t`: the sources
/// there then, where they are then, the areas there then.
pub fn score_at(s: &Scenario, f: &ActivityField, t: f64) -> JointScore {
    let g = *f.grid();
    let world = s.world();
    let cal = s.calibration();
    let truth = world.sources_at(t);
    let areas: Vec<usize> = (0..s.areas.len())
        .filter(|&k| s.area_timelines.get(k).is_none_or(|tl| tl.present(t)))
        .collect();
    let dist_to_area = |q: Point, k: usize| (s.areas[k].polygon.project(q) - q).norm();
    let true_total: f64 = truth.iter().map(|x| x.activity).sum::<f64>()
        + areas.iter().map(|&k| s.areas[k].total()).sum::<f64>();
    let mut phantom = 0.0;
    // The field's points count as activity of the cells that hold them.
    let mut held = std::collections::BTreeMap::<(usize, usize), f64>::new();
    for &(p, a) in f.points() {
        match g.cell_of(p) {
            Some(c) => *held.entry(c).or_default() += a,
            None => phantom += a,
        }
    }
    let at = |i: usize, j: usize| f.at(i, j) + held.get(&(i, j)).copied().unwrap_or(0.0);
    let cells = f
        .cells()
        .map(|(i, j, _)| (i, j))
        .chain(held.keys().copied())
        .collect::<std::collections::BTreeSet<_>>();
    for (i, j) in cells {
        let a = at(i, j);
        let q = g.center(i, j);
        let near_source = truth.iter().any(|x| (x.position - q).norm() <= 3.0);
        let near_area = areas.iter().any(|&k| dist_to_area(q, k) <= 3.0);
        if !near_source && !near_area {
            phantom += a;
        }
    }
    let region_cells = (s.region.area() / g.cell_area()).max(1.0);
    let stride = ((region_cells / RATE_SAMPLES as f64).sqrt().ceil() as usize).max(1);
    let (mut se, mut n) = (0.0, 0usize);
    g.for_each_span(&s.region, None, |j, cols| {
        if j % stride != 0 {
            return;
        }
        for i in cols.filter(|i| i % stride == 0) {
            let q = g.center(i, j);
            let want = world.rate_at(q, t, cal);
            let e = (f.count_rate(q) - want) / want;
            se += e * e;
            n += 1;
        }
    });
    let sources = truth
        .iter()
        .map(|x| SourceScore {
            position: [x.position.x, x.position.y],
            activity: x.activity,
            activity_within_3m: f.activity_within(x.position, 3.0),
            centroid_error_m: f
                .centroid_within(x.position, 3.0)
                .map_or(f64::INFINITY, |c| (c - x.position).norm()),
        })
        .collect();
    let half_cell = 0.5 * g.cell();
    let areas = areas
        .into_iter()
        .map(|k| {
            let a = &s.areas[k];
            let per_cell = a.surface_activity * g.cell_area();
            let mut est = 0.0;
            let (mut inter, mut union) = (0usize, 0usize);
            g.for_each_span(&s.region, None, |j, cols| {
                for i in cols {
                    let q = g.center(i, j);
                    let act = at(i, j);
                    if dist_to_area(q, k) <= half_cell {
                        est += act;
                    }
                    let inside = a.polygon.contains(q);
                    let away = truth.iter().all(|x| (x.position - q).norm() > 3.0);
                    let above = away && act >= 0.5 * per_cell;
                    inter += usize::from(inside && above);
                    union += usize::from(inside || above);
                }
            });
            AreaScore {
                total: a.total(),
                total_rel_error: est / a.total() - 1.0,
                iou: inter as f64 / union.max(1) as f64,
            }
        })
        .collect();
    JointScore {
        phantom_activity_fraction: phantom / true_total.max(1e-12),
        count_rate_rel_rmse: (se / n.max(1) as f64).sqrt(),
        sources,
        areas,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use radsurf_math::exposure::segment_exposure;
    use rand::SeedableRng;
    use rand_distr::Distribution;

    /// The quick scenario (40 m square, 2 cps background) with `extra` TOML before its robot.
    fn quick(extra: &str) -> Scenario {
        let text = std::fs::read_to_string(format!(
            "{}/../../deploy/scenarios/quick.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
        .replacen("[[robots]]", &format!("{extra}\n[[robots]]"), 1);
        Scenario::from_toml(&text).unwrap()
    }

    /// Noisy records of lanes 4 m apart from `y0` over the 40 m square at 1 m/s from time
    /// `t0`, over the sources `truth` present then, origin `origin`.
    fn lanes(y0: f64, truth: &[(Point, f64)], t0: f64, origin: u32, seed: u64) -> Vec<Record> {
        lanes_every(y0, 4.0, truth, t0, origin, seed)
    }

    /// [`lanes`] `spacing` apart.
    fn lanes_every(
        y0: f64,
        spacing: f64,
        truth: &[(Point, f64)],
        t0: f64,
        origin: u32,
        seed: u64,
    ) -> Vec<Record> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut out = Vec::new();
        let mut y = y0;
        let mut seq = 0u64;
        while y < 40.0 {
            for x in 0..40 {
                let (p0, p1) = (Point::new(x as f64, y), Point::new(x as f64 + 1.0, y));
                let mean = 2.0
                    + truth
                        .iter()
                        .map(|(q, a)| a * segment_exposure(*q, p0, p1, 1.0, 0.5))
                        .sum::<f64>();
                let t = t0 + seq as f64;
                out.push(Record {
                    origin,
                    seq,
                    t0: t,
                    t1: t + 1.0,
                    p0: [p0.x, p0.y],
                    p1: [p1.x, p1.y],
                    counts: rand_distr::Poisson::new(mean).unwrap().sample(&mut rng) as u64,
                    chi: 1.0,
                    standoff_m: 0.5,
                    background_cps: 2.0,
                });
                seq += 1;
            }
            y += spacing;
        }
        out
    }

    /// The canonical map of two passes over the static quick source, then two with `after`
    /// (the sources of the world by then), and its sources.
    fn two_worlds(s: &Scenario, after: &[(Point, f64)]) -> Canonical {
        let before = [(Point::new(25.0, 15.0), 150.0)];
        let mut map = Map::new(crate::config::map_config(s).unwrap()).unwrap();
        map.merge_all(&lanes(2.0, &before, 0.0, 1, 1));
        map.merge_all(&lanes(0.0, &before, 500.0, 2, 2));
        map.merge_all(&lanes(2.0, after, 1200.0, 3, 3));
        map.merge_all(&lanes(0.0, after, 1700.0, 4, 4));
        canonical(s, &mut map).unwrap()
    }

    /// Activity of `c`'s map farther than 3 m from every point of `truth`, and within 3 m of
    /// `p`.
    fn activity(c: &Canonical, truth: &[Point], p: Point) -> (f64, f64) {
        let f = c.map.field();
        let g = *f.grid();
        let (mut far, mut near) = (0.0, 0.0);
        for (q, a) in cell_and_point_activity(&f, &g) {
            if truth.iter().all(|t| (q - *t).norm() > 3.0) {
                far += a;
            }
            if (q - p).norm() <= 3.0 {
                near += a;
            }
        }
        (far, near)
    }

    #[test]
    fn the_canonical_map_notices_a_source_that_appeared_between_the_new_lanes() {
        // appearing_patrol seed 2 in small: ground cleared by lanes 4 m apart, then a source
        // appears and the next lanes pass it only 6 m off on either side (the onset test's
        // case: faint cells along the new lanes would explain their counts).
        let s = quick("");
        let new = (Point::new(20.0, 22.0), 300.0);
        let run = |s: &Scenario| {
            let mut map = Map::new(crate::config::map_config(s).unwrap()).unwrap();
            map.merge_all(&lanes(2.0, &[], 0.0, 1, 1));
            map.merge_all(&lanes_every(4.0, 12.0, &[new], 600.0, 2, 2));
            canonical(s, &mut map).unwrap()
        };
        let c = run(&s);
        // Centred where the solve first put activity near it; what it forgets covers it.
        let forget = ChangeConfig::default().forget_m;
        assert!(
            c.changes
                .iter()
                .any(|ch| ch.kind == radsurf_map::ChangeKind::Rise
                    && ch.t_s >= 600.0
                    && (ch.center - new.0).norm() < forget),
            "{:?}",
            c.changes
        );
        let (_, near) = activity(&c, &[new.0], new.0);
        let mut off = s.clone();
        off.file.map.change_test = false;
        let stale = run(&off);
        let (_, held) = activity(&stale, &[new.0], new.0);
        assert!(
            near > held + 0.2 * new.1,
            "{near} cps near it, {held} without the test"
        );
    }

    #[test]
    fn the_canonical_map_forgets_where_a_source_appeared_and_maps_it_from_the_new_records() {
        let old = (Point::new(25.0, 15.0), 150.0);
        let new = (Point::new(10.0, 31.0), 300.0);
        let s = quick("");
        let c = two_worlds(&s, &[old, new]);
        assert!(
            c.changes
                .iter()
                .any(|ch| ch.kind == radsurf_map::ChangeKind::Rise
                    && (ch.center - new.0).norm() < 3.0),
            "{:?}",
            c.changes
        );
        let (phantom, near) = activity(&c, &[old.0, new.0], new.0);
        assert!(
            (near - new.1).abs() < 0.1 * new.1,
            "{near} cps near the new source"
        );
        assert!(
            phantom < 0.05 * (old.1 + new.1),
            "{phantom} cps of phantom activity"
        );
        let (_, near_old) = activity(&c, &[old.0, new.0], old.0);
        assert!(
            (near_old - old.1).abs() < 0.1 * old.1,
            "{near_old} at the old source"
        );
        // Without the test, the older records hold the new source down.
        let mut off = s.clone();
        off.file.map.change_test = false;
        let stale = two_worlds(&off, &[old, new]);
        assert!(stale.changes.is_empty());
        let (_, held) = activity(&stale, &[old.0, new.0], new.0);
        assert!(held < near - 0.1 * new.1, "{held} vs {near}");
    }

    #[test]
    fn the_canonical_map_forgets_a_removed_source() {
        let old = (Point::new(25.0, 15.0), 150.0);
        let s = quick("");
        let c = two_worlds(&s, &[]);
        assert!(
            c.changes
                .iter()
                .any(|ch| ch.kind == radsurf_map::ChangeKind::Fall),
            "{:?}",
            c.changes
        );
        let (total, near) = activity(&c, &[], old.0);
        assert!(near < 10.0, "{near} cps where the source was");
        assert!(total < 20.0, "{total} cps in all");
        assert!(c.found.is_empty(), "{:?}", c.found);
    }

    #[test]
    fn with_a_memory_the_canonical_map_reads_the_recent_records_only() {
        let old = (Point::new(25.0, 15.0), 150.0);
        let mut s = quick("");
        let full = two_worlds(&s, &[old]);
        s.file.map.memory_s = Some(400.0);
        let recent = two_worlds(&s, &[old]);
        // The last pass (1700 s on, 400 records) alone: about a quarter of the entries.
        assert!(
            (recent.map.nonzeros as f64) < 0.35 * full.map.nonzeros as f64,
            "{} of {}",
            recent.map.nonzeros,
            full.map.nonzeros
        );
        assert!(
            recent
                .found
                .iter()
                .any(|f| (Point::new(f.position[0], f.position[1]) - old.0).norm() < 1.0),
            "{:?}",
            recent.found
        );
    }

    #[test]
    fn the_canonical_map_of_a_static_world_changes_nothing() {
        let old = (Point::new(25.0, 15.0), 150.0);
        let s = quick("");
        let c = two_worlds(&s, &[old]);
        assert!(c.changes.is_empty(), "{:?}", c.changes);
    }
}
