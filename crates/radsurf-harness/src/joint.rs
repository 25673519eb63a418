//! The joint (model-driven) map of a scenario, and its score against the scenario's truth
//! (DESIGN.md's scoring keys `phantom_activity_fraction`, `count_rate_rel_rmse`, `areas`).

use crate::HarnessError;
use radsurf_map::tracker::ATTRIBUTION_RADIUS_M;
use radsurf_map::{
    locate_seeded, ActivityField, FoundSource, JointConfig, KnownSource, LocateConfig, Map,
    Reconstruction, Record,
};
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
}

/// The canonical joint map of every record `map` holds (the per-cell map `map` gives the
/// source fit its records and its second set of candidates), with settings `cfg` (usually
/// [`joint_config`]'s): the same records give the same bits, whatever their order.
pub fn canonical_with(
    s: &Scenario,
    map: &mut Map,
    cfg: &JointConfig,
) -> Result<Canonical, HarnessError> {
    let clock = std::time::Instant::now();
    let grid = crate::config::map_config(s)?.grid()?;
    let mut sorted: Vec<Record> = map.records().copied().collect();
    sorted.sort_by_key(Record::key);
    let mut found = Vec::new();
    let r = Reconstruction::solve_then(
        &sorted,
        &grid,
        &s.region,
        cfg,
        s.file.target.detection_limit_cps,
        |first| {
            found = find_sources(s, map, Some(&first.field()));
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
    Ok(Canonical {
        map: r,
        found,
        solve_s: clock.elapsed().as_secs_f64(),
        t_s: sorted.iter().map(|r| r.t1).fold(0.0, f64::max),
    })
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
