//! Why a robot cannot be built, or a command or plan cannot be adopted.

use radsurf_map::{JointError, MapError};
use radsurf_math::polygon::PolygonError;
use radsurf_math::sensor::InvalidRange;
use radsurf_proto::trust::{Refused, TrustError};
use thiserror::Error;

/// Errors building a robot or adopting a plan; an error changes nothing.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RobotError {
    /// The plan's region is not a usable convex polygon.
    #[error("region: {0}")]
    Region(PolygonError),
    /// The focus zone is not a usable convex polygon.
    #[error("focus polygon: {0}")]
    Focus(PolygonError),
    /// The focus weight is not a finite number > 0.
    #[error("focus weight must be > 0, got {0}")]
    FocusWeight(f64),
    /// The target entropy is not finite.
    #[error("target must be finite, got {0}")]
    Target(f64),
    /// The sensing range is not usable.
    #[error("sensing range: {0}")]
    Range(#[from] InvalidRange),
    /// The map cannot be built (cell size, prior).
    #[error("map: {0}")]
    Map(#[from] MapError),
    /// The joint map cannot be built (its settings).
    #[error("joint map: {0}")]
    Joint(#[from] JointError),
    /// The roster cannot be used.
    #[error("roster: {0}")]
    Trust(#[from] TrustError),
    /// The roster does not hold this robot under its key.
    #[error("robot {0} is not in the roster under its own key: enrol it first")]
    NotEnrolled(u32),
    /// A plan that the trust check refused.
    #[error("{0}")]
    Refused(#[from] Refused),
}
