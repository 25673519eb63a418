//! `radsurf map survey` and `bench-merge` as a user runs them, and the source-finding goal
//! on every shipped scenario once it has been surveyed.

mod common;
use common::*;

#[test]
fn shipped_scenarios_meet_the_source_finding_goal() {
    for name in SHIPPED {
        let v = json(&["map", "survey", "--scenario", &shipped(name), "--json"]);
        let s = &v["sources"];
        assert_eq!(s["recall"].as_f64(), Some(1.0), "{name}: {v}");
        assert!(s["precision"].as_f64().unwrap() >= 0.9, "{name}: {v}");
        assert!(
            s["mean_position_error_m"].as_f64().unwrap() < 1.0,
            "{name}: {v}"
        );
        for f in v["found"].as_array().unwrap() {
            assert!(
                f["position_sd"][0].as_f64().unwrap() > 0.0
                    && f["activity_sd"].as_f64().unwrap() > 0.0,
                "{name}: {f}"
            );
        }
    }
}

#[test]
fn survey_writes_a_snapshot() {
    let dir = std::env::temp_dir().join(format!("radsurf-survey-{}", std::process::id()));
    let v = json(&["map", "survey", "--out", dir.to_str().unwrap(), "--json"]);
    assert_eq!(v["scenario"], "default");
    for f in [
        "map.json",
        "mean.png",
        "std.png",
        "entropy.png",
        "information.png",
        "exposure.png",
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(bytes.len() > 100, "{f}");
    }
    let snap: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("map.json")).unwrap()).unwrap();
    assert_eq!(snap["nx"], 100);
    assert_eq!(snap["layers"]["mean"].as_array().unwrap().len(), 100 * 100);
    assert_eq!(snap["sources"].as_array().unwrap().len(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_merge_reports_rate_and_memory() {
    let v = json(&["map", "bench-merge", "--records", "2000", "--json"]);
    assert!(v["records_per_sec"].as_f64().unwrap() > 0.0);
    assert_eq!(v["region_cells"].as_u64(), Some(1_000_000));
    assert!(v["tile_bytes"].as_u64().unwrap() < v["dense_bytes"].as_u64().unwrap());
}

/// Noiseless records of lanes `spacing` apart over the quick scenario's 40 m square, in the
/// peer's CSV columns, with the counts its one source (150 cps at (25, 15)) and a 2 cps
/// background give, rounded.
fn quick_csv(spacing: f64) -> String {
    use radsurf_math::exposure::segment_exposure;
    use radsurf_math::Point;
    let mut csv = String::from("origin,seq,t0,t1,x0,y0,x1,y1,counts\n");
    let (mut y, mut seq) = (spacing / 2.0, 0);
    while y < 40.0 {
        for x in 0..40 {
            let (p0, p1) = (
                Point::new(f64::from(x), y),
                Point::new(f64::from(x) + 1.0, y),
            );
            let k = 2.0 + 150.0 * segment_exposure(Point::new(25.0, 15.0), p0, p1, 1.0, 0.5);
            csv.push_str(&format!(
                "1,{seq},{seq}.0,{}.0,{},{y},{},{y},{}\n",
                seq + 1,
                p0.x,
                p1.x,
                k.round()
            ));
            seq += 1;
        }
        y += spacing;
    }
    csv
}

#[test]
fn reconstruct_reads_the_peers_csv_and_scores_the_joint_map() {
    let dir = std::env::temp_dir().join(format!("radsurf-reconstruct-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("records.csv");
    std::fs::write(&csv, quick_csv(4.0)).unwrap();
    let out = dir.join("out");
    let v = json(&[
        "map",
        "reconstruct",
        "--scenario",
        &shipped("quick"),
        "--records",
        csv.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["model"], "joint", "{v}");
    assert_eq!(v["records"], 400, "{v}");
    assert!(v["solve_s"].as_f64().is_some(), "{v}");
    let phantom = v["phantom_activity_fraction"].as_f64().unwrap();
    assert!(phantom < 0.05, "{v}");
    let near = v["sources"][0]["activity_within_3m"].as_f64().unwrap();
    assert!((near - 150.0).abs() < 15.0, "{v}");
    assert!(v["count_rate_rel_rmse"].as_f64().unwrap() < 0.1, "{v}");
    let layers: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("joint.json")).unwrap()).unwrap();
    for (key, file) in [
        ("activity", "activity"),
        ("activity_upper95", "activity_upper95"),
        ("count_rate", "count_rate"),
        ("cleared", "cleared"),
        ("exposure", "joint_exposure"),
    ] {
        let l = layers[key].as_array().unwrap();
        assert_eq!(l.len(), 1600, "{key}");
        assert!(
            l.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)),
            "{key}"
        );
        let png = std::fs::read(out.join(format!("{file}.png"))).unwrap();
        assert_eq!(&png[..4], b"\x89PNG", "{key}");
    }
    assert_eq!(layers["digest"], v["layers_digest"]);
    // Ground far from the source is cleared; the four cells around the source (at their
    // common corner) are not cleared by themselves: the found source explains them (0.5)
    // or, not localised, leaves them open (0).
    let cleared = layers["cleared"].as_array().unwrap();
    assert_eq!(cleared[2 * 40 + 2], 1.0);
    let around = [14 * 40 + 24, 14 * 40 + 25, 15 * 40 + 24, 15 * 40 + 25];
    assert!(
        around
            .iter()
            .all(|&k| cleared[k] == 0.5 || cleared[k] == 0.0),
        "a cell next to the source is cleared"
    );
    // The source is held as a point: found, and its activity drawn into the cell that
    // holds it.
    assert_eq!(v["found"].as_array().map(Vec::len), Some(1), "{v}");
    let activity = layers["activity"].as_array().unwrap();
    let most = around
        .iter()
        .map(|&k| activity[k].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!((most - 150.0).abs() < 20.0, "{most}");
    // Bad input is refused: stderr of the reconstruction of `contents`, which fails (with
    // RUST_BACKTRACE set, as on many developers' machines).
    let refused = |contents: &str| -> String {
        std::fs::write(&csv, contents).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_radsurf"))
            .args([
                "map",
                "reconstruct",
                "--scenario",
                &shipped("quick"),
                "--records",
                csv.to_str().unwrap(),
            ])
            .env("RUST_BACKTRACE", "1")
            .env_remove("RUST_LIB_BACKTRACE")
            .output()
            .expect("run radsurf");
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // A clear error naming the line, nothing written, and the message without a backtrace.
    let err = refused("origin,seq,t0,t1,x0,y0,x1,y1,counts\n1,0,0,1,0,0,1,0,many\n");
    assert!(err.contains("line 2") && err.contains("counts"), "{err}");
    assert!(!err.contains("backtrace"), "{err}");
    // Records that see no cell of the region (another scenario's) are refused, not mapped
    // into "0 of 0 cells cleared".
    let err = refused("origin,seq,t0,t1,x0,y0,x1,y1,counts\n1,0,0,1,500,500,501,500,3\n");
    assert!(
        err.contains("sees a cell of scenario `quick`'s region"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_surveys_records_go_through_csv_into_the_joint_solve() {
    let dir = std::env::temp_dir().join(format!("radsurf-survey-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("survey.csv");
    let survey = json(&[
        "map",
        "survey",
        "--scenario",
        &shipped("mlem_peer"),
        "--lane",
        "8",
        "--records-csv",
        csv.to_str().unwrap(),
        "--json",
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("origin,seq,t0,t1,x0,y0,x1,y1,counts\n"));
    assert_eq!(
        text.lines().count() as u64 - 1,
        survey["records"].as_u64().unwrap()
    );
    let v = json(&[
        "map",
        "reconstruct",
        "--scenario",
        &shipped("mlem_peer"),
        "--records",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["records"], survey["records"], "{v}");
    // The strong source of the peer's world is where the joint map puts its activity.
    let near = v["sources"][0]["activity_within_3m"].as_f64().unwrap();
    assert!((near - 400.0).abs() < 80.0, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}
