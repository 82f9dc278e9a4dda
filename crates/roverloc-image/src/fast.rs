//! FAST-9 corners: the segment test on a Bresenham circle of 16 pixels.
//!
//! Problem: many cheap, repeatable interest points (for descriptor matching or as seeds for
//! KLT when the structure-tensor detector is too slow).
//! Method: Rosten & Drummond 2006 ("Machine learning for high-speed corner detection",
//! ECCV): pixel `p` is a corner when at least 9 contiguous pixels of the radius-3 circle are
//! all brighter than `I(p) + t` or all darker than `I(p) − t`. The high-speed test rejects
//! `p` first unless one of the antipodal pixels 1/9 and one of 5/13 pass on the same side
//! (every arc of 9 holds one of each pair), then unless two of the four compass pixels
//! (1, 5, 9, 13) pass, which every arc of 9 contains. The score is the largest `t` for which `p` stays a corner (OpenCV's score):
//! `max over arcs of 9 of the smallest |I(c) − I(p)|` in the arc's direction. Corners are then
//! kept where the score is a strict 3 × 3 maximum (ties: first in raster order).
//! Written here rather than taken from imageproc 0.27: the test is forty lines, it works on
//! our `f32` images directly and needs no conversion to the `image` crate's buffers.
//! Conventions: the threshold is in 8-bit grey levels (`t / 255` of full scale, as OpenCV's
//! `FastFeatureDetector` on 8-bit images); scores are in the same units. Points are integer
//! pixel centres at least 3 pixels inside the image.
//! Failure modes: none; a flat, black or saturated image, or one smaller than 7 × 7, gives an
//! empty list. [`ImageError::InvalidArgument`] for a negative or non-finite threshold.

use rayon::prelude::*;

use crate::image::{GrayF32, ImageError};

/// The circle of radius 3, clockwise from the top.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Options of [`detect_fast`].
#[derive(Debug, Clone, PartialEq)]
pub struct FastOptions {
    /// Threshold, 8-bit grey levels (default 20).
    pub threshold: f32,
    /// Keep only 3 × 3 score maxima (default true).
    pub nonmax: bool,
    /// At most this many corners, best first (default 0: all).
    pub max_corners: usize,
}

impl Default for FastOptions {
    fn default() -> Self {
        Self {
            threshold: 20.0,
            nonmax: true,
            max_corners: 0,
        }
    }
}

/// A FAST corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastCorner {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
    /// Score, 8-bit grey levels (module docs).
    pub score: f32,
}

/// The FAST-9 score of the pixel `(x, y)` for threshold `t` (full-scale units), or 0 when it
/// is not a corner. The caller keeps `(x, y)` at least 3 pixels inside.
#[inline]
pub fn fast9_score(img: &GrayF32, x: u32, y: u32, t: f32) -> f32 {
    let w = img.width() as usize;
    let data = img.data();
    let c = y as usize * w + x as usize;
    let p = data[c];
    let rows = [
        &data[c - 3 * w - 3..c - 3 * w + 4],
        &data[c - 2 * w - 3..c - 2 * w + 4],
        &data[c - w - 3..c - w + 4],
        &data[c - 3..c + 4],
        &data[c + w - 3..c + w + 4],
        &data[c + 2 * w - 3..c + 2 * w + 4],
        &data[c + 3 * w - 3..c + 3 * w + 4],
    ];
    let at = |k: usize| {
        let (dx, dy) = CIRCLE[k];
        rows[(dy + 3) as usize][(dx + 3) as usize] - p
    };
    // High-speed test on the compass pixels.
    let compass = [at(0), at(4), at(8), at(12)];
    let bright = compass.iter().filter(|&&d| d > t).count();
    let dark = compass.iter().filter(|&&d| d < -t).count();
    if bright < 2 && dark < 2 {
        return 0.0;
    }
    let mut d = [0.0f32; 16];
    let (mut bright_mask, mut dark_mask) = (0u32, 0u32);
    for (k, o) in d.iter_mut().enumerate() {
        *o = at(k);
        bright_mask |= u32::from(*o > t) << k;
        dark_mask |= u32::from(*o < -t) << k;
    }
    // The segment test on bit masks: is there a cyclic run of 9 set bits?
    let has_run9 = |m: u32| {
        let m = m | (m << 16);
        let r2 = m & (m >> 1);
        let r4 = r2 & (r2 >> 2);
        let r8 = r4 & (r4 >> 4);
        r8 & (m >> 8) != 0
    };
    // A bright and a dark arc of 9 cannot coexist on 16 pixels, so the score is the best arc
    // minimum of the one side that has an arc (of −d for dark): a cyclic sliding minimum of
    // width 9 built from widths 2, 4, 8.
    let side = if has_run9(bright_mask) {
        1.0
    } else if has_run9(dark_mask) {
        -1.0
    } else {
        return 0.0;
    };
    let v: [f32; 16] = std::array::from_fn(|k| side * d[k]);
    let m2: [f32; 16] = std::array::from_fn(|k| v[k].min(v[(k + 1) % 16]));
    let m4: [f32; 16] = std::array::from_fn(|k| m2[k].min(m2[(k + 2) % 16]));
    let mut best = f32::NEG_INFINITY;
    for k in 0..16 {
        best = best.max(m4[k].min(m4[(k + 4) % 16]).min(v[(k + 8) % 16]));
    }
    if best > t { best } else { 0.0 }
}

/// FAST-9 corners (module docs), best first (ties in raster order).
///
/// # Errors
/// [`ImageError::InvalidArgument`] for a bad threshold.
pub fn detect_fast(img: &GrayF32, opts: &FastOptions) -> Result<Vec<FastCorner>, ImageError> {
    if !(opts.threshold.is_finite() && opts.threshold >= 0.0) {
        return Err(ImageError::InvalidArgument {
            name: "threshold",
            what: "must be finite and non-negative",
        });
    }
    let (w, h) = img.size();
    if w < 7 || h < 7 {
        return Ok(Vec::new());
    }
    let t = opts.threshold / 255.0;
    let (wu, hu) = (w as usize, h as usize);
    let data = img.data();
    // Scores on the interior (0 elsewhere), rows in parallel. The antipodal pre-test: every arc
    // of 9 holds one of pixels 0/8 and one of 4/12 (and, for a corner, on the same side).
    let mut scores = vec![0.0f32; wu * hu];
    scores[3 * wu..(hu - 3) * wu]
        .par_chunks_mut(wu)
        .enumerate()
        .for_each(|(r, row)| {
            let y = r + 3;
            let up = &data[(y - 3) * wu..(y - 2) * wu];
            let mid = &data[y * wu..(y + 1) * wu];
            let down = &data[(y + 3) * wu..(y + 4) * wu];
            for x in 3..wu - 3 {
                let p = mid[x];
                let (d0, d8) = (up[x] - p, down[x] - p);
                let bright1 = d0 > t || d8 > t;
                let dark1 = d0 < -t || d8 < -t;
                if !(bright1 || dark1) {
                    continue;
                }
                let (d4, d12) = (mid[x + 3] - p, mid[x - 3] - p);
                let bright = bright1 && (d4 > t || d12 > t);
                let dark = dark1 && (d4 < -t || d12 < -t);
                if !(bright || dark) {
                    continue;
                }
                row[x] = fast9_score(img, x as u32, y as u32, t);
            }
        });
    // 3 × 3 non-maximum suppression, rows in parallel, concatenated in raster order.
    let rows: Vec<Vec<FastCorner>> = (3..hu - 3)
        .into_par_iter()
        .map(|y| {
            let mut v = Vec::new();
            for x in 3..wu - 3 {
                let s = scores[y * wu + x];
                if s <= 0.0 {
                    continue;
                }
                let keep = !opts.nonmax || {
                    let mut m = true;
                    'n: for dy in -1isize..=1 {
                        for dx in -1isize..=1 {
                            if dx == 0 && dy == 0 {
                                continue;
                            }
                            let u = scores
                                [(y as isize + dy) as usize * wu + (x as isize + dx) as usize];
                            let earlier = dy < 0 || (dy == 0 && dx < 0);
                            if u > s || (earlier && u == s) {
                                m = false;
                                break 'n;
                            }
                        }
                    }
                    m
                };
                if keep {
                    v.push(FastCorner {
                        x: x as u32,
                        y: y as u32,
                        score: s * 255.0,
                    });
                }
            }
            v
        })
        .collect();
    let mut out: Vec<FastCorner> = rows.into_iter().flatten().collect();
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    if opts.max_corners > 0 {
        out.truncate(opts.max_corners);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_corners_are_found_and_flat_images_give_none() {
        // A bright 20 × 20 square on a dark background: its four corners (equal scores along
        // the corner's edges: the first in raster order is kept, up to 2 px from the vertex).
        let img = GrayF32::from_fn(48, 40, |x, y| {
            if (10..30).contains(&x) && (8..28).contains(&y) {
                0.8
            } else {
                0.2
            }
        })
        .unwrap();
        let c = detect_fast(&img, &FastOptions::default()).unwrap();
        assert_eq!(c.len(), 4, "{c:?}");
        for (tx, ty) in [(10, 8), (29, 8), (10, 27), (29, 27)] {
            assert!(
                c.iter()
                    .any(|p| (p.x as i32 - tx).abs() <= 2 && (p.y as i32 - ty).abs() <= 2),
                "({tx}, {ty}) in {c:?}"
            );
        }
        assert!(
            c.iter()
                .all(|p| p.score > 20.0 && p.score <= 0.6 * 255.0 + 1e-3)
        );
        for v in [0.0, 0.4, 1.0] {
            let flat = GrayF32::filled(30, 30, v).unwrap();
            assert!(
                detect_fast(&flat, &FastOptions::default())
                    .unwrap()
                    .is_empty()
            );
        }
        let tiny = GrayF32::filled(5, 5, 0.5).unwrap();
        assert!(
            detect_fast(&tiny, &FastOptions::default())
                .unwrap()
                .is_empty()
        );
        let bad = FastOptions {
            threshold: f32::NAN,
            ..FastOptions::default()
        };
        assert!(detect_fast(&tiny, &bad).is_err());
    }

    #[test]
    fn straight_edges_are_not_corners() {
        // A vertical step: 8 contiguous circle pixels differ at most, never 9.
        let img = GrayF32::from_fn(30, 30, |x, _| if x < 15 { 0.1 } else { 0.9 }).unwrap();
        assert!(
            detect_fast(&img, &FastOptions::default())
                .unwrap()
                .is_empty()
        );
    }
}
