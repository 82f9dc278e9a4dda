//! Slope and roughness at every DEM cell from a least-squares plane over a rover-sized
//! square window.
//!
//! Problem: a parking site (and a driving cell) must not be too steep or too rough at the
//! scale of the rover, independent of heading.
//!
//! Method: for the `(2H+1)²` cells around `(r, c)`, with local offsets `i′, j′ ∈ [−H, H]`,
//! the plane `h = a + b·i′ + d·j′` has `a = Σh/n`, `b = Σh·i′/Σi′²`, `d = Σh·j′/Σj′²`
//! (the offsets are centred and orthogonal), and the residual sum of squares is
//! `Σh² − a·Σh − b·Σh·i′ − d·Σh·j′`. All the sums come from summed-area tables of `h`,
//! `h·i`, `h·j`, `h²` (elevations minus their mean first), so the whole raster costs O(cells)
//! whatever the window. Slope = `atan(√(b² + d²)/cell)`, roughness = `√(RSS/n)` (metres).
//!
//! Failure modes: cells whose window leaves the raster or holds a hole get NaN (masked).

use crate::dem::Dem;

/// Slope (radians) and roughness (metres) rasters, NaN where masked.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// Window half size H, cells.
    pub half: usize,
    /// Slope, radians.
    pub slope: Vec<f32>,
    /// RMS residual, metres.
    pub roughness: Vec<f32>,
}

/// The plane fit at every cell with window half size `half` (module doc).
pub fn plane_fit(dem: &Dem, half: usize) -> PlaneFit {
    let (rows, cols) = (dem.rows(), dem.cols());
    let e = dem.elevation();
    let valid: Vec<f64> = e
        .iter()
        .filter(|h| !h.is_nan())
        .map(|&h| h as f64)
        .collect();
    let h0 = if valid.is_empty() {
        0.0
    } else {
        valid.iter().sum::<f64>() / valid.len() as f64
    };
    let w = cols + 1;
    // Summed-area tables with a zero first row and column: [h, h·i, h·j, h², holes].
    let mut sat = vec![[0.0f64; 5]; (rows + 1) * w];
    for r in 0..rows {
        let mut run = [0.0f64; 5];
        for c in 0..cols {
            let h = e[r * cols + c];
            let v = if h.is_nan() {
                [0.0, 0.0, 0.0, 0.0, 1.0]
            } else {
                let d = h as f64 - h0;
                [d, d * r as f64, d * c as f64, d * d, 0.0]
            };
            for k in 0..5 {
                run[k] += v[k];
                sat[(r + 1) * w + c + 1][k] = sat[r * w + c + 1][k] + run[k];
            }
        }
    }
    let n_side = 2 * half + 1;
    let n = (n_side * n_side) as f64;
    let hh = half as f64;
    let s2 = n_side as f64 * hh * (hh + 1.0) * (2.0 * hh + 1.0) / 3.0;
    let cell = dem.cell();
    let mut slope = vec![f32::NAN; rows * cols];
    let mut rough = vec![f32::NAN; rows * cols];
    if rows < n_side || cols < n_side {
        return PlaneFit {
            half,
            slope,
            roughness: rough,
        };
    }
    for r in half..rows - half {
        for c in half..cols - half {
            let (r0, r1, c0, c1) = (r - half, r + half + 1, c - half, c + half + 1);
            let mut s = [0.0; 5];
            for k in 0..5 {
                s[k] = sat[r1 * w + c1][k] - sat[r0 * w + c1][k] - sat[r1 * w + c0][k]
                    + sat[r0 * w + c0][k];
            }
            if s[4] > 0.5 {
                continue;
            }
            let a = s[0] / n;
            let (shi, shj) = (s[1] - r as f64 * s[0], s[2] - c as f64 * s[0]);
            if s2 == 0.0 {
                slope[r * cols + c] = 0.0;
                rough[r * cols + c] = 0.0;
                continue;
            }
            let (b, d) = (shi / s2, shj / s2);
            let rss = (s[3] - a * s[0] - b * shi - d * shj).max(0.0);
            slope[r * cols + c] = (b.hypot(d) / cell).atan() as f32;
            rough[r * cols + c] = (rss / n).sqrt() as f32;
        }
    }
    PlaneFit {
        half,
        slope,
        roughness: rough,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;

    #[test]
    fn plane_has_its_slope_and_no_roughness() {
        let g = Georef {
            north_edge: 0.0,
            west_edge: 0.0,
            cell: 0.05,
        };
        let dem = Dem::from_fn(30, 40, g, |x, y| Some(0.2 * x - 0.1 * y + 3.0)).unwrap();
        let f = plane_fit(&dem, 5);
        let want = (0.2f64.hypot(0.1)).atan();
        let k = 15 * 40 + 20;
        assert!((f.slope[k] as f64 - want).abs() < 1e-5, "{}", f.slope[k]);
        assert!(f.roughness[k] < 1e-4);
        assert!(f.slope[2 * 40 + 20].is_nan()); // within H of the edge
        // A checkerboard of ±1 cm: flat but rough.
        let dem = Dem::from_fn(30, 30, g, |x, y| {
            let (i, j) = ((x / 0.05).round() as i64, (y / 0.05).round() as i64);
            Some(if (i + j) % 2 == 0 { 0.01 } else { -0.01 })
        })
        .unwrap();
        let f = plane_fit(&dem, 4);
        assert!((f.roughness[15 * 30 + 15] - 0.01).abs() < 1e-3);
    }
}
