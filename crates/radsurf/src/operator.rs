//! The operator's commands against a running swarm (one that `radsurf swarm run` started,
//! found through its state directory): `status`, `watch`, `retask`, `snapshot`.

use crate::scenario_cmd;
use crate::sim_cmd;
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use radsurf_harness::map_config;
use radsurf_map::{locate, LocateConfig, Map, Overlay};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_proto::keys::Keys;
use radsurf_proto::signing::{SignedCommand, SwarmKey};
use radsurf_proto::{decode, encode, Command, Message, State};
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

/// `radsurf retask ...`.
#[derive(Debug, Subcommand)]
pub enum Retask {
    /// Map this convex region instead: `x,y x,y x,y ...`.
    Region {
        /// Vertices.
        #[arg(num_args = 3.., required = true)]
        vertices: Vec<String>,
    },
    /// Weight the information inside this polygon.
    Focus {
        /// Weight inside the polygon.
        #[arg(long)]
        weight: f64,
        /// Vertices `x,y`.
        #[arg(num_args = 3.., required = true)]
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
}

struct Swarm {
    dir: PathBuf,
    keys: Keys,
    endpoints: Vec<String>,
    epoch: f64,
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

fn open(dir: &SwarmDir) -> Result<Swarm> {
    let d = &dir.swarm_dir;
    let keys = Keys::new(read(d, "name")?.trim())?;
    let endpoints = read(d, "endpoints")?.lines().map(str::to_string).collect();
    let epoch: f64 = read(d, "epoch")?.trim().parse().context("epoch file")?;
    Ok(Swarm {
        dir: d.clone(),
        keys,
        endpoints,
        epoch,
    })
}

async fn session(sw: &Swarm) -> Result<zenoh::Session> {
    let z = radsurfd::peer_config("tcp/127.0.0.1:0", &sw.endpoints)?;
    zenoh::open(z).await.map_err(|e| anyhow!("zenoh open: {e}"))
}

/// Collects states for `wait`; returns them with when each was heard.
async fn states(
    s: &zenoh::Session,
    keys: &Keys,
    wait: Duration,
) -> Result<BTreeMap<u32, (State, Instant)>> {
    let sub = s
        .declare_subscriber(keys.all_states())
        .await
        .map_err(|e| anyhow!("subscriber: {e}"))?;
    let mut out = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + wait;
    while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, sub.recv_async()).await {
        if let Ok(Message::State(st)) = decode::<Message>(&sample.payload().to_bytes()) {
            out.insert(st.id, (st, Instant::now()));
        }
    }
    Ok(out)
}

fn table(sts: &BTreeMap<u32, (State, Instant)>) -> String {
    let mut counts: BTreeMap<[u8; 32], usize> = BTreeMap::new();
    for (s, _) in sts.values() {
        *counts.entry(s.digest).or_default() += 1;
    }
    let majority = counts.iter().max_by_key(|(_, n)| **n).map(|(d, _)| *d);
    let mut out = String::from(
        "robot  position          mode       plan  records  at target  digest  heard\n",
    );
    for (s, t) in sts.values() {
        out.push_str(&format!(
            "{:>5}  ({:6.1}, {:6.1})  {:<9}  {:>4}  {:>7}  {:>8.1}%  {:<6}  {:.1} s ago\n",
            s.id,
            s.position[0],
            s.position[1],
            s.mode.name(),
            s.plan_version,
            s.records,
            100.0 * s.fraction_at_target,
            if Some(s.digest) == majority {
                "agrees"
            } else {
                "DIFFERS"
            },
            t.elapsed().as_secs_f64()
        ));
    }
    out
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

/// `radsurf status`.
pub fn status(dir: SwarmDir, json: bool) -> Result<()> {
    let sw = open(&dir)?;
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let sts = states(&s, &sw.keys, Duration::from_millis(2500)).await?;
        if json {
            let v: Vec<serde_json::Value> = sts
                .values()
                .map(|(s, _)| serde_json::json!({"id": s.id, "position": s.position, "mode": s.mode.name(), "plan_version": s.plan_version, "records": s.records, "fraction_at_target": s.fraction_at_target}))
                .collect();
            println!("{}", serde_json::Value::from(v));
        } else if !sts.is_empty() {
            print!("{}", table(&sts));
        }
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
    let clear = std::io::stdout().is_terminal();
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let mut all = BTreeMap::new();
        let mut shown = 0u64;
        while updates.is_none_or(|n| shown < n) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => break,
                r = states(&s, &sw.keys, Duration::from_secs(1)) => {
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
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        if all.is_empty() {
            bail!("no robot heard: is the swarm running?");
        }
        Ok(())
    })
}

fn parse_vertices(v: &[String]) -> Result<Vec<[f64; 2]>> {
    v.iter()
        .map(|p| {
            let (x, y) = p
                .split_once(',')
                .ok_or_else(|| anyhow!("vertex `{p}` is not x,y"))?;
            Ok([
                x.trim().parse().with_context(|| format!("vertex `{p}`"))?,
                y.trim().parse().with_context(|| format!("vertex `{p}`"))?,
            ])
        })
        .collect()
}

/// `radsurf retask ...`: signed, published, and confirmed by the live robots' states.
pub fn retask(dir: SwarmDir, r: Retask) -> Result<()> {
    let command = match r {
        Retask::Region { vertices } => {
            let v = parse_vertices(&vertices)?;
            ConvexPolygon::from_xy(&v).context("region")?;
            Command::SetRegion(v)
        }
        Retask::Focus { weight, vertices } => {
            let v = parse_vertices(&vertices)?;
            ConvexPolygon::from_xy(&v).context("focus polygon")?;
            anyhow::ensure!(weight.is_finite() && weight > 0.0, "--weight must be > 0");
            Command::SetFocus { polygon: v, weight }
        }
        Retask::ClearFocus => Command::ClearFocus,
        Retask::Target { bits } => Command::SetTarget(bits),
        Retask::Pause => Command::Pause,
        Retask::Resume => Command::Resume,
        Retask::Recall => Command::Recall,
        Retask::Release => Command::Release,
    };
    let sw = open(&dir)?;
    let key = SwarmKey::from_hex(&read(&sw.dir, "swarm.key")?)?;
    let scenario = scenario_cmd::load(Some(&sw.dir.join("scenario.toml")))?;
    runtime()?.block_on(async {
        let s = session(&sw).await?;
        let before = states(&s, &sw.keys, Duration::from_millis(2500)).await?;
        if before.is_empty() {
            bail!("no robot heard: is the swarm running?");
        }
        let version = before
            .values()
            .map(|(st, _)| st.plan_version)
            .max()
            .unwrap_or(0)
            + 1;
        let now = sim_now(sw.epoch, scenario.file.time_scale);
        let signed = SignedCommand::sign(&key, rand::random(), now, version, command.clone());
        s.put(sw.keys.command(), encode(&signed))
            .await
            .map_err(|e| anyhow!("publish: {e}"))?;
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut adopted = BTreeMap::new();
        while Instant::now() < deadline && adopted.len() < before.len() {
            for (id, (st, _)) in states(&s, &sw.keys, Duration::from_millis(500)).await? {
                if st.plan_version >= version {
                    adopted.insert(id, st.plan_version);
                }
            }
        }
        let missing: Vec<u32> = before
            .keys()
            .filter(|id| !adopted.contains_key(id))
            .copied()
            .collect();
        println!(
            "{command:?} sent as plan {version}; adopted by robot(s) {:?}{}",
            adopted.keys().collect::<Vec<_>>(),
            if missing.is_empty() {
                String::new()
            } else {
                format!("; not (yet) by {missing:?}")
            }
        );
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        if !missing.is_empty() {
            bail!("robot(s) {missing:?} did not confirm plan {version} within 20 s");
        }
        Ok(())
    })
}

/// `radsurf snapshot --out DIR`: the merged map fetched from a live robot, written out.
pub fn snapshot(dir: SwarmDir, out: PathBuf, joint: bool) -> Result<()> {
    let sw = open(&dir)?;
    let scenario = scenario_cmd::load(Some(&sw.dir.join("scenario.toml")))?;
    let mut map = Map::new(map_config(&scenario)?)?;
    let from = runtime()?.block_on(async {
        let s = session(&sw).await?;
        let live = states(&s, &sw.keys, Duration::from_millis(2500)).await?;
        let mut from = None;
        for id in live.keys() {
            let replies = s
                .get(sw.keys.snapshot_query(*id))
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(Duration::from_secs(10))
                .await
                .map_err(|e| anyhow!("query: {e}"))?;
            let mut got = false;
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    if let Ok(Message::Records(rs)) =
                        decode::<Message>(&sample.payload().to_bytes())
                    {
                        got = true;
                        for w in rs {
                            let _ = map.merge(&radsurf_robot::from_wire(&w));
                        }
                    }
                }
            }
            if got {
                from = Some(*id);
                break;
            }
        }
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
        Ok::<_, anyhow::Error>(from)
    })?;
    let Some(id) = from else {
        bail!("no robot answered the snapshot query")
    };
    let found = locate(&mut map, &LocateConfig::default());
    let overlay = Overlay {
        true_sources: scenario.sources.iter().map(|x| x.position).collect(),
        ..Overlay::default()
    };
    sim_cmd::write_snapshot(&out, &scenario, &mut map, &found, &overlay, &[])?;
    let st = map.stats();
    println!("snapshot of robot {id}'s map: {} records, {:.1}% at target, {} source(s) found; written to {}", st.records, 100.0 * st.fraction_at_target, found.len(), out.display());
    if joint || scenario.file.map.model == radsurf_sim::MapModel::Joint {
        let (snap, _) = sim_cmd::joint_of(&scenario, &map, &found)?;
        sim_cmd::write_joint(&out, &snap, &overlay)?;
        println!(
            "joint map: {:.1}% of the region cleared at {} cps; layers digest {}",
            100.0 * snap.cleared_fraction,
            snap.detection_limit_cps,
            &snap.digest[..16]
        );
    }
    Ok(())
}
