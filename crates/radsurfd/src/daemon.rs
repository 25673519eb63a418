//! The daemon's one loop over a closed set of events: a tick of simulated time, a sample
//! from the bus, a snapshot query, a journal flush, shutdown.

use crate::journal::Journal;
use anyhow::{anyhow, Context, Result};
use radsurf_proto::keys::Keys;
use radsurf_proto::signing::{SignedCommand, SwarmKey, Verifier};
use radsurf_proto::{decode, encode, Message, WireRecord, MAX_BATCH};
use radsurf_robot::{Destination, Outgoing, Reading, Robot};
use radsurf_sim::{Detector, DriveBase, DriveCommand, Scenario, SimDetector, SimDrive};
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

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

enum Event {
    Tick,
    Gone(u32),
    Bus(String, Vec<u8>),
    Snapshot(zenoh::query::Query),
    Flush,
    Shutdown,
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
        Robot::new(crate::robot_config(s, c.robot), start.start).map_err(|e| anyhow!("{e}"))?;
    let (mut journal, saved, dropped) =
        Journal::open(&c.data_dir.join(format!("robot-{}", c.robot)))?;
    if dropped > 0 {
        tracing::warn!(bytes = dropped, "cut a torn journal tail");
    }
    let restored = brain.restore(&saved);
    let position = brain.last_position().unwrap_or(start.start);
    tracing::info!(robot = c.robot, restored, journal = %journal.path().display(), "starting");
    let cal = s.calibration();
    let limits = s.drive_limits();
    let mut drive = SimDrive::new(
        position,
        limits,
        s.region.clone(),
        f.seed ^ restored as u64,
        c.robot,
    );
    let mut detector = SimDetector::new(s.world(), cal, f.seed ^ restored as u64, c.robot);
    let mut verifier = c.key.clone().map(|k| Verifier::new(k, 300.0, 30.0));

    let session = zenoh::open(zenoh_config(&c)?)
        .await
        .map_err(|e| anyhow!("zenoh open: {e}"))?;
    let (bus, mut rx) = crate::subscribe_all(&session, &keys).await?;
    let snapshots = session
        .declare_queryable(keys.snapshot_query(c.robot))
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
    let sim_now = |epoch: f64| (unix_now() - epoch) * f.time_scale;
    let mut last_t = sim_now(c.epoch).max(0.0);
    let mut command = DriveCommand::STOP;
    // Wall milliseconds from a peer's record's creation to its merge here.
    let mut latencies: Vec<f64> = Vec::new();
    let own_prefix = format!("{}/", keys.everything().trim_end_matches("/**"));
    // After a restart, wait this long (wall) for a peer to say how far our records went.
    let resume_deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let event = tokio::select! {
            _ = shutdown.cancelled() => Event::Shutdown,
            _ = tick.tick() => Event::Tick,
            _ = flush.tick() => Event::Flush,
            Some((k, b)) = rx.recv() => Event::Bus(k, b),
            Ok(q) = snapshots.recv_async() => Event::Snapshot(q),
            Ok(sample) = alive.recv_async() => match (sample.kind(), keys.id_of(sample.key_expr().as_str())) {
                (zenoh::sample::SampleKind::Delete, Some(id)) => Event::Gone(id),
                _ => Event::Flush,
            },
        };
        match event {
            Event::Shutdown => break,
            Event::Gone(id) => {
                if id != c.robot {
                    tracing::info!(robot = id, "peer gone (liveliness token dropped)");
                    brain.forget(id);
                }
            }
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
                let motion = drive.step(command, last_t, dt);
                last_t = t;
                let mut readings = Vec::new();
                for (rep, act) in motion.reported.iter().zip(&motion.actual) {
                    if rep.duration() > 0.0 {
                        let rd = detector.integrate(*rep, *act);
                        readings.push(Reading {
                            t0: rep.t0,
                            t1: rep.t1,
                            p0: rep.p0,
                            p1: rep.p1,
                            counts: rd.counts,
                        });
                    }
                }
                let actions = brain.on_tick(t, drive.position(), &readings);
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
            Event::Bus(key, bytes) => {
                let Some(rest) = key.strip_prefix(&own_prefix) else {
                    continue;
                };
                if rest == "command" {
                    handle_command(&mut brain, verifier.as_mut(), &bytes, sim_now(c.epoch));
                    continue;
                }
                if keys.id_of(&key) == Some(c.robot)
                    || rest.starts_with("alive/")
                    || rest.starts_with("query/")
                {
                    continue;
                }
                let msg = match decode::<Message>(&bytes) {
                    Ok(m) => m,
                    Err(e) => {
                        tracing::warn!(%key, %e, "dropped an undecodable message");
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
                        latencies.extend(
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
    latencies.sort_by(f64::total_cmp);
    let pct = |q: f64| {
        latencies
            .get(((latencies.len().max(1) - 1) as f64 * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    tracing::info!(
        robot = c.robot,
        records = brain.map().len(),
        latency_p50_ms = pct(0.5),
        latency_p99_ms = pct(0.99),
        received = latencies.len(),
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
