//! The shells that run radsurf's brains on simulated hardware, without network or disk:
//! - [`config`]: a scenario to the configurations of the brain, the map, the radio and the
//!   simulated hardware, in one place for the daemon, the simulators and the command line;
//! - [`sense`]: one sensing step (drive, then detector, then readings), the same for
//!   every shell;
//! - [`lockstep`]: the deterministic simulator, every brain in one process on a virtual
//!   clock;
//! - [`survey`]: the scripted survey (boustrophedon lanes, no controller);
//! - [`joint`]: the joint (model-driven) map of a scenario and its score against the truth.
//!
//! The daemon (`radsurfd`) uses [`config`] and [`sense`] around the same brain.
#![deny(missing_docs)]

pub mod config;
pub mod joint;
pub mod lockstep;
pub mod sense;
pub mod survey;

use radsurf_map::{MapError, RecordError};
use radsurf_math::polygon::PolygonError;
use radsurf_math::sensor::InvalidRange;
use radsurf_robot::RobotError;
use thiserror::Error;

pub use config::{map_config, radio, robot_config, Credentials, SimHardware, SimKeys, SIM_WINDOWS};
pub use sense::{sense, Sensed};

/// Why a simulation could not run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum HarnessError {
    /// The scenario's sensing range is not usable.
    #[error("sensor: {0}")]
    Sensor(#[from] InvalidRange),
    /// The scenario's map cannot be built.
    #[error("map: {0}")]
    Map(#[from] MapError),
    /// A robot's brain cannot be built.
    #[error("robot {id}: {source}")]
    Robot {
        /// The robot.
        id: u32,
        /// Why.
        source: RobotError,
    },
    /// A retask was refused by a brain.
    #[error("retask: {0}")]
    Retask(RobotError),
    /// The simulated swarm's roster cannot be made.
    #[error("roster: {0}")]
    Roster(#[from] radsurf_proto::trust::TrustError),
    /// A retask's region is not a usable convex polygon.
    #[error("retask region: {0}")]
    Region(#[from] PolygonError),
    /// A surveyed record was refused by the map.
    #[error("survey: {0}")]
    Record(#[from] RecordError),
    /// The joint map cannot be solved.
    #[error("{0}")]
    Joint(#[from] radsurf_map::JointError),
}
