//! radsurf's shared map: the grow-only set of measurement records, the fixed-point tiled
//! per-cell statistics derived from it, digests and version vectors for anti-entropy, source
//! finding, scoring against ground truth, and snapshot export.
#![deny(missing_docs)]

pub mod change;
pub mod csv;
pub mod export;
pub mod field;
mod font;
pub mod footprint;
pub mod joint;
pub mod joint_export;
pub mod locate;
pub mod map;
mod par;
pub mod record;
pub mod tracker;

pub use change::{Change, ChangeConfig, ChangeKind};
pub use csv::{records_from_csv, records_to_csv, CsvError};
pub use export::{plot_fractions, Layer, Overlay, Snapshot};
pub use field::{peaks, ActivityField, Peak};
pub use footprint::{Footprint, FootprintCache};
pub use joint::{CellPosterior, Forget, JointConfig, JointError, KnownSource, Reconstruction};
pub use joint_export::{JointLayer, JointSnapshot, LiveLayers};
pub use locate::{diffuse, locate, locate_seeded, refine, score, FoundSource, LocateConfig, Score};
pub use map::{CellCursor, CellState, Map, MapConfig, MapError, MapStats, Merged};
pub use record::{Record, RecordError, RecordKey};
pub use tracker::{Alarm, Patrol, RowCache, TrackedCell, TrackedSource, Tracker, TrackerConfig};
#[cfg(test)]
mod locate_tests;
#[cfg(test)]
mod map_tests;
