//! Map layers as GeoTIFF: one float32 band, nodata where nothing is known, the frame's
//! projected CRS in GeoKeys (a user-defined transverse Mercator on WGS 84), and the cell grid
//! exactly (a tie point and pixel scale when +x is east, a model transformation otherwise).
//! Deflate-compressed; no timestamp, so the same layer gives the same bytes.

use crate::frame::Frame;
use radsurf_math::Point;
use std::io::Cursor;
use thiserror::Error;
use tiff::encoder::{colortype::Gray32Float, Compression, DeflateLevel, TiffEncoder};
use tiff::tags::Tag;

/// The value stored where a cell holds nothing (outside the region, or never measured);
/// also written in the `GDAL_NODATA` tag.
pub const NODATA: f32 = -9999.0;

/// Why a layer cannot be written.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeoTiffError {
    /// The grid and the values do not agree, or the grid is empty.
    #[error("raster: {0}")]
    Grid(String),
    /// The TIFF encoder failed.
    #[error("tiff: {0}")]
    Tiff(String),
}

/// A layer on the map's cell grid.
#[derive(Debug, Clone, Copy)]
pub struct Raster<'a> {
    /// Local coordinates of the south-west corner of cell (0, 0), metres.
    pub origin: [f64; 2],
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Columns.
    pub nx: usize,
    /// Rows; row 0 is the southernmost (smallest local y).
    pub ny: usize,
    /// Row-major values from cell (0, 0); `None` is written as [`NODATA`].
    pub values: &'a [Option<f64>],
}

/// The six numbers of GDAL's geotransform of `r` in `frame`'s projected CRS: pixel (col, row)
/// from the top-left corner maps to `(g0 + col g1 + row g2, g3 + col g4 + row g5)`.
pub fn geotransform(frame: &Frame, r: &Raster) -> [f64; 6] {
    let top_left = Point::new(r.origin[0], r.origin[1] + r.ny as f64 * r.cell_size_m);
    let (e0, n0) = frame.to_projected(top_left);
    // One column east in local x, one row south in local y.
    let (ex, nx) = frame.to_projected(Point::new(r.cell_size_m, 0.0));
    let (ey, ny) = frame.to_projected(Point::new(0.0, -r.cell_size_m));
    [e0, ex, ey, n0, nx, ny]
}

fn geokeys(frame: &Frame, citation: &str) -> (Vec<u16>, Vec<f64>, String) {
    let (lat, lon) = frame.origin();
    let ascii = format!("{citation}|");
    // (key, location, count, value or offset), sorted by key as the specification asks.
    let doubles = vec![lon, lat, 0.0, 0.0, 1.0];
    let keys: [[u16; 4]; 14] = [
        [1024, 0, 1, 1],                      // GTModelTypeGeoKey: projected
        [1025, 0, 1, 1],                      // GTRasterTypeGeoKey: pixel is area
        [1026, 34737, ascii.len() as u16, 0], // GTCitationGeoKey
        [2048, 0, 1, 4326],                   // GeographicTypeGeoKey: WGS 84
        [2054, 0, 1, 9102],                   // GeogAngularUnitsGeoKey: degree
        [3072, 0, 1, 32767],                  // ProjectedCSTypeGeoKey: user-defined
        [3074, 0, 1, 32767],                  // ProjectionGeoKey: user-defined
        [3075, 0, 1, 1],                      // ProjCoordTransGeoKey: transverse Mercator
        [3076, 0, 1, 9001],                   // ProjLinearUnitsGeoKey: metre
        [3080, 34736, 1, 0],                  // ProjNatOriginLongGeoKey
        [3081, 34736, 1, 1],                  // ProjNatOriginLatGeoKey
        [3082, 34736, 1, 2],                  // ProjFalseEastingGeoKey
        [3083, 34736, 1, 3],                  // ProjFalseNorthingGeoKey
        [3092, 34736, 1, 4],                  // ProjScaleAtNatOriginGeoKey
    ];
    let mut dir = vec![1, 1, 0, keys.len() as u16];
    for k in keys {
        dir.extend_from_slice(&k);
    }
    (dir, doubles, ascii)
}

/// The GeoTIFF of `r` in `frame`, with `description` as its ImageDescription.
pub fn geotiff(frame: &Frame, r: &Raster, description: &str) -> Result<Vec<u8>, GeoTiffError> {
    if r.nx == 0 || r.ny == 0 || r.values.len() != r.nx * r.ny {
        return Err(GeoTiffError::Grid(format!(
            "{} values for a {} x {} grid",
            r.values.len(),
            r.nx,
            r.ny
        )));
    }
    let usable = r.cell_size_m.is_finite()
        && r.cell_size_m > 0.0
        && r.origin[0].is_finite()
        && r.origin[1].is_finite();
    if !usable {
        return Err(GeoTiffError::Grid(format!(
            "cell size {} or origin {:?} is not usable",
            r.cell_size_m, r.origin
        )));
    }
    let (w, h) = (
        u32::try_from(r.nx).map_err(|_| GeoTiffError::Grid("too many columns".into()))?,
        u32::try_from(r.ny).map_err(|_| GeoTiffError::Grid("too many rows".into()))?,
    );
    // TIFF rows run from the top (north, the largest local y) down.
    let mut data = Vec::with_capacity(r.values.len());
    for row in (0..r.ny).rev() {
        data.extend(
            r.values[row * r.nx..(row + 1) * r.nx]
                .iter()
                .map(|v| v.map_or(NODATA, |x| x as f32)),
        );
    }
    let err = |e: tiff::TiffError| GeoTiffError::Tiff(e.to_string());
    let mut out = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut out)
            .map_err(err)?
            .with_compression(Compression::Deflate(DeflateLevel::Balanced));
        let mut img = enc.new_image::<Gray32Float>(w, h).map_err(err)?;
        let d = img.encoder();
        d.write_tag(Tag::ImageDescription, description)
            .map_err(err)?;
        d.write_tag(Tag::Software, "radsurf").map_err(err)?;
        let g = geotransform(frame, r);
        if g[2] == 0.0 && g[4] == 0.0 {
            // North up: the usual tie point and pixel scale, read by every GIS.
            d.write_tag(Tag::ModelPixelScaleTag, &[g[1], -g[5], 0.0][..])
                .map_err(err)?;
            d.write_tag(Tag::ModelTiepointTag, &[0.0, 0.0, 0.0, g[0], g[3], 0.0][..])
                .map_err(err)?;
        } else {
            // A turned grid: the affine map from raster to model space, row-major 4 x 4.
            let m = [
                g[1], g[2], 0.0, g[0], g[4], g[5], 0.0, g[3], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                1.0,
            ];
            d.write_tag(Tag::ModelTransformationTag, &m[..])
                .map_err(err)?;
        }
        let (keys, doubles, ascii) = geokeys(
            frame,
            &format!("radsurf local frame: {}", frame.proj_string()),
        );
        d.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
            .map_err(err)?;
        d.write_tag(Tag::GeoDoubleParamsTag, &doubles[..])
            .map_err(err)?;
        d.write_tag(Tag::GeoAsciiParamsTag, ascii.as_str())
            .map_err(err)?;
        d.write_tag(Tag::GdalNodata, format!("{NODATA}").as_str())
            .map_err(err)?;
        img.write_data(&data).map_err(err)?;
    }
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiff::decoder::{Decoder, DecodingResult};

    fn raster(values: &[Option<f64>]) -> Raster<'_> {
        Raster {
            origin: [10.0, 20.0],
            cell_size_m: 2.0,
            nx: 3,
            ny: 2,
            values,
        }
    }

    #[test]
    fn rows_run_north_first_with_nodata_and_the_grid_in_tags() {
        let f = Frame::new(35.0, -106.0, 90.0).unwrap();
        let v = [Some(1.0), Some(2.0), None, Some(4.0), Some(5.0), Some(6.5)];
        let bytes = geotiff(&f, &raster(&v), "activity").unwrap();
        let mut d = Decoder::new(Cursor::new(&bytes)).unwrap();
        assert_eq!(d.dimensions().unwrap(), (3, 2));
        let DecodingResult::F32(px) = d.read_image().unwrap() else {
            panic!("float32 expected");
        };
        assert_eq!(px, vec![4.0, 5.0, 6.5, 1.0, 2.0, NODATA]);
        let scale = d.get_tag_f64_vec(Tag::ModelPixelScaleTag).unwrap();
        assert_eq!(scale, vec![2.0, 2.0, 0.0]);
        let tie = d.get_tag_f64_vec(Tag::ModelTiepointTag).unwrap();
        // The top-left corner: local (10, 24) is 10 m east, 24 m north of the origin.
        assert_eq!(tie, vec![0.0, 0.0, 0.0, 10.0, 24.0, 0.0]);
        let keys = d.get_tag_u16_vec(Tag::GeoKeyDirectoryTag).unwrap();
        assert_eq!(keys[..4], [1, 1, 0, 14]);
        assert_eq!(d.get_tag_ascii_string(Tag::GdalNodata).unwrap(), "-9999");
        // Deterministic: the same layer, the same bytes.
        assert_eq!(geotiff(&f, &raster(&v), "activity").unwrap(), bytes);
    }

    #[test]
    fn a_turned_frame_writes_the_affine_map() {
        let f = Frame::new(35.0, -106.0, 0.0).unwrap();
        let v = [Some(1.0); 6];
        let bytes = geotiff(&f, &raster(&v), "x north").unwrap();
        let mut d = Decoder::new(Cursor::new(&bytes)).unwrap();
        let m = d.get_tag_f64_vec(Tag::ModelTransformationTag).unwrap();
        // +x north, +y west: a column step (local +x, 2 m) goes 2 m north; a row step
        // (local -y, 2 m) goes 2 m east. The top-left corner local (10, 24) is at E -24, N 10.
        assert_eq!(m[..8], [0.0, 2.0, 0.0, -24.0, 2.0, 0.0, 0.0, 10.0]);
    }

    #[test]
    fn a_grid_that_does_not_match_its_values_is_an_error() {
        let f = Frame::new(35.0, -106.0, 90.0).unwrap();
        assert!(matches!(
            geotiff(&f, &raster(&[Some(1.0)]), "x"),
            Err(GeoTiffError::Grid(_))
        ));
    }
}
