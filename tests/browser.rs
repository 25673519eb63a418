//! The dashboard in a real browser: Debian's headless Chromium, driven through chromedriver
//! (WebDriver), against a real local swarm of three daemons started by `swarm up
//! --dashboard`. What an operator does and sees: the robots' markers appear and move, a
//! found source appears, a read-only page cannot command, a region drawn with the page's
//! own controls is refused when not convex and adopted by every robot when it is (checked
//! with `radsurf status`), and a robot killed with SIGKILL turns LOST. A screenshot is kept
//! in the test's output folder. Every wait is on a condition with a generous bound.

use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::{Client, ClientBuilder, Locator};
use radsurf_system_tests::{free_port, radsurf, show, wait_until, Scratch, SwarmDown};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The browser and its driver: Debian's packages (`.ci/run` installs them), or where
/// `RADSURF_CHROMIUM` and `RADSURF_CHROMEDRIVER` say.
fn browser_binaries() -> (PathBuf, PathBuf) {
    let pick = |var: &str, default: &str| {
        let p = PathBuf::from(std::env::var(var).unwrap_or_else(|_| default.to_string()));
        assert!(
            p.exists(),
            "{} not found: the browser test needs Debian's chromium and chromium-driver \
             (`apt-get install chromium chromium-driver`; .ci/run installs them), or {var}",
            p.display()
        );
        p
    };
    (
        pick("RADSURF_CHROMIUM", "/usr/bin/chromium"),
        pick("RADSURF_CHROMEDRIVER", "/usr/bin/chromedriver"),
    )
}

/// Starts chromedriver on a free loopback port and a headless Chromium session through it,
/// with a fresh profile in `scratch`. The driver stops when the returned guard drops.
async fn browser(chromium: &Path, chromedriver: &Path, scratch: &Scratch) -> (Reap, Client) {
    let port = free_port();
    let driver = Reap(
        Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver"),
    );
    wait_until(
        "chromedriver to listen",
        Duration::from_secs(30),
        || std::net::TcpStream::connect(("127.0.0.1", port)).ok(),
        String::new,
    );
    let profile = scratch.join("chrome-profile");
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": chromium,
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--disable-quic", "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--window-size=1500,1100",
                     format!("--user-data-dir={profile}")],
        }),
    );
    let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .expect("a browser session");
    (driver, c)
}

/// Kills and reaps a child process when dropped.
struct Reap(Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `script` in the page until it returns something other than null or false, or
/// panics after `bound` saying `what` and what the page shows.
async fn until(c: &Client, what: &str, bound: Duration, script: &str, args: Vec<Value>) -> Value {
    let start = Instant::now();
    loop {
        match c.execute(script, args.clone()).await {
            Ok(v) if !(v.is_null() || v == Value::Bool(false)) => return v,
            Ok(_) => {}
            Err(e) => panic!("the page's script for {what} failed: {e}"),
        }
        if start.elapsed() >= bound {
            let text = c
                .execute("return document.body.innerText", vec![])
                .await
                .unwrap_or_default();
            panic!("timed out after {bound:?} waiting for {what}; the page shows:\n{text}");
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Clicks the map at world points `pts` (metres), through the pointer as a person does.
async fn click_map(c: &Client, pts: &[[f64; 2]]) {
    let screen = c
        .execute(
            "const svg = document.getElementById('over'), m = svg.getScreenCTM();
             return arguments[0].map(([x, y]) => { const p = svg.createSVGPoint();
               p.x = x; p.y = -y; const q = p.matrixTransform(m); return [q.x, q.y]; });",
            vec![json!(pts)],
        )
        .await
        .expect("screen coordinates of the map");
    let mut mouse = MouseActions::new("mouse".into());
    for p in screen.as_array().unwrap() {
        mouse = mouse
            .then(PointerAction::MoveTo {
                duration: None,
                x: p[0].as_f64().unwrap().round(),
                y: p[1].as_f64().unwrap().round(),
            })
            .then(PointerAction::Down {
                button: MOUSE_BUTTON_LEFT,
            })
            .then(PointerAction::Up {
                button: MOUSE_BUTTON_LEFT,
            });
    }
    c.perform_actions(mouse).await.expect("clicks on the map");
}

async fn click(c: &Client, css: &str) {
    c.find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("no {css}: {e}"))
        .click()
        .await
        .unwrap_or_else(|e| panic!("clicking {css}: {e}"));
}

/// The robots' plan versions from `radsurf status --json`.
fn plan_versions(dir: &str) -> Option<Vec<u64>> {
    let o = radsurf(&["status", "--swarm-dir", dir, "--json"]);
    let v: Value = serde_json::from_slice(&o.stdout).ok()?;
    v.as_array()?
        .iter()
        .map(|r| r["plan_version"].as_u64())
        .collect()
}

fn pid_of(dir: &str, robot: u32) -> u32 {
    let pids = std::fs::read_to_string(Path::new(dir).join("pids")).expect("the pids file");
    pids.lines()
        .filter_map(|l| l.split_once(' '))
        .find(|(id, _)| id.parse() == Ok(robot))
        .and_then(|(_, p)| p.trim().parse().ok())
        .expect("robot's pid")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_in_headless_chromium_shows_the_swarm_and_retasks_it() {
    let (chromium, chromedriver) = browser_binaries();
    let scratch = Scratch::new("browser");
    let out_dir = scratch.join("out");
    let dir = scratch.join("out/swarm");
    let addr = format!("127.0.0.1:{}", free_port());
    let swarm = format!("sysweb{}", std::process::id());
    // Ten times real time: the mission lasts long enough to watch and retask it.
    let up = radsurf(&[
        "swarm",
        "up",
        "--robots",
        "3",
        "--time-scale",
        "10",
        "--out",
        &out_dir,
        "--swarm",
        &swarm,
        "--dashboard",
        &addr,
    ]);
    let _down = SwarmDown(dir.clone());
    assert!(up.status.success(), "{}", show(&up));
    let token = std::fs::read_to_string(Path::new(&dir).join("dashboard.token"))
        .expect("the dashboard keeps its token")
        .trim()
        .to_string();
    assert!(
        String::from_utf8_lossy(&up.stdout).contains(&format!("?token={token}")),
        "{}",
        show(&up)
    );

    let (_driver, c) = browser(&chromium, &chromedriver, &scratch).await;
    let minute = Duration::from_secs(60);

    // Read-only: the page without the token.
    c.goto(&format!("http://{addr}/")).await.expect("the page");
    let first = until(
        &c,
        "three robot markers",
        minute,
        "const g = [...document.querySelectorAll('g.robot')];
         return g.length === 3 ? g.map((e) => [e.dataset.id, e.dataset.x, e.dataset.y]) : null;",
        vec![],
    )
    .await;
    until(
        &c,
        "a robot marker to move",
        minute,
        "const now = [...document.querySelectorAll('g.robot')].map((e) => [e.dataset.id, e.dataset.x, e.dataset.y]);
         return now.some((r) => { const was = arguments[0].find((w) => w[0] === r[0]);
           return was && (was[1] !== r[1] || was[2] !== r[2]); });",
        vec![first],
    )
    .await;
    let ro = c
        .execute(
            "return [document.getElementById('draw').disabled, document.getElementById('pause').disabled,
                     document.getElementById('ro').textContent];",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(ro[0], true, "{ro}");
    assert_eq!(ro[1], true, "{ro}");
    assert!(ro[2].as_str().unwrap().contains("Read-only"), "{ro}");
    // Even a command sent from the page by hand is refused without the token.
    let status = c
        .execute_async(
            "const done = arguments[arguments.length - 1];
             fetch('/api/command', {method: 'POST', headers: {'Content-Type': 'application/json'},
               body: JSON.stringify({command: 'pause'})}).then((r) => done(r.status), (e) => done(String(e)));",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(status, 401, "{status}");
    // The map is drawn and a source is found.
    until(
        &c,
        "a found source's marker",
        Duration::from_secs(240),
        "return document.querySelectorAll('g.source').length >= 1 && document.getElementById('grid').dataset.seq;",
        vec![],
    )
    .await;
    let first_paint = c
        .execute(
            "return document.getElementById('grid').dataset.firstPaintMs;",
            vec![],
        )
        .await
        .unwrap();
    eprintln!("first map paint {first_paint} ms after navigation (100 m x 100 m map)");

    // With the token: draw regions through the page's own controls.
    c.goto(&format!("http://{addr}/?token={token}"))
        .await
        .expect("the page with the token");
    until(
        &c,
        "the controls to be enabled",
        minute,
        "return !document.getElementById('draw').disabled && document.querySelectorAll('g.robot').length === 3;",
        vec![],
    )
    .await;
    let search = c.execute("return location.search", vec![]).await.unwrap();
    assert!(
        !search.as_str().unwrap().contains("token"),
        "the token stays in the address bar: {search}"
    );
    // A bow tie is not convex: the page says so, and nothing is sent.
    click(&c, "#draw").await;
    click_map(
        &c,
        &[[10.0, 10.0], [60.0, 60.0], [60.0, 10.0], [10.0, 60.0]],
    )
    .await;
    click(&c, "#send").await;
    let msg = until(
        &c,
        "the refusal of a bow tie",
        minute,
        "const m = document.getElementById('msg'); return m.className === 'error' && m.textContent;",
        vec![],
    )
    .await;
    assert!(
        msg.as_str().unwrap().contains("not a convex polygon"),
        "{msg}"
    );
    // A convex region inside the mission area is sent and adopted by all three.
    click(&c, "#draw").await;
    click_map(&c, &[[2.0, 2.0], [80.0, 2.0], [80.0, 90.0], [2.0, 90.0]]).await;
    click(&c, "#send").await;
    let msg = until(
        &c,
        "the region to be sent",
        minute,
        "const m = document.getElementById('msg'); return m.className === 'ok' && m.textContent.startsWith('Sent') && m.textContent;",
        vec![],
    )
    .await;
    let version: u64 = msg
        .as_str()
        .unwrap()
        .split_whitespace()
        .nth(3)
        .and_then(|v| v.trim_end_matches(';').parse().ok())
        .unwrap_or_else(|| panic!("no plan version in {msg}"));
    wait_until(
        "every robot to adopt the drawn region (radsurf status)",
        minute,
        || {
            let v = plan_versions(&dir)?;
            (v.len() == 3 && v.iter().all(|&p| p >= version)).then_some(())
        },
        || show(&radsurf(&["status", "--swarm-dir", &dir, "--json"])),
    );
    until(
        &c,
        "the page to show who adopted it",
        minute,
        "const r = document.querySelector('#commands tr'); return r && r.children[2].textContent === '1, 2, 3';",
        vec![],
    )
    .await;
    let region = c
        .execute(
            "return document.querySelector('polygon.region').getAttribute('points');",
            vec![],
        )
        .await
        .unwrap();
    assert!(region.as_str().unwrap().contains("80"), "{region}");

    // A robot killed with SIGKILL turns LOST.
    let pid = pid_of(&dir, 3);
    let killed = Command::new("kill")
        .args(["-9", &pid.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    until(
        &c,
        "robot 3 to be shown lost",
        minute,
        "return document.querySelector('g.robot.lost[data-id=\"3\"]') !== null
           && [...document.querySelectorAll('#robots tr.lost')].length === 1;",
        vec![],
    )
    .await;
    // The snapshot link gives the snapshot's files in one zip.
    let got = c
        .execute_async(
            "const done = arguments[arguments.length - 1];
             fetch(document.getElementById('snapshot').href).then((r) => r.arrayBuffer().then(
               (b) => done([r.status, r.headers.get('content-type'), b.byteLength])), (e) => done(String(e)));",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(got[0], 200, "{got}");
    assert_eq!(got[1], "application/zip", "{got}");
    assert!(got[2].as_u64().unwrap() > 10_000, "{got}");
    let err = c
        .execute("return document.body.dataset.jserror || null", vec![])
        .await
        .unwrap();
    assert!(err.is_null(), "a script error on the page: {err}");

    let png = c.screenshot().await.expect("a screenshot");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser");
    std::fs::create_dir_all(&shots).unwrap();
    let shot = shots.join("dashboard.png");
    std::fs::write(&shot, &png).unwrap();
    eprintln!("screenshot: {}", shot.display());
    c.close().await.expect("close the browser");
}

/// A measurement, not a check (run it with `cargo test --release -p radsurf-system-tests
/// --test browser -- --ignored --nocapture`): the page's first paint of a 1 km x 1 km map at
/// 1 m cells (a million cells), and its update-to-screen lag with 16 daemons on that
/// square, printed as one JSON line. `RADSURF_MEASURE_ROBOTS`, `RADSURF_MEASURE_TIME_SCALE`
/// (20) and `RADSURF_MEASURE_SECONDS` change the swarm's size, its speed and how long the
/// lag is watched.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a measurement of minutes, run by hand"]
async fn measure_first_paint_and_lag_on_the_square_km() {
    let (chromium, chromedriver) = browser_binaries();
    let robots = std::env::var("RADSURF_MEASURE_ROBOTS").unwrap_or_else(|_| "16".into());
    let watch_s: u64 = std::env::var("RADSURF_MEASURE_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let time_scale = std::env::var("RADSURF_MEASURE_TIME_SCALE").unwrap_or_else(|_| "20".into());
    let scratch = Scratch::new("browser-km");
    let out_dir = scratch.join("out");
    let dir = scratch.join("out/swarm");
    let addr = format!("127.0.0.1:{}", free_port());
    let up = radsurf(&[
        "swarm",
        "up",
        "--scenario",
        &radsurf_system_tests::scenario("square_km"),
        "--robots",
        &robots,
        "--time-scale",
        &time_scale,
        "--out",
        &out_dir,
        "--swarm",
        &format!("syskm{}", std::process::id()),
        "--dashboard",
        &addr,
    ]);
    let _down = SwarmDown(dir.clone());
    assert!(up.status.success(), "{}", show(&up));
    wait_until(
        "the dashboard's first drawing of the square",
        Duration::from_secs(600),
        || {
            let (code, body) = radsurf_system_tests::http_get(&addr, "/api/state")?;
            let v: Value = serde_json::from_slice(&body).ok()?;
            (code == 200 && !v["map"].is_null()).then_some(())
        },
        String::new,
    );
    let (_driver, c) = browser(&chromium, &chromedriver, &scratch).await;
    c.goto(&format!("http://{addr}/")).await.expect("the page");
    let paint = until(
        &c,
        "the first paint",
        Duration::from_secs(120),
        "return document.getElementById('grid').dataset.firstPaintMs || null;",
        vec![],
    )
    .await;
    tokio::time::sleep(Duration::from_secs(watch_s)).await;
    let lag = c
        .execute(
            "const l = document.getElementById('lag'); return [l.dataset.p99 || null, l.textContent];",
            vec![],
        )
        .await
        .unwrap();
    // How long the dashboard took to draw its live map of the million cells, last time.
    let draw_s = radsurf_system_tests::http_get(&addr, "/api/state")
        .and_then(|(_, body)| serde_json::from_slice::<Value>(&body).ok())
        .map(|v| v["map"]["draw_s"].clone());
    println!(
        "{}",
        json!({"robots": robots, "time_scale": time_scale, "cells": 1_000_000, "first_paint_ms": paint, "lag_p99_ms": lag[0], "lag": lag[1], "draw_s": draw_s})
    );
    c.close().await.unwrap();
}
