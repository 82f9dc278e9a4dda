//! Pyramidal Lucas–Kanade (KLT) point tracking, inverse compositional.
//!
//! Problem: where did each point of the previous image go in the next one? For every point
//! `p`, find the translation `d` minimising `Σ_w [I(p + d + x) − λ T(x) − β]²` over a square
//! window `w`, where `T` is the previous image around `p`, and report whether the answer can
//! be trusted.
//! Method: coarse to fine over the two [`Pyramid`]s (Bouguet 2000, "Pyramidal implementation
//! of the Lucas Kanade feature tracker", OpenCV's `calcOpticalFlowPyrLK`): the flow found at
//! level `l + 1` doubled is the start at level `l`. At each level the Gauss–Newton steps are
//! inverse compositional (Baker & Matthews 2004, "Lucas–Kanade 20 years on: a unifying
//! framework", IJCV 56(3), §3.2): the Jacobian `[∂T/∂x, ∂T/∂y]` and its 2 × 2 Hessian come
//! from the template once per point and level, and each iteration only samples the next image
//! (bilinearly — one set of weights per window, since the warp is a translation), forms
//! `b = Σ Jᵀ e` with `e = I(p + d + x) − T(x)`, and updates `d ← d − H⁻¹ b`. Iterations stop
//! when the step is below `epsilon` pixels, after `max_iterations`, or when the step reverses
//! (the point oscillates between two pixels: the midpoint is taken, as OpenCV does). With
//! [`KltOptions::gain_bias`] the model also has a gain `λ` and bias `β` (linear appearance
//! variation, Baker, Gross & Matthews 2003, "Lucas–Kanade 20 years on, part 3"); the
//! Jacobian `[Tx, Ty, T, 1]` stays constant because the geometric part is solved for `λ Δd`.
//! Template gradients are Scharr derivatives ([`crate::gradient`]'s taps) of the template:
//! the window grown by one pixel is interpolated once and the 3 × 3 filters run on that
//! patch, which equals interpolating whole-image gradients (both are linear) without
//! computing or reading them. `b = Σ ∇T · I − Σ ∇T · T`: the template part is summed once per
//! level, so an iteration only interpolates the next image and forms two dot products.
//! Borders: only window pixels inside both images count, as in OpenCV, whose derivative
//! images are zero outside. A pixel whose bilinear support leaves the previous image gets
//! zero gradient (the template's rows and columns inside it are a rectangle); where the
//! window in the next image reaches past its border, the normal equations (Hessian and
//! `Σ ∇T · T`) are rebuilt over the rectangle of pixels inside both images, with the
//! gradients masked to it, and kept while that rectangle stays the same. The samples from
//! beyond a border (replicated edge pixels, or the moved scene's unseen part) would otherwise
//! pull the estimate by tenths of a pixel. A rectangle that is empty or ill-conditioned
//! (smaller eigenvalue below the threshold, over the whole window area) means the window has
//! left the image.
//! Precision: no fixed point — f32 samples, weights and sums, f64 flow and 2 × 2 solves.
//! Iterations interpolate separably (each source row once, `h = r₀ + aₓ (r₁ − r₀)`, then
//! `I = h₀ + a_y (h₁ − h₀)`); every sum is a per-column sum over the rows and then a sum of 8
//! lanes, in a fixed order, and agrees with an f64 bilinear reference to about 1e-6 of its
//! magnitude (tests). The loops are compiled for AVX2 at run time where the CPU has it
//! (`pulp`'s safe dispatch); nothing is reordered or fused, so the results are the same to the
//! bit on every machine and thread count (tested against the baseline build of the same code).
//! Costs, per point and level: one `(n + 2)²` interpolation and the filters for the template
//! and its 2 × 2 Hessian, then per iteration one `n × n` interpolation of the next image and
//! the two sums, in registers for windows up to 31 wide (rows padded with zeros to a multiple
//! of 8). Nothing is allocated per point, no gradient image is built, and points are visited
//! in raster order of window-sized cells so that neighbouring windows share the cache. On
//! KITTI 06 (1000 corners, window 21, 4 levels) points take 24–40 iterations over the
//! levels (mean per pair); some run into `max_iterations` at level 0 (slow drift along a
//! weak direction, or no match), as in OpenCV. One thread, pyramids of both images included, the forward pass takes about
//! two thirds of OpenCV's `calcOpticalFlowPyrLK` time (`bench/peers/klt.py`, which also
//! compares the accuracy); the forward–backward check doubles the tracking part.
//! Checks: a point whose window is ill-conditioned at level 0 (smaller eigenvalue of the mean
//! `∇T ∇Tᵀ` over the window, pixels outside the image counting as zero, below
//! `min_eigenvalue`) is [`LostReason::IllConditioned`] (at coarser levels that level is
//! skipped, as in OpenCV); one that ends outside the image, whose window centre left the
//! image extended by half a window during the iterations, or whose window kept too little
//! inside the next image is [`LostReason::OutOfImage`]; with `max_fb_error` set, every
//! tracked point is tracked back from its new position and rejected
//! ([`LostReason::ForwardBackward`]) when the round trip misses by more than that (Kalal,
//! Mikolajczyk & Matas 2010, "Forward–backward error"). At a coarse level, a point that
//! leaves the image or wanders off by more than half a window keeps that level's starting
//! flow.
//! Conventions: points in level-0 pixel-centre coordinates; level `l` uses `p / 2ˡ` (module
//! [`crate::pyramid`]). The residual is the mean absolute intensity error over the template's
//! pixels inside the previous image at level 0 (full-scale units, so × 255 compares with
//! OpenCV's `err` on 8-bit images).
//! Failure modes: options out of range or pyramids whose levels differ in size are
//! [`ImageError`]s; every bad point (non-finite, outside, on a flat, black or saturated patch)
//! is a [`TrackStatus::Lost`] result, never a panic or a NaN position; a non-finite pixel of
//! the next image up to 8 columns right of a window (read by the padding lanes) ends that
//! window's iterations early. Points are tracked in parallel (rayon) and independently, so
//! the result does not depend on the thread count or the order of the points.

use nalgebra::{Matrix4, Vector4};
use rayon::prelude::*;

use crate::census::{Kernel, with_simd};
use crate::image::{GrayF32, ImageError, check_same_size};
use crate::pyramid::Pyramid;

/// The largest window side [`track`] accepts, pixels.
pub const MAX_WINDOW: u32 = 255;

/// Options of [`track`].
#[derive(Debug, Clone, PartialEq)]
pub struct KltOptions {
    /// Window side, pixels, odd, at most [`MAX_WINDOW`] (default 21).
    pub window: u32,
    /// Coarsest level used (default 3: four levels, as OpenCV's `maxLevel = 3`); limited by
    /// the pyramids' depth.
    pub max_level: usize,
    /// Gauss–Newton iterations per level at most (default 30).
    pub max_iterations: u32,
    /// Stop when the step is shorter than this, pixels of the level (default 0.01).
    pub epsilon: f64,
    /// Smallest eigenvalue of the mean `∇T ∇Tᵀ` over the window, (full scale / pixel)²
    /// (default 1.5e-6, about OpenCV's `minEigThreshold = 1e-4` on 8-bit images).
    pub min_eigenvalue: f64,
    /// Estimate a gain and bias per window as well (default false).
    pub gain_bias: bool,
    /// Forward–backward check: reject points whose round trip misses by more than this,
    /// pixels (default `Some(1.0)`; `None` skips the backward pass).
    pub max_fb_error: Option<f64>,
    /// Track points in parallel (default true).
    pub parallel: bool,
}

impl Default for KltOptions {
    fn default() -> Self {
        Self {
            window: 21,
            max_level: 3,
            max_iterations: 30,
            epsilon: 0.01,
            min_eigenvalue: 1.5e-6,
            gain_bias: false,
            max_fb_error: Some(1.0),
            parallel: true,
        }
    }
}

/// Why a point was lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LostReason {
    /// The input point is not finite.
    NonFinite,
    /// The point (or its window centre during the iterations) left the image, or too little
    /// of its window stayed inside the next image.
    OutOfImage,
    /// The template has too little texture in one direction at level 0.
    IllConditioned,
    /// Tracking back missed the start by `error` pixels.
    ForwardBackward {
        /// Round-trip error, pixels.
        error: f64,
    },
}

/// Outcome of one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackStatus {
    /// Tracked.
    Tracked,
    /// Lost, with the reason.
    Lost(LostReason),
}

/// The result of tracking one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackResult {
    /// Position in the next image (level-0 pixels); the input point when lost before any
    /// estimate existed. Always finite.
    pub point: [f64; 2],
    /// Tracked or lost.
    pub status: TrackStatus,
    /// Mean absolute intensity error over the window at level 0 (full scale); `NaN`-free, 0
    /// when not computed.
    pub residual: f32,
    /// Forward–backward error, pixels, when the check ran.
    pub fb_error: Option<f64>,
    /// Gauss–Newton iterations over all levels.
    pub iterations: u32,
}

impl TrackResult {
    /// Whether the point was tracked.
    pub fn is_tracked(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

fn check_options(opts: &KltOptions) -> Result<(), ImageError> {
    let bad = |name, what| Err(ImageError::InvalidArgument { name, what });
    if opts.window < 3 || opts.window.is_multiple_of(2) || opts.window > MAX_WINDOW {
        return bad("window", "must be odd, at least 3 and at most 255");
    }
    if !(opts.epsilon.is_finite() && opts.epsilon >= 0.0) {
        return bad("epsilon", "must be finite and non-negative");
    }
    if !(opts.min_eigenvalue.is_finite() && opts.min_eigenvalue >= 0.0) {
        return bad("min_eigenvalue", "must be finite and non-negative");
    }
    if let Some(t) = opts.max_fb_error
        && (t.is_nan() || t < 0.0)
    {
        return bad("max_fb_error", "must be non-negative");
    }
    Ok(())
}

/// Number of levels both pyramids share, after checking that their sizes agree.
fn common_levels(prev: &Pyramid, next: &Pyramid, opts: &KltOptions) -> Result<usize, ImageError> {
    let n = prev.len().min(next.len()).min(opts.max_level + 1);
    for l in 0..n {
        check_same_size("klt pyramid level", &prev.levels[l], &next.levels[l])?;
    }
    Ok(n)
}

/// Tracks `points` from `prev` to `next` (module docs). One result per point, in order.
///
/// # Errors
/// [`ImageError::InvalidArgument`] for bad options, [`ImageError::SizeMismatch`] when the
/// pyramid levels differ in size.
pub fn track(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f64; 2]],
    opts: &KltOptions,
) -> Result<Vec<TrackResult>, ImageError> {
    track_guided(prev, next, points, None, opts)
}

/// [`track`] with a predicted displacement per point (full-resolution pixels, `guesses[i]`
/// for `points[i]`; a non-finite guess counts as zero): the coarsest level starts there
/// instead of at zero flow, so motions beyond the pyramid's reach (a rover turning in place,
/// a fast pan) can be followed when a motion model predicts them. The forward–backward check
/// starts from the reverse of the flow found, as in [`track`].
///
/// # Errors
/// As [`track`]; also [`ImageError::InvalidArgument`] when `guesses` has another length than
/// `points`.
pub fn track_guided(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f64; 2]],
    guesses: Option<&[[f64; 2]]>,
    opts: &KltOptions,
) -> Result<Vec<TrackResult>, ImageError> {
    check_options(opts)?;
    if let Some(g) = guesses
        && g.len() != points.len()
    {
        return Err(ImageError::InvalidArgument {
            name: "guesses",
            what: "must have one displacement per point",
        });
    }
    let n = common_levels(prev, next, opts)?;
    let fwd = Tracker {
        from: prev,
        to: next,
        levels: n,
        opts,
    };
    let bwd = opts.max_fb_error.map(|_| Tracker {
        from: next,
        to: prev,
        levels: n,
        opts,
    });
    let one = |buf: &mut Scratch, i: usize| {
        with_simd(PointJob {
            fwd: &fwd,
            bwd: bwd.as_ref(),
            p: points[i],
            guess: guesses.map(|g| g[i]),
            buf,
        })
    };
    // Visit the points in raster order of their coarse cells, so that neighbouring windows
    // are tracked one after the other and share cache lines; the results go back in input
    // order, and each point's result does not depend on the order.
    let cell = f64::from(opts.window);
    let key = |p: &[f64; 2]| {
        let c = |v: f64| {
            if v.is_finite() {
                (v / cell).floor().clamp(0.0, 1e9) as u64
            } else {
                0
            }
        };
        (c(p[1]) << 32) | c(p[0])
    };
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    order.sort_by_key(|&i| (key(&points[i as usize]), i));
    let n = opts.window as usize;
    let tracked: Vec<TrackResult> = if opts.parallel {
        order
            .par_iter()
            .map_init(|| Scratch::new(n), |buf, &i| one(buf, i as usize))
            .collect()
    } else {
        let mut buf = Scratch::new(n);
        order.iter().map(|&i| one(&mut buf, i as usize)).collect()
    };
    let mut out = tracked.clone();
    for (&i, r) in order.iter().zip(tracked) {
        out[i as usize] = r;
    }
    Ok(out)
}

/// One direction of tracking.
struct Tracker<'a> {
    from: &'a Pyramid,
    to: &'a Pyramid,
    levels: usize,
    opts: &'a KltOptions,
}

/// One point, forward (and back when the check is on), as a [`Kernel`] so that all its loops
/// are compiled for the instruction set chosen at run time.
struct PointJob<'a> {
    fwd: &'a Tracker<'a>,
    bwd: Option<&'a Tracker<'a>>,
    p: [f64; 2],
    guess: Option<[f64; 2]>,
    buf: &'a mut Scratch,
}

impl Kernel for PointJob<'_> {
    type Output = TrackResult;

    #[inline(always)]
    fn run(self) -> TrackResult {
        let Self {
            fwd,
            bwd,
            p,
            guess,
            buf,
        } = self;
        let mut r = fwd.track_point(p, guess, buf);
        if let (Some(b), Some(max), TrackStatus::Tracked) = (bwd, fwd.opts.max_fb_error, r.status) {
            // Track back from the new position, starting from the reverse flow.
            let guess = [p[0] - r.point[0], p[1] - r.point[1]];
            let back = b.track_point(r.point, Some(guess), buf);
            let error = if back.is_tracked() {
                (back.point[0] - p[0]).hypot(back.point[1] - p[1])
            } else {
                f64::INFINITY
            };
            r.fb_error = Some(error);
            if error.is_nan() || error > max {
                r.status = TrackStatus::Lost(LostReason::ForwardBackward { error });
            }
        }
        r
    }
}

/// Scharr's smoothing taps (module [`crate::gradient`]); the derivative taps are `[−½, 0, ½]`.
const SCHARR_SMOOTH: [f32; 3] = [3.0 / 16.0, 10.0 / 16.0, 3.0 / 16.0];

/// Lanes of the window loops: rows are padded to a multiple of this, and every sum is kept
/// as this many independent partial sums in a fixed order, so the compiler vectorises the
/// loops and the result does not depend on the machine or the thread count.
const LANES: usize = 8;

/// Bilinear weights and the top-left integer position of a window whose centre is `(cx, cy)`.
#[derive(Clone, Copy)]
struct WindowGrid {
    x0: i64,
    y0: i64,
    w: [f32; 4],
    frac: [f32; 2],
}

impl WindowGrid {
    #[inline(always)]
    fn new(cx: f64, cy: f64, r: usize) -> Self {
        let (fx0, fy0) = ((cx - r as f64).floor(), (cy - r as f64).floor());
        let (ax, ay) = ((cx - r as f64 - fx0) as f32, (cy - r as f64 - fy0) as f32);
        Self {
            x0: fx0 as i64,
            y0: fy0 as i64,
            w: [
                (1.0 - ax) * (1.0 - ay),
                ax * (1.0 - ay),
                (1.0 - ax) * ay,
                ax * ay,
            ],
            frac: [ax, ay],
        }
    }
}

/// The `rows × cols` samples of `img` from column `x0`, row `y0`, as a slice and its row
/// stride: a view of the image where they all lie inside it, otherwise a copy into `buf`
/// (at least `rows · cols` long) with the coordinates clamped to the image (replicated
/// borders).
#[inline(always)]
fn support<'a>(
    img: &'a GrayF32,
    x0: i64,
    y0: i64,
    cols: usize,
    rows: usize,
    buf: &'a mut [f32],
) -> (&'a [f32], usize) {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    if x0 >= 0 && y0 >= 0 && x0 + cols as i64 <= w && y0 + rows as i64 <= h {
        let s = w as usize;
        let start = y0 as usize * s + x0 as usize;
        return (&img.data()[start..start + (rows - 1) * s + cols], s);
    }
    let buf = &mut buf[..rows * cols];
    let lo = (-x0).clamp(0, cols as i64) as usize;
    let hi = (w - x0).clamp(lo as i64, cols as i64) as usize;
    for (j, out) in buf.chunks_exact_mut(cols).enumerate() {
        let r = img.row((y0 + j as i64).clamp(0, h - 1) as u32);
        out[..lo].fill(r[0]);
        if hi > lo {
            let s0 = (x0 + lo as i64) as usize;
            out[lo..hi].copy_from_slice(&r[s0..s0 + hi - lo]);
        }
        out[hi..].fill(r[r.len() - 1]);
    }
    (buf, cols)
}

/// Bilinear interpolation of one padded row: the `ns` outputs `out` from the `ns + 1`
/// samples `a` and `b` of the two source rows.
#[inline(always)]
fn interpolate_row(a: &[f32], b: &[f32], w: [f32; 4], out: &mut [f32]) {
    let ns = out.len();
    let (a0, a1, b0, b1) = (&a[..ns], &a[1..ns + 1], &b[..ns], &b[1..ns + 1]);
    let [w00, w01, w10, w11] = w;
    for k in 0..ns {
        out[k] = w00 * a0[k] + w01 * a1[k] + w10 * b0[k] + w11 * b1[k];
    }
}

/// Lane-wise `Σ J_m · e` over one padded row for the Jacobian columns `jac`, with
/// `e = i − gain · t − bias`.
#[inline(always)]
fn row_sums<const M: usize>(
    jac: [&[f32]; M],
    i: &[f32],
    t: &[f32],
    gain: f32,
    bias: f32,
) -> [[f32; LANES]; M] {
    let mut acc = [[0.0f32; LANES]; M];
    let (iv, _) = i.as_chunks::<LANES>();
    let (tv, _) = t.as_chunks::<LANES>();
    let jac = jac.map(|s| s.as_chunks::<LANES>().0);
    for (c, (iv, tv)) in iv.iter().zip(tv).enumerate() {
        let mut e = [0.0f32; LANES];
        for k in 0..LANES {
            e[k] = iv[k] - gain * tv[k] - bias;
        }
        for (a, jm) in acc.iter_mut().zip(&jac) {
            let jm = &jm[c];
            for k in 0..LANES {
                a[k] += jm[k] * e[k];
            }
        }
    }
    acc
}

/// `(Σ ∂T/∂x · I, Σ ∂T/∂y · I)` over the window rows `rows`, for rows of `C · LANES` padded
/// columns, with `I` the next image interpolated bilinearly at fractional offsets `(ax, ay)`
/// from the source rows `src` (stride `st`; the source row of the first window row first):
/// each source row is interpolated horizontally once, `h = r₀ + ax (r₁ − r₀)`, and each
/// window row vertically from two of those, `I = h₀ + ay (h₁ − h₀)`. Per-column sums over the
/// rows, then [`lane_sum`], kept in registers; [`window_sums_any`] does the same arithmetic
/// in the same order for any width.
#[inline(always)]
fn window_sums<const C: usize>(
    src: &[f32],
    st: usize,
    [ax, ay]: [f32; 2],
    rows: std::ops::Range<usize>,
    gx: &[f32],
    gy: &[f32],
) -> (f32, f32) {
    let ns = C * LANES;
    let mut sx = [[0.0f32; LANES]; C];
    let mut sy = [[0.0f32; LANES]; C];
    let j0 = rows.start;
    let mut h0 = horizontal::<C>(&src[..ns + 1], ax);
    for j in rows {
        let o = (j - j0 + 1) * st;
        let h1 = horizontal::<C>(&src[o..o + ns + 1], ax);
        let (xr, yr) = (&gx[j * ns..(j + 1) * ns], &gy[j * ns..(j + 1) * ns]);
        for c in 0..C {
            let (xv, yv) = (
                &xr[c * LANES..(c + 1) * LANES],
                &yr[c * LANES..(c + 1) * LANES],
            );
            for k in 0..LANES {
                let i = h0[c][k] + ay * (h1[c][k] - h0[c][k]);
                sx[c][k] += xv[k] * i;
                sy[c][k] += yv[k] * i;
            }
        }
        h0 = h1;
    }
    (lane_sum(sx.as_flattened()), lane_sum(sy.as_flattened()))
}

/// `r₀ + ax (r₁ − r₀)` for the `C · LANES` column pairs of the `C · LANES + 1` samples `r`.
#[inline(always)]
fn horizontal<const C: usize>(r: &[f32], ax: f32) -> [[f32; LANES]; C] {
    let mut h = [[0.0f32; LANES]; C];
    for (c, h) in h.iter_mut().enumerate() {
        let (r0, r1) = (
            &r[c * LANES..(c + 1) * LANES],
            &r[c * LANES + 1..(c + 1) * LANES + 1],
        );
        for k in 0..LANES {
            h[k] = r0[k] + ax * (r1[k] - r0[k]);
        }
    }
    h
}

/// [`window_sums`] for any padded width `ns` (a multiple of [`LANES`]), with the sums and the
/// interpolated rows in `work` (at least `4 ns` long) instead of registers.
#[inline(always)]
fn window_sums_any(
    src: &[f32],
    st: usize,
    [ax, ay]: [f32; 2],
    rows: std::ops::Range<usize>,
    gx: &[f32],
    gy: &[f32],
    ns: usize,
    work: &mut [f32],
) -> (f32, f32) {
    let (sums, h) = work[..4 * ns].split_at_mut(2 * ns);
    let (sx, sy) = sums.split_at_mut(ns);
    let (h0, h1) = h.split_at_mut(ns);
    sx.fill(0.0);
    sy.fill(0.0);
    let hrow = |o: usize, h: &mut [f32]| {
        let (r0, r1) = (&src[o..o + ns], &src[o + 1..o + ns + 1]);
        for k in 0..ns {
            h[k] = r0[k] + ax * (r1[k] - r0[k]);
        }
    };
    let j0 = rows.start;
    hrow(0, h0);
    for j in rows {
        hrow((j - j0 + 1) * st, h1);
        let (xr, yr) = (&gx[j * ns..(j + 1) * ns], &gy[j * ns..(j + 1) * ns]);
        for k in 0..ns {
            let i = h0[k] + ay * (h1[k] - h0[k]);
            sx[k] += xr[k] * i;
            sy[k] += yr[k] * i;
        }
        h0.copy_from_slice(h1);
    }
    (lane_sum(sx), lane_sum(sy))
}

/// `(Σ ∂T/∂x · T, Σ ∂T/∂y · T)` over the window rows `rows`, summed like [`window_sums`]
/// (per column over the rows, then [`lane_sum`]), with `work` at least `2 ns` long.
#[inline(always)]
fn template_sums(
    rows: std::ops::Range<usize>,
    t: &[f32],
    gx: &[f32],
    gy: &[f32],
    ns: usize,
    work: &mut [f32],
) -> (f32, f32) {
    let (sx, sy) = work[..2 * ns].split_at_mut(ns);
    sx.fill(0.0);
    sy.fill(0.0);
    for j in rows {
        let row = j * ns..(j + 1) * ns;
        let (tr, xr, yr) = (&t[row.clone()], &gx[row.clone()], &gy[row]);
        for k in 0..ns {
            sx[k] += xr[k] * tr[k];
            sy[k] += yr[k] * tr[k];
        }
    }
    (lane_sum(sx), lane_sum(sy))
}

/// The normal equations of one Gauss–Newton step over the window pixels in the column range
/// `cols` and row range `rows` only (the slow path for windows that reach past the next
/// image's border): per-column sums, then [`lane_sum`], of `[xx, xy, yy, x e, y e, x t, y t,
/// t t, x, y, t, 1, t e, e]` with `x, y = ∂T/∂x, ∂T/∂y`, `t = T`, `e = I − gain · T − bias`,
/// `I` interpolated from the source rows `src` (stride `st`, the row of window row `j_src`
/// first). `mask` (`ns`) and `work` (`14 ns`) are scratch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn clipped_sums(
    src: &[f32],
    st: usize,
    w: [f32; 4],
    rows: std::ops::Range<usize>,
    j_src: usize,
    cols: std::ops::Range<usize>,
    [t, gx, gy]: [&[f32]; 3],
    [gain, bias]: [f32; 2],
    mask: &mut [f32],
    irow: &mut [f32],
    work: &mut [f32],
) -> [f64; 14] {
    let ns = mask.len();
    mask.fill(0.0);
    mask[cols].fill(1.0);
    let work = &mut work[..14 * ns];
    work.fill(0.0);
    let mut s: [&mut [f32]; 14] = {
        let mut it = work.chunks_exact_mut(ns);
        std::array::from_fn(|_| it.next().expect("14 rows"))
    };
    for j in rows {
        let o = (j - j_src) * st;
        interpolate_row(&src[o..o + ns + 1], &src[o + st..o + st + ns + 1], w, irow);
        let row = j * ns..(j + 1) * ns;
        let (tr, xr, yr) = (&t[row.clone()], &gx[row.clone()], &gy[row]);
        for k in 0..ns {
            let m = mask[k];
            let (x, y, tm) = (m * xr[k], m * yr[k], m * tr[k]);
            let e = m * (irow[k] - gain * tr[k] - bias);
            let v = [
                x * x,
                x * y,
                y * y,
                x * e,
                y * e,
                x * tr[k],
                y * tr[k],
                tm * tr[k],
                x,
                y,
                tm,
                m,
                tm * e,
                e,
            ];
            for (a, v) in s.iter_mut().zip(v) {
                a[k] += v;
            }
        }
    }
    std::array::from_fn(|i| f64::from(lane_sum(s[i])))
}

/// Sum of a padded row, in a fixed order.
#[inline(always)]
fn lane_sum(s: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    for c in s.as_chunks::<LANES>().0 {
        for k in 0..LANES {
            acc[k] += c[k];
        }
    }
    acc.iter().sum()
}

/// `acc += s`, lane by lane.
#[inline(always)]
fn add_lanes<const M: usize>(acc: &mut [[f32; LANES]; M], s: &[[f32; LANES]; M]) {
    for (a, s) in acc.iter_mut().zip(s) {
        for k in 0..LANES {
            a[k] += s[k];
        }
    }
}

/// The `LANES`-wide chunk `c` of `s`.
#[inline(always)]
fn chunk(s: &[f32], c: usize) -> &[f32; LANES] {
    s[c * LANES..(c + 1) * LANES]
        .try_into()
        .expect("chunk inside")
}

/// The half-open range of window pixels `k < n` (columns or rows) whose bilinear support
/// `x0 + k, x0 + k + 1` lies inside `0 ..= size − 1`.
#[inline(always)]
fn inside_range(x0: i64, n: usize, size: u32) -> (usize, usize) {
    let lo = (-x0).clamp(0, n as i64);
    let hi = (i64::from(size) - 1 - x0).clamp(lo, n as i64);
    (lo as usize, hi as usize)
}

/// The normal equations of a translation step over a rectangle of window pixels (those inside
/// both images, when the window reaches past the next image's border).
struct Clip {
    /// Columns `c0..c1`, rows `r0..r1` of the window: `[c0, c1, r0, r1]`.
    rect: [usize; 4],
    /// The inverse Hessian `[h00, h01, h11]`.
    h2: [f64; 3],
    /// `Σ ∇T · T` over the rectangle.
    tx: f64,
    ty: f64,
}

impl Clip {
    /// Masks the gradients to `rect` (into `masked`) and sums the normal equations over it,
    /// in the order of the unclipped sums; `None` when the rectangle is ill-conditioned
    /// (its smaller eigenvalue over the whole window `area` below the threshold).
    #[inline(always)]
    fn new(
        rect: [usize; 4],
        [t, gx, gy]: [&[f32]; 3],
        ns: usize,
        [gxm, gym]: [&mut [f32]; 2],
        work: &mut [f32],
        area: f64,
        opts: &KltOptions,
    ) -> Option<Self> {
        let [c0, c1, r0, r1] = rect;
        let (s, _) = work.split_at_mut(5 * ns);
        s.fill(0.0);
        let (sxx, s) = s.split_at_mut(ns);
        let (sxy, s) = s.split_at_mut(ns);
        let (syy, s) = s.split_at_mut(ns);
        let (stx, sty) = s.split_at_mut(ns);
        for j in r0..r1 {
            let row = j * ns..(j + 1) * ns;
            let (xm, ym) = (&mut gxm[row.clone()], &mut gym[row.clone()]);
            xm.fill(0.0);
            ym.fill(0.0);
            xm[c0..c1].copy_from_slice(&gx[j * ns + c0..j * ns + c1]);
            ym[c0..c1].copy_from_slice(&gy[j * ns + c0..j * ns + c1]);
            let tr = &t[row];
            for k in 0..ns {
                sxx[k] += xm[k] * xm[k];
                sxy[k] += xm[k] * ym[k];
                syy[k] += ym[k] * ym[k];
                stx[k] += xm[k] * tr[k];
                sty[k] += ym[k] * tr[k];
            }
        }
        let [a, b, c, tx, ty] = [&*sxx, sxy, syy, stx, sty].map(|v| f64::from(lane_sum(v)));
        let min_eig = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
        if !(min_eig / area >= opts.min_eigenvalue && min_eig > 0.0) {
            return None;
        }
        let det = a * c - b * b;
        Some(Self {
            rect,
            h2: [c / det, -b / det, a / det],
            tx,
            ty,
        })
    }
}

/// Per-level outcome of the iterations.
enum LevelOutcome {
    /// Converged or ran out of iterations; the flow and the iteration count.
    Done([f64; 2], u32),
    /// The template is ill-conditioned.
    IllConditioned,
    /// The window centre left the (extended) image.
    Left([f64; 2], u32),
}

impl Tracker<'_> {
    #[inline(always)]
    fn track_point(&self, p: [f64; 2], guess: Option<[f64; 2]>, buf: &mut Scratch) -> TrackResult {
        let lost = |reason, point| TrackResult {
            point,
            status: TrackStatus::Lost(reason),
            residual: 0.0,
            fb_error: None,
            iterations: 0,
        };
        if !(p[0].is_finite() && p[1].is_finite()) {
            return lost(LostReason::NonFinite, [0.0, 0.0]);
        }
        let base = &self.from.levels[0];
        if !base.contains(p[0], p[1], 0.0) {
            return lost(LostReason::OutOfImage, p);
        }
        let top = self.levels - 1;
        // Flow in level-`top` pixels.
        let scale_top = 0.5f64.powi(top as i32);
        let mut d = guess.map_or([0.0, 0.0], |g| [g[0] * scale_top, g[1] * scale_top]);
        if !(d[0].is_finite() && d[1].is_finite()) {
            d = [0.0, 0.0];
        }
        let mut iterations = 0;
        for l in (0..self.levels).rev() {
            let s = 0.5f64.powi(l as i32);
            let pl = [p[0] * s, p[1] * s];
            let out = self.track_level(l, pl, d, buf);
            match out {
                LevelOutcome::Done(dl, it) => {
                    d = dl;
                    iterations += it;
                }
                LevelOutcome::IllConditioned => {
                    if l == 0 {
                        let q = [p[0] + d[0], p[1] + d[1]];
                        return TrackResult {
                            iterations,
                            ..lost(LostReason::IllConditioned, finite_or(q, p))
                        };
                    }
                }
                LevelOutcome::Left(dl, it) => {
                    iterations += it;
                    if l == 0 {
                        let q = [p[0] + dl[0], p[1] + dl[1]];
                        return TrackResult {
                            iterations,
                            ..lost(LostReason::OutOfImage, finite_or(q, p))
                        };
                    }
                    // A coarse level that diverged is not trusted: keep its starting flow.
                }
            }
            if l > 0 {
                d = [2.0 * d[0], 2.0 * d[1]];
            }
        }
        let q = [p[0] + d[0], p[1] + d[1]];
        let next0 = &self.to.levels[0];
        if !(q[0].is_finite() && q[1].is_finite() && next0.contains(q[0], q[1], 0.0)) {
            return TrackResult {
                iterations,
                ..lost(LostReason::OutOfImage, finite_or(q, p))
            };
        }
        TrackResult {
            point: q,
            status: TrackStatus::Tracked,
            residual: buf.residual,
            fb_error: None,
            iterations,
        }
    }

    /// Gauss–Newton iterations at level `l` for the point `pl` (level pixels) from flow `d`.
    #[inline(always)]
    fn track_level(&self, l: usize, pl: [f64; 2], d0: [f64; 2], buf: &mut Scratch) -> LevelOutcome {
        let opts = self.opts;
        let (n, ns) = (buf.n, buf.ns);
        let r = n / 2;
        let grid = WindowGrid::new(pl[0], pl[1], r);
        let Scratch {
            t,
            gx,
            gy,
            mask,
            cmask,
            gxm,
            gym,
            irow,
            patch,
            border,
            work,
            ..
        } = buf;
        let from = &self.from.levels[l];
        // Window pixels whose bilinear support lies inside the image: columns `k0..k1`, rows
        // `j0..j1`. The others get zero gradient (and, with gain and bias, zero Jacobian), so
        // that samples from beyond the border do not count, as in OpenCV.
        let (k0, k1) = inside_range(grid.x0, n, from.width());
        let (j0, j1) = inside_range(grid.y0, n, from.height());
        if k0 >= k1 || j0 >= j1 {
            return LevelOutcome::IllConditioned;
        }
        mask.fill(0.0);
        mask[k0..k1].fill(1.0);
        let np = ((k1 - k0) * (j1 - j0)) as f64;
        // Template and its Scharr gradients, rows padded with zeros to `ns`: the window grown
        // by one pixel on every side is interpolated once (`n + 2` rows of `ns + 2` rounded
        // up to a multiple of `LANES`), and the
        // 3 × 3 derivative filters run on that patch, which equals interpolating the
        // gradient images (the two are linear and commute) at a third of the memory traffic.
        let ps = (ns + 2).div_ceil(LANES) * LANES;
        {
            let (src, st) = support(from, grid.x0 - 1, grid.y0 - 1, ps + 1, n + 3, border);
            for (j, out) in patch.chunks_exact_mut(ps).enumerate() {
                let a = &src[j * st..j * st + ps + 1];
                let b = &src[(j + 1) * st..(j + 1) * st + ps + 1];
                interpolate_row(a, b, grid.w, out);
            }
        }
        let [s0, s1, s2] = SCHARR_SMOOTH;
        for j in 0..n {
            let row = j * ns..(j + 1) * ns;
            let (tr, xr, yr) = (&mut t[row.clone()], &mut gx[row.clone()], &mut gy[row]);
            if !(j0..j1).contains(&j) {
                tr.fill(0.0);
                xr.fill(0.0);
                yr.fill(0.0);
                continue;
            }
            // The three patch rows, each at column offsets 0, 1 and 2 (sliced to `ns` so the
            // loop has no bounds checks and vectorises).
            let cut = |j: usize| {
                let p = &patch[j * ps..(j + 1) * ps];
                (&p[..ns], &p[1..ns + 1], &p[2..ns + 2])
            };
            let ((p00, p01, p02), (p10, p11, p12), (p20, p21, p22)) =
                (cut(j), cut(j + 1), cut(j + 2));
            let (tr, xr, yr) = (&mut tr[..ns], &mut xr[..ns], &mut yr[..ns]);
            for k in 0..ns {
                tr[k] = p11[k];
                xr[k] = 0.5
                    * (s0 * (p02[k] - p00[k]) + s1 * (p12[k] - p10[k]) + s2 * (p22[k] - p20[k]));
                yr[k] = 0.5
                    * (s0 * (p20[k] - p00[k]) + s1 * (p21[k] - p01[k]) + s2 * (p22[k] - p02[k]));
            }
            for k in (0..k0).chain(k1..ns) {
                tr[k] = 0.0;
                xr[k] = 0.0;
                yr[k] = 0.0;
            }
        }
        let (t, gx, gy, mask) = (&*t, &*gx, &*gy, &*mask);
        // Per-column sums over the rows, then [`lane_sum`] (vectorised, a fixed order).
        let (sxx, rest) = work[..3 * ns].split_at_mut(ns);
        let (sxy, syy) = rest.split_at_mut(ns);
        sxx.fill(0.0);
        sxy.fill(0.0);
        syy.fill(0.0);
        for j in j0..j1 {
            let (x, y) = (&gx[j * ns..(j + 1) * ns], &gy[j * ns..(j + 1) * ns]);
            for k in 0..ns {
                sxx[k] += x[k] * x[k];
                sxy[k] += x[k] * y[k];
                syy[k] += y[k] * y[k];
            }
        }
        let acc = [lane_sum(sxx), lane_sum(sxy), lane_sum(syy)];
        let [a, b, c] = acc.map(f64::from);
        // The threshold is on the mean over the whole window (OpenCV's `minEigThreshold`).
        let min_eig = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let area = (n * n) as f64;
        if min_eig.is_nan() || min_eig / area < opts.min_eigenvalue || min_eig <= 0.0 {
            return LevelOutcome::IllConditioned;
        }
        // Hessian inverse: spatial 2 × 2, or 4 × 4 with gain and bias.
        let det = a * c - b * b;
        let h2 = [c / det, -b / det, a / det];
        let h4 = if opts.gain_bias {
            let mut acc = [[0.0f32; LANES]; 6];
            for ch in j0 * ns / LANES..j1 * ns / LANES {
                let (tv, x, y) = (chunk(t, ch), chunk(gx, ch), chunk(gy, ch));
                for k in 0..LANES {
                    acc[0][k] += tv[k];
                    acc[1][k] += tv[k] * tv[k];
                    acc[2][k] += x[k] * tv[k];
                    acc[3][k] += y[k] * tv[k];
                    acc[4][k] += x[k];
                    acc[5][k] += y[k];
                }
            }
            let [st, stt, sxt, syt, sx, sy] = acc.map(|s| f64::from(s.iter().sum::<f32>()));
            let h = Matrix4::new(
                a, b, sxt, sx, b, c, syt, sy, sxt, syt, stt, st, sx, sy, st, np,
            );
            match h.try_inverse() {
                Some(hi) if hi.iter().all(|v| v.is_finite()) => Some(hi),
                _ => None,
            }
        } else {
            None
        };
        // `b = Σ ∇T (I − T)`: the template part once per level.
        let (tx, ty) = template_sums(j0..j1, t, gx, gy, ns, work);
        let (tx, ty) = (f64::from(tx), f64::from(ty));
        let level = &self.to.levels[l];
        let (lw, lh) = (f64::from(level.width()), f64::from(level.height()));
        let (mut gain, mut bias) = (1.0f32, 0.0f32);
        let mut d = d0;
        let mut prev_step = [0.0f64; 2];
        let eps2 = opts.epsilon * opts.epsilon;
        let rf = r as f64;
        // Rows of the next image the window's rows `j0..j1` read: `j1 − j0 + 1`, `ns + 1`
        // samples each.
        let (rows, cols) = (j1 - j0 + 1, ns + 1);
        let mut clip: Option<Clip> = None;
        let mut it = 0;
        while it < opts.max_iterations {
            let (qx, qy) = (pl[0] + d[0], pl[1] + d[1]);
            let inside = qx >= -rf && qy >= -rf && qx <= lw - 1.0 + rf && qy <= lh - 1.0 + rf;
            if !inside {
                return LevelOutcome::Left(d, it);
            }
            let g = WindowGrid::new(qx, qy, r);
            it += 1;
            let (src, st) = support(level, g.x0, g.y0 + j0 as i64, cols, rows, border);
            // Pixels whose sample in the next image lies outside it do not count either: where
            // the window reaches past the next image's border, the normal equations are built
            // over the pixels inside both images.
            let (kk0, kk1) = inside_range(g.x0, n, level.width());
            let (jj0, jj1) = inside_range(g.y0, n, level.height());
            let clipped = kk0 > k0 || kk1 < k1 || jj0 > j0 || jj1 < j1;
            let step = match &h4 {
                None => {
                    // The window pixels that count, their gradients and normal equations: the
                    // level's, or (where the window reaches past the next image's border) those
                    // of the rectangle inside both images, masked.
                    let (rows_in, gxs, gys, h, [sx0, sy0]) = if clipped {
                        let rect = [k0.max(kk0), k1.min(kk1), j0.max(jj0), j1.min(jj1)];
                        let [c0, c1, r0, r1] = rect;
                        if c0 >= c1 || r0 >= r1 {
                            return LevelOutcome::Left(d, it);
                        }
                        if clip.as_ref().is_none_or(|c| c.rect != rect) {
                            // Kept while the rectangle stays the same.
                            match Clip::new(rect, [t, gx, gy], ns, [gxm, gym], work, area, opts) {
                                Some(c) => clip = Some(c),
                                None => return LevelOutcome::Left(d, it),
                            }
                        }
                        let c = clip.as_ref().expect("set above");
                        (r0..r1, &*gxm, &*gym, c.h2, [c.tx, c.ty])
                    } else {
                        (j0..j1, gx, gy, h2, [tx, ty])
                    };
                    let (src, f) = (&src[(rows_in.start - j0) * st..], g.frac);
                    let (bx, by) = match ns / LANES {
                        1 => window_sums::<1>(src, st, f, rows_in, gxs, gys),
                        2 => window_sums::<2>(src, st, f, rows_in, gxs, gys),
                        3 => window_sums::<3>(src, st, f, rows_in, gxs, gys),
                        4 => window_sums::<4>(src, st, f, rows_in, gxs, gys),
                        _ => window_sums_any(src, st, f, rows_in, gxs, gys, ns, work),
                    };
                    let (bx, by) = (f64::from(bx) - sx0, f64::from(by) - sy0);
                    [h[0] * bx + h[1] * by, h[1] * bx + h[2] * by]
                }
                Some(_) if clipped => {
                    let (c0, c1, r0, r1) = (k0.max(kk0), k1.min(kk1), j0.max(jj0), j1.min(jj1));
                    if c0 >= c1 || r0 >= r1 {
                        return LevelOutcome::Left(d, it);
                    }
                    let s = clipped_sums(
                        src,
                        st,
                        g.w,
                        r0..r1,
                        j0,
                        c0..c1,
                        [t, gx, gy],
                        [gain, bias],
                        cmask,
                        irow,
                        work,
                    );
                    let [a, b, c, bx, by, sxt, syt, stt, sx, sy, st1, cnt, bt, b1] = s;
                    let min_eig = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
                    if !(min_eig / area >= opts.min_eigenvalue && min_eig > 0.0) {
                        // Too little of the window is left inside the next image.
                        return LevelOutcome::Left(d, it);
                    }
                    let h = Matrix4::new(
                        a, b, sxt, sx, b, c, syt, sy, sxt, syt, stt, st1, sx, sy, st1, cnt,
                    );
                    let Some(hi) = h.try_inverse().filter(|m| m.iter().all(|v| v.is_finite()))
                    else {
                        return LevelOutcome::Left(d, it);
                    };
                    let v = hi * Vector4::new(bx, by, bt, b1);
                    gain += v[2] as f32;
                    bias += v[3] as f32;
                    if !(gain.is_finite() && gain > 0.1 && bias.is_finite()) {
                        gain = 1.0;
                        bias = 0.0;
                    }
                    let g = f64::from(gain);
                    [v[0] / g, v[1] / g]
                }
                Some(hi) => {
                    let mut acc = [[0.0f32; LANES]; 4];
                    for j in j0..j1 {
                        let o = (j - j0) * st;
                        interpolate_row(&src[o..o + cols], &src[o + st..o + st + cols], g.w, irow);
                        let row = j * ns..(j + 1) * ns;
                        let (x, y, tv) = (&gx[row.clone()], &gy[row.clone()], &t[row]);
                        let s = row_sums([x, y, tv, mask], irow, tv, gain, bias);
                        add_lanes(&mut acc, &s);
                    }
                    let [bx, by, bt, b1] = acc.map(|s| f64::from(s.iter().sum::<f32>()));
                    let v = hi * Vector4::new(bx, by, bt, b1);
                    gain += v[2] as f32;
                    bias += v[3] as f32;
                    if !(gain.is_finite() && gain > 0.1 && bias.is_finite()) {
                        // Photometric model broke down; keep the translation estimate.
                        gain = 1.0;
                        bias = 0.0;
                    }
                    let g = f64::from(gain);
                    [v[0] / g, v[1] / g]
                }
            };
            if !(step[0].is_finite() && step[1].is_finite()) {
                break;
            }
            // d ← d ∘ Δd⁻¹ for translations.
            d = [d[0] - step[0], d[1] - step[1]];
            let (mx, my) = (d[0] - d0[0], d[1] - d0[1]);
            if l > 0 && mx * mx + my * my > rf * rf {
                // Wandered off by more than half a window at a coarse level: diverged.
                return LevelOutcome::Left(d0, it);
            }
            if step[0] * step[0] + step[1] * step[1] < eps2 {
                break;
            }
            if it > 1
                && (step[0] + prev_step[0]).abs() < opts.epsilon
                && (step[1] + prev_step[1]).abs() < opts.epsilon
            {
                // Oscillation between two positions: take the midpoint.
                d = [d[0] + 0.5 * step[0], d[1] + 0.5 * step[1]];
                break;
            }
            prev_step = step;
        }
        if l == 0 {
            // Mean absolute residual over the counted pixels at the final position.
            let g = WindowGrid::new(pl[0] + d[0], pl[1] + d[1], r);
            let (src, st) = support(level, g.x0, g.y0 + j0 as i64, cols, rows, border);
            let mut acc = [0.0f32; LANES];
            for j in j0..j1 {
                let o = (j - j0) * st;
                interpolate_row(&src[o..o + cols], &src[o + st..o + st + cols], g.w, irow);
                let tv = &t[j * ns..(j + 1) * ns];
                let (iv, _) = irow.as_chunks::<LANES>();
                let (tv, _) = tv.as_chunks::<LANES>();
                let (m, _) = mask.as_chunks::<LANES>();
                for ((iv, tv), m) in iv.iter().zip(tv).zip(m) {
                    for k in 0..LANES {
                        acc[k] += m[k] * (iv[k] - gain * tv[k] - bias).abs();
                    }
                }
            }
            let m = acc.iter().sum::<f32>() / np as f32;
            buf.residual = if m.is_finite() { m } else { f32::MAX };
        }
        LevelOutcome::Done(d, it)
    }
}

fn finite_or(q: [f64; 2], p: [f64; 2]) -> [f64; 2] {
    if q[0].is_finite() && q[1].is_finite() {
        q
    } else {
        p
    }
}

/// Per-thread buffers, reused from point to point: the template and its gradients (rows
/// padded with zeros to `ns`, a multiple of [`LANES`]), the masks of the counted columns
/// (template, and clipped by the next image), the gradients masked to a [`Clip`], the
/// interpolated patch, the border copies of [`support`] and the per-column sums.
struct Scratch {
    n: usize,
    ns: usize,
    t: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    mask: Vec<f32>,
    cmask: Vec<f32>,
    gxm: Vec<f32>,
    gym: Vec<f32>,
    irow: Vec<f32>,
    patch: Vec<f32>,
    border: Vec<f32>,
    work: Vec<f32>,
    residual: f32,
}

impl Scratch {
    fn new(n: usize) -> Self {
        let ns = n.div_ceil(LANES) * LANES;
        Self {
            n,
            ns,
            t: vec![0.0; n * ns],
            gx: vec![0.0; n * ns],
            gy: vec![0.0; n * ns],
            mask: vec![0.0; ns],
            cmask: vec![0.0; ns],
            gxm: vec![0.0; n * ns],
            gym: vec![0.0; n * ns],
            irow: vec![0.0; ns],
            patch: vec![0.0; (n + 2) * (ns + 2).div_ceil(LANES) * LANES],
            border: vec![0.0; (n + 3) * ((ns + 2).div_ceil(LANES) * LANES + 1)],
            work: vec![0.0; 14 * ns],
            residual: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::gaussian_blur;
    use crate::sample::bicubic_clamped;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    /// A band-limited texture: a sum of sinusoids, evaluated anywhere.
    fn texture(x: f64, y: f64) -> f32 {
        let waves = [
            (0.21, 0.05, 0.0),
            (-0.07, 0.17, 1.0),
            (0.13, 0.29, 2.0),
            (0.33, -0.11, 0.5),
            (0.04, 0.09, 2.5),
            (0.41, 0.23, 1.7),
        ];
        let mut v = 0.5;
        for (kx, ky, ph) in waves {
            v += 0.07 * (kx * x + ky * y + ph).sin();
        }
        v as f32
    }

    fn render(w: u32, h: u32, shift: [f64; 2]) -> GrayF32 {
        GrayF32::from_fn(w, h, |x, y| {
            texture(f64::from(x) - shift[0], f64::from(y) - shift[1])
        })
        .unwrap()
    }

    fn grid_points(w: u32, h: u32, margin: f64, step: f64) -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        let mut y = margin;
        while y < f64::from(h) - margin {
            let mut x = margin;
            while x < f64::from(w) - margin {
                pts.push([x + 0.37, y + 0.61]);
                x += step;
            }
            y += step;
        }
        pts
    }

    #[test]
    fn subpixel_translation_is_recovered() {
        let shift = [3.37, -2.62];
        let (w, h) = (160, 120);
        let p0 = Pyramid::new(&render(w, h, [0.0, 0.0]), 4, 8);
        let p1 = Pyramid::new(&render(w, h, shift), 4, 8);
        let pts = grid_points(w, h, 20.0, 15.0);
        for gain_bias in [false, true] {
            let opts = KltOptions {
                gain_bias,
                ..KltOptions::default()
            };
            let res = track(&p0, &p1, &pts, &opts).unwrap();
            for (p, r) in pts.iter().zip(&res) {
                assert!(r.is_tracked(), "{p:?} {r:?}");
                let epe = (r.point[0] - p[0] - shift[0]).hypot(r.point[1] - p[1] - shift[1]);
                assert!(epe < 0.05, "gain {gain_bias} {p:?}: epe {epe}");
                assert!(r.fb_error.unwrap() < 0.05);
                assert!(r.residual < 0.01);
            }
            let seq = track(
                &p0,
                &p1,
                &pts,
                &KltOptions {
                    parallel: false,
                    ..opts
                },
            )
            .unwrap();
            assert_eq!(seq, res);
        }
    }

    #[test]
    fn a_guess_reaches_a_shift_beyond_the_pyramid() {
        // 2 levels reach about ±20 px; the shift is 43 px.
        let shift = [43.3, -6.8];
        let (w, h) = (240, 160);
        let p0 = Pyramid::new(&render(w, h, [0.0, 0.0]), 2, 8);
        let p1 = Pyramid::new(&render(w, h, shift), 2, 8);
        let pts: Vec<[f64; 2]> = grid_points(w, h, 30.0, 20.0)
            .into_iter()
            .filter(|p| p[0] + shift[0] < f64::from(w) - 20.0)
            .collect();
        let opts = KltOptions {
            max_level: 1,
            max_fb_error: Some(0.5),
            ..KltOptions::default()
        };
        let good = |res: &[TrackResult]| {
            pts.iter()
                .zip(res)
                .filter(|(p, r)| {
                    r.is_tracked()
                        && (r.point[0] - p[0] - shift[0]).hypot(r.point[1] - p[1] - shift[1]) < 0.05
                })
                .count()
        };
        let plain = track(&p0, &p1, &pts, &opts).unwrap();
        let guesses = vec![[40.0, -5.0]; pts.len()];
        let guided = track_guided(&p0, &p1, &pts, Some(&guesses), &opts).unwrap();
        assert!(
            good(&plain) < pts.len() / 4,
            "{} of {}",
            good(&plain),
            pts.len()
        );
        assert_eq!(good(&guided), pts.len());
        // Zero guesses are the plain tracker, to the bit; a NaN guess counts as zero.
        let zero = track_guided(&p0, &p1, &pts, Some(&vec![[0.0, 0.0]; pts.len()]), &opts);
        assert_eq!(zero.unwrap(), plain);
        let nan = track_guided(
            &p0,
            &p1,
            &pts,
            Some(&vec![[f64::NAN, 0.0]; pts.len()]),
            &opts,
        );
        assert_eq!(nan.unwrap(), plain);
        assert!(track_guided(&p0, &p1, &pts, Some(&guesses[1..]), &opts).is_err());
    }

    #[test]
    fn border_windows_and_point_order() {
        // Windows that reach past every border (replicated samples) still recover the
        // shift, and the results do not depend on the order of the points.
        let shift = [1.4, -0.7];
        let (w, h) = (150, 110);
        let p0 = Pyramid::new(&render(w, h, [0.0, 0.0]), 4, 8);
        let p1 = Pyramid::new(&render(w, h, shift), 4, 8);
        let mut pts = Vec::new();
        for k in 0..12 {
            let u = 6.3 + 11.7 * f64::from(k);
            pts.extend([[u, 9.2], [u, 100.6], [9.4, u * 0.8], [140.9, u * 0.8]]);
        }
        let res = track(&p0, &p1, &pts, &KltOptions::default()).unwrap();
        // The replicated border of the next image is not the shifted texture, so windows
        // that reach past it (corners, coarse levels) are off by a few tenths at worst.
        let mut errs = Vec::new();
        for (p, r) in pts.iter().zip(&res) {
            assert!(r.point.iter().all(|c| c.is_finite()));
            if r.is_tracked() {
                let epe = (r.point[0] - p[0] - shift[0]).hypot(r.point[1] - p[1] - shift[1]);
                assert!(epe < 1.0, "{p:?}: epe {epe}");
                errs.push(epe);
            }
        }
        assert!(
            errs.len() >= pts.len() * 3 / 4,
            "{} of {}",
            errs.len(),
            pts.len()
        );
        errs.sort_by(f64::total_cmp);
        assert!(
            errs[errs.len() / 2] < 0.1,
            "median {}",
            errs[errs.len() / 2]
        );
        let rev: Vec<[f64; 2]> = pts.iter().rev().copied().collect();
        let back = track(&p0, &p1, &rev, &KltOptions::default()).unwrap();
        assert!(back.iter().rev().eq(res.iter()));
    }

    /// Smoothed random noise, and its image under `x' = A x + t` by bicubic resampling.
    fn noise_pair(w: u32, h: u32, a: [[f64; 2]; 2], t: [f64; 2]) -> (GrayF32, GrayF32) {
        let mut rng = StdRng::seed_from_u64(7);
        let raw = GrayF32::from_fn(w, h, |_, _| rng.random::<f32>()).unwrap();
        let img = gaussian_blur(&raw, 2.0).unwrap();
        // Stretch the contrast back to about [0.2, 0.8].
        let (lo, hi) = img.min_max().unwrap();
        let img = img.map(|v| 0.2 + 0.6 * (v - lo) / (hi - lo));
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let inv = [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ];
        let warped = GrayF32::from_fn(w, h, |x, y| {
            let (u, v) = (f64::from(x) - t[0], f64::from(y) - t[1]);
            let sx = inv[0][0] * u + inv[0][1] * v;
            let sy = inv[1][0] * u + inv[1][1] * v;
            bicubic_clamped(&img, sx, sy).unwrap()
        })
        .unwrap();
        (img, warped)
    }

    #[test]
    fn small_affine_warp_is_followed() {
        let th: f64 = 1.5f64.to_radians();
        let s = 1.02;
        let a = [[s * th.cos(), -s * th.sin()], [s * th.sin(), s * th.cos()]];
        let t = [2.3, 1.4];
        let (w, h) = (192, 144);
        let (i0, i1) = noise_pair(w, h, a, t);
        let p0 = Pyramid::new(&i0, 4, 8);
        let p1 = Pyramid::new(&i1, 4, 8);
        let pts = grid_points(w, h, 24.0, 16.0);
        let res = track(&p0, &p1, &pts, &KltOptions::default()).unwrap();
        let mut errs: Vec<f64> = pts
            .iter()
            .zip(&res)
            .map(|(p, r)| {
                assert!(r.is_tracked(), "{p:?} {r:?}");
                let tx = a[0][0] * p[0] + a[0][1] * p[1] + t[0];
                let ty = a[1][0] * p[0] + a[1][1] * p[1] + t[1];
                (r.point[0] - tx).hypot(r.point[1] - ty)
            })
            .collect();
        errs.sort_by(f64::total_cmp);
        // A translation-only window sees up to ~0.4 px of shear and scale at its corners: the
        // estimate is its centre's flow to a few hundredths.
        assert!(
            errs[errs.len() / 2] < 0.08,
            "median {}",
            errs[errs.len() / 2]
        );
        assert!(errs[errs.len() - 1] < 0.2, "max {}", errs[errs.len() - 1]);
    }

    #[test]
    fn lighting_change_needs_gain_and_bias() {
        let shift = [1.3, 0.8];
        let (w, h) = (128, 96);
        let i0 = render(w, h, [0.0, 0.0]);
        let i1 = render(w, h, shift).map(|v| 0.7 * v + 0.2);
        let p0 = Pyramid::new(&i0, 4, 8);
        let p1 = Pyramid::new(&i1, 4, 8);
        let pts = grid_points(w, h, 20.0, 20.0);
        let opts = KltOptions {
            gain_bias: true,
            ..KltOptions::default()
        };
        for r in track(&p0, &p1, &pts, &opts).unwrap().iter().zip(&pts) {
            let (r, p) = r;
            assert!(r.is_tracked());
            let epe = (r.point[0] - p[0] - shift[0]).hypot(r.point[1] - p[1] - shift[1]);
            assert!(epe < 0.05, "{epe}");
        }
    }

    #[test]
    fn flat_images_and_bad_points_are_lost_without_nan() {
        let opts = KltOptions::default();
        for v in [0.0, 1.0, 0.4] {
            let img = GrayF32::filled(64, 48, v).unwrap();
            let p = Pyramid::new(&img, 4, 8);
            let pts = [[10.0, 10.0], [f64::NAN, 3.0], [-5.0, 2.0], [63.0, 47.0]];
            let res = track(&p, &p, &pts, &opts).unwrap();
            assert_eq!(res[0].status, TrackStatus::Lost(LostReason::IllConditioned));
            assert_eq!(res[1].status, TrackStatus::Lost(LostReason::NonFinite));
            assert_eq!(res[2].status, TrackStatus::Lost(LostReason::OutOfImage));
            assert!(!res[3].is_tracked());
            assert!(res.iter().all(|r| r.point.iter().all(|c| c.is_finite())));
        }
        let a = Pyramid::new(&GrayF32::filled(64, 48, 0.0).unwrap(), 4, 8);
        let b = Pyramid::new(&GrayF32::filled(60, 48, 0.0).unwrap(), 4, 8);
        assert!(track(&a, &b, &[[1.0, 1.0]], &opts).is_err());
        let even = KltOptions { window: 20, ..opts };
        assert!(track(&a, &a, &[], &even).is_err());
    }

    #[test]
    fn forward_backward_check_rejects_a_changed_region() {
        let shift = [2.0, 1.0];
        let (w, h) = (160, 120);
        let i0 = render(w, h, [0.0, 0.0]);
        // In the next image the block around (100, 60) is replaced by other texture.
        let i1 = GrayF32::from_fn(w, h, |x, y| {
            if (85..116).contains(&x) && (45..76).contains(&y) {
                texture(1.7 * f64::from(y) + 40.0, 0.6 * f64::from(x) - 13.0)
            } else {
                texture(f64::from(x) - shift[0], f64::from(y) - shift[1])
            }
        })
        .unwrap();
        let p0 = Pyramid::new(&i0, 4, 8);
        let p1 = Pyramid::new(&i1, 4, 8);
        let pts = [[40.3, 40.2], [98.0, 58.0]];
        let res = track(&p0, &p1, &pts, &KltOptions::default()).unwrap();
        assert!(res[0].is_tracked(), "{:?}", res[0]);
        assert!(res[0].fb_error.unwrap() < 0.05);
        let no_fb = KltOptions {
            max_fb_error: None,
            ..KltOptions::default()
        };
        // Without the check the forward pass alone would report the changed point tracked.
        let fwd = track(&p0, &p1, &pts, &no_fb).unwrap();
        assert!(
            fwd[1].is_tracked() && fwd[1].fb_error.is_none(),
            "{:?}",
            fwd[1]
        );
        assert!(
            matches!(
                res[1].status,
                TrackStatus::Lost(LostReason::ForwardBackward { .. })
            ),
            "{:?}",
            res[1]
        );
    }

    /// Random rows for the window kernels: `rows + 1` source rows of `ns + 1` samples
    /// (stride `ns + 5`) and `rows × ns` gradients.
    fn kernel_data(ns: usize, rows: usize, seed: u64) -> (Vec<f32>, usize, Vec<f32>, Vec<f32>) {
        let mut rng = StdRng::seed_from_u64(seed);
        let st = ns + 5;
        let src: Vec<f32> = (0..(rows + 1) * st).map(|_| rng.random::<f32>()).collect();
        let mut g = || -> Vec<f32> { (0..rows * ns).map(|_| rng.random::<f32>() - 0.5).collect() };
        let (gx, gy) = (g(), g());
        (src, st, gx, gy)
    }

    #[test]
    fn window_kernels_match_the_bilinear_reference_and_each_other() {
        // The register kernels for each width and the general one give bit-identical sums;
        // both agree with bilinear interpolation in f64 to f32 rounding.
        for (c, seed) in [(1usize, 1u64), (2, 2), (3, 3), (4, 4)] {
            let ns = c * LANES;
            let rows = 9;
            let (src, st, gx, gy) = kernel_data(ns, rows, seed);
            for frac in [[0.0f32, 0.0], [0.37, 0.81], [0.999, 0.001], [0.5, 0.5]] {
                let r = 2..rows;
                let fast = match c {
                    1 => window_sums::<1>(&src[2 * st..], st, frac, r.clone(), &gx, &gy),
                    2 => window_sums::<2>(&src[2 * st..], st, frac, r.clone(), &gx, &gy),
                    3 => window_sums::<3>(&src[2 * st..], st, frac, r.clone(), &gx, &gy),
                    _ => window_sums::<4>(&src[2 * st..], st, frac, r.clone(), &gx, &gy),
                };
                let mut work = vec![0.0; 4 * ns];
                let any =
                    window_sums_any(&src[2 * st..], st, frac, r.clone(), &gx, &gy, ns, &mut work);
                assert_eq!(fast, any, "width {ns}");
                let [ax, ay] = frac.map(f64::from);
                let (mut rx, mut ry, mut scale) = (0.0f64, 0.0f64, 0.0f64);
                for j in r {
                    for k in 0..ns {
                        let v = |jj: usize, kk: usize| f64::from(src[jj * st + kk]);
                        let i = (1.0 - ay) * ((1.0 - ax) * v(j, k) + ax * v(j, k + 1))
                            + ay * ((1.0 - ax) * v(j + 1, k) + ax * v(j + 1, k + 1));
                        let (x, y) = (f64::from(gx[j * ns + k]), f64::from(gy[j * ns + k]));
                        rx += x * i;
                        ry += y * i;
                        scale += (x.abs() + y.abs()) * i;
                    }
                }
                let tol = 1e-6 * scale;
                assert!(
                    (f64::from(fast.0) - rx).abs() < tol,
                    "{ns} {frac:?}: {} vs {rx}",
                    fast.0
                );
                assert!(
                    (f64::from(fast.1) - ry).abs() < tol,
                    "{ns} {frac:?}: {} vs {ry}",
                    fast.1
                );
            }
        }
    }

    #[test]
    fn dispatched_and_baseline_code_agree_bit_for_bit() {
        // `track` runs the points with the best instruction set of this CPU (AVX2 where
        // present); the same kernel run directly is compiled for the baseline. No sum is
        // reordered and nothing is fused, so the results are the same to the bit.
        let (w, h) = (160, 120);
        let (i0, i1) = noise_pair(w, h, [[1.01, -0.02], [0.02, 1.01]], [2.2, -1.6]);
        let (p0, p1) = (Pyramid::new(&i0, 4, 8), Pyramid::new(&i1, 4, 8));
        let mut pts = grid_points(w, h, 3.0, 13.0);
        pts.extend([[1.2, 60.0], [158.4, 3.3], [80.0, 118.7]]);
        for gain_bias in [false, true] {
            let opts = KltOptions {
                gain_bias,
                max_fb_error: None,
                ..KltOptions::default()
            };
            let res = track(&p0, &p1, &pts, &opts).unwrap();
            let fwd = Tracker {
                from: &p0,
                to: &p1,
                levels: 4,
                opts: &opts,
            };
            let mut buf = Scratch::new(opts.window as usize);
            for (p, r) in pts.iter().zip(&res) {
                let direct = PointJob {
                    fwd: &fwd,
                    bwd: None,
                    p: *p,
                    guess: None,
                    buf: &mut buf,
                }
                .run();
                assert_eq!(&direct, r, "{p:?}");
            }
        }
    }

    #[test]
    fn windows_leaving_the_next_image_count_only_the_pixels_inside() {
        // Points near the right and bottom borders move outwards: part of their windows falls
        // outside the next image, where the replicated border is not the moved texture. Only
        // the pixels inside both images count, so the estimate stays as good as inside (to
        // the stopping rule's 0.01 px steps; the replicated samples used to cost tenths).
        let shift = [3.4, 2.3];
        let (w, h) = (160, 120);
        let p0 = Pyramid::new(&render(w, h, [0.0, 0.0]), 4, 8);
        let p1 = Pyramid::new(&render(w, h, shift), 4, 8);
        let mut pts = Vec::new();
        for k in 0..8 {
            let u = 12.3 + 17.1 * f64::from(k);
            pts.extend([[u, 113.6], [154.7, u * 0.75 + 3.0], [150.2, u * 0.7 + 5.0]]);
        }
        pts.push([154.9, 114.8]);
        for gain_bias in [false, true] {
            let opts = KltOptions {
                gain_bias,
                ..KltOptions::default()
            };
            let res = track(&p0, &p1, &pts, &opts).unwrap();
            for (p, r) in pts.iter().zip(&res) {
                assert!(r.is_tracked(), "gain {gain_bias} {p:?}: {r:?}");
                let epe = (r.point[0] - p[0] - shift[0]).hypot(r.point[1] - p[1] - shift[1]);
                assert!(epe < 0.04, "gain {gain_bias} {p:?}: epe {epe}");
            }
        }
        // A window that would keep too few pixels inside the next image is lost, not guessed.
        let far = Pyramid::new(&render(w, h, [30.0, 0.0]), 4, 8);
        let r = track(&p0, &far, &[[155.0, 60.0]], &KltOptions::default()).unwrap();
        assert_eq!(
            r[0].status,
            TrackStatus::Lost(LostReason::OutOfImage),
            "{r:?}"
        );
    }
}
