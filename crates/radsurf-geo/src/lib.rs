//! The local frame on the Earth and the formats responders use (GIS and radiation
//! instruments): `frame` places local metres on WGS 84; `geotiff` writes map layers as
//! float32 GeoTIFFs; `geojson` writes the region, tracks, sources and cleared ground as RFC 7946
//! GeoJSON; `n42` writes measurement records as ANSI N42.42-2011 XML and reads them back.
//! Everything here returns bytes or values; files are the caller's business.

#![deny(missing_docs)]

pub mod frame;
pub mod geojson;
pub mod geotiff;
pub mod n42;

pub use frame::{Frame, FrameError};

/// A record of a detector at rest at `p` for `duration` seconds from `t0` (how another
/// instrument's measurement enters the map), with calibration `cal`.
pub(crate) fn stationary(
    origin: u32,
    seq: u64,
    t0: f64,
    duration: f64,
    p: radsurf_math::Point,
    counts: u64,
    cal: radsurf_math::Calibration,
) -> radsurf_map::Record {
    radsurf_map::Record {
        origin,
        seq,
        t0,
        t1: t0 + duration,
        p0: [p.x, p.y],
        p1: [p.x, p.y],
        counts,
        chi: cal.chi,
        standoff_m: cal.standoff_m,
        background_cps: cal.background_cps,
    }
}
