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
