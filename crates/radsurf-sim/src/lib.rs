//! radsurf's simulated hardware: the scenario file, the ground-truth world, a Poisson
//! detector, a non-holonomic drive base and a radio, all seeded and deterministic.
//!
//! The [`hardware::Detector`] and [`hardware::DriveBase`] traits are what a real robot
//! implements instead of the simulated ones.
#![deny(missing_docs)]

pub mod hardware;
pub mod scenario;
pub mod world;

pub use hardware::{
    Calibration, Detector, DriveBase, DriveCommand, DriveLimits, Motion, Radio, Reading, Segment,
    SimDetector, SimDrive,
};
pub use scenario::{Scenario, ScenarioError, Source, Strategy, DEFAULT_SCENARIO};
pub use world::World;
