//! The daemon's command line refuses what it cannot run, with a clear message and a non-zero
//! exit, before it touches the network. (The daemons at work are tested in the workspace's
//! top-level `tests/` package, which runs this binary.)

use radsurf_proto::trust::{Identity, Roster};
use std::path::{Path, PathBuf};
use std::process::Command;

fn radsurfd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_radsurfd"))
        .args(args)
        .output()
        .expect("run radsurfd")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("radsurfd-cli-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes robot 1's key and a roster of swarm `local` holding robot 1; returns their paths.
fn enrol(d: &Path) -> (String, String) {
    let op = Identity::from_seed([1; 32]);
    let me = Identity::from_seed([2; 32]);
    let roster = Roster {
        swarm: "local".into(),
        operator: op.public(),
        robots: vec![(1, me.public())],
    }
    .sign(&op)
    .unwrap();
    let (k, r) = (d.join("robot-1.key"), d.join("roster.toml"));
    std::fs::write(&k, me.to_hex()).unwrap();
    std::fs::write(&r, roster.to_toml()).unwrap();
    (k.display().to_string(), r.display().to_string())
}

fn refused(args: &[&str], want: &str) {
    let out = radsurfd(args);
    assert!(!out.status.success(), "{args:?} ran");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(want), "{args:?}: wanted `{want}` in: {err}");
}

#[test]
fn a_robot_not_in_the_scenario_or_the_roster_is_refused() {
    let d = scratch("robot");
    let (key, roster) = enrol(&d);
    let dd = d.to_str().unwrap();
    let base = ["--data-dir", dd, "--identity", &key, "--roster", &roster];
    let mut a = vec!["--robot", "99"];
    a.extend(base);
    refused(&a, "robot 99 is not in the scenario");
    // Robot 2 is in the default scenario, not in the roster (under robot 1's key).
    let mut a = vec!["--robot", "2", "--robots", "2"];
    a.extend(base);
    refused(&a, "not in the roster");
    // Another swarm's roster.
    let mut a = vec!["--robot", "1", "--swarm", "other"];
    a.extend(base);
    refused(&a, "the roster is for swarm `local`");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_malformed_scenario_key_or_roster_is_refused_by_name() {
    let d = scratch("bad");
    let (key, roster) = enrol(&d);
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[region]\nvertices = 3\n").unwrap();
    let b = bad.to_str().unwrap();
    refused(
        &[
            "--robot",
            "1",
            "--scenario",
            b,
            "--identity",
            &key,
            "--roster",
            &roster,
        ],
        "invalid scenario",
    );
    let junk = d.join("junk.key");
    std::fs::write(&junk, "not hex").unwrap();
    let j = junk.to_str().unwrap();
    refused(
        &["--robot", "1", "--identity", j, "--roster", &roster],
        "64 hexadecimal digits",
    );
    // A roster whose robot key was swapped: its signature no longer verifies.
    let text = std::fs::read_to_string(&roster).unwrap();
    let other = Identity::from_seed([3; 32]).public().to_hex();
    let mine = Identity::from_seed([2; 32]).public().to_hex();
    let forged = d.join("forged.toml");
    std::fs::write(&forged, text.replace(&mine, &other)).unwrap();
    let f = forged.to_str().unwrap();
    refused(
        &["--robot", "1", "--identity", &key, "--roster", f],
        "signature does not verify",
    );
    refused(&["--robot", "1"], "--identity");
    std::fs::remove_dir_all(&d).ok();
}
