//! End to end: real `radsurfd` processes on loopback, watched by a Zenoh session of the
//! test's own. Every wait is on a condition with a generous bound, never a fixed sleep.

use radsurf_proto::keys::{Key, Keys};
use radsurf_proto::signing::{SignedCommand, SwarmKey};
use radsurf_proto::{decode, encode, Command, Message, Mode, State};
use radsurf_system_tests::{bin, free_port, scenario, unix_now};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The quick scenario's time scale: simulated seconds per wall second.
const TIME_SCALE: f64 = 100.0;

struct Swarm {
    dir: PathBuf,
    swarm: String,
    robots: usize,
    ports: Vec<u16>,
    epoch: f64,
    children: BTreeMap<u32, Child>,
}

impl Swarm {
    fn new(name: &str, robots: usize) -> Self {
        let dir = std::env::temp_dir().join(format!("radsurfd-e2e-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("key"), SwarmKey::from_bytes([9; 32]).to_hex()).unwrap();
        let ports = (0..robots).map(|_| free_port()).collect();
        let mut s = Self {
            dir,
            swarm: format!("e2e{name}{}", std::process::id()),
            robots,
            ports,
            epoch: unix_now() + 1.0,
            children: BTreeMap::new(),
        };
        for id in 1..=robots as u32 {
            s.start(id);
        }
        s
    }

    fn log(&self, id: u32) -> PathBuf {
        self.dir.join(format!("robot-{id}.log"))
    }

    fn start(&mut self, id: u32) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.log(id))
            .unwrap();
        let k = (id - 1) as usize;
        let mut cmd = Proc::new(bin("radsurfd"));
        cmd.args([
            "--robot",
            &id.to_string(),
            "--robots",
            &self.robots.to_string(),
        ]);
        cmd.args(["--scenario", &scenario("quick"), "--swarm", &self.swarm]);
        cmd.args(["--listen", &format!("tcp/127.0.0.1:{}", self.ports[k])]);
        for (j, p) in self.ports.iter().enumerate() {
            if j != k {
                cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
            }
        }
        cmd.arg("--data-dir")
            .arg(&self.dir)
            .arg("--key")
            .arg(self.dir.join("key"));
        cmd.args(["--epoch", &format!("{:.6}", self.epoch)]);
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        self.children.insert(id, child);
    }

    fn kill9(&mut self, id: u32) {
        let mut c = self.children.remove(&id).unwrap();
        c.kill().unwrap();
        c.wait().unwrap();
    }

    fn alive(&mut self, id: u32) -> bool {
        self.children
            .get_mut(&id)
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    fn logs(&self) -> String {
        (1..=self.robots as u32)
            .map(|i| std::fs::read_to_string(self.log(i)).unwrap_or_default())
            .collect()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        for c in self.children.values() {
            let _ = Proc::new("kill")
                .arg("-TERM")
                .arg(c.id().to_string())
                .status();
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        for c in self.children.values_mut() {
            while Instant::now() < deadline && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        std::fs::remove_dir_all(&self.dir).ok();
    }
}

#[derive(Default)]
struct Seen {
    states: BTreeMap<u32, State>,
    published: BTreeMap<u32, BTreeSet<u64>>,
}

struct Observer {
    session: zenoh::Session,
    keys: Keys,
    seen: Arc<Mutex<Seen>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl Observer {
    async fn new(s: &Swarm) -> Self {
        let mut z = zenoh::Config::default();
        z.insert_json5("mode", "\"peer\"").unwrap();
        z.insert_json5(
            "listen/endpoints",
            &format!("[\"tcp/127.0.0.1:{}\"]", free_port()),
        )
        .unwrap();
        let eps: Vec<String> = s
            .ports
            .iter()
            .map(|p| format!("tcp/127.0.0.1:{p}"))
            .collect();
        z.insert_json5("connect/endpoints", &serde_json::to_string(&eps).unwrap())
            .unwrap();
        z.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let session = zenoh::open(z).await.unwrap();
        let keys = Keys::new(&s.swarm).unwrap();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let sink = seen.clone();
        let k2 = keys.clone();
        let sub = session
            .declare_subscriber(keys.everything())
            .callback(move |sample| {
                let key = sample.key_expr().as_str().to_string();
                let Ok(msg) = decode::<Message>(&sample.payload().to_bytes()) else {
                    return;
                };
                let mut g = sink.lock().unwrap();
                match msg {
                    Message::State(st) => {
                        g.states.insert(st.id, st);
                    }
                    Message::Records(rs) => {
                        if let Some(Key::Records(id)) = k2.parse(&key) {
                            for r in rs.iter().filter(|r| r.origin == id) {
                                g.published.entry(id).or_default().insert(r.seq);
                            }
                        }
                    }
                    _ => {}
                }
            })
            .await
            .unwrap();
        Self {
            session,
            keys,
            seen,
            _sub: sub,
        }
    }

    /// Waits until `pred` holds of what was seen, or fails after `bound`.
    async fn wait_for(&self, what: &str, bound: Duration, pred: impl Fn(&Seen) -> bool) {
        let start = Instant::now();
        loop {
            if pred(&self.seen.lock().unwrap()) {
                return;
            }
            if start.elapsed() >= bound {
                let g = self.seen.lock().unwrap();
                let summary: Vec<String> = g
                    .states
                    .values()
                    .map(|s| {
                        format!(
                            "robot {} {:?} records {} digest {:02x}{:02x} plan {} at {:?}",
                            s.id,
                            s.mode,
                            s.records,
                            s.digest[0],
                            s.digest[1],
                            s.plan_version,
                            s.position
                        )
                    })
                    .collect();
                panic!("timed out after {bound:?} waiting for {what}; last states: {summary:?}");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    async fn put(&self, key: String, bytes: Vec<u8>) {
        self.session.put(key, bytes).await.unwrap();
    }
}

fn all_complete_and_agree(ids: &[u32]) -> impl Fn(&Seen) -> bool + '_ {
    move |g: &Seen| {
        let sts: Vec<&State> = ids.iter().filter_map(|i| g.states.get(i)).collect();
        sts.len() == ids.len()
            && sts.iter().all(|s| s.mode == Mode::Complete)
            && sts.windows(2).all(|w| w[0].digest == w[1].digest)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_robots_complete_with_equal_digests_and_shrug_off_garbage() {
    let mut swarm = Swarm::new("four", 4);
    let obs = Observer::new(&swarm).await;
    obs.wait_for("every robot's first state", Duration::from_secs(60), |g| {
        g.states.len() == 4
    })
    .await;
    // Garbage on every key expression, then an unsigned and a replayed command.
    let k = obs.keys.clone();
    for key in [
        k.state(77),
        k.records(77),
        k.requests(77),
        k.plan(77),
        k.command(),
        k.state(1),
        k.records(2),
    ] {
        obs.put(key.clone(), vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3])
            .await;
        obs.put(key, Vec::new()).await;
    }
    let key = SwarmKey::from_bytes([9; 32]);
    let unsigned = SignedCommand {
        mac: [0; 32],
        ..SignedCommand::sign(&key, [1; 16], 0.0, 50, Command::Pause)
    };
    obs.put(k.command(), encode(&unsigned)).await;
    let now = (unix_now() - swarm.epoch) * TIME_SCALE;
    let good = SignedCommand::sign(&key, [2; 16], now, 1, Command::SetTarget(3.0));
    obs.put(k.command(), encode(&good)).await;
    obs.wait_for("the signed command adopted", Duration::from_secs(30), |g| {
        (1..=4).all(|i| g.states.get(&i).is_some_and(|s| s.plan_version == 1))
    })
    .await;
    obs.put(k.command(), encode(&good)).await;
    obs.wait_for(
        "four robots complete with equal digests",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2, 3, 4]),
    )
    .await;
    for id in 1..=4 {
        assert!(swarm.alive(id), "robot {id} died");
    }
    // Every refusal was logged, and nobody adopted the unsigned pause (plan 50).
    let logs = swarm.logs();
    assert!(
        logs.contains("dropped an undecodable message"),
        "no warning for garbage"
    );
    assert!(
        logs.contains("refused a command") && logs.contains("bad signature"),
        "no warning for the unsigned command"
    );
    assert!(
        logs.contains("replayed command"),
        "no warning for the replay"
    );
    assert!(!logs.contains("panicked"));
    assert!(obs
        .seen
        .lock()
        .unwrap()
        .states
        .values()
        .all(|s| s.plan_version == 1));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_robot_loses_nothing_and_catches_up_after_restart() {
    let mut swarm = Swarm::new("kill", 3);
    let obs = Observer::new(&swarm).await;
    obs.wait_for(
        "robot 2 to publish 40 records",
        Duration::from_secs(90),
        |g| g.published.get(&2).is_some_and(|s| s.len() >= 40),
    )
    .await;
    swarm.kill9(2);
    // Its neighbours notice through liveliness (the token vanishes with the process).
    let start = Instant::now();
    while !std::fs::read_to_string(swarm.log(1))
        .unwrap_or_default()
        .contains("peer gone")
    {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "robot 1 never noticed robot 2's death"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let before: BTreeSet<u64> = obs
        .seen
        .lock()
        .unwrap()
        .published
        .get(&2)
        .cloned()
        .unwrap_or_default();
    // The others finish the mission without it.
    obs.wait_for(
        "robots 1 and 3 complete with equal digests",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 3]),
    )
    .await;
    // Every record robot 2 published before the kill is in robot 1's map.
    // Every batch is a reply on the same key: no consolidation, or only the last one stays.
    let replies = obs
        .session
        .get(obs.keys.snapshot_query(1))
        .consolidation(zenoh::query::ConsolidationMode::None)
        .await
        .unwrap();
    let mut held = BTreeSet::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Ok(Message::Records(rs)) = decode::<Message>(&sample.payload().to_bytes()) {
                held.extend(rs.iter().filter(|r| r.origin == 2).map(|r| r.seq));
            }
        }
    }
    let lost: Vec<&u64> = before.difference(&held).collect();
    assert!(lost.is_empty(), "records of robot 2 lost: {lost:?}");
    // Restarted from its journal and its peers, robot 2 reaches the others' digest.
    swarm.start(2);
    obs.wait_for(
        "the restarted robot to agree",
        Duration::from_secs(90),
        |g| {
            let d: Vec<_> = [1u32, 2, 3]
                .iter()
                .filter_map(|i| g.states.get(i))
                .map(|s| s.digest)
                .collect();
            d.len() == 3
                && d.windows(2).all(|w| w[0] == w[1])
                && g.states[&2].records as usize >= before.len()
        },
    )
    .await;
    assert!(
        std::fs::read_to_string(swarm.log(2))
            .unwrap()
            .contains("restored"),
        "restart not logged"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_region_retask_reaches_every_robot_even_one_that_was_down() {
    let mut swarm = Swarm::new("retask", 3);
    let obs = Observer::new(&swarm).await;
    obs.wait_for(
        "robot 3 to publish 20 records",
        Duration::from_secs(90),
        |g| g.published.get(&3).is_some_and(|s| s.len() >= 20),
    )
    .await;
    swarm.kill9(3);
    let key = SwarmKey::from_bytes([9; 32]);
    let now = (unix_now() - swarm.epoch) * TIME_SCALE;
    let left_half = vec![[0.0, 0.0], [20.0, 0.0], [20.0, 40.0], [0.0, 40.0]];
    let cmd = SignedCommand::sign(&key, [5; 16], now, 7, Command::SetRegion(left_half));
    obs.put(obs.keys.command(), encode(&cmd)).await;
    obs.wait_for("robots 1 and 2 on plan 7", Duration::from_secs(30), |g| {
        [1u32, 2]
            .iter()
            .all(|i| g.states.get(i).is_some_and(|s| s.plan_version == 7))
    })
    .await;
    // Robot 3 was down when the command went out; it hears the plan from its peers.
    swarm.start(3);
    obs.wait_for("robot 3 on plan 7", Duration::from_secs(60), |g| {
        g.states.get(&3).is_some_and(|s| s.plan_version == 7)
    })
    .await;
    obs.wait_for(
        "the new region mapped, all agreeing",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2, 3]),
    )
    .await;
    let g = obs.seen.lock().unwrap();
    for s in g.states.values() {
        assert!(
            s.position[0] <= 20.0 + 1e-6,
            "robot {} outside the new region at {:?}",
            s.id,
            s.position
        );
    }
}
