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
///
/// Each direction is one sweep that keeps only the running "nearest valid value" of the
/// current and previous rows; the 8 values are stored for the holes alone, so memory
/// traffic is a few passes over the map whatever the number of holes.
pub fn fill_holes(disp: &mut [f32], width: usize, occluded: impl Fn(usize) -> bool) -> Vec<usize> {
    if width == 0 || disp.is_empty() {
        return Vec::new();
    }
    let height = disp.len() / width;
    let holes: Vec<usize> = (0..disp.len()).filter(|&i| !disp[i].is_finite()).collect();
    if holes.is_empty() {
        return holes;
    }
    // row_start[y]: the first hole of row y (holes are sorted by index).
    let row_start: Vec<usize> = (0..=height)
        .map(|y| holes.partition_point(|&i| i < y * width))
        .collect();
    // nearest[j * 8 + k]: nearest valid disparity from hole j looking against direction k.
    let mut nearest = vec![f32::NAN; holes.len() * DIRS.len()];
    let mut prev = vec![f32::NAN; width];
    let mut cur = vec![f32::NAN; width];
    for (k, &(dx, dy)) in DIRS.iter().enumerate() {
        prev.fill(f32::NAN);
        for yi in 0..height {
            let y = if dy >= 0 { yi } else { height - 1 - yi };
            let row = &disp[y * width..(y + 1) * width];
            if dy == 0 {
                // Along the row: the running value of this row.
                let mut last = f32::NAN;
                for xi in 0..width {
                    let x = if dx >= 0 { xi } else { width - 1 - xi };
                    if row[x].is_finite() {
                        last = row[x];
                    }
                    cur[x] = last;
                }
            } else {
                // From the previous row (in sweep order), shifted by dx.
                for x in 0..width {
                    let px = x as i64 - dx;
                    cur[x] = if row[x].is_finite() {
                        row[x]
                    } else if px >= 0 && (px as usize) < width {
                        prev[px as usize]
                    } else {
                        f32::NAN
                    };
                }
            }
            for jj in row_start[y]..row_start[y + 1] {
                nearest[jj * DIRS.len() + k] = cur[holes[jj] - y * width];
            }
            std::mem::swap(&mut prev, &mut cur);
        }
    }
    let mut filled = Vec::with_capacity(holes.len());
    for (jj, &i) in holes.iter().enumerate() {
        let near = &nearest[jj * DIRS.len()..(jj + 1) * DIRS.len()];
        let (a, b, occ) = (near[0], near[1], occluded(i));
        let v = if occ && (a.is_finite() || b.is_finite()) {
            // The background: the smaller of the nearest disparities left and right on the
            // row (directions 0 and 1).
            if !b.is_finite() || a < b { a } else { b }
        } else {
            let mut vals = [0f32; 8];
            let mut n = 0;
            for &v in near.iter().filter(|v| v.is_finite()) {
                vals[n] = v;
                n += 1;
            }
            if n == 0 {
                continue;
            }
            vals[..n].sort_unstable_by(f32::total_cmp);
            if occ {
                // Neither row neighbour: the second lowest of all.
                vals[1.min(n - 1)]
            } else {
                vals[n / 2]
            }
        };
        disp[i] = v;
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

    /// The nearest valid value from `(x, y)` walking against `(dx, dy)`, step by step.
    fn walk(d: &[f32], w: usize, x: usize, y: usize, (dx, dy): (i64, i64)) -> f32 {
        let h = d.len() / w;
        let (mut px, mut py) = (x as i64, y as i64);
        while px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < h {
            let v = d[py as usize * w + px as usize];
            if v.is_finite() {
                return v;
            }
            px -= dx;
            py -= dy;
        }
        f32::NAN
    }

    #[test]
    fn sweeps_agree_with_walking_each_direction() {
        // Random maps with 60 % holes; the fill must equal the rule applied to the
        // values found by walking from each hole in the 8 directions.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (w, h) in [(1, 5), (7, 1), (13, 9), (32, 17)] {
            let d: Vec<f32> = (0..w * h)
                .map(|_| {
                    let r = rnd();
                    if r % 10 < 6 {
                        f32::NAN
                    } else {
                        (r % 50) as f32 * 0.5
                    }
                })
                .collect();
            for occluded in [true, false] {
                let mut got = d.clone();
                let filled = fill_holes(&mut got, w, |i| occluded ^ (i % 3 == 0));
                for (i, &v) in d.iter().enumerate() {
                    if v.is_finite() {
                        assert_eq!(got[i], v);
                        continue;
                    }
                    let (x, y) = (i % w, i / w);
                    let near: Vec<f32> = DIRS.iter().map(|&r| walk(&d, w, x, y, r)).collect();
                    let mut vals: Vec<f32> =
                        near.iter().copied().filter(|v| v.is_finite()).collect();
                    vals.sort_by(f32::total_cmp);
                    if vals.is_empty() {
                        assert!(got[i].is_nan() && !filled.contains(&i));
                        continue;
                    }
                    let want = if occluded ^ (i % 3 == 0) {
                        match (near[0].is_finite(), near[1].is_finite()) {
                            (true, true) => near[0].min(near[1]),
                            (true, false) => near[0],
                            (false, true) => near[1],
                            (false, false) => vals[1.min(vals.len() - 1)],
                        }
                    } else {
                        vals[vals.len() / 2]
                    };
                    assert_eq!(got[i], want, "pixel ({x}, {y}) of {w} x {h}");
                    assert!(filled.contains(&i));
                }
            }
        }
    }
}
