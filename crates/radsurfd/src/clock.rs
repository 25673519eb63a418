//! The wall clock, and simulated time derived from it: `t = (wall - epoch) * time_scale`
//! from an epoch that every process of a swarm shares.

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Simulated seconds now, for a swarm started at `epoch` (Unix seconds) running
/// `time_scale` simulated seconds per wall second.
pub fn sim_now(epoch: f64, time_scale: f64) -> f64 {
    (unix_now() - epoch) * time_scale
}
