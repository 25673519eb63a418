//! The GIS files of a map (`gis/` beside a snapshot when the scenario has `[geo]`), and
//! `radsurf export gis|n42` and `radsurf import n42`.

use crate::{scenario_cmd, sim_cmd};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use radsurf_geo::geojson::{CellGrid, Mission, Track};
use radsurf_geo::geotiff::{geotiff, Raster};
use radsurf_geo::{n42, Frame};
use radsurf_map::{FoundSource, JointLayer, JointSnapshot, Layer, Map, Overlay, Record, Snapshot};
use radsurf_math::civil::format_utc;
use radsurf_math::Point;
use radsurf_sim::Scenario;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The frame of the scenario's `[geo]`, or why there is none.
pub fn frame_of(s: &Scenario) -> Result<Frame> {
    let g = s.geo.ok_or_else(|| {
        anyhow!(
            "scenario `{}` has no [geo] section, so its map has no place on the Earth: add one (`[geo]` with `origin = [latitude, longitude]` and `x_bearing_deg`)",
            s.file.name
        )
    })?;
    Ok(Frame::new(g.lat_deg, g.lon_deg, g.x_bearing_deg)?)
}

/// The UTC time of simulated time 0.
pub fn start_of(s: &Scenario) -> i64 {
    s.geo
        .map_or(radsurf_sim::scenario::DEFAULT_START_UNIX_S, |g| {
            g.start_unix_s
        })
}

/// Each robot's track from its records, in sequence order: the start of its first segment,
/// then the end of each.
pub fn tracks_of<'a>(records: impl IntoIterator<Item = &'a Record>) -> Vec<Track> {
    let mut by: BTreeMap<u32, Vec<&Record>> = BTreeMap::new();
    for r in records {
        by.entry(r.origin).or_default().push(r);
    }
    by.into_iter()
        .map(|(robot, mut rs)| {
            rs.sort_by_key(|r| r.seq);
            let mut points = Vec::with_capacity(rs.len() + 1);
            if let Some(f) = rs.first() {
                points.push((f.t0, Point::new(f.p0[0], f.p0[1])));
            }
            points.extend(rs.iter().map(|r| (r.t1, Point::new(r.p1[0], r.p1[1]))));
            Track { robot, points }
        })
        .collect()
}

/// Nodata where nothing was measured: outside the region, or no exposure.
fn measured(values: &[Option<f64>], exposure: &[Option<f64>]) -> Vec<Option<f64>> {
    values
        .iter()
        .zip(exposure)
        .map(|(v, e)| match e {
            Some(x) if *x > 0.0 => *v,
            _ => None,
        })
        .collect()
}

/// Writes `dir/gis/`: a float32 GeoTIFF per layer (the per-cell map's and, when given, the
/// joint map's), `mission.geojson` and `measurements.n42`. Returns the directory.
pub fn write_gis(
    dir: &Path,
    s: &Scenario,
    map: &Map,
    cell: &Snapshot,
    found: &[FoundSource],
    joint: Option<&JointSnapshot>,
) -> Result<PathBuf> {
    let frame = frame_of(s)?;
    let out = dir.join("gis");
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let write = |name: &str, bytes: &[u8]| -> Result<()> {
        let p = out.join(name);
        std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))
    };
    fn raster<'v>(cell: &Snapshot, values: &'v [Option<f64>]) -> Raster<'v> {
        Raster {
            origin: cell.origin,
            cell_size_m: cell.cell_size_m,
            nx: cell.nx,
            ny: cell.ny,
            values,
        }
    }
    let exposure = &cell.layers.exposure;
    for layer in Layer::ALL {
        let v = measured(cell.values(layer), exposure);
        let desc = format!("{}: per-cell model, {}", s.file.name, layer.name());
        write(
            &format!("{}.tif", layer.name()),
            &geotiff(&frame, &raster(cell, &v), &desc)?,
        )?;
    }
    let mut cleared = None;
    let mut explained = None;
    if let Some(j) = joint {
        for layer in JointLayer::ALL {
            let v = measured(j.values(layer), &j.exposure);
            let r = Raster {
                origin: j.origin,
                cell_size_m: j.cell_size_m,
                nx: j.nx,
                ny: j.ny,
                values: &v,
            };
            let desc = format!("{}: joint model, {}", s.file.name, layer.name());
            write(
                &format!("{}.tif", layer.name()),
                &geotiff(&frame, &r, &desc)?,
            )?;
        }
        cleared = Some(
            j.cleared
                .iter()
                .map(|v| *v == Some(1.0))
                .collect::<Vec<_>>(),
        );
        explained = Some(
            j.cleared
                .iter()
                .map(|v| *v == Some(0.5))
                .collect::<Vec<_>>(),
        );
    }
    // The cleared cells are on the joint map's grid, which follows the plan's region (the
    // per-cell map's may still be the scenario's).
    fn grid<'v>(j: &JointSnapshot, cells: &'v [bool]) -> CellGrid<'v> {
        CellGrid {
            origin: j.origin,
            cell_size_m: j.cell_size_m,
            nx: j.nx,
            ny: j.ny,
            cells,
        }
    }
    let start_utc = format_utc(start_of(s), 0);
    let mission = Mission {
        name: s.file.name.clone(),
        region: s.region.vertices().to_vec(),
        tracks: tracks_of(map.records()),
        sources: found.to_vec(),
        cleared: joint
            .zip(cleared.as_deref())
            .map(|(j, c)| (grid(j, c), s.file.target.detection_limit_cps)),
        explained: joint.zip(explained.as_deref()).map(|(j, c)| grid(j, c)),
        start_utc,
    };
    write(
        "mission.geojson",
        radsurf_geo::geojson::feature_collection(&frame, &mission)?.as_bytes(),
    )?;
    let records: Vec<Record> = map.records().copied().collect();
    let doc = n42::export(
        &frame,
        &n42::Export {
            name: &s.file.name,
            start_unix_s: start_of(s),
            records: &records,
            sources: found,
        },
    )?;
    write("measurements.n42", doc.as_bytes())?;
    Ok(out)
}

/// `radsurf export ...`.
#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// A finished run's map as files a GIS opens: GeoTIFF layers, GeoJSON, N42 (the
    /// scenario needs `[geo]`).
    Gis(ExportGisArgs),
    /// Measurement records as ANSI N42.42-2011 XML.
    N42(ExportN42Args),
}

/// `radsurf import ...`.
#[derive(Debug, Subcommand)]
pub enum ImportCommand {
    /// Replay N42 files (ours, or other instruments' with geographic positions) into a map.
    N42(ImportArgs),
    /// Replay measurements from GeoJSON Point features (`counts`, `real_time_s`, `start_utc`
    /// or `t_s`, optional `instrument`) into a map.
    Geojson(ImportArgs),
}

/// Where the records and the scenario come from.
#[derive(Debug, Args)]
pub struct Source {
    /// A run's output directory (`sim --out`, `swarm run --out`, `snapshot --out`): its
    /// `records.csv` and `scenario.toml`.
    #[arg(long, conflicts_with_all = ["records", "journal"])]
    run: Option<PathBuf>,
    /// Records as CSV (origin,seq,t0,t1,x0,y0,x1,y1,counts).
    #[arg(long, conflicts_with = "journal")]
    records: Option<PathBuf>,
    /// A robot's journal (`records.journal` in its data directory, or the directory).
    #[arg(long)]
    journal: Option<PathBuf>,
    /// Scenario file (default: the run's `scenario.toml`, else the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
}

/// Arguments of `radsurf export gis`.
#[derive(Debug, Args)]
pub struct ExportGisArgs {
    #[command(flatten)]
    from: Source,
    /// Output directory (the files go in its `gis/`).
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `radsurf export n42`.
#[derive(Debug, Args)]
pub struct ExportN42Args {
    #[command(flatten)]
    from: Source,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `radsurf import n42|geojson`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Files; their records are merged into one map.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Scenario file: region, cells, detector (the calibration of records without ours), and
    /// `[geo]` (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Write the map's snapshot (and its GIS files) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// The scenario and records `from` names.
fn load(from: &Source) -> Result<(Scenario, Vec<Record>)> {
    let scenario_path = from.scenario.clone().or_else(|| {
        from.run
            .as_ref()
            .map(|d| d.join("scenario.toml"))
            .filter(|p| p.exists())
    });
    let s = scenario_cmd::load(scenario_path.as_deref())?;
    let cal = s.calibration();
    let csv = from
        .run
        .as_ref()
        .map(|d| d.join("records.csv"))
        .or(from.records.clone());
    let records = if let Some(p) = csv {
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
        radsurf_map::records_from_csv(&text, cal).with_context(|| format!("{}", p.display()))?
    } else if let Some(j) = &from.journal {
        let dir = if j.is_dir() {
            j.clone()
        } else {
            j.parent().map(Path::to_path_buf).unwrap_or_default()
        };
        if j.is_file() && j.file_name().is_some_and(|n| n != "records.journal") {
            bail!("{}: a journal is a robot's `records.journal`", j.display());
        }
        anyhow::ensure!(
            dir.join("records.journal").is_file(),
            "{}: no records.journal there",
            dir.display()
        );
        radsurfd::journal::read_records(&dir)?
            .iter()
            .map(|r| radsurf_robot::from_wire(&r.record))
            .collect()
    } else {
        bail!("say where the records are: --run DIR, --records CSV or --journal FILE");
    };
    Ok((s, records))
}

fn map_of(s: &Scenario, records: &[Record]) -> Result<Map> {
    let mut map = Map::new(radsurf_harness::config::map_config(s)?)?;
    for r in records {
        map.merge(r)
            .with_context(|| format!("record ({}, {})", r.origin, r.seq))?;
    }
    Ok(map)
}

/// Writes the snapshot files of `records` to `out` (as `snapshot` does, with `gis/`) and
/// returns the map, its sources and the joint layers' digest.
fn snapshot_of(
    s: &Scenario,
    records: &[Record],
    out: &Path,
) -> Result<(Map, Vec<FoundSource>, String)> {
    let mut map = map_of(s, records)?;
    let (found, joint) = sim_cmd::sources_and_joint(s, &mut map, true)?;
    let (snap, _) = joint.context("the joint map was asked for")?;
    let overlay = Overlay {
        tracks: tracks_of(map.records())
            .into_iter()
            .map(|t| t.points.into_iter().map(|(_, p)| p).collect())
            .collect(),
        ..Overlay::default()
    };
    let cell = sim_cmd::write_snapshot(out, s, &mut map, &found, &overlay, &[])?;
    sim_cmd::write_joint(out, &snap, &overlay)?;
    if s.geo.is_some() {
        write_gis(out, s, &map, &cell, &found, Some(&snap))?;
    }
    Ok((map, found, snap.digest))
}

/// Runs `radsurf export ...`.
pub fn export(cmd: ExportCommand) -> Result<()> {
    match cmd {
        ExportCommand::Gis(a) => {
            let (s, records) = load(&a.from)?;
            frame_of(&s)?;
            let (map, found, digest) = snapshot_of(&s, &records, &a.out)?;
            println!(
                "{} records, {} source(s) found; GeoTIFF layers, mission.geojson and measurements.n42 written to {} (map digest {}, joint layers digest {})",
                map.len(),
                found.len(),
                a.out.join("gis").display(),
                map.digest_short(),
                &digest[..16]
            );
        }
        ExportCommand::N42(a) => {
            let (s, records) = load(&a.from)?;
            let frame = frame_of(&s)?;
            let mut map = map_of(&s, &records)?;
            // Found as `export gis` finds them (from the joint map's peaks), so that both
            // files of one run name the same sources.
            let (found, _) = sim_cmd::sources_and_joint(&s, &mut map, true)?;
            let doc = n42::export(
                &frame,
                &n42::Export {
                    name: &s.file.name,
                    start_unix_s: start_of(&s),
                    records: &records,
                    sources: &found,
                },
            )?;
            if let Some(d) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(d)
                    .with_context(|| format!("cannot create {}", d.display()))?;
            }
            std::fs::write(&a.out, doc)
                .with_context(|| format!("cannot write {}", a.out.display()))?;
            println!(
                "{} records and {} source(s) written to {} (map digest {})",
                map.len(),
                found.len(),
                a.out.display(),
                map.digest_short()
            );
        }
    }
    Ok(())
}

/// Origins of other instruments' records in the `k`-th file given to `import` are shifted by
/// `k` times this, so that two files' instruments never share an origin.
const FILE_ORIGIN_STRIDE: u32 = 10_000;

/// Runs `radsurf import ...`.
pub fn import(cmd: ImportCommand) -> Result<()> {
    let (a, geojson) = match cmd {
        ImportCommand::N42(a) => (a, false),
        ImportCommand::Geojson(a) => (a, true),
    };
    let s = scenario_cmd::load(a.scenario.as_deref())?;
    let frame = frame_of(&s)?;
    // Every record by its key, with the file it first came from: the same record in two
    // files is merged once, two different ones under one key refuse the import.
    let mut held: BTreeMap<radsurf_map::RecordKey, (Record, usize)> = BTreeMap::new();
    for (fi, f) in a.files.iter().enumerate() {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let rs = if geojson {
            radsurf_geo::geojson::import_measurements(&text, &frame, start_of(&s), s.calibration())
                .map_err(anyhow::Error::from)
        } else {
            n42::import(&text, &frame, start_of(&s), s.calibration()).map_err(anyhow::Error::from)
        }
        .with_context(|| format!("{}: nothing was merged", f.display()))?;
        for mut r in rs {
            // Other instruments' origins are numbered per file: give each file its own.
            if r.origin >= n42::FOREIGN_ORIGIN_BASE {
                r.origin += u32::try_from(fi).unwrap_or(u32::MAX / 2) * FILE_ORIGIN_STRIDE;
            }
            match held.get(&r.key()) {
                Some((x, from)) if *x != r => bail!(
                    "{}: origin {} sequence {} differs from the one in {}: nothing was merged",
                    f.display(),
                    r.origin,
                    r.seq,
                    a.files[*from].display()
                ),
                Some(_) => {}
                None => {
                    held.insert(r.key(), (r, fi));
                }
            }
        }
    }
    let records: Vec<Record> = held.into_values().map(|(r, _)| r).collect();
    let (digest, joint_digest, found) = match &a.out {
        Some(out) => {
            let (map, found, d) = snapshot_of(&s, &records, out)?;
            (map.digest_short(), Some(d), found)
        }
        None => {
            let mut map = map_of(&s, &records)?;
            // Found as `export gis` finds them (from the joint map's peaks), so that both
            // files of one run name the same sources.
            let (found, _) = sim_cmd::sources_and_joint(&s, &mut map, true)?;
            (map.digest_short(), None, found)
        }
    };
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "files": a.files.len(),
                "records": records.len(),
                "digest": digest,
                "layers_digest": joint_digest,
                "found": found,
            })
        );
    } else {
        println!(
            "{} records from {} file(s) merged: map digest {digest}, {} source(s) found{}",
            records.len(),
            a.files.len(),
            found.len(),
            a.out
                .as_ref()
                .map(|o| format!("; snapshot written to {}", o.display()))
                .unwrap_or_default()
        );
    }
    Ok(())
}
