//! Gridding a point cloud with covariances into a DEM: per-cell elevation and σ.
//!
//! # Problem
//!
//! Points `p_world` (world NED: x north, y east, z down; elevation `h = −z`) from dense
//! stereo, each with a 3 × 3 covariance `Σ` in the same frame, and a north-up grid of square
//! cells ([`GridSpec`], default cell 2 cm, seed 002). Wanted: the elevation of every cell
//! and its 1-σ uncertainty; no-data (NaN) where nothing was measured.
//!
//! # Method
//!
//! Each point falls in the cell that contains its plan position `(x, y)`; `var(h_i) = Σ_zz`.
//! - [`GridMethod::WeightedMean`]: the inverse-variance weighted mean
//!   `ĥ = Σ w_i h_i / Σ w_i`, `w_i = 1 / var(h_i)`. Its propagated variance is `1 / Σ w_i`;
//!   the spread within the cell enters through the Birge ratio `χ² / (n − 1)` with
//!   `χ² = Σ w_i (h_i − ĥ)²` (the variance is scaled by it when it exceeds 1, i.e. when the
//!   points scatter more than their covariances say). Each point may also carry a
//!   *correlated* variance (a camera-pose error shared by all points of an image,
//!   [`GridPoint::common_var_h`]) that averaging does not reduce: its weighted mean is added.
//!   `σ² = (1 / Σ w) · max(1, χ²/(n − 1)) + Σ w_i c_i / Σ w_i`.
//! - [`GridMethod::Median`]: the median of the `h_i` (robust to stray points); σ is the
//!   weighted mean's σ with the spread measured by the MAD (`1.4826 · MAD`), times the
//!   median's efficiency factor `√(π/2)`.
//! - [`GridMethod::Kriging`]: the weighted means of the cells are the data of ordinary
//!   kriging with a fitted variogram ([`crate::variogram`], [`crate::kriging`]); the kriging
//!   variance (plus the kriging-weighted correlated variance of the data) is σ², and cells
//!   without points within the kriging neighbourhood stay holes.
//!
//! Optional small-hole filling ([`GridOptions::fill_radius_cells`]): a hole with valid cells
//! in all four quadrants within the radius gets their inverse-distance weighted mean, σ
//! from their σ and their spread. It never extrapolates past the data's edge.
//!
//! # Conventions and failure modes
//!
//! The grid follows [`crate::dem`] (rows southwards, columns eastwards, values at cell
//! centres). [`GridError`] for an empty input, no finite point inside the grid, a bad grid
//! or option; points with a non-finite coordinate or covariance (or `Σ_zz ≤ 0`) are skipped
//! and counted in [`GridStats`]. Deterministic: the cells are independent and every sum runs
//! in the input order.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::dem::{Dem, DemError, Georef};
use crate::kriging::{KrigingError, KrigingOptions, krige_grid};
use crate::variogram::VariogramModel;

/// Largest grid [`grid_points`] accepts (cells).
pub const MAX_CELLS: usize = 100_000_000;

/// One input point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPoint {
    /// Position, world NED, metres.
    pub p_world: Vector3<f64>,
    /// Its covariance (world frame), m².
    pub cov_world: Matrix3<f64>,
    /// Variance of `h` (m²) that this point shares with its neighbours (e.g. from the
    /// camera pose) and that averaging does not reduce; 0 if unknown.
    pub common_var_h: f64,
}

impl GridPoint {
    /// A point without a correlated part.
    pub fn new(p_world: Vector3<f64>, cov_world: Matrix3<f64>) -> Self {
        Self {
            p_world,
            cov_world,
            common_var_h: 0.0,
        }
    }
}

/// How a cell's elevation is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GridMethod {
    /// Inverse-variance weighted mean.
    #[default]
    WeightedMean,
    /// Median.
    Median,
    /// Ordinary kriging of the cell means with a fitted variogram.
    Kriging,
}

impl GridMethod {
    /// The name used in files and on the command line.
    pub fn key(self) -> &'static str {
        match self {
            Self::WeightedMean => "weighted-mean",
            Self::Median => "median",
            Self::Kriging => "kriging",
        }
    }
}

/// A north-up grid of square cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Where it lies.
    pub georef: Georef,
    /// Rows (north to south).
    pub rows: usize,
    /// Columns (west to east).
    pub cols: usize,
}

impl GridSpec {
    /// The grid of `cell`-sized cells covering the square of half-width `half_m` around
    /// `(x, y)`, its edges on multiples of the cell size (so DEMs of different stations
    /// share cell boundaries).
    ///
    /// # Errors
    /// [`GridError::BadOption`] for a non-finite centre or a non-positive size.
    pub fn around(x: f64, y: f64, half_m: f64, cell: f64) -> Result<Self, GridError> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(GridError::BadOption {
                name: "centre",
                what: format!("({x}, {y}) is not finite"),
            });
        }
        if !(cell.is_finite() && cell > 0.0 && half_m.is_finite() && half_m >= cell) {
            return Err(GridError::BadOption {
                name: "cell / half size",
                what: format!("cell {cell} m, half size {half_m} m (need 0 < cell ≤ half size)"),
            });
        }
        let north = ((x + half_m) / cell).ceil() * cell;
        let south = ((x - half_m) / cell).floor() * cell;
        let west = ((y - half_m) / cell).floor() * cell;
        let east = ((y + half_m) / cell).ceil() * cell;
        let rows = ((north - south) / cell).round() as usize;
        let cols = ((east - west) / cell).round() as usize;
        Ok(Self {
            georef: Georef {
                north_edge: north,
                west_edge: west,
                cell,
            },
            rows,
            cols,
        })
    }

    /// The cell `(row, col)` holding plan position `(x, y)`, if inside.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let r = (self.georef.north_edge - x) / self.georef.cell;
        let c = (y - self.georef.west_edge) / self.georef.cell;
        (r >= 0.0 && c >= 0.0 && r < self.rows as f64 && c < self.cols as f64)
            .then_some((r as usize, c as usize))
    }

    /// Centre `(x, y)` of cell `(r, c)`.
    pub fn centre(&self, r: usize, c: usize) -> (f64, f64) {
        (
            self.georef.north_edge - (r as f64 + 0.5) * self.georef.cell,
            self.georef.west_edge + (c as f64 + 0.5) * self.georef.cell,
        )
    }
}

/// Options of [`grid_points`].
#[derive(Debug, Clone, PartialEq)]
pub struct GridOptions {
    /// Cell method.
    pub method: GridMethod,
    /// Cells with fewer points are holes.
    pub min_points: usize,
    /// Fill holes with valid cells in all four quadrants within this many cells (0: no
    /// filling).
    pub fill_radius_cells: usize,
    /// Kriging options ([`GridMethod::Kriging`]).
    pub kriging: KrigingOptions,
}

impl Default for GridOptions {
    fn default() -> Self {
        Self {
            method: GridMethod::WeightedMean,
            min_points: 1,
            fill_radius_cells: 0,
            kriging: KrigingOptions::default(),
        }
    }
}

/// Why points cannot be gridded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// No points at all.
    #[error("no points to grid")]
    Empty,
    /// No finite point falls inside the grid.
    #[error(
        "none of the {finite} finite points falls inside the grid ({skipped} non-finite skipped)"
    )]
    NoOverlap {
        /// Finite points given.
        finite: usize,
        /// Non-finite points skipped.
        skipped: usize,
    },
    /// A bad option or grid.
    #[error("invalid {name}: {what}")]
    BadOption {
        /// Which.
        name: &'static str,
        /// Why.
        what: String,
    },
    /// The raster could not be made.
    #[error(transparent)]
    Dem(#[from] DemError),
    /// Kriging failed.
    #[error(transparent)]
    Kriging(#[from] KrigingError),
}

/// What [`grid_points`] did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct GridStats {
    /// Points given.
    pub points: usize,
    /// Points used (finite, inside the grid).
    pub used: usize,
    /// Points skipped for a non-finite coordinate or covariance or `Σ_zz ≤ 0`.
    pub skipped_non_finite: usize,
    /// Finite points outside the grid.
    pub outside: usize,
    /// Cells with an elevation before hole filling.
    pub cells_measured: usize,
    /// Holes filled by kriging or hole filling.
    pub cells_filled: usize,
    /// Holes left.
    pub holes: usize,
    /// The variogram fitted for kriging.
    pub variogram: Option<VariogramModel>,
}

/// Per-cell aggregate of the weighted mean (the kriging data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMean {
    /// Elevation, metres.
    pub h: f64,
    /// Its variance from errors independent between cells, m².
    pub var: f64,
    /// Its variance from errors shared with the neighbouring cells (camera poses), m².
    pub common_var: f64,
}

/// Grids `points` on `grid` (module docs).
///
/// # Errors
/// [`GridError`].
pub fn grid_points(
    points: &[GridPoint],
    grid: &GridSpec,
    opts: &GridOptions,
) -> Result<(Dem, GridStats), GridError> {
    if points.is_empty() {
        return Err(GridError::Empty);
    }
    if grid.rows < 2 || grid.cols < 2 {
        return Err(GridError::BadOption {
            name: "grid",
            what: format!("{} × {} cells (need at least 2 × 2)", grid.rows, grid.cols),
        });
    }
    if grid.rows.saturating_mul(grid.cols) > MAX_CELLS {
        return Err(GridError::BadOption {
            name: "grid",
            what: format!("{} × {} cells (at most {MAX_CELLS})", grid.rows, grid.cols),
        });
    }
    if opts.min_points == 0 {
        return Err(GridError::BadOption {
            name: "min_points",
            what: "must be at least 1".into(),
        });
    }
    let mut stats = GridStats {
        points: points.len(),
        ..GridStats::default()
    };
    // Bucket the points by cell (counting sort keeps the input order within a cell).
    let n_cells = grid.rows * grid.cols;
    let mut cell_of = vec![usize::MAX; points.len()];
    let mut count = vec![0u32; n_cells + 1];
    for (i, p) in points.iter().enumerate() {
        let ok = p.p_world.iter().all(|v| v.is_finite())
            && p.cov_world.iter().all(|v| v.is_finite())
            && p.cov_world[(2, 2)] > 0.0
            && p.common_var_h.is_finite()
            && p.common_var_h >= 0.0;
        if !ok {
            stats.skipped_non_finite += 1;
            continue;
        }
        match grid.cell_of(p.p_world.x, p.p_world.y) {
            Some((r, c)) => {
                let k = r * grid.cols + c;
                cell_of[i] = k;
                count[k + 1] += 1;
                stats.used += 1;
            }
            None => stats.outside += 1,
        }
    }
    if stats.used == 0 {
        return Err(GridError::NoOverlap {
            finite: points.len() - stats.skipped_non_finite,
            skipped: stats.skipped_non_finite,
        });
    }
    for k in 0..n_cells {
        count[k + 1] += count[k];
    }
    let start = count.clone();
    let mut fill = count;
    let mut order = vec![0u32; stats.used];
    for (i, &k) in cell_of.iter().enumerate() {
        if k != usize::MAX {
            order[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
    }
    let method = opts.method;
    let min_points = opts.min_points;
    // (h, independent variance, correlated variance) per cell.
    let cells: Vec<(f64, f64, f64)> = (0..n_cells)
        .into_par_iter()
        .map(|k| {
            let idx = &order[start[k] as usize..start[k + 1] as usize];
            if idx.len() < min_points {
                return (f64::NAN, f64::NAN, f64::NAN);
            }
            match method {
                GridMethod::Median => cell_median(points, idx),
                _ => cell_weighted_mean(points, idx),
            }
        })
        .collect();
    let mut elevation: Vec<f32> = cells.iter().map(|c| c.0 as f32).collect();
    let mut sigma: Vec<f32> = cells.iter().map(|c| (c.1 + c.2).sqrt() as f32).collect();
    stats.cells_measured = elevation.iter().filter(|h| !h.is_nan()).count();
    if method == GridMethod::Kriging {
        let data: Vec<Option<CellMean>> = cells
            .iter()
            .map(|&(h, var, common_var)| (!h.is_nan()).then_some(CellMean { h, var, common_var }))
            .collect();
        let k = krige_grid(&data, grid.rows, grid.cols, grid.georef.cell, &opts.kriging)?;
        elevation = k.elevation;
        sigma = k.sigma;
        stats.variogram = Some(k.model);
    }
    if opts.fill_radius_cells > 0 {
        fill_small_holes(
            &mut elevation,
            &mut sigma,
            grid.rows,
            grid.cols,
            opts.fill_radius_cells,
        );
    }
    let valid = elevation.iter().filter(|h| !h.is_nan()).count();
    stats.cells_filled = valid.saturating_sub(stats.cells_measured);
    stats.holes = n_cells - valid;
    let dem = Dem::new(grid.rows, grid.cols, grid.georef, elevation)?.with_sigma(sigma)?;
    Ok((dem, stats))
}

/// Weighted mean of one cell's points and its independent and correlated variances (module
/// docs).
fn cell_weighted_mean(points: &[GridPoint], idx: &[u32]) -> (f64, f64, f64) {
    let (mut sw, mut swh, mut swc) = (0.0, 0.0, 0.0);
    for &i in idx {
        let p = &points[i as usize];
        let w = 1.0 / p.cov_world[(2, 2)];
        sw += w;
        swh += w * -p.p_world.z;
        swc += w * p.common_var_h;
    }
    let h = swh / sw;
    let n = idx.len();
    let mut var = 1.0 / sw;
    if n > 1 {
        let chi2: f64 = idx
            .iter()
            .map(|&i| {
                let p = &points[i as usize];
                (-p.p_world.z - h).powi(2) / p.cov_world[(2, 2)]
            })
            .sum();
        var *= (chi2 / (n - 1) as f64).max(1.0);
    }
    (h, var, swc / sw)
}

/// Median of one cell's points and its independent and correlated variances (module docs).
fn cell_median(points: &[GridPoint], idx: &[u32]) -> (f64, f64, f64) {
    let mut h: Vec<f64> = idx.iter().map(|&i| -points[i as usize].p_world.z).collect();
    let med = median(&mut h);
    let (mut sw, mut swc) = (0.0, 0.0);
    for &i in idx {
        let p = &points[i as usize];
        let w = 1.0 / p.cov_world[(2, 2)];
        sw += w;
        swc += w * p.common_var_h;
    }
    let n = idx.len() as f64;
    let mut var = 1.0 / sw;
    if idx.len() > 2 {
        let mut dev: Vec<f64> = h.iter().map(|v| (v - med).abs()).collect();
        let s = 1.4826 * median(&mut dev);
        var = var.max(s * s / n);
    }
    (med, var * std::f64::consts::FRAC_PI_2, swc / sw)
}

/// Median of a non-empty slice (mean of the two middle values for an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fills holes that have valid cells in all four quadrants within `radius` cells (module
/// docs); the values read are those before filling.
pub fn fill_small_holes(
    elevation: &mut [f32],
    sigma: &mut [f32],
    rows: usize,
    cols: usize,
    radius: usize,
) {
    let e0 = elevation.to_vec();
    let s0 = sigma.to_vec();
    let rad = radius as isize;
    let filled: Vec<Option<(f32, f32)>> = (0..rows * cols)
        .into_par_iter()
        .map(|k| {
            if !e0[k].is_nan() {
                return None;
            }
            let (r, c) = ((k / cols) as isize, (k % cols) as isize);
            let mut quadrant = [false; 4];
            let (mut sw, mut swh, mut sws2) = (0.0, 0.0, 0.0);
            let mut vals = Vec::new();
            for dr in -rad..=rad {
                for dc in -rad..=rad {
                    let d2 = dr * dr + dc * dc;
                    if d2 == 0 || d2 > rad * rad {
                        continue;
                    }
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= rows as isize || cc >= cols as isize {
                        continue;
                    }
                    let j = rr as usize * cols + cc as usize;
                    if e0[j].is_nan() {
                        continue;
                    }
                    let q = match (dr >= 0, dc > 0) {
                        (true, true) => 0,
                        (false, true) => 1,
                        (false, false) => 2,
                        (true, false) => 3,
                    };
                    quadrant[q] = true;
                    let w = 1.0 / d2 as f64;
                    let h = f64::from(e0[j]);
                    sw += w;
                    swh += w * h;
                    let s = f64::from(s0[j]);
                    sws2 += w * if s.is_nan() { 0.0 } else { s * s };
                    vals.push(h);
                }
            }
            if !quadrant.iter().all(|q| *q) {
                return None;
            }
            let h = swh / sw;
            let spread = vals.iter().map(|v| (v - h).powi(2)).sum::<f64>() / vals.len() as f64;
            Some((h as f32, (sws2 / sw + spread).sqrt() as f32))
        })
        .collect();
    for (k, f) in filled.into_iter().enumerate() {
        if let Some((h, s)) = f {
            elevation[k] = h;
            sigma[k] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    fn gauss(rng: &mut StdRng) -> f64 {
        // Box–Muller (no rand_distr dependency here).
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    fn iso(s: f64) -> Matrix3<f64> {
        Matrix3::identity() * s * s
    }

    /// Points on the plane h = a + b x + c y, `per_cell` jittered points per cell.
    fn plane_points(grid: &GridSpec, per_cell: usize, noise: f64, seed: u64) -> Vec<GridPoint> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut pts = vec![];
        let cell = grid.georef.cell;
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let (x0, y0) = grid.centre(r, c);
                for k in 0..per_cell {
                    // Symmetric offsets about the centre, so a plane's mean is its centre value.
                    let s = if k % 2 == 0 { 1.0 } else { -1.0 };
                    let (dx, dy) = (s * 0.3 * cell, s * 0.2 * cell);
                    let (x, y) = (x0 + dx, y0 + dy);
                    let h = plane(x, y) + noise * gauss(&mut rng);
                    pts.push(GridPoint::new(Vector3::new(x, y, -h), iso(noise.max(1e-4))));
                }
            }
        }
        pts
    }

    fn plane(x: f64, y: f64) -> f64 {
        0.3 + 0.1 * x - 0.05 * y
    }

    #[test]
    fn a_noise_free_slope_is_reproduced_by_every_method() {
        let grid = GridSpec::around(1.0, 2.0, 0.2, 0.02).unwrap();
        assert_eq!((grid.rows, grid.cols), (20, 20));
        let pts = plane_points(&grid, 4, 0.0, 1);
        for method in [
            GridMethod::WeightedMean,
            GridMethod::Median,
            GridMethod::Kriging,
        ] {
            let opts = GridOptions {
                method,
                ..GridOptions::default()
            };
            let (dem, stats) = grid_points(&pts, &grid, &opts).unwrap();
            assert_eq!(stats.used, pts.len());
            assert_eq!(stats.holes, 0);
            for r in 0..dem.rows() {
                for c in 0..dem.cols() {
                    let (x, y) = dem.cell_centre(r, c);
                    let e = (f64::from(dem.at(r, c)) - plane(x, y)).abs();
                    assert!(e < 1e-5, "{method:?} ({r}, {c}): {e}");
                }
            }
        }
    }

    #[test]
    fn weighted_mean_sigma_is_consistent_by_monte_carlo() {
        // 3 points per cell with σ 1, 2 and 4 mm: σ_mean = (1 + 1/4 + 1/16)^-½ mm.
        let grid = GridSpec::around(0.0, 0.0, 0.5, 0.02).unwrap();
        let mut rng = StdRng::seed_from_u64(7);
        let sig = [0.001, 0.002, 0.004];
        let mut pts = vec![];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let (x, y) = grid.centre(r, c);
                for s in sig {
                    let h = 0.1 + s * gauss(&mut rng);
                    pts.push(GridPoint::new(Vector3::new(x, y, -h), iso(s)));
                }
            }
        }
        let (dem, _) = grid_points(&pts, &grid, &GridOptions::default()).unwrap();
        let expected = (1.0f64 / (1e6 + 0.25e6 + 0.0625e6)).sqrt();
        let (mut se2, mut z2, mut n) = (0.0, 0.0, 0.0);
        let sigma = dem.sigma().unwrap();
        for (h, s) in dem.elevation().iter().zip(sigma) {
            let e = f64::from(*h) - 0.1;
            se2 += e * e;
            z2 += (e / f64::from(*s)).powi(2);
            n += 1.0;
            // σ is never below the propagated one (Birge ratio ≥ 1).
            assert!(f64::from(*s) >= expected * 0.999);
        }
        let rms = (se2 / n).sqrt();
        assert!((rms / expected - 1.0).abs() < 0.06, "{rms} vs {expected}");
        // The Birge inflation makes σ a little conservative on average, never optimistic.
        let rms_z = (z2 / n).sqrt();
        assert!(rms_z > 0.75 && rms_z < 1.05, "rms(err/σ) = {rms_z}");
    }

    #[test]
    fn correlated_variance_is_added_not_averaged() {
        let grid = GridSpec::around(0.0, 0.0, 0.05, 0.02).unwrap();
        let mut pts = plane_points(&grid, 16, 0.0, 3);
        for p in &mut pts {
            p.cov_world = iso(0.004);
            p.common_var_h = 0.003f64.powi(2);
        }
        let (dem, _) = grid_points(&pts, &grid, &GridOptions::default()).unwrap();
        let s = f64::from(dem.sigma().unwrap()[0]);
        let expect = (0.004f64.powi(2) / 16.0 + 0.003f64.powi(2)).sqrt();
        assert!((s - expect).abs() < 1e-6, "{s} vs {expect}");
    }

    #[test]
    fn median_rejects_a_stray_point() {
        let grid = GridSpec::around(0.0, 0.0, 0.05, 0.02).unwrap();
        let mut pts = plane_points(&grid, 5, 0.0, 4);
        pts[0].p_world.z -= 0.5; // one point 0.5 m too high in cell 0
        let opts = GridOptions {
            method: GridMethod::Median,
            ..GridOptions::default()
        };
        let (dem, _) = grid_points(&pts, &grid, &opts).unwrap();
        let (r, c) = grid.cell_of(pts[0].p_world.x, pts[0].p_world.y).unwrap();
        let (x, y) = grid.centre(r, c);
        // The median of the 4 good points and 1 bad one is a good point (≤ 0.3 cell slope).
        assert!((f64::from(dem.at(r, c)) - plane(x, y)).abs() < 1e-3);
        let (wm, _) = grid_points(&pts, &grid, &GridOptions::default()).unwrap();
        assert!((f64::from(wm.at(r, c)) - plane(x, y)).abs() > 0.05);
        // The mean's σ saw the spread.
        assert!(wm.sigma().unwrap()[r * grid.cols + c] > 0.05);
    }

    #[test]
    fn holes_are_nan_and_small_ones_can_be_filled() {
        let grid = GridSpec::around(0.0, 0.0, 0.2, 0.02).unwrap();
        let mut pts = plane_points(&grid, 2, 0.0, 5);
        // Empty the cell (5, 5) and the whole last row.
        pts.retain(|p| {
            let (r, c) = grid.cell_of(p.p_world.x, p.p_world.y).unwrap();
            !((r, c) == (5, 5) || r == grid.rows - 1)
        });
        let (dem, stats) = grid_points(&pts, &grid, &GridOptions::default()).unwrap();
        assert!(dem.at(5, 5).is_nan());
        assert_eq!(stats.holes, 1 + grid.cols);
        let opts = GridOptions {
            fill_radius_cells: 2,
            ..GridOptions::default()
        };
        let (f, stats) = grid_points(&pts, &grid, &opts).unwrap();
        let (x, y) = grid.centre(5, 5);
        assert!((f64::from(f.at(5, 5)) - plane(x, y)).abs() < 1e-4);
        assert!(f.sigma().unwrap()[5 * grid.cols + 5].is_finite());
        // The edge row has no data to its south: not extrapolated.
        assert!(f.at(grid.rows - 1, 3).is_nan());
        assert_eq!(stats.cells_filled, 1);
    }

    #[test]
    fn bad_input_is_typed_and_non_finite_points_are_counted() {
        let grid = GridSpec::around(0.0, 0.0, 0.1, 0.02).unwrap();
        let opts = GridOptions::default();
        assert_eq!(
            grid_points(&[], &grid, &opts).unwrap_err(),
            GridError::Empty
        );
        let far = GridPoint::new(Vector3::new(100.0, 0.0, 0.0), iso(0.01));
        let nan = GridPoint::new(Vector3::new(f64::NAN, 0.0, 0.0), iso(0.01));
        assert_eq!(
            grid_points(&[far, nan], &grid, &opts).unwrap_err(),
            GridError::NoOverlap {
                finite: 1,
                skipped: 1
            }
        );
        let good = GridPoint::new(Vector3::new(0.001, 0.001, -0.2), iso(0.01));
        let (dem, stats) = grid_points(&[far, nan, good], &grid, &opts).unwrap();
        assert_eq!(
            (stats.used, stats.skipped_non_finite, stats.outside),
            (1, 1, 1)
        );
        assert_eq!(dem.holes(), grid.rows * grid.cols - 1);
        assert!(GridSpec::around(0.0, 0.0, 0.01, 0.02).is_err());
        let huge = GridSpec::around(0.0, 0.0, 1000.0, 0.01).unwrap();
        assert!(matches!(
            grid_points(&[good], &huge, &opts),
            Err(GridError::BadOption { name: "grid", .. })
        ));
        assert!(GridSpec::around(f64::NAN, 0.0, 1.0, 0.02).is_err());
    }
}
