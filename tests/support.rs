//! Helpers of radsurf's system tests: where the binaries are, scratch directories, free
//! loopback ports, bounded waits. The tests in this package run the real `radsurfd` and
//! `radsurf` binaries as separate processes, as a user would.
#![deny(missing_docs)]

pub mod local_swarm;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The path of workspace binary `name` (`radsurf` or `radsurfd`), built by the same
/// `cargo test` run: the binaries sit in the profile directory above this test's own
/// executable (`target/<profile>/deps/<test>`). `cargo test --workspace` builds them because
/// their packages have integration tests of their own; a missing one is a clear failure.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test runs from target/<profile>/deps");
    let p = profile_dir.join(name);
    assert!(
        p.exists(),
        "{} is not built: run the system tests with `cargo test --workspace` (or build it with \
         `cargo build --profile test -p {name}` first)",
        p.display()
    );
    p
}

/// Runs `radsurf` with `args` and returns what it did.
pub fn radsurf(args: &[&str]) -> Output {
    Command::new(bin("radsurf"))
        .args(args)
        .output()
        .expect("run radsurf")
}

/// A scratch directory, removed when dropped.
#[derive(Debug)]
pub struct Scratch(pub PathBuf);

impl Scratch {
    /// A fresh, empty directory for test `name` of this process.
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("radsurf-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).expect("create a scratch directory");
        Self(d)
    }

    /// A path inside it, as a string for command lines.
    pub fn join(&self, name: &str) -> String {
        self.0.join(name).display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

/// Runs `radsurf swarm down` on the state directory it holds when dropped: the swarm (and
/// its dashboard) stops when the test ends, however it ends.
#[derive(Debug)]
pub struct SwarmDown(pub String);

impl Drop for SwarmDown {
    fn drop(&mut self) {
        let _ = radsurf(&["swarm", "down", "--swarm-dir", &self.0]);
    }
}

/// A loopback TCP port free at the time of the call, below Linux's ephemeral range
/// (32768 and up): a port from that range, picked by binding port 0, could be taken by an
/// outgoing connection of another daemon between the pick and the daemon's own bind (a
/// daemon then never listened and the test timed out waiting for its first state). Ports are
/// handed out in turn from a start that depends on the process, each checked free.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    const LOW: u32 = 20_000;
    const SPAN: u32 = 12_000;
    let start = (std::process::id() % 600) * 20;
    for _ in 0..SPAN {
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let port = (LOW + (start + k) % SPAN) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    panic!("no free loopback port in {LOW}..{}", LOW + SPAN)
}

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("a clock after 1970")
        .as_secs_f64()
}

/// The path of shipped scenario `name` in `deploy/scenarios`.
pub fn scenario(name: &str) -> String {
    format!(
        "{}/../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// Polls `probe` every 100 ms until it returns `Some`, or panics after `bound` with `what`
/// and the last thing `describe` says. Never a fixed sleep: the bound is generous and the
/// wait ends as soon as the condition holds.
pub fn wait_until<T>(
    what: &str,
    bound: Duration,
    mut probe: impl FnMut() -> Option<T>,
    describe: impl Fn() -> String,
) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = probe() {
            return v;
        }
        if start.elapsed() >= bound {
            panic!(
                "timed out after {bound:?} waiting for {what}; {}",
                describe()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Points `(x, y)` from CRS `from` to CRS `to` (PROJ strings, `EPSG:` codes or WKT) by
/// GDAL's `gdaltransform`: an outside converter (Debian's gdal-bin; `.ci/run` installs it).
/// Geographic coordinates are (longitude, latitude), as GDAL's tools take them.
pub fn gdaltransform(from: &str, to: &str, pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    use std::io::Write;
    let mut child = Command::new("gdaltransform")
        .args(["-s_srs", from, "-t_srs", to, "-output_xy"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("gdaltransform (Debian's gdal-bin; .ci/run installs it)");
    let input: String = pts
        .iter()
        .map(|(x, y)| format!("{x:.12} {y:.12}\n"))
        .collect();
    child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(input.as_bytes())
        .expect("write to gdaltransform");
    let o = child.wait_with_output().expect("gdaltransform ran");
    assert!(o.status.success(), "{}", show(&o));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("a number"))
                .collect();
            (v[0], v[1])
        })
        .collect()
}

/// Stdout and stderr of a finished command, for failure messages.
pub fn show(o: &Output) -> String {
    format!(
        "exit {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A plain HTTP/1.1 GET of `path` from `addr` (no client library: the request is one line
/// and the server sends a length): the status code and body, or `None` when nothing answers
/// or the answer is not HTTP.
pub fn http_get(addr: &str, path: &str) -> Option<(u16, Vec<u8>)> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(30))).ok()?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut all = Vec::new();
    s.read_to_end(&mut all).ok()?;
    let end = all.windows(4).position(|w| w == b"\r\n\r\n")?;
    let head = String::from_utf8_lossy(&all[..end]).to_string();
    let code = head.split_whitespace().nth(1)?.parse().ok()?;
    Some((code, all[end + 4..].to_vec()))
}
