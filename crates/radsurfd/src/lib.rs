//! The robot daemon as a library: its run loop (`daemon::run(config, shutdown)`), its record
//! journal, the wall clock of simulated time, and the Zenoh setup that the daemon and the
//! operator's commands share. The scenario-to-configuration mapping is `radsurf-harness`'s.
#![deny(missing_docs)]

pub mod clock;
pub mod daemon;
pub mod journal;

/// What waits between Zenoh's receive path and the daemon's loop: bounded in samples and in
/// bytes; beyond either bound, and for payloads over the protocol's size limit, new samples
/// are dropped and counted (a flood costs bounded memory; anti-entropy recovers records).
#[derive(Debug, Clone, Default)]
pub struct InboxCounters {
    /// Bytes of payload waiting.
    pub queued_bytes: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    /// Samples dropped because the inbox was full.
    pub dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// Samples dropped for exceeding `radsurf_proto::MAX_PAYLOAD`.
    pub too_large: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// Bytes of payload the inbox holds at most.
pub const INBOX_BYTES: usize = 2 * 1024 * 1024;

/// Subscribes to everything of the swarm; samples arrive on the channel as (key, payload).
/// The callback only enqueues, so a slow consumer never blocks Zenoh's receive path; the
/// queue holds at most `capacity` samples and [`INBOX_BYTES`] bytes (see [`InboxCounters`]).
/// The consumer subtracts each payload's length from `counters.queued_bytes` when it takes
/// it.
pub async fn subscribe_all(
    session: &zenoh::Session,
    keys: &radsurf_proto::keys::Keys,
    capacity: usize,
    counters: InboxCounters,
) -> anyhow::Result<(
    zenoh::pubsub::Subscriber<()>,
    tokio::sync::mpsc::Receiver<(String, Vec<u8>)>,
)> {
    use std::sync::atomic::Ordering::Relaxed;
    let (tx, rx) = tokio::sync::mpsc::channel(capacity.max(1));
    let sub = session
        .declare_subscriber(keys.everything())
        .callback(move |sample| {
            let len = sample.payload().len();
            if len > radsurf_proto::MAX_PAYLOAD {
                counters.too_large.fetch_add(1, Relaxed);
                return;
            }
            if counters.queued_bytes.fetch_add(len, Relaxed) + len > INBOX_BYTES {
                counters.queued_bytes.fetch_sub(len, Relaxed);
                counters.dropped.fetch_add(1, Relaxed);
                return;
            }
            let item = (
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            );
            if tx.try_send(item).is_err() {
                counters.queued_bytes.fetch_sub(len, Relaxed);
                counters.dropped.fetch_add(1, Relaxed);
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

/// Makes an error's report its chain of causes, without a backtrace: anyhow captures one
/// whenever `RUST_BACKTRACE` is set (as it often is on developers' machines) and prints it
/// under the message. `RUST_LIB_BACKTRACE=1` brings it back; panics keep theirs. For the
/// binaries' `main`, first, before any thread starts.
pub fn quiet_error_backtraces() {
    if std::env::var_os("RUST_LIB_BACKTRACE").is_none() {
        std::env::set_var("RUST_LIB_BACKTRACE", "0");
    }
}
