//! The local frame on the Earth: local metres `(x, y)` to WGS 84 latitude and longitude and
//! back.
//!
//! The projected CRS is a transverse Mercator centred on the frame's origin (`+proj=tmerc`,
//! latitude and longitude of origin at local (0, 0), scale 1, no false easting or northing,
//! WGS 84). Near its origin this is a tangent plane: its metres are ground metres (scale 1 on
//! the central meridian, 1 + 1.2e-8 at 1 km from it) and its grid north is true north along
//! the central meridian, so a compass bearing is a bearing on the grid. GIS tools read it
//! from the GeoTIFF keys without help (GDAL, QGIS, ArcGIS all know `CT_TransverseMercator`).
//! The local axes are this plane turned so that +x has the compass bearing `x_bearing_deg`;
//! the map's cell grid is then an exact affine image of the projected grid (a rotation and a
//! shift), which a GeoTIFF stores exactly.
//!
//! The projection is `proj4rs`'s port of PROJ's exact transverse Mercator (Poder/Engsager),
//! the algorithm GDAL's PROJ uses; `tests/gis.rs` checks our pixels against GDAL's.

use proj4rs::proj::Proj;
use proj4rs::transform::{transform, Transform, TransformClosure};
use radsurf_math::Point;
use thiserror::Error;

/// Why a frame or a conversion is refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FrameError {
    /// The origin or bearing is not a usable number.
    #[error("geo origin ({lat}, {lon}) or bearing {bearing} is out of range: latitude in (-90, 90), longitude in [-180, 180], finite bearing")]
    Origin {
        /// Latitude, degrees.
        lat: f64,
        /// Longitude, degrees.
        lon: f64,
        /// Bearing, degrees.
        bearing: f64,
    },
    /// A latitude or longitude out of range or not finite.
    #[error("({lat}, {lon}) is not a WGS 84 latitude, longitude pair in degrees")]
    LatLon {
        /// Latitude, degrees.
        lat: f64,
        /// Longitude, degrees.
        lon: f64,
    },
    /// The projection library refused the point (too far from the origin, or not finite).
    #[error("projection: {0}")]
    Projection(String),
}

/// `sin` and `cos` of an angle in degrees, exact at multiples of 90 degrees (so a frame with
/// +x east has exactly zero rotation terms).
pub fn sincos_deg(deg: f64) -> (f64, f64) {
    let r = deg.rem_euclid(360.0);
    if r % 90.0 == 0.0 {
        match (r / 90.0) as u32 {
            0 => (0.0, 1.0),
            1 => (1.0, 0.0),
            2 => (0.0, -1.0),
            _ => (-1.0, 0.0),
        }
    } else {
        r.to_radians().sin_cos()
    }
}

/// Where the local frame lies on the Earth.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Latitude of local (0, 0), degrees.
    lat: f64,
    /// Longitude of local (0, 0), degrees.
    lon: f64,
    /// Compass bearing of local +x, degrees.
    bearing: f64,
    /// `sin` of the bearing: the east component of the local +x axis.
    s: f64,
    /// `cos` of the bearing: its north component.
    c: f64,
    /// The projected CRS.
    tm: Proj,
    /// WGS 84 geographic.
    wgs84: Proj,
}

/// One point for `proj4rs`.
struct Xyz(f64, f64, f64);

impl Transform for Xyz {
    fn transform_coordinates<F: TransformClosure>(
        &mut self,
        f: &mut F,
    ) -> proj4rs::errors::Result<()> {
        let (x, y, z) = f(self.0, self.1, self.2)?;
        *self = Xyz(x, y, z);
        Ok(())
    }
}

impl Frame {
    /// The frame with local (0, 0) at latitude `lat`, longitude `lon` (degrees, WGS 84) and
    /// local +x at compass bearing `x_bearing_deg`.
    pub fn new(lat: f64, lon: f64, x_bearing_deg: f64) -> Result<Self, FrameError> {
        let ok = lat.is_finite()
            && lat.abs() < 90.0
            && lon.is_finite()
            && lon.abs() <= 180.0
            && x_bearing_deg.is_finite();
        if !ok {
            return Err(FrameError::Origin {
                lat,
                lon,
                bearing: x_bearing_deg,
            });
        }
        let tm = Proj::from_proj_string(&Self::proj_string_of(lat, lon))
            .map_err(|e| FrameError::Projection(e.to_string()))?;
        let wgs84 = Proj::from_proj_string("+proj=longlat +datum=WGS84 +no_defs")
            .map_err(|e| FrameError::Projection(e.to_string()))?;
        let (s, c) = sincos_deg(x_bearing_deg);
        Ok(Self {
            lat,
            lon,
            bearing: x_bearing_deg.rem_euclid(360.0),
            s,
            c,
            tm,
            wgs84,
        })
    }

    fn proj_string_of(lat: f64, lon: f64) -> String {
        format!("+proj=tmerc +lat_0={lat} +lon_0={lon} +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs")
    }

    /// The projected CRS as a PROJ string.
    pub fn proj_string(&self) -> String {
        Self::proj_string_of(self.lat, self.lon)
    }

    /// Latitude and longitude of local (0, 0), degrees.
    pub fn origin(&self) -> (f64, f64) {
        (self.lat, self.lon)
    }

    /// Compass bearing of local +x, degrees in [0, 360).
    pub fn bearing(&self) -> f64 {
        self.bearing
    }

    /// Local metres to projected metres (easting, northing).
    pub fn to_projected(&self, p: Point) -> (f64, f64) {
        (p.x * self.s - p.y * self.c, p.x * self.c + p.y * self.s)
    }

    /// Projected metres (easting, northing) to local metres.
    pub fn from_projected(&self, e: f64, n: f64) -> Point {
        Point::new(e * self.s + n * self.c, -e * self.c + n * self.s)
    }

    /// Local metres to (latitude, longitude) in degrees.
    pub fn to_latlon(&self, p: Point) -> Result<(f64, f64), FrameError> {
        let (e, n) = self.to_projected(p);
        let mut q = Xyz(e, n, 0.0);
        transform(&self.tm, &self.wgs84, &mut q)
            .map_err(|err| FrameError::Projection(format!("({}, {}) m: {err}", p.x, p.y)))?;
        Ok((q.1.to_degrees(), q.0.to_degrees()))
    }

    /// (Latitude, longitude) in degrees to local metres.
    pub fn from_latlon(&self, lat: f64, lon: f64) -> Result<Point, FrameError> {
        if !(lat.is_finite() && lat.abs() <= 90.0 && lon.is_finite() && lon.abs() <= 360.0) {
            return Err(FrameError::LatLon { lat, lon });
        }
        let mut q = Xyz(lon.to_radians(), lat.to_radians(), 0.0);
        transform(&self.wgs84, &self.tm, &mut q)
            .map_err(|err| FrameError::Projection(format!("({lat}, {lon}): {err}")))?;
        if !(q.0.is_finite() && q.1.is_finite()) {
            return Err(FrameError::Projection(format!(
                "({lat}, {lon}) does not project"
            )));
        }
        Ok(self.from_projected(q.0, q.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    /// Distance on the WGS 84 ellipsoid between two nearby points, by the local radii of
    /// curvature (independent of the projection; good to 1e-6 relative over a kilometre).
    fn ground_m(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
        let (ax, e2) = (6_378_137.0_f64, 0.006_694_379_990_14_f64);
        let phi = ((a.0 + b.0) / 2.0).to_radians();
        let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
        let m = ax * (1.0 - e2) / w.powi(3);
        let n = ax / w;
        (
            (b.1 - a.1).to_radians() * n * phi.cos(),
            (b.0 - a.0).to_radians() * m,
        )
    }

    #[test]
    fn the_origin_is_the_origin_and_east_is_east() {
        let f = Frame::new(35.0844, -106.6504, 90.0).unwrap();
        let (lat, lon) = f.to_latlon(Point::new(0.0, 0.0)).unwrap();
        assert_abs_diff_eq!(lat, 35.0844, epsilon = 1e-12);
        assert_abs_diff_eq!(lon, -106.6504, epsilon = 1e-12);
        // 100 m east and 100 m north, measured on the ellipsoid independently.
        let o = (35.0844, -106.6504);
        let east = f.to_latlon(Point::new(100.0, 0.0)).unwrap();
        let (de, dn) = ground_m(o, east);
        assert_abs_diff_eq!(de, 100.0, epsilon = 1e-3);
        assert_abs_diff_eq!(dn, 0.0, epsilon = 1e-3);
        let north = f.to_latlon(Point::new(0.0, 100.0)).unwrap();
        let (de, dn) = ground_m(o, north);
        assert_abs_diff_eq!(de, 0.0, epsilon = 1e-3);
        assert_abs_diff_eq!(dn, 100.0, epsilon = 1e-3);
    }

    #[test]
    fn the_bearing_turns_the_axes() {
        // +x due north (bearing 0): local (100, 0) is 100 m north, local (0, 100) 100 m west.
        let f = Frame::new(-33.9, 151.2, 0.0).unwrap();
        let o = (-33.9, 151.2);
        let (de, dn) = ground_m(o, f.to_latlon(Point::new(100.0, 0.0)).unwrap());
        assert_abs_diff_eq!(de, 0.0, epsilon = 1e-3);
        assert_abs_diff_eq!(dn, 100.0, epsilon = 1e-3);
        let (de, dn) = ground_m(o, f.to_latlon(Point::new(0.0, 100.0)).unwrap());
        assert_abs_diff_eq!(de, -100.0, epsilon = 1e-3);
        assert_abs_diff_eq!(dn, 0.0, epsilon = 1e-3);
        // 30 degrees: +x points north-north-east.
        let f = Frame::new(51.5, -0.1, 30.0).unwrap();
        let (de, dn) = ground_m((51.5, -0.1), f.to_latlon(Point::new(200.0, 0.0)).unwrap());
        assert_abs_diff_eq!(de, 100.0, epsilon = 2e-3);
        assert_abs_diff_eq!(dn, 200.0 * 3f64.sqrt() / 2.0, epsilon = 2e-3);
    }

    #[test]
    fn bad_origins_and_points_are_errors() {
        assert!(Frame::new(90.0, 0.0, 90.0).is_err());
        assert!(Frame::new(f64::NAN, 0.0, 90.0).is_err());
        assert!(Frame::new(0.0, 181.0, 90.0).is_err());
        assert!(Frame::new(0.0, 0.0, f64::INFINITY).is_err());
        let f = Frame::new(10.0, 10.0, 90.0).unwrap();
        assert!(f.from_latlon(91.0, 0.0).is_err());
        assert!(f.from_latlon(f64::NAN, 0.0).is_err());
    }

    proptest::proptest! {
        #[test]
        fn local_to_geographic_and_back_is_within_a_micrometre(
            lat in -80.0f64..80.0, lon in -180.0f64..180.0, bearing in 0.0f64..360.0,
            x in -2000.0f64..2000.0, y in -2000.0f64..2000.0,
        ) {
            let f = Frame::new(lat, lon, bearing).unwrap();
            let (la, lo) = f.to_latlon(Point::new(x, y)).unwrap();
            let p = f.from_latlon(la, lo).unwrap();
            proptest::prop_assert!((p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6, "{x} {y} -> {} {}", p.x, p.y);
        }
    }
}
