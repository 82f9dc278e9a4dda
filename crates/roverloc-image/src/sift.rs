//! SIFT: scale-invariant keypoints with 128-dimensional gradient-histogram descriptors.
//!
//! Problem: find image points that can be found again after a change of viewpoint (rotation,
//! scale, moderate affine distortion, illumination), each with a descriptor that identifies it.
//!
//! Method: D. G. Lowe, "Distinctive image features from scale-invariant keypoints", IJCV 60(2),
//! 2004 (the patent expired in March 2020), following OpenCV's `SIFT` (`features2d/src/sift*`)
//! in its parameters so that results are comparable:
//! - **Scale space.** Optionally the image is first upsampled ×2 by bilinear interpolation
//!   (OpenCV's default, octave −1), assuming a camera blur of 0.5 px, and blurred to σ = 1.6.
//!   Each octave holds `s + 3` Gaussian images (`s` = 3 layers per octave), σ growing by
//!   `k = 2^{1/s}`, made incrementally; every blur is OpenCV's `GaussianBlur` on a float
//!   image (`⌊8σ + 1⌉ | 1` taps, i.e. a radius of about 4σ, and mirrored borders without the
//!   edge sample repeated, `BORDER_REFLECT_101`), which is what makes the keypoints agree with
//!   OpenCV's to 0.01 px; the next octave starts from image `s` subsampled ×2
//!   (even pixels). Octaves continue while the smaller side stays ≥ 16 pixels or so
//!   (OpenCV's `round(log2(min side) − 2)` octaves).
//! - **Detection.** Extrema of the difference of Gaussians (DoG) over their 26 neighbours in
//!   3 × 3 × 3, above a preliminary threshold (OpenCV's `⌊0.5 · c / s · 255⌋ / 255`), at least
//!   5 pixels from the border.
//! - **Refinement.** Up to 5 Newton steps on the quadratic fit of the DoG in `(x, y, σ)`
//!   (Brown & Lowe 2002), moving to the neighbouring sample while an offset exceeds ½; kept
//!   if the interpolated contrast `|D(x̂)|` is at least `contrast_threshold / s` (Lowe's 0.03
//!   at `s = 3`, OpenCV's 0.04 / 3) and the principal-curvature ratio passes
//!   `tr(H)² / det(H) < (r + 1)² / r` with `r = edge_threshold` (10).
//! - **Orientation.** A 36-bin histogram of gradient directions within radius 4.5 σ, weighted
//!   by magnitude and a Gaussian of 1.5 σ, smoothed by `[1 4 6 4 1] / 16`; every peak above
//!   0.8 of the maximum gives a keypoint, its angle interpolated by a parabola.
//! - **Descriptor.** 4 × 4 spatial cells of 3 σ × 3 σ (rotated to the keypoint orientation)
//!   times 8 orientation bins, samples spread by trilinear interpolation and weighted by a
//!   Gaussian of half the window; normalised, clipped at 0.2, renormalised (unit L2 norm;
//!   OpenCV scales the same vector by 512). Gradient directions (orientation histogram and
//!   descriptor) use OpenCV's `fastAtan2` polynomial (error below 3 · 10⁻⁵ turn, 0.01°).
//!
//! Conventions: keypoint `(x, y)` are level-0 pixel coordinates with `(0, 0)` the centre of
//! the top-left pixel (crate docs). With upsampling, OpenCV reports `(x + 0.25, y + 0.25)` for
//! the same point (its upsampled pixel `k` is at original `k / 2 − 0.25`, and it reports
//! `k / 2`). `sigma` is the blur of the keypoint's scale in level-0 pixels (OpenCV's `size`
//! is `2 σ`). `orientation` is in radians in `[0, 2π)`, measured from +x towards +y (clockwise
//! on screen, y down); it equals OpenCV's `angle` in degrees. Intensities are in `[0, 1]`.
//! Results are deterministic (parallel work is collected in a fixed order).
//!
//! Failure modes: non-finite samples or out-of-range options are typed errors
//! ([`SiftError`]); flat, black or saturated images and images too small for one octave give
//! no keypoints.

use std::f32::consts::TAU;

use rayon::prelude::*;

use crate::image::{GrayF32, Image};

/// Descriptor length: 4 × 4 cells × 8 orientations.
pub const DESCRIPTOR_LEN: usize = 128;

/// A SIFT descriptor (unit L2 norm).
pub type Descriptor = [f32; DESCRIPTOR_LEN];

const IMG_BORDER: i32 = 5;
const MAX_INTERP_STEPS: usize = 5;
const ORI_HIST_BINS: usize = 36;
const ORI_SIG_FCTR: f32 = 1.5;
const ORI_RADIUS: f32 = 3.0 * ORI_SIG_FCTR;
const ORI_PEAK_RATIO: f32 = 0.8;
const DESCR_WIDTH: usize = 4;
const DESCR_HIST_BINS: usize = 8;
const DESCR_SCL_FCTR: f32 = 3.0;
const DESCR_MAG_THR: f32 = 0.2;
/// Blur assumed already present in the input image, pixels.
const INIT_SIGMA: f64 = 0.5;

/// Options of [`sift`].
#[derive(Debug, Clone, PartialEq)]
pub struct SiftOptions {
    /// Keep at most this many keypoints, the strongest by response (0: all).
    pub max_features: usize,
    /// Layers per octave `s` (3).
    pub octave_layers: usize,
    /// Contrast threshold `c`: a keypoint needs `|D(x̂)| ≥ c / s` (0.04, OpenCV).
    pub contrast_threshold: f64,
    /// Edge threshold `r` on the ratio of principal curvatures (10).
    pub edge_threshold: f64,
    /// Blur of the octave base images, pixels of the octave (1.6).
    pub sigma: f64,
    /// Upsample the input ×2 first (octave −1), as OpenCV does by default (true).
    pub upsample: bool,
}

impl Default for SiftOptions {
    fn default() -> Self {
        Self {
            max_features: 0,
            octave_layers: 3,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            sigma: 1.6,
            upsample: true,
        }
    }
}

/// Errors of [`sift`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SiftError {
    /// An option is out of range.
    #[error("invalid SIFT option `{name}`: {what}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// Why.
        what: &'static str,
    },
    /// The image holds a NaN or infinite sample.
    #[error("non-finite image sample at ({x}, {y})")]
    NonFinite {
        /// Column.
        x: u32,
        /// Row.
        y: u32,
    },
}

/// A SIFT keypoint (conventions in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column, level-0 pixels (pixel-centre convention).
    pub x: f64,
    /// Row, level-0 pixels.
    pub y: f64,
    /// Scale σ, level-0 pixels.
    pub sigma: f64,
    /// Orientation, radians in `[0, 2π)`, from +x towards +y.
    pub orientation: f64,
    /// Interpolated DoG contrast `|D(x̂)|` (intensity in `[0, 1]` units).
    pub response: f64,
    /// Octave (−1 for the upsampled one).
    pub octave: i32,
    /// Layer within the octave, with its sub-layer offset (1 ≤ layer ≤ s, ±½).
    pub layer: f64,
}

/// Keypoints and their descriptors (same order).
#[derive(Debug, Clone, Default)]
pub struct SiftFeatures {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// One descriptor per keypoint.
    pub descriptors: Vec<Descriptor>,
}

impl SiftFeatures {
    /// Number of features.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

impl SiftOptions {
    fn validate(&self) -> Result<(), SiftError> {
        let bad = |name, what| Err(SiftError::InvalidOption { name, what });
        if !(1..=16).contains(&self.octave_layers) {
            return bad("octave_layers", "must be in 1..=16");
        }
        if !(self.contrast_threshold.is_finite() && self.contrast_threshold >= 0.0) {
            return bad("contrast_threshold", "must be a finite number ≥ 0");
        }
        if !(self.edge_threshold.is_finite() && self.edge_threshold > 0.0) {
            return bad("edge_threshold", "must be a finite positive number");
        }
        if !(self.sigma.is_finite() && self.sigma > INIT_SIGMA * 2.0 && self.sigma < 100.0) {
            return bad("sigma", "must be in (1, 100) pixels");
        }
        Ok(())
    }
}

/// One octave: `s + 3` Gaussian images and `s + 2` DoG images, all the same size.
struct Octave {
    gauss: Vec<GrayF32>,
    dog: Vec<GrayF32>,
}

/// A keypoint with its position in its octave, before the descriptor.
#[derive(Clone, Copy)]
struct Candidate {
    kp: Keypoint,
    /// Index of the octave in the pyramid (0 = first built).
    o: usize,
    /// Integer layer.
    layer: usize,
    /// Position in octave pixels.
    xo: f32,
    yo: f32,
    /// σ in octave pixels.
    scl: f32,
}

/// Detects SIFT keypoints and computes their descriptors (module docs).
///
/// # Errors
/// [`SiftError::InvalidOption`], [`SiftError::NonFinite`].
pub fn sift(img: &GrayF32, opts: &SiftOptions) -> Result<SiftFeatures, SiftError> {
    opts.validate()?;
    if let Some(i) = img.data().iter().position(|v| !v.is_finite()) {
        let w = img.width() as usize;
        return Err(SiftError::NonFinite {
            x: (i % w) as u32,
            y: (i / w) as u32,
        });
    }
    let s = opts.octave_layers;
    let first_octave: i32 = if opts.upsample { -1 } else { 0 };
    let base = base_image(img, opts);
    let min_side = base.width().min(base.height()) as f64;
    let n_octaves = ((min_side.log2() - 2.0).round() as i64).max(1) as usize;
    let octaves = build_octaves(base, n_octaves, opts);

    let thr = (0.5 * opts.contrast_threshold / s as f64 * 255.0).floor() / 255.0;
    let mut cands: Vec<Candidate> = Vec::new();
    for (o, oct) in octaves.iter().enumerate() {
        let (w, h) = (oct.dog[0].width() as i32, oct.dog[0].height() as i32);
        if w <= 2 * IMG_BORDER + 2 || h <= 2 * IMG_BORDER + 2 {
            continue;
        }
        let rows: Vec<(usize, i32)> = (1..=s)
            .flat_map(|l| (IMG_BORDER..h - IMG_BORDER).map(move |r| (l, r)))
            .collect();
        let found: Vec<Vec<Candidate>> = rows
            .par_iter()
            .map(|&(l, r)| {
                let mut out = Vec::new();
                for c in IMG_BORDER..w - IMG_BORDER {
                    if is_extremum(oct, l, r, c, thr as f32) {
                        detect_at(oct, o, first_octave, l, r, c, opts, &mut out);
                    }
                }
                out
            })
            .collect();
        cands.extend(found.into_iter().flatten());
    }

    // Duplicates (same point, scale and angle) come from equal histogram peaks.
    cands.sort_by(|a, b| {
        (a.kp.x, a.kp.y, a.kp.sigma, a.kp.orientation)
            .partial_cmp(&(b.kp.x, b.kp.y, b.kp.sigma, b.kp.orientation))
            .expect("finite")
    });
    cands.dedup_by(|a, b| {
        a.kp.x == b.kp.x
            && a.kp.y == b.kp.y
            && a.kp.sigma == b.kp.sigma
            && a.kp.orientation == b.kp.orientation
    });
    if opts.max_features > 0 && cands.len() > opts.max_features {
        // Stable sort: equal responses keep their (position) order.
        cands.sort_by(|a, b| b.kp.response.partial_cmp(&a.kp.response).expect("finite"));
        cands.truncate(opts.max_features);
    }
    let descriptors: Vec<Descriptor> = cands
        .par_iter()
        .map(|c| {
            descriptor(
                &octaves[c.o].gauss[c.layer],
                c.xo,
                c.yo,
                c.scl,
                c.kp.orientation as f32,
            )
        })
        .collect();
    Ok(SiftFeatures {
        keypoints: cands.iter().map(|c| c.kp).collect(),
        descriptors,
    })
}

/// The first octave's base image: optionally upsampled ×2, blurred to σ (in its pixels).
fn base_image(img: &GrayF32, opts: &SiftOptions) -> GrayF32 {
    let (src, have) = if opts.upsample {
        (upsample2(img), 2.0 * INIT_SIGMA)
    } else {
        (img.clone(), INIT_SIGMA)
    };
    let diff = (opts.sigma * opts.sigma - have * have).max(0.01).sqrt();
    blur(&src, diff)
}

/// Gaussian blur as OpenCV's `GaussianBlur(src, dst, Size(), σ, σ)` on a float image: the
/// kernel has `⌊8σ + 1⌉ | 1` taps (radius about 4σ), normalised to sum 1, and the borders are
/// reflected without repeating the edge sample (`BORDER_REFLECT_101`: `…, 2, 1 | 0, 1, 2, …`).
/// One pass per output row: the vertical sum into a padded row buffer, then the horizontal
/// sum from it, both as loops over whole rows (vectorisable), using the kernel's symmetry.
fn blur(img: &GrayF32, sigma: f64) -> GrayF32 {
    let n = (((sigma * 8.0 + 1.0).round() as usize) | 1).max(3);
    let r = n / 2;
    let half: Vec<f32> = {
        let e: Vec<f64> = (0..=r)
            .map(|i| (-0.5 * (i * i) as f64 / (sigma * sigma)).exp())
            .collect();
        let sum = e[0] + 2.0 * e[1..].iter().sum::<f64>();
        e.iter().map(|v| (v / sum) as f32).collect()
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    let src = img.data();
    let refl = |i: isize, len: usize| -> usize { reflect101(i, len) };
    let mut out = vec![0.0f32; w * h];
    let rows_per_task = (16384 / w.max(1)).clamp(1, 64);
    out.par_chunks_mut(w * rows_per_task)
        .enumerate()
        .for_each(|(chunk, dst)| {
            let mut buf = vec![0.0f32; w + 2 * r];
            for (k, orow) in dst.chunks_exact_mut(w).enumerate() {
                let y = chunk * rows_per_task + k;
                {
                    let mid = &mut buf[r..r + w];
                    let c = &src[y * w..(y + 1) * w];
                    for (b, &v) in mid.iter_mut().zip(c) {
                        *b = half[0] * v;
                    }
                    for (i, &kv) in half.iter().enumerate().skip(1) {
                        let ya = refl(y as isize - i as isize, h);
                        let yb = refl(y as isize + i as isize, h);
                        let a = &src[ya * w..(ya + 1) * w];
                        let b = &src[yb * w..(yb + 1) * w];
                        for ((m, &p), &q) in mid.iter_mut().zip(a).zip(b) {
                            *m += kv * (p + q);
                        }
                    }
                }
                for i in 1..=r {
                    buf[r - i] = buf[r + refl(-(i as isize), w)];
                    buf[r + w - 1 + i] = buf[r + refl((w - 1 + i) as isize, w)];
                }
                let centre = &buf[r..r + w];
                for (o, &v) in orow.iter_mut().zip(centre) {
                    *o = half[0] * v;
                }
                for (i, &kv) in half.iter().enumerate().skip(1) {
                    let a = &buf[r - i..r - i + w];
                    let b = &buf[r + i..r + i + w];
                    for ((o, &p), &q) in orow.iter_mut().zip(a).zip(b) {
                        *o += kv * (p + q);
                    }
                }
            }
        });
    Image::from_vec(w as u32, h as u32, out).expect("same size as the input")
}

/// Index `i` reflected into `0..len` without repeating the edge (`BORDER_REFLECT_101`);
/// a one-sample axis maps everything to 0.
fn reflect101(mut i: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * (n - 1) - i;
        } else {
            return i as usize;
        }
    }
}

/// Bilinear ×2 upsampling: output pixel `k` samples the input at `k / 2 − 1/4` (pixel centres;
/// OpenCV's `INTER_LINEAR` resize), replicated borders. The weights are ¾ and ¼.
fn upsample2(img: &GrayF32) -> GrayF32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (w2, h2) = (2 * w, 2 * h);
    // Taps (i0, i1, weight of i1) for output index k.
    let taps = |k: usize, n: usize| -> (usize, usize, f32) {
        let i = k / 2;
        if k.is_multiple_of(2) {
            // k/2 − ¼ = i − ¼: between i − 1 (¼) and i (¾).
            (i.saturating_sub(1), i, 0.75)
        } else {
            // i + ¼: between i (¾) and i + 1 (¼).
            (i, (i + 1).min(n - 1), 0.25)
        }
    };
    let xt: Vec<_> = (0..w2).map(|k| taps(k, w)).collect();
    let mut out = vec![0.0f32; w2 * h2];
    out.par_chunks_mut(w2).enumerate().for_each(|(k, row)| {
        let (y0, y1, fy) = taps(k, h);
        let (r0, r1) = (img.row(y0 as u32), img.row(y1 as u32));
        for (o, &(x0, x1, fx)) in row.iter_mut().zip(&xt) {
            let a = r0[x0] + fx * (r0[x1] - r0[x0]);
            let b = r1[x0] + fx * (r1[x1] - r1[x0]);
            *o = a + fy * (b - a);
        }
    });
    Image::from_vec(w2 as u32, h2 as u32, out).expect("non-empty")
}

fn build_octaves(base: GrayF32, n_octaves: usize, opts: &SiftOptions) -> Vec<Octave> {
    let s = opts.octave_layers;
    let k = 2f64.powf(1.0 / s as f64);
    // Incremental blurs: image i has total σ₀ kⁱ.
    let incr: Vec<f64> = (1..s + 3)
        .map(|i| {
            let prev = opts.sigma * k.powi(i as i32 - 1);
            let total = prev * k;
            (total * total - prev * prev).sqrt()
        })
        .collect();
    let mut octaves: Vec<Octave> = Vec::with_capacity(n_octaves);
    let mut first = base;
    for o in 0..n_octaves {
        if o > 0 {
            let prev = &octaves[o - 1].gauss[s];
            if prev.width() < 2 || prev.height() < 2 {
                break;
            }
            first = decimate2(prev);
        }
        let mut gauss = Vec::with_capacity(s + 3);
        gauss.push(first.clone());
        for sig in &incr {
            let next = blur(gauss.last().expect("non-empty"), *sig);
            gauss.push(next);
        }
        let dog: Vec<GrayF32> = gauss
            .par_windows(2)
            .map(|p| {
                let d = p[1].data().iter().zip(p[0].data()).map(|(a, b)| a - b);
                Image::from_vec(p[0].width(), p[0].height(), d.collect()).expect("same size")
            })
            .collect();
        octaves.push(Octave { gauss, dog });
    }
    octaves
}

/// Every second pixel (the even ones), so that octave pixel `i` is at `2 i` of the one below.
fn decimate2(img: &GrayF32) -> GrayF32 {
    let (w, h) = (img.width() / 2, img.height() / 2);
    Image::from_fn(w.max(1), h.max(1), |x, y| img.get(2 * x, 2 * y)).expect("non-empty")
}

#[inline]
fn at(img: &GrayF32, x: i32, y: i32) -> f32 {
    img.data()[y as usize * img.width() as usize + x as usize]
}

/// Whether DoG sample `(c, r)` of layer `l` is above the threshold and not exceeded by any
/// of its 26 neighbours (≥ all for a maximum, ≤ all for a minimum, as OpenCV).
#[inline]
fn is_extremum(oct: &Octave, l: usize, r: i32, c: i32, thr: f32) -> bool {
    let v = at(&oct.dog[l], c, r);
    if v.abs() <= thr {
        return false;
    }
    let w = oct.dog[l].width() as usize;
    let base = r as usize * w + c as usize;
    for (li, d) in oct.dog[l - 1..=l + 1].iter().enumerate() {
        let d = d.data();
        for dr in [-(w as isize), 0, w as isize] {
            let row = (base as isize + dr) as usize;
            for q in &d[row - 1..=row + 1] {
                if li == 1 && dr == 0 && std::ptr::eq(q, &d[base]) {
                    continue;
                }
                if (v > 0.0 && *q > v) || (v < 0.0 && *q < v) {
                    return false;
                }
            }
        }
    }
    true
}

/// Refines an extremum, applies the contrast and edge tests, assigns orientations and
/// pushes one candidate per orientation.
#[allow(clippy::too_many_arguments)]
fn detect_at(
    oct: &Octave,
    o: usize,
    first_octave: i32,
    l: usize,
    r: i32,
    c: i32,
    opts: &SiftOptions,
    out: &mut Vec<Candidate>,
) {
    let s = opts.octave_layers;
    let (w, h) = (oct.dog[0].width() as i32, oct.dog[0].height() as i32);
    let (mut l, mut r, mut c) = (l as i32, r, c);
    let mut x = [0.0f32; 3]; // offsets (c, r, layer)
    let mut converged = false;
    for _ in 0..MAX_INTERP_STEPS {
        let (g, hs) = derivatives(oct, l as usize, r, c);
        let Some(dx) = solve3(&hs, &g) else {
            return;
        };
        x = [-dx[0], -dx[1], -dx[2]];
        if x.iter().all(|v| v.abs() < 0.5) {
            converged = true;
            break;
        }
        if x.iter().any(|v| v.abs() > 1e6) {
            return;
        }
        c += x[0].round() as i32;
        r += x[1].round() as i32;
        l += x[2].round() as i32;
        if l < 1
            || l > s as i32
            || c < IMG_BORDER
            || c >= w - IMG_BORDER
            || r < IMG_BORDER
            || r >= h - IMG_BORDER
        {
            return;
        }
    }
    if !converged {
        return;
    }
    let (g, hs) = derivatives(oct, l as usize, r, c);
    let d0 = at(&oct.dog[l as usize], c, r);
    let contr = d0 + 0.5 * (g[0] * x[0] + g[1] * x[1] + g[2] * x[2]);
    if (contr.abs() as f64) * (s as f64) < opts.contrast_threshold {
        return;
    }
    let (dxx, dyy, dxy) = (hs[0][0], hs[1][1], hs[0][1]);
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let e = opts.edge_threshold as f32;
    if det <= 0.0 || tr * tr * e >= (e + 1.0) * (e + 1.0) * det {
        return;
    }
    let xo = c as f32 + x[0];
    let yo = r as f32 + x[1];
    let layer = l as f32 + x[2];
    let scl = opts.sigma as f32 * 2f32.powf(layer / s as f32);
    let oct_scale = 2f64.powi(o as i32 + first_octave);
    // Octave pixel i is at base pixel 2^o i; the upsampled base pixel k at original k/2 − ¼.
    let to_level0 = |v: f32| {
        let b = f64::from(v) * 2f64.powi(o as i32);
        if first_octave < 0 { b * 0.5 - 0.25 } else { b }
    };
    let gimg = &oct.gauss[l as usize];
    let mut hist = [0.0f32; ORI_HIST_BINS];
    let radius = (ORI_RADIUS * scl).round() as i32;
    let omax = orientation_hist(gimg, c, r, radius, ORI_SIG_FCTR * scl, &mut hist);
    let n = ORI_HIST_BINS;
    for j in 0..n {
        let lft = hist[(j + n - 1) % n];
        let rgt = hist[(j + 1) % n];
        let v = hist[j];
        if v > lft && v > rgt && v >= ORI_PEAK_RATIO * omax {
            let mut bin = j as f32 + 0.5 * (lft - rgt) / (lft - 2.0 * v + rgt);
            if bin < 0.0 {
                bin += n as f32;
            } else if bin >= n as f32 {
                bin -= n as f32;
            }
            let mut ang = f64::from(bin) * std::f64::consts::TAU / n as f64;
            if ang >= std::f64::consts::TAU {
                ang = 0.0;
            }
            out.push(Candidate {
                kp: Keypoint {
                    x: to_level0(xo),
                    y: to_level0(yo),
                    sigma: f64::from(scl) * oct_scale,
                    orientation: ang,
                    response: f64::from(contr.abs()),
                    octave: o as i32 + first_octave,
                    layer: f64::from(layer),
                },
                o,
                layer: l as usize,
                xo,
                yo,
                scl,
            });
        }
    }
}

/// Gradient `(Dx, Dy, Dσ)` and Hessian of the DoG at `(c, r, l)` by central differences.
fn derivatives(oct: &Octave, l: usize, r: i32, c: i32) -> ([f32; 3], [[f32; 3]; 3]) {
    let (p, m, n) = (&oct.dog[l - 1], &oct.dog[l], &oct.dog[l + 1]);
    let v = at(m, c, r);
    let g = [
        0.5 * (at(m, c + 1, r) - at(m, c - 1, r)),
        0.5 * (at(m, c, r + 1) - at(m, c, r - 1)),
        0.5 * (at(n, c, r) - at(p, c, r)),
    ];
    let dxx = at(m, c + 1, r) + at(m, c - 1, r) - 2.0 * v;
    let dyy = at(m, c, r + 1) + at(m, c, r - 1) - 2.0 * v;
    let dss = at(n, c, r) + at(p, c, r) - 2.0 * v;
    let dxy = 0.25
        * (at(m, c + 1, r + 1) - at(m, c - 1, r + 1) - at(m, c + 1, r - 1) + at(m, c - 1, r - 1));
    let dxs = 0.25 * (at(n, c + 1, r) - at(n, c - 1, r) - at(p, c + 1, r) + at(p, c - 1, r));
    let dys = 0.25 * (at(n, c, r + 1) - at(n, c, r - 1) - at(p, c, r + 1) + at(p, c, r - 1));
    (g, [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]])
}

/// Solves the 3 × 3 system `H x = b` (Cramer's rule in f64); `None` if singular.
fn solve3(hs: &[[f32; 3]; 3], b: &[f32; 3]) -> Option<[f32; 3]> {
    let m = |i: usize, j: usize| f64::from(hs[i][j]);
    let det3 = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let a = [
        [m(0, 0), m(0, 1), m(0, 2)],
        [m(1, 0), m(1, 1), m(1, 2)],
        [m(2, 0), m(2, 1), m(2, 2)],
    ];
    let d = det3(a);
    if !d.is_finite() || d.abs() < 1e-30 {
        return None;
    }
    let mut x = [0.0f32; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut ak = a;
        for i in 0..3 {
            ak[i][k] = f64::from(b[i]);
        }
        *xk = (det3(ak) / d) as f32;
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Fills the smoothed 36-bin orientation histogram around integer `(c, r)`; returns its max.
fn orientation_hist(
    img: &GrayF32,
    c: i32,
    r: i32,
    radius: i32,
    sigma: f32,
    hist: &mut [f32; ORI_HIST_BINS],
) -> f32 {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let n = ORI_HIST_BINS;
    let mut raw = [0.0f32; ORI_HIST_BINS];
    let expf = -1.0 / (2.0 * sigma * sigma);
    // The Gaussian weight is separable: exp((i² + j²) s) = exp(i² s) exp(j² s).
    let ex: Vec<f32> = (0..=radius.max(0))
        .map(|i| ((i * i) as f32 * expf).exp())
        .collect();
    for i in -radius..=radius {
        let y = r + i;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let wy = ex[i.unsigned_abs() as usize];
        for j in -radius..=radius {
            let x = c + j;
            if x <= 0 || x >= w - 1 {
                continue;
            }
            let gx = at(img, x + 1, y) - at(img, x - 1, y);
            let gy = at(img, x, y + 1) - at(img, x, y - 1);
            let wgt = wy * ex[j.unsigned_abs() as usize];
            // Nearest bin; `+ 0.5` then truncation rounds the non-negative value.
            let bin = ((fast_atan2_turns(gy, gx) * n as f32 + 0.5) as usize) % n;
            raw[bin] += wgt * (gx * gx + gy * gy).sqrt();
        }
    }
    let mut mx = 0.0f32;
    for j in 0..n {
        let v = (raw[(j + n - 2) % n] + raw[(j + 2) % n]) * (1.0 / 16.0)
            + (raw[(j + n - 1) % n] + raw[(j + 1) % n]) * (4.0 / 16.0)
            + raw[j] * (6.0 / 16.0);
        hist[j] = v;
        mx = mx.max(v);
    }
    mx
}

/// The 4 × 4 × 8 descriptor at octave position `(xo, yo)`, scale `scl`, orientation `theta`
/// (module docs).
fn descriptor(img: &GrayF32, xo: f32, yo: f32, scl: f32, theta: f32) -> Descriptor {
    const D: usize = DESCR_WIDTH;
    const N: usize = DESCR_HIST_BINS;
    let (w, h) = (img.width() as i32, img.height() as i32);
    let hist_width = DESCR_SCL_FCTR * scl;
    let diag = ((w * w + h * h) as f32).sqrt();
    let radius = (hist_width * std::f32::consts::SQRT_2 * (D as f32 + 1.0) * 0.5)
        .round()
        .min(diag) as i32;
    let (sin_t, cos_t) = theta.sin_cos();
    let (cos_t, sin_t) = (cos_t / hist_width, sin_t / hist_width);
    let exp_scale = -1.0 / (D as f32 * D as f32 * 0.5);
    let theta_turns = theta / TAU;
    let (cx, cy) = (xo.round() as i32, yo.round() as i32);
    let mut hist = [0.0f32; (D + 2) * (D + 2) * (N + 2)];
    let half = D as f32 / 2.0 - 0.5;
    // The window weight exp((u² + v²) s) is separable in the image axes, since the rotation
    // keeps the length: u² + v² = (dx² + dy²) / hist_width².
    let exp_px = exp_scale / (hist_width * hist_width);
    let ex: Vec<f32> = (-radius..=radius)
        .map(|j| {
            let dx = (cx + j) as f32 - xo;
            (dx * dx * exp_px).exp()
        })
        .collect();
    // Offsets (in cells) inside the window are within `lim` of the centre along both axes.
    let lim = half + 1.0;
    for i in -radius..=radius {
        let y = cy + i;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let dy = y as f32 - yo;
        let wy = (dy * dy * exp_px).exp();
        // Only columns with u = cos·dx + sin·dy and v = −sin·dx + cos·dy both in (−lim, lim)
        // can fall in the window (an interval of dx, widened by a pixel; the test below stays).
        let (mut lo, mut hi) = (-radius as f32, radius as f32);
        for (a, b) in [(cos_t, sin_t * dy), (-sin_t, cos_t * dy)] {
            if a.abs() > 1e-12 {
                let (p, q) = ((-lim - b) / a, (lim - b) / a);
                lo = lo.max(p.min(q) - 1.0);
                hi = hi.min(p.max(q) + 1.0);
            }
        }
        let dx0 = cx as f32 - xo;
        let j_lo = ((lo - dx0).floor() as i32).max(-radius);
        let j_hi = ((hi - dx0).ceil() as i32).min(radius);
        for j in j_lo..=j_hi {
            let x = cx + j;
            if x <= 0 || x >= w - 1 {
                continue;
            }
            let dx = x as f32 - xo;
            // Offsets in the keypoint frame (rotated by −θ), in cells.
            let u = cos_t * dx + sin_t * dy;
            let v = -sin_t * dx + cos_t * dy;
            let cbin = u + half;
            let rbin = v + half;
            if !(rbin > -1.0 && rbin < D as f32 && cbin > -1.0 && cbin < D as f32) {
                continue;
            }
            let gx = at(img, x + 1, y) - at(img, x - 1, y);
            let gy = at(img, x, y + 1) - at(img, x, y - 1);
            let mut ang = fast_atan2_turns(gy, gx) - theta_turns;
            if ang < 0.0 {
                ang += 1.0;
            }
            let mag = (gx * gx + gy * gy).sqrt() * (wy * ex[(j + radius) as usize]);
            let obin = ang * N as f32;
            // rbin, cbin > −1 and obin ≥ 0: truncation of the shifted values is the floor.
            // The `min` guards f32 rounding: for rbin just below D, rbin + 1 rounds to D + 1.
            let r0 = ((rbin + 1.0) as i32 - 1).min(D as i32 - 1);
            let c0 = ((cbin + 1.0) as i32 - 1).min(D as i32 - 1);
            let o0 = obin as i32;
            let (fr, fc, fo) = (rbin - r0 as f32, cbin - c0 as f32, obin - o0 as f32);
            let o0 = if o0 >= N as i32 { o0 - N as i32 } else { o0 };
            let v_r1 = mag * fr;
            let v_r0 = mag - v_r1;
            let v_rc11 = v_r1 * fc;
            let v_rc10 = v_r1 - v_rc11;
            let v_rc01 = v_r0 * fc;
            let v_rc00 = v_r0 - v_rc01;
            let v_rco111 = v_rc11 * fo;
            let v_rco110 = v_rc11 - v_rco111;
            let v_rco101 = v_rc10 * fo;
            let v_rco100 = v_rc10 - v_rco101;
            let v_rco011 = v_rc01 * fo;
            let v_rco010 = v_rc01 - v_rco011;
            let v_rco001 = v_rc00 * fo;
            let v_rco000 = v_rc00 - v_rco001;
            let idx = ((r0 + 1) as usize * (D + 2) + (c0 + 1) as usize) * (N + 2) + o0 as usize;
            hist[idx] += v_rco000;
            hist[idx + 1] += v_rco001;
            hist[idx + (N + 2)] += v_rco010;
            hist[idx + (N + 3)] += v_rco011;
            hist[idx + (D + 2) * (N + 2)] += v_rco100;
            hist[idx + (D + 2) * (N + 2) + 1] += v_rco101;
            hist[idx + (D + 3) * (N + 2)] += v_rco110;
            hist[idx + (D + 3) * (N + 2) + 1] += v_rco111;
        }
    }
    let mut out = [0.0f32; DESCRIPTOR_LEN];
    for i in 0..D {
        for j in 0..D {
            let idx = ((i + 1) * (D + 2) + (j + 1)) * (N + 2);
            // Wrap the orientation bins N and N + 1 onto 0 and 1.
            let (wn, wn1) = (hist[idx + N], hist[idx + N + 1]);
            for k in 0..N {
                let extra = match k {
                    0 => wn,
                    1 => wn1,
                    _ => 0.0,
                };
                out[(i * D + j) * N + k] = hist[idx + k] + extra;
            }
        }
    }
    let nrm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    let thr = nrm * DESCR_MAG_THR;
    for v in &mut out {
        *v = v.min(thr);
    }
    let nrm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    if nrm > f32::EPSILON {
        for v in &mut out {
            *v /= nrm;
        }
    }
    out
}

/// `atan2(y, x)` in turns, in `[0, 1]` (1 only by rounding), by OpenCV's `fastAtan2`
/// polynomial (degree 7 in `min(|x|, |y|) / max(|x|, |y|)`, error below 3 · 10⁻⁵ turn, 0.01°);
/// `(0, 0)` gives 0.
#[inline]
fn fast_atan2_turns(y: f32, x: f32) -> f32 {
    const TAU64: f64 = std::f64::consts::TAU;
    const P1: f32 = (0.999_787_841_279_480_7 / TAU64) as f32;
    const P3: f32 = (-0.325_808_397_464_097_5 / TAU64) as f32;
    const P5: f32 = (0.155_578_651_846_328_1 / TAU64) as f32;
    const P7: f32 = (-0.044_326_555_547_921_28 / TAU64) as f32;
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    let c = num / (den + f32::MIN_POSITIVE);
    let c2 = c * c;
    let mut a = (((P7 * c2 + P5) * c2 + P3) * c2 + P1) * c;
    if ax < ay {
        a = 0.25 - a;
    }
    if x < 0.0 {
        a = 0.5 - a;
    }
    if y < 0.0 {
        a = 1.0 - a;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_within_3e5_turn_of_atan2() {
        assert_eq!(fast_atan2_turns(0.0, 0.0), 0.0);
        for k in 0..3600 {
            let a = k as f32 * TAU / 3600.0;
            for r in [1e-3f32, 1.0, 300.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let t = fast_atan2_turns(y, x);
                let d = (t - y.atan2(x).rem_euclid(TAU) / TAU + 0.5).rem_euclid(1.0) - 0.5;
                assert!(d.abs() < 3e-5, "{a} {r}: {d}");
            }
        }
    }

    #[test]
    fn blur_is_a_reflect101_convolution_with_an_8_sigma_kernel() {
        assert_eq!(
            (-3..8).map(|i| reflect101(i, 5)).collect::<Vec<_>>(),
            [3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]
        );
        assert_eq!(reflect101(-4, 1), 0);
        let img = Image::from_fn(23, 7, |x, y| ((x * 7 + y * 13) % 11) as f32 / 11.0).unwrap();
        let sigma = 1.3;
        let n = ((sigma * 8.0 + 1.0f64).round() as usize) | 1; // 11 taps
        let r = (n / 2) as isize;
        let k: Vec<f64> = (-r..=r)
            .map(|i| (-0.5 * (i * i) as f64 / (sigma * sigma)).exp())
            .collect();
        let ks: f64 = k.iter().sum();
        let b = blur(&img, sigma);
        for y in 0..7isize {
            for x in 0..23isize {
                let mut acc = 0.0;
                for (i, ki) in k.iter().enumerate() {
                    for (j, kj) in k.iter().enumerate() {
                        let yy = reflect101(y + i as isize - r, 7) as u32;
                        let xx = reflect101(x + j as isize - r, 23) as u32;
                        acc += ki * kj / (ks * ks) * f64::from(img.get(xx, yy));
                    }
                }
                assert!((acc - f64::from(b.get(x as u32, y as u32))).abs() < 1e-5);
            }
        }
        let c = GrayF32::filled(3, 2, 0.25).unwrap();
        assert!(blur(&c, 2.0).data().iter().all(|v| (v - 0.25).abs() < 1e-6));
    }
}
