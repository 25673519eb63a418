//! A scripted survey: every robot of a scenario drives boustrophedon lanes over its band of
//! the region with the simulated hardware, and all records go into one map. It exercises the
//! detector, drive base, map, source finding and snapshot end to end without any controller.

use crate::config::{self, SimHardware};
use crate::HarnessError;
use radsurf_map::{locate, score, LocateConfig, Map, Overlay, Record, Score, Snapshot};
use radsurf_math::{Point, Vector};
use radsurf_sim::{DriveBase, DriveCommand, Scenario};

/// The outcome of a survey.
#[derive(Debug)]
pub struct SurveyResult {
    /// The merged map.
    pub map: Map,
    /// Sources found.
    pub found: Vec<radsurf_map::FoundSource>,
    /// Found against the truth (3 m match radius).
    pub score: Score,
    /// Simulated seconds until every robot finished its lanes.
    pub sim_time_s: f64,
    /// Metres driven by all robots.
    pub distance_m: f64,
    /// The robots' tracks.
    pub tracks: Vec<Vec<Point>>,
}

/// Lane waypoints for robot `k` of `n` over the region's band `k` (horizontal lanes `lane`
/// metres apart, clipped to the region).
fn lanes(s: &Scenario, k: usize, n: usize, lane: f64) -> Vec<Point> {
    let (lo, hi) = s.region.bounds();
    let band = (hi.y - lo.y) / n as f64;
    let (y0, y1) = (lo.y + band * k as f64, lo.y + band * (k + 1) as f64);
    let mut pts = Vec::new();
    let mut y = y0 + lane / 2.0;
    let mut flip = false;
    while y < y1 {
        if let Some((xa, xb)) = s.region.x_span(y) {
            let (xa, xb) = (xa + 0.01, xb - 0.01);
            if flip {
                pts.push(Point::new(xb, y));
                pts.push(Point::new(xa, y));
            } else {
                pts.push(Point::new(xa, y));
                pts.push(Point::new(xb, y));
            }
            flip = !flip;
        }
        y += lane;
    }
    pts
}

/// Runs the survey with lanes `lane` metres apart.
pub fn run(s: &Scenario, lane: f64) -> Result<SurveyResult, HarnessError> {
    let f = &s.file;
    let cal = s.calibration();
    let mut map = Map::new(config::map_config(s)?)?;
    let n = s.robots.len();
    let dt = f.sensor.integration_s;
    let mut tracks = Vec::new();
    let mut sim_time: f64 = 0.0;
    let mut distance = 0.0;
    for (k, r) in s.robots.iter().enumerate() {
        let mut hw = SimHardware::new(s, r.id, r.start, f.seed);
        let mut seq = 0u64;
        let mut t = 0.0;
        let mut track = vec![r.start];
        for wp in lanes(s, k, n, lane) {
            while (wp - hw.drive.position()).norm() > 1e-6 && t < f.duration_s {
                let to = wp - hw.drive.position();
                // Arrive exactly: command the speed that reaches the waypoint in one step.
                let v: Vector = to / dt;
                let sensed = hw.sense(DriveCommand { velocity: v }, t, dt);
                for (rd, act) in sensed.readings.iter().zip(&sensed.actual) {
                    map.merge(&Record::measured(r.id, seq, rd, cal))?;
                    seq += 1;
                    distance += act.length();
                }
                t += dt;
                track.push(hw.drive.position());
            }
        }
        sim_time = sim_time.max(t);
        tracks.push(track);
    }
    let found = locate(&mut map, &LocateConfig::default());
    let truth: Vec<(Point, f64)> = s.sources.iter().map(|x| (x.position, x.activity)).collect();
    let score = score(&found, &truth, 3.0);
    Ok(SurveyResult {
        map,
        found,
        score,
        sim_time_s: sim_time,
        distance_m: distance,
        tracks,
    })
}

/// The snapshot files of a survey: `(file name, bytes)`.
pub fn snapshot_files(name: &str, s: &Scenario, r: &mut SurveyResult) -> Vec<(String, Vec<u8>)> {
    let snap = Snapshot::new(name, &mut r.map, r.found.clone());
    let overlay = Overlay {
        tracks: r.tracks.clone(),
        robots: r.tracks.iter().filter_map(|t| t.last().copied()).collect(),
        true_sources: s.sources.iter().map(|x| x.position).collect(),
        ..Overlay::default()
    };
    let mut files = vec![("map.json".to_string(), snap.to_json().into_bytes())];
    for layer in radsurf_map::Layer::ALL {
        files.push((format!("{}.png", layer.name()), snap.png(layer, &overlay)));
    }
    files
}
