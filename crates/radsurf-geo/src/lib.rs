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
