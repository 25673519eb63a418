//! The daemon's one loop over a closed set of events: a tick of simulated time, a peer
//! joining or gone, a sample from the bus, a snapshot or stats query, a journal flush,
//! shutdown.

use crate::clock::unix_now;
use crate::journal::Journal;
use anyhow::{anyhow, Context, Result};
use radsurf_harness::{robot_config, SimHardware};
use radsurf_proto::keys::{Key, Keys};
use radsurf_proto::signing::{SignedCommand, SwarmKey, Verifier};
use radsurf_proto::{decode, encode, DaemonStats, Message, WireRecord, MAX_BATCH};
use radsurf_robot::{Destination, Outgoing, Robot};
use radsurf_sim::{DriveBase, DriveCommand, Scenario};
use std::path::PathBuf;
use std::time::Duration;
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
    /// The swarm key, if commands are to be accepted.
    pub key: Option<SwarmKey>,
    /// Shared epoch of simulated time, Unix seconds.
    pub epoch: f64,
}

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
    /// Every sample so far, unsorted.
    ms: Vec<f64>,
}

impl Latencies {
    /// The `q` quantile, if any sample was taken.
    fn quantile(&self, q: f64) -> Option<f64> {
        let mut s = self.ms.clone();
        s.sort_by(f64::total_cmp);
        let i = ((s.len().checked_sub(1)?) as f64 * q).round() as usize;
        s.get(i).copied()
    }

    /// The daemon's telemetry message.
    fn stats(&self, brain: &Robot) -> DaemonStats {
        DaemonStats {
            id: brain.id(),
            records: brain.map().len() as u64,
            refused: brain.refused(),
            peer_records: self.ms.len() as u64,
            latency_p50_ms: self.quantile(0.5),
            latency_p99_ms: self.quantile(0.99),
        }
    }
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
    let mut brain =
        Robot::new(robot_config(s, c.robot)?, start.start).map_err(|e| anyhow!("{e}"))?;
    let (mut journal, saved, dropped) =
        Journal::open(&c.data_dir.join(format!("robot-{}", c.robot)))?;
    if dropped > 0 {
        tracing::warn!(bytes = dropped, "cut a torn journal tail");
    }
    let restored = brain.restore(&saved);
    let position = brain.last_position().unwrap_or(start.start);
    tracing::info!(robot = c.robot, restored, journal = %journal.path().display(), "starting");
    // A restarted robot draws fresh noise: its old streams would repeat the counts it made.
    let mut hw = SimHardware::new(s, c.robot, position, f.seed ^ restored as u64);
    let mut verifier = c.key.clone().map(|k| Verifier::new(k, 300.0, 30.0));

    let session = zenoh::open(zenoh_config(&c)?)
        .await
        .map_err(|e| anyhow!("zenoh open: {e}"))?;
    let (bus, mut rx) = crate::subscribe_all(&session, &keys).await?;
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
            Some((k, b)) = rx.recv() => match keys.parse(&k) {
                Some(key) => Event::Bus(key, b),
                None => Event::Stranger(k),
            },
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
                    if let Message::Records(rs) = &out.message {
                        journal.append(rs)?;
                    }
                }
                publish(&session, &keys, c.robot, actions.messages).await;
            }
            Event::Bus(Key::Command, bytes) => {
                handle_command(&mut brain, verifier.as_mut(), &bytes, sim_now(c.epoch));
            }
            Event::Bus(Key::Alive(_) | Key::SnapshotQuery(_) | Key::StatsQuery(_), _) => {}
            Event::Bus(key, _) if key.robot() == Some(c.robot) => {}
            Event::Bus(key, bytes) => {
                let msg = match decode::<Message>(&bytes) {
                    Ok(m) => m,
                    Err(e) => {
                        tracing::warn!(?key, %e, "dropped an undecodable message");
                        continue;
                    }
                };
                let before = brain.map().len();
                // Records new to this map: how long after their creation they arrived.
                let fresh: Vec<f64> = match &msg {
                    Message::Records(rs) => rs
                        .iter()
                        .filter(|r| !brain.map().contains((r.origin, r.seq)))
                        .map(|r| r.t1)
                        .collect(),
                    _ => Vec::new(),
                };
                let replies = brain.on_message(sim_now(c.epoch), &msg);
                if let Message::Records(rs) = &msg {
                    if brain.map().len() > before {
                        journal.append(rs)?;
                        let now = unix_now();
                        latencies.ms.extend(
                            fresh
                                .iter()
                                .map(|t1| (now - (c.epoch + t1 / f.time_scale)) * 1000.0),
                        );
                    }
                }
                publish(&session, &keys, c.robot, replies).await;
            }
            Event::Snapshot(q) => {
                let records: Vec<WireRecord> =
                    brain.map().records().map(radsurf_robot::to_wire).collect();
                let key = keys.snapshot_query(c.robot);
                for chunk in records.chunks(MAX_BATCH) {
                    if let Err(e) = q
                        .reply(key.clone(), encode(&Message::Records(chunk.to_vec())))
                        .await
                    {
                        tracing::warn!(%e, "snapshot reply failed");
                        break;
                    }
                }
            }
            Event::Stats(q) => {
                let reply = encode(&latencies.stats(&brain));
                if let Err(e) = q.reply(keys.stats_query(c.robot), reply).await {
                    tracing::warn!(%e, "stats reply failed");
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
    let st = latencies.stats(&brain);
    tracing::info!(
        robot = c.robot,
        records = st.records,
        latency_p50_ms = ?st.latency_p50_ms,
        latency_p99_ms = ?st.latency_p99_ms,
        received = st.peer_records,
        "stopped"
    );
    Ok(())
}

fn handle_command(brain: &mut Robot, verifier: Option<&mut Verifier>, bytes: &[u8], now: f64) {
    let Some(v) = verifier else {
        tracing::warn!("refused a command: this robot has no swarm key");
        return;
    };
    let cmd = match decode::<SignedCommand>(bytes) {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(%e, "refused an undecodable command");
            return;
        }
    };
    if let Err(e) = v.verify(&cmd, now) {
        tracing::warn!(%e, "refused a command");
        return;
    }
    match brain.on_command(cmd.plan_version, &cmd.command) {
        Ok(true) => {
            tracing::info!(version = cmd.plan_version, command = ?cmd.command, "adopted a new plan")
        }
        Ok(false) => tracing::info!(
            version = cmd.plan_version,
            "ignored a command older than the plan in force"
        ),
        Err(e) => tracing::warn!(%e, "refused an invalid command"),
    }
}

async fn publish(session: &zenoh::Session, keys: &Keys, id: u32, messages: Vec<Outgoing>) {
    for out in messages {
        let (key, block) = match (&out.message, out.to) {
            (Message::State(_), _) => (keys.state(id), false),
            (Message::Records(_), _) => (keys.records(id), true),
            (Message::Request { .. }, _) => (keys.requests(id), true),
            (Message::Plan(_), Destination::Broadcast | Destination::Peer(_)) => {
                (keys.plan(id), true)
            }
        };
        let cc = if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        if let Err(e) = session
            .put(key, encode(&out.message))
            .congestion_control(cc)
            .await
        {
            tracing::warn!(%e, "publish failed");
        }
    }
}
