//! `radsurf swarm run`: one `radsurfd` process per robot on this machine, over loopback Zenoh
//! (ports of its own choosing, no multicast), watched by an observer session until the
//! mission completes; then the daemons are stopped and the merged map is written.

use crate::listen::Listener;
use crate::sim_cmd::{self, prepare};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use radsurf_harness::map_config;
use radsurf_map::{score, Map, Overlay};
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::Point;
use radsurf_proto::keys::Keys;
use radsurf_proto::trust::SignedRoster;
use radsurf_proto::{DaemonStats, Message, Mode, State};
use radsurf_robot::from_wire;
use radsurf_sim::{Scenario, Strategy};
use radsurfd::clock::{sim_now, unix_now};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Arguments of `radsurf swarm run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (default: the embedded one).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Number of robots (default: the scenario's).
    #[arg(long)]
    robots: Option<usize>,
    /// Strategy, replacing the scenario's.
    #[arg(long)]
    strategy: Option<Strategy>,
    /// Simulated seconds per wall second, replacing the scenario's.
    #[arg(long)]
    time_scale: Option<f64>,
    /// Where the daemons' data, logs and the final map go.
    #[arg(long, default_value = "out/swarm")]
    out: PathBuf,
    /// Swarm name.
    #[arg(long, default_value = "local")]
    swarm: String,
    /// Print one JSON object at the end.
    #[arg(long)]
    json: bool,
    /// Also solve the joint (model-driven) map of every record at the end and write its
    /// layers beside the per-cell map's. Implied by `--model joint`.
    #[arg(long)]
    joint: bool,
    /// The map the robots build and steer by, replacing the scenario's `[map] model`: cell
    /// or joint.
    #[arg(long)]
    model: Option<radsurf_sim::MapModel>,
    /// Also start `radsurf dashboard` on this address (127.0.0.1:8080 if none is given) and
    /// print it; `swarm down` (after `up`) or the end of the run stops it.
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    dashboard: Option<std::net::SocketAddr>,
}

/// The dashboard's pid file in a swarm's state directory.
const DASHBOARD_PID: &str = "dashboard.pid";

/// Starts `radsurf dashboard` for the swarm in `dir` on `addr` as a child process (its
/// output in `dir/dashboard.log`), and waits until it accepts connections: an error, with
/// its log, if it exits first or does not listen within 30 s.
fn start_dashboard(dir: &std::path::Path, addr: std::net::SocketAddr) -> Result<Child> {
    let log_path = dir.join("dashboard.log");
    // A token left by an earlier dashboard is not this one's.
    let _ = std::fs::remove_file(dir.join(crate::dashboard::TOKEN_FILE));
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut child = Command::new(std::env::current_exe()?)
        .arg("dashboard")
        .arg("--swarm-dir")
        .arg(dir)
        .arg("--listen")
        .arg(addr.to_string())
        .arg("--token-file")
        .arg(dir.join(crate::dashboard::TOKEN_FILE))
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("cannot start radsurf dashboard")?;
    std::fs::write(dir.join(DASHBOARD_PID), child.id().to_string())?;
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait()? {
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            bail!("the dashboard exited ({status}) before serving:\n{text}");
        }
        if std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return Ok(child);
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "the dashboard did not listen on {addr} within 30 s; see {}",
                log_path.display()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Where the dashboard of the swarm in `dir` serves on `addr`: with the token it keeps there
/// (commands need it), and without (read-only).
fn dashboard_url(dir: &std::path::Path, addr: std::net::SocketAddr) -> String {
    match std::fs::read_to_string(dir.join(crate::dashboard::TOKEN_FILE)) {
        Ok(token) => format!(
            "http://{addr}/?token={} (read-only without the token: http://{addr}/)",
            token.trim()
        ),
        Err(_) => format!("http://{addr}/ (read-only: no operator key)"),
    }
}

/// A child process killed and reaped when dropped, and files of its removed then (its pid
/// file, its token).
struct KillOnDrop(Child, Vec<PathBuf>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
        for f in &self.1 {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// A loopback port free now, below Linux's ephemeral range (32768 and up): a port picked by
/// binding port 0 comes from that range, and an outgoing connection of a daemon started
/// earlier could take it before the daemon it was meant for binds it.
fn free_port() -> Result<u16> {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    const LOW: u32 = 20_000;
    const SPAN: u32 = 12_000;
    let start = (std::process::id() % 600) * 20 + 7;
    for _ in 0..SPAN {
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let port = (LOW + (start + k) % SPAN) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
    anyhow::bail!("no free loopback port in {LOW}..{}", LOW + SPAN)
}

/// The `radsurfd` binary next to this one.
fn daemon_binary() -> Result<PathBuf> {
    let me = std::env::current_exe()?;
    let p = me
        .parent()
        .ok_or_else(|| anyhow!("no directory for {}", me.display()))?
        .join("radsurfd");
    if !p.exists() {
        bail!(
            "{} not found: build it with `cargo build --release -p radsurfd` (or --workspace)",
            p.display()
        );
    }
    Ok(p)
}

struct Daemons {
    children: Vec<(u32, Child)>,
}

impl Daemons {
    fn stop(&mut self) {
        for (_, c) in &self.children {
            let _ = Command::new("kill")
                .arg("-TERM")
                .arg(c.id().to_string())
                .status();
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        for (_, c) in &mut self.children {
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        self.children.clear();
    }
}

impl Drop for Daemons {
    fn drop(&mut self) {
        self.stop();
    }
}

/// CPU seconds and resident megabytes of a process, from /proc (zeros where unavailable).
fn proc_usage(pid: u32) -> (f64, f64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name in parentheses: utime and stime are the 12th and 13th.
    let after = stat.rsplit_once(')').map(|x| x.1).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    let cpu = (ticks(11) + ticks(12)) / 100.0;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let rss_kb = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|x| x.parse::<f64>().ok())
        .unwrap_or(0.0);
    (cpu, rss_kb / 1024.0)
}

fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    Some(s[((s.len() - 1) as f64 * q).round() as usize])
}

/// What the observer saw.
struct Observed {
    /// Wall milliseconds from a record's end (its creation) to its arrival at the observer.
    latencies_ms: Vec<f64>,
    union: Map,
    states: BTreeMap<u32, State>,
    complete: bool,
    sim_time_s: f64,
    bytes: BTreeMap<u32, u64>,
    series: Vec<sim_cmd::SeriesRow>,
}

/// Starts one daemon per robot; returns the scenario, the daemons, the endpoints, the epoch
/// and the roster.
fn launch(a: &RunArgs) -> Result<(Scenario, Daemons, Vec<String>, f64, SignedRoster)> {
    let mut s = prepare(a.scenario.as_deref(), a.strategy, a.robots, a.model)?;
    if let Some(ts) = a.time_scale {
        anyhow::ensure!(ts.is_finite() && ts > 0.0, "--time-scale must be positive");
        s.file.time_scale = ts;
    }
    Keys::new(&a.swarm)?;
    let bin = daemon_binary()?;
    let state_dir = a.out.join("swarm");
    let removed = fresh_state(&state_dir)?;
    if removed > 0 {
        eprintln!(
            "removed an earlier run's journals ({removed} robot(s)) from {}: this run starts a new mission",
            state_dir.display()
        );
    }
    std::fs::create_dir_all(&state_dir)
        .with_context(|| format!("cannot create {}", state_dir.display()))?;
    let scenario_file = state_dir.join("scenario.toml");
    std::fs::write(&scenario_file, s.to_toml())?;
    // Enrolment: the operator's key, each robot's, and the roster the operator signs.
    let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
    let roster = crate::keys_cmd::enrol_local(&state_dir, &a.swarm, &ids)?;
    let ports: Vec<u16> = (0..s.robots.len())
        .map(|_| free_port())
        .collect::<Result<_>>()?;
    let endpoints: Vec<String> = ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect();
    let epoch = unix_now() + 1.0;
    let mut daemons = Daemons {
        children: Vec::new(),
    };
    for (k, r) in s.robots.iter().enumerate() {
        let mut args: Vec<String> = Vec::new();
        let mut cmd = ArgList(&mut args);
        cmd.arg("--robot")
            .arg(r.id.to_string())
            .arg("--scenario")
            .arg(&scenario_file)
            .arg("--swarm")
            .arg(&a.swarm)
            .arg("--listen")
            .arg(&endpoints[k])
            .arg("--data-dir")
            .arg(&state_dir)
            .arg("--identity")
            .arg(state_dir.join(crate::keys_cmd::robot_key(r.id)))
            .arg("--roster")
            .arg(state_dir.join(crate::keys_cmd::ROSTER))
            .arg("--epoch")
            .arg(format!("{epoch:.6}"));
        if k > 0 {
            cmd.arg("--connect").arg(&endpoints[0]);
        }
        // Kept so that `swarm restart` starts the robot again exactly so.
        std::fs::write(
            state_dir.join(format!("robot-{}.args", r.id)),
            serde_json::to_string(&args)?,
        )?;
        let child = spawn_daemon(&bin, &state_dir, r.id, &args, false)?;
        daemons.children.push((r.id, child));
    }
    std::fs::write(state_dir.join("endpoints"), endpoints.join("\n"))?;
    std::fs::write(state_dir.join("name"), &a.swarm)?;
    std::fs::write(state_dir.join("epoch"), format!("{epoch:.6}"))?;
    write_pids(
        &state_dir,
        &daemons
            .children
            .iter()
            .map(|(id, c)| (*id, c.id()))
            .collect(),
    )?;
    Ok((s, daemons, endpoints, epoch, roster))
}

/// Collects a daemon's arguments (as strings, to keep them for a restart).
struct ArgList<'a>(&'a mut Vec<String>);

impl ArgList<'_> {
    fn arg(&mut self, a: impl AsRef<std::ffi::OsStr>) -> &mut Self {
        self.0.push(a.as_ref().to_string_lossy().into_owned());
        self
    }
}

/// Starts robot `id`'s daemon with `args`, its output to `robot-<id>.log` in `dir`
/// (appended to on a restart).
fn spawn_daemon(
    bin: &std::path::Path,
    dir: &std::path::Path,
    id: u32,
    args: &[String],
    append: bool,
) -> Result<Child> {
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(dir.join(format!("robot-{id}.log")))?;
    Command::new(bin)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start {}", bin.display()))
}

/// Makes state directory `dir` ready for a new swarm. Refuses while daemons of an earlier
/// `swarm up` there still run. Removes an earlier run's robot state (each `robot-N`
/// directory: journal and replay windows): it belongs to another epoch of simulated time,
/// and a daemon would resume from it, records stamped up to that mission's end mixed into
/// a mission that has just begun. Keys and the roster stay. Returns how many robots' state
/// it removed.
fn fresh_state(dir: &std::path::Path) -> Result<usize> {
    if dir.join("pids").exists() {
        let running: Vec<String> = read_pids(dir)?
            .into_iter()
            .filter(|&(_, p)| is_daemon(p))
            .map(|(id, p)| format!("robot {id} (pid {p})"))
            .collect();
        anyhow::ensure!(
            running.is_empty(),
            "a swarm still runs from {}: {}; stop it with `radsurf swarm down --swarm-dir {}` or choose another --out",
            dir.display(),
            running.join(", "),
            dir.display()
        );
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(0);
    };
    let mut removed = 0;
    for e in entries {
        let e = e.with_context(|| format!("cannot list {}", dir.display()))?;
        let name = e.file_name();
        let robot = name
            .to_str()
            .and_then(|n| n.strip_prefix("robot-"))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
        if robot && e.file_type()?.is_dir() {
            std::fs::remove_dir_all(e.path())
                .with_context(|| format!("cannot remove {}", e.path().display()))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Whether process `p` runs and is a `radsurfd` (a stale `pids` file's number may have gone
/// to another program since).
fn is_daemon(p: u32) -> bool {
    pid_alive(p)
        && std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.trim() == "radsurfd")
}

/// The `pids` file of a state directory: one `robot pid` line per daemon.
fn write_pids(dir: &std::path::Path, pids: &BTreeMap<u32, u32>) -> Result<()> {
    let text: Vec<String> = pids.iter().map(|(id, p)| format!("{id} {p}")).collect();
    std::fs::write(dir.join("pids"), text.join("\n") + "\n")?;
    Ok(())
}

fn read_pids(dir: &std::path::Path) -> Result<BTreeMap<u32, u32>> {
    let f = dir.join("pids");
    let text = std::fs::read_to_string(&f)
        .with_context(|| format!("cannot read {} (no swarm up here?)", f.display()))?;
    let mut out = BTreeMap::new();
    for l in text.lines().filter(|l| !l.trim().is_empty()) {
        let (id, pid) = l
            .split_once(' ')
            .and_then(|(a, b)| Some((a.parse().ok()?, b.trim().parse().ok()?)))
            .with_context(|| format!("{}: bad line `{l}`", f.display()))?;
        out.insert(id, pid);
    }
    Ok(out)
}

/// Whether process `p` runs (and is not a zombie).
fn pid_alive(p: u32) -> bool {
    std::path::Path::new(&format!("/proc/{p}")).exists()
        && !std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|s| s.contains(") Z "))
}

/// SIGTERM to `pids`, then SIGKILL to those still running after 15 s.
fn terminate(pids: &[u32]) {
    for p in pids {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(p.to_string())
            .stderr(Stdio::null())
            .status();
    }
    let deadline = Instant::now() + Duration::from_secs(15);
    while Instant::now() < deadline && pids.iter().any(|p| pid_alive(*p)) {
        std::thread::sleep(Duration::from_millis(100));
    }
    for p in pids.iter().filter(|p| pid_alive(**p)) {
        let _ = Command::new("kill")
            .arg("-KILL")
            .arg(p.to_string())
            .status();
    }
}

/// Runs `radsurf swarm restart --robot N`: stops robot N's daemon of a `swarm up` swarm (if
/// it runs) and starts it again with the same arguments, from its journal; `swarm down`
/// then stops the new process.
pub fn restart(dir: &std::path::Path, robot: u32) -> Result<()> {
    let mut pids = read_pids(dir)?;
    let args_file = dir.join(format!("robot-{robot}.args"));
    let args: Vec<String> =
        serde_json::from_str(&std::fs::read_to_string(&args_file).with_context(|| {
            format!(
                "no robot {robot} in this swarm ({} missing)",
                args_file.display()
            )
        })?)
        .with_context(|| format!("unreadable {}", args_file.display()))?;
    let was_running = pids.get(&robot).is_some_and(|p| pid_alive(*p));
    if let Some(p) = pids.get(&robot) {
        terminate(&[*p]);
    }
    let child = spawn_daemon(&daemon_binary()?, dir, robot, &args, true)?;
    let pid = child.id();
    pids.insert(robot, pid);
    write_pids(dir, &pids)?;
    // Detach (dropping a `Child` leaves the process running): `swarm down` stops it by pid.
    drop(child);
    println!(
        "robot {robot} {} (pid {pid}); it resumes from its journal",
        if was_running {
            "restarted"
        } else {
            "was not running; started"
        }
    );
    Ok(())
}

/// Runs `radsurf swarm up`: starts the daemons and leaves them running.
pub fn up(a: RunArgs) -> Result<()> {
    let (s, mut daemons, endpoints, _, _) = launch(&a)?;
    let n = daemons.children.len();
    // Detach: the daemons outlive this process; `swarm down` stops them by pid.
    daemons.children.clear();
    println!(
        "swarm `{}`: {n} daemon(s) of scenario `{}` on {}; state in {}",
        a.swarm,
        s.file.name,
        endpoints.join(", "),
        a.out.join("swarm").display()
    );
    if let Some(addr) = a.dashboard {
        // Detached like the daemons; `swarm down` stops it by its pid file.
        start_dashboard(&a.out.join("swarm"), addr)
            .context("the swarm is up (`radsurf swarm down` stops it), but not its dashboard")?;
        println!("dashboard at {}", dashboard_url(&a.out.join("swarm"), addr));
    }
    Ok(())
}

/// Runs `radsurf swarm down`: SIGTERM to every daemon of the state directory (those
/// `swarm restart` started too), then waits; SIGKILL after 15 s.
pub fn down(dir: &std::path::Path) -> Result<()> {
    let pids: Vec<u32> = read_pids(dir)?.into_values().collect();
    terminate(&pids);
    std::fs::remove_file(dir.join("pids")).ok();
    println!("stopped {} daemon(s)", pids.len());
    if let Ok(text) = std::fs::read_to_string(dir.join(DASHBOARD_PID)) {
        if let Ok(pid) = text.trim().parse::<u32>() {
            terminate(&[pid]);
            println!("stopped the dashboard");
        }
        std::fs::remove_file(dir.join(DASHBOARD_PID)).ok();
        // Its token commands nothing any more.
        std::fs::remove_file(dir.join(crate::dashboard::TOKEN_FILE)).ok();
    }
    Ok(())
}

/// Runs `radsurf swarm run`.
pub fn run(a: RunArgs) -> Result<()> {
    let (s, mut daemons, endpoints, epoch, roster) = launch(&a)?;
    // The dashboard, for the run's length: killed when this function returns.
    let _dashboard = match a.dashboard {
        Some(addr) => {
            let child = start_dashboard(&a.out.join("swarm"), addr)?;
            eprintln!("dashboard at {}", dashboard_url(&a.out.join("swarm"), addr));
            let dir = a.out.join("swarm");
            Some(KillOnDrop(
                child,
                vec![
                    dir.join(DASHBOARD_PID),
                    dir.join(crate::dashboard::TOKEN_FILE),
                ],
            ))
        }
        None => None,
    };
    let keys = Keys::new(&a.swarm)?;
    let listener = Listener::new(keys.clone(), roster, s.file.time_scale)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let start = Instant::now();
    let show = !a.json && std::io::stderr().is_terminal();
    let (mut obs, stats) =
        rt.block_on(observe(&s, listener, &endpoints, epoch, show, &mut daemons))?;
    let wall = start.elapsed().as_secs_f64();
    let usage: Vec<serde_json::Value> = daemons.children.iter().map(|(id, c)| {
        let (cpu_s, rss_mb) = proc_usage(c.id());
        serde_json::json!({"id": id, "cpu_pct": 100.0 * cpu_s / wall.max(1e-9), "rss_mb": rss_mb})
    }).collect();
    daemons.stop();
    // How long peers' records took to reach each daemon's map, as the daemons reported it
    // on their stats queryables before they were stopped.
    let peer_latency: Vec<serde_json::Value> = stats
        .iter()
        .map(|st| serde_json::json!({"id": st.id, "p50_ms": st.latency_p50_ms, "p99_ms": st.latency_p99_ms, "records": st.records, "peer_records": st.peer_records, "refused": st.refused, "refusals": st.refusals.iter().cloned().collect::<BTreeMap<String, u64>>()}))
        .collect();
    if show {
        eprintln!();
    }
    let (found, joint) = sim_cmd::sources_and_joint(
        &s,
        &mut obs.union,
        a.joint || s.file.map.model == radsurf_sim::MapModel::Joint,
    )?;
    let truth: Vec<(Point, f64)> = s.sources.iter().map(|x| (x.position, x.activity)).collect();
    let sc = score(&found, &truth, 3.0);
    let digests: Vec<&[u8; 32]> = obs.states.values().map(|st| &st.digest).collect();
    let digests_agree = digests.len() == s.robots.len() && digests.windows(2).all(|w| w[0] == w[1]);
    let mut tracks: BTreeMap<u32, Vec<Point>> = BTreeMap::new();
    for r in obs.union.records() {
        tracks
            .entry(r.origin)
            .or_default()
            .push(Point::new(r.p1[0], r.p1[1]));
    }
    // One entry per robot heard (by records or state), in id order: its track, its last
    // position (or the end of its track when no state was heard).
    let ids: Vec<u32> = tracks
        .keys()
        .chain(obs.states.keys())
        .copied()
        .collect::<std::collections::BTreeSet<u32>>()
        .into_iter()
        .collect();
    let overlay = Overlay {
        tracks: ids
            .iter()
            .map(|id| tracks.get(id).cloned().unwrap_or_default())
            .collect(),
        cells: Vec::new(),
        robots: ids
            .iter()
            .filter_map(|id| match obs.states.get(id) {
                Some(st) => Some(Point::new(st.position[0], st.position[1])),
                None => tracks.get(id).and_then(|t| t.last().copied()),
            })
            .collect(),
        ids,
        true_sources: s.sources.iter().map(|x| x.position).collect(),
    };
    let cell = sim_cmd::write_snapshot(&a.out, &s, &mut obs.union, &found, &overlay, &obs.series)?;
    let (joint, joint_snap) = match joint {
        Some((snap, summary)) => {
            sim_cmd::write_joint(&a.out, &snap, &overlay)?;
            (Some(summary), Some(snap))
        }
        None => (None, None),
    };
    if s.geo.is_some() {
        crate::gis_cmd::write_gis(&a.out, &s, &obs.union, &cell, &found, joint_snap.as_ref())?;
    }
    let st = obs.union.stats();
    let distance: f64 = obs
        .union
        .records()
        .map(|r| ((r.p1[0] - r.p0[0]).powi(2) + (r.p1[1] - r.p0[1]).powi(2)).sqrt())
        .sum();
    let total_bytes: u64 = obs.bytes.values().sum();
    let v = serde_json::json!({
        "scenario": s.file.name,
        "strategy": s.file.control.strategy.name(),
        "robots": s.robots.len(),
        "model": s.file.map.model.name(),
        "complete": obs.complete,
        "sim_time_s": obs.sim_time_s,
        "fraction_at_target": st.fraction_at_target,
        "fraction_done": obs.states.values().map(|x| x.fraction_at_target).fold(1.0, f64::min),
        "mean_entropy_bits": st.mean_entropy_bits,
        "sources": sc,
        "found": found,
        "distance_m": distance,
        "escapes": obs.states.values().map(|x| x.escapes).sum::<u64>(),
        "bytes_per_robot_per_s": total_bytes as f64 / s.robots.len() as f64 / obs.sim_time_s.max(1.0),
        "records": st.records,
        "digests_agree": digests_agree,
        "record_latency_ms": {"to_observer_p50": percentile(&obs.latencies_ms, 0.5), "to_observer_p99": percentile(&obs.latencies_ms, 0.99)},
        "daemons": usage,
        "record_latency_to_peers_ms": peer_latency,
        "wall_s": wall,
        "joint": joint,
    });
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{} with {} daemon(s): {} after {:.0} s simulated, {:.1}% at target; sources {} of {} found (error {:.2} m); digests {}; map written to {}",
            s.file.name,
            s.robots.len(),
            if obs.complete { "complete" } else { "not complete" },
            obs.sim_time_s,
            100.0 * st.fraction_at_target,
            sc.matched,
            sc.truth,
            sc.mean_position_error_m,
            if digests_agree { "agree" } else { "differ" },
            a.out.display()
        );
        if let Some(j) = &v["joint"].as_object() {
            println!(
                "joint map: {:.1}% of the region cleared at {} cps; activity away from the sources {:.1}% of the truth; count-rate error {:.1}%; layers digest {}",
                100.0 * j["cleared_region_fraction"].as_f64().unwrap_or(f64::NAN),
                s.file.target.detection_limit_cps,
                100.0 * j["phantom_activity_fraction"].as_f64().unwrap_or(f64::NAN),
                100.0 * j["count_rate_rel_rmse"].as_f64().unwrap_or(f64::NAN),
                j["layers_digest"].as_str().map_or("-", |d| &d[..16.min(d.len())])
            );
        }
    }
    Ok(())
}

/// What the observer holds while the swarm runs: the union of the records it hears, the
/// robots' last states, and the mission's progress. Its methods hold the logic; the loop in
/// [`observe`] only feeds them.
struct Observer<'a> {
    /// The scenario run.
    s: &'a Scenario,
    /// What it hears, verified.
    listener: Listener,
    /// The shared epoch of simulated time.
    epoch: f64,
    /// Everything seen so far, in its maps and counters.
    seen: Observed,
    /// The newest plan version heard (the union follows its region and target).
    plan_version: u64,
    /// Simulated time of the next series sample.
    next_sample: f64,
    /// When the maps were last seen to agree, continuously since then.
    agreed_since: Option<Instant>,
    /// When the mission ended (complete or out of time), and at what simulated time.
    done_at: Option<(Instant, f64)>,
}

impl<'a> Observer<'a> {
    fn new(s: &'a Scenario, listener: Listener, epoch: f64) -> Result<Self> {
        Ok(Self {
            s,
            listener,
            epoch,
            seen: Observed {
                latencies_ms: Vec::new(),
                union: Map::new(map_config(s)?)?,
                states: BTreeMap::new(),
                complete: false,
                sim_time_s: 0.0,
                bytes: BTreeMap::new(),
                series: Vec::new(),
            },
            plan_version: 0,
            next_sample: 0.0,
            agreed_since: None,
            done_at: None,
        })
    }

    /// A sample heard on the bus (believed only once verified).
    fn on_sample(&mut self, key: &str, payload: &[u8]) {
        let now = sim_now(self.epoch, self.s.file.time_scale);
        let Some((id, msg)) = self.listener.open(key, payload, now) else {
            return;
        };
        *self.seen.bytes.entry(id).or_default() += payload.len() as u64;
        if let Some(st) = msg.state() {
            self.seen.states.insert(st.id, st.clone());
        }
        let now_wall = unix_now();
        let scale = self.s.file.time_scale;
        for r in msg.records().iter().map(|r| &r.record) {
            if r.origin == id && self.seen.latencies_ms.len() < 100_000 {
                self.seen
                    .latencies_ms
                    .push((now_wall - (self.epoch + r.t1 / scale)) * 1000.0);
            }
            let _ = self.seen.union.merge(&from_wire(r));
        }
        match msg {
            Message::Plan(sp) if sp.plan.version > self.plan_version => {
                let p = sp.plan;
                // A retask: the map the observer shows follows the new region and target.
                if let Ok(region) = ConvexPolygon::from_xy(&p.region) {
                    if let Ok(m) = self.seen.union.rebuilt(region, p.target_bits) {
                        self.seen.union = m;
                        self.plan_version = p.version;
                    }
                }
            }
            _ => {}
        }
    }

    /// Whether every robot has been heard and all their digests are equal.
    fn digests_agree(&self) -> bool {
        let st = &self.seen.states;
        st.len() == self.s.robots.len()
            && st
                .values()
                .map(|x| x.digest)
                .collect::<Vec<_>>()
                .windows(2)
                .all(|w| w[0] == w[1])
    }

    /// A periodic look at simulated time `t`: samples the series, shows progress, notes the
    /// mission's end. Returns true once the observer should stop: the mission is over and
    /// the maps have agreed for a second, or 20 s have passed since its end.
    fn on_tick(&mut self, t: f64, show: bool) -> bool {
        let f = &self.s.file;
        let n = self.s.robots.len();
        let st = self.seen.union.stats();
        // What the robots count as done by their own model (the first robot heard).
        let done = self
            .seen
            .states
            .values()
            .next()
            .map(|x| x.fraction_at_target);
        if t >= self.next_sample {
            self.seen.series.push(sim_cmd::SeriesRow {
                t: t.max(0.0),
                fraction_at_target: st.fraction_at_target,
                mean_entropy_bits: st.mean_entropy_bits,
                fraction_done: done,
                count_rate_rel_rmse: None,
                snapshot_count_rate_rel_rmse: None,
            });
            self.next_sample += 10.0;
        }
        if show {
            let live = self
                .seen
                .states
                .values()
                .filter(|x| t - x.t < 3.0 * f.time_scale)
                .count();
            let shown = match f.map.model {
                radsurf_sim::MapModel::Cell => st.fraction_at_target,
                radsurf_sim::MapModel::Joint => done.unwrap_or(0.0),
            };
            sim_cmd::progress_alive(t.max(0.0), f.duration_s, shown, live, n);
        }
        let states = &self.seen.states;
        let all_complete = states.len() == n && states.values().all(|x| x.mode == Mode::Complete);
        // Persistent monitoring never ends by itself: it runs to the scenario's duration, and
        // is complete there if every robot's map is (patrolling).
        let all_patrolling =
            states.len() == n && states.values().all(|x| x.mode == Mode::Patrolling);
        if self.done_at.is_none() && (all_complete || t >= f.duration_s) {
            self.seen.complete = all_complete || all_patrolling;
            self.done_at = Some((Instant::now(), t));
        }
        let Some((at, t_done)) = self.done_at else {
            return false;
        };
        self.seen.sim_time_s = t_done;
        if self.digests_agree() {
            self.agreed_since.get_or_insert_with(Instant::now);
        } else {
            self.agreed_since = None;
        }
        self.agreed_since
            .is_some_and(|a| a.elapsed() > Duration::from_secs(1))
            || at.elapsed() > Duration::from_secs(20)
    }
}

/// Watches the swarm until the mission is over and the maps agree (see
/// [`Observer::on_tick`]), then fetches the merged map and every daemon's telemetry.
async fn observe(
    s: &Scenario,
    listener: Listener,
    endpoints: &[String],
    epoch: f64,
    show: bool,
    daemons: &mut Daemons,
) -> Result<(Observed, Vec<DaemonStats>)> {
    let z = radsurfd::peer_config(&format!("tcp/127.0.0.1:{}", free_port()?), endpoints)?;
    let session = zenoh::open(z)
        .await
        .map_err(|e| anyhow!("zenoh open: {e}"))?;
    let keys = listener.keys().clone();
    let inbox = radsurfd::InboxCounters::default();
    let (_sub, mut rx) = radsurfd::subscribe_all(&session, &keys, 4096, inbox.clone()).await?;
    let mut obs = Observer::new(s, listener, epoch)?;
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    loop {
        tokio::select! {
            Some((key, payload)) = rx.recv() => {
                inbox.queued_bytes.fetch_sub(payload.len(), std::sync::atomic::Ordering::Relaxed);
                obs.on_sample(&key, &payload);
            }
            _ = tick.tick() => {
                for (id, c) in &mut daemons.children {
                    if let Ok(Some(status)) = c.try_wait() {
                        bail!("robot {id} exited early ({status}); see its log");
                    }
                }
                if obs.on_tick(sim_now(epoch, s.file.time_scale), show) {
                    break;
                }
            }
        }
    }
    let mut listener = obs.listener;
    let mut seen = obs.seen;
    let now = sim_now(epoch, s.file.time_scale);
    fetch_snapshot(&session, &keys, s, &mut listener, now, &mut seen.union).await;
    let stats = fetch_stats(&session, &keys, s, &mut listener, now).await;
    if listener.ignored_total() > 0 {
        eprintln!(
            "ignored {} message(s) that failed verification: {:?}",
            listener.ignored_total(),
            listener.ignored
        );
    }
    let _ = tokio::time::timeout(Duration::from_secs(3), session.close()).await;
    Ok((seen, stats))
}

/// Merges the map of the first robot that answers its snapshot query (records published
/// before the observer's subscription matched are not lost to the snapshot).
async fn fetch_snapshot(
    session: &zenoh::Session,
    keys: &Keys,
    s: &Scenario,
    listener: &mut Listener,
    now: f64,
    union: &mut Map,
) {
    for r in &s.robots {
        if let Ok(replies) = session
            .get(keys.snapshot_query(r.id))
            .timeout(Duration::from_secs(5))
            .await
        {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    if let Some((_, Message::Records(rs))) =
                        listener.open_reply(r.id, &sample.payload().to_bytes(), now)
                    {
                        for w in rs {
                            let _ = union.merge(&from_wire(&w.record));
                        }
                    }
                }
            }
            break;
        }
    }
}

/// Every daemon's telemetry, from its stats queryable (those that answer within 5 s).
async fn fetch_stats(
    session: &zenoh::Session,
    keys: &Keys,
    s: &Scenario,
    listener: &mut Listener,
    now: f64,
) -> Vec<DaemonStats> {
    let mut out = Vec::new();
    for r in &s.robots {
        let Ok(replies) = session
            .get(keys.stats_query(r.id))
            .timeout(Duration::from_secs(5))
            .await
        else {
            continue;
        };
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                match listener.open_reply(r.id, &sample.payload().to_bytes(), now) {
                    Some((_, Message::Stats(st))) => out.push(st),
                    _ => eprintln!(
                        "robot {}: stats reply refused (see the ignored counts)",
                        r.id
                    ),
                }
            }
        }
    }
    out
}
