//! A local swarm of real `radsurfd` processes for the system tests, enrolled with the test's
//! own keys, and an observer session of the test's own that holds no key.

use crate::{bin, free_port, scenario, unix_now};
use radsurf_proto::keys::{Key, Keys};
use radsurf_proto::trust::{plan_version, Gate, Identity, Roster, SignedRoster, Windows};
use radsurf_proto::{
    decode, Command, Message, Mode, Plan, Sealed, SignedPlan, SignedRecord, State,
};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The quick scenario's time scale: simulated seconds per wall second.
pub const TIME_SCALE: f64 = 100.0;

/// Robot `id`'s key pair in the system tests (the operator is id 0).
pub fn identity(id: u32) -> Identity {
    let mut seed = [0x5a; 32];
    seed[..4].copy_from_slice(&id.to_le_bytes());
    Identity::from_seed(seed)
}

/// The operator's key pair in the system tests.
pub fn operator() -> Identity {
    identity(0)
}

/// Daemons of the quick scenario on loopback, enrolled with the test's keys, in a scratch
/// directory; stopped (SIGTERM, then SIGKILL) and removed when dropped.
#[derive(Debug)]
pub struct Swarm {
    /// The data directory (keys, roster, journals, logs).
    pub dir: PathBuf,
    /// The swarm's name.
    pub swarm: String,
    /// How many robots.
    pub robots: usize,
    /// Each robot's listening port (robot `i` on `ports[i - 1]`).
    pub ports: Vec<u16>,
    /// The shared epoch of simulated time.
    pub epoch: f64,
    /// The running daemons.
    pub children: BTreeMap<u32, Child>,
    /// Extra arguments of every daemon.
    pub extra: Vec<String>,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
}

impl Swarm {
    /// Starts `robots` daemons of swarm `e2e<name><pid>`.
    pub fn new(name: &str, robots: usize) -> Self {
        Self::with_args(name, robots, &[])
    }

    /// As [`Swarm::new`], with extra arguments for every daemon.
    pub fn with_args(name: &str, robots: usize, extra: &[&str]) -> Self {
        Self::build(name, robots, &[], extra, TIME_SCALE)
    }

    /// As [`Swarm::create`], then every daemon started.
    pub fn build(
        name: &str,
        robots: usize,
        rogues: &[u32],
        extra: &[&str],
        time_scale: f64,
    ) -> Self {
        Self::create(name, robots, rogues, extra, time_scale).start_all()
    }

    /// As [`Swarm::with_args`], with roster members `rogues` beyond the robots that run no
    /// daemon: their keys are the test's (a compromised robot). The directory also holds
    /// what the operator's tools read (`name`, `endpoints`, `epoch`, `scenario.toml`), so
    /// that `radsurf status --swarm-dir <dir>` works against it.
    /// The quick scenario runs at `time_scale`. Nothing is started yet (see
    /// [`Swarm::start_all`]); a robot whose `zenoh-<id>.json5` is in the directory when it
    /// starts is given it as its Zenoh configuration.
    pub fn create(
        name: &str,
        robots: usize,
        rogues: &[u32],
        extra: &[&str],
        time_scale: f64,
    ) -> Self {
        let dir = std::env::temp_dir().join(format!("radsurfd-e2e-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        let swarm = format!("e2e{name}{}", std::process::id());
        let roster = Roster {
            swarm: swarm.clone(),
            operator: operator().public(),
            robots: (1..=robots as u32)
                .chain(rogues.iter().copied())
                .map(|i| (i, identity(i).public()))
                .collect(),
        }
        .sign(&operator())
        .unwrap();
        std::fs::write(dir.join("roster.toml"), roster.to_toml()).unwrap();
        for i in 1..=robots as u32 {
            std::fs::write(dir.join(format!("robot-{i}.key")), identity(i).to_hex()).unwrap();
        }
        let ports = (0..robots).map(|_| free_port()).collect();
        let s = Self {
            dir,
            swarm,
            robots,
            ports,
            epoch: unix_now() + 1.0,
            children: BTreeMap::new(),
            extra: extra.iter().map(|x| x.to_string()).collect(),
            time_scale,
        };
        let eps: Vec<String> = s
            .ports
            .iter()
            .map(|p| format!("tcp/127.0.0.1:{p}"))
            .collect();
        std::fs::write(s.dir.join("name"), &s.swarm).unwrap();
        std::fs::write(s.dir.join("endpoints"), eps.join("\n")).unwrap();
        std::fs::write(s.dir.join("epoch"), format!("{:.6}", s.epoch)).unwrap();
        let quick = std::fs::read_to_string(scenario("quick")).unwrap();
        let line = quick
            .lines()
            .find(|l| l.starts_with("time_scale"))
            .expect("quick.toml sets time_scale");
        let text = quick.replacen(line, &format!("time_scale = {time_scale:?}"), 1);
        std::fs::write(s.dir.join("scenario.toml"), text).unwrap();
        s
    }

    /// Starts every robot's daemon.
    pub fn start_all(mut self) -> Self {
        for id in 1..=self.robots as u32 {
            self.start(id);
        }
        self
    }

    /// Resident memory of robot `id`'s process, MB (0 when unknown).
    pub fn rss_mb(&self, id: u32) -> f64 {
        let Some(c) = self.children.get(&id) else {
            return 0.0;
        };
        std::fs::read_to_string(format!("/proc/{}/status", c.id()))
            .unwrap_or_default()
            .lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|x| x.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    }

    /// Simulated seconds now.
    pub fn now(&self) -> f64 {
        (unix_now() - self.epoch) * self.time_scale
    }

    /// The operator's plan made of `base` by `command`, issued now.
    pub fn plan(&self, base: &Plan, command: Command) -> SignedPlan {
        let mut p = base.apply(&command);
        p.version = plan_version(self.now(), base.version);
        SignedPlan::sign(p, command, &self.swarm, &operator())
    }

    /// The scenario's initial plan (version 0).
    pub fn initial_plan(&self) -> Plan {
        Plan {
            version: 0,
            region: vec![[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]],
            focus: None,
            target_bits: 3.0,
            paused: false,
            recalled: false,
            persistent: false,
        }
    }

    /// Robot `id`'s log file.
    pub fn log(&self, id: u32) -> PathBuf {
        self.dir.join(format!("robot-{id}.log"))
    }

    /// Starts (or restarts) robot `id`.
    pub fn start(&mut self, id: u32) {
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
        let sc = self.dir.join("scenario.toml").display().to_string();
        cmd.args(["--scenario", &sc, "--swarm", &self.swarm]);
        cmd.args(["--listen", &format!("tcp/127.0.0.1:{}", self.ports[k])]);
        for (j, p) in self.ports.iter().enumerate() {
            if j != k {
                cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
            }
        }
        cmd.arg("--data-dir")
            .arg(&self.dir)
            .arg("--identity")
            .arg(self.dir.join(format!("robot-{id}.key")))
            .arg("--roster")
            .arg(self.dir.join("roster.toml"));
        cmd.args(&self.extra);
        let z = self.dir.join(format!("zenoh-{id}.json5"));
        if z.exists() {
            cmd.arg("--zenoh-config").arg(z);
        }
        cmd.args(["--epoch", &format!("{:.6}", self.epoch)]);
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        self.children.insert(id, child);
    }

    /// Kills robot `id` with SIGKILL.
    pub fn kill9(&mut self, id: u32) {
        let mut c = self.children.remove(&id).unwrap();
        c.kill().unwrap();
        c.wait().unwrap();
    }

    /// Whether robot `id`'s process runs.
    pub fn alive(&mut self, id: u32) -> bool {
        self.children
            .get_mut(&id)
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// Every robot's log, concatenated.
    pub fn logs(&self) -> String {
        (1..=self.robots as u32)
            .map(|i| std::fs::read_to_string(self.log(i)).unwrap_or_default())
            .collect()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        if std::thread::panicking() {
            // A failed test shows what each daemon said last: the scratch directory with
            // the logs goes below.
            for i in 1..=self.robots as u32 {
                let log = std::fs::read_to_string(self.log(i)).unwrap_or_default();
                let lines: Vec<&str> = log.lines().collect();
                let tail = &lines[lines.len().saturating_sub(25)..];
                eprintln!("--- robot {i}'s log, last {} lines ---", tail.len());
                for l in tail {
                    eprintln!("{l}");
                }
            }
        }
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

/// What the observer saw.
#[derive(Debug, Default)]
pub struct Seen {
    /// Each robot's last state.
    pub states: BTreeMap<u32, State>,
    /// Sequence numbers each robot published of its own records.
    pub published: BTreeMap<u32, BTreeSet<u64>>,
    /// Every sealed message heard, as published (for replays), most recent last, at most
    /// 2000.
    pub heard: Vec<(String, Vec<u8>)>,
    /// Records heard (origin, seq) -> the signed record, for forging modified copies.
    pub records: BTreeMap<(u32, u64), SignedRecord>,
}

/// A Zenoh session of the test's own, connected to every daemon, holding no key: it reads
/// what the robots publish (decoded from the published types) and can publish anything.
#[derive(Debug)]
pub struct Observer {
    /// Its session.
    pub session: zenoh::Session,
    /// The swarm's keys.
    pub keys: Keys,
    /// What it saw.
    pub seen: Arc<Mutex<Seen>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl Observer {
    /// Connects to every daemon of `s` and subscribes to everything of the swarm.
    pub async fn new(s: &Swarm) -> Self {
        Self::with_config(s, Self::loopback(s)).await
    }

    /// The observer's plain loopback configuration.
    fn loopback(s: &Swarm) -> zenoh::Config {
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
        z
    }

    /// Connects with Zenoh configuration `z` and subscribes to everything of the swarm.
    pub async fn with_config(s: &Swarm, z: zenoh::Config) -> Self {
        let session = zenoh::open(z).await.unwrap();
        let keys = Keys::new(&s.swarm).unwrap();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let sink = seen.clone();
        let k2 = keys.clone();
        // The observer believes only what verifies, as the robots do (so that the test's own
        // forgeries, which it hears too, do not count as what the robots said).
        let roster =
            SignedRoster::from_toml(&std::fs::read_to_string(s.dir.join("roster.toml")).unwrap())
                .unwrap();
        let gate = Mutex::new(
            Gate::new(
                roster,
                Windows {
                    max_age_s: 1e9,
                    max_skew_s: 1e9,
                },
            )
            .unwrap(),
        );
        let sub = session
            .declare_subscriber(keys.everything())
            .callback(move |sample| {
                let key = sample.key_expr().as_str().to_string();
                let bytes = sample.payload().to_bytes().into_owned();
                let Ok(sealed) = decode::<Sealed>(&bytes) else {
                    return;
                };
                let Some(on) = k2.parse(&key).and_then(Key::robot) else {
                    return;
                };
                let mut gate = gate.lock().unwrap();
                if on != sealed.sender || gate.open(&sealed, 0.0).is_err() {
                    return;
                }
                let mut g = sink.lock().unwrap();
                if g.heard.len() >= 2000 {
                    g.heard.remove(0);
                }
                g.heard.push((key.clone(), bytes));
                if let Some(st) = sealed.message.state() {
                    if st.id == sealed.sender {
                        g.states.insert(st.id, st.clone());
                    }
                }
                // Records come in batches on the records key and with the state in updates.
                let rs: Vec<SignedRecord> = sealed
                    .message
                    .records()
                    .iter()
                    .filter(|r| gate.check_record(r).is_ok())
                    .copied()
                    .collect();
                for r in &rs {
                    g.records.insert((r.record.origin, r.record.seq), *r);
                }
                if let Some(Key::Records(id) | Key::State(id)) = k2.parse(&key) {
                    for r in rs.iter().filter(|r| r.record.origin == id) {
                        g.published.entry(id).or_default().insert(r.record.seq);
                    }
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
    pub async fn wait_for(&self, what: &str, bound: Duration, pred: impl Fn(&Seen) -> bool) {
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
                // Released before the panic, so the subscriber's callback does not find the
                // lock poisoned and panic too.
                drop(g);
                panic!("timed out after {bound:?} waiting for {what}; last states: {summary:?}");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Robot `id`'s telemetry from its stats queryable, as the robot sealed it (`None` when
    /// it does not answer within 5 s).
    pub async fn stats(&self, id: u32) -> Option<radsurf_proto::DaemonStats> {
        let replies = self
            .session
            .get(self.keys.stats_query(id))
            .timeout(Duration::from_secs(5))
            .await
            .ok()?;
        let mut out = None;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                if let Ok(Sealed {
                    message: Message::Stats(st),
                    ..
                }) = decode::<Sealed>(&sample.payload().to_bytes())
                {
                    out = Some(st);
                }
            }
        }
        out
    }

    /// Robot `id`'s refusals by kind (empty when it does not answer).
    pub async fn refusals(&self, id: u32) -> BTreeMap<String, u64> {
        self.stats(id)
            .await
            .map(|st| st.refusals.into_iter().collect())
            .unwrap_or_default()
    }

    /// Publishes `bytes` on `key`.
    pub async fn put(&self, key: String, bytes: Vec<u8>) {
        self.session.put(key, bytes).await.unwrap();
    }
}

/// Whether robots `ids` are all complete with equal digests.
pub fn all_complete_and_agree(ids: &[u32]) -> impl Fn(&Seen) -> bool + '_ {
    move |g: &Seen| {
        let sts: Vec<&State> = ids.iter().filter_map(|i| g.states.get(i)).collect();
        sts.len() == ids.len()
            && sts.iter().all(|s| s.mode == Mode::Complete)
            && sts.windows(2).all(|w| w[0].digest == w[1].digest)
    }
}
