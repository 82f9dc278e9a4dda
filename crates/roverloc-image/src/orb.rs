//! ORB: oriented FAST keypoints with rotated BRIEF binary descriptors, over a scale pyramid.
//!
//! Problem: many features per image, fast to detect, describe and match (Hamming distance on
//! 256 bits), invariant to in-plane rotation and moderately to scale — the speed end of the
//! front end (visual odometry, dense tracks), where SIFT (`sift.rs`) is the quality end.
//!
//! Method: Rublee et al. 2011 ("ORB: an efficient alternative to SIFT or SURF", ICCV), in the
//! form OpenCV's `ORB_create()` defaults made standard:
//! 1. A pyramid of `num_levels` images, each `scale_factor` smaller than the last (bilinear,
//!    pixel-centre aligned). Level `l` receives `n_l ∝ scale_factor^(−l)` of the
//!    `max_features` budget (a geometric series; the last level takes the remainder).
//! 2. FAST-9 (`fast.rs`) with 3 × 3 non-maximum suppression, at least `edge_threshold` pixels
//!    from the border; the `2 n_l` best by FAST score are ranked again by the Harris response
//!    `det M − k (tr M)²` of the Sobel structure tensor over a 7 × 7 block, and the best `n_l`
//!    kept (ties: raster order).
//! 3. Orientation by the intensity centroid of the disc of radius `patch_size / 2`:
//!    `θ = atan2(m₀₁, m₁₀)`, `m_pq = Σ xᵖ yᵠ I(x, y)`.
//! 4. Descriptor on the level image blurred with a 7-tap Gaussian (σ = 2, as OpenCV): bit `i` is
//!    `I(R_θ a_i) < I(R_θ b_i)` for 256 point pairs `(a_i, b_i)` rotated by θ, sampled at the
//!    nearest pixel.
//!
//! The point pairs: ORB's published pattern is the result of a greedy decorrelation search on
//! a training set; here the pairs are BRIEF's "G II" sampling (Calonder et al. 2010: both
//! points i.i.d. isotropic Gaussian, σ = patch_size / 5), drawn once from a fixed SplitMix64
//! stream (so the bits never change with a dependency's RNG) and kept inside the disc of radius
//! `patch_size / 2`, so that any rotation stays within the patch. `bench/peers/sift_match.py
//! --orb` measures it side by side with OpenCV's ORB on the same images.
//!
//! Conventions: keypoints in level-0 pixels with `(0, 0)` the centre of the top-left pixel;
//! `angle` in radians from +x towards +y (y down); `size` the patch diameter in level-0 pixels
//! (OpenCV's `size`); `response` the Harris response of the level image in full-scale units;
//! descriptors 32 bytes, bit `i` in byte `i / 8`, position `i % 8` (least significant first).
//! FAST thresholds are 8-bit grey levels as in `fast.rs`.
//! Failure modes: invalid options → [`ImageError::InvalidArgument`]; a flat, black or saturated
//! image, or one smaller than the patch, gives no features; NaN samples give no corners there
//! (every comparison with NaN is false).

use std::borrow::Cow;
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::fast::{FastOptions, detect_fast};
use crate::filter::separable;
use crate::image::{GrayF32, ImageError};

/// Options of [`orb`]. Defaults are OpenCV's `ORB_create()`.
#[derive(Debug, Clone, PartialEq)]
pub struct OrbOptions {
    /// Feature budget over all levels (500).
    pub max_features: usize,
    /// Size ratio of consecutive pyramid levels (1.2).
    pub scale_factor: f64,
    /// Pyramid levels (8).
    pub num_levels: usize,
    /// Minimum distance of a keypoint from the border of its level, pixels (31).
    pub edge_threshold: u32,
    /// Diameter of the oriented patch, pixels (31).
    pub patch_size: u32,
    /// FAST threshold, 8-bit grey levels (20).
    pub fast_threshold: f32,
    /// Harris `k` (0.04).
    pub harris_k: f32,
}

impl Default for OrbOptions {
    fn default() -> Self {
        Self {
            max_features: 500,
            scale_factor: 1.2,
            num_levels: 8,
            edge_threshold: 31,
            patch_size: 31,
            fast_threshold: 20.0,
            harris_k: 0.04,
        }
    }
}

/// An ORB keypoint (conventions in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbKeypoint {
    /// Column, level-0 pixels.
    pub x: f64,
    /// Row, level-0 pixels.
    pub y: f64,
    /// Orientation, radians.
    pub angle: f64,
    /// Patch diameter, level-0 pixels.
    pub size: f64,
    /// Harris response.
    pub response: f32,
    /// Pyramid level.
    pub level: usize,
}

/// Keypoints with their 256-bit descriptors (same order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OrbFeatures {
    /// The keypoints.
    pub keypoints: Vec<OrbKeypoint>,
    /// The descriptors.
    pub descriptors: Vec<[u8; 32]>,
}

impl OrbFeatures {
    /// Number of features.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True without features.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

impl OrbOptions {
    fn validate(&self) -> Result<(), ImageError> {
        let bad = |name, what| Err(ImageError::InvalidArgument { name, what });
        if !(self.scale_factor > 1.0 && self.scale_factor.is_finite()) {
            return bad("ORB scale_factor", "must be a finite number above 1");
        }
        if self.num_levels == 0 || self.num_levels > 32 {
            return bad("ORB num_levels", "must be 1..=32");
        }
        if self.patch_size < 7 || self.patch_size > 101 {
            return bad("ORB patch_size", "must be 7..=101 pixels");
        }
        if !(self.fast_threshold >= 0.0 && self.fast_threshold.is_finite()) {
            return bad("ORB fast_threshold", "must be a non-negative number");
        }
        if !self.harris_k.is_finite() {
            return bad("ORB harris_k", "must be finite");
        }
        Ok(())
    }

    /// The feature budget of each level (geometric in `1/scale_factor`, remainder last).
    fn level_budgets(&self) -> Vec<usize> {
        let f = 1.0 / self.scale_factor;
        let n = self.num_levels;
        let first = self.max_features as f64 * (1.0 - f) / (1.0 - f.powi(n as i32));
        let mut out = Vec::with_capacity(n);
        let mut used = 0;
        for l in 0..n - 1 {
            let k = (first * f.powi(l as i32)).round() as usize;
            let k = k.min(self.max_features - used);
            out.push(k);
            used += k;
        }
        out.push(self.max_features - used);
        out
    }
}

/// OpenCV's ORB smoothing: a 7-tap Gaussian, σ = 2, normalised.
const BLUR_7: [f32; 7] = [
    0.070_159_33,
    0.131_074_88,
    0.190_712_82,
    0.216_105_94,
    0.190_712_82,
    0.131_074_88,
    0.070_159_33,
];

/// Bilinear resize to `w × h` with pixel centres aligned (`x_src = (x + ½)·W/w − ½`).
pub fn resize_bilinear(img: &GrayF32, w: u32, h: u32) -> Result<GrayF32, ImageError> {
    let (sw, sh) = img.size();
    if w == 0 || h == 0 || sw == 0 || sh == 0 {
        return Err(ImageError::InvalidArgument {
            name: "resize size",
            what: "source and target sizes must be non-zero",
        });
    }
    let sx = f64::from(sw) / f64::from(w);
    let sy = f64::from(sh) / f64::from(h);
    // Horizontal taps once per column.
    let cols: Vec<(usize, usize, f32)> = (0..w)
        .map(|x| {
            let u = ((f64::from(x) + 0.5) * sx - 0.5).clamp(0.0, f64::from(sw - 1));
            let x0 = u.floor() as usize;
            let x1 = (x0 + 1).min(sw as usize - 1);
            (x0, x1, (u - x0 as f64) as f32)
        })
        .collect();
    let data = img.data();
    let mut out = vec![0.0f32; w as usize * h as usize];
    out.par_chunks_mut(w as usize)
        .enumerate()
        .for_each(|(y, row)| {
            let v = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, f64::from(sh - 1));
            let y0 = v.floor() as usize;
            let y1 = (y0 + 1).min(sh as usize - 1);
            let fy = (v - y0 as f64) as f32;
            let r0 = &data[y0 * sw as usize..(y0 + 1) * sw as usize];
            let r1 = &data[y1 * sw as usize..(y1 + 1) * sw as usize];
            for (o, &(x0, x1, fx)) in row.iter_mut().zip(&cols) {
                let a = r0[x0] + fx * (r0[x1] - r0[x0]);
                let b = r1[x0] + fx * (r1[x1] - r1[x0]);
                *o = a + fy * (b - a);
            }
        });
    GrayF32::from_vec(w, h, out)
}

/// SplitMix64 (Steele et al. 2014): a fixed stream for the test pattern.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The 256 BRIEF point pairs for a patch of radius `r` (module docs), `[ax, ay, bx, by]`.
fn pattern(patch_size: u32) -> Vec<[i32; 4]> {
    let r = f64::from(patch_size / 2);
    let sigma = f64::from(patch_size) / 5.0;
    let mut state = 0x0b5e_55ed_u64 ^ u64::from(patch_size);
    let mut uniform = move || (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
    let mut point = || loop {
        // Box–Muller; rounded to pixels, kept inside the disc.
        let u1 = uniform().max(f64::MIN_POSITIVE);
        let u2 = uniform();
        let m = sigma * (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        let (x, y) = ((m * c).round(), (m * s).round());
        if x * x + y * y <= r * r {
            return [x as i32, y as i32];
        }
    };
    (0..256)
        .map(|_| {
            loop {
                let a = point();
                let b = point();
                if a != b {
                    break [a[0], a[1], b[0], b[1]];
                }
            }
        })
        .collect()
}

fn default_pattern() -> &'static [[i32; 4]] {
    static P: OnceLock<Vec<[i32; 4]>> = OnceLock::new();
    P.get_or_init(|| pattern(31))
}

/// Harris response `det M − k (tr M)²` of the 3 × 3 Sobel structure tensor summed over the
/// 7 × 7 block centred on `(x, y)`; the caller keeps the block and its Sobel taps inside.
fn harris_response(img: &GrayF32, x: u32, y: u32, k: f32) -> f32 {
    let w = img.width() as usize;
    let d = img.data();
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for yy in y as usize - 3..=y as usize + 3 {
        for xx in x as usize - 3..=x as usize + 3 {
            let p = |dx: isize, dy: isize| {
                d[((yy as isize + dy) as usize) * w + (xx as isize + dx) as usize]
            };
            let gx = (p(1, -1) + 2.0 * p(1, 0) + p(1, 1)) - (p(-1, -1) + 2.0 * p(-1, 0) + p(-1, 1));
            let gy = (p(-1, 1) + 2.0 * p(0, 1) + p(1, 1)) - (p(-1, -1) + 2.0 * p(0, -1) + p(1, -1));
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    // Sobel weights sum to 4 per side; scale to intensity units per pixel as OpenCV does.
    let s = 1.0 / (4.0 * 7.0);
    let (a, b, c) = (a * s * s, b * s * s, c * s * s);
    a * c - b * b - k * (a + c) * (a + c)
}

/// Intensity-centroid orientation on the disc of radius `r` around `(x, y)`.
fn ic_angle(img: &GrayF32, x: u32, y: u32, r: i32) -> f64 {
    let w = img.width() as usize;
    let d = img.data();
    let (mut m01, mut m10) = (0.0f64, 0.0f64);
    for dy in -r..=r {
        let half = ((r * r - dy * dy) as f64).sqrt().floor() as i32;
        let row = (y as i32 + dy) as usize * w;
        for dx in -half..=half {
            let v = f64::from(d[row + (x as i32 + dx) as usize]);
            m10 += f64::from(dx) * v;
            m01 += f64::from(dy) * v;
        }
    }
    m01.atan2(m10)
}

/// The rotated-BRIEF descriptor at `(x, y)` with orientation `angle` on the blurred level.
fn describe(blur: &GrayF32, x: u32, y: u32, angle: f64, pattern: &[[i32; 4]]) -> [u8; 32] {
    let w = blur.width() as isize;
    let d = blur.data();
    let (s, c) = angle.sin_cos();
    // Nearest pixel: floor(v + ½) by truncating a positive number (|v| ≤ patch radius).
    let round = |v: f64| (v + 1024.5) as isize - 1024;
    let at = |px: i32, py: i32| {
        let u = round(c * f64::from(px) - s * f64::from(py));
        let v = round(s * f64::from(px) + c * f64::from(py));
        d[((y as isize + v) * w + x as isize + u) as usize]
    };
    let mut out = [0u8; 32];
    for (i, p) in pattern.iter().enumerate() {
        if at(p[0], p[1]) < at(p[2], p[3]) {
            out[i / 8] |= 1 << (i % 8);
        }
    }
    out
}

/// Detects and describes up to `max_features` ORB features (module docs).
///
/// # Errors
/// [`ImageError::InvalidArgument`] for invalid options.
pub fn orb(img: &GrayF32, opts: &OrbOptions) -> Result<OrbFeatures, ImageError> {
    opts.validate()?;
    let half = opts.patch_size / 2;
    // Room for the rotated patch, the blur taps and the 7 × 7 Harris block.
    let border = opts
        .edge_threshold
        .max((f64::from(half) * std::f64::consts::SQRT_2).ceil() as u32)
        .max(half + 4);
    let pat_owned;
    let pat: &[[i32; 4]] = if opts.patch_size == 31 {
        default_pattern()
    } else {
        pat_owned = pattern(opts.patch_size);
        &pat_owned
    };
    let budgets = opts.level_budgets();
    let (w0, h0) = img.size();
    // Level sizes; levels too small for the border are dropped.
    let mut levels = Vec::new();
    for (l, &n) in budgets.iter().enumerate() {
        let s = opts.scale_factor.powi(l as i32);
        let w = (f64::from(w0) / s).round() as u32;
        let h = (f64::from(h0) / s).round() as u32;
        if w <= 2 * border || h <= 2 * border || n == 0 {
            continue;
        }
        levels.push((l, w, h, n));
    }
    let per_level: Vec<Result<OrbFeatures, ImageError>> = levels
        .par_iter()
        .map(|&(l, w, h, n)| {
            let level = if l == 0 {
                Cow::Borrowed(img)
            } else {
                Cow::Owned(resize_bilinear(img, w, h)?)
            };
            let level: &GrayF32 = &level;
            let corners = detect_fast(
                level,
                &FastOptions {
                    threshold: opts.fast_threshold,
                    nonmax: true,
                    max_corners: 0,
                },
            )?;
            let mut corners: Vec<_> = corners
                .into_iter()
                .filter(|c| c.x >= border && c.y >= border && c.x < w - border && c.y < h - border)
                .collect();
            // Best 2n by FAST score (stable: ties keep raster order), then best n by Harris.
            corners.sort_by(|a, b| b.score.total_cmp(&a.score));
            corners.truncate(2 * n);
            let mut scored: Vec<(f32, u32, u32)> = corners
                .iter()
                .map(|c| (harris_response(level, c.x, c.y, opts.harris_k), c.x, c.y))
                .collect();
            scored.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1))));
            scored.truncate(n);
            let blur = separable(level, &BLUR_7, &BLUR_7);
            let sx = f64::from(w0) / f64::from(w);
            let sy = f64::from(h0) / f64::from(h);
            let scale = opts.scale_factor.powi(l as i32);
            let mut kps = Vec::with_capacity(scored.len());
            let mut descs = Vec::with_capacity(scored.len());
            for &(response, x, y) in &scored {
                let angle = ic_angle(level, x, y, half as i32);
                descs.push(describe(&blur, x, y, angle, pat));
                kps.push(OrbKeypoint {
                    x: (f64::from(x) + 0.5) * sx - 0.5,
                    y: (f64::from(y) + 0.5) * sy - 0.5,
                    angle,
                    size: f64::from(opts.patch_size) * scale,
                    response,
                    level: l,
                });
            }
            Ok(OrbFeatures {
                keypoints: kps,
                descriptors: descs,
            })
        })
        .collect();
    let mut out = OrbFeatures::default();
    for r in per_level {
        let f = r?;
        out.keypoints.extend(f.keypoints);
        out.descriptors.extend(f.descriptors);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::{MatchOptions, match_descriptors};
    use crate::synthetic::Texture;

    fn textured(w: u32, h: u32, seed: u64) -> GrayF32 {
        let t = Texture::new(seed);
        GrayF32::from_fn(w, h, |x, y| t.value(f64::from(x), f64::from(y)) as f32).unwrap()
    }

    #[test]
    fn pattern_is_fixed_inside_the_disc_and_varied() {
        let p = pattern(31);
        assert_eq!(p.len(), 256);
        assert_eq!(p, pattern(31), "deterministic");
        for q in &p {
            for (x, y) in [(q[0], q[1]), (q[2], q[3])] {
                assert!(x * x + y * y <= 15 * 15);
            }
        }
        let distinct: std::collections::HashSet<_> = p.iter().collect();
        assert!(distinct.len() > 250);
    }

    #[test]
    fn blur_kernel_is_the_normalised_gaussian() {
        let g: Vec<f64> = (-3..=3)
            .map(|i: i32| (-f64::from(i * i) / 8.0).exp())
            .collect();
        let s: f64 = g.iter().sum();
        for (k, v) in BLUR_7.iter().zip(&g) {
            assert!((f64::from(*k) - v / s).abs() < 1e-7);
        }
    }

    #[test]
    fn budgets_sum_to_the_total_and_decrease() {
        let b = OrbOptions::default().level_budgets();
        assert_eq!(b.iter().sum::<usize>(), 500);
        assert!(b.windows(2).take(6).all(|w| w[0] >= w[1]), "{b:?}");
    }

    #[test]
    fn resize_keeps_a_linear_ramp_linear() {
        let img = GrayF32::from_fn(120, 90, |x, y| {
            (0.01 * f64::from(x) + 0.02 * f64::from(y)) as f32
        })
        .unwrap();
        let r = resize_bilinear(&img, 100, 75).unwrap();
        // Interior pixel (50, 40) maps to source (60.1, 48.1) in pixel-centre terms.
        let u = (50.5 * 1.2) - 0.5;
        let v = (40.5 * 1.2) - 0.5;
        assert!((f64::from(r.get(50, 40)) - (0.01 * u + 0.02 * v)).abs() < 1e-5);
        assert!(resize_bilinear(&img, 0, 10).is_err());
    }

    /// A rotated and shifted copy: matches must map through the known transform.
    #[test]
    fn matches_survive_rotation_and_translation() {
        let a = textured(320, 320, 3);
        let (th, tx, ty) = (0.5f64, 6.0, -4.0);
        let (s, c) = th.sin_cos();
        let (cx, cy) = (160.0, 160.0);
        // b(x) = a(R⁻¹(x − c − t) + c): a point p of a appears at R(p − c) + c + t in b.
        let t = Texture::new(3);
        let b = GrayF32::from_fn(320, 320, |x, y| {
            let (dx, dy) = (f64::from(x) - cx - tx, f64::from(y) - cy - ty);
            let (u, v) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
            t.value(u, v) as f32
        })
        .unwrap();
        let opts = OrbOptions {
            max_features: 400,
            ..OrbOptions::default()
        };
        let fa = orb(&a, &opts).unwrap();
        let fb = orb(&b, &opts).unwrap();
        assert!(
            fa.len() > 200 && fb.len() > 200,
            "{} {}",
            fa.len(),
            fb.len()
        );
        let m = match_descriptors(
            &fa.descriptors,
            &fb.descriptors,
            &MatchOptions {
                ratio: 0.8,
                mutual: true,
                ..MatchOptions::default()
            },
        );
        let good = m
            .iter()
            .filter(|m| {
                let p = &fa.keypoints[m.query];
                let q = &fb.keypoints[m.train];
                let (dx, dy) = (p.x - cx, p.y - cy);
                let (ex, ey) = (c * dx - s * dy + cx + tx, s * dx + c * dy + cy + ty);
                (ex - q.x).hypot(ey - q.y) < 2.5
            })
            .count();
        assert!(m.len() >= 60, "{} matches", m.len());
        assert!(good as f64 >= 0.9 * m.len() as f64, "{good} of {}", m.len());
        // The orientation follows the rotation.
        let dth: Vec<f64> = m
            .iter()
            .map(|m| {
                let d = fb.keypoints[m.train].angle - fa.keypoints[m.query].angle - th;
                d.sin().atan2(d.cos()).abs()
            })
            .collect();
        let median = {
            let mut v = dth.clone();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        assert!(median < 0.1, "median orientation error {median}");
    }

    #[test]
    fn flat_small_and_invalid_inputs() {
        let flat = GrayF32::filled(200, 200, 0.5).unwrap();
        assert!(orb(&flat, &OrbOptions::default()).unwrap().is_empty());
        let black = GrayF32::filled(200, 200, 0.0).unwrap();
        assert!(orb(&black, &OrbOptions::default()).unwrap().is_empty());
        let tiny = textured(40, 40, 1);
        assert!(orb(&tiny, &OrbOptions::default()).unwrap().is_empty());
        let bad = OrbOptions {
            scale_factor: 1.0,
            ..OrbOptions::default()
        };
        assert!(orb(&tiny, &bad).is_err());
        let nan = GrayF32::from_fn(120, 120, |x, _| if x == 60 { f32::NAN } else { 0.5 }).unwrap();
        assert!(orb(&nan, &OrbOptions::default()).is_ok());
    }
}
