//! A scenario to the configurations that every shell builds the same way: the brain's, the
//! map's, the radio model's, and a robot's simulated hardware.

use crate::sense::{sense, Sensed};
use crate::HarnessError;
use radsurf_map::{ChangeConfig, MapConfig, TrackerConfig};
use radsurf_math::sensor::Performance;
use radsurf_math::Point;
use radsurf_proto::trust::{Identity, Roster, SignedRoster, Windows};
use radsurf_robot::{RobotConfig, Timings};
use radsurf_sim::{DriveCommand, MapModel, Radio, Scenario, SimDetector, SimDrive};
use std::collections::BTreeMap;

/// The map configuration of a scenario (region, cells, prior, sensing range, target).
pub fn map_config(s: &Scenario) -> Result<MapConfig, HarnessError> {
    let f = &s.file;
    Ok(MapConfig {
        region: s.region.clone(),
        cell_size: f.region.cell_size_m,
        prior: s.prior,
        performance: Performance::new(f.sensor.range_m)?,
        target_bits: f.target.entropy_bits,
    })
}

/// Matrix entries a robot's joint map may visit per tick (its bounded work): about a
/// millisecond of one core.
pub const JOINT_WORK_PER_TICK: usize = 50_000;

/// The settings of the joint map a robot carries, when the scenario's `[map] model` is
/// `"joint"`; `None` for the cell model.
pub fn tracker_config(s: &Scenario) -> Result<Option<TrackerConfig>, HarnessError> {
    match s.file.map.model {
        MapModel::Cell => Ok(None),
        MapModel::Joint => {
            let t = &s.file.target;
            Ok(Some(TrackerConfig {
                joint: crate::joint::joint_config(s)?,
                detection_limit: t.detection_limit_cps,
                position_sd_m: t.position_sd_m,
                activity_rel_sd: t.activity_rel_sd,
                work_per_step: JOINT_WORK_PER_TICK,
                change: s.file.map.change_test.then(ChangeConfig::default),
                memory_s: s.file.map.memory_s,
                visit_m: s.file.sensor.range_m,
            }))
        }
    }
}

/// What a robot needs to speak and to listen on the bus: its key pair, the operator's
/// roster, and how old and early messages may be.
#[derive(Debug, Clone)]
pub struct Credentials {
    /// The robot's key pair.
    pub identity: Identity,
    /// The swarm's roster, signed by the operator.
    pub roster: SignedRoster,
    /// Tolerances, seconds of the swarm clock.
    pub windows: Windows,
}

/// The lockstep simulator's tolerances: five minutes old, thirty seconds early (its robots
/// share one clock, and no one replays).
pub const SIM_WINDOWS: Windows = Windows {
    max_age_s: 300.0,
    max_skew_s: 30.0,
};

/// The simulated swarm's keys, derived from the scenario's seed: reproducible, and public,
/// which is right for a simulation in one process and for nothing else (real swarms draw
/// their keys from the operating system at enrolment: `radsurf keys`).
#[derive(Debug, Clone)]
pub struct SimKeys {
    /// The operator's key pair.
    pub operator: Identity,
    /// Every robot's key pair.
    pub robots: BTreeMap<u32, Identity>,
    /// The roster of all of them, signed by the operator.
    pub roster: SignedRoster,
}

fn derived(seed: u64, who: u32) -> Identity {
    let mut b = [0u8; 32];
    b[..8].copy_from_slice(&seed.to_le_bytes());
    b[8..12].copy_from_slice(&who.to_le_bytes());
    const TAG: &[u8; 20] = b"radsurf sim key v1 :";
    b[12..].copy_from_slice(TAG);
    Identity::from_seed(b)
}

impl SimKeys {
    /// The keys of swarm `swarm` over the scenario's robots.
    pub fn new(s: &Scenario, swarm: &str) -> Result<Self, HarnessError> {
        let operator = derived(s.file.seed, 0);
        let robots: BTreeMap<u32, Identity> = s
            .robots
            .iter()
            .map(|r| (r.id, derived(s.file.seed, r.id)))
            .collect();
        let roster = Roster {
            swarm: swarm.to_string(),
            operator: operator.public(),
            robots: robots.iter().map(|(id, k)| (*id, k.public())).collect(),
        }
        .sign(&operator)?;
        Ok(Self {
            operator,
            robots,
            roster,
        })
    }

    /// Robot `id`'s credentials (with [`SIM_WINDOWS`]).
    pub fn credentials(&self, id: u32) -> Option<Credentials> {
        Some(Credentials {
            identity: self.robots.get(&id)?.clone(),
            roster: self.roster.clone(),
            windows: SIM_WINDOWS,
        })
    }
}

/// The brain's configuration for robot `id` of a scenario, speaking with `credentials`.
pub fn robot_config(
    s: &Scenario,
    id: u32,
    credentials: Credentials,
) -> Result<RobotConfig, HarnessError> {
    let f = &s.file;
    let c = &f.control;
    Ok(RobotConfig {
        id,
        region: s.region.clone(),
        cell_size: f.region.cell_size_m,
        prior: s.prior,
        range_m: f.sensor.range_m,
        target_bits: f.target.entropy_bits,
        strategy: c.strategy,
        gain: c.gain,
        max_speed: f.drive.max_speed_mps,
        max_turn_rate: f.drive.max_turn_rate_rps,
        rally: s.rally,
        calibration: s.calibration(),
        radio_range_m: f.radio.range_m,
        timings: Timings {
            state_period_s: c.state_period_s,
            neighbour_timeout_s: c.neighbour_timeout_s,
            request_period_s: c.request_period_s,
        },
        stagnation_fraction: c.stagnation_fraction,
        seed: f.seed,
        joint: tracker_config(s)?,
        identity: credentials.identity,
        roster: credentials.roster,
        windows: credentials.windows,
        persistent: c.persistent,
    })
}

/// The scenario's initial plan (version 0), as every robot starts with it and as the
/// operator's tools assume it before they have signed one.
pub fn initial_plan(s: &Scenario) -> radsurf_proto::Plan {
    radsurf_proto::Plan {
        version: 0,
        region: s.region.to_xy(),
        focus: None,
        target_bits: s.file.target.entropy_bits,
        paused: false,
        recalled: false,
        persistent: s.file.control.persistent,
    }
}

/// The scenario's radio model.
pub fn radio(s: &Scenario) -> Radio {
    let r = &s.file.radio;
    Radio {
        range_m: r.range_m,
        loss: r.loss,
        latency_s: r.latency_ms / 1000.0,
        seed: s.file.seed,
    }
}

/// One robot's simulated hardware: its drive base and its detector.
#[derive(Debug, Clone)]
pub struct SimHardware {
    /// The drive base, started at the robot's position.
    pub drive: SimDrive,
    /// The detector in the scenario's world.
    pub detector: SimDetector,
}

impl SimHardware {
    /// Robot `id`'s hardware at `start`, its random streams seeded by `seed` (the
    /// scenario's, or another for a restarted daemon).
    pub fn new(s: &Scenario, id: u32, start: Point, seed: u64) -> Self {
        Self {
            drive: SimDrive::new(start, s.drive_limits(), s.region.clone(), seed, id),
            detector: SimDetector::new(s.world(), s.calibration(), seed, id),
        }
    }

    /// One sensing step: see [`sense`].
    pub fn sense(&mut self, command: DriveCommand, t: f64, dt: f64) -> Sensed {
        sense(&mut self.drive, &mut self.detector, command, t, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenario_sets_the_brains_parameters() {
        let mut s = Scenario::default_scenario();
        s.file.control.request_period_s = 4.0;
        s.file.control.stagnation_fraction = 0.2;
        let keys = SimKeys::new(&s, "test").unwrap();
        let c = robot_config(&s, 1, keys.credentials(1).unwrap()).unwrap();
        assert_eq!(c.timings.request_period_s, 4.0);
        assert_eq!(c.timings.state_period_s, 1.0);
        assert_eq!(c.timings.neighbour_timeout_s, 5.0);
        assert_eq!(c.stagnation_fraction, 0.2);
        assert_eq!(c.calibration, s.calibration());
        assert_eq!(c.strategy, s.file.control.strategy);
        let m = map_config(&s).unwrap();
        assert_eq!(m.region, s.region);
        assert_eq!(radio(&s).latency_s, s.file.radio.latency_ms / 1000.0);
    }
}
