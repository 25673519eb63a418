//! radsurf's mathematics, pure: no I/O, no clock, no threads, no randomness of its own.
//!
//! One module per piece of DESIGN.md's model:
//! - [`posterior`]: the per-cell truncated-Gamma posterior (entropy, moments, intervals),
//!   with [`special`], [`gauss`] and [`fastmath`] underneath;
//! - [`sensor`]: the performance function `f` and `f'`;
//! - [`exposure`]: the closed-form exposure of a point to a moving detector;
//! - [`polygon`], [`voronoi`]: convex regions and bounded Voronoi cells;
//! - [`grid`], [`control`]: grid integrals of the control law over a cell;
//! - [`partition`]: the full-partition step of coverage control;
//! - [`measurement`]: what a detector measures over a segment of motion ([`Reading`]), its
//!   calibration, and the SplitMix64 hash; [`strategy`]: the controllers' names.
//!
//! Degenerate input is a typed error of the module concerned, never a panic.
#![deny(missing_docs)]

pub mod civil;
pub mod control;
pub mod exposure;
pub mod fastmath;
pub mod gauss;
pub mod grid;
pub mod measurement;
pub mod partition;
pub mod polygon;
pub mod posterior;
pub mod sensor;
pub mod special;
pub mod strategy;
pub mod voronoi;

pub use measurement::{Calibration, Reading, Segment};
pub use posterior::{PosteriorError, Prior, Summary};
pub use strategy::Strategy;

/// A point in the world frame, metres.
pub type Point = nalgebra::Point2<f64>;
/// A displacement or velocity in the world frame.
pub type Vector = nalgebra::Vector2<f64>;
