//! The hardware a robot's shell talks to: two small traits that a real driver implements,
//! and the data they exchange. Nothing simulated lives here: the simulations are
//! [`crate::detector::SimDetector`] and [`crate::drive::SimDrive`].
//!
//! The brain (`radsurf-robot`) never calls hardware: the daemon or the lockstep simulator
//! steps a [`DriveBase`], hands each [`Segment`] it reports to a [`Detector`], and gives the
//! brain the resulting [`Reading`]. A real robot provides these two traits and nothing else.

use radsurf_math::{Point, Vector};

pub use radsurf_math::measurement::{Calibration, Reading, Segment};

/// A radiation counter.
pub trait Detector {
    /// Its calibration.
    fn calibration(&self) -> Calibration;
    /// Counts registered while the robot moved along `reported` (odometry) and, in truth,
    /// along `actual`. A real detector ignores both and returns what it counted.
    fn integrate(&mut self, reported: Segment, actual: Segment) -> Reading;
}

/// A drive command: the velocity the controller wants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// Desired velocity; its direction is the heading to take, its norm the speed (saturated
    /// by the drive).
    pub velocity: Vector,
}

impl DriveCommand {
    /// Stand still.
    pub const STOP: DriveCommand = DriveCommand {
        velocity: Vector::new(0.0, 0.0),
    };
}

/// What one drive step did: up to two segments (a turn in place, then a straight run), each
/// as odometry reports it and as it really was.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Motion {
    /// Segments as odometry reports them.
    pub reported: Vec<Segment>,
    /// The same segments as they really were (equal without odometry noise).
    pub actual: Vec<Segment>,
}

/// A non-holonomic drive base: turns in place, then drives.
pub trait DriveBase {
    /// Position as odometry believes it.
    fn position(&self) -> Point;
    /// Heading, radians.
    fn heading(&self) -> f64;
    /// Follows `command` from time `t` for `dt` seconds.
    fn step(&mut self, command: DriveCommand, t: f64, dt: f64) -> Motion;
}

/// The drive's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Top speed, m/s.
    pub max_speed: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rate: f64,
    /// Odometry error standard deviation per metre driven.
    pub odometry_noise: f64,
}
