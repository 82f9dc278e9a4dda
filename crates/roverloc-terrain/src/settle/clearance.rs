//! Belly clearance: the smallest vertical gap between the belly bottom and the terrain.
//!
//! Problem: a site is unsafe when a rock or ridge under the body comes close to the belly.
//!
//! Method: the belly bottom is a rectangle in the rover frame (`RoverGeometry::belly_x`,
//! `belly_half_width`, `belly_height` above the contact plane). It is sampled on a grid of
//! step `(2·half_window + 1)·cell·0.7`; each sample's plan position is the yaw-rotated body
//! offset (the tilt's plan shift, at most `1 − cos 14°` of the offset, stays inside the
//! window), its height `h_ref + sin(p)·x_b − cos(p)·sin(r)·y_b + cos(p)·cos(r)·belly_height`
//! where `h_ref` is the elevation of the body point above the contact centre. The terrain at
//! a sample is the **maximum** of the DEM cells in the `(2·half_window + 1)²` window around
//! its nearest cell ([`window_max`]), so rocks between samples are not missed (the windows of
//! neighbouring samples overlap at any heading). Clearance = min over samples of
//! (belly height − window maximum): conservative by the relief inside a window.
//!
//! Failure modes: a window off the raster or over a hole gives NaN (the caller maps it to
//! `SettleError::BellyOffDem` or a masked cell).

use crate::dem::Dem;
use crate::settle::RoverGeometry;

/// Maximum of the cells `(r ± hw, c ± hw)`; NaN if any is a hole or off the raster.
pub fn window_max(dem: &Dem, r: isize, c: isize, hw: usize) -> f32 {
    let hw = hw as isize;
    let (rows, cols) = (dem.rows() as isize, dem.cols() as isize);
    if r - hw < 0 || c - hw < 0 || r + hw >= rows || c + hw >= cols {
        return f32::NAN;
    }
    let mut m = f32::NEG_INFINITY;
    for i in r - hw..=r + hw {
        for j in c - hw..=c + hw {
            let h = dem.at(i as usize, j as usize);
            if h.is_nan() {
                return f32::NAN;
            }
            m = m.max(h);
        }
    }
    m
}

/// The window-maximum raster of a DEM ([`window_max`] at every cell), by separable passes.
pub fn window_max_raster(dem: &Dem, hw: usize) -> Vec<f32> {
    let (rows, cols) = (dem.rows(), dem.cols());
    let nanmax = |a: f32, b: f32| {
        if a.is_nan() || b.is_nan() {
            f32::NAN
        } else {
            a.max(b)
        }
    };
    let e = dem.elevation();
    let mut tmp = vec![f32::NAN; rows * cols];
    for r in 0..rows {
        for c in hw..cols.saturating_sub(hw) {
            let row = &e[r * cols + c - hw..=r * cols + c + hw];
            tmp[r * cols + c] = row.iter().copied().fold(f32::NEG_INFINITY, nanmax);
        }
    }
    let mut out = vec![f32::NAN; rows * cols];
    for r in hw..rows.saturating_sub(hw) {
        for c in 0..cols {
            let mut m = f32::NEG_INFINITY;
            for i in r - hw..=r + hw {
                m = nanmax(m, tmp[i * cols + c]);
            }
            out[r * cols + c] = m;
        }
    }
    out
}

/// Half window (cells) for a DEM cell size: about 8 cm each side, at least one cell.
pub fn default_half_window(cell: f64) -> usize {
    ((0.08 / cell).round() as usize).max(1)
}

/// Body-frame `(x, y)` of the belly samples (module doc).
pub fn belly_samples(geom: &RoverGeometry, cell: f64, hw: usize) -> Vec<[f64; 2]> {
    let step = (2 * hw + 1) as f64 * cell * 0.7;
    let grid = |lo: f64, hi: f64| -> Vec<f64> {
        let n = ((hi - lo) / step).ceil().max(1.0) as usize;
        (0..=n)
            .map(|k| lo + (hi - lo) * k as f64 / n as f64)
            .collect()
    };
    let xs = grid(geom.belly_x[0], geom.belly_x[1]);
    let ys = grid(-geom.belly_half_width, geom.belly_half_width);
    xs.iter()
        .flat_map(|&x| ys.iter().map(move |&y| [x, y]))
        .collect()
}

/// Sines and cosines of pitch and roll from their tangents (the search works with tangents).
#[inline]
pub fn sincos_from_tan(t: f64) -> (f64, f64) {
    let c = 1.0 / (1.0 + t * t).sqrt();
    (t * c, c)
}

/// Height of a belly sample above the reference point (module doc).
#[inline]
pub fn belly_rise(s: [f64; 2], sp: f64, cp: f64, sr: f64, cr: f64, belly_height: f64) -> f64 {
    sp * s[0] - cp * sr * s[1] + cp * cr * belly_height
}

/// Clearance of a rover at continuous plan position `(x, y)`, heading `yaw`, attitude from
/// `(tan pitch, tan roll)` and reference elevation `h_ref` (module doc); NaN if a window is
/// off the DEM or over a hole.
#[allow(clippy::too_many_arguments)]
pub fn clearance_at(
    dem: &Dem,
    geom: &RoverGeometry,
    samples: &[[f64; 2]],
    hw: usize,
    x: f64,
    y: f64,
    yaw: f64,
    tan_pitch: f64,
    tan_roll: f64,
    h_ref: f64,
) -> f64 {
    let (sp, cp) = sincos_from_tan(tan_pitch);
    let (sr, cr) = sincos_from_tan(tan_roll);
    let (s, c) = yaw.sin_cos();
    let mut best = f64::INFINITY;
    for b in samples {
        let px = x + c * b[0] - s * b[1];
        let py = y + s * b[0] + c * b[1];
        let (gr, gc) = dem.grid_coords(px, py);
        if !(gr.is_finite() && gc.is_finite()) {
            return f64::NAN;
        }
        let m = window_max(dem, gr.round() as isize, gc.round() as isize, hw);
        let d = h_ref + belly_rise(*b, sp, cp, sr, cr, geom.belly_height) - m as f64;
        if d.is_nan() {
            return f64::NAN;
        }
        best = best.min(d);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;

    #[test]
    fn raster_equals_direct_windows() {
        let g = Georef {
            north_edge: 0.0,
            west_edge: 0.0,
            cell: 0.02,
        };
        let mut dem =
            Dem::from_fn(9, 12, g, |x, y| Some((7.0 * x).sin() + (5.0 * y).cos())).unwrap();
        let mut e = dem.elevation().to_vec();
        e[40] = f32::NAN;
        dem = Dem::new(9, 12, g, e).unwrap();
        let m = window_max_raster(&dem, 2);
        for r in 0..9 {
            for c in 0..12 {
                let a = m[r * 12 + c];
                let b = window_max(&dem, r as isize, c as isize, 2);
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "{r} {c}"
                );
            }
        }
        assert!(m[3 * 12 + 4].is_nan()); // covers cell 40 = (3, 4)
        assert!(!m[6 * 12 + 9].is_nan());
    }
}
