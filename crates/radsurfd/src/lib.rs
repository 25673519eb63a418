//! The robot daemon as a library: its run loop (`daemon::run(config, shutdown)`), its record
//! journal, and the mapping from a scenario to a robot's brain configuration that the
//! daemon and the lockstep simulator share.
#![deny(missing_docs)]

pub mod daemon;
pub mod journal;

use radsurf_sim::Scenario;

/// The map configuration of a scenario (region, cells, prior, sensing range, target).
pub fn map_config(s: &Scenario) -> anyhow::Result<radsurf_map::MapConfig> {
    let f = &s.file;
    Ok(radsurf_map::MapConfig {
        region: s.region.clone(),
        cell_size: f.region.cell_size_m,
        prior: s.prior,
        performance: radsurf_math::sensor::Performance::new(f.sensor.range_m)?,
        target_bits: f.target.entropy_bits,
    })
}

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

/// The brain's configuration for robot `id` of a scenario.
pub fn robot_config(s: &Scenario, id: u32) -> radsurf_robot::RobotConfig {
    let f = &s.file;
    radsurf_robot::RobotConfig {
        id,
        region: s.region.clone(),
        cell_size: f.region.cell_size_m,
        prior: s.prior,
        range_m: f.sensor.range_m,
        target_bits: f.target.entropy_bits,
        strategy: brain_strategy(f.control.strategy),
        gain: f.control.gain,
        max_speed: f.drive.max_speed_mps,
        max_turn_rate: f.drive.max_turn_rate_rps,
        rally: s.rally,
        chi: f.sensor.chi,
        standoff_m: f.sensor.standoff_m,
        background_cps: f.sensor.background_cps,
        radio_range_m: f.radio.range_m,
        neighbour_timeout_s: 5.0,
        state_period_s: 1.0,
        request_period_s: 2.0,
        stagnation_fraction: 0.3,
        seed: f.seed,
    }
}

/// The brain's strategy for a scenario's strategy.
pub fn brain_strategy(s: radsurf_sim::Strategy) -> radsurf_robot::Strategy {
    match s {
        radsurf_sim::Strategy::Surf => radsurf_robot::Strategy::Surf,
        radsurf_sim::Strategy::Lawnmower => radsurf_robot::Strategy::Lawnmower,
        radsurf_sim::Strategy::Lloyd => radsurf_robot::Strategy::Lloyd,
        radsurf_sim::Strategy::Random => radsurf_robot::Strategy::Random,
    }
}
