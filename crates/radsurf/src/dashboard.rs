//! `radsurf dashboard`: the live picture of a running swarm in a browser, and retasking it.
//!
//! The process joins the swarm's bus as an observer, believing only what verifies (the
//! operator tools' [`Listener`]): the robots' states (where each is, its mode and plan, when
//! it was last heard) and every record, merged into one map and into the joint map a robot
//! carries (the incremental [`Tracker`], with the robots' bounded work per step). About once
//! a second, when it moved, that map is drawn (its layers, its sources, the cleared
//! fraction): the live picture. The snapshot download solves the canonical joint map of the
//! records held, the same solve and files as `radsurf snapshot`. An HTTP server (axum) serves
//! one page and pushes to it, over server-sent events, the robots' states and Voronoi cells a
//! few times a second, the new points of their tracks, and after each drawing the tiles of the
//! map layer the page shows whose values changed (never the whole map again). Commands from the page (region drawn
//! on the map, focus point, target, pause, resume, recall, release) need the token the
//! dashboard printed; the server checks them as a robot would, signs them with the operator
//! key (which never leaves this process) and publishes them; the page shows which robots
//! adopted or refused each. Everything the page needs comes from this binary (the site
//! network has no internet).
//!
//! Layout: [`View`] is the state the bus task writes and the handlers read; [`router`] the
//! HTTP surface (unit-tested without a network); [`run`] the I/O shell.

use crate::listen::Listener;
use crate::operator::{self, Swarm, SwarmDir};
use crate::sim_cmd;
use anyhow::{anyhow, Context, Result};
use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, State as AxState};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine as _;
use radsurf_harness::map_config;
use radsurf_map::export::Scale;
use radsurf_map::{
    FoundSource, JointLayer, JointSnapshot, LiveLayers, Map, Merged, Overlay, Record, RecordError,
    RecordKey, Tracker, TrackerConfig,
};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::voronoi::{partition, Site};
use radsurf_math::Calibration;
use radsurf_math::Point;
use radsurf_proto::{Command, Message, Mode, Plan, SignedPlan, SignedRecord, State};
use radsurf_sim::Scenario;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::convert::Infallible;
use std::hash::{Hash, Hasher};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::StreamExt as _;

/// `radsurf dashboard`'s options.
#[derive(Debug, clap::Args)]
pub struct DashboardArgs {
    /// Where the swarm is.
    #[command(flatten)]
    pub dir: SwarmDir,
    /// Address to serve on (loopback by default: the page is for this machine unless asked).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Seconds between two drawings of the live map at least (it is drawn only when it
    /// moved; a drawing of `d` seconds waits `20 d` before the next, so that a large map
    /// takes at most 5% of a core to draw).
    #[arg(long, default_value_t = 1.0)]
    pub draw_every: f64,
    /// The token a page must hold to send commands (a random one is made if none is given;
    /// either way it is printed). Without it the page is read-only.
    #[arg(long)]
    pub token: Option<String>,
    /// Also keep the token in this file, readable by this user only (`swarm up
    /// --dashboard` keeps it as `dashboard.token` in the state directory).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<std::path::PathBuf>,
    /// Join the bus through these Zenoh endpoints (a router, or daemons on the LAN) instead
    /// of the state directory's (which still gives the swarm's name, keys and scenario).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Join the bus with this Zenoh configuration file (TLS, a router) instead.
    #[arg(long, value_name = "FILE", conflicts_with = "connect")]
    pub zenoh_config: Option<std::path::PathBuf>,
}

/// Most points kept of one robot's track (older ones are thinned out).
const TRACK_POINTS: usize = 4000;

/// Cells along a side of one map tile sent to the page.
const TILE: usize = 64;

/// Tiles per `tiles` event (a 1 km map at 1 m cells is 256 tiles of about 22 KB).
const TILES_PER_EVENT: usize = 16;

/// How often the live map works (its bounded steps) and, when due, is drawn.
const LIVE_PERIOD: Duration = Duration::from_millis(250);

/// Matrix entries the live map may visit per period: 200 000 a second, a few milliseconds
/// of one core (a robot spends 50 000 per tick).
const LIVE_WORK: usize = 50_000;

/// The sources are fitted again this often at most (when records came).
const FIT_EVERY: Duration = Duration::from_secs(10);

/// Once no new record came for this long, the live map is settled once and then rests.
const QUIET: Duration = Duration::from_secs(10);

/// Passes of a settle at most.
const SETTLE_PASSES: usize = 20;

/// How often a page's stream looks for news (at most this many updates a second: 4).
const PUSH_PERIOD: Duration = Duration::from_millis(250);

/// The largest command body accepted (a polygon of a few thousand vertices).
const MAX_BODY: usize = 64 * 1024;

/// Commands whose adoption the page shows.
const SENT_KEPT: usize = 20;

/// Points of the cleared-fraction history kept (older ones thinned out).
const HISTORY_POINTS: usize = 2000;

/// The file in the swarm directory that holds the token of the dashboard `swarm up` started.
pub const TOKEN_FILE: &str = "dashboard.token";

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
    /// Bumped each time the track is thinned: a page that holds an older one gets it whole.
    track_epoch: u64,
}

/// The latest drawing of the live joint map and what was found in it.
#[derive(Debug, Clone)]
struct Drawn {
    /// Which drawing this is (1, 2, ...): a page's stream sends each once.
    seq: u64,
    /// Its layers.
    snap: Arc<JointSnapshot>,
    /// The sources the map found, fitted as points (located to the target or not yet).
    found: Vec<FoundSource>,
    /// How many records the map held.
    records: usize,
    /// Wall seconds the drawing took.
    draw_s: f64,
}

/// A command sent from the page, and what the robots made of it.
#[derive(Debug, Clone)]
struct Sent {
    /// Its plan version.
    version: u64,
    /// What it was, in words.
    words: String,
    /// When it was sent.
    at: Instant,
    /// The robots alive when it was sent: each should adopt it.
    expected: BTreeSet<u32>,
    /// Robots heard with this plan or a newer one.
    adopted: BTreeSet<u32>,
    /// Robots that refused it, with their reason.
    refused: BTreeMap<u32, String>,
}

/// Everything the page shows, written by the bus task, read by the handlers.
#[derive(Debug)]
pub struct View {
    /// The scenario the swarm runs (region, grid, detector), following retasks.
    scenario: Scenario,
    /// Every verified record heard.
    map: Held,
    /// The same records in the joint map a robot carries: what the page shows.
    tracker: Tracker,
    /// The detector whose count rate the `count_rate` layer predicts.
    cal: Calibration,
    /// Whether the tracker changed since it was last drawn.
    dirty: bool,
    /// When the last new record came (wall clock): the tracker works while records come, and
    /// settles once they stop.
    last_record: Option<Instant>,
    /// Whether the tracker was settled after the records stopped.
    settled: bool,
    /// Bumped by every new record and every rebuild: what the sources were fitted to.
    generation: u64,
    /// The live map's sources fitted as points to the records, and the generation they were
    /// fitted at; `None` before the first fit.
    fitted: Option<(u64, Vec<FoundSource>)>,
    /// Robots heard, by id.
    robots: BTreeMap<u32, Robot>,
    /// The newest plan version heard.
    plan_version: u64,
    /// The plan whose region, focus and target the map follows (version 0: the scenario's).
    plan: Plan,
    /// The latest drawing of the live map, if there was one.
    drawn: Option<Drawn>,
    /// How many drawings there have been.
    drawings: u64,
    /// (simulated seconds, fraction of the region cleared or explained) at each drawing.
    history: Vec<[f64; 2]>,
    /// A robot not heard for this long (wall) is shown lost.
    lost_after: Duration,
    /// Messages not believed, by kind (shown: someone may be forging).
    ignored: BTreeMap<&'static str, u64>,
    /// Commands sent from the page, newest last.
    sent: Vec<Sent>,
    /// The region the swarm was started on (drawn regions must lie in it).
    mission_area: Vec<[f64; 2]>,
}

impl View {
    /// An empty view of `scenario`'s swarm.
    pub fn new(scenario: Scenario) -> Result<Self> {
        let map = Held::default();
        let grid = map_config(&scenario)?.grid()?;
        let tracker = Tracker::new(grid, scenario.region.clone(), live_config(&scenario)?)?;
        // Three state periods of wall time, and never less than two seconds.
        let f = &scenario.file;
        let lost = (3.0 * f.control.state_period_s / f.time_scale).max(2.0);
        let plan = radsurf_harness::config::initial_plan(&scenario);
        Ok(Self {
            map,
            tracker,
            cal: scenario.calibration(),
            dirty: false,
            last_record: None,
            settled: true,
            generation: 0,
            fitted: None,
            robots: BTreeMap::new(),
            plan_version: 0,
            plan,
            drawn: None,
            drawings: 0,
            history: Vec::new(),
            lost_after: Duration::from_secs_f64(lost),
            ignored: BTreeMap::new(),
            sent: Vec::new(),
            mission_area: scenario.region.to_xy(),
            scenario,
        })
    }

    /// A verified message.
    fn on_message(&mut self, msg: &Message) {
        if let Some(st) = msg.state() {
            let r = self.robots.entry(st.id).or_insert_with(|| Robot {
                state: st.clone(),
                heard: Instant::now(),
                track: Vec::new(),
                track_epoch: 0,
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
                r.track_epoch += 1;
            }
            self.plan_version = self.plan_version.max(st.plan_version);
            for s in &mut self.sent {
                if st.plan_version >= s.version {
                    s.adopted.insert(st.id);
                    s.refused.remove(&st.id);
                } else if let Some((v, why)) = &st.refused_plan {
                    if *v == s.version {
                        s.refused.insert(st.id, why.clone());
                    }
                }
            }
        }
        self.merge(msg.records());
        if let Message::Plan(p) = msg {
            self.follow(&p.plan);
        }
    }

    /// Merges verified records, and those new to the map into the tracker (one that
    /// replaced a conflicting record rebuilds it: the only exact way to take a record out).
    fn merge(&mut self, records: &[SignedRecord]) {
        let mut changed = false;
        for r in records {
            let rec = radsurf_robot::from_wire(&r.record);
            match self.map.merge(&rec) {
                Ok(Merged::New) => {
                    // The map took it, so it is a valid record: the tracker takes it too.
                    let _ = self.tracker.add(&rec);
                }
                Ok(Merged::Replaced) => self.rebuild_tracker(),
                _ => continue,
            }
            changed = true;
        }
        if changed {
            self.dirty = true;
            self.settled = false;
            self.generation += 1;
            self.last_record = Some(Instant::now());
        }
    }

    /// A tracker over `s`'s region, with the live map's settings, of every record held;
    /// `None` if no grid can be made of that region.
    fn tracker_of(&self, s: &Scenario) -> Option<Tracker> {
        let grid = map_config(s).ok()?.grid().ok()?;
        let mut t = Tracker::new(grid, s.region.clone(), *self.tracker.config()).ok()?;
        for r in self.map.records() {
            let _ = t.add(r);
        }
        Some(t)
    }

    /// The live map rebuilt from every record held (the tracker, or one new to it, changed).
    fn rebuild_tracker(&mut self) {
        if let Some(t) = self.tracker_of(&self.scenario) {
            self.set_tracker(t);
        }
    }

    /// Puts tracker `t` in place: it is to be worked, drawn and fitted again.
    fn set_tracker(&mut self, t: Tracker) {
        self.tracker = t;
        self.dirty = true;
        self.settled = false;
        self.generation += 1;
    }

    /// The tracker's work for one period: its bounded steps while records come, one settle
    /// once they stopped for [`QUIET`] (the state a robot's map comes to rest in).
    fn work(&mut self) {
        match self.last_record {
            Some(t) if t.elapsed() < QUIET => {
                let mut spent = 0;
                while spent < LIVE_WORK {
                    let n = self.tracker.step();
                    if n == 0 {
                        break;
                    }
                    spent += n;
                }
                self.dirty = true;
            }
            _ if !self.settled => {
                self.tracker.settle(SETTLE_PASSES);
                self.settled = true;
                self.dirty = true;
            }
            _ => {}
        }
    }

    /// The sources shown: the live map's clusters of at least the detection limit, located
    /// or not yet (the ellipses say how well), as the last fit placed them as points; before
    /// the first fit, the clusters themselves (their activities less exact than a point's).
    fn found_sources(&mut self) -> Vec<FoundSource> {
        if let Some((_, f)) = &self.fitted {
            return f.clone();
        }
        self.tracker
            .sources()
            .iter()
            .map(|s| FoundSource {
                position: [s.position.x, s.position.y],
                activity: s.activity,
                position_sd: s.position_sd,
                activity_sd: s.activity_sd,
            })
            .collect()
    }

    /// Keeps a drawing of the live map.
    fn keep(
        &mut self,
        snap: JointSnapshot,
        found: Vec<FoundSource>,
        records: usize,
        t: f64,
        draw_s: f64,
    ) {
        self.drawings += 1;
        self.history.push([t, snap.cleared_fraction]);
        if self.history.len() > HISTORY_POINTS {
            let half = self.history.len() / 2;
            let mut kept: Vec<[f64; 2]> = self.history[..half].iter().step_by(2).copied().collect();
            kept.extend_from_slice(&self.history[half..]);
            self.history = kept;
        }
        self.drawn = Some(Drawn {
            seq: self.drawings,
            snap: Arc::new(snap),
            found,
            records,
            draw_s,
        });
    }

    /// Follows a newer plan's region, focus and target (a retask): the maps are rebuilt on
    /// it from the records held, and the next drawing covers the new region.
    fn follow(&mut self, plan: &Plan) {
        if plan.version <= self.plan.version {
            return;
        }
        let Ok(region) = ConvexPolygon::from_xy(&plan.region) else {
            return;
        };
        let mut followed = self.scenario.clone();
        followed.region = region;
        followed.file.target.entropy_bits = plan.target_bits;
        // A region whose grid cannot be made is not followed (a convex one always can).
        let Some(t) = self.tracker_of(&followed) else {
            return;
        };
        self.scenario = followed;
        self.plan = plan.clone();
        self.plan_version = self.plan_version.max(plan.version);
        self.set_tracker(t);
    }

    /// The robots heard within the liveliness limit.
    fn live(&self) -> impl Iterator<Item = &Robot> {
        self.robots
            .values()
            .filter(|r| r.heard.elapsed() <= self.lost_after)
    }

    /// The newest simulated time a robot reported.
    fn sim_time(&self) -> f64 {
        self.robots.values().map(|r| r.state.t).fold(0.0, f64::max)
    }

    /// The state as the page reads it: the mission, the robots (without their tracks), their
    /// Voronoi cells, the plan in force, the commands sent and the map's summary.
    fn state_json(&self) -> serde_json::Value {
        let robots: Vec<serde_json::Value> = self
            .robots
            .values()
            .map(|r| {
                let age = r.heard.elapsed();
                // Heading from the last move of at least a centimetre (None while still).
                let here = Point::new(r.state.position[0], r.state.position[1]);
                let heading = r
                    .track
                    .iter()
                    .rev()
                    .find(|p| (here - **p).norm() > 0.01)
                    .map(|p| (here.y - p.y).atan2(here.x - p.x));
                serde_json::json!({
                    "id": r.state.id,
                    "position": r.state.position,
                    "heading": heading,
                    "mode": format!("{:?}", r.state.mode),
                    "plan_version": r.state.plan_version,
                    "records": r.state.records,
                    "fraction_at_target": r.state.fraction_at_target,
                    "refused_plan": r.state.refused_plan,
                    "alarms": r.state.alarms,
                    "changes": r.state.changes.iter().map(|c| serde_json::json!({
                        "raised_s": c.raised_s,
                        "since_s": c.since_s,
                        "at": c.at,
                        "kind": if c.rise { "rise" } else { "fall" },
                    })).collect::<Vec<_>>(),
                    "heard_s_ago": (age.as_secs_f64() * 10.0).round() / 10.0,
                    "lost": age > self.lost_after,
                })
            })
            .collect();
        let live: Vec<&Robot> = self.live().collect();
        let mission = if live.is_empty() {
            "no robot heard"
        } else if live.iter().all(|r| r.state.mode == Mode::Complete) {
            "complete"
        } else if live.iter().any(|r| r.state.mode == Mode::Recalled) {
            "recalled"
        } else if live.iter().any(|r| r.state.mode == Mode::Paused) {
            "paused"
        } else if live.iter().all(|r| r.state.mode == Mode::Patrolling) {
            "patrolling"
        } else {
            "surveying"
        };
        let sites: Vec<Site> = live
            .iter()
            .map(|r| Site {
                id: u64::from(r.state.id),
                pos: Point::new(r.state.position[0], r.state.position[1]),
            })
            .collect();
        let cells: Vec<serde_json::Value> = partition(&self.scenario.region, &sites)
            .into_iter()
            .zip(&live)
            .filter_map(|(c, r)| {
                c.map(|c| serde_json::json!({"id": r.state.id, "polygon": c.to_xy()}))
            })
            .collect();
        let map = self.drawn.as_ref().map(|s| {
            serde_json::json!({
                "seq": s.seq,
                "records": s.records,
                "draw_s": s.draw_s,
                "cleared_region_fraction": s.snap.cleared_fraction,
                "layers_digest": s.snap.digest,
            })
        });
        let sent: Vec<serde_json::Value> = self
            .sent
            .iter()
            .map(|s| {
                let waiting: Vec<u32> = s
                    .expected
                    .iter()
                    .filter(|id| !s.adopted.contains(id) && !s.refused.contains_key(id))
                    .copied()
                    .collect();
                serde_json::json!({
                    "version": s.version,
                    "command": s.words,
                    "sent_s_ago": s.at.elapsed().as_secs_f64().round(),
                    "adopted": s.adopted,
                    "refused": s.refused,
                    "waiting": waiting,
                })
            })
            .collect();
        serde_json::json!({
            "swarm": self.scenario.file.name,
            "mission": mission,
            "t": self.sim_time(),
            "now_ms": std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis() as u64)
                .unwrap_or(0),
            "mission_area": self.mission_area,
            "plan_version": self.plan_version,
            "plan": {
                "version": self.plan.version,
                "region": self.plan.region,
                "focus": self.plan.focus,
                "target_bits": self.plan.target_bits,
                "paused": self.plan.paused,
                "recalled": self.plan.recalled,
            },
            "records": self.map.len(),
            "robots": robots,
            "cells": cells,
            "map": map,
            "layers": JointLayer::ALL.iter().map(|l| l.name()).collect::<Vec<_>>(),
            "ignored": self.ignored,
            "commands": sent,
        })
    }

    /// The track points a page holding `held` (robot -> epoch, points) has not seen:
    /// `{id: {"reset": bool, "points": [[x, y], ...]}}`, and `held` brought up to date.
    fn track_news(
        &self,
        held: &mut BTreeMap<u32, (u64, usize)>,
    ) -> serde_json::Map<String, serde_json::Value> {
        let mut out = serde_json::Map::new();
        for (id, r) in &self.robots {
            let (epoch, n) = held.get(id).copied().unwrap_or((u64::MAX, 0));
            let reset = epoch != r.track_epoch;
            let from = if reset { 0 } else { n.min(r.track.len()) };
            if !reset && from == r.track.len() {
                continue;
            }
            let pts: Vec<[f64; 2]> = r.track[from..].iter().map(|p| [p.x, p.y]).collect();
            out.insert(
                id.to_string(),
                serde_json::json!({"reset": reset, "points": pts}),
            );
            held.insert(*id, (r.track_epoch, r.track.len()));
        }
        out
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

/// Signs a command as the operator, given the newest plan version heard.
pub type Signer = dyn Fn(&Command, u64) -> Result<SignedPlan> + Send + Sync;

/// What lets the page command the swarm: the token it must show, the mission area a region
/// must lie in, the operator's signature and the way out to the bus.
pub struct Commander {
    /// The token a command must carry.
    token: String,
    /// The region the swarm was started on: a drawn region or focus must lie inside it.
    mission_area: ConvexPolygon,
    /// Checks and signs a command (the operator key stays inside).
    sign: Box<Signer>,
    /// Signed plans to publish on the bus.
    out: mpsc::Sender<SignedPlan>,
}

impl std::fmt::Debug for Commander {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Commander")
            .field("mission_area", &self.mission_area)
            .finish_non_exhaustive()
    }
}

impl Commander {
    /// A commander that accepts `token`, keeps regions inside `mission_area`, signs with
    /// `sign` and sends to `out`.
    pub fn new(
        token: String,
        mission_area: ConvexPolygon,
        sign: Box<Signer>,
        out: mpsc::Sender<SignedPlan>,
    ) -> Self {
        Self {
            token,
            mission_area,
            sign,
            out,
        }
    }

    /// Whether `given` is the token (compared in time independent of where they differ).
    fn accepts(&self, given: &str) -> bool {
        let (a, b) = (self.token.as_bytes(), given.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }
}

/// What the handlers share.
#[derive(Debug, Clone)]
pub struct App {
    /// The view.
    view: Shared,
    /// How commands are sent (`None`: the dashboard is read-only).
    commander: Option<Arc<Commander>>,
    /// Bumped when the view changed (a message heard, the map drawn): the streams push
    /// then, at most every [`PUSH_PERIOD`], instead of waiting for their next round.
    changed: tokio::sync::watch::Receiver<u64>,
}

/// A command from the page, as JSON: `{"command": "region", "vertices": [[x, y], ...]}`.
#[derive(Debug, Deserialize)]
#[serde(tag = "command", rename_all = "snake_case")]
enum PageCommand {
    /// Map this convex region instead.
    Region {
        /// Its vertices, metres.
        vertices: Vec<[f64; 2]>,
    },
    /// Weight the information inside this polygon.
    Focus {
        /// Its vertices, metres.
        vertices: Vec<[f64; 2]>,
        /// Weight inside it.
        weight: f64,
    },
    /// Remove the focus zone.
    ClearFocus,
    /// A new target, bits.
    Target {
        /// Bits.
        bits: f64,
    },
    /// Stop where you are.
    Pause,
    /// Carry on after a pause.
    Resume,
    /// Go to the rally point and stay.
    Recall,
    /// Carry on after a recall.
    Release,
    /// Enter or leave persistent monitoring.
    Persistent {
        /// On or off.
        on: bool,
    },
}

/// An answer with a status and a message, as JSON `{"error": ...}`.
fn error(status: StatusCode, msg: impl Into<String>) -> Response {
    (status, Json(serde_json::json!({"error": msg.into()}))).into_response()
}

/// A polygon from the page: convex, and inside the mission area.
fn page_polygon(c: &Commander, what: &str, v: &[[f64; 2]]) -> Result<(), Response> {
    if let Err(e) = ConvexPolygon::from_xy(v) {
        return Err(error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("the {what} is not a convex polygon: {e}"),
        ));
    }
    // A metre's slack: a vertex clicked on the boundary lands either side of it.
    let inside = |p: &[f64; 2]| {
        let q = Point::new(p[0], p[1]);
        c.mission_area.contains(q) || (c.mission_area.project(q) - q).norm() <= 1.0
    };
    if let Some(p) = v.iter().find(|p| !inside(p)) {
        return Err(error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "the {what}'s vertex ({:.1}, {:.1}) lies outside the mission area",
                p[0], p[1]
            ),
        ));
    }
    Ok(())
}

/// The HTTP surface: `/` (the page), `/api/state` (JSON), `/api/layer/{name}` (PNG),
/// `/api/events?layer=NAME` (the update stream), `POST /api/command` (with the token).
pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/api/state", get(state))
        .route("/api/layer/{name}", get(layer))
        .route("/api/events", get(events))
        .route("/api/command", post(command))
        .route("/api/snapshot.zip", get(snapshot))
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .with_state(app)
}

fn json_response(body: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

async fn state(AxState(app): AxState<App>) -> Response {
    let mut j = lock(&app.view).state_json();
    j["commands_allowed"] = serde_json::json!(app.commander.is_some());
    json_response(j.to_string())
}

fn layer_named(name: &str) -> Result<JointLayer, Response> {
    let name = name.strip_suffix(".png").unwrap_or(name);
    JointLayer::ALL
        .into_iter()
        .find(|l| l.name() == name)
        .ok_or_else(|| {
            let known: Vec<&str> = JointLayer::ALL.iter().map(|l| l.name()).collect();
            error(
                StatusCode::NOT_FOUND,
                format!("no layer {name:?}; the layers are {}", known.join(", ")),
            )
        })
}

async fn layer(AxState(app): AxState<App>, Path(name): Path<String>) -> Response {
    let layer = match layer_named(&name) {
        Ok(l) => l,
        Err(r) => return r,
    };
    let (snap, overlay, found) = {
        let v = lock(&app.view);
        match &v.drawn {
            Some(s) => (s.snap.clone(), v.overlay(), s.found.clone()),
            None => {
                return error(
                    StatusCode::SERVICE_UNAVAILABLE,
                    "no map yet: no records heard, or the first drawing is under way",
                )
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
        Err(e) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("drawing failed: {e}"),
        ),
    }
}

/// Snapshots written so far by this process (each in a directory of its own).
static SNAPSHOTS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The files `radsurf snapshot --joint` writes, of the records the dashboard holds now, in
/// one zip: the canonical joint solve (the bits every robot holding these records gets), not
/// the live picture.
fn snapshot_zip(
    scenario: &Scenario,
    map: &mut Map,
    overlay: &Overlay,
    plan: &Plan,
) -> Result<Vec<u8>> {
    use std::io::Write;
    let n = SNAPSHOTS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("radsurf-dashboard-{}-{n}", std::process::id()));
    let result = (|| -> Result<Vec<u8>> {
        let (found, joint) = sim_cmd::sources_and_joint(scenario, map, true)?;
        let (snap, _) = joint.context("the joint map was asked for")?;
        let cell = sim_cmd::write_snapshot(&dir, scenario, map, &found, overlay, &[])?;
        sim_cmd::write_joint(&dir, &snap, overlay)?;
        if scenario.geo.is_some() {
            crate::gis_cmd::write_gis(&dir, scenario, map, &cell, &found, Some(&snap))?;
        }
        let plan_json = serde_json::json!({
            "version": plan.version,
            "region": plan.region,
            "focus": plan.focus,
            "target_bits": plan.target_bits,
            "paused": plan.paused,
            "recalled": plan.recalled,
        });
        std::fs::write(dir.join("plan.json"), plan_json.to_string())?;
        // The files, and those of gis/ under that name.
        let mut names: Vec<(String, std::path::PathBuf)> = Vec::new();
        for sub in ["", "gis"] {
            let d = dir.join(sub);
            if !d.is_dir() {
                continue;
            }
            for e in std::fs::read_dir(&d)? {
                let p = e?.path();
                if p.is_file() {
                    let file = p.file_name().and_then(|n| n.to_str()).unwrap_or("file");
                    let name = if sub.is_empty() {
                        file.to_string()
                    } else {
                        format!("{sub}/{file}")
                    };
                    names.push((name, p));
                }
            }
        }
        names.sort();
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        for (name, p) in names {
            zip.start_file(name, opts)?;
            zip.write_all(&std::fs::read(&p)?)?;
        }
        Ok(zip.finish()?.into_inner())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

async fn snapshot(AxState(app): AxState<App>) -> Response {
    let (scenario, held, overlay, plan) = {
        let v = lock(&app.view);
        if v.map.is_empty() {
            return error(
                StatusCode::SERVICE_UNAVAILABLE,
                "no records heard yet: nothing to snapshot",
            );
        }
        (
            v.scenario.clone(),
            v.map.clone(),
            v.overlay(),
            v.plan.clone(),
        )
    };
    let name = format!("radsurf-{}-snapshot.zip", scenario.file.name);
    match tokio::task::spawn_blocking(move || {
        let mut map = held.map(&scenario)?;
        snapshot_zip(&scenario, &mut map, &overlay, &plan)
    })
    .await
    {
        Ok(Ok(bytes)) => (
            [
                (header::CONTENT_TYPE, "application/zip".to_string()),
                (header::CACHE_CONTROL, "no-store".to_string()),
                (
                    header::CONTENT_DISPOSITION,
                    format!("attachment; filename=\"{name}\""),
                ),
            ],
            bytes,
        )
            .into_response(),
        Ok(Err(e)) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("snapshot failed: {e:#}"),
        ),
        Err(e) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("snapshot failed: {e}"),
        ),
    }
}

/// The token a request carries: `Authorization: Bearer T`.
fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(str::trim)
}

async fn command(
    AxState(app): AxState<App>,
    headers: HeaderMap,
    body: Result<Json<PageCommand>, JsonRejection>,
) -> Response {
    let Some(c) = &app.commander else {
        return error(
            StatusCode::FORBIDDEN,
            "this dashboard is read-only: it has no operator key",
        );
    };
    match bearer(&headers) {
        None => {
            return error(
                StatusCode::UNAUTHORIZED,
                "commands need the token the dashboard printed when it started (open the page with ?token=...)",
            )
        }
        Some(t) if !c.accepts(t) => {
            return error(StatusCode::FORBIDDEN, "wrong token: nothing was sent")
        }
        Some(_) => {}
    }
    let cmd = match body {
        Ok(Json(cmd)) => cmd,
        Err(e) => return error(e.status(), format!("not a command: {}", e.body_text())),
    };
    let command = match cmd {
        PageCommand::Region { vertices } => {
            if let Err(r) = page_polygon(c, "region", &vertices) {
                return r;
            }
            Command::SetRegion(vertices)
        }
        PageCommand::Focus { vertices, weight } => {
            if let Err(r) = page_polygon(c, "focus", &vertices) {
                return r;
            }
            Command::SetFocus {
                polygon: vertices,
                weight,
            }
        }
        PageCommand::ClearFocus => Command::ClearFocus,
        PageCommand::Target { bits } => Command::SetTarget(bits),
        PageCommand::Pause => Command::Pause,
        PageCommand::Resume => Command::Resume,
        PageCommand::Recall => Command::Recall,
        PageCommand::Release => Command::Release,
        PageCommand::Persistent { on } => Command::SetPersistent(on),
    };
    let (newest, expected) = {
        let v = lock(&app.view);
        let live: BTreeSet<u32> = v.live().map(|r| r.state.id).collect();
        (v.plan_version, live)
    };
    if expected.is_empty() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "no robot heard lately: nothing was sent",
        );
    }
    let signed = match (c.sign)(&command, newest) {
        Ok(s) => s,
        Err(e) => return error(StatusCode::UNPROCESSABLE_ENTITY, format!("{e:#}")),
    };
    let version = signed.plan.version;
    let words = format!("{command:?}");
    let plan = signed.plan.clone();
    if c.out.send(signed).await.is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bus is closed: nothing was sent",
        );
    }
    {
        let mut v = lock(&app.view);
        v.follow(&plan);
        v.sent.push(Sent {
            version,
            words: words.clone(),
            at: Instant::now(),
            expected: expected.clone(),
            adopted: BTreeSet::new(),
            refused: BTreeMap::new(),
        });
        if v.sent.len() > SENT_KEPT {
            v.sent.remove(0);
        }
    }
    (
        StatusCode::ACCEPTED,
        Json(serde_json::json!({
            "version": version,
            "command": words,
            "sent_to": expected,
        })),
    )
        .into_response()
}

/// `?layer=NAME` of the update stream.
#[derive(Debug, Deserialize)]
struct EventsQuery {
    /// The layer whose tiles are sent (activity if none).
    layer: Option<String>,
}

async fn events(AxState(app): AxState<App>, Query(q): Query<EventsQuery>) -> Response {
    let layer = match layer_named(q.layer.as_deref().unwrap_or("activity")) {
        Ok(l) => l,
        Err(r) => return r,
    };
    let (tx, rx) = mpsc::channel::<Event>(8);
    tokio::spawn(push(app, layer, tx));
    let stream = tokio_stream::wrappers::ReceiverStream::new(rx).map(Ok::<_, Infallible>);
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}

/// One page's update stream: the state when it changed, new track points, and after each
/// drawing the meta of the layer and the tiles whose values the page does not hold. Ends when
/// the page goes away.
async fn push(app: App, layer: JointLayer, tx: mpsc::Sender<Event>) {
    let mut last_state = String::new();
    let mut tracks: BTreeMap<u32, (u64, usize)> = BTreeMap::new();
    let mut seq = 0u64;
    let mut held = TileHashes::default();
    loop {
        let (mut state, news, drawn) = {
            let v = lock(&app.view);
            // A drawing this page has not had, with the cleared-fraction history to go with it.
            let drawn = v
                .drawn
                .clone()
                .filter(|s| s.seq != seq)
                .map(|s| (s, v.history.clone()));
            (v.state_json(), v.track_news(&mut tracks), drawn)
        };
        state["commands_allowed"] = serde_json::json!(app.commander.is_some());
        let state = state.to_string();
        let mut out = Vec::new();
        if state != last_state {
            out.push(Event::default().event("state").data(&state));
            last_state = state;
        }
        if !news.is_empty() {
            out.push(
                Event::default()
                    .event("tracks")
                    .data(serde_json::Value::Object(news).to_string()),
            );
        }
        if let Some((s, history)) = drawn {
            seq = s.seq;
            let h = std::mem::take(&mut held);
            match tokio::task::spawn_blocking(move || {
                let mut h = h;
                let evs: Vec<Event> = map_events(&s, layer, &history, &mut h)
                    .into_iter()
                    .map(|(kind, data)| Event::default().event(kind).data(data.to_string()))
                    .collect();
                (evs, h)
            })
            .await
            {
                Ok((evs, h)) => {
                    held = h;
                    out.extend(evs);
                }
                Err(_) => return,
            }
        }
        for e in out {
            if tx.send(e).await.is_err() {
                return;
            }
        }
        // Wait for news (or a second, for the ages shown), then keep the pace.
        let round = Instant::now();
        let mut changed = app.changed.clone();
        let _ = tokio::time::timeout(Duration::from_secs(1), changed.changed()).await;
        tokio::time::sleep(PUSH_PERIOD.saturating_sub(round.elapsed())).await;
    }
}

/// What a page holds of a layer: its grid and a hash of each tile's values.
#[derive(Debug, Default)]
struct TileHashes {
    /// (nx, ny, origin bits) of the grid the hashes are of.
    grid: (usize, usize, [u64; 2]),
    /// Per tile, row-major; empty: nothing held.
    hashes: Vec<u64>,
}

/// The `map` event (the layer's frame, scale, title and note, the sources found, the
/// cleared-fraction history) and the `tiles` events of the tiles that changed for a page
/// holding `held`; the last `tiles` event says `"last": true`.
fn map_events(
    s: &Drawn,
    layer: JointLayer,
    history: &[[f64; 2]],
    held: &mut TileHashes,
) -> Vec<(&'static str, serde_json::Value)> {
    let snap = &s.snap;
    let (nx, ny) = (snap.nx, snap.ny);
    let grid = (nx, ny, [snap.origin[0].to_bits(), snap.origin[1].to_bits()]);
    let (tx, ty) = (nx.div_ceil(TILE), ny.div_ceil(TILE));
    if held.grid != grid || held.hashes.len() != tx * ty {
        held.grid = grid;
        held.hashes = vec![0; tx * ty];
    }
    let vals = snap.values(layer);
    let (log, lo, hi) = match snap.scale(layer) {
        Scale::Linear(a, b) => (false, a, b),
        Scale::Log(a, b) => (true, a, b),
    };
    let meta = serde_json::json!({
        "seq": s.seq,
        "layer": layer.name(),
        "title": layer.title(),
        "note": layer.note(),
        "nx": nx, "ny": ny, "origin": snap.origin, "cell_size_m": snap.cell_size_m, "tile": TILE,
        "scale": {"log": log, "min": lo, "max": hi},
        "sources": s.found.iter().map(|f| serde_json::json!({
            "position": f.position,
            "position_sd": f.position_sd,
            "activity": f.activity,
            "activity_sd": f.activity_sd,
        })).collect::<Vec<_>>(),
        "history": history,
        "records": s.records,
        "draw_s": s.draw_s,
    });
    let mut events = vec![("map", meta)];
    let mut batch: Vec<serde_json::Value> = Vec::new();
    let b64 = base64::engine::general_purpose::STANDARD;
    for j in 0..ty {
        for i in 0..tx {
            let (x0, y0) = (i * TILE, j * TILE);
            let (w, h) = (TILE.min(nx - x0), TILE.min(ny - y0));
            let mut bytes = Vec::with_capacity(w * h * 4);
            for y in y0..y0 + h {
                for v in &vals[y * nx + x0..y * nx + x0 + w] {
                    let f = v.map(|v| v as f32).unwrap_or(f32::NAN);
                    bytes.extend_from_slice(&f.to_le_bytes());
                }
            }
            let mut hasher = std::collections::hash_map::DefaultHasher::new();
            bytes.hash(&mut hasher);
            // 0 means "not held": a tile hashing to 0 is sent every time, which is harmless.
            let hash = hasher.finish();
            let k = j * tx + i;
            if held.hashes[k] == hash && hash != 0 {
                continue;
            }
            held.hashes[k] = hash;
            // A tile of one value (unmeasured ground, a layer's zeros: most of a large map
            // early on) is sent as that value alone; NaN (outside the region) as null.
            let first = &bytes[..4];
            let tile = if bytes.chunks_exact(4).all(|c| c == first) {
                let f = f32::from_le_bytes([first[0], first[1], first[2], first[3]]);
                let fill = (!f.is_nan()).then_some(f);
                serde_json::json!({"x0": x0, "y0": y0, "w": w, "h": h, "fill": fill})
            } else {
                serde_json::json!({"x0": x0, "y0": y0, "w": w, "h": h, "data": b64.encode(&bytes)})
            };
            batch.push(tile);
            if batch.len() == TILES_PER_EVENT {
                let data = serde_json::json!({"seq": s.seq, "tiles": std::mem::take(&mut batch), "last": false});
                events.push(("tiles", data));
            }
        }
    }
    let data = serde_json::json!({"seq": s.seq, "tiles": batch, "last": true});
    events.push(("tiles", data));
    events
}

/// One period of the live map: the tracker's work, and a drawing when one is due and the
/// map moved. The view is locked to read the tracker, not while the count rate over every
/// cell and the digest are computed (a second on a million cells). Returns whether it drew.
fn live_once(view: &Shared, draw_due: bool) -> bool {
    let start = Instant::now();
    let (layers, found, name, records, t) = {
        let mut v = lock(view);
        v.work();
        if !draw_due || !v.dirty {
            return false;
        }
        v.dirty = false;
        let cal = v.cal;
        let layers = LiveLayers::take(&mut v.tracker, cal);
        let found = v.found_sources();
        (
            layers,
            found,
            v.scenario.file.name.clone(),
            v.map.len(),
            v.sim_time(),
        )
    };
    let snap = layers.finish(&name);
    lock(view).keep(snap, found, records, t, start.elapsed().as_secs_f64());
    true
}

/// Fits the sources the live map found (its clusters of cells of at least the detection
/// limit, localised to the target or not yet) as points to the records near them
/// (`radsurf_map::refine`: the snapshots' likelihood, no search), if records came since the
/// last fit; outside the view's lock. Returns whether it fitted.
fn fit_once(view: &Shared) -> bool {
    let (records, seeds, region, generation) = {
        let mut v = lock(view);
        if v.fitted.as_ref().is_some_and(|(g, _)| *g == v.generation) {
            return false;
        }
        let seeds: Vec<(Point, f64)> = v
            .tracker
            .sources()
            .iter()
            .map(|s| (s.position, s.activity))
            .collect();
        let records: Vec<Record> = if seeds.is_empty() {
            Vec::new()
        } else {
            v.map.records().copied().collect()
        };
        (records, seeds, v.scenario.region.clone(), v.generation)
    };
    let found = radsurf_map::refine(&records, &seeds, &region);
    let mut v = lock(view);
    v.fitted = Some((generation, found));
    v.dirty = true;
    true
}

/// The settings of the live map: the robots' joint map of the scenario, whichever model the
/// robots themselves run (the page always shows the joint map).
fn live_config(s: &Scenario) -> Result<TrackerConfig> {
    let mut joint = s.clone();
    joint.file.map.model = radsurf_sim::MapModel::Joint;
    radsurf_harness::config::tracker_config(&joint)?.context("the joint model has a tracker")
}

/// Every verified record heard, by key, with the maps' rule for two different records under
/// one key ([`Merged::of`]). The dashboard shows the joint map only, so it keeps
/// no per-cell model: a [`Map`] of these records is made for a snapshot.
#[derive(Debug, Clone, Default)]
struct Held(BTreeMap<RecordKey, Record>);

impl Held {
    /// Takes a record as `Map::merge` would.
    fn merge(&mut self, r: &Record) -> Result<Merged, RecordError> {
        r.validate()?;
        let m = Merged::of(self.0.get(&r.key()), r);
        if matches!(m, Merged::New | Merged::Replaced) {
            self.0.insert(r.key(), *r);
        }
        Ok(m)
    }

    fn get(&self, key: RecordKey) -> Option<&Record> {
        self.0.get(&key)
    }

    fn records(&self) -> impl Iterator<Item = &Record> {
        self.0.values()
    }

    fn len(&self) -> usize {
        self.0.len()
    }

    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The map of `s`'s region of these records.
    fn map(&self, s: &Scenario) -> Result<Map> {
        let mut map = Map::new(map_config(s)?)?;
        let (_, errors) = map.merge_all(self.records());
        anyhow::ensure!(errors.is_empty(), "records the map refused: {errors:?}");
        Ok(map)
    }
}

/// A fresh random token (128 bits, hex).
fn new_token() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// Runs the dashboard until interrupted.
pub fn run(a: DashboardArgs) -> Result<()> {
    let sw = operator::open(&a.dir)?;
    let view: Shared = Arc::new(Mutex::new(View::new(sw.scenario.clone())?));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    rt.block_on(serve(sw, view, a))
}

async fn serve(sw: Swarm, view: Shared, a: DashboardArgs) -> Result<()> {
    // Commands are signed here with the operator key and published by one task. The token
    // is kept before the port opens, so that whoever sees the port open can read it.
    let sw = Arc::new(sw);
    let (plan_tx, mut plan_rx) = mpsc::channel::<SignedPlan>(16);
    let (commander, token) = match crate::keys_cmd::load_operator(sw.dir()) {
        Ok((operator, _)) => {
            let token = a.token.clone().unwrap_or_else(new_token);
            anyhow::ensure!(
                token.len() >= 8 && token.chars().all(|c| c.is_ascii_graphic()),
                "--token must be at least 8 printable characters, without spaces"
            );
            if let Some(token_path) = &a.token_file {
                write_private(token_path, &token)
                    .with_context(|| format!("cannot write {}", token_path.display()))?;
            }
            let signer_sw = sw.clone();
            let sign: Box<Signer> = Box::new(move |c: &Command, newest: u64| {
                operator::sign_command(&signer_sw, &operator, c, newest)
            });
            let c = Commander::new(token.clone(), sw.scenario.region.clone(), sign, plan_tx);
            (Some(Arc::new(c)), Some(token))
        }
        Err(e) => {
            eprintln!("read-only: no operator key ({e:#})");
            (None, None)
        }
    };
    let listener_tcp = tokio::net::TcpListener::bind(a.listen)
        .await
        .with_context(|| format!("cannot listen on {}", a.listen))?;
    let addr = listener_tcp.local_addr()?;
    let session = if let Some(p) = &a.zenoh_config {
        let z = zenoh::Config::from_file(p)
            .map_err(|e| anyhow!("zenoh config {}: {e}", p.display()))?;
        zenoh::open(z)
            .await
            .map_err(|e| anyhow!("zenoh open: {e}"))?
    } else if !a.connect.is_empty() {
        let z = radsurfd::peer_config("tcp/127.0.0.1:0", &a.connect)?;
        zenoh::open(z)
            .await
            .map_err(|e| anyhow!("zenoh open: {e}"))?
    } else {
        operator::session(&sw).await?
    };
    let mut listener: Listener = sw.listener()?;
    // What the robots held before we joined: one robot's snapshot (they agree).
    if let Some((_, plan, records)) = operator::fetch_records(&session, &sw, &mut listener).await? {
        let mut v = lock(&view);
        if let Some(p) = plan {
            v.follow(&p.plan);
        }
        v.merge(&records);
    }
    let pub_session = session.clone();
    let pub_sw = sw.clone();
    tokio::spawn(async move {
        while let Some(signed) = plan_rx.recv().await {
            let bytes = radsurf_proto::encode(&signed);
            if let Err(e) = pub_session.put(pub_sw.keys.command(), bytes).await {
                eprintln!("publishing plan {}: {e}", signed.plan.version);
                continue;
            }
            if let Err(e) = operator::keep_plan(&pub_sw, &signed) {
                eprintln!("{e:#}");
            }
        }
    });
    let inbox = radsurfd::InboxCounters::default();
    let (_sub, mut rx) = radsurfd::subscribe_all(&session, &sw.keys, 4096, inbox.clone()).await?;
    let (changed_tx, changed_rx) = tokio::sync::watch::channel(0u64);
    let changed_tx = Arc::new(changed_tx);
    let bus_changed = changed_tx.clone();
    let bus_view = view.clone();
    let epoch = sw.epoch;
    let scale = sw.scenario.file.time_scale;
    tokio::spawn(async move {
        while let Some((key, payload)) = rx.recv().await {
            inbox
                .queued_bytes
                .fetch_sub(payload.len(), std::sync::atomic::Ordering::Relaxed);
            let now = radsurfd::clock::sim_now(epoch, scale);
            let mut v = lock(&bus_view);
            // Most records come again in the robots' answers to each other: those held are
            // not checked again.
            let held = |r: &SignedRecord| {
                v.map
                    .get((r.record.origin, r.record.seq))
                    .is_some_and(|h| *h == radsurf_robot::from_wire(&r.record))
            };
            let opened = listener.open_skipping(&key, &payload, now, &held);
            if let Some((_, msg)) = opened {
                v.on_message(&msg);
                bus_changed.send_modify(|n| *n += 1);
            }
            v.ignored = listener.ignored.clone();
        }
    });
    anyhow::ensure!(
        a.draw_every.is_finite() && a.draw_every > 0.0,
        "--draw-every must be a positive number of seconds, got {}",
        a.draw_every
    );
    let live_view = view.clone();
    let live_changed = changed_tx.clone();
    let every = Duration::from_secs_f64(a.draw_every);
    tokio::spawn(async move {
        let mut next_draw = Instant::now();
        let mut next_fit = Instant::now();
        loop {
            if Instant::now() >= next_fit {
                let v = live_view.clone();
                let start = Instant::now();
                match tokio::task::spawn_blocking(move || fit_once(&v)).await {
                    // At most 2% of a core on the fits, and one every FIT_EVERY at most.
                    Ok(true) => next_fit = Instant::now() + FIT_EVERY.max(start.elapsed() * 50),
                    Ok(false) => {}
                    Err(e) => eprintln!("the source fit panicked: {e}"),
                }
            }
            let v = live_view.clone();
            let due = Instant::now() >= next_draw;
            let start = Instant::now();
            match tokio::task::spawn_blocking(move || live_once(&v, due)).await {
                Ok(true) => {
                    live_changed.send_modify(|n| *n += 1);
                    // A drawing of a large map takes a while: at most 5% of a core on them.
                    next_draw = Instant::now() + every.max(start.elapsed() * 20);
                }
                Ok(false) => {}
                Err(e) => eprintln!("the live map panicked: {e}"),
            }
            tokio::time::sleep(LIVE_PERIOD).await;
        }
    });
    match &token {
        Some(t) => println!(
            "dashboard of swarm {:?} at http://{addr}/?token={t} (read-only at http://{addr}/; Ctrl-C to stop)",
            sw.scenario.file.name
        ),
        None => println!(
            "dashboard of swarm {:?} at http://{addr}/ (read-only; Ctrl-C to stop)",
            sw.scenario.file.name
        ),
    }
    let app = App {
        view,
        commander,
        changed: changed_rx,
    };
    axum::serve(listener_tcp, router(app))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .map_err(|e| anyhow!("http server: {e}"))?;
    let _ = tokio::time::timeout(Duration::from_secs(3), session.close()).await;
    Ok(())
}

/// Writes `text` to `path`, readable by this user only.
fn write_private(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    o.mode(0o600);
    let mut f = o.open(path)?;
    f.write_all(text.as_bytes())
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

    fn read_only(v: &Shared) -> App {
        App {
            view: v.clone(),
            commander: None,
            changed: tokio::sync::watch::channel(0).1,
        }
    }

    /// An app that signs with a test key and hands the plans to the returned receiver.
    fn commanding(v: &Shared) -> (App, mpsc::Receiver<SignedPlan>) {
        let (tx, rx) = mpsc::channel(4);
        let id = radsurf_proto::trust::Identity::from_seed([7; 32]);
        let base = lock(v).plan.clone();
        let sign: Box<Signer> = Box::new(move |c: &Command, newest: u64| {
            let mut plan = base.apply(c);
            radsurf_robot::validate(&plan).map_err(|e| anyhow!("refused before sending: {e}"))?;
            plan.version = newest + 1;
            Ok(SignedPlan::sign(plan, c.clone(), "test", &id))
        });
        let area = lock(v).scenario.region.clone();
        let c = Commander::new("s3cret".into(), area, sign, tx);
        (
            App {
                view: v.clone(),
                commander: Some(Arc::new(c)),
                changed: tokio::sync::watch::channel(0).1,
            },
            rx,
        )
    }

    async fn get(v: &Shared, uri: &str) -> (StatusCode, Vec<u8>) {
        send(read_only(v), Request::get(uri).body(Body::empty()).unwrap()).await
    }

    async fn send(app: App, req: Request<Body>) -> (StatusCode, Vec<u8>) {
        let resp = router(app).oneshot(req).await.unwrap();
        let status = resp.status();
        let body = axum::body::to_bytes(resp.into_body(), 64 << 20)
            .await
            .unwrap();
        (status, body.to_vec())
    }

    /// Record `seq` of `origin`, one second from `p0` to `p1` starting at `seq` seconds,
    /// unsigned (the view believes what the bus task hands it; the listener checks).
    fn record(
        origin: u32,
        seq: u64,
        p0: [f64; 2],
        p1: [f64; 2],
        counts: u64,
        background_cps: f64,
    ) -> SignedRecord {
        SignedRecord {
            record: WireRecord {
                origin,
                seq,
                t0: seq as f64,
                t1: seq as f64 + 1.0,
                p0,
                p1,
                counts,
                chi: 1.0,
                standoff_m: 0.5,
                background_cps,
            },
            sig: radsurf_proto::trust::Sig([0; 64]),
        }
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
            alarms: 0,
            changes: vec![],
        }
    }

    #[tokio::test]
    async fn the_page_the_state_and_the_layers_are_served() {
        let v = view();
        let (s, body) = get(&v, "/").await;
        assert_eq!(s, StatusCode::OK);
        assert!(String::from_utf8(body).unwrap().contains("/api/events"));
        // Nothing heard yet: no robots, no map, and layers say why they are not there.
        let (s, body) = get(&v, "/api/state").await;
        assert_eq!(s, StatusCode::OK);
        let j: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(j["mission"], "no robot heard");
        assert_eq!(j["robots"].as_array().unwrap().len(), 0);
        assert!(j["map"].is_null());
        let (s, _) = get(&v, "/api/layer/activity").await;
        assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE);
        let (s, _) = get(&v, "/api/snapshot.zip").await;
        assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE);
        // Two robots and a record heard; then the map drawn.
        {
            let mut w = lock(&v);
            w.on_message(&Message::Update {
                state: state(1, 10.0, Mode::Surveying),
                records: vec![record(1, 0, [10.0, 20.0], [11.0, 20.0], 9, 5.0)],
            });
            w.on_message(&Message::State(state(2, 40.0, Mode::Complete)));
        }
        assert!(live_once(&v, true));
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
        // The snapshot: the files `radsurf snapshot --joint` writes, zipped.
        let (s, zip) = get(&v, "/api/snapshot.zip").await;
        assert_eq!(s, StatusCode::OK);
        let mut z = zip::ZipArchive::new(std::io::Cursor::new(zip)).unwrap();
        let mut names: Vec<String> = z.file_names().map(str::to_string).collect();
        names.sort();
        for want in [
            "map.json",
            "mean.png",
            "joint.json",
            "activity.png",
            "cleared.png",
            "plan.json",
            "records.csv",
            "gis/activity.tif",
            "gis/mission.geojson",
            "gis/measurements.n42",
        ] {
            assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
        }
        let mut json = String::new();
        std::io::Read::read_to_string(&mut z.by_name("joint.json").unwrap(), &mut json).unwrap();
        let j: serde_json::Value = serde_json::from_str(&json).unwrap();
        // The canonical solve of the records held (what every robot's snapshot holds), not
        // the live picture.
        let canonical = {
            let w = lock(&v);
            let (_, joint) =
                sim_cmd::sources_and_joint(&w.scenario, &mut w.map.map(&w.scenario).unwrap(), true)
                    .unwrap();
            joint.unwrap().0.digest
        };
        assert_eq!(j["digest"], canonical);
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
            persistent: false,
        };
        w.follow(&plan(5, 40.0));
        assert_eq!(w.scenario.region.area(), 1600.0);
        assert_eq!(w.state_json()["plan"]["region"][1][0], 40.0);
        assert_eq!(w.tracker.grid().nx(), 40);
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

    fn post(token: Option<&str>, body: impl Into<Body>) -> Request<Body> {
        let mut r = Request::post("/api/command").header(header::CONTENT_TYPE, "application/json");
        if let Some(t) = token {
            r = r.header(header::AUTHORIZATION, format!("Bearer {t}"));
        }
        r.body(body.into()).unwrap()
    }

    fn message(body: &[u8]) -> String {
        let j: serde_json::Value = serde_json::from_slice(body).unwrap();
        j["error"].as_str().unwrap().to_string()
    }

    #[tokio::test]
    async fn commands_need_the_token_and_bad_ones_are_refused_with_a_reason() {
        let v = view();
        lock(&v).on_message(&Message::State(state(1, 10.0, Mode::Surveying)));
        let (app, mut rx) = commanding(&v);
        let square =
            r#"{"command": "region", "vertices": [[10, 10], [60, 10], [60, 60], [10, 60]]}"#;
        // A read-only dashboard, no token, a wrong token: nothing is sent.
        let (s, b) = send(read_only(&v), post(Some("s3cret"), square)).await;
        assert_eq!(s, StatusCode::FORBIDDEN);
        assert!(message(&b).contains("read-only"));
        let (s, b) = send(app.clone(), post(None, square)).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED);
        assert!(message(&b).contains("token"));
        let (s, _) = send(app.clone(), post(Some("s3cre"), square)).await;
        assert_eq!(s, StatusCode::FORBIDDEN);
        // Malformed: not JSON, an unknown command, a field missing.
        for body in ["{", r#"{"command": "fly"}"#, r#"{"command": "target"}"#] {
            let (s, b) = send(app.clone(), post(Some("s3cret"), body)).await;
            assert!(s.is_client_error(), "{body}: {s}");
            assert!(message(&b).starts_with("not a command"), "{body}");
        }
        // Geometry: not convex, too few vertices, outside the mission area.
        let bowtie =
            r#"{"command": "region", "vertices": [[10, 10], [60, 60], [60, 10], [10, 60]]}"#;
        let two = r#"{"command": "region", "vertices": [[10, 10], [60, 60]]}"#;
        let outside =
            r#"{"command": "focus", "weight": 4, "vertices": [[10, 10], [160, 10], [60, 60]]}"#;
        for (body, says) in [
            (bowtie, "convex"),
            (two, "convex"),
            (outside, "outside the mission area"),
        ] {
            let (s, b) = send(app.clone(), post(Some("s3cret"), body)).await;
            assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
            assert!(message(&b).contains(says), "{body}: {}", message(&b));
        }
        // A target the robots would refuse is refused before sending.
        let (s, b) = send(
            app.clone(),
            post(
                Some("s3cret"),
                r#"{"command": "focus", "weight": -1, "vertices": [[10, 10], [60, 10], [60, 60]]}"#,
            ),
        )
        .await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(
            message(&b).contains("refused before sending"),
            "{}",
            message(&b)
        );
        // A huge body is cut off.
        let huge = format!(
            r#"{{"command": "region", "vertices": [{}[0, 0]]}}"#,
            "[1, 1], ".repeat(20_000)
        );
        let (s, _) = send(app.clone(), post(Some("s3cret"), huge)).await;
        assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE);
        assert!(rx.try_recv().is_err(), "nothing was sent so far");
        // A good one is signed, sent and followed; the robot's adoption shows.
        let (s, b) = send(app.clone(), post(Some("s3cret"), square)).await;
        assert_eq!(s, StatusCode::ACCEPTED, "{}", String::from_utf8_lossy(&b));
        let j: serde_json::Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(j["sent_to"], serde_json::json!([1]));
        let plan = rx.try_recv().unwrap();
        assert_eq!(
            plan.command,
            Command::SetRegion(vec![[10.0, 10.0], [60.0, 10.0], [60.0, 60.0], [10.0, 60.0]])
        );
        assert_eq!(plan.plan.version, j["version"].as_u64().unwrap());
        let st = lock(&v).state_json();
        assert_eq!(st["plan"]["version"], plan.plan.version);
        assert_eq!(lock(&v).tracker.grid().nx(), 50);
        assert_eq!(st["commands"][0]["waiting"], serde_json::json!([1]));
        let mut adopted = state(1, 11.0, Mode::Surveying);
        adopted.plan_version = plan.plan.version;
        lock(&v).on_message(&Message::State(adopted));
        let st = lock(&v).state_json();
        assert_eq!(st["commands"][0]["adopted"], serde_json::json!([1]));
        assert_eq!(st["commands"][0]["waiting"], serde_json::json!([]));
        // A refusal is shown with the robot's reason.
        let (s, b) = send(app.clone(), post(Some("s3cret"), r#"{"command": "pause"}"#)).await;
        assert_eq!(s, StatusCode::ACCEPTED);
        let version = serde_json::from_slice::<serde_json::Value>(&b).unwrap()["version"]
            .as_u64()
            .unwrap();
        let mut refusing = state(1, 11.0, Mode::Surveying);
        refusing.plan_version = plan.plan.version;
        refusing.refused_plan = Some((version, "stale".into()));
        lock(&v).on_message(&Message::State(refusing));
        let st = lock(&v).state_json();
        assert_eq!(st["commands"][1]["refused"]["1"], "stale");
        // With no robot alive, nothing is sent.
        let limit = lock(&v).lost_after;
        {
            let mut w = lock(&v);
            let r = w.robots.get_mut(&1).unwrap();
            r.heard = r
                .heard
                .checked_sub(limit + Duration::from_millis(1))
                .unwrap();
        }
        let (s, _) = send(app, post(Some("s3cret"), r#"{"command": "resume"}"#)).await;
        assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE);
    }

    /// A view with one robot and `n` records along y = 20.
    fn heard(n: u64) -> Shared {
        let v = view();
        let records = (0..n)
            .map(|k| {
                let x = k as f64;
                record(1, k, [10.0 + x, 20.0], [11.0 + x, 20.0], 3, 2.0)
            })
            .collect();
        lock(&v).on_message(&Message::Update {
            state: state(1, 10.0, Mode::Surveying),
            records,
        });
        v
    }

    fn tiles_sent(events: &[(&str, serde_json::Value)]) -> usize {
        events
            .iter()
            .filter(|(k, _)| *k == "tiles")
            .map(|(_, d)| d["tiles"].as_array().unwrap().len())
            .sum()
    }

    #[test]
    fn a_page_is_sent_each_tile_once_and_then_only_the_tiles_that_changed() {
        let v = heard(5);
        assert!(live_once(&v, true));
        let s = lock(&v).drawn.clone().unwrap();
        let (nx, ny) = (s.snap.nx, s.snap.ny);
        let all = nx.div_ceil(TILE) * ny.div_ceil(TILE);
        let mut held = TileHashes::default();
        let first = map_events(&s, JointLayer::Exposure, &[], &mut held);
        assert_eq!(tiles_sent(&first), all);
        assert_eq!(first[0].0, "map");
        assert_eq!(first.last().unwrap().1["last"], true);
        // Each tile holds its cells' values as little-endian f32, or the one value they all
        // have: together, the layer's values.
        let vals = s.snap.values(JointLayer::Exposure);
        let mut fills = 0;
        for t in first[1..]
            .iter()
            .flat_map(|(_, d)| d["tiles"].as_array().unwrap())
        {
            let n = |k: &str| t[k].as_u64().unwrap() as usize;
            let (x0, y0, w, h) = (n("x0"), n("y0"), n("w"), n("h"));
            let got: Vec<f32> = match t.get("fill") {
                Some(f) => {
                    fills += 1;
                    vec![f.as_f64().map_or(f32::NAN, |f| f as f32); w * h]
                }
                None => base64::engine::general_purpose::STANDARD
                    .decode(t["data"].as_str().unwrap())
                    .unwrap()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            };
            assert_eq!(got.len(), w * h);
            for y in 0..h {
                for x in 0..w {
                    let want = vals[(y0 + y) * nx + x0 + x].map_or(f32::NAN, |v| v as f32);
                    let g = got[y * w + x];
                    assert!(
                        g == want || g.is_nan() && want.is_nan(),
                        "({x0}+{x}, {y0}+{y})"
                    );
                }
            }
        }
        // The exposure of one robot's few records leaves most tiles at zero: sent as fills.
        assert!(fills >= 1 && fills < all, "{fills} of {all}");
        // The same map again: nothing to send but the end marker.
        let again = map_events(&s, JointLayer::Exposure, &[], &mut held);
        assert_eq!(tiles_sent(&again), 0);
        assert_eq!(again.len(), 2);
        // A record far away, in one tile: only the tiles its exposure reaches change.
        lock(&v).merge(&[record(2, 0, [90.0, 90.0], [90.5, 90.0], 2, 2.0)]);
        assert!(live_once(&v, true));
        let s2 = lock(&v).drawn.clone().unwrap();
        assert_eq!(s2.seq, s.seq + 1);
        let delta = map_events(&s2, JointLayer::Exposure, &[], &mut held);
        let changed = tiles_sent(&delta);
        assert!(changed >= 1 && changed < all, "{changed} of {all}");
        // A page that connects late gets everything.
        let late = map_events(&s2, JointLayer::Exposure, &[], &mut TileHashes::default());
        assert_eq!(tiles_sent(&late), all);
    }

    #[test]
    fn the_sources_are_fitted_once_per_change_of_the_records_and_then_shown() {
        // A 400 cps source between two lanes of records (noiseless counts, rounded).
        let v = view();
        let truth = Point::new(30.3, 22.4);
        let mut records = Vec::new();
        for (lane, y) in [20.0, 24.0].into_iter().enumerate() {
            for k in 0..40u64 {
                let x = 10.0 + k as f64;
                let e = radsurf_math::exposure::segment_exposure(
                    truth,
                    Point::new(x, y),
                    Point::new(x + 1.0, y),
                    1.0,
                    0.5,
                );
                let mean = 2.0 + 400.0 * e;
                let seq = lane as u64 * 100 + k;
                records.push(record(
                    1,
                    seq,
                    [x, y],
                    [x + 1.0, y],
                    mean.round() as u64,
                    2.0,
                ));
            }
        }
        lock(&v).merge(&records);
        lock(&v).tracker.settle(20);
        assert!(fit_once(&v));
        let found = lock(&v).found_sources();
        assert_eq!(found.len(), 1, "{found:?}");
        let f = found[0];
        assert!((f.position[0] - truth.x).abs() < 0.3, "{f:?}");
        assert!((f.position[1] - truth.y).abs() < 0.3, "{f:?}");
        assert!((f.activity / 400.0 - 1.0).abs() < 0.1, "{f:?}");
        // Nothing new: no fit. A new record: fitted again.
        assert!(!fit_once(&v));
        lock(&v).merge(&[record(2, 0, [90.0, 90.0], [90.5, 90.0], 2, 2.0)]);
        assert!(fit_once(&v));
        // The drawing shows the fitted sources.
        assert!(live_once(&v, true));
        assert_eq!(lock(&v).drawn.as_ref().unwrap().found, found);
    }

    #[test]
    fn track_news_sends_new_points_once_and_the_whole_track_after_thinning() {
        let v = view();
        let mut w = lock(&v);
        for k in 0..10 {
            w.on_message(&Message::State(state(1, k as f64, Mode::Surveying)));
        }
        let mut held = BTreeMap::new();
        let n = w.track_news(&mut held);
        assert_eq!(n["1"]["reset"], true);
        assert_eq!(n["1"]["points"].as_array().unwrap().len(), 10);
        assert!(w.track_news(&mut held).is_empty());
        w.on_message(&Message::State(state(1, 50.0, Mode::Surveying)));
        let n = w.track_news(&mut held);
        assert_eq!(n["1"]["reset"], false);
        assert_eq!(n["1"]["points"], serde_json::json!([[50.0, 20.0]]));
        for k in 0..TRACK_POINTS {
            w.on_message(&Message::State(state(1, k as f64 * 0.01, Mode::Surveying)));
        }
        let n = w.track_news(&mut held);
        assert_eq!(n["1"]["reset"], true);
        assert_eq!(
            n["1"]["points"].as_array().unwrap().len(),
            w.robots[&1].track.len()
        );
    }

    #[tokio::test]
    async fn the_stream_starts_with_the_state_and_the_whole_layer_and_knows_its_layers() {
        let v = heard(3);
        assert!(live_once(&v, true));
        let (s, b) = get(&v, "/api/events?layer=nonsense").await;
        assert_eq!(s, StatusCode::NOT_FOUND);
        assert!(message(&b).contains("cleared"));
        let resp = router(read_only(&v))
            .oneshot(
                Request::get("/api/events?layer=cleared")
                    .body(Body::empty())
                    .unwrap(),
            )
            .await
            .unwrap();
        assert_eq!(resp.status(), StatusCode::OK);
        assert_eq!(resp.headers()[header::CONTENT_TYPE], "text/event-stream");
        let mut body = resp.into_body().into_data_stream();
        let mut text = String::new();
        let deadline = Instant::now() + Duration::from_secs(20);
        while !text.contains(r#""last":true"#) {
            assert!(Instant::now() < deadline, "no whole layer in 20 s: {text}");
            let chunk = tokio::time::timeout(Duration::from_secs(20), body.next())
                .await
                .expect("a chunk within 20 s")
                .expect("the stream stays open")
                .unwrap();
            text.push_str(std::str::from_utf8(&chunk).unwrap());
        }
        let kinds: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("event: "))
            .collect();
        assert_eq!(&kinds[..3], &["state", "tracks", "map"], "{kinds:?}");
        assert!(kinds[3..].iter().all(|k| *k == "tiles"));
        assert!(text.contains(r#""layer":"cleared""#));
        assert!(text.contains(r#""commands_allowed":false"#));
    }
}
