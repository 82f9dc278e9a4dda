//! Empirical semivariogram of gridded elevations and a fitted spherical or exponential model.
//!
//! # Problem
//!
//! Ordinary kriging ([`crate::kriging`]) needs the spatial covariance of the terrain: the
//! semivariogram `γ(h) = ½ E[(Z(x + h) − Z(x))²]`, estimated from the data and fitted by a
//! valid (conditionally negative definite) model.
//!
//! # Method
//!
//! - Empirical (Matheron's estimator): over the cells of a grid with data, every pair at an
//!   offset `(Δr, Δc)` with `0 < |Δ| ≤ max_lag` cells (half the offsets, each pair once; the
//!   origin cells subsampled by `stride` for speed) contributes `½ (z_i − z_j)²` to the
//!   distance bin of width one cell that holds `|Δ|·cell`.
//! - Models, with nugget `c₀`, partial sill `c` and range `a` (`h > 0`; `γ(0) = 0`):
//!   spherical `γ = c₀ + c (1.5 h/a − 0.5 (h/a)³)` for `h < a`, `c₀ + c` beyond;
//!   exponential `γ = c₀ + c (1 − exp(−3h/a))` (`a` the practical range).
//! - Fit: weighted least squares with Cressie's (1985) weights `N(h) / γ_model(h)²`. For a
//!   fixed range the model is linear in `(c₀, c)`; the range is searched on a log grid and
//!   refined by golden section, each step solving the 2 × 2 weighted normal equations with
//!   the weights of the previous iterate (three reweighting passes), `c₀, c ≥ 0`. The model
//!   with the smaller weighted residual wins ([`fit_variogram`]).
//!
//! # Failure modes
//!
//! [`VariogramError`] for fewer than three populated lag bins or a constant field (zero
//! variance). Results are deterministic.

use rayon::prelude::*;

/// A variogram model family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VariogramKind {
    /// Spherical.
    Spherical,
    /// Exponential (practical range).
    Exponential,
}

/// A fitted variogram model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VariogramModel {
    /// Family.
    pub kind: VariogramKind,
    /// Nugget `c₀`, m².
    pub nugget: f64,
    /// Partial sill `c`, m².
    pub sill: f64,
    /// Range `a`, metres.
    pub range: f64,
}

impl VariogramModel {
    /// `γ(h)` (0 at `h = 0`).
    pub fn gamma(&self, h: f64) -> f64 {
        if h <= 0.0 {
            return 0.0;
        }
        self.nugget + self.sill * self.shape(h)
    }

    /// The correlation part `ρ(h) ∈ [0, 1]`: `γ(h) = c₀ + c (1 − ρ(h))` for `h > 0`.
    pub fn shape(&self, h: f64) -> f64 {
        let t = h / self.range;
        match self.kind {
            VariogramKind::Spherical => {
                if t >= 1.0 {
                    1.0
                } else {
                    1.5 * t - 0.5 * t * t * t
                }
            }
            VariogramKind::Exponential => 1.0 - (-3.0 * t).exp(),
        }
    }

    /// Covariance of the signal without its nugget, `c (1 − shape(h))`.
    pub fn covariance(&self, h: f64) -> f64 {
        self.sill * (1.0 - self.shape(h))
    }
}

/// One lag bin of the empirical semivariogram.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LagBin {
    /// Mean pair distance, metres.
    pub h: f64,
    /// Semivariance, m².
    pub gamma: f64,
    /// Pairs.
    pub pairs: usize,
}

/// Why a variogram cannot be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VariogramError {
    /// Too few lag bins with pairs.
    #[error("too few lag bins with data: need {needed}, got {got}")]
    TooFewLags {
        /// Needed.
        needed: usize,
        /// Found.
        got: usize,
    },
    /// All values are equal.
    #[error("the field is constant: no variogram")]
    Constant,
}

/// The empirical semivariogram of a grid (`NaN` = no data), row-major `rows × cols`, cell
/// size `cell`, lags up to `max_lag` cells, origins every `stride` cells in both directions.
pub fn empirical_variogram(
    values: &[f64],
    rows: usize,
    cols: usize,
    cell: f64,
    max_lag: usize,
    stride: usize,
) -> Vec<LagBin> {
    let stride = stride.max(1);
    let ml = max_lag as isize;
    // Half of the offsets: each unordered pair once.
    let offsets: Vec<(isize, isize)> = (0..=ml)
        .flat_map(|dr| (-ml..=ml).map(move |dc| (dr, dc)))
        .filter(|&(dr, dc)| (dr > 0 || dc > 0) && dr * dr + dc * dc <= ml * ml)
        .collect();
    let nb = max_lag + 1;
    let per_row: Vec<(Vec<f64>, Vec<f64>, Vec<usize>)> = (0..rows)
        .into_par_iter()
        .step_by(stride)
        .map(|r| {
            let (mut g, mut hs, mut n) = (vec![0.0; nb], vec![0.0; nb], vec![0usize; nb]);
            for c in (0..cols).step_by(stride) {
                let z0 = values[r * cols + c];
                if z0.is_nan() {
                    continue;
                }
                for &(dr, dc) in &offsets {
                    let (rr, cc) = (r as isize + dr, c as isize + dc);
                    if rr >= rows as isize || cc < 0 || cc >= cols as isize {
                        continue;
                    }
                    let z1 = values[rr as usize * cols + cc as usize];
                    if z1.is_nan() {
                        continue;
                    }
                    let d = ((dr * dr + dc * dc) as f64).sqrt();
                    let b = (d.round() as usize).min(nb - 1);
                    g[b] += 0.5 * (z1 - z0) * (z1 - z0);
                    hs[b] += d * cell;
                    n[b] += 1;
                }
            }
            (g, hs, n)
        })
        .collect();
    let (mut g, mut hs, mut n) = (vec![0.0; nb], vec![0.0; nb], vec![0usize; nb]);
    for (a, b, c) in per_row {
        for k in 0..nb {
            g[k] += a[k];
            hs[k] += b[k];
            n[k] += c[k];
        }
    }
    (0..nb)
        .filter(|&k| n[k] > 0)
        .map(|k| LagBin {
            h: hs[k] / n[k] as f64,
            gamma: g[k] / n[k] as f64,
            pairs: n[k],
        })
        .collect()
}

/// Weighted least-squares fit of one model family to the bins, for a fixed range: `(c₀,
/// c, weighted residual)`.
fn fit_linear(bins: &[LagBin], kind: VariogramKind, range: f64) -> (f64, f64, f64) {
    let mut m = VariogramModel {
        kind,
        nugget: 0.0,
        sill: 1.0,
        range,
    };
    // Start from unit weights per pair, then Cressie's weights of the current model.
    let mut first = true;
    let mut wsse = f64::INFINITY;
    for _ in 0..4 {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for b in bins {
            let s = m.shape(b.h);
            let gm = m.gamma(b.h).max(1e-30);
            let w = if first {
                b.pairs as f64 / (b.gamma * b.gamma).max(1e-30)
            } else {
                b.pairs as f64 / (gm * gm)
            };
            a11 += w;
            a12 += w * s;
            a22 += w * s * s;
            b1 += w * b.gamma;
            b2 += w * s * b.gamma;
        }
        first = false;
        let det = a11 * a22 - a12 * a12;
        let (mut c0, mut c) = if det.abs() > 1e-300 {
            ((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det)
        } else {
            (0.0, b2 / a22.max(1e-300))
        };
        if c0 < 0.0 {
            c0 = 0.0;
            c = (b2 / a22.max(1e-300)).max(0.0);
        }
        if c < 0.0 {
            c = 0.0;
            c0 = (b1 / a11).max(0.0);
        }
        m.nugget = c0;
        m.sill = c;
        wsse = bins
            .iter()
            .map(|b| {
                let gm = m.gamma(b.h).max(1e-30);
                b.pairs as f64 * ((b.gamma - gm) / gm).powi(2)
            })
            .sum();
    }
    (m.nugget, m.sill, wsse)
}

/// Fits one family: range on a log grid from the first lag to 20× the last, then golden
/// section. Returns the model and its weighted residual.
pub fn fit_kind(
    bins: &[LagBin],
    kind: VariogramKind,
) -> Result<(VariogramModel, f64), VariogramError> {
    if bins.len() < 3 {
        return Err(VariogramError::TooFewLags {
            needed: 3,
            got: bins.len(),
        });
    }
    if bins.iter().all(|b| b.gamma <= 0.0) {
        return Err(VariogramError::Constant);
    }
    let h_min = bins.iter().map(|b| b.h).fold(f64::INFINITY, f64::min);
    let h_max = bins.iter().map(|b| b.h).fold(0.0, f64::max);
    let (lo, hi) = ((0.5 * h_min).ln(), (20.0 * h_max).ln());
    let cost = |la: f64| fit_linear(bins, kind, la.exp()).2;
    let n = 40;
    let mut best = (lo, f64::INFINITY);
    for k in 0..=n {
        let la = lo + (hi - lo) * k as f64 / n as f64;
        let c = cost(la);
        if c < best.1 {
            best = (la, c);
        }
    }
    let step = (hi - lo) / n as f64;
    let (mut a, mut b) = (best.0 - step, best.0 + step);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (cost(x1), cost(x2));
    for _ in 0..40 {
        if f1 < f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = cost(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = cost(x2);
        }
    }
    let la = if f1.min(f2) < best.1 {
        0.5 * (a + b)
    } else {
        best.0
    };
    let (c0, c, w) = fit_linear(bins, kind, la.exp());
    if c0 + c <= 0.0 {
        return Err(VariogramError::Constant);
    }
    Ok((
        VariogramModel {
            kind,
            nugget: c0,
            sill: c,
            range: la.exp(),
        },
        w,
    ))
}

/// The better of the spherical and exponential fits (smaller weighted residual).
///
/// # Errors
/// [`VariogramError`].
pub fn fit_variogram(bins: &[LagBin]) -> Result<VariogramModel, VariogramError> {
    let (s, ws) = fit_kind(bins, VariogramKind::Spherical)?;
    let (e, we) = fit_kind(bins, VariogramKind::Exponential)?;
    Ok(if ws <= we { s } else { e })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_model_bins_give_back_the_parameters() {
        for kind in [VariogramKind::Spherical, VariogramKind::Exponential] {
            let truth = VariogramModel {
                kind,
                nugget: 2e-6,
                sill: 5e-5,
                range: 0.12,
            };
            let bins: Vec<LagBin> = (1..=15)
                .map(|k| {
                    let h = 0.02 * k as f64;
                    LagBin {
                        h,
                        gamma: truth.gamma(h),
                        pairs: 1000 - 40 * k,
                    }
                })
                .collect();
            let (m, _) = fit_kind(&bins, kind).unwrap();
            assert!((m.range / truth.range - 1.0).abs() < 1e-3, "{m:?}");
            assert!((m.sill / truth.sill - 1.0).abs() < 1e-3, "{m:?}");
            assert!((m.nugget - truth.nugget).abs() < 1e-3 * truth.sill, "{m:?}");
            assert_eq!(fit_variogram(&bins).unwrap().kind, kind);
        }
    }

    #[test]
    fn a_simulated_field_gives_its_variogram_back() {
        // A sum of random-phase cosines whose wave vectors follow the 2-D spectrum of the
        // exponential covariance σ² exp(−h/L) (radial CDF 1 − (1 + L²k²)^−½), plus white
        // noise (nugget). The fit must give back the sill and the range 3L.
        use rand::rngs::StdRng;
        use rand::{RngExt, SeedableRng};
        let mut rng = StdRng::seed_from_u64(11);
        let (rows, cols, cell) = (200, 200, 0.02);
        let (sd, ell, noise) = (0.01f64, 0.1f64, 0.002f64);
        let waves: Vec<(f64, f64, f64)> = (0..600)
            .map(|_| {
                let u: f64 = rng.random::<f64>();
                let k = ((1.0 / (1.0 - u)).powi(2) - 1.0).sqrt() / ell;
                let t = rng.random::<f64>() * std::f64::consts::TAU;
                (
                    k * t.cos(),
                    k * t.sin(),
                    rng.random::<f64>() * std::f64::consts::TAU,
                )
            })
            .collect();
        let amp = sd * (2.0 / waves.len() as f64).sqrt();
        let values: Vec<f64> = (0..rows * cols)
            .map(|k| {
                let (x, y) = ((k / cols) as f64 * cell, (k % cols) as f64 * cell);
                let s: f64 = waves
                    .iter()
                    .map(|(kx, ky, ph)| (kx * x + ky * y + ph).cos())
                    .sum();
                let u: f64 = rng.random::<f64>().max(1e-300);
                let n =
                    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * rng.random::<f64>()).cos();
                amp * s + noise * n
            })
            .collect();
        let bins = empirical_variogram(&values, rows, cols, cell, 20, 1);
        let (m, _) = fit_kind(&bins, VariogramKind::Exponential).unwrap();
        assert!(
            (m.nugget + m.sill) / (sd * sd + noise * noise) > 0.6,
            "{m:?}"
        );
        assert!(
            (m.nugget + m.sill) / (sd * sd + noise * noise) < 1.5,
            "{m:?}"
        );
        // The nugget is 4 % of the sill and only the first lags see it: right order only.
        assert!(
            m.nugget / (noise * noise) > 0.1 && m.nugget / (noise * noise) < 3.0,
            "{m:?}"
        );
        assert!(m.range > 0.15 && m.range < 0.6, "{m:?}");
    }

    #[test]
    fn degenerate_inputs_are_typed() {
        let flat = vec![1.0; 100];
        let bins = empirical_variogram(&flat, 10, 10, 0.02, 5, 1);
        assert_eq!(fit_variogram(&bins).unwrap_err(), VariogramError::Constant);
        let bins = empirical_variogram(&flat, 10, 10, 0.02, 1, 1);
        assert!(matches!(
            fit_variogram(&bins[..1]),
            Err(VariogramError::TooFewLags { .. })
        ));
    }
}
