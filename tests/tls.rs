//! Defence in depth at the transport: a swarm over Zenoh's TLS with client certificates
//! (mutual TLS) and its access control on loopback, with certificates the test makes
//! (`rcgen`). Only holders of a certificate of the swarm's CA connect, and among them only
//! the enrolled common names (the robots and the operator) may publish or subscribe under
//! the swarm's keys: a stranger with another CA's certificate, and an insider certificate
//! outside the policy, reach no robot; the operator's session does (the control that shows
//! the test can fail).

use radsurf_system_tests::free_port;
use radsurf_system_tests::local_swarm::{all_complete_and_agree, Observer, Swarm};
use rcgen::{BasicConstraints, Certificate, CertificateParams, DnType, IsCa, KeyPair, SanType};
use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;
use std::time::Duration;

/// A certificate authority of the test's.
struct Ca {
    cert: Certificate,
    key: KeyPair,
}

impl Ca {
    fn new(name: &str) -> Self {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name.push(DnType::CommonName, name);
        let cert = p.self_signed(&key).unwrap();
        Self { cert, key }
    }

    /// Writes `tls-<name>.pem` and `tls-<name>.key` in `dir`: a certificate for common name `name`,
    /// valid for 127.0.0.1, signed by this CA.
    fn issue(&self, dir: &Path, name: &str) {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.subject_alt_names = vec![
            SanType::IpAddress(IpAddr::V4(Ipv4Addr::LOCALHOST)),
            SanType::DnsName("localhost".try_into().unwrap()),
        ];
        p.distinguished_name.push(DnType::CommonName, name);
        let cert = p.signed_by(&key, &self.cert, &self.key).unwrap();
        std::fs::write(dir.join(format!("tls-{name}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("tls-{name}.key")), key.serialize_pem()).unwrap();
    }

    fn write(&self, dir: &Path, file: &str) {
        std::fs::write(dir.join(file), self.cert.pem()).unwrap();
    }
}

/// A peer's Zenoh configuration over mutual TLS with the swarm's access control, as JSON5
/// (the shape of `deploy/zenoh/robot-tls-peer.json5`).
fn config(dir: &Path, ca: &str, me: &str, listen: u16, connect: &[u16], swarm: &str) -> String {
    tls_config(dir, ca, me, listen, connect, Some(swarm))
}

/// As [`config`]; without `acl` (`None`), no access control of its own (an attacker's).
fn tls_config(
    dir: &Path,
    ca: &str,
    me: &str,
    listen: u16,
    connect: &[u16],
    acl: Option<&str>,
) -> String {
    let d = dir.display();
    let acl = match acl {
        Some(swarm) => format!(
            r#"access_control: {{
    enabled: true,
    default_permission: "deny",
    rules: [{{
      id: "swarm",
      permission: "allow",
      flows: ["ingress", "egress"],
      messages: ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
      key_exprs: ["radsurf/{swarm}/**"],
    }}],
    subjects: [{{ id: "enrolled", cert_common_names: ["robot-1", "robot-2", "operator"] }}],
    policies: [{{ rules: ["swarm"], subjects: ["enrolled"] }}],
  }},"#
        ),
        None => String::new(),
    };
    let connect: Vec<String> = connect
        .iter()
        .map(|p| format!("\"tls/127.0.0.1:{p}\""))
        .collect();
    format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: ["tls/127.0.0.1:{listen}"] }},
  connect: {{ endpoints: [{}] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/{ca}",
    listen_certificate: "{d}/tls-{me}.pem",
    listen_private_key: "{d}/tls-{me}.key",
    connect_certificate: "{d}/tls-{me}.pem",
    connect_private_key: "{d}/tls-{me}.key",
    enable_mtls: true,
  }} }} }},
  {acl}
}}"#,
        connect.join(", ")
    )
}

async fn refusals(obs: &Observer, id: u32) -> Option<BTreeMap<String, u64>> {
    obs.stats(id)
        .await
        .map(|st| st.refusals.into_iter().collect())
}

async fn open(dir: &Path, name: &str) -> zenoh::Session {
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    let z = zenoh::Config::from_json5(&text).unwrap();
    zenoh::open(z).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_swarm_over_mutual_tls_with_access_control_admits_only_its_members() {
    let swarm = Swarm::create("tls", 2, &[], &[], 100.0);
    let dir = swarm.dir.clone();
    let ca = Ca::new("radsurf test swarm CA");
    ca.write(&dir, "ca.pem");
    for n in ["robot-1", "robot-2", "operator", "insider"] {
        ca.issue(&dir, n);
    }
    let foreign = Ca::new("someone else's CA");
    foreign.write(&dir, "foreign-ca.pem");
    foreign.issue(&dir, "stranger");
    let p = swarm.ports.clone();
    let name = swarm.swarm.clone();
    std::fs::write(
        dir.join("zenoh-1.json5"),
        config(&dir, "ca.pem", "robot-1", p[0], &[], &name),
    )
    .unwrap();
    std::fs::write(
        dir.join("zenoh-2.json5"),
        config(&dir, "ca.pem", "robot-2", p[1], &[p[0]], &name),
    )
    .unwrap();
    let mut swarm = swarm.start_all();
    let op = config(
        &dir,
        "ca.pem",
        "operator",
        free_port(),
        &[p[0], p[1]],
        &name,
    );
    let obs = Observer::with_config(&swarm, zenoh::Config::from_json5(&op).unwrap()).await;
    let heard = std::time::Instant::now();
    while obs.seen.lock().unwrap().states.len() < 2 {
        assert!(
            heard.elapsed() < Duration::from_secs(60),
            "the operator heard no state over TLS in 60 s; logs:\n{}",
            swarm.logs()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    obs.wait_for(
        "two robots complete with equal digests over TLS",
        Duration::from_secs(240),
        all_complete_and_agree(&[1, 2]),
    )
    .await;
    for id in 1..=2 {
        assert!(swarm.alive(id), "robot {id} died");
        assert!(
            refusals(&obs, id).await.is_some(),
            "robot {id} does not answer the operator's query over TLS"
        );
    }

    // A stranger (another CA's certificate) and an insider certificate outside the policy
    // publish garbage on robot 1's state key; so does the operator's session (the control).
    for (who, ca_file) in [("stranger", "foreign-ca.pem"), ("insider", "ca.pem")] {
        let text = tls_config(&dir, ca_file, who, free_port(), &[p[0], p[1]], None);
        std::fs::write(dir.join(format!("{who}.json5")), text).unwrap();
    }
    let stranger = open(&dir, "stranger.json5").await;
    let insider = open(&dir, "insider.json5").await;
    let key = obs.keys.state(1);
    for _ in 0..20 {
        for s in [&stranger, &insider] {
            let _ = s.put(key.clone(), vec![0xde, 0xad]).await;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // (The query is retried: one may go unanswered while the sessions' links settle.)
    let mut before = None;
    for _ in 0..10 {
        before = refusals(&obs, 2).await;
        if before.is_some() {
            break;
        }
    }
    let before = before.expect("robot 2 answers the operator");
    assert_eq!(
        before.get("undecodable"),
        None,
        "a stranger's or an outsider's garbage reached robot 2: {before:?}"
    );
    // The stranger's and the insider's queries get nothing either.
    for s in [&stranger, &insider] {
        let replies = s
            .get(obs.keys.stats_query(2))
            .timeout(Duration::from_secs(3))
            .await
            .unwrap();
        let mut got = 0;
        while let Ok(r) = replies.recv_async().await {
            if r.result().is_ok() {
                got += 1;
            }
        }
        assert_eq!(got, 0, "an outsider queried a robot");
    }
    obs.put(key, vec![0xde, 0xad]).await;
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let now = refusals(&obs, 2).await.unwrap_or_default();
        if now.get("undecodable").is_some_and(|n| *n > 0) {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the enrolled operator's garbage never reached robot 2: {now:?}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let _ = stranger.close().await;
    let _ = insider.close().await;
}

#[test]
fn the_shipped_site_configurations_are_valid_zenoh_configurations() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "json5") {
            let c = zenoh::Config::from_file(&p);
            assert!(c.is_ok(), "{}: {:?}", p.display(), c.err());
            n += 1;
        }
    }
    assert!(n >= 5, "only {n} configurations in {}", dir.display());
}
