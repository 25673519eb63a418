//! radsurf's simulated hardware: the scenario file, the ground-truth world, a Poisson
//! detector, a non-holonomic drive base and a radio, all seeded and deterministic.
//!
//! [`hardware`] holds the interfaces a real robot implements instead of the simulated ones
//! (the [`Detector`] and [`DriveBase`] traits and their data), with nothing simulated in it;
//! each simulation has a module of its own: [`detector`], [`drive`], [`radio`], [`world`].
#![deny(missing_docs)]

pub mod detector;
pub mod drive;
pub mod hardware;
pub mod radio;
pub mod scenario;
pub mod world;

pub use detector::SimDetector;
pub use drive::SimDrive;
pub use hardware::{
    Calibration, Detector, DriveBase, DriveCommand, DriveLimits, Motion, Reading, Segment,
};
pub use radio::Radio;
pub use radsurf_math::Strategy;
pub use scenario::{Geo, MapModel, Scenario, ScenarioError, DEFAULT_SCENARIO};
pub use world::{Area, Source, Timeline, World};
