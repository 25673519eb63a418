//! The operator's commands against a running swarm (one that `radsurf swarm run` or `swarm
//! up` started, found through its state directory): `status`, `watch`, `retask`,
//! `snapshot`. They believe only what verifies ([`Listener`]), and they exit non-zero when
//! they did not do what they say.

use crate::keys_cmd;
use crate::listen::Listener;
use crate::scenario_cmd;
use crate::sim_cmd;
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use radsurf_harness::map_config;
use radsurf_map::{Map, Overlay};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_proto::keys::Keys;
use radsurf_proto::trust::{plan_version, Identity, SignedRoster};
use radsurf_proto::{decode, encode, Command, Message, Plan, SignedPlan, SignedRecord, State};
use radsurf_sim::Scenario;
use radsurfd::clock::sim_now;
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where to find the swarm.
#[derive(Debug, Clone, Args)]
pub struct SwarmDir {
    /// The swarm's state directory (`<out>/swarm` of `radsurf swarm run` or `swarm up`).
    #[arg(long, default_value = "out/swarm/swarm")]
    swarm_dir: PathBuf,
}

/// How long `retask` waits for every live robot to confirm.
#[derive(Debug, Clone, Args)]
pub struct RetaskWait {
    /// Seconds to wait for every robot heard to confirm the new plan (wall clock).
    #[arg(long, default_value_t = 20.0)]
    wait: f64,
}

/// `radsurf retask ...`.
#[derive(Debug, Subcommand)]
pub enum Retask {
    /// Map this convex region instead: vertices `x,y x,y x,y ...`, as separate words or
    /// as one quoted string.
    Region {
        /// The vertices are `latitude,longitude` (WGS 84 degrees), placed by the scenario's
        /// `[geo]`.
        #[arg(long)]
        geo: bool,
        /// Vertices.
        #[arg(num_args = 1.., required = true, allow_hyphen_values = true)]
        vertices: Vec<String>,
    },
    /// Weight the information inside this polygon.
    Focus {
        /// The vertices are `latitude,longitude` (WGS 84 degrees), placed by the scenario's
        /// `[geo]`.
        #[arg(long)]
        geo: bool,
        /// Weight inside the polygon.
        #[arg(long)]
        weight: f64,
        /// Vertices `x,y`, as separate words or as one quoted string.
        #[arg(num_args = 1.., required = true, allow_hyphen_values = true)]
        vertices: Vec<String>,
    },
    /// Remove the focus zone.
    ClearFocus,
    /// A new target entropy, bits.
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
    /// Persistent monitoring: `on` keeps the swarm patrolling once complete and
    /// re-surveying where a change is detected; `off` lets it finish and rest.
    Persistent {
        /// `on` or `off`.
        #[arg(value_parser = ["on", "off"])]
        state: String,
    },
}

/// A running swarm, as its state directory describes it.
pub(crate) struct Swarm {
    /// The state directory.
    dir: PathBuf,
    /// The swarm's key expressions.
    pub(crate) keys: Keys,
    /// Where its daemons listen.
    endpoints: Vec<String>,
    /// Unix time of simulated time zero.
    pub(crate) epoch: f64,
    /// The scenario it runs.
    pub(crate) scenario: Scenario,
    /// Who may speak.
    roster: SignedRoster,
}

impl Swarm {
    /// Its state directory.
    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }
    /// Simulated seconds now.
    pub(crate) fn now(&self) -> f64 {
        sim_now(self.epoch, self.scenario.file.time_scale)
    }
    pub(crate) fn listener(&self) -> Result<Listener> {
        Listener::new(
            self.keys.clone(),
            self.roster.clone(),
            self.scenario.file.time_scale,
        )
    }
}

fn read(dir: &Path, name: &str) -> Result<String> {
    let p = dir.join(name);
    std::fs::read_to_string(&p).with_context(|| {
        format!(
            "cannot read {} (is a swarm running from this directory?)",
            p.display()
        )
    })
}

pub(crate) fn open(dir: &SwarmDir) -> Result<Swarm> {
    let d = &dir.swarm_dir;
    let keys = Keys::new(read(d, "name")?.trim())?;
    let endpoints = read(d, "endpoints")?.lines().map(str::to_string).collect();
    let epoch: f64 = read(d, "epoch")?.trim().parse().context("epoch file")?;
    let scenario = scenario_cmd::load(Some(&d.join("scenario.toml")))?;
    let roster = keys_cmd::load_roster(&d.join(keys_cmd::ROSTER))?;
    Ok(Swarm {
        dir: d.clone(),
        keys,
        endpoints,
        epoch,
        scenario,
        roster,
    })
}

pub(crate) async fn session(sw: &Swarm) -> Result<zenoh::Session> {
    let z = radsurfd::peer_config("tcp/127.0.0.1:0", &sw.endpoints)?;
    zenoh::open(z).await.map_err(|e| anyhow!("zenoh open: {e}"))
}

/// Collects verified states for `wait`; returns them with when each was heard.
async fn states(
    s: &zenoh::Session,
    sw: &Swarm,
    listener: &mut Listener,
    wait: Duration,
) -> Result<BTreeMap<u32, (State, Instant)>> {
    let sub = s
        .declare_subscriber(sw.keys.all_states())
        .await
        .map_err(|e| anyhow!("subscriber: {e}"))?;
    let mut out = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + wait;
    while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, sub.recv_async()).await {
        let key = sample.key_expr().as_str().to_string();
        if let Some((_, m)) = listener.open(&key, &sample.payload().to_bytes(), sw.now()) {
            if let Some(st) = m.state() {
                out.insert(st.id, (st.clone(), Instant::now()));
            }
        }
    }
    Ok(out)
}

/// How a robot's map stands against the others', in words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MapState {
    /// It holds every record any robot holds, and its map is the majority's.
    InSync,
    /// It lacks records other robots hold (normal while records flow).
    CatchingUp(u64),
    /// It holds the same records as the most advanced robots but its map is different: two
    /// records under one key (an origin equivocated) or a fault.
    Different,
}

impl MapState {
    pub(crate) fn words(self) -> String {
        match self {
            MapState::InSync => "in sync".into(),
            MapState::CatchingUp(n) => format!("catching up ({n} behind)"),
            MapState::Different => "DIFFERENT MAP".into(),
        }
    }
    fn key(self) -> &'static str {
        match self {
            MapState::InSync => "in_sync",
            MapState::CatchingUp(_) => "catching_up",
            MapState::Different => "different",
        }
    }
}

/// Every robot's [`MapState`]: its version vector against the union of everyone's, and its
/// digest against the majority of those that hold everything.
pub(crate) fn map_states(sts: &BTreeMap<u32, (State, Instant)>) -> BTreeMap<u32, MapState> {
    let mut best: BTreeMap<u32, u64> = BTreeMap::new();
    for (s, _) in sts.values() {
        for &(o, n) in &s.versions {
            let e = best.entry(o).or_default();
            *e = (*e).max(n);
        }
    }
    let lacks = |s: &State| -> u64 {
        let mine: BTreeMap<u32, u64> = s.versions.iter().copied().collect();
        best.iter()
            .map(|(o, n)| n - mine.get(o).copied().unwrap_or(0).min(*n))
            .sum()
    };
    let mut counts: BTreeMap<[u8; 32], usize> = BTreeMap::new();
    for (s, _) in sts.values().filter(|(s, _)| lacks(s) == 0) {
        *counts.entry(s.digest).or_default() += 1;
    }
    let majority = counts.iter().max_by_key(|(_, n)| **n).map(|(d, _)| *d);
    sts.iter()
        .map(|(id, (s, _))| {
            let l = lacks(s);
            let st = if l > 0 {
                MapState::CatchingUp(l)
            } else if Some(s.digest) == majority {
                MapState::InSync
            } else {
                MapState::Different
            };
            (*id, st)
        })
        .collect()
}

/// Robots flagged as equivocating, with who flagged them.
fn flagged(sts: &BTreeMap<u32, (State, Instant)>) -> BTreeMap<u32, Vec<u32>> {
    let mut out: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (s, _) in sts.values() {
        for e in &s.equivocators {
            out.entry(*e).or_default().push(s.id);
        }
    }
    out
}

fn plan_words(version: u64) -> String {
    if version == 0 {
        "initial".into()
    } else {
        format!("@{:.1}s", version as f64 / 1000.0)
    }
}

fn table(sts: &BTreeMap<u32, (State, Instant)>) -> String {
    let maps = map_states(sts);
    let flags = flagged(sts);
    let mut out = String::from(
        "robot  position          mode       plan       records  done     map                    heard     alerts\n",
    );
    for (id, (s, t)) in sts {
        let mut alerts = Vec::new();
        if let Some(by) = flags.get(id) {
            alerts.push(format!("EQUIVOCATES (seen by {by:?})"));
        }
        if s.refused > 0 {
            alerts.push(format!("refused {} forged/invalid", s.refused));
        }
        if let Some((v, why)) = &s.refused_plan {
            alerts.push(format!("refused plan {}: {why}", plan_words(*v)));
        }
        if let Some(c) = s.changes.last() {
            alerts.push(format!(
                "CHANGE {} at ({:.0}, {:.0}) since {:.0} s, seen at {:.0} s ({} so far)",
                if c.rise { "rise" } else { "fall" },
                c.at[0],
                c.at[1],
                c.since_s,
                c.raised_s,
                s.alarms
            ));
        }
        out.push_str(&format!(
            "{:>5}  ({:6.1}, {:6.1})  {:<9}  {:<9}  {:>7}  {:>5.1}%   {:<21}  {:>4.1} s ago  {}\n",
            s.id,
            s.position[0],
            s.position[1],
            s.mode.name(),
            plan_words(s.plan_version),
            s.records,
            100.0 * s.fraction_at_target,
            maps[id].words(),
            t.elapsed().as_secs_f64(),
            alerts.join("; ")
        ));
    }
    for (id, by) in flags.iter().filter(|(id, _)| !sts.contains_key(id)) {
        out.push_str(&format!(
            "ALERT: robot {id} (not heard) EQUIVOCATES: two different records under one number, seen by {by:?}\n"
        ));
    }
    out
}

fn json_rows(sts: &BTreeMap<u32, (State, Instant)>) -> serde_json::Value {
    let maps = map_states(sts);
    let flags = flagged(sts);
    let hex = |d: &[u8; 32]| d.iter().map(|b| format!("{b:02x}")).collect::<String>();
    sts.iter()
        .map(|(id, (s, t))| {
            let lacks = match maps[id] {
                MapState::CatchingUp(n) => n,
                _ => 0,
            };
            serde_json::json!({
                "id": s.id,
                "t": s.t,
                "position": s.position,
                "mode": s.mode.name(),
                "plan_version": s.plan_version,
                "plan_issued_at_s": s.plan_version as f64 / 1000.0,
                "records": s.records,
                "fraction_at_target": s.fraction_at_target,
                "fraction_done": s.fraction_at_target,
                "map": maps[id].key(),
                "lacks_records": lacks,
                "digest": hex(&s.digest),
                "heard_s_ago": t.elapsed().as_secs_f64(),
                "escapes": s.escapes,
                "refused": s.refused,
                "equivocators": s.equivocators,
                "flagged_by": flags.get(id).cloned().unwrap_or_default(),
                "refused_plan": s.refused_plan.as_ref().map(|(v, why)| serde_json::json!({"version": v, "reason": why})),
                "alarms": s.alarms,
                "changes": s.changes.iter().map(|c| serde_json::json!({
                    "raised_s": c.raised_s,
                    "since_s": c.since_s,
                    "at": c.at,
                    "kind": if c.rise { "rise" } else { "fall" },
                })).collect::<Vec<_>>(),
            })
        })
        .collect::<Vec<_>>()
        .into()
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

fn report_ignored(l: &Listener) {
    if l.ignored_total() > 0 {
        eprintln!(
            "ignored {} message(s) that failed verification: {:?}",
            l.ignored_total(),
            l.ignored
        );
    }
}

/// `radsurf status`.
pub fn status(dir: SwarmDir, json: bool) -> Result<()> {
    let sw = open(&dir)?;
    let mut listener = sw.listener()?;
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let sts = states(&s, &sw, &mut listener, Duration::from_millis(2500)).await?;
        if json {
            println!("{}", json_rows(&sts));
        } else if !sts.is_empty() {
            print!("{}", table(&sts));
        }
        report_ignored(&listener);
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        if sts.is_empty() {
            bail!("no robot heard in 2.5 s: is the swarm running?");
        }
        Ok(())
    })
}

/// `radsurf watch`: the status table, refreshed every second until interrupted or, with
/// `updates`, that many times. The screen is cleared between tables only on a terminal.
pub fn watch(dir: SwarmDir, updates: Option<u64>) -> Result<()> {
    let sw = open(&dir)?;
    let mut listener = sw.listener()?;
    let clear = std::io::stdout().is_terminal();
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let mut all = BTreeMap::new();
        let mut shown = 0u64;
        while updates.is_none_or(|n| shown < n) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => break,
                r = states(&s, &sw, &mut listener, Duration::from_secs(1)) => {
                    all.extend(r?);
                    shown += 1;
                    if clear {
                        print!("\x1b[2J\x1b[H");
                    }
                    if all.is_empty() {
                        println!("no robot heard yet");
                    } else {
                        print!("{}", table(&all));
                    }
                    std::io::stdout().flush()?;
                }
            }
        }
        report_ignored(&listener);
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        if all.is_empty() {
            bail!("no robot heard: is the swarm running?");
        }
        Ok(())
    })
}

/// Vertices given as `x,y` words or as one or more quoted strings of them (`"0,0 10,0
/// 0,10"`; a space after a comma is allowed).
fn parse_vertices(v: &[String]) -> Result<Vec<[f64; 2]>> {
    let joined = v.join(" ");
    let mut tokens: Vec<String> = Vec::new();
    for t in joined.split_whitespace() {
        match tokens.last_mut() {
            Some(last) if last.ends_with(',') => last.push_str(t),
            _ => tokens.push(t.to_string()),
        }
    }
    if tokens.len() < 3 {
        bail!(
            "a polygon needs at least 3 vertices `x,y`, got {}",
            tokens.len()
        );
    }
    tokens
        .iter()
        .map(|p| {
            let (x, y) = p
                .split_once(',')
                .ok_or_else(|| anyhow!("vertex `{p}` is not x,y"))?;
            let x: f64 = x.trim().parse().with_context(|| format!("vertex `{p}`"))?;
            let y: f64 = y.trim().parse().with_context(|| format!("vertex `{p}`"))?;
            anyhow::ensure!(x.is_finite() && y.is_finite(), "vertex `{p}` is not finite");
            Ok([x, y])
        })
        .collect()
}

/// The operator's last signed plan, kept in the state directory by `retask`.
const OPERATOR_PLAN: &str = "plan.bin";

/// The plan in force as the operator last signed it (or the scenario's initial plan).
fn operator_plan(sw: &Swarm) -> Result<Plan> {
    let p = sw.dir.join(OPERATOR_PLAN);
    match std::fs::read(&p) {
        Ok(bytes) => {
            let sp: SignedPlan =
                decode(&bytes).with_context(|| format!("unreadable {}", p.display()))?;
            Ok(sp.plan)
        }
        Err(_) => Ok(radsurf_harness::config::initial_plan(&sw.scenario)),
    }
}

/// The operator's plan after `command`, on top of the plan the operator last signed, checked
/// as a robot checks it, versioned after `newest` (the newest version any robot was heard
/// with) and signed with the operator key.
pub(crate) fn sign_command(
    sw: &Swarm,
    operator: &Identity,
    command: &Command,
    newest: u64,
) -> Result<SignedPlan> {
    let base = operator_plan(sw)?;
    let mut plan = base.apply(command);
    radsurf_robot::validate(&plan).map_err(|e| anyhow!("refused before sending: {e}"))?;
    plan.version = plan_version(sw.now(), newest.max(base.version));
    Ok(SignedPlan::sign(
        plan,
        command.clone(),
        sw.keys_swarm(),
        operator,
    ))
}

/// Keeps `signed` as the plan the next command builds on.
pub(crate) fn keep_plan(sw: &Swarm, signed: &SignedPlan) -> Result<()> {
    std::fs::write(sw.dir.join(OPERATOR_PLAN), encode(signed))
        .context("cannot keep the plan in the state directory")
}

/// `radsurf retask ...`: the operator's new plan, signed, published, and confirmed by every
/// robot heard; fails with the robots' reasons when one refuses or does not confirm in time.
pub fn retask(dir: SwarmDir, wait: RetaskWait, r: Retask) -> Result<()> {
    let sw = open(&dir)?;
    let polygon = |geo: bool, vertices: &[String]| -> Result<Vec<[f64; 2]>> {
        let v = parse_vertices(vertices)?;
        if !geo {
            return Ok(v);
        }
        let frame = crate::gis_cmd::frame_of(&sw.scenario).context("--geo")?;
        v.iter()
            .map(|[lat, lon]| {
                let p = frame
                    .from_latlon(*lat, *lon)
                    .with_context(|| format!("vertex {lat},{lon}"))?;
                Ok([p.x, p.y])
            })
            .collect()
    };
    let command = match r {
        Retask::Region { geo, vertices } => Command::SetRegion(polygon(geo, &vertices)?),
        Retask::Focus {
            geo,
            weight,
            vertices,
        } => Command::SetFocus {
            polygon: polygon(geo, &vertices)?,
            weight,
        },
        Retask::ClearFocus => Command::ClearFocus,
        Retask::Target { bits } => Command::SetTarget(bits),
        Retask::Pause => Command::Pause,
        Retask::Resume => Command::Resume,
        Retask::Recall => Command::Recall,
        Retask::Release => Command::Release,
        Retask::Persistent { state } => Command::SetPersistent(state == "on"),
    };
    anyhow::ensure!(
        wait.wait.is_finite() && wait.wait > 0.0,
        "--wait must be > 0 seconds"
    );
    let (operator, roster) = keys_cmd::load_operator(&sw.dir)?;
    anyhow::ensure!(
        roster == sw.roster,
        "the roster changed while reading it; try again"
    );
    // Checked before anything is sent (the version is set once the robots are heard).
    sign_command(&sw, &operator, &command, 0)?;
    let mut listener = sw.listener()?;
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let before = states(&s, &sw, &mut listener, Duration::from_millis(2500)).await?;
        if before.is_empty() {
            bail!("no robot heard in 2.5 s: is the swarm running? (nothing sent)");
        }
        let newest = before
            .values()
            .map(|(st, _)| st.plan_version)
            .max()
            .unwrap_or(0);
        let signed = sign_command(&sw, &operator, &command, newest)?;
        let version = signed.plan.version;
        s.put(sw.keys.command(), encode(&signed))
            .await
            .map_err(|e| anyhow!("publish: {e}"))?;
        keep_plan(&sw, &signed)?;
        let deadline = Instant::now() + Duration::from_secs_f64(wait.wait);
        let mut adopted = BTreeMap::new();
        let mut refused: BTreeMap<u32, String> = BTreeMap::new();
        while Instant::now() < deadline && adopted.len() + refused.len() < before.len() {
            for (id, (st, _)) in states(&s, &sw, &mut listener, Duration::from_millis(500)).await? {
                if st.plan_version >= version {
                    adopted.insert(id, st.plan_version);
                    refused.remove(&id);
                } else if let Some((v, why)) = &st.refused_plan {
                    if *v == version {
                        refused.insert(id, why.clone());
                    }
                }
            }
        }
        let silent: Vec<u32> = before
            .keys()
            .filter(|id| !adopted.contains_key(id) && !refused.contains_key(id))
            .copied()
            .collect();
        println!(
            "{command:?} sent as plan {}; adopted by robot(s) {:?}",
            plan_words(version),
            adopted.keys().collect::<Vec<_>>(),
        );
        for (id, why) in &refused {
            println!("robot {id} refused it: {why}");
        }
        report_ignored(&listener);
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        if !refused.is_empty() {
            bail!(
                "robot(s) {:?} refused plan {}",
                refused.keys().collect::<Vec<_>>(),
                plan_words(version)
            );
        }
        if !silent.is_empty() {
            bail!(
                "robot(s) {silent:?} did not confirm plan {} within {:.0} s",
                plan_words(version),
                wait.wait
            );
        }
        Ok(())
    })
}

impl Swarm {
    fn keys_swarm(&self) -> &str {
        &self.roster.roster.swarm
    }
}

/// `radsurf snapshot --out DIR`: the merged map fetched from a live robot, verified record
/// by record, written out over the region and target of the plan in force.
/// The verified records and plan in force of the first live robot that answers its snapshot
/// query, with its id (`None`: no robot answered).
pub(crate) async fn fetch_records(
    s: &zenoh::Session,
    sw: &Swarm,
    listener: &mut Listener,
) -> Result<Option<(u32, Option<SignedPlan>, Vec<SignedRecord>)>> {
    let live = states(s, sw, listener, Duration::from_millis(2500)).await?;
    for id in live.keys() {
        let replies = s
            .get(sw.keys.snapshot_query(*id))
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(Duration::from_secs(10))
            .await
            .map_err(|e| anyhow!("query: {e}"))?;
        let mut plan = None;
        let mut records = Vec::new();
        let mut answered = false;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                match listener.open_reply(*id, &sample.payload().to_bytes(), sw.now()) {
                    Some((_, Message::Records(rs))) => {
                        answered = true;
                        records.extend(rs);
                    }
                    Some((_, Message::Plan(p))) => plan = Some(p),
                    _ => {}
                }
            }
        }
        if answered {
            return Ok(Some((*id, plan, records)));
        }
    }
    Ok(None)
}

pub fn snapshot(dir: SwarmDir, out: PathBuf, joint: bool) -> Result<()> {
    let sw = open(&dir)?;
    let scenario = sw.scenario.clone();
    let mut listener = sw.listener()?;
    let (from, plan, records) = runtime()?
        .block_on(async {
            let s = session(&sw).await?;
            let got = fetch_records(&s, &sw, &mut listener).await;
            let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
            got
        })?
        .ok_or_else(|| anyhow!("no robot answered the snapshot query"))?;
    report_ignored(&listener);
    let mut scenario = scenario;
    let plan_words_in_force = match &plan {
        Some(p) => {
            // The map follows the plan in force: its region and its target.
            scenario.region =
                ConvexPolygon::from_xy(&p.plan.region).context("the plan's region")?;
            scenario.file.target.entropy_bits = p.plan.target_bits;
            format!(
                "plan {} ({:?}; {}{})",
                plan_words(p.plan.version),
                p.command,
                if p.plan.paused { "paused" } else { "running" },
                if p.plan.recalled { ", recalled" } else { "" }
            )
        }
        None => "the initial plan".to_string(),
    };
    let mut map = Map::new(map_config(&scenario)?)?;
    for r in &records {
        let _ = map.merge(&radsurf_robot::from_wire(&r.record));
    }
    let (found, joint_snap) = sim_cmd::sources_and_joint(
        &scenario,
        &mut map,
        joint || scenario.file.map.model == radsurf_sim::MapModel::Joint,
    )?;
    let joint_snap = joint_snap.map(|(snap, _)| snap);
    let overlay = Overlay {
        true_sources: scenario.sources.iter().map(|x| x.position).collect(),
        ..Overlay::default()
    };
    let cell = sim_cmd::write_snapshot(&out, &scenario, &mut map, &found, &overlay, &[])?;
    let plan_json = match &plan {
        Some(p) => serde_json::json!({
            "version": p.plan.version,
            "issued_at_s": p.issued_at(),
            "command": format!("{:?}", p.command),
            "region": p.plan.region,
            "focus": p.plan.focus,
            "target_bits": p.plan.target_bits,
            "paused": p.plan.paused,
            "recalled": p.plan.recalled,
        }),
        None => {
            serde_json::json!({"version": 0, "region": scenario.region.to_xy(), "target_bits": scenario.file.target.entropy_bits, "paused": false, "recalled": false})
        }
    };
    std::fs::write(out.join("plan.json"), plan_json.to_string())
        .with_context(|| format!("cannot write {}", out.join("plan.json").display()))?;
    let st = map.stats();
    println!("snapshot of robot {from}'s map under {plan_words_in_force}: {} verified records, {:.1}% at target, {} source(s) found; written to {}", st.records, 100.0 * st.fraction_at_target, found.len(), out.display());
    if let Some(snap) = &joint_snap {
        sim_cmd::write_joint(&out, snap, &overlay)?;
        println!(
            "joint map: {:.1}% of the region cleared at {} cps; layers digest {}",
            100.0 * snap.cleared_fraction,
            snap.detection_limit_cps,
            &snap.digest[..16]
        );
    }
    if scenario.geo.is_some() {
        let gis =
            crate::gis_cmd::write_gis(&out, &scenario, &map, &cell, &found, joint_snap.as_ref())?;
        println!(
            "GIS files (GeoTIFF layers, mission.geojson, measurements.n42) in {}",
            gis.display()
        );
    }
    Ok(())
}
