//! `radsurf sim`: the lockstep simulation of a scenario, and `radsurf bench strategies` and
//! `radsurf bench speed`.

use crate::scenario_cmd;
use anyhow::{Context, Result};
use clap::Args;
use radsurf_harness::joint;
use radsurf_harness::joint::Canonical;
use radsurf_harness::lockstep::{self, Options, Outcome};
use radsurf_map::{JointLayer, JointSnapshot, Layer, Overlay, Snapshot};
use radsurf_sim::{MapModel, Scenario, Strategy};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `radsurf sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario file (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Strategy, replacing the scenario's: surf, lawnmower, lloyd or random.
    #[arg(long)]
    strategy: Option<Strategy>,
    /// Number of robots (the scenario's first, then more spread along the boundary).
    #[arg(long)]
    robots: Option<usize>,
    /// Seed of the detector noise, odometry and radio, replacing the scenario's.
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Write the final snapshot and a CSV time series here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Look for the sources every this many simulated seconds, for `t_sources_s` (each look
    /// is a full source fit: finer is slower; 0: only at the end).
    #[arg(long, default_value_t = 300.0)]
    sources_every: f64,
    /// Score the first robot's map against the truth every this many simulated seconds,
    /// for `series.csv` and `mean_count_rate_rel_rmse` (0: never).
    #[arg(long, default_value_t = 60.0)]
    score_every: f64,
    /// Solve the canonical joint map of every record so far (a snapshot) every this many
    /// simulated seconds and score it, for `series.csv` and
    /// `mean_snapshot_count_rate_rel_rmse` (a full solve each; 0: never). Joint model only.
    #[arg(long, default_value_t = 0.0)]
    snapshot_every: f64,
    /// Also solve the joint (model-driven) map of every record at the end and score it
    /// beside the robots' per-cell map (memory grows with records times the model's reach:
    /// about 0.5 GB for the default scenario's 6 000 records). Implied by `--model joint`.
    #[arg(long)]
    joint: bool,
    /// The map the robots build and steer by, replacing the scenario's `[map] model`: cell
    /// (the seed's per-cell model) or joint (the model-driven map).
    #[arg(long)]
    model: Option<MapModel>,
}

/// Loads the scenario with the overrides of the command line.
pub fn prepare(
    path: Option<&Path>,
    strategy: Option<Strategy>,
    robots: Option<usize>,
    model: Option<MapModel>,
) -> Result<Scenario> {
    let mut s = scenario_cmd::load(path)?;
    if let Some(m) = model {
        s.file.map.model = m;
    }
    if let Some(k) = strategy {
        s = s.with_strategy(k);
    }
    if let Some(n) = robots {
        s = s.with_robot_count(n).context("--robots")?;
    }
    Ok(s)
}

/// The summary object of a run (also printed by `swarm run`).
pub fn summary_json(o: &mut Outcome, wall_s: f64) -> serde_json::Value {
    let st = o.union.stats();
    serde_json::json!({
        "scenario": o.scenario,
        "strategy": o.strategy.name(),
        "complete": o.complete,
        "sim_time_s": o.sim_time_s,
        "fraction_at_target": st.fraction_at_target,
        "mean_entropy_bits": st.mean_entropy_bits,
        "sources": o.score,
        "found": o.found,
        "distance_m": o.distance_m,
        "escapes": o.escapes,
        "bytes_per_robot_per_s": o.bytes_per_robot_per_s,
        "records": st.records,
        "digests_agree": o.digests_agree,
        "digests": o.digests.iter().map(|(id, d)| (id.to_string(), serde_json::Value::from(d.clone()))).collect::<serde_json::Map<_, _>>(),
        "plan_versions": o.plan_versions.iter().map(|(id, v)| (id.to_string(), serde_json::Value::from(*v))).collect::<serde_json::Map<_, _>>(),
        "tick_us": tick_stats(&o.tick_us),
        "wall_s": wall_s,
        "mission_wall_s": o.mission_wall_s,
        "t_complete_s": o.t_complete_s,
        "t_sources_s": o.t_sources_s,
        "events": o.events,
        "alarms": o.alarms,
        "false_alarms": o.alarms.iter().filter(|a| a.false_alarm).count(),
        "false_alarms_per_hour": o.alarms.iter().filter(|a| a.false_alarm).count() as f64 * 3600.0 / o.sim_time_s.max(1e-9),
        "mean_count_rate_rel_rmse": mean_rmse(&o.series),
        "mean_snapshot_count_rate_rel_rmse": mean_snapshot_rmse(&o.series),
        "sim_s_per_wall_s": o.sim_time_s / o.mission_wall_s.max(1e-9),
    })
}

/// Adds the per-cell map's scores against the truth (DESIGN.md's `model`,
/// `phantom_activity_fraction`, `count_rate_rel_rmse`, `areas`) and, with `joint`, the joint
/// reconstruction of the same records scored the same way.
fn add_field_scores(
    v: &mut serde_json::Value,
    s: &Scenario,
    o: &mut Outcome,
    joint: bool,
) -> Result<Option<JointSnapshot>> {
    let model = s.file.map.model;
    v["model"] = model.name().into();
    let cell = joint::score_at(s, &joint::cell_field(s, &mut o.union)?, o.sim_time_s);
    v["phantom_activity_fraction"] = cell.phantom_activity_fraction.into();
    v["count_rate_rel_rmse"] = cell.count_rate_rel_rmse.into();
    v["areas"] = serde_json::to_value(&cell.areas)?;
    if joint || model == MapModel::Joint {
        let solved = o
            .joint
            .as_ref()
            .context("the run solved no joint map (lockstep Options::joint was not set)")?;
        let (snap, summary) = joint_of(s, solved, &o.found)?;
        if model == MapModel::Joint {
            // The robots' map is the joint one: its scores are the run's, and the per-cell
            // map of the same records is reported beside them.
            v["cell"] = serde_json::json!({
                "model": "cell",
                "phantom_activity_fraction": cell.phantom_activity_fraction,
                "count_rate_rel_rmse": cell.count_rate_rel_rmse,
                "areas": cell.areas,
            });
            for k in ["phantom_activity_fraction", "count_rate_rel_rmse", "areas"] {
                v[k] = summary[k].clone();
            }
            v["layers_digest"] = summary["layers_digest"].clone();
        }
        v["joint"] = summary;
        return Ok(Some(snap));
    }
    Ok(None)
}

/// A joint map's layers and its JSON summary (see [`joint_of`]).
pub type JointOf = (JointSnapshot, serde_json::Value);

/// The sources of `map`'s records and, with `joint`, its joint map's layers and summary
/// (as [`joint_of`]): the source fit then starts from the joint map's peaks.
pub fn sources_and_joint(
    s: &Scenario,
    map: &mut radsurf_map::Map,
    joint: bool,
) -> Result<(Vec<radsurf_map::FoundSource>, Option<JointOf>)> {
    if !joint {
        return Ok((joint::find_sources(s, map, None), None));
    }
    let j = joint::canonical(s, map)?;
    let snap = joint_of(s, &j, &j.found)?;
    Ok((j.found, Some(snap)))
}

/// The layers of the joint map `j`, and a JSON summary of it scored against the scenario's
/// truth, with `found` the sources whose surroundings count as explained.
pub fn joint_of(
    s: &Scenario,
    j: &Canonical,
    found: &[radsurf_map::FoundSource],
) -> Result<(JointSnapshot, serde_json::Value)> {
    let (r, solve_s) = (&j.map, j.solve_s);
    let sc = joint::score_at(s, &r.field(), j.t_s);
    let snap = JointSnapshot::new(
        &s.file.name,
        r,
        &s.region,
        s.file.target.detection_limit_cps,
        &joint::localised(s, found),
    );
    let summary = serde_json::json!({
        "model": "joint",
        "layers_digest": snap.digest,
        "cleared_region_fraction": snap.cleared_fraction,
        "explained_region_fraction": snap.explained_fraction,
        "solve_s": solve_s,
        "sweeps": r.sweeps,
        "converged": r.converged,
        "nonzeros": r.nonzeros,
        "phantom_activity_fraction": sc.phantom_activity_fraction,
        "count_rate_rel_rmse": sc.count_rate_rel_rmse,
        "sources": sc.sources,
        "areas": sc.areas,
        // What the change test found in these records: where the map forgot what older
        // records said, and since when.
        "changes": j.changes.iter().map(|c| serde_json::json!({
            "since_s": c.t_s,
            "at": [c.center.x, c.center.y],
            "kind": c.kind.name(),
            "g": c.g,
            "ratio": c.ratio,
        })).collect::<Vec<_>>(),
    });
    Ok((snap, summary))
}

/// The mission's mean of the sampled count-rate errors of the first robot's map, if any
/// were sampled.
pub fn mean_rmse(series: &[lockstep::Sample]) -> Option<f64> {
    mean_sampled(series, |x| x.count_rate_rel_rmse)
}

/// The mission's mean of the sampled count-rate errors of the snapshots (the canonical
/// joint map of the records so far), if any were sampled.
pub fn mean_snapshot_rmse(series: &[lockstep::Sample]) -> Option<f64> {
    mean_sampled(series, |x| x.snapshot_count_rate_rel_rmse)
}

/// The mean of one sampled value of the series, over the samples holding it.
fn mean_sampled(
    series: &[lockstep::Sample],
    value: impl Fn(&lockstep::Sample) -> Option<f64>,
) -> Option<f64> {
    let v: Vec<f64> = series.iter().filter_map(value).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Mean, median and 99th percentile of per-tick wall microseconds.
fn tick_stats(v: &[f64]) -> serde_json::Value {
    if v.is_empty() {
        return serde_json::Value::Null;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    serde_json::json!({"mean": s.iter().sum::<f64>() / s.len() as f64, "p50": q(0.5), "p99": q(0.99)})
}

/// Writes the snapshot (PNG layers with tracks and cells, map.json) and series.csv to `dir`.
pub fn write_out(dir: &Path, s: &Scenario, o: &mut Outcome) -> Result<Snapshot> {
    let overlay = Overlay {
        tracks: o.tracks.clone(),
        cells: o.cells.clone(),
        robots: o.positions.clone(),
        ids: o.ids.clone(),
        true_sources: s.sources.iter().map(|x| x.position).collect(),
    };
    let series: Vec<SeriesRow> = o
        .series
        .iter()
        .map(|x| SeriesRow {
            t: x.t,
            fraction_at_target: x.fraction_at_target,
            mean_entropy_bits: x.mean_entropy_bits,
            fraction_done: Some(x.fraction_done),
            count_rate_rel_rmse: x.count_rate_rel_rmse,
            snapshot_count_rate_rel_rmse: x.snapshot_count_rate_rel_rmse,
        })
        .collect();
    write_snapshot(dir, s, &mut o.union, &o.found, &overlay, &series)
}

/// One line of `series.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesRow {
    /// Simulated time, s.
    pub t: f64,
    /// Fraction of the region at the cell model's target (all records).
    pub fraction_at_target: f64,
    /// Mean cell-model entropy, bits.
    pub mean_entropy_bits: f64,
    /// Fraction of the region the first robot counts as done by its own model.
    pub fraction_done: Option<f64>,
    /// The first robot's map's count-rate error against the truth.
    pub count_rate_rel_rmse: Option<f64>,
    /// The snapshot's (the canonical joint map of the records so far) count-rate error.
    pub snapshot_count_rate_rel_rmse: Option<f64>,
}

/// Writes `map.json`, the PNG layers, `series.csv` (time, fraction at target, mean
/// entropy, fraction done, count-rate error; a blank where not sampled), the map's records
/// (`records.csv`) and the scenario they were taken under (`scenario.toml`) to `dir`, and
/// returns the snapshot.
pub fn write_snapshot(
    dir: &Path,
    s: &Scenario,
    map: &mut radsurf_map::Map,
    found: &[radsurf_map::FoundSource],
    overlay: &Overlay,
    series: &[SeriesRow],
) -> Result<Snapshot> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let snap = Snapshot::new(&s.file.name, map, found.to_vec());
    let write = |name: &str, bytes: &[u8]| -> Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))
    };
    write("map.json", snap.to_json().as_bytes())?;
    write(
        "records.csv",
        radsurf_map::records_to_csv(map.records()).as_bytes(),
    )?;
    write("scenario.toml", s.to_toml().as_bytes())?;
    for layer in Layer::ALL {
        write(&format!("{}.png", layer.name()), &snap.png(layer, overlay))?;
    }
    let mut csv = String::from(
        "t_s,fraction_at_target,mean_entropy_bits,fraction_done,count_rate_rel_rmse,snapshot_count_rate_rel_rmse\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for r in series {
        csv.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.t,
            r.fraction_at_target,
            r.mean_entropy_bits,
            opt(r.fraction_done),
            opt(r.count_rate_rel_rmse),
            opt(r.snapshot_count_rate_rel_rmse)
        ));
    }
    write("series.csv", csv.as_bytes())?;
    Ok(snap)
}

/// Writes `joint.json` and one PNG per layer of the joint map to `dir`.
pub fn write_joint(dir: &std::path::Path, snap: &JointSnapshot, overlay: &Overlay) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let write = |name: &str, bytes: &[u8]| -> Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))
    };
    write("joint.json", snap.to_json().as_bytes())?;
    for layer in JointLayer::ALL {
        write(
            &format!("{}.png", layer.name()),
            &snap.png(layer, overlay, &[]),
        )?;
    }
    Ok(())
}

pub(crate) fn progress(t: f64, total: f64, fraction: f64) {
    progress_alive(t, total, fraction, 0, 0);
}

/// The progress bar, with how many robots were heard lately (when `of > 0`).
pub(crate) fn progress_alive(t: f64, total: f64, fraction: f64, alive: usize, of: usize) {
    use std::sync::OnceLock;
    static BAR: OnceLock<indicatif::ProgressBar> = OnceLock::new();
    let bar = BAR.get_or_init(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(indicatif::ProgressStyle::with_template("{bar:40} {msg}").expect("template"));
        b
    });
    bar.set_position((fraction * 1000.0) as u64);
    let who = if of > 0 {
        format!(", {alive} of {of} robots alive")
    } else {
        String::new()
    };
    bar.set_message(format!(
        "{:5.1}% done, t = {t:.0} s of {total:.0} s{who}",
        fraction * 100.0
    ));
}

/// Runs `radsurf sim`.
pub fn run(a: SimArgs) -> Result<()> {
    let mut s = prepare(a.scenario.as_deref(), a.strategy, a.robots, a.model)?;
    anyhow::ensure!(
        a.sources_every.is_finite() && a.sources_every >= 0.0,
        "--sources-every must be a finite number of seconds >= 0, got {}",
        a.sources_every
    );
    anyhow::ensure!(
        a.score_every.is_finite() && a.score_every >= 0.0,
        "--score-every must be a finite number of seconds >= 0, got {}",
        a.score_every
    );
    anyhow::ensure!(
        a.snapshot_every.is_finite() && a.snapshot_every >= 0.0,
        "--snapshot-every must be a finite number of seconds >= 0, got {}",
        a.snapshot_every
    );
    if let Some(seed) = a.seed {
        s.file.seed = seed;
    }
    let show = !a.json && std::io::stderr().is_terminal();
    let opts = Options {
        series_every_s: 10.0,
        sources_every_s: a.sources_every,
        score_every_s: a.score_every,
        snapshot_every_s: a.snapshot_every,
        progress: show.then_some(progress as fn(f64, f64, f64)),
        joint: a.joint,
        ..Options::default()
    };
    let start = Instant::now();
    let mut o = lockstep::run(&s, &opts)?;
    let wall = start.elapsed().as_secs_f64();
    let cell = match &a.out {
        Some(dir) => Some(write_out(dir, &s, &mut o)?),
        None => None,
    };
    let mut v = summary_json(&mut o, wall);
    let snap = add_field_scores(&mut v, &s, &mut o, a.joint)?;
    if let (Some(dir), Some(cell), true) = (&a.out, &cell, s.geo.is_some()) {
        crate::gis_cmd::write_gis(dir, &s, &o.union, cell, &o.found, snap.as_ref())?;
    }
    if let (Some(dir), Some(snap)) = (&a.out, &snap) {
        let overlay = Overlay {
            tracks: o.tracks.clone(),
            cells: o.cells.clone(),
            robots: o.positions.clone(),
            ids: o.ids.clone(),
            true_sources: s.sources.iter().map(|x| x.position).collect(),
        };
        write_joint(dir, snap, &overlay)?;
    }
    if a.json {
        println!("{v}");
    } else {
        if show {
            eprintln!();
        }
        println!(
            "{} with {} robot(s), {}: {} after {:.0} s simulated ({:.1}% at target, mean entropy {:.2} bits), {:.0} m driven, {} escapes (drives to the nearest unfinished ground when the gradient stalls), {:.0} B/s per robot",
            s.file.name,
            s.robots.len(),
            s.file.control.strategy.name(),
            if o.complete { "complete" } else { "not complete" },
            o.sim_time_s,
            100.0 * v["fraction_at_target"].as_f64().unwrap_or(0.0),
            v["mean_entropy_bits"].as_f64().unwrap_or(0.0),
            o.distance_m,
            o.escapes,
            o.bytes_per_robot_per_s
        );
        println!(
            "sources: {} true, {} found, precision {:.2}, recall {:.2}, position error {:.2} m, activity error {:.1}%; digests {}; {:.0} simulated s per wall s in the mission",
            o.score.truth,
            o.score.found,
            o.score.precision,
            o.score.recall,
            o.score.mean_position_error_m,
            o.score.mean_activity_error_pct,
            if o.digests_agree { "agree" } else { "DIFFER" },
            o.sim_time_s / o.mission_wall_s.max(1e-9)
        );
        if let Some(dir) = &a.out {
            println!("snapshot and series written to {}", dir.display());
        }
    }
    Ok(())
}

/// Arguments of `radsurf bench strategies`.
#[derive(Debug, Args)]
pub struct StrategiesArgs {
    /// Write `strategies.md` and one `fraction_<scenario>.png` per scenario here.
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
    /// Scenario files (default: every shipped one).
    #[arg(long)]
    scenario: Vec<PathBuf>,
    /// Seeds to run each scenario with, comma-separated (default: the scenario's own). With
    /// several, the table holds means and how many runs completed.
    #[arg(long, value_delimiter = ',')]
    seeds: Vec<u64>,
    /// Also score the maps against the truth: the robots' per-cell map, and the joint map
    /// solved from the same records (a second table).
    #[arg(long)]
    joint: bool,
    /// The maps the robots build, comma-separated: cell, joint (default: each scenario's
    /// own). Each model runs every strategy.
    #[arg(long, value_delimiter = ',')]
    models: Vec<MapModel>,
    /// The strategies to run, comma-separated (default: all four).
    #[arg(long, value_delimiter = ',')]
    strategies: Vec<Strategy>,
    /// Look for the sources every this many simulated seconds, for the time from which
    /// they are right (a full source fit each: finer is slower; 0: only at the end).
    #[arg(long, default_value_t = 120.0)]
    sources_every: f64,
    /// Score the first robot's map every this many simulated seconds, for the mission's
    /// mean count-rate error (0: never). The default is `sim`'s, the cadence of its
    /// `series.csv`: sampled every 300 s, weak_strong's surf runs scored 0.435 on the mean,
    /// every 60 s 5.85 (a few minutes of a strong source in the wrong place, docs/strategies.md).
    #[arg(long, default_value_t = 60.0)]
    score_every: f64,
    /// Solve and score the canonical joint map of every record so far (a snapshot) every
    /// this many simulated seconds, for the mission's mean count-rate error of the
    /// snapshots (a full solve each; 0: never). Joint model only.
    #[arg(long, default_value_t = 0.0)]
    snapshot_every: f64,
}

/// What the maps of one strategy's runs on one scenario scored against the truth.
#[derive(Debug, Default)]
struct FieldTally {
    runs: usize,
    /// Σ of the per-cell map's phantom fraction and count-rate error.
    cell_phantom: f64,
    cell_rmse: f64,
    /// Σ of the joint map's.
    joint_phantom: f64,
    joint_rmse: f64,
    /// Σ |activity within 3 m / truth - 1| over sources, and how many.
    activity_error: f64,
    sources: usize,
    /// Σ |area total error| over areas, and how many.
    area_error: f64,
    areas: usize,
    /// Σ joint solve time.
    solve_s: f64,
}

impl FieldTally {
    fn add(&mut self, s: &Scenario, o: &mut Outcome) -> Result<()> {
        let cell = joint::score_at(s, &joint::cell_field(s, &mut o.union)?, o.sim_time_s);
        let solved = o
            .joint
            .as_ref()
            .context("a run scored without its joint map")?;
        let j = joint::score_at(s, &solved.map.field(), o.sim_time_s);
        self.solve_s += solved.solve_s;
        self.runs += 1;
        self.cell_phantom += cell.phantom_activity_fraction;
        self.cell_rmse += cell.count_rate_rel_rmse;
        self.joint_phantom += j.phantom_activity_fraction;
        self.joint_rmse += j.count_rate_rel_rmse;
        for x in &j.sources {
            self.activity_error += (x.activity_within_3m / x.activity - 1.0).abs();
            self.sources += 1;
        }
        for a in &j.areas {
            self.area_error += a.total_rel_error.abs();
            self.areas += 1;
        }
        Ok(())
    }

    fn row(&self, scenario: &str, robots: usize, strategy: &str) -> String {
        let n = self.runs.max(1) as f64;
        let mean = |v: f64, k: usize| {
            if k > 0 {
                format!("{:.3}", v / k as f64)
            } else {
                "-".into()
            }
        };
        format!(
            "| {scenario} | {robots} | {strategy} | {:.1} / {:.1} | {:.3} / {:.3} | {} | {} | {:.1} |\n",
            self.cell_phantom / n,
            self.cell_rmse / n,
            self.joint_phantom / n,
            self.joint_rmse / n,
            mean(self.activity_error, self.sources),
            mean(self.area_error, self.areas),
            self.solve_s / n,
        )
    }
}

/// The shipped scenarios, embedded so that the benchmark runs from any directory.
const SHIPPED: [(&str, &str); 7] = [
    ("default", radsurf_sim::DEFAULT_SCENARIO),
    (
        "hexagon",
        include_str!("../../../deploy/scenarios/hexagon.toml"),
    ),
    (
        "weak_strong",
        include_str!("../../../deploy/scenarios/weak_strong.toml"),
    ),
    (
        "close_pair",
        include_str!("../../../deploy/scenarios/close_pair.toml"),
    ),
    (
        "long_strip",
        include_str!("../../../deploy/scenarios/long_strip.toml"),
    ),
    (
        "road_spill",
        include_str!("../../../deploy/scenarios/road_spill.toml"),
    ),
    (
        "patch_and_source",
        include_str!("../../../deploy/scenarios/patch_and_source.toml"),
    ),
];

/// What one strategy did on one scenario over the seeds.
#[derive(Debug, Default)]
struct Tally {
    runs: usize,
    complete: usize,
    /// Σ completion time (or the limit) and Σ time to 90% at target (or the limit).
    time_s: f64,
    t90_s: f64,
    /// Runs that never reached 90%.
    t90_missed: usize,
    fraction: f64,
    matched: usize,
    truth: usize,
    position_error: f64,
    located: usize,
    distance_m: f64,
    escapes: u64,
    wall_s: f64,
    /// Σ `t_sources_s` (or the run's time when never), and runs where it was never met.
    t_sources_s: f64,
    t_sources_missed: usize,
    /// Σ of the mission's mean count-rate error of the first robot's map, and runs sampled.
    mean_rmse: f64,
    rmse_runs: usize,
    /// Σ of the mission's mean count-rate error of the snapshots, and runs sampled.
    snapshot_rmse: f64,
    snapshot_runs: usize,
    /// Σ final phantom fraction and count-rate error of the robots' model's map.
    phantom: f64,
    final_rmse: f64,
}

impl Tally {
    /// Adds one run.
    fn add(&mut self, s: &Scenario, o: &mut Outcome) -> Result<()> {
        let t90 = o
            .series
            .iter()
            .find(|x| x.fraction_done >= 0.9)
            .map(|x| x.t);
        self.runs += 1;
        self.complete += usize::from(o.complete);
        self.time_s += o.t_complete_s.unwrap_or(o.sim_time_s);
        self.t90_s += t90.unwrap_or(o.sim_time_s);
        self.t90_missed += usize::from(t90.is_none());
        self.fraction += o.series.last().map_or(0.0, |x| x.fraction_done);
        self.matched += o.score.matched;
        self.truth += o.score.truth;
        if o.score.matched > 0 {
            self.position_error += o.score.mean_position_error_m;
            self.located += 1;
        }
        self.distance_m += o.distance_m;
        self.escapes += o.escapes;
        self.t_sources_s += o.t_sources_s.unwrap_or(o.sim_time_s);
        self.t_sources_missed += usize::from(o.t_sources_s.is_none());
        if let Some(m) = mean_rmse(&o.series) {
            self.mean_rmse += m;
            self.rmse_runs += 1;
        }
        if let Some(m) = mean_snapshot_rmse(&o.series) {
            self.snapshot_rmse += m;
            self.snapshot_runs += 1;
        }
        let field = match (s.file.map.model, &o.joint) {
            (MapModel::Cell, _) => joint::cell_field(s, &mut o.union)?,
            (MapModel::Joint, Some(j)) => j.map.field(),
            (MapModel::Joint, None) => anyhow::bail!("a joint run without its joint map"),
        };
        let sc = joint::score_at(s, &field, o.sim_time_s);
        self.phantom += sc.phantom_activity_fraction;
        self.final_rmse += sc.count_rate_rel_rmse;
        Ok(())
    }

    fn row(&self, scenario: &str, robots: usize, model: &str, strategy: &str) -> String {
        let n = self.runs.max(1) as f64;
        let bound = |v: f64, missed: bool| {
            if missed {
                format!("> {:.0}", v / n)
            } else {
                format!("{:.0}", v / n)
            }
        };
        format!(
            "| {scenario} | {robots} | {model} | {strategy} | {} / {} | {} | {} | {} | {:.3} | {} | {} | {:.3} / {:.3} | {} / {} | {} | {:.0} | {:.0} | {:.1} |\n",
            self.complete,
            self.runs,
            bound(self.time_s, self.complete < self.runs),
            bound(self.t_sources_s, self.t_sources_missed > 0),
            bound(self.t90_s, self.t90_missed > 0),
            self.fraction / n,
            if self.rmse_runs > 0 {
                format!("{:.3}", self.mean_rmse / self.rmse_runs as f64)
            } else {
                "-".into()
            },
            if self.snapshot_runs > 0 {
                format!("{:.3}", self.snapshot_rmse / self.snapshot_runs as f64)
            } else {
                "-".into()
            },
            self.phantom / n,
            self.final_rmse / n,
            self.matched,
            self.truth,
            if self.located > 0 {
                format!("{:.2}", self.position_error / self.located as f64)
            } else {
                "-".into()
            },
            self.distance_m / n,
            self.escapes as f64 / n,
            self.wall_s,
        )
    }
}

/// Runs every strategy on every scenario; writes the table and the plots.
pub fn strategies(a: StrategiesArgs) -> Result<()> {
    let scenarios: Vec<Scenario> = if a.scenario.is_empty() {
        SHIPPED
            .iter()
            .map(|(n, t)| Scenario::from_toml(t).with_context(|| format!("shipped scenario {n}")))
            .collect::<Result<_>>()?
    } else {
        a.scenario
            .iter()
            .map(|p| scenario_cmd::load(Some(p)))
            .collect::<Result<_>>()?
    };
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut fields_md = String::from("| scenario | robots | strategy | per-cell map: phantom / count-rate RMSE | joint map of the same records: phantom / count-rate RMSE | joint: source activity within 3 m, mean abs. rel. error | joint: area total, mean abs. rel. error | joint solve (s) |\n|---|---|---|---|---|---|---|---|\n");
    let mut md = String::from("| scenario | robots | model | strategy | complete | time (s) | sources right from (s) | 90% done (s) | done | mean count-rate RMSE along | the same, snapshots | final phantom / count-rate RMSE | sources found / true | position error (m) | distance (m) | escapes | wall (s) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for s in &scenarios {
        let seeds = if a.seeds.is_empty() {
            vec![s.file.seed]
        } else {
            a.seeds.clone()
        };
        let mut curves = Vec::new();
        let models = if a.models.is_empty() {
            vec![s.file.map.model]
        } else {
            a.models.clone()
        };
        let strategies = if a.strategies.is_empty() {
            Strategy::ALL.to_vec()
        } else {
            a.strategies.clone()
        };
        for &model in &models {
            for &k in &strategies {
                let mut tally = Tally::default();
                let mut fields = FieldTally::default();
                for (n, &seed) in seeds.iter().enumerate() {
                    let mut sk = s.clone().with_strategy(k);
                    sk.file.seed = seed;
                    sk.file.map.model = model;
                    let t = Instant::now();
                    let mut o = lockstep::run(
                        &sk,
                        &Options {
                            series_every_s: 30.0,
                            sources_every_s: a.sources_every,
                            score_every_s: a.score_every,
                            snapshot_every_s: a.snapshot_every,
                            joint: a.joint,
                            ..Options::default()
                        },
                    )?;
                    tally.wall_s += t.elapsed().as_secs_f64();
                    tally.add(&sk, &mut o)?;
                    if a.joint {
                        fields.add(&sk, &mut o)?;
                    }
                    if n == 0 {
                        curves.push((
                            format!("{} {}", model.name(), k.name()),
                            o.series.iter().map(|x| (x.t, x.fraction_done)).collect(),
                        ));
                    }
                    eprintln!(
                        "{} / {} / {} / seed {seed}: {}",
                        s.file.name,
                        model.name(),
                        k.name(),
                        if o.complete {
                            format!(
                                "complete at {:.0} s",
                                o.t_complete_s.unwrap_or(o.sim_time_s)
                            )
                        } else {
                            format!(
                                "{:.3} done",
                                o.series.last().map_or(0.0, |x| x.fraction_done)
                            )
                        }
                    );
                }
                md.push_str(&tally.row(&s.file.name, s.robots.len(), model.name(), k.name()));
                if a.joint {
                    fields_md.push_str(&fields.row(
                        &s.file.name,
                        s.robots.len(),
                        &format!("{} {}", model.name(), k.name()),
                    ));
                }
            }
        }
        let png = radsurf_map::plot_fractions(
            &format!(
                "FRACTION DONE: {} (SEED {})",
                s.file.name.to_uppercase(),
                seeds[0]
            ),
            "SIMULATED TIME (S)",
            &curves,
        );
        let p = a.out.join(format!("fraction_{}.png", s.file.name));
        std::fs::write(&p, png).with_context(|| format!("cannot write {}", p.display()))?;
        // The table so far, after every scenario: a long benchmark stopped early keeps what
        // it measured.
        let p = a.out.join("strategies.partial.md");
        std::fs::write(&p, &md).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if a.joint {
        md.push('\n');
        md.push_str(&fields_md);
    }
    let p = a.out.join("strategies.md");
    std::fs::write(&p, &md).with_context(|| format!("cannot write {}", p.display()))?;
    print!("{md}");
    println!("table and plots written to {}", a.out.display());
    Ok(())
}

/// Arguments of `radsurf bench speed`.
#[derive(Debug, Args)]
pub struct SpeedArgs {
    /// Simulated seconds of the 1 km square with 64 robots.
    #[arg(long, default_value_t = 900.0)]
    km_duration_s: f64,
    /// The map of the 1 km square's robots: cell (the default) or joint. With joint, each
    /// of the 64 robots' maps holds the model's row of every record it has (about 3 100
    /// entries of 8 bytes each): 4.1 GB at 120 s, and past 19 GB before 900 s.
    #[arg(long, default_value = "cell")]
    km_model: MapModel,
    /// Print one JSON object per run instead of a table.
    #[arg(long)]
    json: bool,
}

/// Lockstep speed on one thread: the default scenario to its end, and a 1 km square with 64
/// robots for a while. Simulated seconds per wall second count the mission only.
pub fn speed(a: SpeedArgs) -> Result<()> {
    let default = Scenario::from_toml(radsurf_sim::DEFAULT_SCENARIO).context("default scenario")?;
    let mut km = Scenario::from_toml(include_str!("../../../deploy/scenarios/square_km.toml"))
        .context("shipped scenario square_km")?
        .with_robot_count(64)?;
    // 64 joint maps of 1 km² each hold 64 copies of every record's row of the model (more
    // than this machine's memory over 900 s): by default the swarm-scale run measures the
    // per-cell model.
    km.file.map.model = a.km_model;
    anyhow::ensure!(
        a.km_duration_s.is_finite() && a.km_duration_s > 0.0,
        "--km-duration-s must be a finite number > 0, got {}",
        a.km_duration_s
    );
    km.file.duration_s = a.km_duration_s;
    if !a.json {
        println!("| scenario | robots | model | simulated s | mission wall s | simulated s per wall s | tick mean / p50 / p99 (us) |");
        println!("|---|---|---|---|---|---|---|");
    }
    for s in [default, km] {
        let o = lockstep::run(
            &s,
            &Options {
                skip_settle: true,
                ..Options::default()
            },
        )?;
        let rate = o.sim_time_s / o.mission_wall_s.max(1e-9);
        let ticks = tick_stats(&o.tick_us);
        if a.json {
            println!(
                "{}",
                serde_json::json!({
                    "scenario": s.file.name,
                    "robots": s.robots.len(),
                    "model": s.file.map.model.name(),
                    "sim_time_s": o.sim_time_s,
                    "mission_wall_s": o.mission_wall_s,
                    "sim_s_per_wall_s": rate,
                    "tick_us": ticks,
                })
            );
        } else {
            println!(
                "| {} | {} | {} | {:.0} | {:.2} | {:.0} | {:.0} / {:.0} / {:.0} |",
                s.file.name,
                s.robots.len(),
                s.file.map.model.name(),
                o.sim_time_s,
                o.mission_wall_s,
                rate,
                ticks["mean"].as_f64().unwrap_or(f64::NAN),
                ticks["p50"].as_f64().unwrap_or(f64::NAN),
                ticks["p99"].as_f64().unwrap_or(f64::NAN),
            );
        }
    }
    Ok(())
}
