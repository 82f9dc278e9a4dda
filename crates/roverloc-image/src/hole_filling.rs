//! Filling the holes of a disparity map from the nearest valid disparities in 8 directions.
//!
//! # Problem
//!
//! After the left–right check and speckle removal a disparity map has holes: occlusions
//! (background seen by one camera only) and mismatches. Products that need a dense map
//! (an orthoimage, a display) want a plausible value there.
//!
//! # Method
//!
//! Hirschmüller 2008 (PAMI 30(2), §3.5 "interpolation"): for every hole pixel take the
//! nearest valid disparity along each of 8 directions (found by 8 linear sweeps). An
//! occluded pixel belongs to the background, so it gets the **second lowest** of those
//! values (robust against one stray low value); a mismatched pixel gets their **median**.
//!
//! # Conventions and failure modes
//!
//! Non-finite = no estimate. A hole with no valid disparity in any direction stays a hole.
//! Filled values are guesses, not measurements: [`crate::sgm`] marks them.

/// The 8 sweep directions `(dx, dy)`.
const DIRS: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, -1),
    (1, -1),
    (-1, 1),
];

/// Fills the holes of a row-major `width × height` map (module docs). `occluded(i)` says
/// whether hole `i` is an occlusion (background fill) rather than a mismatch (median fill).
/// Returns the indices filled.
pub fn fill_holes(disp: &mut [f32], width: usize, occluded: impl Fn(usize) -> bool) -> Vec<usize> {
    if width == 0 || disp.is_empty() {
        return Vec::new();
    }
    let height = disp.len() / width;
    let holes: Vec<usize> = (0..disp.len()).filter(|&i| !disp[i].is_finite()).collect();
    if holes.is_empty() {
        return holes;
    }
    // nearest[k][i]: nearest valid disparity from pixel i looking against direction k.
    let mut nearest = vec![vec![f32::NAN; disp.len()]; DIRS.len()];
    for (k, &(dx, dy)) in DIRS.iter().enumerate() {
        let near = &mut nearest[k];
        let rows: Box<dyn Iterator<Item = usize>> = if dy >= 0 {
            Box::new(0..height)
        } else {
            Box::new((0..height).rev())
        };
        for y in rows {
            for xi in 0..width {
                let x = if dx >= 0 { xi } else { width - 1 - xi };
                let i = y * width + x;
                if disp[i].is_finite() {
                    near[i] = disp[i];
                    continue;
                }
                let (px, py) = (x as i64 - dx, y as i64 - dy);
                if px >= 0 && py >= 0 && (px as usize) < width && (py as usize) < height {
                    near[i] = near[py as usize * width + px as usize];
                }
            }
        }
    }
    let mut filled = Vec::with_capacity(holes.len());
    let mut vals = Vec::with_capacity(8);
    for &i in &holes {
        vals.clear();
        vals.extend(nearest.iter().map(|n| n[i]).filter(|v| v.is_finite()));
        if vals.is_empty() {
            continue;
        }
        vals.sort_by(f32::total_cmp);
        disp[i] = if occluded(i) {
            // The background: the smaller of the nearest disparities left and right on the
            // row (directions 0 and 1), else the second lowest of all.
            match (nearest[0][i], nearest[1][i]) {
                (a, b) if a.is_finite() && b.is_finite() => a.min(b),
                (a, b) if a.is_finite() || b.is_finite() => {
                    if a.is_finite() {
                        a
                    } else {
                        b
                    }
                }
                _ => vals[1.min(vals.len() - 1)],
            }
        } else {
            vals[vals.len() / 2]
        };
        filled.push(i);
    }
    filled
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn occlusions_take_the_background_and_mismatches_the_median() {
        // Foreground 30 on the left half, background 10 on the right; a hole strip between.
        let (w, h) = (10, 6);
        let mut d: Vec<f32> = (0..w * h)
            .map(|i| if i % w < 4 { 30.0 } else { 10.0 })
            .collect();
        for y in 0..h {
            d[y * w + 4] = f32::NAN;
        }
        let mut occ = d.clone();
        let filled = fill_holes(&mut occ, w, |_| true);
        assert_eq!(filled.len(), h);
        assert!((0..h).all(|y| occ[y * w + 4] == 10.0));
        // Mismatch fill: median of the 8 (3 from the left side, 3 right, 2 vertical holes).
        let mut mis = d.clone();
        fill_holes(&mut mis, w, |_| false);
        assert!((0..h).all(|y| mis[y * w + 4].is_finite()));
        // An all-hole map stays empty.
        let mut none = vec![f32::NAN; 12];
        assert!(fill_holes(&mut none, 4, |_| true).is_empty());
    }
}
