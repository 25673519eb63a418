//! The GIS files, each checked by a reader we did not write: GDAL (`gdalinfo`,
//! `gdal_translate`, `gdallocationinfo`, `gdaltransform`, `ogrinfo` from Debian's `gdal-bin`)
//! for the GeoTIFFs and the GeoJSON, Sandia's SpecUtils (PyPI `SandiaSpecUtils`) for the N42
//! file. One lockstep run of the default scenario (placed in Albuquerque by its `[geo]`) with
//! four robots gives the files; `.ci/run` installs the readers (the Python one in
//! `target/ci-venv`, or where `RADSURF_PYTHON` points).

use radsurf_system_tests::{radsurf, show, Scratch};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The finished run: its output directory and `sim --json`.
struct Run {
    dir: PathBuf,
    sim: Value,
    map: Value,
    joint: Value,
}

fn run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("gis-run");
        std::fs::remove_dir_all(&dir).ok();
        let o = radsurf(&[
            "sim",
            "--robots",
            "4",
            "--out",
            dir.to_str().unwrap(),
            "--json",
        ]);
        assert!(o.status.success(), "{}", show(&o));
        let sim: Value = serde_json::from_slice(&o.stdout).expect("sim --json");
        let read = |name: &str| -> Value {
            serde_json::from_slice(&std::fs::read(dir.join(name)).unwrap()).unwrap()
        };
        Run {
            map: read("map.json"),
            joint: read("joint.json"),
            sim,
            dir,
        }
    })
}

fn tool(name: &str, args: &[&str]) -> Output {
    let o = Command::new(name).args(args).output().unwrap_or_else(|e| {
        panic!("`{name}` is needed by this test (Debian's gdal-bin; .ci/run installs it): {e}")
    });
    assert!(o.status.success(), "{name} {args:?}: {}", show(&o));
    o
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn gis(name: &str) -> String {
    run().dir.join("gis").join(name).display().to_string()
}

/// The projected CRS of a GeoTIFF, as GDAL reads it (WKT).
fn srs_of(tif: &str) -> String {
    stdout(&tool("gdalsrsinfo", &["-o", "wkt1", tif]))
        .trim()
        .to_string()
}

/// WGS 84 (lon, lat) pairs to the file's projected metres, by GDAL's PROJ.
fn to_projected(tif: &str, lonlat: &[(f64, f64)]) -> Vec<(f64, f64)> {
    radsurf_system_tests::gdaltransform("EPSG:4326", &srs_of(tif), lonlat)
}

/// `gdalinfo -json` of a file.
fn gdalinfo(tif: &str) -> Value {
    serde_json::from_str(&stdout(&tool("gdalinfo", &["-json", tif]))).expect("gdalinfo -json")
}

/// GDAL's geotransform of a raster.
fn geotransform(info: &Value) -> Vec<f64> {
    info["geoTransform"]
        .as_array()
        .expect("a geotransform")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

/// (map.json or joint.json, its key) of each layer's GeoTIFF.
const LAYERS: [(&str, &str, &str); 10] = [
    ("mean", "map", "mean"),
    ("std", "map", "std"),
    ("entropy", "map", "entropy_bits"),
    ("information", "map", "mutual_information_bits"),
    ("exposure", "map", "exposure"),
    ("activity", "joint", "activity"),
    ("activity_upper95", "joint", "activity_upper95"),
    ("count_rate", "joint", "count_rate"),
    ("cleared", "joint", "cleared"),
    ("joint_exposure", "joint", "exposure"),
];

fn layer_values(file: &str, key: &str) -> (Vec<Option<f64>>, Vec<Option<f64>>) {
    let r = run();
    let (v, exposure) = if file == "map" {
        (&r.map["layers"][key], &r.map["layers"]["exposure"])
    } else {
        (&r.joint[key], &r.joint["exposure"])
    };
    let f = |x: &Value| x.as_array().unwrap().iter().map(Value::as_f64).collect();
    (f(v), f(exposure))
}

#[test]
fn every_geotiff_opens_in_gdal_with_its_crs_grid_and_every_value_of_the_json() {
    let r = run();
    let (nx, ny) = (
        r.map["nx"].as_u64().unwrap() as usize,
        r.map["ny"].as_u64().unwrap() as usize,
    );
    let cs = r.map["cell_size_m"].as_f64().unwrap();
    let origin = [
        r.map["origin"][0].as_f64().unwrap(),
        r.map["origin"][1].as_f64().unwrap(),
    ];
    for (name, file, key) in LAYERS {
        let tif = gis(&format!("{name}.tif"));
        let info = gdalinfo(&tif);
        assert_eq!(info["size"], serde_json::json!([nx, ny]), "{name}");
        let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
        for want in ["Transverse Mercator", "WGS 84", "35.0844", "-106.6504"] {
            assert!(wkt.contains(want), "{name}: {want} not in {wkt}");
        }
        let g = geotransform(&info);
        assert_eq!(
            g,
            vec![origin[0], cs, 0.0, origin[1] + ny as f64 * cs, 0.0, -cs],
            "{name}"
        );
        assert_eq!(info["bands"][0]["type"], "Float32", "{name}");
        assert_eq!(
            info["bands"][0]["noDataValue"].as_f64(),
            Some(-9999.0),
            "{name}"
        );
        // Every pixel, read by GDAL, against the JSON's cell (nodata where nothing was measured).
        let (vals, exposure) = layer_values(file, key);
        let xyz = stdout(&tool(
            "gdal_translate",
            &[
                "-q",
                "-of",
                "XYZ",
                "-co",
                "SIGNIFICANT_DIGITS=9",
                &tif,
                "/vsistdout/",
            ],
        ));
        let mut seen = 0;
        for line in xyz.lines() {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            let i = ((v[0] - origin[0]) / cs).floor() as usize;
            let j = ((v[1] - origin[1]) / cs).floor() as usize;
            let k = j * nx + i;
            let want = match (vals[k], exposure[k]) {
                (Some(x), Some(e)) if e > 0.0 => f64::from(x as f32),
                _ => -9999.0,
            };
            assert!(
                (v[2] - want).abs() <= 1e-7 * want.abs().max(1e-30),
                "{name}: cell ({i}, {j}) is {} in GDAL, {want} in {file}.json",
                v[2]
            );
            seen += 1;
        }
        assert_eq!(seen, nx * ny, "{name}: GDAL read every pixel");
    }
}

#[test]
fn points_known_in_both_frames_land_in_their_pixels() {
    let tif = gis("activity.tif");
    // The origin of the local frame is the scenario's [geo] origin, by definition.
    let p = to_projected(&tif, &[(-106.6504, 35.0844)]);
    assert!(p[0].0.abs() < 1e-3 && p[0].1.abs() < 1e-3, "{p:?}");
    // The found source: its WGS 84 point in the GeoJSON lands in the pixel of its local position,
    // and GDAL reads there the joint map's activity of that cell.
    let (lon, lat, x, y) = found_source();
    let loc = stdout(&tool(
        "gdallocationinfo",
        &["-wgs84", "-xml", &tif, &format!("{lon}"), &format!("{lat}")],
    ));
    let r = run();
    let ny = r.joint["ny"].as_u64().unwrap() as i64;
    let (i, j) = (x.floor() as i64, y.floor() as i64);
    assert!(
        loc.contains(&format!("pixel=\"{i}\" line=\"{}\"", ny - 1 - j)),
        "source at ({x}, {y}) m: {loc}"
    );
    let value: f64 = loc
        .split("<Value>")
        .nth(1)
        .and_then(|s| s.split('<').next())
        .expect("a value")
        .parse()
        .unwrap();
    let (vals, _) = layer_values("joint", "activity");
    let want = vals[(j * r.joint["nx"].as_i64().unwrap() + i) as usize].unwrap();
    assert!(
        (value - want).abs() <= 1e-6 * want.max(1.0),
        "{value} vs {want}"
    );
}

/// The first found source in the GeoJSON: (lon, lat, x_m, y_m).
fn found_source() -> (f64, f64, f64, f64) {
    let fc: Value =
        serde_json::from_slice(&std::fs::read(gis("mission.geojson")).unwrap()).unwrap();
    let s = fc["features"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["properties"]["kind"] == "source")
        .expect("a source feature");
    let c = &s["geometry"]["coordinates"];
    (
        c[0].as_f64().unwrap(),
        c[1].as_f64().unwrap(),
        s["properties"]["x_m"].as_f64().unwrap(),
        s["properties"]["y_m"].as_f64().unwrap(),
    )
}

#[test]
fn the_geojson_opens_in_ogr_valid_and_its_source_converts_back_within_a_centimetre() {
    let file = gis("mission.geojson");
    let info = stdout(&tool("ogrinfo", &["-ro", "-al", &file]));
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    for l in info.lines() {
        if let Some(k) = l.trim().strip_prefix("kind (String) = ") {
            *kinds.entry(k.to_string()).or_default() += 1;
        }
    }
    let found = run().sim["found"].as_array().unwrap().len();
    assert!(found >= 1);
    let want: BTreeMap<String, usize> = [
        ("region", 1),
        ("track", 4),
        ("source", found),
        ("source_ellipse", found),
        ("cleared", 1),
        ("explained", 1),
    ]
    .into_iter()
    .map(|(k, n)| (k.to_string(), n))
    .collect();
    assert_eq!(kinds, want, "{info}");
    assert!(
        info.contains("Geometry: Unknown") || info.contains("Feature Count"),
        "{info}"
    );
    // Every geometry is valid by GEOS (OGC simple features).
    let valid = stdout(&tool(
        "ogrinfo",
        &[
            "-ro",
            "-dialect",
            "SQLite",
            "-sql",
            "SELECT kind, ST_IsValid(geometry) AS ok FROM \"default\"",
            &file,
        ],
    ));
    let oks: Vec<&str> = valid
        .lines()
        .filter_map(|l| l.trim().strip_prefix("ok (Integer) = "))
        .collect();
    assert_eq!(oks.len(), kinds.values().sum::<usize>(), "{valid}");
    assert!(
        oks.iter().all(|v| *v == "1"),
        "an invalid geometry: {valid}"
    );
    // The source's point, back through PROJ to the local frame (+x east here: projected = local).
    let (lon, lat, x, y) = found_source();
    let p = to_projected(&gis("activity.tif"), &[(lon, lat)])[0];
    assert!(
        (p.0 - x).abs() < 0.01 && (p.1 - y).abs() < 0.01,
        "{p:?} vs ({x}, {y})"
    );
    let sim = &run().sim["found"][0]["position"];
    assert!(
        (p.0 - sim[0].as_f64().unwrap()).abs() < 0.01
            && (p.1 - sim[1].as_f64().unwrap()).abs() < 0.01
    );
}

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("RADSURF_PYTHON") {
        return PathBuf::from(p);
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/ci-venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: this test reads N42 with SandiaSpecUtils (`python3 -m venv target/ci-venv && target/ci-venv/bin/pip install SandiaSpecUtils`, as .ci/run does), or set RADSURF_PYTHON",
        p.display()
    );
    p
}

#[test]
fn the_n42_file_opens_in_specutils_and_imports_back_to_the_same_map() {
    let r = run();
    let file = gis("measurements.n42");
    let o = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("specutils_read.py"))
        .arg(&file)
        .output()
        .expect("python");
    assert!(o.status.success(), "{}", show(&o));
    let read: Value = serde_json::from_slice(&o.stdout).unwrap();
    let ms = read["measurements"].as_array().unwrap();
    // The records, as the run wrote them (CSV).
    let csv = std::fs::read_to_string(r.dir.join("records.csv")).unwrap();
    let mut records: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    records.sort_by(|a, b| (a[0], a[1]).partial_cmp(&(b[0], b[1])).unwrap());
    assert_eq!(ms.len(), records.len(), "one measurement per record");
    assert_eq!(
        read["detectors"],
        serde_json::json!(["robot1", "robot2", "robot3", "robot4"])
    );
    let start = 20_801.0 * 86_400.0 + 9.0 * 3600.0; // 2026-12-14T09:00:00Z, the scenario's start_utc
    let lonlat: Vec<(f64, f64)> = ms
        .iter()
        .map(|m| (m["lon"].as_f64().unwrap(), m["lat"].as_f64().unwrap()))
        .collect();
    let local = to_projected(&gis("activity.tif"), &lonlat);
    for ((m, rec), p) in ms.iter().zip(&records).zip(&local) {
        assert_eq!(m["detector"], format!("robot{}", rec[0]), "{m}");
        assert_eq!(m["counts"].as_f64().unwrap(), rec[8], "{m}");
        assert!(
            (m["real_time_s"].as_f64().unwrap() - (rec[3] - rec[2])).abs() < 1e-6,
            "{m}"
        );
        let t = parse_iso(m["start"].as_str().unwrap()) - start;
        assert!(
            (t - rec[2]).abs() < 1e-3,
            "{m}: start {t} s, record t0 {}",
            rec[2]
        );
        assert!(m["gps"].as_bool().unwrap());
        let mid = ((rec[4] + rec[6]) / 2.0, (rec[5] + rec[7]) / 2.0);
        assert!(
            (p.0 - mid.0).abs() < 0.01 && (p.1 - mid.1).abs() < 0.01,
            "{m}: {p:?} vs {mid:?}"
        );
    }
    // Our own import of the file gives back the very same records: the same map digest.
    let o = radsurf(&["import", "n42", &file, "--json"]);
    assert!(o.status.success(), "{}", show(&o));
    let imp: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(imp["records"].as_u64().unwrap() as usize, records.len());
    assert_eq!(imp["digest"], r.sim["digests"]["1"], "{imp}");
    // Exports are deterministic: the same records give the same bytes.
    let again = Scratch::new("gis-export");
    let out = again.join("again.n42");
    let o = radsurf(&[
        "export",
        "n42",
        "--run",
        r.dir.to_str().unwrap(),
        "--out",
        &out,
    ]);
    assert!(o.status.success(), "{}", show(&o));
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&file).unwrap());
    let o = radsurf(&[
        "export",
        "gis",
        "--run",
        r.dir.to_str().unwrap(),
        "--out",
        &again.join("gis"),
    ]);
    assert!(o.status.success(), "{}", show(&o));
    for (name, _, _) in LAYERS {
        let f = format!("{name}.tif");
        assert_eq!(
            std::fs::read(again.0.join("gis/gis").join(&f)).unwrap(),
            std::fs::read(gis(&f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(
        std::fs::read(again.0.join("gis/gis/mission.geojson")).unwrap(),
        std::fs::read(gis("mission.geojson")).unwrap()
    );
}

/// Seconds since 1970 of SpecUtils' `YYYY-MM-DDTHH:MM:SS[.ffffff]` (UTC).
fn parse_iso(s: &str) -> f64 {
    let (date, time) = s.split_once('T').unwrap();
    let d: Vec<i64> = date.split('-').map(|x| x.parse().unwrap()).collect();
    let t: Vec<f64> = time.split(':').map(|x| x.parse().unwrap()).collect();
    // Days from civil, for years after 2000 (an independent, plain count).
    let mut days = 0i64;
    for y in 1970..d[0] {
        days += if (y % 4 == 0 && y % 100 != 0) || y % 400 == 0 {
            366
        } else {
            365
        };
    }
    let leap = (d[0] % 4 == 0 && d[0] % 100 != 0) || d[0] % 400 == 0;
    let month = [
        31,
        if leap { 29 } else { 28 },
        31,
        30,
        31,
        30,
        31,
        31,
        30,
        31,
        30,
        31,
    ];
    days += month[..(d[1] - 1) as usize].iter().sum::<i64>() + d[2] - 1;
    days as f64 * 86_400.0 + t[0] * 3600.0 + t[1] * 60.0 + t[2]
}

#[test]
fn malformed_n42_and_geojson_are_refused_naming_the_element_and_nothing_is_merged() {
    let scratch = Scratch::new("gis-bad-n42");
    let good = std::fs::read_to_string(gis("measurements.n42")).unwrap();
    let cases = [
        ("truncated", good[..good.len() / 2].to_string(), "not XML"),
        (
            "bad-count",
            good.replacen("<CountData>", "<CountData>x", 1)
                .replacen("counts=\"", "counts=\"x", 1),
            "Record",
        ),
        (
            "not-n42",
            "<html><body/></html>".to_string(),
            "RadInstrumentData",
        ),
        (
            "no-time",
            good.replacen("radsurf:Record", "radsurf:Other", 2)
                .replacen("<StartDateTime>", "<StartDateTime>noon ", 1),
            "StartDateTime",
        ),
    ];
    for (name, text, what) in cases {
        let f = scratch.join(&format!("{name}.n42"));
        std::fs::write(&f, &text).unwrap();
        let out = scratch.join(&format!("{name}-out"));
        // A good file beside the bad one: nothing of either is merged.
        let o = radsurf(&["import", "n42", &gis("measurements.n42"), &f, "--out", &out]);
        assert!(!o.status.success(), "{name}: {}", show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(what) && err.contains("nothing was merged"),
            "{name}: {err}"
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(!Path::new(&out).exists(), "{name}: {out} was written");
    }
    // Measurements of another instrument as GeoJSON points (at the found source), read
    // and merged; malformed ones refused with the member named.
    let (lon, lat, _, _) = found_source();
    let fc = format!(
        r#"{{"type": "FeatureCollection", "features": [
  {{"type": "Feature", "geometry": {{"type": "Point", "coordinates": [{lon}, {lat}]}},
   "properties": {{"counts": 500, "real_time_s": 1.0, "start_utc": "2026-12-14T09:30:00Z", "instrument": "handheld"}}}},
  {{"type": "Feature", "geometry": {{"type": "Point", "coordinates": [{lon}, {lat}]}},
   "properties": {{"counts": 480, "real_time_s": 1.0, "t_s": 1801.0, "instrument": "handheld"}}}}]}}"#
    );
    let good = scratch.join("handheld.geojson");
    std::fs::write(&good, &fc).unwrap();
    let o = radsurf(&["import", "geojson", &good, "--json"]);
    assert!(o.status.success(), "{}", show(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["records"], 2, "{v}");
    for (name, text, what) in [
        ("not-json", fc[..fc.len() - 3].to_string(), "not JSON"),
        (
            "bad-counts",
            fc.replacen("\"counts\": 500", "\"counts\": \"many\"", 1),
            "features[0].properties.counts",
        ),
        (
            "no-time",
            fc.replacen("\"t_s\": 1801.0, ", "", 1),
            "features[1].properties",
        ),
        (
            "bad-point",
            fc.replacen(&format!("[{lon}, {lat}]"), "[\"x\", 1]", 1),
            "features[0].geometry.coordinates",
        ),
    ] {
        let f = scratch.join(&format!("{name}.geojson"));
        std::fs::write(&f, &text).unwrap();
        let out = scratch.join(&format!("{name}-out"));
        let o = radsurf(&["import", "geojson", &good, &f, "--out", &out]);
        assert!(!o.status.success(), "{name}: {}", show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(what) && err.contains("nothing was merged") && !err.contains("panicked"),
            "{name}: {err}"
        );
        assert!(!Path::new(&out).exists(), "{name}: {out} was written");
    }
}

#[test]
fn a_turned_frame_lands_every_point_in_its_pixel_too() {
    // The quick scenario with local +x at bearing 30 degrees: the GeoTIFF's grid is turned
    // (a ModelTransformation), and GDAL must still find each point's cell.
    let scratch = Scratch::new("gis-turned");
    let text = std::fs::read_to_string(radsurf_system_tests::scenario("quick"))
        .unwrap()
        .replace("x_bearing_deg = 90.0", "x_bearing_deg = 30.0");
    assert!(text.contains("x_bearing_deg = 30.0"));
    let file = scratch.join("turned.toml");
    std::fs::write(&file, text).unwrap();
    let out = scratch.join("out");
    let o = radsurf(&["sim", "--scenario", &file, "--out", &out, "--json"]);
    assert!(o.status.success(), "{}", show(&o));
    let tif = format!("{out}/gis/count_rate.tif");
    let info = gdalinfo(&tif);
    let g = geotransform(&info);
    // One column (local +x, 1 m) goes 0.5 m east and 0.866 m north.
    assert!(
        (g[1] - 0.5).abs() < 1e-12 && (g[4] - 0.75f64.sqrt()).abs() < 1e-12,
        "{g:?}"
    );
    let joint: Value =
        serde_json::from_slice(&std::fs::read(format!("{out}/joint.json")).unwrap()).unwrap();
    let ny = joint["ny"].as_i64().unwrap();
    let fc: Value =
        serde_json::from_slice(&std::fs::read(format!("{out}/gis/mission.geojson")).unwrap())
            .unwrap();
    // Each track vertex (at least a hundred of them) and the found source: the cell GDAL
    // finds for its WGS 84 point is the cell of its local position.
    let mut checked = 0;
    for f in fc["features"].as_array().unwrap() {
        let pts: Vec<(f64, f64, f64, f64)> = match f["properties"]["kind"].as_str().unwrap() {
            "source" => {
                let c = &f["geometry"]["coordinates"];
                vec![(
                    c[0].as_f64().unwrap(),
                    c[1].as_f64().unwrap(),
                    f["properties"]["x_m"].as_f64().unwrap(),
                    f["properties"]["y_m"].as_f64().unwrap(),
                )]
            }
            _ => continue,
        };
        for (lon, lat, x, y) in pts {
            let loc = stdout(&tool(
                "gdallocationinfo",
                &["-wgs84", "-xml", &tif, &format!("{lon}"), &format!("{lat}")],
            ));
            let (i, j) = (x.floor() as i64, y.floor() as i64);
            assert!(
                loc.contains(&format!("pixel=\"{i}\" line=\"{}\"", ny - 1 - j)),
                "({x}, {y}): {loc}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 1, "no source was found to check");
    // The track vertices: all at once through gdaltransform into the file's projected metres,
    // then turned back by the bearing to local metres, against the records.
    let csv = std::fs::read_to_string(format!("{out}/records.csv")).unwrap();
    let track = fc["features"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["properties"]["kind"] == "track")
        .unwrap();
    let lonlat: Vec<(f64, f64)> = track["geometry"]["coordinates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
        .collect();
    let projected = to_projected(&tif, &lonlat);
    let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    let ends: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (v[6], v[7])
        })
        .collect();
    assert!(projected.len() > 100 && projected.len() == ends.len() + 1);
    for ((e, n), (x, y)) in projected[1..].iter().zip(&ends) {
        let (lx, ly) = (e * s + n * c, -e * c + n * s);
        assert!(
            (lx - x).abs() < 0.01 && (ly - y).abs() < 0.01,
            "({lx}, {ly}) vs ({x}, {y})"
        );
    }
}
