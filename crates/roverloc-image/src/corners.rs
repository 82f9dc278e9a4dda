//! Shi–Tomasi and Harris corners from the structure tensor, with a spread-out selection.
//!
//! Problem: points that can be located in two directions — the input of KLT tracking and of
//! descriptor matching — evenly spread over the image and reproducible.
//! Method: the structure tensor `M = Σ_w [Ix² IxIy; IxIy Iy²]` (Scharr gradients, module
//! [`crate::gradient`]) averaged over a window (box of `block_size` pixels or a Gaussian), and
//! its response: the smaller eigenvalue (Shi & Tomasi 1994, "Good features to track", CVPR)
//! or `det M − k (tr M)²` (Harris & Stephens 1988, "A combined corner and edge detector").
//! Candidates are local maxima over a `(2r + 1)²` neighbourhood above
//! `max(quality · max response, min_response)` — the relative threshold is OpenCV
//! `goodFeaturesToTrack`'s `qualityLevel`, the absolute floor makes a flat, black or
//! saturated image give no corners at all. They are taken greedily by decreasing response,
//! skipping any closer than `min_distance` to one already taken and, with a [`Grid`], any in
//! a cell that already holds `per_cell` corners (for an even spread). Optionally the position
//! is refined to sub-pixel accuracy by the vertex of a quadratic fitted to the 3 × 3 response
//! around the maximum.
//! Conventions: responses are in (intensity / pixel)² with intensities in `[0, 1]`; corner
//! `(x, y)` is in pixel-centre coordinates (crate docs). Ties are broken by raster order, so
//! the output is deterministic.
//! Failure modes: [`ImageError::InvalidArgument`] for a non-positive block size, quality
//! outside `[0, 1]`, negative distances or an empty grid; otherwise the result may simply be
//! empty. Sub-pixel offsets are clamped to half a pixel (a saddle or a plateau gives none).

use rayon::prelude::*;

use crate::filter::{gaussian_kernel, separable};
use crate::gradient::{GradientOperator, gradients};
use crate::image::{GrayF32, Image, ImageError};

/// Which corner response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Response {
    /// The smaller eigenvalue of the structure tensor (Shi–Tomasi).
    ShiTomasi,
    /// `det M − k (tr M)²` (Harris; `k` ≈ 0.04).
    Harris {
        /// Trace weight.
        k: f32,
    },
}

/// The averaging window of the structure tensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    /// A `block_size × block_size` box (mean).
    Box,
    /// A Gaussian of standard deviation `sigma` pixels (radius `⌈3σ⌉`).
    Gaussian {
        /// Standard deviation, pixels.
        sigma: f64,
    },
}

/// Sub-pixel refinement of the integer response maxima.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubPixel {
    /// Integer positions.
    None,
    /// Vertex of a quadratic fitted to the 3 × 3 response (cheap; on a blurred checkerboard
    /// biased by up to ~0.15 px with a Gaussian window of σ = 1.5 and ~0.4 px with the 3 × 3
    /// box, whose response peak is flat-topped).
    Quadratic,
    /// The point nearest, in least squares, to every gradient line of the surrounding window,
    /// `q = (Σ g gᵀ)⁻¹ Σ g gᵀ x` (Förstner & Gülch 1987; OpenCV's `cornerSubPix`), iterated
    /// from the quadratic vertex over a 7 × 7 Gaussian-weighted window. Exact for ideal L- and
    /// X-junctions; falls back to the quadratic vertex if it moves more than a pixel.
    Gradient,
}

/// Bucketing of the selection into `cols × rows` image cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Cells across.
    pub cols: u32,
    /// Cells down.
    pub rows: u32,
    /// At most this many corners per cell (the best ones).
    pub per_cell: usize,
}

/// Options of [`detect_corners`].
#[derive(Debug, Clone, PartialEq)]
pub struct CornerOptions {
    /// Response function (default Shi–Tomasi).
    pub response: Response,
    /// Averaging window (default box).
    pub window: Window,
    /// Box side, pixels, odd (default 3, as OpenCV).
    pub block_size: u32,
    /// Gradient operator (default Scharr).
    pub gradient: GradientOperator,
    /// Non-maximum suppression radius: a candidate is the maximum of its `(2r + 1)²`
    /// neighbourhood (default 1, i.e. 3 × 3).
    pub nms_radius: u32,
    /// Relative threshold: at least `quality · max response` (default 0.01).
    pub quality: f32,
    /// Absolute threshold on the response (default `1e-6`: a gradient of about a quarter of an
    /// 8-bit grey level per pixel in both directions).
    pub min_response: f32,
    /// Minimum distance between corners, pixels (default 10).
    pub min_distance: f64,
    /// At most this many corners (default 1000); 0 for no limit.
    pub max_corners: usize,
    /// Optional bucketing (default none).
    pub grid: Option<Grid>,
    /// Pixels this close to the image border are never corners (default 2).
    pub border: u32,
    /// Sub-pixel refinement (default [`SubPixel::Gradient`]).
    pub subpixel: SubPixel,
}

impl Default for CornerOptions {
    fn default() -> Self {
        Self {
            response: Response::ShiTomasi,
            window: Window::Box,
            block_size: 3,
            gradient: GradientOperator::Scharr,
            nms_radius: 1,
            quality: 0.01,
            min_response: 1e-6,
            min_distance: 10.0,
            max_corners: 1000,
            grid: None,
            border: 2,
            subpixel: SubPixel::Gradient,
        }
    }
}

/// A detected corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Column, pixel-centre coordinates.
    pub x: f64,
    /// Row.
    pub y: f64,
    /// Response at the integer maximum.
    pub response: f32,
}

fn invalid(name: &'static str, what: &'static str) -> ImageError {
    ImageError::InvalidArgument { name, what }
}

fn check(opts: &CornerOptions) -> Result<(), ImageError> {
    if opts.block_size == 0 || opts.block_size.is_multiple_of(2) {
        return Err(invalid("block_size", "must be odd and positive"));
    }
    if !(0.0..=1.0).contains(&opts.quality) {
        return Err(invalid("quality", "must be in [0, 1]"));
    }
    if !(opts.min_response.is_finite() && opts.min_response >= 0.0) {
        return Err(invalid("min_response", "must be finite and non-negative"));
    }
    if !(opts.min_distance.is_finite() && opts.min_distance >= 0.0) {
        return Err(invalid("min_distance", "must be finite and non-negative"));
    }
    if let Some(g) = opts.grid
        && (g.cols == 0 || g.rows == 0 || g.per_cell == 0)
    {
        return Err(invalid(
            "grid",
            "needs at least one cell and one corner per cell",
        ));
    }
    if let Response::Harris { k } = opts.response
        && !(k.is_finite() && k >= 0.0)
    {
        return Err(invalid("harris k", "must be finite and non-negative"));
    }
    Ok(())
}

/// The window-averaged structure tensor `(Σ Ix², Σ IxIy, Σ Iy²)` (means over the window).
///
/// # Errors
/// [`ImageError::InvalidArgument`] for a bad block size or Gaussian σ.
pub fn structure_tensor(
    img: &GrayF32,
    window: Window,
    block_size: u32,
    op: GradientOperator,
) -> Result<(GrayF32, GrayF32, GrayF32), ImageError> {
    let kernel = match window {
        Window::Box => {
            if block_size == 0 || block_size.is_multiple_of(2) {
                return Err(invalid("block_size", "must be odd and positive"));
            }
            vec![1.0 / block_size as f32; block_size as usize]
        }
        Window::Gaussian { sigma } => gaussian_kernel(sigma)?,
    };
    let (gx, gy) = gradients(img, op);
    let prod = |f: fn(f32, f32) -> f32| {
        let data = gx
            .data()
            .iter()
            .zip(gy.data())
            .map(|(&a, &b)| f(a, b))
            .collect();
        let im = Image::from_vec(img.width(), img.height(), data).expect("same size");
        separable(&im, &kernel, &kernel)
    };
    Ok((prod(|a, _| a * a), prod(|a, b| a * b), prod(|_, b| b * b)))
}

/// The smaller eigenvalue of `[a b; b c]`.
#[inline]
pub fn min_eigenvalue(a: f32, b: f32, c: f32) -> f32 {
    let h = 0.5 * (a - c);
    0.5 * (a + c) - (h * h + b * b).sqrt()
}

/// The corner response at every pixel (module docs).
///
/// # Errors
/// As [`structure_tensor`].
pub fn response_map(img: &GrayF32, opts: &CornerOptions) -> Result<GrayF32, ImageError> {
    check(opts)?;
    let (xx, xy, yy) = structure_tensor(img, opts.window, opts.block_size, opts.gradient)?;
    let resp = opts.response;
    let data = xx
        .data()
        .par_iter()
        .zip(xy.data().par_iter())
        .zip(yy.data().par_iter())
        .map(|((&a, &b), &c)| match resp {
            Response::ShiTomasi => min_eigenvalue(a, b, c),
            Response::Harris { k } => a * c - b * b - k * (a + c) * (a + c),
        })
        .collect();
    Ok(Image::from_vec(img.width(), img.height(), data).expect("same size"))
}

/// Local maxima of `resp` over `(2r + 1)²` neighbourhoods that reach `threshold`, at least
/// `border` pixels inside, sorted by decreasing response (ties in raster order). A plateau
/// yields its first pixel in raster order.
pub fn local_maxima(resp: &GrayF32, r: u32, threshold: f32, border: u32) -> Vec<Corner> {
    let (w, h) = (resp.width() as i64, resp.height() as i64);
    let b = i64::from(border);
    let r = i64::from(r);
    if w <= 2 * b || h <= 2 * b {
        return Vec::new();
    }
    let rows: Vec<Vec<Corner>> = (b..h - b)
        .into_par_iter()
        .map(|y| {
            let mut out = Vec::new();
            for x in b..w - b {
                let v = resp.get(x as u32, y as u32);
                if !(v >= threshold && v.is_finite()) {
                    continue;
                }
                let mut is_max = true;
                'n: for dy in -r..=r {
                    for dx in -r..=r {
                        if dx == 0 && dy == 0 {
                            continue;
                        }
                        let Some(u) = resp.get_checked(x + dx, y + dy) else {
                            continue;
                        };
                        // Earlier neighbours (raster order) must be strictly smaller.
                        let earlier = dy < 0 || (dy == 0 && dx < 0);
                        if u > v || (earlier && u == v) {
                            is_max = false;
                            break 'n;
                        }
                    }
                }
                if is_max {
                    out.push(Corner {
                        x: x as f64,
                        y: y as f64,
                        response: v,
                    });
                }
            }
            out
        })
        .collect();
    let mut all: Vec<Corner> = rows.into_iter().flatten().collect();
    // Stable sort: equal responses keep raster order.
    all.sort_by(|a, b| b.response.total_cmp(&a.response));
    all
}

/// The sub-pixel offset of the maximum of a quadratic fitted to the 3 × 3 values `v`
/// (row-major, centre `v[4]`), each component clamped to `[−½, ½]`; zero for a saddle.
pub fn quadratic_peak(v: &[f32; 9]) -> [f64; 2] {
    let f = |i: usize| f64::from(v[i]);
    let dx = 0.5 * (f(5) - f(3));
    let dy = 0.5 * (f(7) - f(1));
    let dxx = f(5) - 2.0 * f(4) + f(3);
    let dyy = f(7) - 2.0 * f(4) + f(1);
    let dxy = 0.25 * (f(8) - f(6) - f(2) + f(0));
    let det = dxx * dyy - dxy * dxy;
    let clamp = |t: f64| {
        if t.is_finite() {
            t.clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    if det > 0.0 && dxx < 0.0 {
        // A proper maximum: solve the 2 × 2 Newton step.
        let ox = -(dyy * dx - dxy * dy) / det;
        let oy = -(dxx * dy - dxy * dx) / det;
        [clamp(ox), clamp(oy)]
    } else {
        // Fall back to separate 1-D parabolas where they are concave.
        let ox = if dxx < 0.0 { -dx / dxx } else { 0.0 };
        let oy = if dyy < 0.0 { -dy / dyy } else { 0.0 };
        [clamp(ox), clamp(oy)]
    }
}

fn refine(resp: &GrayF32, c: &mut Corner) {
    let (x, y) = (c.x as i64, c.y as i64);
    let mut v = [0.0f32; 9];
    for (i, o) in v.iter_mut().enumerate() {
        let (dx, dy) = (i as i64 % 3 - 1, i as i64 / 3 - 1);
        *o = resp.get_clamped(x + dx, y + dy);
    }
    let [ox, oy] = quadratic_peak(&v);
    c.x += ox;
    c.y += oy;
}

/// Gradient-line refinement ([`SubPixel::Gradient`]) from `start` over a `(2r + 1)²` window of
/// integer pixels with Gaussian weights (σ = r / 2 + ½); `None` if the normal matrix is
/// singular or the window leaves the image.
pub fn refine_gradient(gx: &GrayF32, gy: &GrayF32, start: [f64; 2], r: i64) -> Option<[f64; 2]> {
    let mut q = start;
    let sigma = r as f64 / 2.0 + 0.5;
    let n = (2 * r + 1) as usize;
    // The Gaussian weight is separable: 2 (2r + 1) exponentials per iteration, not (2r + 1)².
    let (mut wx, mut wy) = (vec![0.0f64; n], vec![0.0f64; n]);
    let g = |e: f64| (-(e * e) / (2.0 * sigma * sigma)).exp();
    for _ in 0..10 {
        let (cx, cy) = (q[0].round() as i64, q[1].round() as i64);
        for (i, d) in (-r..=r).enumerate() {
            wx[i] = g((cx + d) as f64 - q[0]);
            wy[i] = g((cy + d) as f64 - q[1]);
        }
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
        for (j, dy) in (-r..=r).enumerate() {
            for (i, dx) in (-r..=r).enumerate() {
                let (x, y) = (cx + dx, cy + dy);
                let (g1, g2) = (gx.get_checked(x, y)?, gy.get_checked(x, y)?);
                let w = wx[i] * wy[j];
                let (g1, g2) = (f64::from(g1), f64::from(g2));
                let (gxx, gxy, gyy) = (w * g1 * g1, w * g1 * g2, w * g2 * g2);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * x as f64 + gxy * y as f64;
                by += gxy * x as f64 + gyy * y as f64;
            }
        }
        let det = a * c - b * b;
        if det.is_nan() || det <= 1e-12 * (a + c) * (a + c) {
            return None;
        }
        let nq = [(c * bx - b * by) / det, (a * by - b * bx) / det];
        let moved = (nq[0] - q[0]).hypot(nq[1] - q[1]);
        q = nq;
        if !(q[0].is_finite() && q[1].is_finite()) {
            return None;
        }
        if moved < 1e-3 {
            break;
        }
    }
    Some(q)
}

/// Greedy selection by decreasing response with a minimum distance, an optional per-cell cap
/// and a total cap (module docs). `candidates` must be sorted by decreasing response.
pub fn select(
    candidates: &[Corner],
    width: u32,
    height: u32,
    min_distance: f64,
    grid: Option<Grid>,
    max_corners: usize,
) -> Vec<Corner> {
    let max_corners = if max_corners == 0 {
        usize::MAX
    } else {
        max_corners
    };
    // Occupancy of min-distance cells: corners closer than `min_distance` are in the same or a
    // neighbouring cell.
    let cell = min_distance.max(1.0);
    let (gw, gh) = (
        (f64::from(width) / cell).ceil() as usize + 1,
        (f64::from(height) / cell).ceil() as usize + 1,
    );
    let mut occupied: Vec<Vec<[f64; 2]>> = vec![Vec::new(); gw * gh];
    let mut per_cell = grid.map(|g| vec![0usize; g.cols as usize * g.rows as usize]);
    let d2 = min_distance * min_distance;
    let mut out = Vec::new();
    for c in candidates {
        if out.len() >= max_corners {
            break;
        }
        let bucket = grid.map(|g| {
            let cx = ((c.x.max(0.0) * f64::from(g.cols) / f64::from(width)) as usize)
                .min(g.cols as usize - 1);
            let cy = ((c.y.max(0.0) * f64::from(g.rows) / f64::from(height)) as usize)
                .min(g.rows as usize - 1);
            cy * g.cols as usize + cx
        });
        if let (Some(b), Some(g), Some(counts)) = (bucket, grid, per_cell.as_ref())
            && counts[b] >= g.per_cell
        {
            continue;
        }
        let (ix, iy) = (
            ((c.x.max(0.0) / cell) as usize).min(gw - 1),
            ((c.y.max(0.0) / cell) as usize).min(gh - 1),
        );
        if min_distance > 0.0 {
            let mut close = false;
            'search: for jy in iy.saturating_sub(1)..=(iy + 1).min(gh - 1) {
                for jx in ix.saturating_sub(1)..=(ix + 1).min(gw - 1) {
                    for p in &occupied[jy * gw + jx] {
                        let (ex, ey) = (p[0] - c.x, p[1] - c.y);
                        if ex * ex + ey * ey < d2 {
                            close = true;
                            break 'search;
                        }
                    }
                }
            }
            if close {
                continue;
            }
            occupied[iy * gw + ix].push([c.x, c.y]);
        }
        if let (Some(b), Some(counts)) = (bucket, per_cell.as_mut()) {
            counts[b] += 1;
        }
        out.push(*c);
    }
    out
}

/// Detects corners (module docs), strongest first.
///
/// # Errors
/// [`ImageError::InvalidArgument`] for bad options.
pub fn detect_corners(img: &GrayF32, opts: &CornerOptions) -> Result<Vec<Corner>, ImageError> {
    let resp = response_map(img, opts)?;
    let max = resp
        .data()
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max);
    let threshold = (opts.quality * max).max(opts.min_response);
    if max < threshold || max <= 0.0 {
        return Ok(Vec::new());
    }
    let mut cands = local_maxima(&resp, opts.nms_radius, threshold, opts.border);
    match opts.subpixel {
        SubPixel::None => {}
        SubPixel::Quadratic => cands.iter_mut().for_each(|c| refine(&resp, c)),
        SubPixel::Gradient => {
            let (gx, gy) = gradients(img, opts.gradient);
            cands.par_iter_mut().for_each(|c| {
                let (x0, y0) = (c.x, c.y);
                refine(&resp, c);
                if let Some([x, y]) = refine_gradient(&gx, &gy, [c.x, c.y], 3)
                    && (x - x0).abs() <= 1.0
                    && (y - y0).abs() <= 1.0
                {
                    c.x = x;
                    c.y = y;
                }
            });
        }
    }
    Ok(select(
        &cands,
        img.width(),
        img.height(),
        opts.min_distance,
        opts.grid,
        opts.max_corners,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::gaussian_blur;

    /// A checkerboard of `s`-pixel squares whose corners lie at `x0 + i s`, `y0 + j s`
    /// (pixel-centre coordinates), area-sampled 8 × 8 per pixel and lightly blurred.
    fn checkerboard(w: u32, h: u32, s: f64, x0: f64, y0: f64) -> GrayF32 {
        let n = 8;
        let img = GrayF32::from_fn(w, h, |x, y| {
            let mut acc = 0.0;
            for j in 0..n {
                for i in 0..n {
                    let u = f64::from(x) - 0.5 + (i as f64 + 0.5) / n as f64 - x0;
                    let v = f64::from(y) - 0.5 + (j as f64 + 0.5) / n as f64 - y0;
                    let parity = ((u / s).floor() as i64 + (v / s).floor() as i64).rem_euclid(2);
                    acc += parity as f32;
                }
            }
            0.2 + 0.6 * acc / (n * n) as f32
        })
        .unwrap();
        gaussian_blur(&img, 0.7).unwrap()
    }

    #[test]
    fn checkerboard_corners_at_known_positions() {
        for (x0, y0) in [(9.5, 9.5), (10.3, 9.8), (9.7, 10.2)] {
            let img = checkerboard(80, 64, 12.0, x0, y0);
            for response in [Response::ShiTomasi, Response::Harris { k: 0.04 }] {
                let opts = CornerOptions {
                    response,
                    window: Window::Gaussian { sigma: 1.5 },
                    min_distance: 5.0,
                    border: 4,
                    ..CornerOptions::default()
                };
                let corners = detect_corners(&img, &opts).unwrap();
                // Interior junctions: x0 + 12 i for i = 0..5, y0 + 12 j for j = 0..4.
                let mut found = 0;
                for i in 0..6 {
                    for j in 0..5 {
                        let (tx, ty) = (x0 + 12.0 * i as f64, y0 + 12.0 * j as f64);
                        if tx < 6.0 || ty < 6.0 || tx > 73.0 || ty > 57.0 {
                            continue;
                        }
                        let best = corners
                            .iter()
                            .map(|c| ((c.x - tx).hypot(c.y - ty), c))
                            .min_by(|a, b| a.0.total_cmp(&b.0))
                            .unwrap();
                        assert!(
                            best.0 < 0.1,
                            "{response:?} corner ({tx}, {ty}): nearest {:?} at {}",
                            best.1,
                            best.0
                        );
                        found += 1;
                    }
                }
                assert!(found >= 20, "{found}");
            }
        }
    }

    #[test]
    fn quadratic_refinement_is_within_a_fifth_of_a_pixel() {
        let img = checkerboard(80, 64, 12.0, 10.3, 9.8);
        let opts = CornerOptions {
            subpixel: SubPixel::Quadratic,
            window: Window::Gaussian { sigma: 1.5 },
            min_distance: 5.0,
            border: 4,
            ..CornerOptions::default()
        };
        let corners = detect_corners(&img, &opts).unwrap();
        let near = |tx: f64, ty: f64| {
            corners
                .iter()
                .map(|c| (c.x - tx).hypot(c.y - ty))
                .fold(f64::INFINITY, f64::min)
        };
        for (tx, ty) in [(22.3, 21.8), (46.3, 33.8), (58.3, 45.8)] {
            assert!(near(tx, ty) < 0.2, "({tx}, {ty}): {}", near(tx, ty));
        }
    }

    #[test]
    fn flat_black_and_saturated_images_give_no_corners() {
        let opts = CornerOptions::default();
        for v in [0.0, 0.5, 1.0] {
            let img = GrayF32::filled(40, 30, v).unwrap();
            assert!(detect_corners(&img, &opts).unwrap().is_empty());
        }
        let tiny = GrayF32::filled(1, 1, 0.3).unwrap();
        assert!(detect_corners(&tiny, &opts).unwrap().is_empty());
        // 8-bit quantisation noise alone (±½ grey level) stays under the floor.
        let q = GrayF32::from_fn(40, 30, |x, y| ((x * 7 + y * 13) % 2) as f32 / 255.0).unwrap();
        let b = gaussian_blur(&q, 1.0).unwrap();
        assert!(detect_corners(&b, &opts).unwrap().is_empty());
        let bad = CornerOptions {
            block_size: 4,
            ..opts
        };
        assert!(detect_corners(&tiny, &bad).is_err());
    }

    #[test]
    fn selection_respects_distance_grid_and_cap() {
        let img = checkerboard(120, 96, 6.0, 5.5, 5.5);
        let opts = CornerOptions {
            min_distance: 8.0,
            ..CornerOptions::default()
        };
        let c = detect_corners(&img, &opts).unwrap();
        assert!(c.len() > 20);
        for (i, a) in c.iter().enumerate() {
            for b in &c[i + 1..] {
                assert!((a.x - b.x).hypot(a.y - b.y) >= 8.0 - 1.0, "{a:?} {b:?}");
            }
        }
        let grid = Grid {
            cols: 4,
            rows: 3,
            per_cell: 2,
        };
        let g = detect_corners(
            &img,
            &CornerOptions {
                grid: Some(grid),
                ..opts.clone()
            },
        )
        .unwrap();
        assert!(g.len() <= 24 && g.len() >= 20, "{}", g.len());
        let capped = detect_corners(
            &img,
            &CornerOptions {
                max_corners: 5,
                ..opts.clone()
            },
        )
        .unwrap();
        assert_eq!(capped.len(), 5);
        assert_eq!(capped, detect_corners(&img, &opts).unwrap()[..5]);
    }

    #[test]
    fn quadratic_peak_recovers_a_paraboloid_vertex() {
        let (px, py) = (0.3, -0.2);
        let mut v = [0.0f32; 9];
        for (i, o) in v.iter_mut().enumerate() {
            let (x, y) = ((i % 3) as f64 - 1.0, (i / 3) as f64 - 1.0);
            *o = (1.0 - (x - px).powi(2) - 0.5 * (y - py).powi(2)) as f32;
        }
        let [ox, oy] = quadratic_peak(&v);
        assert!((ox - px).abs() < 1e-6 && (oy - py).abs() < 1e-6);
    }
}
