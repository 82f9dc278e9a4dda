//! Float32 GeoTIFF rasters: one band of a [`Dem`] grid (elevation, σ, or any derived map).
//!
//! Problem: DEMs travel between tools as GeoTIFF; roverloc must read and write single-band
//! float rasters with their georeference and no-data value so that GDAL/QGIS place them where
//! roverloc does.
//!
//! Method: the `tiff` crate encodes/decodes the image (Deflate compression on write); the
//! GeoTIFF tags are written here (GeoTIFF 1.1, OGC 19-008r4):
//! - `ModelPixelScaleTag = (cell, cell, 0)`,
//! - `ModelTiepointTag = (0, 0, 0, west_edge, north_edge, 0)`: the **corner** of pixel (0, 0),
//! - `GeoKeyDirectoryTag`: `GTModelTypeGeoKey = 1` (projected), `GTRasterTypeGeoKey = 1`
//!   (`RasterPixelIsArea`), `ProjectedCSTypeGeoKey = 32767` (user-defined: the local NED frame
//!   of the landing site, stated in `GTCitationGeoKey`), `ProjLinearUnitsGeoKey` and
//!   `VerticalUnitsGeoKey = 9001` (metre),
//! - `GDAL_NODATA = "nan"` (holes are NaN).
//!
//! Model X is world **y** (east), model Y is world **x** (north); values are elevations up
//! (`h = −z_world`) or whatever the band is (`docs/FORMATS.md`, "DEM rasters").
//!
//! Reading accepts 32- or 64-bit float (and 8/16/32-bit integer) grey images with
//! `ModelPixelScaleTag` + `ModelTiepointTag` (square, north-up pixels; a
//! `ModelTransformationTag` with rotation is rejected), `RasterPixelIsPoint` (half-cell shift)
//! and a numeric `GDAL_NODATA` (those values become NaN).
//!
//! Failure modes: [`GeoTiffError`] naming what is missing or unsupported.

use std::io::Cursor;
use std::path::Path;

use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::encoder::{Compression, DeflateLevel, TiffEncoder, colortype::Gray32Float};
use tiff::tags::Tag;

use crate::dem::{Dem, DemError, Georef};

/// Errors of GeoTIFF reading and writing.
#[derive(Debug, thiserror::Error)]
pub enum GeoTiffError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TIFF codec failed.
    #[error("TIFF: {0}")]
    Tiff(String),
    /// A multi-band or colour image.
    #[error("unsupported raster layout: {0} (need one grey band)")]
    Unsupported(String),
    /// A missing or bad georeferencing tag.
    #[error("georeference: {0}")]
    Georeference(&'static str),
    /// The values do not make a DEM.
    #[error(transparent)]
    Dem(#[from] DemError),
    /// The band length does not match the grid.
    #[error("band has {got} values, {need} needed")]
    BandLength {
        /// Values given.
        got: usize,
        /// Values needed.
        need: usize,
    },
}

fn tiff_err(e: tiff::TiffError) -> GeoTiffError {
    GeoTiffError::Tiff(e.to_string())
}

const CITATION: &str = "roverloc local NED frame of the landing site: model X = world y (east), model Y = world x (north), metres; values up (h = -z)|";

/// Encodes one band on a DEM's grid (row-major, `rows × cols`) as a float32 GeoTIFF.
///
/// # Errors
/// [`GeoTiffError::BandLength`] or a codec error.
pub fn encode_band(dem: &Dem, band: &[f32]) -> Result<Vec<u8>, GeoTiffError> {
    let (rows, cols) = (dem.rows(), dem.cols());
    if band.len() != rows * cols {
        return Err(GeoTiffError::BandLength {
            got: band.len(),
            need: rows * cols,
        });
    }
    let g = dem.georef();
    let mut buf = Cursor::new(Vec::new());
    {
        let mut enc = TiffEncoder::new(&mut buf)
            .map_err(tiff_err)?
            .with_compression(Compression::Deflate(DeflateLevel::Fast));
        let mut img = enc
            .new_image::<Gray32Float>(cols as u32, rows as u32)
            .map_err(tiff_err)?;
        let e = img.encoder();
        e.write_tag(Tag::ModelPixelScaleTag, &[g.cell, g.cell, 0.0][..])
            .map_err(tiff_err)?;
        e.write_tag(
            Tag::ModelTiepointTag,
            &[0.0, 0.0, 0.0, g.west_edge, g.north_edge, 0.0][..],
        )
        .map_err(tiff_err)?;
        // Key directory: header (version 1, revision 1.0, key count), then (key, location,
        // count, value); location 34737 = GeoAsciiParamsTag.
        let keys: [u16; 28] = [
            1,
            1,
            0,
            6,
            1024,
            0,
            1,
            1, // GTModelTypeGeoKey = projected
            1025,
            0,
            1,
            1, // GTRasterTypeGeoKey = PixelIsArea
            1026,
            34737,
            CITATION.len() as u16,
            0, // GTCitationGeoKey
            3072,
            0,
            1,
            32767, // ProjectedCSTypeGeoKey = user-defined
            3076,
            0,
            1,
            9001, // ProjLinearUnitsGeoKey = metre
            4099,
            0,
            1,
            9001, // VerticalUnitsGeoKey = metre
        ];
        e.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
            .map_err(tiff_err)?;
        e.write_tag(Tag::GeoAsciiParamsTag, CITATION)
            .map_err(tiff_err)?;
        e.write_tag(Tag::GdalNodata, "nan").map_err(tiff_err)?;
        img.write_data(band).map_err(tiff_err)?;
    }
    Ok(buf.into_inner())
}

/// Encodes the DEM's elevations as a float32 GeoTIFF.
///
/// # Errors
/// A codec error.
pub fn encode_dem(dem: &Dem) -> Result<Vec<u8>, GeoTiffError> {
    encode_band(dem, dem.elevation())
}

/// One decoded band with its georeference.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Where it lies.
    pub georef: Georef,
    /// Row-major values, no-data as NaN.
    pub values: Vec<f32>,
}

/// Decodes a single-band GeoTIFF (module doc for what is accepted).
///
/// # Errors
/// [`GeoTiffError`].
pub fn decode_band(bytes: &[u8]) -> Result<Band, GeoTiffError> {
    let mut dec = Decoder::new(Cursor::new(bytes))
        .map_err(tiff_err)?
        .with_limits(Limits::unlimited());
    let (w, h) = dec.dimensions().map_err(tiff_err)?;
    match dec.colortype().map_err(tiff_err)? {
        tiff::ColorType::Gray(_) => {}
        other => return Err(GeoTiffError::Unsupported(format!("{other:?}"))),
    }
    let scale = dec
        .find_tag(Tag::ModelPixelScaleTag)
        .map_err(tiff_err)?
        .ok_or(GeoTiffError::Georeference("no ModelPixelScaleTag"))?
        .into_f64_vec()
        .map_err(tiff_err)?;
    let tie = dec
        .find_tag(Tag::ModelTiepointTag)
        .map_err(tiff_err)?
        .ok_or(GeoTiffError::Georeference("no ModelTiepointTag"))?
        .into_f64_vec()
        .map_err(tiff_err)?;
    if dec
        .find_tag(Tag::ModelTransformationTag)
        .map_err(tiff_err)?
        .is_some()
    {
        return Err(GeoTiffError::Georeference(
            "ModelTransformationTag (rotated rasters) is not supported",
        ));
    }
    if scale.len() < 2 || tie.len() < 6 {
        return Err(GeoTiffError::Georeference(
            "ModelPixelScaleTag needs 3 and ModelTiepointTag 6 values",
        ));
    }
    let (sx, sy) = (scale[0], scale[1]);
    if !(sx > 0.0 && sx.is_finite() && ((sy - sx) / sx).abs() < 1e-9) {
        return Err(GeoTiffError::Georeference(
            "pixels must be square and positive (north-up)",
        ));
    }
    let point = dec
        .find_tag(Tag::GeoKeyDirectoryTag)
        .map_err(tiff_err)?
        .map(|v| v.into_u16_vec())
        .transpose()
        .map_err(tiff_err)?
        .is_some_and(|keys| {
            keys.get(4..)
                .unwrap_or(&[])
                .chunks_exact(4)
                .any(|k| k[0] == 1025 && k[1] == 0 && k[3] == 2)
        });
    // Corner of pixel (0, 0): tiepoint raster (I, J) ↦ model (X, Y).
    let half = if point { 0.5 } else { 0.0 };
    let west_edge = tie[3] - (tie[0] + half) * sx;
    let north_edge = tie[4] + (tie[1] + half) * sx;
    let nodata = dec
        .find_tag(Tag::GdalNodata)
        .map_err(tiff_err)?
        .map(|v| v.into_string())
        .transpose()
        .map_err(tiff_err)?
        .and_then(|s| {
            s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
                .parse::<f64>()
                .ok()
        })
        .filter(|v| !v.is_nan());
    let values: Vec<f32> = match dec.read_image().map_err(tiff_err)? {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::U8(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::I16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U32(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::I32(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => return Err(GeoTiffError::Unsupported("sample format".into())),
    };
    let values = match nodata {
        Some(nd) => values
            .into_iter()
            .map(|v| if v as f64 == nd { f32::NAN } else { v })
            .collect(),
        None => values,
    };
    let (rows, cols) = (h as usize, w as usize);
    if values.len() != rows * cols {
        return Err(GeoTiffError::Unsupported(format!(
            "{} samples for {rows} × {cols} pixels",
            values.len()
        )));
    }
    Ok(Band {
        rows,
        cols,
        georef: Georef {
            north_edge,
            west_edge,
            cell: sx,
        },
        values,
    })
}

/// Decodes a GeoTIFF DEM (elevations up, metres).
///
/// # Errors
/// [`GeoTiffError`].
pub fn decode_dem(bytes: &[u8]) -> Result<Dem, GeoTiffError> {
    let b = decode_band(bytes)?;
    Ok(Dem::new(b.rows, b.cols, b.georef, b.values)?)
}

/// Reads a GeoTIFF DEM, and optionally its σ raster (which must lie on the same grid).
///
/// # Errors
/// [`GeoTiffError`] (I/O errors name the file).
pub fn read_dem(path: &Path, sigma: Option<&Path>) -> Result<Dem, GeoTiffError> {
    let read = |p: &Path| {
        std::fs::read(p).map_err(|source| GeoTiffError::Io {
            path: p.display().to_string(),
            source,
        })
    };
    let dem = decode_dem(&read(path)?)?;
    match sigma {
        None => Ok(dem),
        Some(sp) => {
            let b = decode_band(&read(sp)?)?;
            if b.rows != dem.rows() || b.cols != dem.cols() || b.georef != dem.georef() {
                return Err(GeoTiffError::Georeference(
                    "the sigma raster is not on the DEM's grid",
                ));
            }
            Ok(dem.with_sigma(b.values)?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_georeference_and_holes() {
        let g = Georef {
            north_edge: 3.25,
            west_edge: -7.5,
            cell: 0.02,
        };
        let mut dem = Dem::from_fn(7, 11, g, |x, y| Some(0.1 * x - 0.3 * y + 1.0)).unwrap();
        let mut e = dem.elevation().to_vec();
        e[12] = f32::NAN;
        dem = Dem::new(7, 11, g, e).unwrap();
        let bytes = encode_dem(&dem).unwrap();
        let back = decode_dem(&bytes).unwrap();
        assert_eq!(back.georef(), g);
        assert_eq!(back.rows(), 7);
        assert_eq!(back.cols(), 11);
        for (a, b) in dem.elevation().iter().zip(back.elevation()) {
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        }
        assert!(matches!(
            encode_band(&dem, &[0.0; 3]),
            Err(GeoTiffError::BandLength { got: 3, need: 77 })
        ));
        assert!(matches!(
            decode_dem(b"not a tiff"),
            Err(GeoTiffError::Tiff(_))
        ));
    }

    #[test]
    fn plain_tiff_without_georeference_is_an_error() {
        let mut buf = Cursor::new(Vec::new());
        {
            let mut enc = TiffEncoder::new(&mut buf).unwrap();
            enc.write_image::<Gray32Float>(2, 2, &[0.0; 4]).unwrap();
        }
        assert!(matches!(
            decode_dem(&buf.into_inner()),
            Err(GeoTiffError::Georeference(_))
        ));
    }
}
