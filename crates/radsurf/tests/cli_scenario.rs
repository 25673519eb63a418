//! `radsurf scenario check` and `show` as a user runs them.

mod common;
use common::*;

#[test]
fn show_prints_a_scenario_that_check_accepts() {
    let out = radsurf(&["scenario", "show"]);
    assert!(out.status.success());
    let dir = std::env::temp_dir().join(format!("radsurf-scn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("default.toml");
    std::fs::write(&file, &out.stdout).unwrap();
    let out = radsurf(&["scenario", "check", file.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["name"], "default");
    assert_eq!(v["region_area_m2"].as_f64(), Some(10000.0));
    assert_eq!(v["robots"].as_u64(), Some(1));
    assert_eq!(v["sources"].as_u64(), Some(1));

    // A broken copy names the field and does not panic.
    let bad = String::from_utf8(std::fs::read(&file).unwrap())
        .unwrap()
        .replace("activity = 400.0", "activity = -1.0");
    std::fs::write(&file, bad).unwrap();
    let out = radsurf(&["scenario", "check", file.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sources[0].activity") && !err.contains("panicked"),
        "{err}"
    );
    let out = radsurf(&[
        "scenario",
        "check",
        dir.join("missing.toml").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn shipped_scenarios_check() {
    let dir = format!("{}/../../deploy/scenarios", env!("CARGO_MANIFEST_DIR"));
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(str::to_string))?
        })
        .collect();
    names.sort();
    for must in SHIPPED
        .iter()
        .chain(&["mlem_peer", "road_spill", "patch_and_source"])
    {
        assert!(
            names.iter().any(|n| n == must),
            "{must} not shipped: {names:?}"
        );
    }
    for name in &names {
        let out = radsurf(&["scenario", "check", &shipped(name)]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).starts_with("ok:"));
    }
}
