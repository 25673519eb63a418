//! The operator's commands as a user types them, against real daemons: `swarm run` end to
//! end, and `swarm up`, `status`, `watch`, `retask` (every kind), `snapshot`, `swarm down`.
//! Each is checked for what a user sees: the exit status, the fields printed, the files
//! written. Every wait is on a condition with a generous bound.

use radsurf_system_tests::{
    free_port, http_get, radsurf, scenario, show, wait_until, Scratch, SwarmDown,
};
use std::time::Duration;

/// The map files every snapshot writes (the GIS ones since the quick scenario has [geo]).
const FILES: [&str; 12] = [
    "map.json",
    "mean.png",
    "std.png",
    "entropy.png",
    "information.png",
    "exposure.png",
    "series.csv",
    "records.csv",
    "scenario.toml",
    "gis/mean.tif",
    "gis/mission.geojson",
    "gis/measurements.n42",
];

fn assert_snapshot_files(dir: &std::path::Path) {
    for f in FILES {
        let p = dir.join(f);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", p.display());
    }
    let png = std::fs::read(dir.join("mean.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "mean.png is no PNG");
    let map: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("map.json")).unwrap()).expect("map.json");
    assert!(map["nx"].as_u64().is_some_and(|n| n > 0), "{}", map["nx"]);
    assert!(map["layers"]["mean"].is_array());
}

fn assert_joint_files(dir: &std::path::Path) {
    for f in [
        "joint.json",
        "activity.png",
        "activity_upper95.png",
        "count_rate.png",
        "cleared.png",
        "joint_exposure.png",
    ] {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", dir.join(f).display());
    }
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("joint.json")).unwrap())
            .expect("joint.json");
    assert!(
        j["digest"].as_str().is_some_and(|d| d.len() == 64),
        "{}",
        j["digest"]
    );
}

/// `swarm run` of the quick scenario's three robots into `out`, as swarm `swarm`, its
/// report as JSON with the joint map.
fn swarm_run_quick(out: &str, swarm: &str) -> std::process::Output {
    radsurf(&[
        "swarm",
        "run",
        "--scenario",
        &scenario("quick"),
        "--robots",
        "3",
        "--out",
        out,
        "--swarm",
        swarm,
        "--json",
        "--joint",
    ])
}

#[test]
fn swarm_run_maps_the_quick_scenario_with_three_daemons() {
    let dir = Scratch::new("swarm-run");
    let swarm = format!("sysrun{}", std::process::id());
    let out = swarm_run_quick(&dir.join("out"), &swarm);
    assert!(out.status.success(), "{}", show(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["robots"], 3, "{v}");
    assert_eq!(v["complete"], true, "{v}");
    assert_eq!(v["digests_agree"], true, "{v}");
    assert_eq!(v["sources"]["matched"], 1, "{v}");
    assert!(
        v["sources"]["mean_position_error_m"].as_f64().unwrap() < 1.0,
        "{v}"
    );
    // The daemons map with the joint model by default: each counted the whole region
    // cleared or explained when it stopped, and so does the canonical map of the records.
    assert_eq!(v["model"], "joint", "{v}");
    assert!(v["fraction_done"].as_f64().unwrap() >= 0.999, "{v}");
    assert!(
        v["joint"]["cleared_region_fraction"].as_f64().unwrap() >= 0.95,
        "{v}"
    );
    // Every daemon answered its stats queryable before it was stopped: its peers' records
    // reached it, with a latency.
    let peers = v["record_latency_to_peers_ms"].as_array().expect("a list");
    assert_eq!(peers.len(), 3, "{v}");
    for p in peers {
        assert!(p["peer_records"].as_u64().is_some_and(|n| n > 0), "{p}");
        assert!(p["p50_ms"].as_f64().is_some_and(|x| x >= 0.0), "{p}");
        assert!(p["p99_ms"].as_f64() >= p["p50_ms"].as_f64(), "{p}");
    }
    assert_snapshot_files(&dir.0.join("out"));
    // The joint map of the same records, scored and written beside the per-cell map.
    let j = &v["joint"];
    assert_eq!(j["model"], "joint", "{v}");
    assert!(
        j["phantom_activity_fraction"].as_f64().unwrap() < 0.2,
        "{j}"
    );
    // The records of a multi-process run depend on its timing, so this sum varies from run
    // to run more than the lockstep one (cli_sim: within 20%): 186 (+24%) was seen once.
    // Within a third still fails a map that loses or doubles the source.
    let near = j["sources"][0]["activity_within_3m"].as_f64().unwrap();
    assert!((near - 150.0).abs() < 50.0, "{j}");
    assert_joint_files(&dir.0.join("out"));
    // The daemons are gone: nothing is left listening for this swarm.
    let status = radsurf(&["status", "--swarm-dir", &dir.join("out/swarm")]);
    assert!(!status.status.success(), "{}", show(&status));

    // Run again into the same directory: a new mission, not the last one resumed from its
    // journals (which, under a new epoch, once made a swarm "complete" after 45 simulated
    // seconds with 14% of the region cleared).
    let again = swarm_run_quick(&dir.join("out"), &swarm);
    assert!(again.status.success(), "{}", show(&again));
    let w: serde_json::Value = serde_json::from_slice(&again.stdout).expect("one JSON object");
    assert_eq!(w["complete"], true, "{w}");
    assert!(w["fraction_done"].as_f64().unwrap() >= 0.999, "{w}");
    assert!(
        w["joint"]["cleared_region_fraction"].as_f64().unwrap() >= 0.95,
        "{w}"
    );
    for id in 1..=3 {
        let log = std::fs::read_to_string(dir.0.join(format!("out/swarm/robot-{id}.log")))
            .unwrap_or_default();
        assert!(log.contains("restored=0"), "robot {id}: {log}");
    }
    assert!(
        String::from_utf8_lossy(&again.stderr)
            .contains("removed an earlier run's journals (3 robot(s))"),
        "{}",
        show(&again)
    );
}

/// `status --json` of the swarm, once every one of `n` robots is in it.
fn status_of(dir: &str, n: usize) -> Vec<serde_json::Value> {
    wait_until(
        &format!("{n} robots in `status --json`"),
        Duration::from_secs(90),
        || {
            let o = radsurf(&["status", "--swarm-dir", dir, "--json"]);
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).ok()?;
            let a = v.as_array()?.clone();
            (o.status.success() && a.len() == n).then_some(a)
        },
        || show(&radsurf(&["status", "--swarm-dir", dir, "--json"])),
    )
}

fn retask(dir: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["retask", "--swarm-dir", dir];
    all.extend_from_slice(args);
    radsurf(&all)
}

#[test]
fn operator_commands_against_a_running_swarm() {
    let scratch = Scratch::new("operator");
    let out_dir = scratch.join("out");
    let dir = scratch.join("out/swarm");
    let swarm = format!("sysops{}", std::process::id());
    let addr = format!("127.0.0.1:{}", free_port());
    let up = radsurf(&[
        "swarm",
        "up",
        "--scenario",
        &scenario("quick"),
        "--robots",
        "3",
        "--time-scale",
        "20",
        "--out",
        &out_dir,
        "--swarm",
        &swarm,
        "--dashboard",
        &addr,
    ]);
    let _down = SwarmDown(dir.clone());
    assert!(up.status.success(), "{}", show(&up));
    assert!(
        String::from_utf8_lossy(&up.stdout).contains(&format!("dashboard at http://{addr}/")),
        "{}",
        show(&up)
    );
    assert!(
        String::from_utf8_lossy(&up.stdout).contains("3 daemon(s)"),
        "{}",
        show(&up)
    );

    // status: every robot with its fields, as JSON and as a table.
    let robots = status_of(&dir, 3);
    for (k, r) in robots.iter().enumerate() {
        assert_eq!(r["id"], k as u64 + 1, "{r}");
        assert!(
            r["position"].as_array().is_some_and(|p| p.len() == 2),
            "{r}"
        );
        for field in ["mode", "plan_version", "records", "fraction_at_target"] {
            assert!(!r[field].is_null(), "{field} missing in {r}");
        }
    }
    // A second swarm into the same directory while this one runs is refused, and names
    // the way out; the running one is untouched.
    let again = swarm_run_quick(&out_dir, &swarm);
    assert!(!again.status.success(), "{}", show(&again));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("a swarm still runs from"),
        "{}",
        show(&again)
    );
    assert_eq!(status_of(&dir, 3).len(), 3);
    let table = radsurf(&["status", "--swarm-dir", &dir]);
    assert!(table.status.success(), "{}", show(&table));
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.starts_with("robot  position"), "{text}");
    assert_eq!(text.lines().count(), 4, "{text}");

    // watch, bounded: the table twice, then a clean exit.
    let w = radsurf(&["watch", "--swarm-dir", &dir, "--updates", "2"]);
    assert!(w.status.success(), "{}", show(&w));
    let text = String::from_utf8_lossy(&w.stdout);
    assert_eq!(text.matches("robot  position").count(), 2, "{text}");
    assert!(!text.contains('\x1b'), "escape codes on a pipe: {text:?}");

    // dashboard (started by `swarm up --dashboard`): the page, the robots in its state, a
    // solved map's layers as PNG, and a 404 that names the layers.
    let dash_log = || {
        std::fs::read_to_string(std::path::Path::new(&dir).join("dashboard.log"))
            .unwrap_or_default()
    };
    let state = wait_until(
        "the dashboard to show three robots and a solved map",
        Duration::from_secs(90),
        || {
            let (code, body) = http_get(&addr, "/api/state")?;
            let v: serde_json::Value = serde_json::from_slice(&body).ok()?;
            (code == 200 && v["robots"].as_array()?.len() == 3 && !v["map"].is_null()).then_some(v)
        },
        dash_log,
    );
    assert!(state["records"].as_u64().unwrap() > 0, "{state}");
    for r in state["robots"].as_array().unwrap() {
        assert_eq!(r["lost"], false, "{r}");
    }
    let (code, page) = http_get(&addr, "/").expect("the page");
    assert_eq!(code, 200);
    assert!(String::from_utf8_lossy(&page).contains("radsurf dashboard"));
    let (code, png) = http_get(&addr, "/api/layer/activity").expect("a layer");
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&png));
    assert_eq!(&png[1..4], b"PNG");
    let (code, body) = http_get(&addr, "/api/layer/nonsense").expect("an answer");
    assert_eq!(code, 404);
    assert!(String::from_utf8_lossy(&body).contains("count_rate"));

    // A dashboard of its own joining through one daemon's endpoint, then through a Zenoh
    // configuration file: both see the three robots.
    let endpoint = std::fs::read_to_string(std::path::Path::new(&dir).join("endpoints"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    let zconf = scratch.join("dashboard-zenoh.json5");
    std::fs::write(
        &zconf,
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:0"] }}, connect: {{ endpoints: ["{endpoint}"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"#
        ),
    )
    .unwrap();
    for how in [["--connect", &endpoint], ["--zenoh-config", &zconf]] {
        let addr2 = format!("127.0.0.1:{}", free_port());
        let log = scratch.join("dashboard2.log");
        let mut child = std::process::Command::new(radsurf_system_tests::bin("radsurf"))
            .args([
                "dashboard",
                "--swarm-dir",
                &dir,
                "--listen",
                &addr2,
                how[0],
                how[1],
            ])
            .stdout(std::fs::File::create(&log).unwrap())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        wait_until(
            &format!("a dashboard joined with {} to show three robots", how[0]),
            Duration::from_secs(90),
            || {
                let (code, body) = http_get(&addr2, "/api/state")?;
                let v: serde_json::Value = serde_json::from_slice(&body).ok()?;
                (code == 200 && v["robots"].as_array()?.len() == 3).then_some(())
            },
            || std::fs::read_to_string(&log).unwrap_or_default(),
        );
        let _ = child.kill();
        let _ = child.wait();
    }

    // retask with WGS 84 vertices (`--geo`, placed by the scenario's [geo]): the corners of
    // the local rectangle (0, 0)-(30, 40), converted by GDAL's PROJ with the frame's
    // definition (a transverse Mercator at the origin, +x east).
    let corners = latlon_of(
        "+proj=tmerc +lat_0=51.4779 +lon_0=-0.0015 +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m",
        &[(0.0, 0.0), (30.0, 0.0), (30.0, 40.0), (0.0, 40.0)],
    );
    let geo: Vec<String> = corners
        .iter()
        .map(|(la, lo)| format!("{la:.10},{lo:.10}"))
        .collect();
    let mut args = vec!["region", "--geo"];
    args.extend(geo.iter().map(String::as_str));
    let o = retask(&dir, &args);
    assert!(o.status.success(), "retask {args:?}: {}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("adopted by robot(s) [1, 2, 3]"),
        "{}",
        show(&o)
    );

    // retask, every kind: each is confirmed by all three robots.
    let kinds: [&[&str]; 8] = [
        &["region", "0,0 30,0 30,40 0,40"],
        &["focus", "--weight", "3", "0,0", "10,0", "10,10", "0,10"],
        &["clear-focus"],
        &["target", "3.5"],
        &["pause"],
        &["resume"],
        &["recall"],
        &["release"],
    ];
    for args in kinds {
        let o = retask(&dir, args);
        assert!(o.status.success(), "retask {args:?}: {}", show(&o));
        let said = String::from_utf8_lossy(&o.stdout);
        assert!(
            said.contains("sent as plan @") && said.contains("adopted by robot(s) [1, 2, 3]"),
            "retask {args:?}: {said}"
        );
        // What the robots do shows in their state.
        let want = match args[0] {
            "pause" => Some("paused"),
            "recall" => Some("recalled"),
            _ => None,
        };
        if let Some(mode) = want {
            wait_until(
                &format!("every robot {mode}"),
                Duration::from_secs(30),
                || {
                    let rs = status_of(&dir, 3);
                    rs.iter().all(|r| r["mode"] == mode).then_some(())
                },
                || format!("{:?}", status_of(&dir, 3)),
            );
        }
    }
    // A bad retask is refused before anything is sent, with a reason.
    let bad = retask(&dir, &["region", "0,0", "10,10", "0,10", "10,0"]);
    assert!(!bad.status.success(), "{}", show(&bad));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("region"), "{err}");
    let bad = retask(&dir, &["region", "0,0", "x", "1,1"]);
    assert!(!bad.status.success(), "{}", show(&bad));
    let bad = retask(&dir, &["target", "NaN"]);
    assert!(!bad.status.success(), "{}", show(&bad));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("refused before sending"),
        "{}",
        show(&bad)
    );
    // Every robot follows the same plan: the last one sent (release), on the region given.
    let rs = status_of(&dir, 3);
    let v = rs[0]["plan_version"].as_u64().unwrap();
    assert!(v > 0);
    for r in &rs {
        assert_eq!(r["plan_version"], v, "{r}");
        for field in ["map", "digest", "lacks_records", "refused", "flagged_by"] {
            assert!(!r[field].is_null(), "{field} missing in {r}");
        }
        assert_ne!(r["map"], "different", "{r}");
    }

    // snapshot: the merged map of a live robot, written out.
    let snap = scratch.join("snap");
    let o = radsurf(&["snapshot", "--swarm-dir", &dir, "--out", &snap]);
    assert!(o.status.success(), "{}", show(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("snapshot of robot") && said.contains("records"),
        "{said}"
    );
    assert_snapshot_files(std::path::Path::new(&snap));
    // ...with its GIS files, since the scenario has [geo].
    for f in [
        "activity.tif",
        "mean.tif",
        "mission.geojson",
        "measurements.n42",
    ] {
        let p = std::path::Path::new(&snap).join("gis").join(f);
        assert!(
            std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0) > 0,
            "{}",
            p.display()
        );
    }
    // ...under the plan in force: the new region, target 3.5, released.
    let plan: serde_json::Value =
        serde_json::from_slice(&std::fs::read(format!("{snap}/plan.json")).unwrap()).unwrap();
    assert_eq!(plan["version"], v, "{plan}");
    assert_eq!(plan["target_bits"], 3.5, "{plan}");
    assert_eq!(plan["recalled"], false, "{plan}");
    assert_eq!(plan["region"][1][0], 30.0, "{plan}");
    let map: serde_json::Value =
        serde_json::from_slice(&std::fs::read(format!("{snap}/map.json")).unwrap()).unwrap();
    assert_eq!(
        map["nx"], 30,
        "the map covers the plan's region: {}",
        map["nx"]
    );

    // One robot restarted: it comes back on the plan in force, and `swarm down` knows it.
    let o = radsurf(&["swarm", "restart", "--swarm-dir", &dir, "--robot", "2"]);
    assert!(o.status.success(), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("robot 2 restarted"),
        "{}",
        show(&o)
    );
    wait_until(
        "robot 2 back on the plan in force",
        Duration::from_secs(60),
        || {
            let rs = status_of(&dir, 3);
            rs.iter()
                .all(|r| r["plan_version"] == v && r["heard_s_ago"].as_f64() < Some(2.0))
                .then_some(())
        },
        || format!("{:?}", status_of(&dir, 3)),
    );
    let o = radsurf(&["swarm", "restart", "--swarm-dir", &dir, "--robot", "7"]);
    assert!(!o.status.success(), "{}", show(&o));

    // swarm down stops them all; afterwards no robot answers.
    let o = radsurf(&["swarm", "down", "--swarm-dir", &dir]);
    assert!(o.status.success(), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("stopped 3 daemon(s)"),
        "{}",
        show(&o)
    );
    // The dashboard went with them, and its token with it.
    assert!(
        !std::path::Path::new(&dir).join("dashboard.token").exists(),
        "the token outlived the dashboard"
    );
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("stopped the dashboard"),
        "{}",
        show(&o)
    );
    assert!(
        http_get(&addr, "/api/state").is_none(),
        "the dashboard still answers"
    );
    let o = radsurf(&["status", "--swarm-dir", &dir]);
    assert!(!o.status.success(), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no robot heard"),
        "{}",
        show(&o)
    );
    let o = radsurf(&["snapshot", "--swarm-dir", &dir, "--out", &snap]);
    assert!(!o.status.success(), "{}", show(&o));

    // A stopped robot's journal exports as N42, and imports back to the same map.
    let n42 = scratch.join("robot-1.n42");
    let journal = format!("{dir}/robot-1");
    let quick = scenario("quick");
    let o = radsurf(&[
        "export",
        "n42",
        "--journal",
        &journal,
        "--scenario",
        &quick,
        "--out",
        &n42,
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    let digest = said
        .split("map digest ")
        .nth(1)
        .map(|d| d.trim_end_matches([')', '\n']).to_string());
    let o = radsurf(&["import", "n42", &n42, "--scenario", &quick, "--json"]);
    assert!(o.status.success(), "{}", show(&o));
    let imp: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(imp["records"].as_u64().unwrap() > 0, "{imp}");
    assert_eq!(imp["digest"].as_str(), digest.as_deref(), "{said} / {imp}");
}

/// WGS 84 (latitude, longitude) of local points of the projected CRS `proj`, by GDAL's
/// PROJ: an outside converter.
fn latlon_of(proj: &str, pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    radsurf_system_tests::gdaltransform(proj, "EPSG:4326", pts)
        .into_iter()
        .map(|(lon, lat)| (lat, lon))
        .collect()
}
