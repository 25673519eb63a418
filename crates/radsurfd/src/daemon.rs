//! The daemon's one loop over a closed set of events: a tick of simulated time, a peer
//! joining or gone, a sample from the bus, a snapshot or stats query, a journal flush,
//! shutdown.
//!
//! Trust is the brain's (its gate checks every message); the shell adds what only it sees:
//! the key expression a sample came on must be its sender's, undecodable payloads are
//! refused, samples beyond [`INBOX`] waiting are dropped (counted) rather than queued without
//! bound, and refusals are logged at most [`LOG_BURST`] lines per kind per
//! [`LOG_PERIOD`], the rest summarised. The plan in force and the replay windows are kept in
//! the data directory, so that a restart neither forgets nor regresses.

use crate::clock::unix_now;
use crate::journal::Journal;
use anyhow::{anyhow, Context, Result};
use radsurf_harness::{robot_config, Credentials, SimHardware};
use radsurf_proto::keys::{Key, Keys};
use radsurf_proto::trust::{Identity, Refused, SignedRoster, Windows};
use radsurf_proto::{
    decode, encode, DaemonStats, Message, Sealed, SignedPlan, SignedRecord, MAX_BATCH,
};
use radsurf_robot::{Destination, Outgoing, Robot};
use radsurf_sim::{DriveBase, DriveCommand, Scenario};
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio_util::sync::CancellationToken;
use zenoh::qos::CongestionControl;

/// Everything the daemon needs to run.
#[derive(Debug)]
pub struct Config {
    /// This robot's id.
    pub robot: u32,
    /// The scenario (its robot list must contain `robot`).
    pub scenario: Scenario,
    /// Swarm name.
    pub swarm: String,
    /// Optional Zenoh configuration file.
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on.
    pub listen: String,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Journal directory.
    pub data_dir: PathBuf,
    /// This robot's key pair (it signs its records and seals its messages).
    pub identity: Identity,
    /// The swarm's roster, signed by the operator.
    pub roster: SignedRoster,
    /// Messages and operator commands older than this are stale, wall seconds.
    pub max_age_wall_s: f64,
    /// Messages from further in the future than this are refused, wall seconds.
    pub max_skew_wall_s: f64,
    /// Shared epoch of simulated time, Unix seconds.
    pub epoch: f64,
}

/// Samples waiting for the loop beyond which new ones are dropped (and counted): a flood
/// costs at most this many payloads of memory, and anti-entropy recovers dropped records.
pub const INBOX: usize = 1024;
/// Log lines per refusal kind per [`LOG_PERIOD`]; the rest are summarised.
pub const LOG_BURST: u64 = 5;
/// The period of the log's rate limit.
pub const LOG_PERIOD: Duration = Duration::from_secs(10);
/// Latency samples kept (the newest), for the stats' percentiles.
pub const LATENCY_SAMPLES: usize = 4096;

/// Everything the loop reacts to.
enum Event {
    /// Time to step the hardware and tick the brain.
    Tick,
    /// A robot's liveliness token appeared.
    Joined(u32),
    /// A robot's liveliness token vanished: the process died or left.
    Gone(u32),
    /// A sample on one of the swarm's keys.
    Bus(Key, Vec<u8>),
    /// A sample on a key of the swarm that no one builds (logged, dropped).
    Stranger(String),
    /// Someone asks for every record this robot holds.
    Snapshot(zenoh::query::Query),
    /// Someone asks for this daemon's telemetry.
    Stats(zenoh::query::Query),
    /// Time to flush the journal to disk.
    Flush,
    /// Stop.
    Shutdown,
}

/// Wall milliseconds from peers' records' creation to their merge here.
#[derive(Debug, Default)]
struct Latencies {
    /// The newest [`LATENCY_SAMPLES`] samples.
    ms: VecDeque<f64>,
    /// Samples taken in all (records new to the map that came from peers).
    count: u64,
}

impl Latencies {
    fn push(&mut self, ms: f64) {
        if self.ms.len() == LATENCY_SAMPLES {
            self.ms.pop_front();
        }
        self.ms.push_back(ms);
        self.count += 1;
    }

    /// The `q` quantile of the newest samples, if any was taken.
    fn quantile(&self, q: f64) -> Option<f64> {
        let mut s: Vec<f64> = self.ms.iter().copied().collect();
        s.sort_by(f64::total_cmp);
        let i = ((s.len().checked_sub(1)?) as f64 * q).round() as usize;
        s.get(i).copied()
    }

    /// The daemon's telemetry message.
    fn stats(&self, brain: &Robot, inbox: &crate::InboxCounters) -> DaemonStats {
        let mut refusals: Vec<(String, u64)> = brain
            .refusals()
            .into_iter()
            .map(|(k, n)| (k.to_string(), n))
            .collect();
        for (kind, n) in [
            ("inbox_full", inbox.dropped.load(Ordering::Relaxed)),
            ("too_large", inbox.too_large.load(Ordering::Relaxed)),
        ] {
            if n > 0 {
                refusals.push((kind.into(), n));
            }
        }
        DaemonStats {
            id: brain.id(),
            records: brain.map().len() as u64,
            refused: brain.refused(),
            peer_records: self.count,
            latency_p50_ms: self.quantile(0.5),
            latency_p99_ms: self.quantile(0.99),
            refusals,
        }
    }
}

/// Refusals logged at most [`LOG_BURST`] per kind per [`LOG_PERIOD`].
#[derive(Debug)]
struct RefusalLog {
    /// Start of the current period.
    since: Instant,
    /// Per kind: lines logged and refusals not logged in this period.
    counts: BTreeMap<&'static str, (u64, u64)>,
}

impl RefusalLog {
    fn new() -> Self {
        Self {
            since: Instant::now(),
            counts: BTreeMap::new(),
        }
    }

    /// Logs what the brain refused since the last call (and how many it only counted).
    fn log(&mut self, brain: &mut Robot) {
        let (refusals, unkept) = brain.take_refusals();
        if self.since.elapsed() >= LOG_PERIOD {
            for (kind, (_, quiet)) in &self.counts {
                if *quiet > 0 {
                    tracing::warn!(
                        kind,
                        refused = quiet,
                        period_s = LOG_PERIOD.as_secs(),
                        "more refusals of this kind were not logged"
                    );
                }
            }
            self.counts.clear();
            self.since = Instant::now();
        }
        for r in refusals {
            let c = self.counts.entry(r.kind()).or_default();
            if c.0 < LOG_BURST {
                c.0 += 1;
                tracing::warn!(kind = r.kind(), "refused: {r}");
            } else {
                c.1 += 1;
            }
        }
        if unkept > 0 {
            self.counts.entry("unlogged").or_default().1 += unkept;
        }
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename (never half a file).
fn write_atomic(path: &Path, bytes: &[u8], sync: bool) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut f, bytes)?;
        if sync {
            f.sync_data()?;
        }
    }
    std::fs::rename(&tmp, path)
}

fn zenoh_config(c: &Config) -> Result<zenoh::Config> {
    if let Some(p) = &c.zenoh_config {
        return zenoh::Config::from_file(p)
            .map_err(|e| anyhow!("zenoh config {}: {e}", p.display()));
    }
    crate::peer_config(&c.listen, &c.connect)
}

/// Runs the robot until `shutdown` is cancelled.
pub async fn run(c: Config, shutdown: CancellationToken) -> Result<()> {
    let s = &c.scenario;
    let f = &s.file;
    let start = s
        .robots
        .iter()
        .find(|r| r.id == c.robot)
        .ok_or_else(|| anyhow!("robot {} is not in the scenario", c.robot))?;
    let keys = Keys::new(&c.swarm)?;
    if c.roster.roster.swarm != c.swarm {
        anyhow::bail!(
            "the roster is for swarm `{}`, not `{}`",
            c.roster.roster.swarm,
            c.swarm
        );
    }
    for (name, v) in [
        ("max age", c.max_age_wall_s),
        ("max skew", c.max_skew_wall_s),
    ] {
        anyhow::ensure!(
            v.is_finite() && v > 0.0,
            "{name} must be > 0 wall seconds, got {v}"
        );
    }
    // The brain's clock is simulated time: the wall windows scaled.
    let credentials = Credentials {
        identity: c.identity.clone(),
        roster: c.roster.clone(),
        windows: Windows {
            max_age_s: c.max_age_wall_s * f.time_scale,
            max_skew_s: c.max_skew_wall_s * f.time_scale,
        },
    };
    let mut brain = Robot::new(robot_config(s, c.robot, credentials)?, start.start)
        .map_err(|e| anyhow!("{e}"))?;
    let dir = c.data_dir.join(format!("robot-{}", c.robot));
    let (mut journal, saved, dropped) = Journal::open(&dir)?;
    if dropped > 0 {
        tracing::warn!(bytes = dropped, "cut a torn journal tail");
    }
    let plan_file = dir.join("plan.bin");
    let replay_file = dir.join("replay.bin");
    if let Ok(bytes) = std::fs::read(&replay_file) {
        match decode(&bytes) {
            Ok(state) => brain.restore_replay(state),
            Err(e) => tracing::warn!(%e, "ignored an unreadable replay window file"),
        }
    }
    if let Ok(bytes) = std::fs::read(&plan_file) {
        match decode::<SignedPlan>(&bytes) {
            Ok(p) => match brain.on_plan(crate::clock::sim_now(c.epoch, f.time_scale), &p, false) {
                Ok(_) => tracing::info!(version = p.plan.version, "restored the plan in force"),
                Err(e) => tracing::warn!(%e, "ignored the saved plan"),
            },
            Err(e) => tracing::warn!(%e, "ignored an unreadable plan file"),
        }
    }
    let restored = brain.restore(&saved);
    let position = brain.last_position().unwrap_or(start.start);
    tracing::info!(robot = c.robot, restored, journal = %journal.path().display(), "starting");
    // A restarted robot draws fresh noise: its old streams would repeat the counts it made.
    let mut hw = SimHardware::new(s, c.robot, position, f.seed ^ restored as u64);
    let session = zenoh::open(zenoh_config(&c)?)
        .await
        .map_err(|e| anyhow!("zenoh open: {e}"))?;
    let inbox = crate::InboxCounters::default();
    let (bus, mut rx) = crate::subscribe_all(&session, &keys, INBOX, inbox.clone()).await?;
    let mut refusal_log = RefusalLog::new();
    let mut saved_plan = brain.signed_plan().map(|p| p.plan.version);
    let mut saved_replay = encode(brain.gate().replay_state());
    let snapshots = session
        .declare_queryable(keys.snapshot_query(c.robot))
        .await
        .map_err(|e| anyhow!("queryable: {e}"))?;
    let stats_queries = session
        .declare_queryable(keys.stats_query(c.robot))
        .await
        .map_err(|e| anyhow!("queryable: {e}"))?;
    let token = session
        .liveliness()
        .declare_token(keys.alive(c.robot))
        .await
        .map_err(|e| anyhow!("liveliness: {e}"))?;

    let alive = session
        .liveliness()
        .declare_subscriber(keys.all_alive())
        .await
        .map_err(|e| anyhow!("liveliness subscriber: {e}"))?;
    let dt_sim = f.sensor.integration_s;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt_sim / f.time_scale));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut flush = tokio::time::interval(Duration::from_millis(500));
    let sim_now = |epoch: f64| crate::clock::sim_now(epoch, f.time_scale);
    let mut last_t = sim_now(c.epoch).max(0.0);
    let mut command = DriveCommand::STOP;
    let mut latencies = Latencies::default();
    // After a restart, wait this long (wall) for a peer to say how far our records went.
    let resume_deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let event = tokio::select! {
            _ = shutdown.cancelled() => Event::Shutdown,
            _ = tick.tick() => Event::Tick,
            _ = flush.tick() => Event::Flush,
            Some((k, b)) = rx.recv() => {
                inbox.queued_bytes.fetch_sub(b.len(), Ordering::Relaxed);
                match keys.parse(&k) {
                    Some(key) => Event::Bus(key, b),
                    None => Event::Stranger(k),
                }
            }
            Ok(q) = snapshots.recv_async() => Event::Snapshot(q),
            Ok(q) = stats_queries.recv_async() => Event::Stats(q),
            Ok(sample) = alive.recv_async() => {
                let k = sample.key_expr().as_str();
                match (sample.kind(), keys.parse(k)) {
                    (zenoh::sample::SampleKind::Delete, Some(Key::Alive(id))) => Event::Gone(id),
                    (zenoh::sample::SampleKind::Put, Some(Key::Alive(id))) => Event::Joined(id),
                    _ => Event::Stranger(k.to_string()),
                }
            }
        };
        match event {
            Event::Shutdown => break,
            Event::Joined(id) => {
                if id != c.robot {
                    tracing::info!(robot = id, "peer joined");
                }
            }
            Event::Gone(id) => {
                if id != c.robot {
                    tracing::info!(robot = id, "peer gone (liveliness token dropped)");
                    brain.forget(id);
                }
            }
            Event::Stranger(key) => tracing::debug!(%key, "dropped a sample on an unknown key"),
            Event::Flush => {
                if let Err(e) = journal.flush() {
                    tracing::error!(%e, "journal flush failed");
                }
                let replay = encode(brain.gate().replay_state());
                if replay != saved_replay {
                    match write_atomic(&replay_file, &replay, false) {
                        Ok(()) => saved_replay = replay,
                        Err(e) => tracing::error!(%e, "cannot save the replay windows"),
                    }
                }
            }
            Event::Tick => {
                if brain.resuming() && std::time::Instant::now() > resume_deadline {
                    tracing::warn!(
                        "no peer answered after the restart; continuing from the journal"
                    );
                    brain.end_resume();
                }
                let t = sim_now(c.epoch);
                let dt = t - last_t;
                if dt <= 0.0 {
                    continue;
                }
                let sensed = hw.sense(command, last_t, dt);
                last_t = t;
                let actions = brain.on_tick(t, hw.drive.position(), &sensed.readings);
                command = DriveCommand {
                    velocity: actions.velocity,
                };
                for out in &actions.messages {
                    let rs = out.message().records();
                    if !rs.is_empty() {
                        journal.append(rs)?;
                    }
                }
                publish(&session, &keys, c.robot, actions.messages).await;
            }
            Event::Bus(Key::Command, bytes) => match decode::<SignedPlan>(&bytes) {
                Ok(p) => match brain.on_plan(sim_now(c.epoch), &p, true) {
                    Ok(true) => {
                        tracing::info!(version = p.plan.version, command = ?p.command, "adopted the operator's plan")
                    }
                    Ok(false) => tracing::info!(
                        version = p.plan.version,
                        in_force = brain.plan().version,
                        "ignored an operator plan not newer than the plan in force"
                    ),
                    Err(radsurf_robot::RobotError::Refused(_)) => {}
                    Err(e) => {
                        tracing::warn!(version = p.plan.version, %e, "refused an invalid operator plan")
                    }
                },
                Err(e) => brain.note_refusal(Refused::Undecodable(format!("command: {e}"))),
            },
            Event::Bus(Key::Alive(_) | Key::SnapshotQuery(_) | Key::StatsQuery(_), _) => {}
            Event::Bus(key, bytes) => {
                let sealed = match decode::<Sealed>(&bytes) {
                    Ok(m) => m,
                    Err(e) => {
                        brain.note_refusal(Refused::Undecodable(format!("{key:?}: {e}")));
                        refusal_log.log(&mut brain);
                        continue;
                    }
                };
                let on_key = key.robot().unwrap_or(0);
                if sealed.sender == c.robot && on_key == c.robot {
                    // Our own publication, heard back.
                    continue;
                }
                if on_key != sealed.sender {
                    brain.note_refusal(Refused::WrongKey {
                        key: on_key,
                        sender: sealed.sender,
                    });
                    refusal_log.log(&mut brain);
                    continue;
                }
                // Records not yet held: those the brain then holds are journalled, with how
                // long after their creation they arrived.
                let unheld: Vec<SignedRecord> = sealed
                    .message
                    .records()
                    .iter()
                    .filter(|r| !brain.map().contains((r.record.origin, r.record.seq)))
                    .copied()
                    .collect();
                let now = sim_now(c.epoch);
                let replies = brain.on_message(now, &sealed);
                if !unheld.is_empty() {
                    let new: Vec<SignedRecord> = unheld
                        .into_iter()
                        .filter(|r| brain.map().contains((r.record.origin, r.record.seq)))
                        .collect();
                    if !new.is_empty() {
                        journal.append(&new)?;
                        let wall = unix_now();
                        for r in &new {
                            latencies
                                .push((wall - (c.epoch + r.record.t1 / f.time_scale)) * 1000.0);
                        }
                    }
                }
                publish(&session, &keys, c.robot, replies).await;
            }
            Event::Snapshot(q) => {
                let records: Vec<SignedRecord> = brain.signed_records().collect();
                let key = keys.snapshot_query(c.robot);
                let now = sim_now(c.epoch);
                let mut replies = Vec::new();
                if let Some(p) = brain.signed_plan().cloned() {
                    replies.push(Message::Plan(p));
                }
                replies.extend(
                    records
                        .chunks(MAX_BATCH)
                        .map(|ch| Message::Records(ch.to_vec())),
                );
                for m in replies {
                    let sealed = brain.seal_reply(now, m);
                    if let Err(e) = q.reply(key.clone(), encode(&sealed)).await {
                        tracing::warn!(%e, "snapshot reply failed");
                        break;
                    }
                }
            }
            Event::Stats(q) => {
                let stats = latencies.stats(&brain, &inbox);
                let sealed = brain.seal_reply(sim_now(c.epoch), Message::Stats(stats));
                if let Err(e) = q.reply(keys.stats_query(c.robot), encode(&sealed)).await {
                    tracing::warn!(%e, "stats reply failed");
                }
            }
        }
        refusal_log.log(&mut brain);
        let version = brain.signed_plan().map(|p| p.plan.version);
        if version != saved_plan {
            if let Some(p) = brain.signed_plan() {
                match write_atomic(&plan_file, &encode(p), true) {
                    Ok(()) => saved_plan = version,
                    Err(e) => tracing::error!(%e, "cannot save the plan in force"),
                }
            }
        }
    }
    journal.flush().context("final journal flush")?;
    drop(token);
    drop(bus);
    if tokio::time::timeout(Duration::from_secs(3), session.close())
        .await
        .is_err()
    {
        tracing::warn!("session close timed out");
    }
    let st = latencies.stats(&brain, &inbox);
    let (signed, checked) = brain.signature_counts();
    tracing::info!(
        robot = c.robot,
        signatures_made = signed,
        signatures_checked = checked,
        records = st.records,
        latency_p50_ms = ?st.latency_p50_ms,
        latency_p99_ms = ?st.latency_p99_ms,
        received = st.peer_records,
        "stopped"
    );
    Ok(())
}

async fn publish(session: &zenoh::Session, keys: &Keys, id: u32, messages: Vec<Outgoing>) {
    for out in messages {
        let (key, block) = match (out.message(), out.to) {
            (Message::State(_), _) => (keys.state(id), false),
            // It carries records: never dropped under congestion.
            (Message::Update { .. }, _) => (keys.state(id), true),
            (Message::Records(_), _) => (keys.records(id), true),
            (Message::Request { .. }, _) => (keys.requests(id), true),
            (Message::Plan(_), Destination::Broadcast | Destination::Peer(_)) => {
                (keys.plan(id), true)
            }
            // Stats go out only as query replies.
            (Message::Stats(_), _) => continue,
        };
        let cc = if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        if let Err(e) = session
            .put(key, encode(&out.sealed))
            .congestion_control(cc)
            .await
        {
            tracing::warn!(%e, "publish failed");
        }
    }
}
