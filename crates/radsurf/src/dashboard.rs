//! `radsurf dashboard`: the live picture of a running swarm in a browser (read-only so far).
//!
//! The process joins the swarm's bus as an observer, believing only what verifies (the
//! operator tools' [`Listener`]): the robots' states (where each is, its mode and plan, when
//! it was last heard) and every record, merged into one map. Every few seconds, when records
//! came in, it solves the canonical joint map of what it holds (the same solve as `snapshot`)
//! in a blocking task. An HTTP server (axum) serves one page, the state as JSON and each
//! layer as a PNG drawn by the same code as the snapshot files, with the robots' tracks,
//! positions and the found sources on it. The page polls; everything it needs comes from
//! this binary (the site network has no internet).
//!
//! Layout: [`View`] is the state the bus task writes and the handlers read; [`router`] the
//! HTTP surface (unit-tested without a network); [`run`] the I/O shell.

use crate::listen::Listener;
use crate::operator::{self, Swarm, SwarmDir};
use crate::sim_cmd;
use anyhow::{anyhow, Context, Result};
use axum::extract::{Path, State as AxState};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use radsurf_harness::map_config;
use radsurf_map::{locate, FoundSource, JointLayer, JointSnapshot, LocateConfig, Map, Overlay};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::Point;
use radsurf_proto::{Message, Mode, Plan, SignedRecord, State};
use radsurf_sim::Scenario;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `radsurf dashboard`'s options.
#[derive(Debug, clap::Args)]
pub struct DashboardArgs {
    /// Where the swarm is.
    #[command(flatten)]
    pub dir: SwarmDir,
    /// Address to serve on (loopback by default: the page is for this machine unless asked).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Seconds between two solves of the joint map (when records came in between); at
    /// least four times the last solve's duration.
    #[arg(long, default_value_t = 3.0)]
    pub solve_every: f64,
}

/// Most points kept of one robot's track (older ones are thinned out).
const TRACK_POINTS: usize = 4000;

/// The page.
const INDEX: &str = include_str!("dashboard.html");

/// One robot as the page shows it.
#[derive(Debug, Clone)]
struct Robot {
    /// Its last verified state.
    state: State,
    /// When that was heard (wall clock).
    heard: Instant,
    /// Where it has been (from its states), oldest first.
    track: Vec<Point>,
}

/// The latest joint map and what was found in it.
#[derive(Debug, Clone)]
struct Solved {
    /// Its layers.
    snap: Arc<JointSnapshot>,
    /// Sources found in the records (the snapshot's point-source fit).
    found: Vec<FoundSource>,
    /// How many records it was solved from.
    records: usize,
    /// Wall seconds the solve took.
    solve_s: f64,
    /// Its summary (cleared fraction, digest).
    summary: serde_json::Value,
}

/// Everything the page shows, written by the bus task, read by the handlers.
#[derive(Debug)]
pub struct View {
    /// The scenario the swarm runs (region, grid, detector).
    scenario: Scenario,
    /// Every verified record heard, merged.
    map: Map,
    /// Robots heard, by id.
    robots: BTreeMap<u32, Robot>,
    /// The newest plan version heard.
    plan_version: u64,
    /// The version of the plan whose region and target the map follows (0: the scenario's).
    plan_applied: u64,
    /// Records merged since the last solve started.
    unsolved: usize,
    /// The latest joint map, if one was solved.
    solved: Option<Solved>,
    /// A robot not heard for this long (wall) is shown lost.
    lost_after: Duration,
    /// Messages not believed, by kind (shown: someone may be forging).
    ignored: BTreeMap<&'static str, u64>,
}

impl View {
    /// An empty view of `scenario`'s swarm.
    pub fn new(scenario: Scenario) -> Result<Self> {
        let map = Map::new(map_config(&scenario)?)?;
        // Three state periods of wall time, and never less than two seconds.
        let f = &scenario.file;
        let lost = (3.0 * f.control.state_period_s / f.time_scale).max(2.0);
        Ok(Self {
            scenario,
            map,
            robots: BTreeMap::new(),
            plan_version: 0,
            plan_applied: 0,
            unsolved: 0,
            solved: None,
            lost_after: Duration::from_secs_f64(lost),
            ignored: BTreeMap::new(),
        })
    }

    /// A verified message from robot `from`.
    fn on_message(&mut self, msg: &Message) {
        if let Some(st) = msg.state() {
            let r = self.robots.entry(st.id).or_insert_with(|| Robot {
                state: st.clone(),
                heard: Instant::now(),
                track: Vec::new(),
            });
            r.state = st.clone();
            r.heard = Instant::now();
            r.track.push(Point::new(st.position[0], st.position[1]));
            if r.track.len() > TRACK_POINTS {
                // Keep every other point of the older half: the track stays whole, coarser.
                let half = r.track.len() / 2;
                let mut kept: Vec<Point> = r.track[..half].iter().step_by(2).copied().collect();
                kept.extend_from_slice(&r.track[half..]);
                r.track = kept;
            }
            self.plan_version = self.plan_version.max(st.plan_version);
        }
        self.merge(msg.records());
        if let Message::Plan(p) = msg {
            self.follow(&p.plan);
        }
    }

    /// Merges verified records; those new to the map wait for the next solve.
    fn merge(&mut self, records: &[SignedRecord]) {
        for r in records {
            if self.map.merge(&radsurf_robot::from_wire(&r.record)).is_ok() {
                self.unsolved += 1;
            }
        }
    }

    /// Follows a newer plan's region and target (a retask): the map is rebuilt on it from
    /// the records held, and the next solve covers the new region.
    fn follow(&mut self, plan: &Plan) {
        if plan.version <= self.plan_applied {
            return;
        }
        let Ok(region) = ConvexPolygon::from_xy(&plan.region) else {
            return;
        };
        if let Ok(m) = self.map.rebuilt(region.clone(), plan.target_bits) {
            self.map = m;
            self.scenario.region = region;
            self.scenario.file.target.entropy_bits = plan.target_bits;
            self.plan_applied = plan.version;
            self.plan_version = self.plan_version.max(plan.version);
            self.unsolved += 1;
        }
    }

    /// The state as the page reads it.
    fn state_json(&self) -> serde_json::Value {
        let robots: Vec<serde_json::Value> = self
            .robots
            .values()
            .map(|r| {
                let age = r.heard.elapsed();
                serde_json::json!({
                    "id": r.state.id,
                    "position": r.state.position,
                    "mode": format!("{:?}", r.state.mode),
                    "plan_version": r.state.plan_version,
                    "records": r.state.records,
                    "heard_s_ago": age.as_secs_f64(),
                    "lost": age > self.lost_after,
                })
            })
            .collect();
        let live: Vec<&Robot> = self
            .robots
            .values()
            .filter(|r| r.heard.elapsed() <= self.lost_after)
            .collect();
        let mission = if live.is_empty() {
            "no robot heard"
        } else if live.iter().all(|r| r.state.mode == Mode::Complete) {
            "complete"
        } else if live.iter().any(|r| r.state.mode == Mode::Recalled) {
            "recalled"
        } else if live.iter().any(|r| r.state.mode == Mode::Paused) {
            "paused"
        } else {
            "surveying"
        };
        let map = self.solved.as_ref().map(|s| {
            serde_json::json!({
                "records": s.records,
                "solve_s": s.solve_s,
                "cleared_region_fraction": s.summary["cleared_region_fraction"],
                "layers_digest": s.summary["layers_digest"],
                "sources": s.found.iter().map(|f| serde_json::json!({
                    "position": f.position,
                    "position_sd": f.position_sd,
                    "activity": f.activity,
                    "activity_sd": f.activity_sd,
                })).collect::<Vec<_>>(),
            })
        });
        serde_json::json!({
            "swarm": self.scenario.file.name,
            "mission": mission,
            "plan_version": self.plan_version,
            "records": self.map.len(),
            "robots": robots,
            "map": map,
            "layers": JointLayer::ALL.iter().map(|l| l.name()).collect::<Vec<_>>(),
            "ignored": self.ignored,
        })
    }

    /// What the layer images draw over the map: tracks, positions, ids.
    fn overlay(&self) -> Overlay {
        Overlay {
            tracks: self.robots.values().map(|r| r.track.clone()).collect(),
            cells: Vec::new(),
            robots: self
                .robots
                .values()
                .map(|r| Point::new(r.state.position[0], r.state.position[1]))
                .collect(),
            ids: self.robots.keys().copied().collect(),
            true_sources: Vec::new(),
        }
    }
}

/// The shared view.
pub type Shared = Arc<Mutex<View>>;

fn lock(v: &Shared) -> std::sync::MutexGuard<'_, View> {
    // A panic elsewhere while holding the lock leaves a view that is still readable.
    v.lock().unwrap_or_else(|e| e.into_inner())
}

/// The HTTP surface: `/` (the page), `/api/state` (JSON), `/api/layer/{name}` (PNG).
pub fn router(view: Shared) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/api/state", get(state))
        .route("/api/layer/{name}", get(layer))
        .with_state(view)
}

async fn state(AxState(view): AxState<Shared>) -> Response {
    let body = lock(&view).state_json().to_string();
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

async fn layer(AxState(view): AxState<Shared>, Path(name): Path<String>) -> Response {
    let name = name.strip_suffix(".png").unwrap_or(&name);
    let Some(layer) = JointLayer::ALL.into_iter().find(|l| l.name() == name) else {
        let known: Vec<&str> = JointLayer::ALL.iter().map(|l| l.name()).collect();
        return (
            StatusCode::NOT_FOUND,
            format!("no layer {name:?}; the layers are {}", known.join(", ")),
        )
            .into_response();
    };
    let (snap, overlay, found) = {
        let v = lock(&view);
        match &v.solved {
            Some(s) => (s.snap.clone(), v.overlay(), s.found.clone()),
            None => {
                return (
                    StatusCode::SERVICE_UNAVAILABLE,
                    "no map yet: no records heard, or the first solve is under way",
                )
                    .into_response()
            }
        }
    };
    // Drawing takes milliseconds to tens of them on a large map: off the async threads.
    match tokio::task::spawn_blocking(move || snap.png(layer, &overlay, &found)).await {
        Ok(png) => (
            [
                (header::CONTENT_TYPE, "image/png"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            png,
        )
            .into_response(),
        Err(e) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("drawing failed: {e}"),
        )
            .into_response(),
    }
}

/// Solves the joint map of what the view holds, if records came in since the last solve.
fn solve_once(view: &Shared) -> Result<()> {
    let (scenario, mut map) = {
        let mut v = lock(view);
        if v.unsolved == 0 {
            return Ok(());
        }
        v.unsolved = 0;
        (v.scenario.clone(), v.map.clone())
    };
    let start = Instant::now();
    let found = locate(&mut map, &LocateConfig::default());
    let (snap, summary) = sim_cmd::joint_of(&scenario, &map, &found)?;
    let solved = Solved {
        snap: Arc::new(snap),
        found,
        records: map.len(),
        solve_s: start.elapsed().as_secs_f64(),
        summary,
    };
    lock(view).solved = Some(solved);
    Ok(())
}

/// Runs the dashboard until interrupted.
pub fn run(a: DashboardArgs) -> Result<()> {
    let sw = operator::open(&a.dir)?;
    let view: Shared = Arc::new(Mutex::new(View::new(sw.scenario.clone())?));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(serve(sw, view, a))
}

async fn serve(sw: Swarm, view: Shared, a: DashboardArgs) -> Result<()> {
    let listener_tcp = tokio::net::TcpListener::bind(a.listen)
        .await
        .with_context(|| format!("cannot listen on {}", a.listen))?;
    let addr = listener_tcp.local_addr()?;
    let session = operator::session(&sw).await?;
    let mut listener: Listener = sw.listener()?;
    // What the robots held before we joined: one robot's snapshot (they agree).
    if let Some((_, plan, records)) = operator::fetch_records(&session, &sw, &mut listener).await? {
        let mut v = lock(&view);
        if let Some(p) = plan {
            v.follow(&p.plan);
        }
        v.merge(&records);
    }
    let inbox = radsurfd::InboxCounters::default();
    let (_sub, mut rx) = radsurfd::subscribe_all(&session, &sw.keys, 4096, inbox.clone()).await?;
    let bus_view = view.clone();
    let epoch = sw.epoch;
    let scale = sw.scenario.file.time_scale;
    tokio::spawn(async move {
        while let Some((key, payload)) = rx.recv().await {
            inbox
                .queued_bytes
                .fetch_sub(payload.len(), std::sync::atomic::Ordering::Relaxed);
            let now = radsurfd::clock::sim_now(epoch, scale);
            let opened = listener.open(&key, &payload, now);
            let mut v = lock(&bus_view);
            if let Some((_, msg)) = opened {
                v.on_message(&msg);
            }
            v.ignored = listener.ignored.clone();
        }
    });
    let solve_view = view.clone();
    let every = Duration::from_secs_f64(a.solve_every.max(0.5));
    tokio::spawn(async move {
        loop {
            let v = solve_view.clone();
            let start = Instant::now();
            match tokio::task::spawn_blocking(move || solve_once(&v)).await {
                Ok(Ok(())) => {}
                Ok(Err(e)) => eprintln!("joint solve failed: {e:#}"),
                Err(e) => eprintln!("joint solve panicked: {e}"),
            }
            // At most a fifth of a core on solving: a large map's solve takes seconds, and
            // the solve starts from scratch each time (the robots' incremental tracker does not).
            tokio::time::sleep(every.max(4 * start.elapsed())).await;
        }
    });
    println!(
        "dashboard of swarm {:?} at http://{addr}/ (Ctrl-C to stop)",
        sw.scenario.file.name
    );
    axum::serve(listener_tcp, router(view))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .map_err(|e| anyhow!("http server: {e}"))?;
    let _ = tokio::time::timeout(Duration::from_secs(3), session.close()).await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::Request;
    use radsurf_proto::WireRecord;
    use tower::ServiceExt;

    fn view() -> Shared {
        let s = Scenario::from_toml(radsurf_sim::DEFAULT_SCENARIO).unwrap();
        Arc::new(Mutex::new(View::new(s).unwrap()))
    }

    async fn get(v: &Shared, uri: &str) -> (StatusCode, Vec<u8>) {
        let resp = router(v.clone())
            .oneshot(Request::get(uri).body(Body::empty()).unwrap())
            .await
            .unwrap();
        let status = resp.status();
        let body = axum::body::to_bytes(resp.into_body(), 64 << 20)
            .await
            .unwrap();
        (status, body.to_vec())
    }

    fn state(id: u32, x: f64, mode: Mode) -> State {
        State {
            id,
            t: 10.0,
            position: [x, 20.0],
            mode,
            plan_version: 0,
            digest: [0; 32],
            versions: vec![],
            records: 0,
            fraction_at_target: 0.0,
            escapes: 0,
            refused: 0,
            equivocators: vec![],
            refused_plan: None,
        }
    }

    #[tokio::test]
    async fn the_page_the_state_and_the_layers_are_served() {
        let v = view();
        let (s, body) = get(&v, "/").await;
        assert_eq!(s, StatusCode::OK);
        assert!(String::from_utf8(body).unwrap().contains("/api/state"));
        // Nothing heard yet: no robots, no map, and layers say why they are not there.
        let (s, body) = get(&v, "/api/state").await;
        assert_eq!(s, StatusCode::OK);
        let j: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(j["mission"], "no robot heard");
        assert_eq!(j["robots"].as_array().unwrap().len(), 0);
        assert!(j["map"].is_null());
        let (s, _) = get(&v, "/api/layer/activity").await;
        assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE);
        // Two robots and a record heard; then a solve.
        let rec = WireRecord {
            origin: 1,
            seq: 0,
            t0: 0.0,
            t1: 1.0,
            p0: [10.0, 20.0],
            p1: [11.0, 20.0],
            counts: 9,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 5.0,
        };
        {
            let mut w = lock(&v);
            w.on_message(&Message::Update {
                state: state(1, 10.0, Mode::Surveying),
                records: vec![SignedRecord {
                    record: rec,
                    sig: radsurf_proto::trust::Sig([0; 64]),
                }],
            });
            w.on_message(&Message::State(state(2, 40.0, Mode::Complete)));
        }
        solve_once(&v).unwrap();
        let (_, body) = get(&v, "/api/state").await;
        let j: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(j["mission"], "surveying");
        assert_eq!(j["records"], 1);
        assert_eq!(j["robots"][1]["id"], 2);
        assert_eq!(j["robots"][1]["mode"], "Complete");
        assert_eq!(j["robots"][0]["lost"], false);
        assert_eq!(j["map"]["records"], 1);
        for name in [
            "activity",
            "count_rate.png",
            "cleared",
            "activity_upper95",
            "joint_exposure",
        ] {
            let (s, png) = get(&v, &format!("/api/layer/{name}")).await;
            assert_eq!(s, StatusCode::OK, "{name}");
            assert_eq!(&png[1..4], b"PNG", "{name}");
        }
        // An unknown layer or path is a 404 that says what there is.
        let (s, body) = get(&v, "/api/layer/nonsense").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
        assert!(String::from_utf8(body).unwrap().contains("count_rate"));
        let (s, _) = get(&v, "/api/nothing").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
    }

    #[test]
    fn a_newer_plan_moves_the_map_to_its_region_and_an_older_one_does_not() {
        let v = view();
        let mut w = lock(&v);
        let plan = |version: u64, side: f64| Plan {
            version,
            region: vec![[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
            focus: None,
            target_bits: 3.0,
            paused: false,
            recalled: false,
        };
        w.follow(&plan(5, 40.0));
        assert_eq!(w.scenario.region.area(), 1600.0);
        assert_eq!(w.map.config().region.area(), 1600.0);
        assert_eq!(w.state_json()["plan_version"], 5);
        w.follow(&plan(4, 20.0));
        assert_eq!(w.scenario.region.area(), 1600.0);
        // A plan whose region is not a convex polygon changes nothing.
        let mut bad = plan(9, 30.0);
        bad.region = vec![[0.0, 0.0], [1.0, 1.0]];
        w.follow(&bad);
        assert_eq!(w.scenario.region.area(), 1600.0);
    }

    #[test]
    fn a_robot_not_heard_for_three_state_periods_is_lost_and_tracks_stay_bounded() {
        let v = view();
        let mut w = lock(&v);
        for k in 0..(3 * TRACK_POINTS) {
            w.on_message(&Message::State(state(3, k as f64 * 0.01, Mode::Surveying)));
        }
        assert_eq!(w.state_json()["robots"][0]["lost"], false);
        // Last heard longer ago than the limit.
        let limit = w.lost_after;
        let r = w.robots.get_mut(&3).unwrap();
        r.heard = r
            .heard
            .checked_sub(limit + Duration::from_millis(1))
            .unwrap();
        let j = w.state_json();
        assert_eq!(j["robots"][0]["lost"], true);
        assert_eq!(j["mission"], "no robot heard");
        let r = &w.robots[&3];
        assert!(r.track.len() <= TRACK_POINTS, "{}", r.track.len());
        // The newest point is the last position.
        assert_eq!(
            r.track.last().unwrap().x,
            (3 * TRACK_POINTS - 1) as f64 * 0.01
        );
    }
}
