//! The robot daemon as a library: its run loop (`daemon::run(config, shutdown)`), its record
//! journal, the wall clock of simulated time, and the Zenoh setup that the daemon and the
//! operator's commands share. The scenario-to-configuration mapping is `radsurf-harness`'s.
#![deny(missing_docs)]

pub mod clock;
pub mod daemon;
pub mod journal;

/// Subscribes to everything of the swarm; samples arrive on the channel as (key, payload).
/// The callback only enqueues, so a slow consumer never blocks Zenoh's receive path.
pub async fn subscribe_all(
    session: &zenoh::Session,
    keys: &radsurf_proto::keys::Keys,
) -> anyhow::Result<(
    zenoh::pubsub::Subscriber<()>,
    tokio::sync::mpsc::UnboundedReceiver<(String, Vec<u8>)>,
)> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let sub = session
        .declare_subscriber(keys.everything())
        .callback(move |sample| {
            let _ = tx.send((
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            ));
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
