//! `radsurf map ...`: a scripted survey of a scenario, and the map's merge benchmark.

use crate::scenario_cmd;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use radsurf_harness::{joint, survey};
use radsurf_map::{JointSnapshot, Map, MapConfig, Overlay, Record};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::sensor::Performance;
use radsurf_math::{Point, Prior};
use std::path::PathBuf;
use std::time::Instant;

/// Subcommands of `radsurf map`.
#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Drive boustrophedon lanes over the scenario with the simulated hardware (no
    /// controller), then find the sources, score them and write a snapshot.
    Survey(SurveyArgs),
    /// Records merged per second (R = 10 m, 1 m cells) and the memory of a partly visited
    /// 1 km x 1 km map.
    BenchMerge(BenchArgs),
    /// The canonical joint solve of records read from a CSV (the columns `map survey
    /// --records-csv` writes, as the numpy MLEM peer does), scored against the scenario's
    /// truth.
    Reconstruct(ReconstructArgs),
}

/// Arguments of `radsurf map reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// Scenario file: region, cells, detector, prior, and the truth to score against
    /// (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// The records, CSV: origin,seq,t0,t1,x0,y0,x1,y1,counts.
    #[arg(long)]
    records: PathBuf,
    /// Write `joint.json` (the layers: activity, its upper 95% bound, predicted count rate,
    /// cleared, exposure) and their PNGs here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// The sparsity prior's strength, nats (default: the model's).
    #[arg(long)]
    nu: Option<f64>,
    /// The sparsity prior's scale, cps at 1 m (default: the model's).
    #[arg(long)]
    eps: Option<f64>,
    /// The prior's spike at zero, nats: what any activity costs a cell (default: the
    /// model's).
    #[arg(long)]
    spike: Option<f64>,
    /// Side of the blocks of uniform activity beside the cells after the first stage,
    /// metres; 0 for none (default: the model's, 4).
    #[arg(long)]
    block_m: Option<f64>,
    /// Solve the cells alone: the canonical map's first stage, without the source fit and
    /// the second stage that holds the found sources as points.
    #[arg(long)]
    cells_only: bool,
}

/// Arguments of `radsurf map survey`.
#[derive(Debug, Args)]
pub struct SurveyArgs {
    /// Scenario file (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Lane spacing in metres (default: half the sensing range).
    #[arg(long)]
    lane: Option<f64>,
    /// Write the snapshot (PNG layers and map.json) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every record of the survey to this CSV (the columns `map reconstruct` reads).
    #[arg(long)]
    records_csv: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Arguments of `radsurf map bench-merge`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Records to merge.
    #[arg(long, default_value_t = 20_000)]
    records: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs a `radsurf map` subcommand.
pub fn run(cmd: MapCommand) -> Result<()> {
    match cmd {
        MapCommand::Survey(a) => survey_cmd(a),
        MapCommand::BenchMerge(a) => bench(a),
        MapCommand::Reconstruct(a) => reconstruct(a),
    }
}

fn reconstruct(a: ReconstructArgs) -> Result<()> {
    let s = scenario_cmd::load(a.scenario.as_deref())?;
    let text = std::fs::read_to_string(&a.records)
        .with_context(|| format!("cannot read {}", a.records.display()))?;
    let records = radsurf_map::records_from_csv(&text, s.calibration())
        .with_context(|| format!("invalid records {}", a.records.display()))?;
    anyhow::ensure!(
        !records.is_empty(),
        "{} holds no record",
        a.records.display()
    );
    let mut cfg = joint::joint_config(&s)?;
    cfg.nu = a.nu.unwrap_or(cfg.nu);
    cfg.eps = a.eps.unwrap_or(cfg.eps);
    cfg.spike = a.spike.unwrap_or(cfg.spike);
    cfg.block_m = a.block_m.unwrap_or(cfg.block_m);
    let (r, found, solve_s) = if a.cells_only {
        let clock = Instant::now();
        let r = joint::reconstruct_with(&s, &records, &cfg)?;
        (r, Vec::new(), clock.elapsed().as_secs_f64())
    } else {
        let mut map = Map::new(radsurf_harness::config::map_config(&s)?)?;
        for r in &records {
            map.merge(r)
                .with_context(|| format!("record ({}, {})", r.origin, r.seq))?;
        }
        let c = joint::canonical_with(&s, &mut map, &cfg)?;
        (c.map, c.found, c.solve_s)
    };
    anyhow::ensure!(
        r.nonzeros > 0,
        "none of the {} records in {} sees a cell of scenario `{}`'s region (within the model's reach, {:.1} m): are they another scenario's?",
        records.len(),
        a.records.display(),
        s.file.name,
        r.config().reach_m
    );
    let latest = records.iter().map(|r| r.t1).fold(0.0, f64::max);
    let sc = joint::score_at(&s, &r.field(), latest);
    let limit = s.file.target.detection_limit_cps;
    let cleared = r.cells().filter(|c| c.2.p_above < 0.05).count();
    let snap = JointSnapshot::new(
        &s.file.name,
        &r,
        &s.region,
        limit,
        &joint::localised(&s, &found),
    );
    if let Some(dir) = &a.out {
        let overlay = Overlay {
            true_sources: s.sources.iter().map(|x| x.position).collect(),
            ..Overlay::default()
        };
        crate::sim_cmd::write_joint(dir, &snap, &overlay)?;
    }
    let v = serde_json::json!({
        "scenario": s.file.name,
        "model": "joint",
        "records": records.len(),
        "cells": r.cells().count(),
        "nonzeros": r.nonzeros,
        "reach_m": r.config().reach_m,
        "sweeps": r.sweeps,
        "converged": r.converged,
        "solve_s": solve_s,
        "stages": if a.cells_only { 1 } else { 2 },
        "found": found,
        "total_activity": r.total_activity(),
        "cleared_cells": cleared,
        "cleared_fraction": snap.cleared_fraction,
        "layers_digest": snap.digest,
        "detection_limit_cps": limit,
        "phantom_activity_fraction": sc.phantom_activity_fraction,
        "count_rate_rel_rmse": sc.count_rate_rel_rmse,
        "sources": sc.sources,
        "areas": sc.areas,
    });
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{} records, {} cells seen ({} model entries, reach {:.1} m): {} sweeps{} in {:.3} s; total activity {:.1}; phantom {:.3}; count-rate rel. RMSE {:.3}; {} of them cleared at {} cps, {:.1}% of the region",
            records.len(),
            r.cells().count(),
            r.nonzeros,
            r.config().reach_m,
            r.sweeps,
            if r.converged { "" } else { " (not converged)" },
            solve_s,
            r.total_activity(),
            sc.phantom_activity_fraction,
            sc.count_rate_rel_rmse,
            cleared,
            limit,
            100.0 * snap.cleared_fraction
        );
        for x in &sc.sources {
            println!(
                "source {:?} ({:.0} cps): {:.1} cps within 3 m, centroid {:.2} m off",
                x.position, x.activity, x.activity_within_3m, x.centroid_error_m
            );
        }
    }
    Ok(())
}

fn survey_cmd(a: SurveyArgs) -> Result<()> {
    let s = scenario_cmd::load(a.scenario.as_deref())?;
    let lane = a.lane.unwrap_or(s.file.sensor.range_m / 2.0);
    anyhow::ensure!(
        lane.is_finite() && lane > 0.0,
        "--lane must be a positive number of metres"
    );
    let t = Instant::now();
    let mut r = survey::run(&s, lane)?;
    let wall = t.elapsed().as_secs_f64();
    let stats = r.map.stats();
    if let Some(p) = &a.records_csv {
        std::fs::write(p, radsurf_map::records_to_csv(r.map.records()))
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (name, bytes) in survey::snapshot_files(&s.file.name, &s, &mut r) {
            let path = dir.join(name);
            std::fs::write(&path, bytes)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    if a.json {
        let v = serde_json::json!({
            "scenario": s.file.name,
            "sim_time_s": r.sim_time_s,
            "distance_m": r.distance_m,
            "records": stats.records,
            "fraction_at_target": stats.fraction_at_target,
            "mean_entropy_bits": stats.mean_entropy_bits,
            "sources": r.score,
            "found": r.found,
            "digest": r.map.digest_short(),
            "wall_s": wall,
        });
        println!("{v}");
    } else {
        println!(
            "{}: {} records over {:.0} m in {:.0} s simulated; {:.1}% of the region at target, mean entropy {:.2} bits",
            s.file.name,
            stats.records,
            r.distance_m,
            r.sim_time_s,
            100.0 * stats.fraction_at_target,
            stats.mean_entropy_bits
        );
        println!(
            "sources: {} true, {} found, precision {:.2}, recall {:.2}, position error {:.2} m, activity error {:.1}%",
            r.score.truth, r.score.found, r.score.precision, r.score.recall, r.score.mean_position_error_m, r.score.mean_activity_error_pct
        );
        for f in &r.found {
            println!(
                "  ({:.2} ± {:.2}, {:.2} ± {:.2}) m, {:.1} ± {:.1} cps at 1 m",
                f.position[0],
                f.position_sd[0],
                f.position[1],
                f.position_sd[1],
                f.activity,
                f.activity_sd
            );
        }
        if let Some(dir) = &a.out {
            println!("snapshot written to {}", dir.display());
        }
    }
    Ok(())
}

fn bench(a: BenchArgs) -> Result<()> {
    anyhow::ensure!(a.records > 0, "--records must be positive");
    let config = MapConfig {
        region: ConvexPolygon::rectangle(Point::origin(), Point::new(1000.0, 1000.0))?,
        cell_size: 1.0,
        prior: Prior::new(1.0, 1000.0)?,
        performance: Performance::new(10.0)?,
        target_bits: 3.0,
    };
    // Four robots on straight 1 m/s runs across part of the square, one record per second.
    let per = a.records / 4;
    let rs: Vec<Record> = (0..4u32)
        .flat_map(|o| {
            (0..per).map(move |s| {
                let lane = (s / 800) as f64;
                let y = 100.0 + 200.0 * f64::from(o) + 10.0 * lane;
                let x = 100.0 + (s % 800) as f64;
                Record {
                    origin: o + 1,
                    seq: s,
                    t0: s as f64,
                    t1: s as f64 + 1.0,
                    p0: [x, y],
                    p1: [x + 1.0, y],
                    counts: 2 + s % 5,
                    chi: 1.0,
                    standoff_m: 0.5,
                    background_cps: 2.0,
                }
            })
        })
        .collect();
    let mut map = Map::new(config)?;
    let t = Instant::now();
    map.merge_all(&rs);
    let merge_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let stats = map.stats();
    let refresh_s = t.elapsed().as_secs_f64();
    let rate = rs.len() as f64 / merge_s;
    let touched = stats.tiles * radsurf_map::map::TILE * radsurf_map::map::TILE;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "records": rs.len(),
                "records_per_sec": rate,
                "records_per_sec_with_refresh": rs.len() as f64 / (merge_s + refresh_s),
                "region_cells": stats.region_cells,
                "tiles": stats.tiles,
                "tile_bytes": map.tile_bytes(),
                "dense_bytes": stats.region_cells as usize * 25,
                "fraction_of_region_allocated": touched as f64 / stats.region_cells as f64,
            })
        );
    } else {
        println!(
            "{rate:.0} records/s merged ({:.0} with the entropy refresh); 1 km² map: {} tiles, {:.1} MB for {:.1}% of the region (dense would be {:.1} MB)",
            rs.len() as f64 / (merge_s + refresh_s),
            stats.tiles,
            map.tile_bytes() as f64 / 1e6,
            100.0 * touched as f64 / stats.region_cells as f64,
            stats.region_cells as f64 * 25.0 / 1e6
        );
    }
    Ok(())
}
