//! The daemon's command line refuses what it cannot run, with a clear message and a non-zero
//! exit, before it touches the network. (The daemons at work are tested in the workspace's
//! top-level `tests/` package, which runs this binary.)

use std::process::Command;

fn radsurfd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_radsurfd"))
        .args(args)
        .output()
        .expect("run radsurfd")
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("radsurfd-cli-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_robot_not_in_the_scenario_is_refused() {
    let d = scratch("robot");
    let out = radsurfd(&["--robot", "99", "--data-dir", d.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("robot 99 is not in the scenario"), "{err}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_malformed_scenario_or_key_is_refused_by_name() {
    let d = scratch("bad");
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[region]\nvertices = 3\n").unwrap();
    let out = radsurfd(&["--robot", "1", "--scenario", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("invalid scenario") && err.contains("bad.toml"),
        "{err}"
    );
    let key = d.join("swarm.key");
    std::fs::write(&key, "not hex").unwrap();
    let out = radsurfd(&["--robot", "1", "--key", key.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).is_empty());
    std::fs::remove_dir_all(&d).ok();
}
