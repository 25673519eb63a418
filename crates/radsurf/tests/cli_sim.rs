//! `radsurf sim` and `radsurf bench strategies` as a user runs them.

use std::path::PathBuf;
mod common;
use common::*;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("radsurf-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The default scenario cut to `secs` of simulated time.
fn short_scenario(dir: &std::path::Path, secs: f64) -> PathBuf {
    let text = String::from_utf8(radsurf(&["scenario", "show"]).stdout)
        .unwrap()
        .replace("duration_s = 3600.0", &format!("duration_s = {secs}"));
    let p = dir.join("short.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn sim_json_has_every_field_and_repeats_exactly() {
    let dir = temp("sim");
    let scn = short_scenario(&dir, 200.0);
    let run = || {
        let out = radsurf(&[
            "sim",
            "--scenario",
            scn.to_str().unwrap(),
            "--robots",
            "2",
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for k in [
            "scenario",
            "strategy",
            "complete",
            "sim_time_s",
            "fraction_at_target",
            "mean_entropy_bits",
            "sources",
            "distance_m",
            "escapes",
            "bytes_per_robot_per_s",
            "wall_s",
            "digests_agree",
            "model",
            "t_complete_s",
            "t_sources_s",
            "phantom_activity_fraction",
            "count_rate_rel_rmse",
            "areas",
            "mean_count_rate_rel_rmse",
            "layers_digest",
            "cell",
        ] {
            assert!(v.get(k).is_some(), "missing {k}: {v}");
        }
        // The joint model is the default.
        assert_eq!(v["model"], "joint", "{v}");
        for k in [
            "true",
            "found",
            "precision",
            "recall",
            "mean_position_error_m",
            "mean_activity_error_pct",
        ] {
            assert!(v["sources"].get(k).is_some(), "missing sources.{k}: {v}");
        }
        // Timing, not results: it varies from run to run.
        for k in ["wall_s", "tick_us", "mission_wall_s", "sim_s_per_wall_s"] {
            v.as_object_mut().unwrap().remove(k);
        }
        v["joint"].as_object_mut().unwrap().remove("solve_s");
        v
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b, "two runs of the same scenario and seed differ");
    assert_eq!(a["sim_time_s"].as_f64(), Some(200.0));
    assert_eq!(a["strategy"], "surf");
    assert!(a["bytes_per_robot_per_s"].as_f64().unwrap() > 0.0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sim_out_writes_snapshot_and_series() {
    let dir = temp("simout");
    let scn = short_scenario(&dir, 120.0);
    let out_dir = dir.join("out");
    let out = radsurf(&[
        "sim",
        "--scenario",
        scn.to_str().unwrap(),
        "--strategy",
        "lawnmower",
        "--snapshot-every",
        "60",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("lawnmower") && text.contains("sources:"),
        "{text}"
    );
    for f in [
        "map.json",
        "mean.png",
        "entropy.png",
        "exposure.png",
        "series.csv",
    ] {
        assert!(out_dir.join(f).exists(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out_dir.join("series.csv")).unwrap();
    assert!(csv.starts_with(
        "t_s,fraction_at_target,mean_entropy_bits,fraction_done,count_rate_rel_rmse,snapshot_count_rate_rel_rmse\n"
    ));
    assert!(csv.lines().count() >= 10);
    // A snapshot scored at 0, 60 and 120 s (the first sample at or after each).
    let snapshots: Vec<f64> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5))
        .filter(|v| !v.is_empty())
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(snapshots.len() >= 2, "{csv}");
    assert!(
        snapshots.iter().all(|v| v.is_finite() && *v >= 0.0),
        "{csv}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_strategy_is_refused_clearly() {
    let out = radsurf(&["sim", "--strategy", "teleport"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("teleport") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn bench_speed_refuses_an_unknown_map_model_for_the_square_kilometre() {
    let out = radsurf(&["bench", "speed", "--km-model", "voxel"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("voxel") && err.contains("--km-model") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn a_negative_snapshot_interval_is_refused_clearly() {
    let out = radsurf(&["sim", "--snapshot-every=-5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--snapshot-every") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn bench_strategies_writes_a_table_and_plots() {
    let dir = temp("bench");
    let scn = short_scenario(&dir, 60.0);
    let out = radsurf(&[
        "bench",
        "strategies",
        "--scenario",
        scn.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--seeds",
        "3,4",
        "--joint",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(dir.join("strategies.md")).unwrap();
    for s in ["surf", "lawnmower", "lloyd", "random"] {
        // Each strategy ran twice; none completes in 60 s.
        assert!(md.contains(&format!("| {s} | 0 / 2 |")), "{md}");
    }
    // The second table scores the maps of every strategy against the truth.
    assert!(md.contains("joint map of the same records"), "{md}");
    assert_eq!(md.matches("| default | 1 |").count(), 8, "{md}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("seed 3") && err.contains("seed 4"), "{err}");
    assert!(dir.join("fraction_default.png").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_default_scenario_single_robot_locates_the_source_within_half_a_metre() {
    // A full hour of the embedded scenario with its one robot (seed 7). Its records once
    // led the source fit into a local optimum 0.94 m from the source (activity 333 for 400)
    // that claimed 0.02 m of uncertainty; the fit now tries points around each source.
    let out = radsurf(&["sim", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &v["sources"];
    assert_eq!(s["matched"], 1, "{v}");
    let err = s["mean_position_error_m"].as_f64().unwrap();
    assert!(err < 0.5, "position error {err} m: {v}");
    let act = s["mean_activity_error_pct"].as_f64().unwrap();
    assert!(act < 5.0, "activity error {act}%: {v}");
}

#[test]
fn sim_joint_scores_the_joint_map_of_the_same_records_beside_the_cell_map() {
    let dir = temp("sim-joint");
    let text = std::fs::read_to_string(shipped("quick"))
        .unwrap()
        .replace("duration_s = 2000.0", "duration_s = 600.0");
    let scn = dir.join("quick600.toml");
    std::fs::write(&scn, text).unwrap();
    let v = json(&[
        "sim",
        "--scenario",
        scn.to_str().unwrap(),
        "--robots",
        "2",
        "--json",
        "--joint",
        "--model",
        "cell",
    ]);
    assert_eq!(v["model"], "cell", "{v}");
    let j = &v["joint"];
    assert_eq!(j["model"], "joint", "{v}");
    assert_eq!(j["converged"], true, "{j}");
    // On the same records the joint map puts its activity where the source is, and its
    // count rates are far closer to the truth than the per-cell model's.
    let near = j["sources"][0]["activity_within_3m"].as_f64().unwrap();
    assert!((near - 150.0).abs() < 30.0, "{j}");
    assert!(
        j["sources"][0]["centroid_error_m"].as_f64().unwrap() < 1.0,
        "{j}"
    );
    let (jp, cp) = (
        j["phantom_activity_fraction"].as_f64().unwrap(),
        v["phantom_activity_fraction"].as_f64().unwrap(),
    );
    assert!(jp < 0.2 && jp < cp, "joint {jp}, cell {cp}");
    let (jr, cr) = (
        j["count_rate_rel_rmse"].as_f64().unwrap(),
        v["count_rate_rel_rmse"].as_f64().unwrap(),
    );
    assert!(jr < 0.2 && jr < cr, "joint {jr}, cell {cr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_canonical_joint_map_of_a_finished_quick_run_is_close_to_the_truth() {
    let o = radsurf(&["sim", "--scenario", &shipped("quick"), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["complete"], true, "{v}");
    let phantom = v["phantom_activity_fraction"].as_f64().unwrap();
    let rmse = v["count_rate_rel_rmse"].as_f64().unwrap();
    assert!(
        phantom <= 0.05 && rmse <= 0.10,
        "phantom {phantom}, count-rate error {rmse}"
    );
}

#[test]
fn robots_map_and_finish_with_the_joint_model_when_the_scenario_says_so() {
    let dir = temp("joint-robots");
    let text = std::fs::read_to_string(shipped("quick")).unwrap() + "\n[map]\nmodel = \"joint\"\n";
    let scn = dir.join("joint.toml");
    std::fs::write(&scn, text).unwrap();
    let o = radsurf(&["sim", "--scenario", scn.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["model"], "joint", "{v}");
    // The one robot clears the region and localises the 150 cps source within the time.
    assert_eq!(v["complete"], true, "{v}");
    assert_eq!(v["sources"]["recall"], 1.0, "{v}");
    assert_eq!(v["sources"]["precision"], 1.0, "{v}");
    // (How good the canonical joint map of these records is, is the next test's business.)
    // The run's canonical joint map: its layers' digest and cleared ground.
    assert!(
        v["layers_digest"].as_str().is_some_and(|d| d.len() == 64),
        "{v}"
    );
    assert!(
        v["joint"]["cleared_region_fraction"].as_f64().unwrap() > 0.95,
        "{v}"
    );
    // The per-cell map of the same records is reported beside it.
    assert_eq!(v["cell"]["model"], "cell", "{v}");
    // --model overrides the scenario.
    let o = radsurf(&[
        "sim",
        "--scenario",
        scn.to_str().unwrap(),
        "--model",
        "cell",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["model"], "cell", "{v}");
    let bad = radsurf(&["sim", "--model", "voxel"]);
    assert!(!bad.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lanes_across_a_road_spill_raise_no_change_alarm() {
    // road_spill with the lawnmower, seed 1: a world that does not change. The onset test
    // once took a lane along the spilled road, reading more than the map's cells of it from
    // the lanes before, for a point source that had appeared there: one false alarm, and
    // the canonical map, its older records there forgotten, at a count-rate error of 1.98.
    let v = json(&[
        "sim",
        "--scenario",
        &shipped("road_spill"),
        "--strategy",
        "lawnmower",
        "--seed",
        "1",
        "--json",
        "--sources-every",
        "0",
        "--score-every",
        "0",
    ]);
    assert_eq!(v["complete"], true, "{v}");
    assert_eq!(v["false_alarms"], 0, "{v}");
    assert!(v["count_rate_rel_rmse"].as_f64().unwrap() < 0.2, "{v}");
}
