//! The dominant translation between two images, by exhaustive correlation on a coarse
//! pyramid level refined down the pyramid.
//!
//! Problem: a tracker (KLT) follows a point only from a start within a few window widths of
//! its match, and a camera that turns or jolts between two frames (a rover turning in place, a
//! wheel dropping off a rock: 5–12° between frames, 100–250 px at f ≈ 1200 px) moves the whole
//! image farther than that. A start for every point is needed without a motion model.
//!
//! Method: on the coarsest [`Pyramid`] level whose smaller side is at least
//! [`ShiftOptions::min_level_size`] pixels, every integer shift `(dx, dy)` within
//! `max_shift_px / 2^level` is scored by the zero-mean normalised cross-correlation (ZNCC) of
//! the two images over their overlap (at least `min_overlap` of the smaller image's area);
//! the best shift is doubled and searched again within ±2 pixels on each finer level, down to
//! the first level whose larger side is at most [`ShiftOptions::finest_level_size`]. Brute
//! force (no FFT) because the coarse levels are small (64² pixels at level 4 of a 1024² image:
//! about 1 700 shifts of about 3 000 pixels; KITTI's 1241 × 376 at level 3, 155 × 47: about
//! 4 600 shifts within the overlap limit) and the overlap-normalised ZNCC, which phase
//! correlation does not give, is what rejects a shift that only matches a border strip.
//!
//! Conventions: the flow is `next − prev` in level-0 pixels, as [`crate::klt::track_guided`]
//! takes it. The result is a single translation: rotation about the optical axis, zoom and
//! parallax are left to the tracker started from it.
//!
//! Failure modes: textureless or uniform images (zero variance over the overlap) score 0
//! and give `None`; so does a best ZNCC below [`ShiftOptions::min_zncc`]. Repetitive texture
//! can give a wrong shift with a high score; a caller verifies the tracks it starts from it
//! (the VO's RANSAC does).

use crate::image::{GrayF32, ImageError, check_same_size};
use crate::pyramid::Pyramid;

/// Options of [`global_shift`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShiftOptions {
    /// Largest shift searched, level-0 pixels (each axis).
    pub max_shift_px: f64,
    /// The search starts on the coarsest level whose smaller side has at least this many
    /// pixels.
    pub min_level_size: u32,
    /// Refinement stops on the first level whose larger side is at most this.
    pub finest_level_size: u32,
    /// Shifts whose overlap is below this fraction of the image area are not scored.
    pub min_overlap: f64,
    /// A best ZNCC below this gives `None`.
    pub min_zncc: f64,
}

impl Default for ShiftOptions {
    fn default() -> Self {
        Self {
            max_shift_px: 320.0,
            min_level_size: 32,
            finest_level_size: 256,
            min_overlap: 0.4,
            min_zncc: 0.3,
        }
    }
}

/// The translation found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    /// `next − prev`, level-0 pixels.
    pub flow: [f64; 2],
    /// ZNCC on the finest level searched.
    pub zncc: f64,
}

/// ZNCC of `a` and `b` shifted by `(dx, dy)` (pixel `(x, y)` of `a` against `(x + dx, y + dy)`
/// of `b`) over the overlap; `None` when the overlap is below `min_pixels` or flat.
fn zncc_at(a: &GrayF32, b: &GrayF32, dx: i64, dy: i64, min_pixels: usize) -> Option<f64> {
    let (w, h) = (i64::from(a.width()), i64::from(a.height()));
    let (x0, x1) = (0.max(-dx), w.min(w - dx));
    let (y0, y1) = (0.max(-dy), h.min(h - dy));
    if x1 <= x0 || y1 <= y0 || (((x1 - x0) * (y1 - y0)) as usize) < min_pixels {
        return None;
    }
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for y in y0..y1 {
        let ra = &a.row(y as u32)[x0 as usize..x1 as usize];
        let rb = &b.row((y + dy) as u32)[(x0 + dx) as usize..(x1 + dx) as usize];
        // Row sums in f32 (at most a few hundred pixels of values ≤ a few thousand), then f64.
        let (mut pa, mut pb, mut paa, mut pbb, mut pab) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for (&u, &v) in ra.iter().zip(rb) {
            pa += u;
            pb += v;
            paa += u * u;
            pbb += v * v;
            pab += u * v;
        }
        sa += f64::from(pa);
        sb += f64::from(pb);
        saa += f64::from(paa);
        sbb += f64::from(pbb);
        sab += f64::from(pab);
    }
    let n = ((x1 - x0) * (y1 - y0)) as f64;
    let va = saa - sa * sa / n;
    let vb = sbb - sb * sb / n;
    let cov = sab - sa * sb / n;
    let d = (va * vb).sqrt();
    (d > 1e-9 * n).then(|| cov / d)
}

/// The best shift within `±radius` of `centre` on one level.
fn search(
    a: &GrayF32,
    b: &GrayF32,
    centre: (i64, i64),
    radius: i64,
    min_overlap: f64,
) -> Option<((i64, i64), f64)> {
    let min_pixels = (min_overlap * f64::from(a.width()) * f64::from(a.height())) as usize;
    let mut best: Option<((i64, i64), f64)> = None;
    for dy in centre.1 - radius..=centre.1 + radius {
        for dx in centre.0 - radius..=centre.0 + radius {
            if let Some(z) = zncc_at(a, b, dx, dy, min_pixels)
                && best.is_none_or(|(_, s)| z > s)
            {
                best = Some(((dx, dy), z));
            }
        }
    }
    best
}

/// The dominant translation from `prev` to `next` (module doc); `None` when no shift
/// correlates.
///
/// # Errors
/// [`ImageError::InvalidArgument`] for bad options; [`ImageError::SizeMismatch`] when the
/// pyramids' levels differ in size.
pub fn global_shift(
    prev: &Pyramid,
    next: &Pyramid,
    opts: &ShiftOptions,
) -> Result<Option<Shift>, ImageError> {
    let bad = |name, what| Err(ImageError::InvalidArgument { name, what });
    if !(opts.max_shift_px.is_finite() && opts.max_shift_px >= 0.0) {
        return bad("max_shift_px", "must be finite and non-negative");
    }
    if !(opts.min_overlap > 0.0 && opts.min_overlap <= 1.0) {
        return bad("min_overlap", "must be in (0, 1]");
    }
    if !opts.min_zncc.is_finite() {
        return bad("min_zncc", "must be finite");
    }
    let n = prev.len().min(next.len());
    for l in 0..n {
        check_same_size(
            "global shift pyramid level",
            &prev.levels[l],
            &next.levels[l],
        )?;
    }
    if n == 0 {
        return Ok(None);
    }
    let small = |l: usize| {
        let (w, h) = prev.levels[l].size();
        w.min(h)
    };
    // The coarsest level with the smaller side ≥ min_level_size (level 0 if none is).
    let top = (0..n)
        .rev()
        .find(|&l| small(l) >= opts.min_level_size)
        .unwrap_or(0);
    let radius = (opts.max_shift_px / f64::from(1u32 << top)).ceil() as i64;
    let Some((mut d, mut z)) = search(
        &prev.levels[top],
        &next.levels[top],
        (0, 0),
        radius,
        opts.min_overlap,
    ) else {
        return Ok(None);
    };
    let mut level = top;
    while level > 0 {
        let (w, h) = prev.levels[level].size();
        if w.max(h) >= opts.finest_level_size {
            break;
        }
        level -= 1;
        match search(
            &prev.levels[level],
            &next.levels[level],
            (2 * d.0, 2 * d.1),
            2,
            opts.min_overlap,
        ) {
            Some(found) => (d, z) = found,
            None => return Ok(None),
        }
    }
    if z < opts.min_zncc {
        return Ok(None);
    }
    let s = f64::from(1u32 << level);
    Ok(Some(Shift {
        flow: [d.0 as f64 * s, d.1 as f64 * s],
        zncc: z,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::Texture;

    /// Fine texture plus the same at 8× the scale (a natural image has both), shifted.
    fn textured(w: u32, h: u32, shift: [f64; 2]) -> GrayF32 {
        let t = Texture::new(7);
        GrayF32::from_fn(w, h, |x, y| {
            let (u, v) = (f64::from(x) - shift[0], f64::from(y) - shift[1]);
            (t.value(u, v) + t.value(u / 8.0 + 11.0, v / 8.0 - 5.0)) as f32
        })
        .unwrap()
    }

    #[test]
    fn finds_a_large_shift_to_the_level_it_stops_at() {
        let (w, h) = (640, 480);
        let shift = [-153.0, 97.0];
        let p0 = Pyramid::new(&textured(w, h, [0.0, 0.0]), 6, 8);
        let p1 = Pyramid::new(&textured(w, h, shift), 6, 8);
        let s = global_shift(&p0, &p1, &ShiftOptions::default())
            .unwrap()
            .expect("a shift");
        // Stops at the 320 × 240 level: within a level-1 pixel (2 px) of the truth.
        assert!(
            (s.flow[0] - shift[0]).abs() <= 2.0 && (s.flow[1] - shift[1]).abs() <= 2.0,
            "{s:?}"
        );
        assert!(s.zncc > 0.8, "{s:?}");
        // No motion: zero.
        let z = global_shift(&p0, &p0, &ShiftOptions::default())
            .unwrap()
            .unwrap();
        assert_eq!(z.flow, [0.0, 0.0]);
        assert!(z.zncc > 0.999);
    }

    #[test]
    fn flat_unrelated_and_bad_inputs() {
        let (w, h) = (320, 240);
        let p0 = Pyramid::new(&textured(w, h, [0.0, 0.0]), 5, 8);
        let flat = Pyramid::new(&GrayF32::filled(w, h, 10.0).unwrap(), 5, 8);
        assert_eq!(
            global_shift(&p0, &flat, &ShiftOptions::default()).unwrap(),
            None
        );
        // Unrelated texture: nothing correlates above the threshold.
        let other = {
            let t = Texture::new(99);
            GrayF32::from_fn(w, h, |x, y| {
                let (u, v) = (f64::from(y), f64::from(x));
                (t.value(u, v) + t.value(u / 8.0, v / 8.0)) as f32
            })
            .unwrap()
        };
        let po = Pyramid::new(&other, 5, 8);
        let strict = ShiftOptions {
            min_zncc: 0.6,
            ..ShiftOptions::default()
        };
        assert_eq!(global_shift(&p0, &po, &strict).unwrap(), None);
        let small = Pyramid::new(&textured(160, 120, [0.0, 0.0]), 5, 8);
        assert!(global_shift(&p0, &small, &ShiftOptions::default()).is_err());
        let bad = ShiftOptions {
            min_overlap: 0.0,
            ..ShiftOptions::default()
        };
        assert!(global_shift(&p0, &p0, &bad).is_err());
    }
}
