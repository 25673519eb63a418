//! The mission as GeoJSON (RFC 7946: WGS 84 longitude, latitude; exterior rings
//! anticlockwise): one `FeatureCollection` whose features say what they are in the property
//! `kind`:
//!
//! - `region`: Polygon; `name`.
//! - `track`: LineString of one robot's detector positions; `robot` (id), `t_s` (simulated
//!   seconds of each vertex), `start_utc` (the time of t = 0).
//! - `source`: Point of a found source; `source_id` (from 1), `activity_cps` (cps at 1 m),
//!   `activity_sd_cps`, `position_sd_m` ([along local x, along local y]), `x_m`, `y_m` (local).
//! - `source_ellipse`: Polygon, the source's two-sigma ellipse (64 vertices); `source_id`, `sigma` (2).
//! - `cleared`: MultiPolygon of the cells cleared at the detection limit; `detection_limit_cps`,
//!   `cells`, `area_m2`.
//! - `explained`: MultiPolygon of the cells not cleared but explained by a found source; `cells`,
//!   `area_m2`.
//!
//! Coordinates are written to 1e-9 degrees (0.1 mm), so a point read back lands within a
//! millimetre of where it was.
//!
//! Reading ([`import_measurements`]): measurements taken by other instruments, as Point
//! features with the properties `counts` (a whole number), `real_time_s` (> 0) and either
//! `start_utc` (RFC 3339) or `t_s` (seconds after the mission's start), optionally `instrument`
//! (a name: one origin per name). Features of other geometry are skipped; a Point without
//! these properties is an error, as is anything else malformed: nothing is returned then.

use crate::frame::{Frame, FrameError};
use radsurf_map::{FoundSource, Record};
use radsurf_math::{Calibration, Point};
use serde_json::{json, Value};
use std::collections::HashMap;

/// One robot's track.
#[derive(Debug, Clone)]
pub struct Track {
    /// Robot id.
    pub robot: u32,
    /// (simulated time s, local position) in time order.
    pub points: Vec<(f64, Point)>,
}

/// A set of cells of the map's grid.
#[derive(Debug, Clone, Copy)]
pub struct CellGrid<'a> {
    /// Local coordinates of the south-west corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Columns.
    pub nx: usize,
    /// Rows (row 0 southernmost).
    pub ny: usize,
    /// Row-major membership.
    pub cells: &'a [bool],
}

/// What goes into the collection.
#[derive(Debug, Clone, Default)]
pub struct Mission<'a> {
    /// Scenario or swarm name.
    pub name: String,
    /// The region's vertices, local metres.
    pub region: Vec<Point>,
    /// The robots' tracks.
    pub tracks: Vec<Track>,
    /// Found sources.
    pub sources: Vec<FoundSource>,
    /// Cleared cells and the limit they are cleared at.
    pub cleared: Option<(CellGrid<'a>, f64)>,
    /// Cells explained by a found source.
    pub explained: Option<CellGrid<'a>>,
    /// The UTC time of t = 0, RFC 3339.
    pub start_utc: String,
}

fn round9(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

fn lonlat(frame: &Frame, p: Point) -> Result<Value, FrameError> {
    let (lat, lon) = frame.to_latlon(p)?;
    Ok(json!([round9(lon), round9(lat)]))
}

fn ring(frame: &Frame, pts: &[Point]) -> Result<Value, FrameError> {
    let mut v = pts
        .iter()
        .map(|p| lonlat(frame, *p))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(first) = v.first().cloned() {
        v.push(first);
    }
    Ok(Value::Array(v))
}

fn signed_area(pts: &[Point]) -> f64 {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

/// `ring` without the vertices where it goes straight on.
fn simplify(ring: Vec<(i64, i64)>) -> Vec<(i64, i64)> {
    let n = ring.len();
    (0..n)
        .filter(|&k| {
            let (a, b, c) = (ring[(k + n - 1) % n], ring[k], ring[(k + 1) % n]);
            (b.0 - a.0) * (c.1 - b.1) - (b.1 - a.1) * (c.0 - b.0) != 0
        })
        .map(|k| ring[k])
        .collect()
}

/// The boundary of a set of cells as polygons: each is an anticlockwise exterior ring and
/// its clockwise holes, in grid corner coordinates `(i, j)`. Rings never cross; two cells
/// that touch only at a corner are separate rings that share that vertex.
pub fn cell_polygons(nx: usize, ny: usize, cells: &[bool]) -> Vec<Vec<Vec<(i64, i64)>>> {
    let filled = |i: i64, j: i64| {
        i >= 0
            && j >= 0
            && (i as usize) < nx
            && (j as usize) < ny
            && cells[j as usize * nx + i as usize]
    };
    // Directed boundary edges, the filled cell on their left, keyed by start vertex.
    let mut out: HashMap<(i64, i64), Vec<(i64, i64)>> = HashMap::new();
    let mut starts = Vec::new();
    for j in 0..ny as i64 {
        for i in 0..nx as i64 {
            if !filled(i, j) {
                continue;
            }
            let mut edge = |a: (i64, i64), b: (i64, i64)| {
                out.entry(a).or_default().push(b);
                starts.push(a);
            };
            if !filled(i, j - 1) {
                edge((i, j), (i + 1, j));
            }
            if !filled(i + 1, j) {
                edge((i + 1, j), (i + 1, j + 1));
            }
            if !filled(i, j + 1) {
                edge((i + 1, j + 1), (i, j + 1));
            }
            if !filled(i - 1, j) {
                edge((i, j + 1), (i, j));
            }
        }
    }
    let mut rings: Vec<Vec<(i64, i64)>> = Vec::new();
    for s in starts {
        let Some(first) = out.get_mut(&s).and_then(|v| v.pop()) else {
            continue;
        };
        let mut ring = vec![s];
        let (mut prev, mut at) = (s, first);
        while at != s {
            ring.push(at);
            let d_in = (at.0 - prev.0, at.1 - prev.1);
            let nexts = out
                .get_mut(&at)
                .expect("a boundary edge leaves every ring vertex");
            // At a corner where two cells touch diagonally, turn left: keep to this cell.
            let left = (-d_in.1, d_in.0);
            let k = nexts
                .iter()
                .position(|b| (b.0 - at.0, b.1 - at.1) == left)
                .unwrap_or(0);
            let next = nexts.swap_remove(k);
            prev = at;
            at = next;
        }
        // Where the boundary touches itself at a corner (two cells of this ring meeting
        // diagonally), split it there: every ring is then simple, as OGC asks.
        let mut stack: Vec<(i64, i64)> = Vec::with_capacity(ring.len());
        let mut at_index: HashMap<(i64, i64), usize> = HashMap::new();
        for v in ring {
            if let Some(&k) = at_index.get(&v) {
                let loop_: Vec<(i64, i64)> = stack.drain(k + 1..).collect();
                for u in &loop_ {
                    at_index.remove(u);
                }
                let mut closed = vec![v];
                closed.extend(loop_);
                rings.push(simplify(closed));
            } else {
                at_index.insert(v, stack.len());
                stack.push(v);
            }
        }
        rings.push(simplify(stack));
    }
    let area = |r: &[(i64, i64)]| {
        let n = r.len();
        (0..n)
            .map(|k| r[k].0 * r[(k + 1) % n].1 - r[(k + 1) % n].0 * r[k].1)
            .sum::<i64>()
    };
    let (outers, holes): (Vec<_>, Vec<_>) = rings.into_iter().partition(|r| area(r) > 0);
    let mut polys: Vec<Vec<Vec<(i64, i64)>>> = outers.into_iter().map(|r| vec![r]).collect();
    let contains = |r: &[(i64, i64)], p: (f64, f64)| {
        let n = r.len();
        let mut inside = false;
        for k in 0..n {
            let (a, b) = (r[k], r[(k + 1) % n]);
            let (ay, by) = (a.1 as f64, b.1 as f64);
            if (ay > p.1) != (by > p.1) {
                let x = a.0 as f64 + (p.1 - ay) / (by - ay) * (b.0 - a.0) as f64;
                if p.0 < x {
                    inside = !inside;
                }
            }
        }
        inside
    };
    for h in holes {
        // A point a quarter cell to the left of the hole's first edge is inside a filled
        // cell next to the hole, so inside exactly the rings that enclose the hole.
        let (a, b) = (h[0], h[1 % h.len()]);
        let len = (((b.0 - a.0).pow(2) + (b.1 - a.1).pow(2)) as f64).sqrt();
        let (dx, dy) = ((b.0 - a.0) as f64 / len, (b.1 - a.1) as f64 / len);
        let p = (
            a.0 as f64 + 0.5 * dx - 0.25 * dy,
            a.1 as f64 + 0.5 * dy + 0.25 * dx,
        );
        let owner = polys
            .iter()
            .enumerate()
            .filter(|(_, poly)| contains(&poly[0], p))
            .min_by_key(|(_, poly)| area(&poly[0]))
            .map(|(k, _)| k);
        if let Some(k) = owner {
            polys[k].push(h);
        }
    }
    polys
}

fn multipolygon(frame: &Frame, g: &CellGrid) -> Result<(Value, usize), FrameError> {
    let corner = |(i, j): (i64, i64)| {
        Point::new(
            g.origin[0] + i as f64 * g.cell_size_m,
            g.origin[1] + j as f64 * g.cell_size_m,
        )
    };
    let polys = cell_polygons(g.nx, g.ny, g.cells)
        .into_iter()
        .map(|rings| {
            rings
                .into_iter()
                .map(|r| ring(frame, &r.into_iter().map(corner).collect::<Vec<_>>()))
                .collect::<Result<Vec<_>, _>>()
                .map(Value::Array)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let n = g.cells.iter().filter(|c| **c).count();
    Ok((json!({"type": "MultiPolygon", "coordinates": polys}), n))
}

fn feature(geometry: Value, properties: Value) -> Value {
    json!({"type": "Feature", "geometry": geometry, "properties": properties})
}

/// The collection of `m` in `frame`, as JSON text.
pub fn feature_collection(frame: &Frame, m: &Mission) -> Result<String, FrameError> {
    let mut features = Vec::new();
    let mut region = m.region.clone();
    if signed_area(&region) < 0.0 {
        region.reverse();
    }
    features.push(feature(
        json!({"type": "Polygon", "coordinates": [ring(frame, &region)?]}),
        json!({"kind": "region", "name": m.name}),
    ));
    for t in &m.tracks {
        if t.points.len() < 2 {
            continue;
        }
        let coords = t
            .points
            .iter()
            .map(|(_, p)| lonlat(frame, *p))
            .collect::<Result<Vec<_>, _>>()?;
        let times: Vec<f64> = t.points.iter().map(|(s, _)| *s).collect();
        features.push(feature(
            json!({"type": "LineString", "coordinates": coords}),
            json!({"kind": "track", "robot": t.robot, "t_s": times, "start_utc": m.start_utc}),
        ));
    }
    for (k, s) in m.sources.iter().enumerate() {
        let c = Point::new(s.position[0], s.position[1]);
        features.push(feature(
            json!({"type": "Point", "coordinates": lonlat(frame, c)?}),
            json!({
                "kind": "source",
                "source_id": k + 1,
                "activity_cps": s.activity,
                "activity_sd_cps": s.activity_sd,
                "position_sd_m": s.position_sd,
                "x_m": s.position[0],
                "y_m": s.position[1],
            }),
        ));
        let ellipse: Vec<Point> = (0..64)
            .map(|q| {
                let a = q as f64 * std::f64::consts::TAU / 64.0;
                Point::new(
                    c.x + 2.0 * s.position_sd[0] * a.cos(),
                    c.y + 2.0 * s.position_sd[1] * a.sin(),
                )
            })
            .collect();
        features.push(feature(
            json!({"type": "Polygon", "coordinates": [ring(frame, &ellipse)?]}),
            json!({"kind": "source_ellipse", "source_id": k + 1, "sigma": 2}),
        ));
    }
    let cell_area = |g: &CellGrid, n: usize| n as f64 * g.cell_size_m * g.cell_size_m;
    if let Some((g, limit)) = &m.cleared {
        let (geom, n) = multipolygon(frame, g)?;
        features.push(feature(
            geom,
            json!({"kind": "cleared", "detection_limit_cps": limit, "cells": n, "area_m2": cell_area(g, n)}),
        ));
    }
    if let Some(g) = &m.explained {
        let (geom, n) = multipolygon(frame, g)?;
        features.push(feature(
            geom,
            json!({"kind": "explained", "cells": n, "area_m2": cell_area(g, n)}),
        ));
    }
    Ok(json!({"type": "FeatureCollection", "name": m.name, "features": features}).to_string())
}

/// Why a GeoJSON file of measurements cannot be read; nothing is returned then.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoJsonError {
    /// Not JSON.
    #[error("not JSON: {0}")]
    Json(String),
    /// A member is missing or has a value that cannot be used.
    #[error("{path}: {reason}")]
    Member {
        /// Where, e.g. `features[3].properties.counts`.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

fn member(path: impl Into<String>, reason: impl Into<String>) -> GeoJsonError {
    GeoJsonError::Member {
        path: path.into(),
        reason: reason.into(),
    }
}

/// First origin given to an instrument of an imported GeoJSON file (one per `instrument`
/// name, in order of appearance).
pub const GEOJSON_ORIGIN_BASE: u32 = 2_000_000;

/// The measurements of a GeoJSON `FeatureCollection` as stationary records at their points,
/// with `cal` as their calibration and `start_unix_s` as simulated time 0.
pub fn import_measurements(
    text: &str,
    frame: &Frame,
    start_unix_s: i64,
    cal: Calibration,
) -> Result<Vec<Record>, GeoJsonError> {
    let v: Value = serde_json::from_str(text).map_err(|e| GeoJsonError::Json(e.to_string()))?;
    if v["type"] != "FeatureCollection" {
        return Err(member("type", "must be \"FeatureCollection\""));
    }
    let features = v["features"]
        .as_array()
        .ok_or_else(|| member("features", "must be an array"))?;
    let mut instruments: Vec<String> = Vec::new();
    let mut seqs: HashMap<u32, u64> = HashMap::new();
    let mut out = Vec::new();
    for (k, f) in features.iter().enumerate() {
        let at = |m: &str| format!("features[{k}].{m}");
        let g = &f["geometry"];
        if g["type"] != "Point" {
            continue;
        }
        let c = g["coordinates"]
            .as_array()
            .filter(|c| c.len() >= 2)
            .ok_or_else(|| member(at("geometry.coordinates"), "must be [longitude, latitude]"))?;
        let (lon, lat) = match (c[0].as_f64(), c[1].as_f64()) {
            (Some(lon), Some(lat)) => (lon, lat),
            _ => return Err(member(at("geometry.coordinates"), "must be numbers")),
        };
        let p = frame
            .from_latlon(lat, lon)
            .map_err(|e| member(at("geometry.coordinates"), e.to_string()))?;
        let props = &f["properties"];
        let counts = props["counts"]
            .as_u64()
            .ok_or_else(|| member(at("properties.counts"), "must be a whole number >= 0"))?;
        let real = props["real_time_s"]
            .as_f64()
            .filter(|x| x.is_finite() && *x > 0.0)
            .ok_or_else(|| {
                member(
                    at("properties.real_time_s"),
                    "must be a number of seconds > 0",
                )
            })?;
        let t0 = match (&props["start_utc"], &props["t_s"]) {
            (Value::String(s), _) => {
                let (whole, frac) = radsurf_math::civil::parse_datetime(s)
                    .map_err(|e| member(at("properties.start_utc"), e))?;
                (whole - start_unix_s) as f64 + frac
            }
            (_, t) if t.is_number() => t.as_f64().unwrap_or(f64::NAN),
            _ => {
                return Err(member(
                    at("properties"),
                    "needs `start_utc` (RFC 3339) or `t_s` (seconds after the start)",
                ))
            }
        };
        let name = match &props["instrument"] {
            Value::String(s) => s.clone(),
            Value::Null => String::new(),
            _ => return Err(member(at("properties.instrument"), "must be a string")),
        };
        let idx = match instruments.iter().position(|x| *x == name) {
            Some(i) => i,
            None => {
                instruments.push(name);
                instruments.len() - 1
            }
        };
        let origin = GEOJSON_ORIGIN_BASE + idx as u32;
        let seq = seqs.entry(origin).or_insert(0);
        let r = crate::stationary(origin, *seq, t0, real, p, counts, cal);
        r.validate()
            .map_err(|e| member(format!("features[{k}]"), e.to_string()))?;
        *seq += 1;
        out.push(r);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn polys(nx: usize, rows: &[&str]) -> Vec<Vec<Vec<(i64, i64)>>> {
        // Rows given north first, as they read.
        let ny = rows.len();
        let mut cells = vec![false; nx * ny];
        for (r, line) in rows.iter().enumerate() {
            for (i, ch) in line.chars().enumerate() {
                cells[(ny - 1 - r) * nx + i] = ch == '#';
            }
        }
        let mut p = cell_polygons(nx, ny, &cells);
        p.sort();
        p
    }

    fn shoelace(r: &[(i64, i64)]) -> i64 {
        let n = r.len();
        (0..n)
            .map(|k| r[k].0 * r[(k + 1) % n].1 - r[(k + 1) % n].0 * r[k].1)
            .sum::<i64>()
    }

    fn cal() -> Calibration {
        Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn measurements_are_read_from_points_and_bad_ones_named() {
        let f = Frame::new(35.0844, -106.6504, 90.0).unwrap();
        let (lat, lon) = f.to_latlon(Point::new(20.0, 30.0)).unwrap();
        let text = format!(
            r#"{{"type":"FeatureCollection","features":[
            {{"type":"Feature","geometry":{{"type":"Point","coordinates":[{lon},{lat}]}},"properties":{{"counts":7,"real_time_s":2.0,"t_s":5.0,"instrument":"a"}}}},
            {{"type":"Feature","geometry":{{"type":"LineString","coordinates":[[0,0],[1,1]]}},"properties":{{}}}},
            {{"type":"Feature","geometry":{{"type":"Point","coordinates":[{lon},{lat}]}},"properties":{{"counts":3,"real_time_s":1.0,"start_utc":"2000-01-01T00:00:10Z"}}}}]}}"#
        );
        let r = import_measurements(&text, &f, 946_684_800, cal()).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(
            (r[0].counts, r[0].t0, r[0].t1, r[0].origin),
            (7, 5.0, 7.0, GEOJSON_ORIGIN_BASE)
        );
        assert_eq!((r[1].t0, r[1].origin), (10.0, GEOJSON_ORIGIN_BASE + 1));
        assert!((r[0].p0[0] - 20.0).abs() < 1e-6 && (r[0].p0[1] - 30.0).abs() < 1e-6);
        for (from, to, path) in [
            (
                "\"counts\":7",
                "\"counts\":-7",
                "features[0].properties.counts",
            ),
            (
                "\"real_time_s\":2.0",
                "\"real_time_s\":0",
                "features[0].properties.real_time_s",
            ),
            (
                "\"start_utc\":\"2000-01-01T00:00:10Z\"",
                "\"start_utc\":\"later\"",
                "features[2].properties.start_utc",
            ),
            ("\"t_s\":5.0,", "", "features[0].properties"),
            ("FeatureCollection", "Feature", "type"),
        ] {
            let bad = text.replacen(from, to, 1);
            let e = import_measurements(&bad, &f, 946_684_800, cal())
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(path), "{path}: {e}");
        }
        assert!(matches!(
            import_measurements("{", &f, 0, cal()),
            Err(GeoJsonError::Json(_))
        ));
    }

    #[test]
    fn a_block_is_one_rectangle() {
        let p = polys(3, &["##.", "##."]);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].len(), 1);
        let mut r = p[0][0].clone();
        r.sort();
        assert_eq!(r, vec![(0, 0), (0, 2), (2, 0), (2, 2)]);
        assert_eq!(shoelace(&p[0][0]), 8, "anticlockwise, area 4");
    }

    #[test]
    fn a_ring_of_cells_has_a_hole_and_an_island_in_it_is_separate() {
        let p = polys(5, &["#####", "#...#", "#.#.#", "#...#", "#####"]);
        assert_eq!(p.len(), 2, "{p:?}");
        let ring = p
            .iter()
            .find(|q| q.len() == 2)
            .expect("the ring with its hole");
        assert_eq!(shoelace(&ring[0]), 50);
        assert_eq!(shoelace(&ring[1]), -18, "the hole is clockwise, 3 x 3");
        let island = p.iter().find(|q| q.len() == 1).unwrap();
        assert_eq!(shoelace(&island[0]), 2);
    }

    #[test]
    fn cells_touching_at_a_corner_are_two_polygons() {
        let p = polys(2, &["#.", ".#"]);
        assert_eq!(p.len(), 2);
        assert!(p.iter().all(|q| q.len() == 1 && q[0].len() == 4));
    }

    #[test]
    fn areas_are_conserved_on_random_sets() {
        // Sum of exterior areas less holes equals the number of cells.
        let mut state = 12345u64;
        for _ in 0..50 {
            let (nx, ny) = (9, 7);
            let cells: Vec<bool> = (0..nx * ny)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 33) % 3 != 0
                })
                .collect();
            let polys = cell_polygons(nx, ny, &cells);
            for ring in polys.iter().flatten() {
                let mut v = ring.clone();
                v.sort();
                v.dedup();
                assert_eq!(
                    v.len(),
                    ring.len(),
                    "a ring passes a vertex twice: {ring:?} in {cells:?}"
                );
            }
            let total: i64 = polys
                .iter()
                .flat_map(|poly| poly.iter().map(|r| shoelace(r)))
                .sum();
            assert_eq!(total, 2 * cells.iter().filter(|c| **c).count() as i64);
        }
    }

    #[test]
    fn the_collection_holds_every_kind_with_points_that_convert_back() {
        let f = Frame::new(35.0844, -106.6504, 90.0).unwrap();
        let cells = [true, true, false, true];
        let g = CellGrid {
            origin: [0.0, 0.0],
            cell_size_m: 1.0,
            nx: 2,
            ny: 2,
            cells: &cells,
        };
        let src = FoundSource {
            position: [30.25, 70.125],
            activity: 400.0,
            position_sd: [0.1, 0.2],
            activity_sd: 9.0,
        };
        let m = Mission {
            name: "t".into(),
            region: vec![
                Point::new(0.0, 0.0),
                Point::new(0.0, 100.0),
                Point::new(100.0, 100.0),
                Point::new(100.0, 0.0),
            ],
            tracks: vec![Track {
                robot: 1,
                points: vec![(0.0, Point::new(5.0, 5.0)), (1.0, Point::new(6.0, 5.0))],
            }],
            sources: vec![src],
            cleared: Some((g, 40.0)),
            explained: None,
            start_utc: "2026-12-14T09:00:00Z".into(),
        };
        let v: Value = serde_json::from_str(&feature_collection(&f, &m).unwrap()).unwrap();
        let kinds: Vec<&str> = v["features"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["properties"]["kind"].as_str().unwrap())
            .collect();
        assert_eq!(
            kinds,
            ["region", "track", "source", "source_ellipse", "cleared"]
        );
        // The region was given clockwise; written anticlockwise (lon, lat ~ x, y here).
        let r = v["features"][0]["geometry"]["coordinates"][0]
            .as_array()
            .unwrap();
        let pts: Vec<Point> = r[..4]
            .iter()
            .map(|c| Point::new(c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
            .collect();
        assert!(signed_area(&pts) > 0.0);
        let c = &v["features"][2]["geometry"]["coordinates"];
        let back = f
            .from_latlon(c[1].as_f64().unwrap(), c[0].as_f64().unwrap())
            .unwrap();
        assert!(
            (back.x - 30.25).abs() < 1e-3 && (back.y - 70.125).abs() < 1e-3,
            "{back:?}"
        );
        assert_eq!(v["features"][4]["properties"]["cells"], 3);
    }
}
