//! Ordinary kriging in a local neighbourhood, with measurement error and the kriging
//! variance as σ.
//!
//! # Problem
//!
//! Data `z_i = S(x_i) + e_i` at plan positions `x_i` (here: the weighted-mean elevations of
//! the DEM cells that hold points, [`crate::gridding`]), with known error variances
//! `v_i = var(e_i)`, and a fitted variogram of `S` ([`crate::variogram`]). Wanted: the best
//! linear unbiased estimate of `S` at every cell centre and its variance (seed 002 grids its
//! DEM by kriging).
//!
//! # Method
//!
//! Ordinary kriging (Cressie 1993, §3.2; with measurement error §3.2.1) in covariance form,
//! `C(h) = c (1 − ρ(h))` for `h > 0`, `C(0) = c₀ˢ + c`, where `c₀ˢ` is the part of the fitted
//! nugget that is not measurement error (`max(0, c₀ − median v_i)`):
//! `[A 1; 1ᵀ 0] [λ; μ] = [b; 1]`, `A_ij = C(|x_i − x_j|) + δ_ij v_i`, `b_i = C(|x_i − x₀|)`;
//! the estimate is `Σ λ_i z_i`, its variance `C(0) − λᵀb − μ`, plus `Σ λ_i c_i` for the data's
//! correlated error variances `c_i` (camera poses shared by neighbouring cells, which the
//! kriging system treats as independent and would otherwise average away). `A` is symmetric positive
//! definite, so the system is solved through its Cholesky factor: `A x = b`, `A y = 1`,
//! `μ = (1ᵀx − 1)/(1ᵀy)`, `λ = x − μ y`. The neighbourhood is the `neighbours` nearest data
//! cells within `radius_cells` (offsets pre-sorted by distance, so no search tree is
//! needed); cells run in parallel (rayon). A cell without data is estimated only when its
//! neighbours surround it (data in at least three of the four quadrants), so kriging fills
//! holes but never extrapolates past the data's edge.
//!
//! With `v_i = 0` kriging is an exact interpolator (the estimate at a data point is its
//! value, variance 0); with `v_i > 0` it filters the noise.
//!
//! # Failure modes
//!
//! [`KrigingError`] for bad options or a variogram that cannot be fitted (too few data, a
//! constant field). Cells whose system is singular, or with fewer than `min_neighbours`
//! data, stay NaN.

use rayon::prelude::*;

use crate::gridding::CellMean;
use crate::variogram::{VariogramError, VariogramModel, empirical_variogram, fit_variogram};

/// Largest neighbourhood.
pub const MAX_NEIGHBOURS: usize = 32;

/// Options of ordinary kriging.
#[derive(Debug, Clone, PartialEq)]
pub struct KrigingOptions {
    /// Data cells used per estimate (nearest first), at most [`MAX_NEIGHBOURS`].
    pub neighbours: usize,
    /// Search radius, cells.
    pub radius_cells: usize,
    /// Fewer data in the neighbourhood leave the cell a hole.
    pub min_neighbours: usize,
    /// Largest lag of the empirical variogram, cells.
    pub max_lag_cells: usize,
    /// Treat the data variances as measurement error (false: exact interpolation with the
    /// whole nugget in the signal).
    pub measurement_error: bool,
    /// Use this model instead of fitting one.
    pub model: Option<VariogramModel>,
}

impl Default for KrigingOptions {
    fn default() -> Self {
        Self {
            neighbours: 12,
            radius_cells: 4,
            min_neighbours: 3,
            max_lag_cells: 10,
            measurement_error: true,
            model: None,
        }
    }
}

/// Why kriging cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KrigingError {
    /// A bad option.
    #[error("invalid kriging option {name}: {what}")]
    BadOption {
        /// Which.
        name: &'static str,
        /// Why.
        what: String,
    },
    /// The variogram could not be fitted.
    #[error("variogram: {0}")]
    Variogram(#[from] VariogramError),
}

/// The kriged grid.
#[derive(Debug, Clone, PartialEq)]
pub struct KrigedGrid {
    /// Estimates, row-major, NaN = hole.
    pub elevation: Vec<f32>,
    /// Kriging σ, metres.
    pub sigma: Vec<f32>,
    /// The variogram used.
    pub model: VariogramModel,
}

fn check(opts: &KrigingOptions) -> Result<(), KrigingError> {
    if opts.neighbours == 0 || opts.neighbours > MAX_NEIGHBOURS {
        return Err(KrigingError::BadOption {
            name: "neighbours",
            what: format!("{} (need 1..={MAX_NEIGHBOURS})", opts.neighbours),
        });
    }
    if opts.radius_cells == 0 || opts.min_neighbours == 0 || opts.min_neighbours > opts.neighbours {
        return Err(KrigingError::BadOption {
            name: "radius_cells / min_neighbours",
            what: format!(
                "radius {} cells, min {} of {} neighbours",
                opts.radius_cells, opts.min_neighbours, opts.neighbours
            ),
        });
    }
    Ok(())
}

/// One datum of [`ordinary_kriging`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Datum {
    /// Plan position x, metres.
    pub x: f64,
    /// Plan position y, metres.
    pub y: f64,
    /// Value.
    pub z: f64,
    /// Independent measurement-error variance.
    pub var: f64,
    /// Error variance shared by all the data (fully correlated), added to the estimate's
    /// variance with the kriging weights.
    pub common_var: f64,
}

/// One ordinary-kriging estimate from `data` at `(x0, y0)`: `(estimate, variance)`, `None`
/// for a singular system. `nugget_signal` is `c₀ˢ` (module docs).
pub fn ordinary_kriging(
    data: &[Datum],
    x0: f64,
    y0: f64,
    model: &VariogramModel,
    nugget_signal: f64,
) -> Option<(f64, f64)> {
    let n = data.len();
    if n == 0 || n > MAX_NEIGHBOURS {
        return None;
    }
    let c00 = nugget_signal + model.sill;
    let cov = |h: f64| {
        if h <= 1e-12 { c00 } else { model.covariance(h) }
    };
    let mut a = [0.0f64; MAX_NEIGHBOURS * MAX_NEIGHBOURS];
    let mut b = [0.0f64; MAX_NEIGHBOURS];
    for i in 0..n {
        let di = &data[i];
        for j in 0..i {
            let dj = &data[j];
            let c = cov(((di.x - dj.x).powi(2) + (di.y - dj.y).powi(2)).sqrt());
            a[i * n + j] = c;
            a[j * n + i] = c;
        }
        a[i * n + i] = c00 + di.var;
        b[i] = cov(((di.x - x0).powi(2) + (di.y - y0).powi(2)).sqrt());
    }
    let rhs_b = b;
    if !cholesky_in_place(&mut a[..n * n], n) {
        return None;
    }
    let mut x = b;
    solve_in_place(&a[..n * n], n, &mut x[..n]);
    let mut y = [1.0f64; MAX_NEIGHBOURS];
    solve_in_place(&a[..n * n], n, &mut y[..n]);
    let (sx, sy): (f64, f64) = (x[..n].iter().sum(), y[..n].iter().sum());
    if sy.abs() < 1e-300 {
        return None;
    }
    let mu = (sx - 1.0) / sy;
    let (mut est, mut lb, mut common) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let l = x[i] - mu * y[i];
        est += l * data[i].z;
        lb += l * rhs_b[i];
        common += l * data[i].common_var;
    }
    let var = (c00 - lb - mu).max(0.0) + common.max(0.0);
    (est.is_finite() && var.is_finite()).then_some((est, var))
}

/// Cholesky `A = L Lᵀ` of a row-major `n × n` SPD matrix, `L` in the lower triangle.
fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place.
fn solve_in_place(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Fits the variogram of grid data (`None` = no data), origins subsampled so that about
/// 200 000 cells enter.
///
/// # Errors
/// [`VariogramError`].
pub fn fit_grid_variogram(
    data: &[Option<CellMean>],
    rows: usize,
    cols: usize,
    cell: f64,
    max_lag: usize,
) -> Result<VariogramModel, VariogramError> {
    let values: Vec<f64> = data.iter().map(|d| d.map_or(f64::NAN, |d| d.h)).collect();
    let n = data.iter().filter(|d| d.is_some()).count().max(1);
    let stride = ((n as f64 / 200_000.0).sqrt().ceil() as usize).max(1);
    let bins = empirical_variogram(&values, rows, cols, cell, max_lag, stride);
    fit_variogram(&bins)
}

/// Kriges every cell of a grid of cell means (module docs).
///
/// # Errors
/// [`KrigingError`].
pub fn krige_grid(
    data: &[Option<CellMean>],
    rows: usize,
    cols: usize,
    cell: f64,
    opts: &KrigingOptions,
) -> Result<KrigedGrid, KrigingError> {
    check(opts)?;
    let model = match opts.model {
        Some(m) => m,
        None => fit_grid_variogram(data, rows, cols, cell, opts.max_lag_cells.max(3))?,
    };
    let nugget_signal = if opts.measurement_error {
        let mut v: Vec<f64> = data.iter().flatten().map(|d| d.var).collect();
        v.sort_by(f64::total_cmp);
        let med = v.get(v.len() / 2).copied().unwrap_or(0.0);
        (model.nugget - med).max(0.0)
    } else {
        model.nugget
    };
    let rad = opts.radius_cells as isize;
    let mut offsets: Vec<(isize, isize)> = (-rad..=rad)
        .flat_map(|dr| (-rad..=rad).map(move |dc| (dr, dc)))
        .filter(|&(dr, dc)| dr * dr + dc * dc <= rad * rad)
        .collect();
    offsets.sort_by_key(|&(dr, dc)| (dr * dr + dc * dc, dr, dc));
    let out: Vec<(f32, f32)> = (0..rows * cols)
        .into_par_iter()
        .map(|k| {
            let (r, c) = ((k / cols) as isize, (k % cols) as isize);
            let mut nb = [Datum::default(); MAX_NEIGHBOURS];
            let mut n = 0;
            let mut quadrant = [false; 4];
            for &(dr, dc) in &offsets {
                let (rr, cc) = (r + dr, c + dc);
                if rr < 0 || cc < 0 || rr >= rows as isize || cc >= cols as isize {
                    continue;
                }
                let Some(d) = data[rr as usize * cols + cc as usize] else {
                    continue;
                };
                if dr != 0 || dc != 0 {
                    let q = match (dr >= 0, dc > 0) {
                        (true, true) => 0,
                        (false, true) => 1,
                        (false, false) => 2,
                        (true, false) => 3,
                    };
                    quadrant[q] = true;
                }
                let (var, common_var) = if opts.measurement_error {
                    (d.var, d.common_var)
                } else {
                    (0.0, 0.0)
                };
                // Local plan coordinates: x north (−row), y east (col), metres.
                nb[n] = Datum {
                    x: -(dr as f64) * cell,
                    y: dc as f64 * cell,
                    z: d.h,
                    var,
                    common_var,
                };
                n += 1;
                if n == opts.neighbours {
                    break;
                }
            }
            let has_own = data[k].is_some();
            if n < opts.min_neighbours || (!has_own && quadrant.iter().filter(|q| **q).count() < 3)
            {
                return (f32::NAN, f32::NAN);
            }
            match ordinary_kriging(&nb[..n], 0.0, 0.0, &model, nugget_signal) {
                Some((e, v)) => (e as f32, v.sqrt() as f32),
                None => (f32::NAN, f32::NAN),
            }
        })
        .collect();
    Ok(KrigedGrid {
        elevation: out.iter().map(|o| o.0).collect(),
        sigma: out.iter().map(|o| o.1).collect(),
        model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::variogram::VariogramKind;

    fn model() -> VariogramModel {
        VariogramModel {
            kind: VariogramKind::Spherical,
            nugget: 0.0,
            sill: 1e-4,
            range: 0.2,
        }
    }

    #[test]
    fn exact_at_data_points_and_unbiased_weights() {
        let d = |x, y, z| Datum {
            x,
            y,
            z,
            ..Datum::default()
        };
        let data = [
            d(0.0, 0.0, 1.0),
            d(0.05, 0.0, 1.2),
            d(0.0, 0.04, 0.9),
            d(-0.03, -0.02, 1.1),
        ];
        for d in &data {
            let (e, v) = ordinary_kriging(&data, d.x, d.y, &model(), 0.0).unwrap();
            assert!((e - d.z).abs() < 1e-9, "{e} vs {}", d.z);
            assert!(v < 1e-12);
        }
        // A common error adds its variance whatever the weights (they sum to 1).
        let shared: Vec<_> = data
            .iter()
            .map(|d| Datum {
                common_var: 4e-6,
                ..*d
            })
            .collect();
        let (_, v) = ordinary_kriging(&shared, 0.0, 0.0, &model(), 0.0).unwrap();
        assert!((v - 4e-6).abs() < 1e-12);
        // A constant field is reproduced anywhere (weights sum to 1), variance > 0 away.
        let flat: Vec<_> = data.iter().map(|p| Datum { z: 2.5, ..*p }).collect();
        let (e, v) = ordinary_kriging(&flat, 0.02, 0.02, &model(), 0.0).unwrap();
        assert!((e - 2.5).abs() < 1e-12 && v > 0.0);
        // Far from all data the variance tends to the sill (plus the mean's uncertainty).
        let (_, v) = ordinary_kriging(&data, 5.0, 5.0, &model(), 0.0).unwrap();
        assert!(v > 1e-4);
    }

    #[test]
    fn reproduces_a_smooth_field_and_fills_a_hole_with_a_consistent_sigma() {
        // A smooth field on a 40 × 40 grid; one hole in the middle; exact data.
        let (rows, cols, cell) = (40, 40, 0.02);
        let f = |r: usize, c: usize| {
            let (x, y) = (r as f64 * cell, c as f64 * cell);
            0.05 * (x * 9.0).sin() + 0.03 * (y * 7.0).cos()
        };
        let mut data: Vec<Option<CellMean>> = (0..rows * cols)
            .map(|k| {
                Some(CellMean {
                    h: f(k / cols, k % cols),
                    var: 0.0,
                    common_var: 0.0,
                })
            })
            .collect();
        for r in 18..21 {
            for c in 18..21 {
                data[r * cols + c] = None;
            }
        }
        let opts = KrigingOptions {
            measurement_error: false,
            ..KrigingOptions::default()
        };
        let g = krige_grid(&data, rows, cols, cell, &opts).unwrap();
        for r in 0..rows {
            for c in 0..cols {
                let k = r * cols + c;
                let e = (f64::from(g.elevation[k]) - f(r, c)).abs();
                if data[k].is_some() {
                    assert!(e < 1e-6, "data cell ({r}, {c}): {e}");
                } else {
                    // Hole cells (the field bends by up to ~3 mm across the 6-cm hole):
                    // interpolated within 3σ of the kriging variance.
                    assert!(e < 2.5e-3, "hole ({r}, {c}): {e}");
                    assert!(
                        e < 3.0 * f64::from(g.sigma[k]) + 1e-5,
                        "{e} vs σ {}",
                        g.sigma[k]
                    );
                }
            }
        }
    }

    #[test]
    fn noisy_data_are_filtered_below_their_own_noise() {
        use rand::rngs::StdRng;
        use rand::{RngExt, SeedableRng};
        let mut rng = StdRng::seed_from_u64(3);
        let (rows, cols, cell, s) = (60, 60, 0.02, 0.003);
        let f = |r: usize, c: usize| {
            0.01 * ((r as f64 * cell * 5.0).sin() + (c as f64 * cell * 4.0).cos())
        };
        let data: Vec<Option<CellMean>> = (0..rows * cols)
            .map(|k| {
                let u: f64 = rng.random::<f64>().max(1e-300);
                let g =
                    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * rng.random::<f64>()).cos();
                Some(CellMean {
                    h: f(k / cols, k % cols) + s * g,
                    var: s * s,
                    common_var: 0.0,
                })
            })
            .collect();
        let g = krige_grid(&data, rows, cols, cell, &KrigingOptions::default()).unwrap();
        let (mut e2, mut z2, mut n) = (0.0, 0.0, 0.0);
        for r in 5..rows - 5 {
            for c in 5..cols - 5 {
                let k = r * cols + c;
                let e = f64::from(g.elevation[k]) - f(r, c);
                e2 += e * e;
                z2 += (e / f64::from(g.sigma[k])).powi(2);
                n += 1.0;
            }
        }
        let rms = (e2 / n).sqrt();
        assert!(rms < 0.6 * s, "rms {rms} vs noise {s}");
        let rz = (z2 / n).sqrt();
        assert!(rz > 0.5 && rz < 1.5, "rms(err/σ) {rz}");
    }

    #[test]
    fn bad_options_are_typed() {
        let data = vec![None; 16];
        for o in [
            KrigingOptions {
                neighbours: 0,
                ..KrigingOptions::default()
            },
            KrigingOptions {
                neighbours: 99,
                ..KrigingOptions::default()
            },
            KrigingOptions {
                min_neighbours: 20,
                ..KrigingOptions::default()
            },
        ] {
            assert!(matches!(
                krige_grid(&data, 4, 4, 0.02, &o),
                Err(KrigingError::BadOption { .. })
            ));
        }
        assert!(matches!(
            krige_grid(&data, 4, 4, 0.02, &KrigingOptions::default()),
            Err(KrigingError::Variogram(_))
        ));
    }
}
