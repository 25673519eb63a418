//! radsurf's mathematics, pure: no I/O, no clock, no threads, no randomness of its own.
//!
//! See DESIGN.md "The model" for the formulas; each module documents the one it implements.
#![deny(missing_docs)]

pub mod gauss;
pub mod posterior;
pub mod special;

pub use posterior::{PosteriorError, Prior, Summary};
pub mod exposure;
pub mod fastmath;
pub mod polygon;
pub mod sensor;
pub mod voronoi;

/// A point in the world frame, metres.
pub type Point = nalgebra::Point2<f64>;
/// A displacement or velocity in the world frame.
pub type Vector = nalgebra::Vector2<f64>;
pub mod control;
pub mod grid;
pub mod partition;
