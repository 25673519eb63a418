//! The joint (model-driven) map of a scenario, and its score against the scenario's truth
//! (DESIGN.md's scoring keys `phantom_activity_fraction`, `count_rate_rel_rmse`, `areas`).

use crate::HarnessError;
use radsurf_map::{JointConfig, Reconstruction, Record};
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

/// The canonical joint solve of `records` over the scenario's region and grid.
pub fn reconstruct(s: &Scenario, records: &[Record]) -> Result<Reconstruction, HarnessError> {
    reconstruct_with(s, records, &joint_config(s)?)
}

/// [`reconstruct`] with other settings.
pub fn reconstruct_with(
    s: &Scenario,
    records: &[Record],
    cfg: &JointConfig,
) -> Result<Reconstruction, HarnessError> {
    let map = radsurf_map::Map::new(crate::config::map_config(s)?)?;
    let mut sorted = records.to_vec();
    sorted.sort_by_key(Record::key);
    Ok(Reconstruction::solve(
        &sorted,
        map.grid(),
        &s.region,
        cfg,
        s.file.target.detection_limit_cps,
    )?)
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
    /// rest over every cell of the region.
    pub count_rate_rel_rmse: f64,
    /// Per true point source.
    pub sources: Vec<SourceScore>,
    /// Per true area.
    pub areas: Vec<AreaScore>,
}

/// Scores `r` against scenario `s`'s truth.
pub fn score(s: &Scenario, r: &Reconstruction) -> JointScore {
    let g = *r.grid();
    let world = s.world();
    let cal = s.calibration();
    let dist_to_area = |q: Point, k: usize| (s.areas[k].polygon.project(q) - q).norm();
    let true_total: f64 = s.sources.iter().map(|x| x.activity).sum::<f64>()
        + s.areas.iter().map(|a| a.total()).sum::<f64>();
    let mut phantom = 0.0;
    for (i, j, c) in r.cells() {
        let q = g.center(i, j);
        let near_source = s.sources.iter().any(|x| (x.position - q).norm() <= 3.0);
        let near_area = (0..s.areas.len()).any(|k| dist_to_area(q, k) <= 3.0);
        if !near_source && !near_area {
            phantom += c.activity;
        }
    }
    let mut se = 0.0;
    let mut n = 0usize;
    g.for_each_span(&s.region, None, |j, cols| {
        for i in cols {
            let q = g.center(i, j);
            let t = world.rate(q, cal);
            let e = (r.count_rate(q) - t) / t;
            se += e * e;
            n += 1;
        }
    });
    let sources = s
        .sources
        .iter()
        .map(|x| {
            let (mut w, mut cx, mut cy) = (0.0, 0.0, 0.0);
            for (i, j, c) in r.cells() {
                let q = g.center(i, j);
                if (q - x.position).norm() <= 3.0 {
                    w += c.activity;
                    cx += c.activity * q.x;
                    cy += c.activity * q.y;
                }
            }
            let err = if w > 0.0 {
                (Point::new(cx / w, cy / w) - x.position).norm()
            } else {
                f64::INFINITY
            };
            SourceScore {
                position: [x.position.x, x.position.y],
                activity: x.activity,
                activity_within_3m: w,
                centroid_error_m: err,
            }
        })
        .collect();
    let half_cell = 0.5 * g.cell();
    let areas = (0..s.areas.len())
        .map(|k| {
            let a = &s.areas[k];
            let per_cell = a.surface_activity * g.cell_area();
            let mut est = 0.0;
            let (mut inter, mut union) = (0usize, 0usize);
            let mut truth_cells = 0usize;
            g.for_each_span(&s.region, None, |j, cols| {
                for i in cols {
                    let q = g.center(i, j);
                    let act = r.cell(i, j).map_or(0.0, |c| c.activity);
                    if dist_to_area(q, k) <= half_cell {
                        est += act;
                    }
                    let inside = a.polygon.contains(q);
                    let away = s.sources.iter().all(|x| (x.position - q).norm() > 3.0);
                    let above = away && act >= 0.5 * per_cell;
                    truth_cells += usize::from(inside);
                    inter += usize::from(inside && above);
                    union += usize::from(inside || above);
                }
            });
            let _ = truth_cells;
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
