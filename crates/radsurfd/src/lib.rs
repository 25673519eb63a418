//! The robot daemon as a library: its run loop (`daemon::run(config, shutdown)`), its record
//! journal, the wall clock of simulated time, and the Zenoh setup that the daemon and the
//! operator's commands share. The scenario-to-configuration mapping is `radsurf-harness`'s.
#![deny(missing_docs)]

pub mod clock;
pub mod daemon;
pub mod journal;

/// Subscribes to everything of the swarm; samples arrive on the channel as (key, payload).
/// The callback only enqueues, so a slow consumer never blocks Zenoh's receive path; with
/// `capacity` samples waiting, new ones are dropped and counted in `dropped` (a flood costs
/// bounded memory; anti-entropy recovers lost records).
pub async fn subscribe_all(
    session: &zenoh::Session,
    keys: &radsurf_proto::keys::Keys,
    capacity: usize,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
) -> anyhow::Result<(
    zenoh::pubsub::Subscriber<()>,
    tokio::sync::mpsc::Receiver<(String, Vec<u8>)>,
)> {
    let (tx, rx) = tokio::sync::mpsc::channel(capacity.max(1));
    let sub = session
        .declare_subscriber(keys.everything())
        .callback(move |sample| {
            if tx
                .try_send((
                    sample.key_expr().as_str().to_string(),
                    sample.payload().to_bytes().into_owned(),
                ))
                .is_err()
            {
                dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;
    Ok((sub, rx))
}

/// A Zenoh peer configuration: listen on `listen`, connect to `connect`, no multicast
/// scouting (loopback swarms and tests must not depend on multicast).
pub fn peer_config(listen: &str, connect: &[String]) -> anyhow::Result<zenoh::Config> {
    let mut z = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        z.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))
    };
    set("mode", "\"peer\"".into())?;
    set("listen/endpoints", serde_json::to_string(&[listen])?)?;
    set("connect/endpoints", serde_json::to_string(connect)?)?;
    set("scouting/multicast/enabled", "false".into())?;
    Ok(z)
}
