//! The georeferenced DEM raster: elevations (and optionally their σ) on a regular grid of
//! square cells, with holes.
//!
//! Problem: every terrain product (settling, site search, maps) reads elevations at plan
//! positions of the world frame; the raster must say exactly where each cell is.
//!
//! # Conventions (also `docs/FORMATS.md`, "DEM rasters")
//! - World frame: local NED (x north, y east, z down), metres. Elevation `h` is **up**:
//!   `h = −z_world`.
//! - Cell `(r, c)`: row `r` counts **southwards** from the north edge, column `c`
//!   **eastwards** from the west edge (the usual north-up raster order of GeoTIFF). Storage
//!   is row-major, `index = r·cols + c`, `f32`.
//! - The value of a cell belongs to its **centre**: `x = north_edge − (r + ½)·cell`,
//!   `y = west_edge + (c + ½)·cell` (GeoTIFF `RasterPixelIsArea`; GeoTIFF model X = easting =
//!   `y`, model Y = northing = `x`).
//! - Between cell centres the surface is the bilinear interpolation of the four centres around
//!   ([`Dem::sample_grid`]); continuous grid coordinates are `gr = (north_edge − x)/cell − ½`,
//!   `gc = (y − west_edge)/cell − ½`.
//! - Holes (no data) are NaN. A sample that needs a hole, or lies outside the centres' hull,
//!   is `None`.
//! - σ (optional) is the 1-σ elevation uncertainty of each cell, metres, on the same grid;
//!   NaN where the elevation is a hole. Cells are treated as independent when σ is propagated.
//!
//! # Failure modes
//! [`DemError`] for fewer than 2 × 2 cells, a data length that is not rows × cols, a
//! non-finite or non-positive cell size / non-finite origin, a σ raster of another size or
//! with negative values.

/// Errors of a DEM raster.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemError {
    /// Fewer than 2 × 2 cells.
    #[error("a DEM needs at least 2 × 2 cells, got {rows} × {cols}")]
    TooSmall {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
    /// A band's length is not rows × cols.
    #[error("DEM {what} has {got} values, {rows} × {cols} needed")]
    LengthMismatch {
        /// Which band.
        what: &'static str,
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// Values given.
        got: usize,
    },
    /// A bad georeference.
    #[error("DEM {what} must be finite (and the cell size positive)")]
    BadGeoreference {
        /// Which field.
        what: &'static str,
    },
    /// A negative or infinite σ.
    #[error("DEM sigma at cell ({row}, {col}) is {value} (needs ≥ 0 or NaN)")]
    BadSigma {
        /// Row.
        row: usize,
        /// Column.
        col: usize,
        /// The value.
        value: f32,
    },
    /// An infinite elevation (holes are NaN).
    #[error("DEM elevation at cell ({row}, {col}) is infinite (holes must be NaN)")]
    InfiniteElevation {
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
}

/// Where the raster lies in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Georef {
    /// World x (north) of the raster's north edge, metres.
    pub north_edge: f64,
    /// World y (east) of the raster's west edge, metres.
    pub west_edge: f64,
    /// Cell side, metres.
    pub cell: f64,
}

/// A DEM raster (module doc for the conventions).
#[derive(Debug, Clone, PartialEq)]
pub struct Dem {
    rows: usize,
    cols: usize,
    georef: Georef,
    elevation: Vec<f32>,
    sigma: Option<Vec<f32>>,
}

/// Bilinear weights `[w00, w10, w01, w11]` for fractions `u` (along rows) and `v` (along
/// columns): the one formula every sampler in this crate uses, so that a search and its
/// brute-force reference give the same bits.
#[inline]
pub fn bilinear_weights(u: f64, v: f64) -> [f64; 4] {
    [(1.0 - u) * (1.0 - v), u * (1.0 - v), (1.0 - u) * v, u * v]
}

impl Dem {
    /// A DEM from row-major elevations (NaN = hole).
    ///
    /// # Errors
    /// [`DemError`].
    pub fn new(
        rows: usize,
        cols: usize,
        georef: Georef,
        elevation: Vec<f32>,
    ) -> Result<Self, DemError> {
        if rows < 2 || cols < 2 {
            return Err(DemError::TooSmall { rows, cols });
        }
        if elevation.len() != rows * cols {
            return Err(DemError::LengthMismatch {
                what: "elevation",
                rows,
                cols,
                got: elevation.len(),
            });
        }
        if !(georef.north_edge.is_finite() && georef.west_edge.is_finite()) {
            return Err(DemError::BadGeoreference { what: "origin" });
        }
        if !(georef.cell.is_finite() && georef.cell > 0.0) {
            return Err(DemError::BadGeoreference { what: "cell size" });
        }
        if let Some(k) = elevation.iter().position(|h| h.is_infinite()) {
            return Err(DemError::InfiniteElevation {
                row: k / cols,
                col: k % cols,
            });
        }
        Ok(Self {
            rows,
            cols,
            georef,
            elevation,
            sigma: None,
        })
    }

    /// Attaches a σ raster (metres, same grid; NaN where unknown).
    ///
    /// # Errors
    /// [`DemError::LengthMismatch`] or [`DemError::BadSigma`].
    pub fn with_sigma(mut self, sigma: Vec<f32>) -> Result<Self, DemError> {
        if sigma.len() != self.rows * self.cols {
            return Err(DemError::LengthMismatch {
                what: "sigma",
                rows: self.rows,
                cols: self.cols,
                got: sigma.len(),
            });
        }
        if let Some(k) = sigma.iter().position(|s| s.is_infinite() || *s < 0.0) {
            return Err(DemError::BadSigma {
                row: k / self.cols,
                col: k % self.cols,
                value: sigma[k],
            });
        }
        self.sigma = Some(sigma);
        Ok(self)
    }

    /// Rows (north to south).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns (west to east).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The georeference.
    pub fn georef(&self) -> Georef {
        self.georef
    }

    /// Cell side, metres.
    pub fn cell(&self) -> f64 {
        self.georef.cell
    }

    /// Row-major elevations (NaN = hole).
    pub fn elevation(&self) -> &[f32] {
        &self.elevation
    }

    /// Row-major σ, if any.
    pub fn sigma(&self) -> Option<&[f32]> {
        self.sigma.as_deref()
    }

    /// Elevation of cell `(r, c)` (NaN for a hole); the caller keeps `r < rows`, `c < cols`.
    #[inline]
    pub fn at(&self, r: usize, c: usize) -> f32 {
        self.elevation[r * self.cols + c]
    }

    /// World plan position `(x, y)` of the centre of cell `(r, c)`.
    #[inline]
    pub fn cell_centre(&self, r: usize, c: usize) -> (f64, f64) {
        let g = &self.georef;
        (
            g.north_edge - (r as f64 + 0.5) * g.cell,
            g.west_edge + (c as f64 + 0.5) * g.cell,
        )
    }

    /// Continuous grid coordinates `(gr, gc)` of a world plan position (module doc).
    #[inline]
    pub fn grid_coords(&self, x: f64, y: f64) -> (f64, f64) {
        let g = &self.georef;
        (
            (g.north_edge - x) / g.cell - 0.5,
            (y - g.west_edge) / g.cell - 0.5,
        )
    }

    /// Integer cell and fractions of continuous grid coordinates, `None` outside the hull of
    /// the cell centres.
    #[inline]
    fn split(&self, gr: f64, gc: f64) -> Option<(usize, usize, f64, f64)> {
        let (max_r, max_c) = ((self.rows - 1) as f64, (self.cols - 1) as f64);
        if !(gr >= 0.0 && gc >= 0.0 && gr <= max_r && gc <= max_c) {
            return None;
        }
        let r = (gr.floor() as usize).min(self.rows - 2);
        let c = (gc.floor() as usize).min(self.cols - 2);
        Some((r, c, gr - r as f64, gc - c as f64))
    }

    /// Bilinear elevation at continuous grid coordinates; `None` outside or on a hole.
    #[inline]
    pub fn sample_grid(&self, gr: f64, gc: f64) -> Option<f64> {
        let (r, c, u, v) = self.split(gr, gc)?;
        let h = self.sample_cell_weights(r, c, &bilinear_weights(u, v));
        h.is_finite().then_some(h)
    }

    /// `w00·h(r,c) + w10·h(r+1,c) + w01·h(r,c+1) + w11·h(r+1,c+1)` in this order (NaN if a
    /// hole is involved); the caller keeps `r + 1 < rows`, `c + 1 < cols`.
    #[inline]
    pub fn sample_cell_weights(&self, r: usize, c: usize, w: &[f64; 4]) -> f64 {
        let k = r * self.cols + c;
        let e = &self.elevation;
        w[0] * e[k] as f64
            + w[1] * e[k + self.cols] as f64
            + w[2] * e[k + 1] as f64
            + w[3] * e[k + self.cols + 1] as f64
    }

    /// Bilinear elevation at a world plan position; `None` outside or on a hole.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let (gr, gc) = self.grid_coords(x, y);
        self.sample_grid(gr, gc)
    }

    /// σ of the bilinear elevation at a world plan position, `√Σ wₖ² σₖ²` (independent
    /// cells); `None` without a σ raster, outside, or where a σ is NaN.
    pub fn sample_sigma(&self, x: f64, y: f64) -> Option<f64> {
        let s = self.sigma.as_ref()?;
        let (gr, gc) = self.grid_coords(x, y);
        let (r, c, u, v) = self.split(gr, gc)?;
        let w = bilinear_weights(u, v);
        let k = r * self.cols + c;
        let idx = [k, k + self.cols, k + 1, k + self.cols + 1];
        let var: f64 = (0..4).map(|i| (w[i] * s[idx[i]] as f64).powi(2)).sum();
        var.is_finite().then(|| var.sqrt())
    }

    /// Number of hole (NaN) cells.
    pub fn holes(&self) -> usize {
        self.elevation.iter().filter(|h| h.is_nan()).count()
    }

    /// Minimum and maximum elevation over the valid cells (`None` if all are holes).
    pub fn elevation_range(&self) -> Option<(f32, f32)> {
        let (lo, hi) = self
            .elevation
            .iter()
            .filter(|h| !h.is_nan())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            });
        (lo <= hi).then_some((lo, hi))
    }

    /// A DEM on the same grid from a function of the cell-centre plan position (`None` =
    /// hole); e.g. to sample an analytic or simulated surface.
    ///
    /// # Errors
    /// [`DemError`] as [`Dem::new`].
    pub fn from_fn(
        rows: usize,
        cols: usize,
        georef: Georef,
        mut f: impl FnMut(f64, f64) -> Option<f64>,
    ) -> Result<Self, DemError> {
        let mut e = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                let x = georef.north_edge - (r as f64 + 0.5) * georef.cell;
                let y = georef.west_edge + (c as f64 + 0.5) * georef.cell;
                e.push(f(x, y).map_or(f32::NAN, |h| h as f32));
            }
        }
        Self::new(rows, cols, georef, e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g() -> Georef {
        Georef {
            north_edge: 2.0,
            west_edge: -1.0,
            cell: 0.5,
        }
    }

    #[test]
    fn axes_and_bilinear() {
        // h = 10 + x + 2 y at cell centres; bilinear reproduces a plane exactly.
        let dem = Dem::from_fn(4, 5, g(), |x, y| Some(10.0 + x + 2.0 * y)).unwrap();
        assert_eq!(dem.cell_centre(0, 0), (1.75, -0.75));
        assert_eq!(dem.cell_centre(3, 4), (0.25, 1.25));
        let (gr, gc) = dem.grid_coords(1.75, -0.75);
        assert_eq!((gr, gc), (0.0, 0.0));
        for (x, y) in [(1.0, 0.0), (0.3, 1.2), (1.75, -0.75), (0.25, 1.25)] {
            let h = dem.sample(x, y).unwrap();
            assert!((h - (10.0 + x + 2.0 * y)).abs() < 1e-5, "{x} {y} {h}");
        }
        assert_eq!(dem.sample(1.8, 0.0), None);
        assert_eq!(dem.sample(f64::NAN, 0.0), None);
    }

    #[test]
    fn holes_and_errors() {
        let mut e = vec![1.0f32; 9];
        e[4] = f32::NAN;
        let dem = Dem::new(3, 3, g(), e.clone()).unwrap();
        assert_eq!(dem.holes(), 1);
        // Any sample touching the centre cell is a hole.
        let (x, y) = dem.cell_centre(1, 1);
        assert_eq!(dem.sample(x + 0.1, y + 0.1), None);
        let (x0, y0) = dem.cell_centre(0, 0);
        assert_eq!(dem.sample(x0, y0), None); // (0,0)'s bilinear cell includes (1,1)
        assert!(matches!(
            Dem::new(1, 3, g(), vec![0.0; 3]),
            Err(DemError::TooSmall { .. })
        ));
        assert!(matches!(
            Dem::new(3, 3, g(), vec![0.0; 8]),
            Err(DemError::LengthMismatch { got: 8, .. })
        ));
        let mut bad = g();
        bad.cell = 0.0;
        assert!(matches!(
            Dem::new(3, 3, bad, vec![0.0; 9]),
            Err(DemError::BadGeoreference { .. })
        ));
        e[4] = f32::INFINITY;
        assert!(matches!(
            Dem::new(3, 3, g(), e),
            Err(DemError::InfiniteElevation { row: 1, col: 1 })
        ));
        let ok = Dem::new(3, 3, g(), vec![0.0; 9]).unwrap();
        assert!(matches!(
            ok.clone().with_sigma(vec![-1.0; 9]),
            Err(DemError::BadSigma { .. })
        ));
        let s = ok.with_sigma(vec![0.02; 9]).unwrap();
        let (x, y) = s.cell_centre(1, 1);
        // Midway between four cells: σ/2.
        let sm = s.sample_sigma(x - 0.25, y + 0.25).unwrap();
        assert!((sm - 0.01).abs() < 1e-9, "{sm}");
    }
}
