//! Semi-global matching (SGM): a dense disparity map of a rectified stereo pair, with a
//! per-pixel standard deviation.
//!
//! # Problem
//!
//! For every pixel of the left (reference) image of a rectified pair, the disparity
//! `d = x_left − x_right ∈ [0, max_disparity)` of its match on the same row of the right
//! image — dense, sub-pixel, with holes where the match is not trustworthy (occlusions,
//! ambiguities) and a precision to propagate into 3-D points.
//!
//! # Method
//!
//! Hirschmüller 2008, "Stereo processing by semiglobal matching and mutual information",
//! PAMI 30(2):
//! 1. Matching cost: 9 × 7 census, Hamming distance ([`crate::census`]), `u8`, disparity
//!    innermost.
//! 2. Aggregation along 8 paths (horizontal, vertical, both diagonals, both senses):
//!    `L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + P1, min_k L_r(p−r, k) + P2)
//!    − min_k L_r(p−r, k)`, summed into `S(p, d)`. `P2` adapts to the intensity step along
//!    the path, `P2 = max(P1 + 1, P2₀ · γ / (γ + |I(p) − I(p−r)|))` (Hirschmüller's
//!    `P2 = P2₀/|ΔI|`, bounded), so depth edges that coincide with intensity edges cost
//!    less. The four paths that run downwards (and the four that run upwards) are computed
//!    in one sweep over the rows, keeping only the previous row of each path; per pixel the
//!    four path updates and the addition to the sum are fused into one pass over its lanes
//!    (`i16` path costs and `u16` sums, whole 16-lane vectors, auto-vectorised inside
//!    `pulp`'s AVX2/AVX-512 dispatch). Path slots are indexed by absolute disparity, with
//!    sentinels outside a pixel's window (see "Pixel windows"), so a path can arrive from a
//!    neighbour that searched other disparities. The two sweeps run in parallel (rayon)
//!    when more than one thread is available.
//! 3. Winner-take-all over the disparities the right image can hold (`d ≤ x`), with a
//!    uniqueness test (the best sum must beat every sum farther than 1 px from it by the
//!    `uniqueness` fraction), sub-pixel refinement by a parabola through the three sums
//!    around the minimum, and a 3 × 3 median of the valid disparities.
//! 4. Left–right consistency: the right image's disparities are read off the same `S`
//!    (`d_r(x_r) = argmin_d S(x_r + d, d)`, Hirschmüller §3.4); left pixels whose match
//!    disagrees by more than `lr_max_diff` are occlusions or mismatches.
//! 5. Speckle removal ([`crate::speckle`]) and, optionally, hole filling
//!    ([`crate::hole_filling`]).
//!
//! Row limits ([`SgmOptions::coarse_row_limits`], off by default): a camera looking down
//! at terrain sees near ground, and so large disparities, only in its lower rows. A first
//! pass at half resolution (binomial [`pyr_down`], half the range, no hole filling) gives
//! each row `y` the limit `D_y = 2 · max d` over coarse rows `y/2 − 1 … y/2 + 1`, plus
//! 8 px of margin (`max_disparity` where one of those rows has no valid disparity at all);
//! the full pass then searches `d < D_y`. Its cost and sum volumes are stored row by row
//! with `D_y` rounded up to 16 lanes, and a path arriving from a row with fewer lanes reads
//! sentinels beyond them. Costs about 1/8 of a full pass; on the simulated 1024-px Navcam
//! pairs (320 disparities) the search shrinks to 38–45 % and SGM takes 0.6× the time,
//! with the same DEM errors. A near object that the coarse pass misses altogether (thin,
//! or lost to its uniqueness and left–right tests in every coarse row around it) is cut
//! off; on benchmark scenes whose rows span the whole range it gains nothing.
//!
//! Pixel windows ([`SgmOptions::coarse_windows`], off by default; the idea of tSGM,
//! Rothermel et al. 2012): the half-resolution pass, this time with hole filling, gives every
//! full-resolution pixel its own window of disparities: the smallest and largest coarse
//! disparity within 2 coarse pixels of it (a separable min/max filter), doubled, widened by
//! 4 px on each side, rounded up to whole 16-lane vectors (the padding shared on both sides)
//! and starting at most at `x`; the whole range where that neighbourhood has no disparity.
//! Census costs, path costs and sums are stored at each pixel's own offset; a path step reads
//! the previous pixel's slots for the disparities it searched and the sentinel for the
//! others. A winner that lies on an edge of a window that was cut (not at 0 or at the range's
//! end) may be the slope of a minimum outside it and is reported [`PixelStatus::Ambiguous`].
//! On the Middlebury/KITTI dev pairs it searches 15 % of the full volume (teddyH), halves the
//! aggregation (228 → 105 ms on one thread) but adds a 76 ms coarse pass, for 0.95× the
//! total over the 9 pairs at the same bad-2 (5.60 vs 5.46 %) — and is slower than the full
//! pass on small ranges (16–32 disparities), where the per-pixel bookkeeping dominates. The
//! same failure mode as row limits: what the coarse pass misses entirely is cut off.
//!
//! Standard deviation: near its minimum the aggregated cost is modelled as a negative
//! log-likelihood `S(d) ≈ S(d̂) + (d − d̂)² / (2 λ σ²)`, so `σ = sqrt(λ / a)` with `a` the
//! parabola's second difference and `λ` ([`SgmOptions::sigma_scale`]) a calibration
//! constant of the cost, floored at `sigma_min`. The default `λ` is nominal: it has **not**
//! yet been fitted against true disparity errors (to do: fit it on the simulator's pairs). The uniqueness margin `(S₂ − S₁)/S₂` is returned as the confidence.
//!
//! # Conventions and failure modes
//!
//! Disparities in pixels of the given images, non-finite = no estimate; every pixel carries
//! a [`PixelStatus`]. Errors ([`SgmError`]): different image sizes, a search range that does
//! not fit the image, invalid penalties, a textureless (constant) image.

use rayon::prelude::*;

use crate::census::{
    CENSUS_MAX_COST, Kernel, census_9x7, hamming_costs, padded_disparities, reversed_rows,
    with_simd,
};
use crate::hole_filling::fill_holes;
use crate::image::{GrayF32, GrayU8, Image};
use crate::pyramid::pyr_down;
use crate::speckle::remove_speckles;

/// Options of [`sgm`].
#[derive(Debug, Clone, PartialEq)]
pub struct SgmOptions {
    /// Number of disparities searched: `d ∈ [0, max_disparity)`.
    pub max_disparity: usize,
    /// Penalty of a 1-px disparity change between neighbours (census cost units, 0…62).
    pub p1: u16,
    /// Penalty of a larger disparity jump, before its adaptation to the intensity step.
    pub p2: u16,
    /// Intensity step (0…255 grey levels) that halves `p2`; 0 keeps `p2` constant.
    pub p2_gamma: f32,
    /// Uniqueness: the best aggregated cost must be below `(1 − uniqueness)` times every
    /// cost more than 1 px away from it.
    pub uniqueness: f32,
    /// Largest left–right disagreement (pixels); negative disables the check.
    pub lr_max_diff: f32,
    /// 3 × 3 median of the valid disparities after the winner-take-all.
    pub median: bool,
    /// Speckles of at most this many pixels are removed (0: none).
    pub speckle_size: usize,
    /// Largest disparity step inside one speckle region (pixels).
    pub speckle_range: f32,
    /// Fill the holes (occlusions with the background, mismatches with the median).
    pub fill_holes: bool,
    /// Calibration `λ` of the standard deviation (module docs), pixels² · cost units.
    pub sigma_scale: f32,
    /// Floor of the standard deviation (pixels).
    pub sigma_min: f32,
    /// Search each row only up to the largest disparity that a half-resolution pass finds
    /// around it (module docs, "Row limits"); worth it when the range is large and the
    /// scene's depth varies with the row (a camera looking down at terrain).
    pub coarse_row_limits: bool,
    /// Search each pixel only in a window of disparities around what a half-resolution
    /// pass finds near it (module docs, "Pixel windows"; tSGM). Takes precedence over
    /// [`SgmOptions::coarse_row_limits`].
    pub coarse_windows: bool,
}

impl Default for SgmOptions {
    fn default() -> Self {
        Self {
            max_disparity: 64,
            p1: 7,
            p2: 100,
            p2_gamma: 12.0,
            uniqueness: 0.02,
            lr_max_diff: 1.0,
            median: true,
            speckle_size: 100,
            speckle_range: 1.0,
            fill_holes: true,
            sigma_scale: 4.0,
            sigma_min: 0.1,
            coarse_row_limits: false,
            coarse_windows: false,
        }
    }
}

/// Why [`sgm`] cannot match a pair.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SgmError {
    /// The two images differ in size.
    #[error("left and right images differ in size ({left:?} vs {right:?})")]
    SizeMismatch {
        /// Left `(width, height)`.
        left: (u32, u32),
        /// Right `(width, height)`.
        right: (u32, u32),
    },
    /// An option is out of range.
    #[error("invalid option {name}: {what}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// Why.
        what: String,
    },
    /// An image has no texture at all (constant after quantisation to 8 bits).
    #[error("the {which} image is textureless (constant): nothing to match")]
    Textureless {
        /// "left" or "right".
        which: &'static str,
    },
}

/// What happened to a pixel of the disparity map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PixelStatus {
    /// A matched, checked disparity.
    Valid = 0,
    /// The minimum was not unique enough.
    Ambiguous = 1,
    /// The left–right check failed (occlusion or mismatch).
    Occluded = 2,
    /// Removed as a speckle.
    Speckle = 3,
    /// A hole filled from its neighbours (a guess, `σ` infinite).
    Filled = 4,
}

/// The result of [`sgm`].
#[derive(Debug, Clone)]
pub struct DisparityMap {
    /// Disparity (pixels) of each left pixel; non-finite = no estimate.
    pub disparity: GrayF32,
    /// Standard deviation of the disparity (pixels); infinite where there is no measurement
    /// (holes and filled pixels).
    pub sigma: GrayF32,
    /// Uniqueness margin `(S₂ − S₁)/S₂ ∈ [0, 1]` of the winner (0 where none).
    pub confidence: GrayF32,
    /// Status of each pixel.
    pub status: Image<PixelStatus>,
    /// Fraction of the `width × height × max_disparity` cost volume searched (below 1 with
    /// [`SgmOptions::coarse_row_limits`] or [`SgmOptions::coarse_windows`]).
    pub searched_fraction: f64,
    /// Where the time went.
    pub timing: SgmTiming,
}

/// Wall time of the stages of one [`SgmMatcher::compute`] (seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SgmTiming {
    /// The half-resolution pass of the row limits or pixel windows.
    pub coarse_s: f64,
    /// Census transforms and the reversed right rows.
    pub census_s: f64,
    /// Cost aggregation along the paths and the winner-take-all.
    pub aggregation_s: f64,
    /// Median, left–right check, speckles, holes.
    pub post_s: f64,
}

impl DisparityMap {
    /// Fraction of pixels with a disparity (measured or filled).
    pub fn density(&self) -> f64 {
        let d = self.disparity.data();
        d.iter().filter(|v| v.is_finite()).count() as f64 / d.len() as f64
    }
}

/// Large value of the path-cost sentinels `L(d = −1)`, `L(d = D)`; `+ P1` stays in `i16`.
const BIG: i16 = 0x3FFF;

fn check_options(opts: &SgmOptions, width: u32) -> Result<(), SgmError> {
    let bad = |name, what: String| Err(SgmError::InvalidOption { name, what });
    if opts.max_disparity == 0 {
        return bad("max_disparity", "must be at least 1".into());
    }
    if opts.max_disparity > (width as usize).min(4096) {
        return bad(
            "max_disparity",
            format!(
                "{} exceeds the image width {width} (or 4096)",
                opts.max_disparity
            ),
        );
    }
    if opts.p1 == 0 || opts.p2 <= opts.p1 || opts.p2 > 2000 {
        return bad(
            "p1/p2",
            format!("need 0 < p1 < p2 <= 2000, got {} / {}", opts.p1, opts.p2),
        );
    }
    for (name, v) in [
        ("p2_gamma", opts.p2_gamma),
        ("uniqueness", opts.uniqueness),
        ("speckle_range", opts.speckle_range),
        ("sigma_scale", opts.sigma_scale),
        ("sigma_min", opts.sigma_min),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return bad(name, format!("must be finite and >= 0, got {v}"));
        }
    }
    if opts.uniqueness >= 1.0 {
        return bad("uniqueness", "must be below 1".into());
    }
    if opts.lr_max_diff.is_nan() {
        return bad("lr_max_diff", "is NaN".into());
    }
    Ok(())
}

fn is_constant(img: &GrayU8) -> bool {
    let d = img.data();
    d.iter().all(|&v| v == d[0])
}

/// Semi-global matching of a rectified pair (module docs); a one-shot [`SgmMatcher`].
///
/// # Errors
/// See [`SgmError`].
pub fn sgm(left: &GrayF32, right: &GrayF32, opts: &SgmOptions) -> Result<DisparityMap, SgmError> {
    SgmMatcher::new(opts.clone()).compute(left, right)
}

/// A semi-global matcher that keeps its aggregation buffers between pairs (as OpenCV's
/// `StereoSGBM` object does), so matching a sequence does not re-allocate them.
#[derive(Debug, Clone)]
pub struct SgmMatcher {
    opts: SgmOptions,
    sum_down: Vec<u16>,
    sum_up: Vec<u16>,
    cost: Vec<u8>,
}

impl SgmMatcher {
    /// A matcher with these options (checked by [`SgmMatcher::compute`]).
    pub fn new(opts: SgmOptions) -> Self {
        Self {
            opts,
            sum_down: Vec::new(),
            sum_up: Vec::new(),
            cost: Vec::new(),
        }
    }

    /// The options.
    pub fn options(&self) -> &SgmOptions {
        &self.opts
    }

    /// Matches a rectified pair (module docs). Uses two threads for the two sweeps when the
    /// current rayon pool has more than one; the result is the same bit for bit.
    ///
    /// # Errors
    /// See [`SgmError`].
    pub fn compute(&mut self, left: &GrayF32, right: &GrayF32) -> Result<DisparityMap, SgmError> {
        let opts = &self.opts;
        if left.size() != right.size() {
            return Err(SgmError::SizeMismatch {
                left: left.size(),
                right: right.size(),
            });
        }
        let (w, h) = (left.width() as usize, left.height() as usize);
        check_options(opts, left.width())?;
        let (l8, r8) = (left.to_u8(), right.to_u8());
        if is_constant(&l8) {
            return Err(SgmError::Textureless { which: "left" });
        }
        if is_constant(&r8) {
            return Err(SgmError::Textureless { which: "right" });
        }
        let nd = opts.max_disparity;
        let dp = padded_disparities(nd);
        let t0 = std::time::Instant::now();
        let layout = if opts.coarse_windows {
            match coarse_windows(left, right, opts)? {
                Some((lo, lanes)) => Layout::windows(w, vec![nd; h], lo, &lanes),
                None => Layout::rows(w, vec![nd; h]),
            }
        } else if opts.coarse_row_limits {
            Layout::rows(w, coarse_row_limits(left, right, opts)?)
        } else {
            Layout::rows(w, vec![nd; h])
        };
        let t1 = std::time::Instant::now();
        let (cl, cr) = rayon::join(|| census_9x7(&l8), || census_9x7(&r8));
        let rrev = reversed_rows(&cr, w, dp);
        drop(cr);
        let t2 = std::time::Instant::now();
        let ctx = Ctx {
            cl: &cl,
            rrev: &rrev,
            img: l8.data(),
            w,
            h,
            dp,
            layout,
            p1: opts.p1 as i16,
            p2_lut: p2_table(opts),
            iota: (0..dp as u32).collect(),
            opts,
        };
        let (n, vol) = (w * h, ctx.layout.volume());
        let mut out = Raw::new(n);
        self.sum_down.resize(vol, 0);
        if rayon::current_num_threads() > 1 {
            // The two sweeps side by side, each computing its costs (measured faster than
            // one shared cost volume: less memory traffic).
            self.sum_up.resize(vol, 0);
            let (down, up) = (&mut self.sum_down, &mut self.sum_up);
            rayon::join(
                || with_simd(Sweep(&ctx, true, Sink::Store(down), Costs::Compute)),
                || with_simd(Sweep(&ctx, false, Sink::Store(up), Costs::Compute)),
            );
            let (down, up) = (&self.sum_down, &self.sum_up);
            out.rows_mut(w).enumerate().for_each(|(y, row)| {
                with_simd(WtaRow {
                    ctx: &ctx,
                    y,
                    down,
                    up,
                    row,
                })
            });
        } else {
            // One thread: the first sweep keeps the costs for the second, which adds its
            // paths to the first's sums and selects the winners at once.
            self.sum_up = Vec::new();
            self.cost.resize(vol, 0);
            let (down, cost) = (&mut self.sum_down, &mut self.cost);
            with_simd(Sweep(&ctx, true, Sink::Store(down), Costs::Keep(cost)));
            let (down, cost) = (&self.sum_down, &self.cost);
            with_simd(Sweep(
                &ctx,
                false,
                Sink::Finish(down, &mut out),
                Costs::Reuse(cost),
            ));
        }
        let searched = ctx.layout.searched() as f64 / (w * h * nd) as f64;
        let t3 = std::time::Instant::now();
        let mut map = post_process(out, w, h, opts, searched);
        map.timing = SgmTiming {
            coarse_s: (t1 - t0).as_secs_f64(),
            census_s: (t2 - t1).as_secs_f64(),
            aggregation_s: (t3 - t2).as_secs_f64(),
            post_s: t3.elapsed().as_secs_f64(),
        };
        Ok(map)
    }
}

/// Margin added to the half-resolution pass's largest disparity around a row
/// (full-resolution pixels), for its quantisation and the detail it misses.
const COARSE_MARGIN_PX: usize = 8;

/// The disparity limit of each row (module docs, "Row limits"): `2 d_max + margin` of the
/// half-resolution pass over the coarse row and its two neighbours, `max_disparity` where
/// one of them has no valid disparity at all.
fn coarse_row_limits(
    left: &GrayF32,
    right: &GrayF32,
    opts: &SgmOptions,
) -> Result<Vec<usize>, SgmError> {
    let (h, nd) = (left.height() as usize, opts.max_disparity);
    let (cl, cr) = rayon::join(|| pyr_down(left), || pyr_down(right));
    let copts = SgmOptions {
        max_disparity: nd.div_ceil(2).min(cl.width() as usize),
        fill_holes: false,
        coarse_row_limits: false,
        coarse_windows: false,
        ..opts.clone()
    };
    let coarse = match SgmMatcher::new(copts).compute(&cl, &cr) {
        Ok(m) => m,
        // The full-resolution pass reports it (or matches what quantisation hid here).
        Err(SgmError::Textureless { .. }) => return Ok(vec![nd; h]),
        Err(e) => return Err(e),
    };
    let ch = coarse.disparity.height() as usize;
    let row_max: Vec<Option<f32>> = (0..ch)
        .map(|r| {
            let row = coarse.disparity.row(r as u32).iter();
            row.copied().filter(|v| v.is_finite()).reduce(f32::max)
        })
        .collect();
    Ok((0..h)
        .map(|y| {
            let band = &row_max[(y / 2).saturating_sub(1)..(y / 2 + 2).min(ch)];
            band.iter()
                .try_fold(0.0f32, |m, v| v.map(|v| m.max(v)))
                .map_or(nd, |m| {
                    ((2.0 * m).ceil() as usize + COARSE_MARGIN_PX + 1).min(nd)
                })
        })
        .collect())
}

/// Neighbourhood radius (half-resolution pixels) of the coarse disparities that set a
/// pixel's window ([`coarse_windows`]).
const WINDOW_RADIUS: usize = 2;

/// Margin (full-resolution pixels) added on both sides of a pixel's window, for the
/// coarse pass's quantisation and the detail it misses.
const WINDOW_MARGIN_PX: isize = 4;

/// Per-pixel search windows: the lowest disparity and the number of lanes of each pixel.
type PixelWindows = (Vec<u16>, Vec<u16>);

/// The per-pixel search windows (module docs, "Pixel windows"): `(lo, lanes)` of each
/// full-resolution pixel from the smallest and largest disparity of the (hole-filled)
/// half-resolution pass within [`WINDOW_RADIUS`] of it; the whole range where that
/// neighbourhood has no disparity at all. `None` when the half-resolution pair cannot be
/// matched (textureless after quantisation): the full pass searches everything.
fn coarse_windows(
    left: &GrayF32,
    right: &GrayF32,
    opts: &SgmOptions,
) -> Result<Option<PixelWindows>, SgmError> {
    let (w, h, nd) = (
        left.width() as usize,
        left.height() as usize,
        opts.max_disparity,
    );
    let dp = padded_disparities(nd);
    let (cl, cr) = rayon::join(|| pyr_down(left), || pyr_down(right));
    let copts = SgmOptions {
        max_disparity: nd.div_ceil(2).min(cl.width() as usize),
        fill_holes: true,
        coarse_row_limits: false,
        coarse_windows: false,
        ..opts.clone()
    };
    let coarse = match SgmMatcher::new(copts).compute(&cl, &cr) {
        Ok(m) => m,
        Err(SgmError::Textureless { .. }) => return Ok(None),
        Err(e) => return Err(e),
    };
    let (cw, ch) = (
        coarse.disparity.width() as usize,
        coarse.disparity.height() as usize,
    );
    let (mn, mx) = min_max_filter(coarse.disparity.data(), cw, ch, WINDOW_RADIUS);
    let mut lo = vec![0u16; w * h];
    let mut lanes = vec![0u16; w * h];
    for y in 0..h {
        let crow = (y / 2).min(ch - 1) * cw;
        for x in 0..w {
            let c = crow + (x / 2).min(cw - 1);
            let (a, b) = if mn[c].is_finite() {
                let a = (2.0 * mn[c]).floor() as isize - WINDOW_MARGIN_PX;
                let b = (2.0 * mx[c]).ceil() as isize + WINDOW_MARGIN_PX;
                (
                    a.clamp(0, nd as isize - 1) as usize,
                    b.clamp(0, nd as isize - 1) as usize,
                )
            } else {
                (0, nd - 1)
            };
            let (a, b) = (a.min(b), a.max(b));
            let n = padded_disparities(b - a + 1).min(dp);
            // The padding shared on both sides, inside the range, starting at most at x
            // (the lanes above x have no right pixel).
            let start = a.saturating_sub((n - (b - a + 1)) / 2).min(dp - n).min(x);
            let i = y * w + x;
            lo[i] = start as u16;
            lanes[i] = n as u16;
        }
    }
    Ok(Some((lo, lanes)))
}

/// Smallest and largest finite value within `r` pixels (a square window) of each pixel;
/// NaN where the window has none. Separable: rows, then columns.
fn min_max_filter(v: &[f32], w: usize, h: usize, r: usize) -> (Vec<f32>, Vec<f32>) {
    let (mut rmin, mut rmax) = (vec![f32::NAN; w * h], vec![f32::NAN; w * h]);
    for y in 0..h {
        let row = &v[y * w..(y + 1) * w];
        for x in 0..w {
            let win = &row[x.saturating_sub(r)..(x + r + 1).min(w)];
            let (a, b) = finite_min_max(win.iter().copied());
            rmin[y * w + x] = a;
            rmax[y * w + x] = b;
        }
    }
    let (mut mn, mut mx) = (vec![f32::NAN; w * h], vec![f32::NAN; w * h]);
    for y in 0..h {
        let ys = y.saturating_sub(r)..(y + r + 1).min(h);
        for x in 0..w {
            let (a, _) = finite_min_max(ys.clone().map(|yy| rmin[yy * w + x]));
            let (_, b) = finite_min_max(ys.clone().map(|yy| rmax[yy * w + x]));
            mn[y * w + x] = a;
            mx[y * w + x] = b;
        }
    }
    (mn, mx)
}

/// `(min, max)` of the finite values, NaN if none.
fn finite_min_max(it: impl Iterator<Item = f32>) -> (f32, f32) {
    it.filter(|v| v.is_finite())
        .fold((f32::NAN, f32::NAN), |(a, b), v| {
            if a.is_nan() {
                (v, v)
            } else {
                (a.min(v), b.max(v))
            }
        })
}

/// Where a sweep gets its matching costs.
enum Costs<'a> {
    /// From the census rows.
    Compute,
    /// From the census rows, keeping them in a `[y][x][d]` buffer.
    Keep(&'a mut [u8]),
    /// From such a buffer.
    Reuse(&'a [u8]),
}

/// [`sweep`] as a [`Kernel`].
struct Sweep<'a>(&'a Ctx<'a>, bool, Sink<'a>, Costs<'a>);

impl Kernel for Sweep<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        sweep(self.0, self.1, self.2, self.3);
    }
}

/// Winner-take-all of one row from the two sweeps' sums.
struct WtaRow<'a> {
    ctx: &'a Ctx<'a>,
    y: usize,
    down: &'a [u16],
    up: &'a [u16],
    row: RawRow<'a>,
}

impl Kernel for WtaRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(mut self) {
        let (w, lay) = (self.ctx.w, &self.ctx.layout);
        let mut total = vec![0u16; self.ctx.dp];
        let mut rkey = vec![u32::MAX; w];
        for x in (0..w).rev() {
            let b = lay.block(self.y * w + x);
            let total = &mut total[..b.len()];
            for ((t, a), b) in total.iter_mut().zip(&self.down[b.clone()]).zip(&self.up[b]) {
                *t = a + b;
            }
            wta_pixel(self.ctx, total, x, self.y, &mut rkey, &mut self.row);
        }
        finish_right(&rkey, self.row.right);
    }
}

/// Everything a sweep reads.
struct Ctx<'a> {
    cl: &'a [u64],
    rrev: &'a [u64],
    img: &'a [u8],
    w: usize,
    h: usize,
    dp: usize,
    layout: Layout,
    p1: i16,
    p2_lut: [i16; 256],
    iota: Vec<u32>,
    opts: &'a SgmOptions,
}

/// Where each pixel's disparities live in the cost and sum volumes: pixel `p = y w + x`
/// searches the `lanes` disparities `lo[p] … lo[p] + lanes − 1` (`lanes` a multiple of 16,
/// `lo[p] + lanes ≤` the padded range), of which those below `lim[y]` (at most
/// `max_disparity`) and at most `x` have a right pixel; its entries are `off[p] … off[p + 1]`.
struct Layout {
    lim: Vec<usize>,
    lo: Vec<u16>,
    off: Vec<usize>,
}

impl Layout {
    /// Every pixel of row `y` searches `d < lim[y]` (module docs, "Row limits").
    fn rows(w: usize, lim: Vec<usize>) -> Self {
        let mut off = Vec::with_capacity(w * lim.len() + 1);
        let mut o = 0;
        for &d in &lim {
            let n = padded_disparities(d);
            for _ in 0..w {
                off.push(o);
                o += n;
            }
        }
        off.push(o);
        Self {
            lo: vec![0; off.len() - 1],
            lim,
            off,
        }
    }

    /// Pixel `p` searches `lanes[p]` disparities from `lo[p]` (module docs, "Pixel
    /// windows").
    fn windows(w: usize, lim: Vec<usize>, lo: Vec<u16>, lanes: &[u16]) -> Self {
        debug_assert_eq!(lo.len(), w * lim.len());
        let mut off = Vec::with_capacity(lanes.len() + 1);
        let mut o = 0;
        for &n in lanes {
            off.push(o);
            o += usize::from(n);
        }
        off.push(o);
        Self { lim, lo, off }
    }

    /// Entries of the cost and sum volumes.
    fn volume(&self) -> usize {
        self.off[self.off.len() - 1]
    }

    /// The volume range of pixel `p`.
    #[inline(always)]
    fn block(&self, p: usize) -> std::ops::Range<usize> {
        self.off[p]..self.off[p + 1]
    }

    /// Disparities searched below the row limits, over all pixels.
    fn searched(&self) -> usize {
        let w = self.lo.len() / self.lim.len().max(1);
        (0..self.lo.len())
            .map(|p| {
                let lo = usize::from(self.lo[p]);
                (lo + self.off[p + 1] - self.off[p]).min(self.lim[p / w]) - lo.min(self.lim[p / w])
            })
            .sum()
    }
}

/// Per-pixel winner-take-all results before post-processing.
struct Raw {
    disp: Vec<f32>,
    sigma: Vec<f32>,
    conf: Vec<f32>,
    status: Vec<PixelStatus>,
    right: Vec<u16>,
}

/// One row of [`Raw`].
struct RawRow<'a> {
    disp: &'a mut [f32],
    sigma: &'a mut [f32],
    conf: &'a mut [f32],
    status: &'a mut [PixelStatus],
    right: &'a mut [u16],
}

impl Raw {
    fn new(n: usize) -> Self {
        Self {
            disp: vec![f32::NAN; n],
            sigma: vec![f32::INFINITY; n],
            conf: vec![0.0; n],
            status: vec![PixelStatus::Valid; n],
            right: vec![u16::MAX; n],
        }
    }

    fn row(&mut self, y: usize, w: usize) -> RawRow<'_> {
        let r = y * w..(y + 1) * w;
        RawRow {
            disp: &mut self.disp[r.clone()],
            sigma: &mut self.sigma[r.clone()],
            conf: &mut self.conf[r.clone()],
            status: &mut self.status[r.clone()],
            right: &mut self.right[r],
        }
    }

    fn rows_mut(&mut self, w: usize) -> impl IndexedParallelIterator<Item = RawRow<'_>> {
        self.disp
            .par_chunks_mut(w)
            .zip(self.sigma.par_chunks_mut(w))
            .zip(self.conf.par_chunks_mut(w))
            .zip(self.status.par_chunks_mut(w))
            .zip(self.right.par_chunks_mut(w))
            .map(|((((disp, sigma), conf), status), right)| RawRow {
                disp,
                sigma,
                conf,
                status,
                right,
            })
    }
}

/// Where a sweep puts its four path costs per pixel.
enum Sink<'a> {
    /// Into a sum buffer `[y][x][d]`.
    Store(&'a mut [u16]),
    /// Added to the other sweep's sums, then winner-take-all straight away.
    Finish(&'a [u16], &'a mut Raw),
}

/// `P2` for each intensity step 0…255 (module docs).
fn p2_table(opts: &SgmOptions) -> [i16; 256] {
    let mut t = [0i16; 256];
    for (di, v) in t.iter_mut().enumerate() {
        let p2 = if opts.p2_gamma > 0.0 {
            f32::from(opts.p2) * opts.p2_gamma / (opts.p2_gamma + di as f32)
        } else {
            f32::from(opts.p2)
        };
        *v = (p2.round() as i16).max(opts.p1 as i16 + 1);
    }
    t
}

/// The four path steps of a sweep at one pixel, fused into one pass over its `n`
/// disparities: `out[k][1..=n] = L_k(p, ·)` from `prev[k][0..n + 2]` (the previous
/// pixel's values one disparity below to one above the window, sentinels where it has
/// none), and `acc = add + Σ_k L_k` (`add` only with `ADD`). Returns `min_d L_k(p, d)`.
#[inline(always)]
fn step4<const ADD: bool>(
    cost: &[u8],
    prev: [&[i16]; 4],
    prev_min: [i16; 4],
    p1: i16,
    p2: [i16; 4],
    out: [&mut [i16]; 4],
    acc: &mut [u16],
    add: &[u16],
) -> [i16; 4] {
    let n = cost.len();
    let [q0, q1, q2, q3] = prev;
    let (a0, m0, b0) = (&q0[..n], &q0[1..n + 1], &q0[2..n + 2]);
    let (a1, m1, b1) = (&q1[..n], &q1[1..n + 1], &q1[2..n + 2]);
    let (a2, m2, b2) = (&q2[..n], &q2[1..n + 1], &q2[2..n + 2]);
    let (a3, m3, b3) = (&q3[..n], &q3[1..n + 1], &q3[2..n + 2]);
    let [o0, o1, o2, o3] = out;
    let (o0, o1, o2, o3) = (
        &mut o0[1..n + 1],
        &mut o1[1..n + 1],
        &mut o2[1..n + 1],
        &mut o3[1..n + 1],
    );
    let acc = &mut acc[..n];
    let add = &add[..if ADD { n } else { 0 }];
    let base = [
        prev_min[0] + p2[0],
        prev_min[1] + p2[1],
        prev_min[2] + p2[2],
        prev_min[3] + p2[3],
    ];
    let mut mn = [i16::MAX; 4];
    for i in 0..n {
        let c = i16::from(cost[i]);
        let l0 = c + m0[i].min(a0[i].min(b0[i]) + p1).min(base[0]) - prev_min[0];
        let l1 = c + m1[i].min(a1[i].min(b1[i]) + p1).min(base[1]) - prev_min[1];
        let l2 = c + m2[i].min(a2[i].min(b2[i]) + p1).min(base[2]) - prev_min[2];
        let l3 = c + m3[i].min(a3[i].min(b3[i]) + p1).min(base[3]) - prev_min[3];
        o0[i] = l0;
        o1[i] = l1;
        o2[i] = l2;
        o3[i] = l3;
        mn[0] = mn[0].min(l0);
        mn[1] = mn[1].min(l1);
        mn[2] = mn[2].min(l2);
        mn[3] = mn[3].min(l3);
        let sum = (l0 + l1 + l2 + l3) as u16;
        acc[i] = if ADD { add[i] + sum } else { sum };
    }
    mn
}

/// Readies a path slot (holding window `win`) for a pixel's window `(lo, n)`: the old
/// window's values back to [`BIG`]; returns the slot's part `lo .. lo + n + 2`.
#[inline(always)]
fn open_window<'a>(
    slot: &'a mut [i16],
    win: &mut (usize, usize),
    lo: usize,
    n: usize,
) -> &'a mut [i16] {
    if *win != (lo, n) {
        slot[win.0 + 1..win.0 + win.1 + 1].fill(BIG);
        *win = (lo, n);
    }
    &mut slot[lo..lo + n + 2]
}

/// A row of path costs: `(width + 2)` slots of `dp + 2` values, indexed by disparity + 1.
/// An inside slot holds its pixel's window (`win`: first disparity, lanes) and
/// [`BIG`] everywhere else, so a neighbour with another window reads sentinels beyond
/// this one; slots 0 and `width + 1` are the "outside" neighbours, all zero (as is a
/// row built by [`PathRow::zeros`], the missing row before the first).
struct PathRow {
    l: Vec<i16>,
    min: Vec<i16>,
    win: Vec<(usize, usize)>,
}

impl PathRow {
    fn new(width: usize, dp: usize) -> Self {
        let mut l = vec![BIG; (width + 2) * (dp + 2)];
        l[..dp + 2].fill(0);
        l[(width + 1) * (dp + 2)..].fill(0);
        Self {
            l,
            min: vec![0; width + 2],
            win: vec![(0, 0); width + 2],
        }
    }

    fn zeros(width: usize, dp: usize) -> Self {
        Self {
            l: vec![0; (width + 2) * (dp + 2)],
            min: vec![0; width + 2],
            win: vec![(0, 0); width + 2],
        }
    }
}

/// One sweep over the rows computing four of the eight paths. `down`: the paths arriving
/// from the left, top-left, top and top-right, rows top to bottom, pixels left to right;
/// otherwise their opposites, rows bottom to top, pixels right to left.
#[inline(always)]
fn sweep(ctx: &Ctx<'_>, down: bool, sink: Sink<'_>, mut costs: Costs<'_>) {
    let (mut store, other, mut raw) = match sink {
        Sink::Store(s) => (Some(s), None, None),
        Sink::Finish(o, r) => (None, Some(o), Some(r)),
    };
    let (w, h, dp, p1, lay) = (ctx.w, ctx.h, ctx.dp, ctx.p1, &ctx.layout);
    let (img, p2_lut) = (ctx.img, &ctx.p2_lut);
    let s = dp + 2;
    // Previous and current rows of the vertical and both diagonal paths.
    let mut prev = [
        PathRow::new(w, dp),
        PathRow::new(w, dp),
        PathRow::new(w, dp),
    ];
    let mut cur = [
        PathRow::new(w, dp),
        PathRow::new(w, dp),
        PathRow::new(w, dp),
    ];
    let first = PathRow::zeros(w, dp);
    // The horizontal path's previous and current pixels (slot 1 of a one-pixel row).
    let mut hprev = PathRow::new(1, dp);
    let mut hcur = PathRow::new(1, dp);
    let hzero = vec![0i16; s];
    let mut cbuf = vec![0u8; dp];
    let mut total = vec![0u16; dp];
    let mut rkey = vec![u32::MAX; w];
    let xstep: isize = if down { 1 } else { -1 };
    for yi in 0..h {
        let y = if down { yi } else { h - 1 - yi };
        let py = if down { y.wrapping_sub(1) } else { y + 1 }; // previous row (if any)
        let has_prev_row = py < h;
        let rrow = &ctx.rrev[y * (w + dp)..(y + 1) * (w + dp)];
        let mut hmin = 0i16;
        if raw.is_some() {
            rkey.fill(u32::MAX);
        }
        let mut row_out = raw.as_mut().map(|r| r.row(y, w));
        for xi in 0..w {
            let x = if down { xi } else { w - 1 - xi };
            let p = y * w + x;
            let blk = lay.block(p);
            let (n, lo) = (blk.len(), usize::from(lay.lo[p]));
            let valid = lay.lim[y].min(x + 1).saturating_sub(lo);
            let cost: &[u8] = match &mut costs {
                Costs::Compute => {
                    hamming_costs(ctx.cl[p], rrow, w, x - lo, valid, &mut cbuf[..n]);
                    &cbuf[..n]
                }
                Costs::Keep(buf) => {
                    let c = &mut buf[blk.clone()];
                    hamming_costs(ctx.cl[p], rrow, w, x - lo, valid, c);
                    c
                }
                Costs::Reuse(buf) => &buf[blk.clone()],
            };
            let ip = img[p];
            let p2_at = |q: usize| p2_lut[usize::from(ip.abs_diff(img[q]))];
            // The horizontal path from x − xstep; the vertical and diagonal paths from the
            // previous row: x, x − xstep, x + xstep.
            let (hp, p2h) = if xi > 0 {
                (&hprev.l[s..2 * s], p2_at((p as isize - xstep) as usize))
            } else {
                (&hzero[..], p2_lut[0])
            };
            let mut prev_s: [&[i16]; 4] = [&hp[lo..lo + n + 2]; 4];
            let (mut prev_min, mut p2) = ([hmin; 4], [p2h; 4]);
            let pr = if has_prev_row {
                [&prev[0], &prev[1], &prev[2]]
            } else {
                [&first; 3]
            };
            for (k, off) in [0isize, -xstep, xstep].into_iter().enumerate() {
                let qx = x as isize + off; // may be −1 or w: the zero outside slots
                let slot = (qx + 1) as usize;
                let inside = qx >= 0 && (qx as usize) < w;
                prev_s[k + 1] = &pr[k].l[slot * s + lo..slot * s + lo + n + 2];
                prev_min[k + 1] = pr[k].min[slot];
                p2[k + 1] = if has_prev_row && inside {
                    p2_at(py * w + qx as usize)
                } else {
                    p2_lut[0]
                };
            }
            let [c0, c1, c2] = &mut cur;
            let sl = (x + 1) * s..(x + 2) * s;
            let out = [
                open_window(&mut hcur.l[s..2 * s], &mut hcur.win[1], lo, n),
                open_window(&mut c0.l[sl.clone()], &mut c0.win[x + 1], lo, n),
                open_window(&mut c1.l[sl.clone()], &mut c1.win[x + 1], lo, n),
                open_window(&mut c2.l[sl], &mut c2.win[x + 1], lo, n),
            ];
            let mn = if let Some(sum) = store.as_mut() {
                step4::<false>(cost, prev_s, prev_min, p1, p2, out, &mut sum[blk], &[])
            } else if let (Some(other), Some(row)) = (other, row_out.as_mut()) {
                let total = &mut total[..n];
                let mn = step4::<true>(cost, prev_s, prev_min, p1, p2, out, total, &other[blk]);
                wta_pixel(ctx, total, x, y, &mut rkey, row);
                mn
            } else {
                unreachable!("a sweep either stores or finishes")
            };
            let mh = mn[0];
            for k in 0..3 {
                cur[k].min[x + 1] = mn[k + 1];
            }
            std::mem::swap(&mut hprev, &mut hcur);
            hmin = mh;
        }
        if let Some(row) = row_out {
            finish_right(&rkey, row.right);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
}

/// The right view's winners of a row from their `(cost << 16) | d` keys, stored reversed
/// (`rkey[w − 1 − x_r]`).
fn finish_right(rkey: &[u32], right: &mut [u16]) {
    for (r, &k) in right.iter_mut().zip(rkey.iter().rev()) {
        *r = if k == u32::MAX {
            u16::MAX
        } else {
            (k & 0xFFFF) as u16
        };
    }
}

/// Winner-take-all at left pixel `x` from its aggregated costs `total` over its window
/// (module docs), and the right view's candidates `(S, d)` for pixels `x_r = x − d`, as
/// keys `(S << 16) | d` in `rkey[w − 1 − x_r]` (the smaller key wins: lowest cost, then
/// lowest disparity, whatever the visiting order; reversed so that the `d` loop runs
/// forwards and vectorises). A minimum on an edge of a window that does not reach the end
/// of the range may lie outside it: no estimate (ambiguous).
#[inline(always)]
fn wta_pixel(
    ctx: &Ctx<'_>,
    total: &[u16],
    x: usize,
    y: usize,
    rkey: &mut [u32],
    row: &mut RawRow<'_>,
) {
    let lo = usize::from(ctx.layout.lo[y * ctx.w + x]);
    let top = ctx.layout.lim[y].min(x + 1); // disparities below it have a right pixel
    let m = top.saturating_sub(lo).min(total.len());
    if m == 0 {
        row.status[x] = PixelStatus::Ambiguous;
        return;
    }
    let sp = &total[..m];
    let base = ctx.w - 1 - x + lo;
    let lo32 = lo as u32;
    let mut key = u32::MAX;
    for ((rk, &v), &d) in rkey[base..base + m].iter_mut().zip(sp).zip(&ctx.iota[..m]) {
        let k = (u32::from(v) << 16) | (d + lo32);
        key = key.min(k);
        *rk = (*rk).min(k);
    }
    let (best, bd) = ((key >> 16) as u16, (key & 0xFFFF) as usize - lo);
    let lo_s = sp[..bd.saturating_sub(1)].iter().copied().min();
    let hi_s = sp.get(bd + 2..).and_then(|t| t.iter().copied().min());
    let second = match (lo_s, hi_s) {
        (Some(a), Some(b)) => a.min(b),
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => u16::MAX,
    };
    row.conf[x] = if second == u16::MAX || second == 0 {
        0.0
    } else {
        f32::from(second - best.min(second)) / f32::from(second)
    };
    let on_cut_edge = (bd == 0 && lo > 0) || (bd + 1 == m && lo + m < top);
    if on_cut_edge
        || second != u16::MAX && f32::from(best) > (1.0 - ctx.opts.uniqueness) * f32::from(second)
    {
        row.status[x] = PixelStatus::Ambiguous;
        return;
    }
    let (mut off, mut curv) = (0.0f32, 0.0f32);
    if bd > 0 && bd + 1 < m {
        let (a, b, c) = (
            f32::from(sp[bd - 1]),
            f32::from(sp[bd]),
            f32::from(sp[bd + 1]),
        );
        curv = a + c - 2.0 * b;
        if curv > 0.0 {
            off = ((a - c) / (2.0 * curv)).clamp(-0.5, 0.5);
        }
    } else if m > 1 {
        // One-sided second difference at the ends of the range.
        let nb = if bd == 0 { sp[1] } else { sp[bd - 1] };
        curv = 2.0 * (f32::from(nb) - f32::from(best));
    }
    row.disp[x] = (lo + bd) as f32 + off;
    row.sigma[x] = (ctx.opts.sigma_scale / curv.max(1e-3))
        .sqrt()
        .max(ctx.opts.sigma_min);
}

/// Median, left–right check, speckles, holes (module docs).
fn post_process(
    raw: Raw,
    w: usize,
    h: usize,
    opts: &SgmOptions,
    searched_fraction: f64,
) -> DisparityMap {
    let Raw {
        mut disp,
        mut sigma,
        conf,
        mut status,
        right,
    } = raw;
    let n = w * h;
    if opts.median {
        disp = median3x3(&disp, w, h);
    }
    // Left–right check against the right view's integer winners.
    if opts.lr_max_diff >= 0.0 {
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if !disp[i].is_finite() {
                    continue;
                }
                let xr = x as isize - disp[i].round() as isize;
                let ok = xr >= 0
                    && right[y * w + xr as usize] != u16::MAX
                    && (f32::from(right[y * w + xr as usize]) - disp[i]).abs()
                        <= opts.lr_max_diff + 0.5;
                if !ok {
                    disp[i] = f32::NAN;
                    status[i] = PixelStatus::Occluded;
                }
            }
        }
    }
    let mut removed = Vec::new();
    remove_speckles(
        &mut disp,
        w,
        opts.speckle_size,
        opts.speckle_range,
        &mut removed,
    );
    for &i in &removed {
        status[i] = PixelStatus::Speckle;
    }
    for i in 0..n {
        if !disp[i].is_finite() {
            sigma[i] = f32::INFINITY;
            if status[i] == PixelStatus::Valid {
                status[i] = PixelStatus::Ambiguous;
            }
        }
    }
    if opts.fill_holes {
        let st = status.clone();
        for i in fill_holes(&mut disp, w, |i| st[i] == PixelStatus::Occluded) {
            status[i] = PixelStatus::Filled;
        }
    }
    let (wu, hu) = (w as u32, h as u32);
    let img = |v: Vec<f32>| Image::from_vec(wu, hu, v).expect("size checked");
    DisparityMap {
        disparity: img(disp),
        sigma: img(sigma),
        confidence: img(conf),
        status: Image::from_vec(wu, hu, status).expect("size checked"),
        searched_fraction,
        timing: SgmTiming::default(),
    }
}

/// 3 × 3 median of the finite values around each finite pixel (holes stay holes).
///
/// Inside the image, where all nine values are finite, by the sorted-columns method: each
/// column triple is sorted once (and shared by three windows); the median of the nine is
/// the median of {the largest of the three column minima, the median of the three column
/// medians, the smallest of the three column maxima}, exact and branch-free. Elsewhere the
/// finite values are sorted.
fn median3x3(d: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = d.to_vec();
    out.par_chunks_mut(w).enumerate().for_each_init(
        || (vec![0f32; w], vec![0f32; w], vec![0f32; w], vec![false; w]),
        |(lo, mi, hi, fin), (y, orow)| {
            if y == 0 || y + 1 == h || w < 3 {
                for (x, o) in orow.iter_mut().enumerate() {
                    if d[y * w + x].is_finite() {
                        *o = median_of_finite(d, w, h, x, y);
                    }
                }
                return;
            }
            let rows = (
                &d[(y - 1) * w..y * w],
                &d[y * w..(y + 1) * w],
                &d[(y + 1) * w..(y + 2) * w],
            );
            for x in 0..w {
                let (a, b, c) = (rows.0[x], rows.1[x], rows.2[x]);
                fin[x] = a.is_finite() && b.is_finite() && c.is_finite();
                let (a, b) = (fmin(a, b), fmax(a, b));
                let (b, c) = (fmin(b, c), fmax(b, c));
                let (a, b) = (fmin(a, b), fmax(a, b));
                (lo[x], mi[x], hi[x]) = (a, b, c);
            }
            for x in 0..w {
                if !rows.1[x].is_finite() {
                    continue;
                }
                orow[x] = if x > 0 && x + 1 < w && fin[x - 1] && fin[x] && fin[x + 1] {
                    let l = fmax(fmax(lo[x - 1], lo[x]), lo[x + 1]);
                    let u = fmin(fmin(hi[x - 1], hi[x]), hi[x + 1]);
                    let m = median3(mi[x - 1], mi[x], mi[x + 1]);
                    median3(l, m, u)
                } else {
                    median_of_finite(d, w, h, x, y)
                };
            }
        },
    );
    out
}

/// `min` of two finite values, as one instruction.
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// `max` of two finite values, as one instruction.
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// Median of three finite values.
#[inline(always)]
fn median3(a: f32, b: f32, c: f32) -> f32 {
    fmax(fmin(a, b), fmin(fmax(a, b), c))
}

/// Median of the finite values of the 3 × 3 window at `(x, y)` (clipped at the borders;
/// the upper median of an even count). [`median3x3`] calls it only where fewer than nine
/// are there.
fn median_of_finite(d: &[f32], w: usize, h: usize, x: usize, y: usize) -> f32 {
    let mut v = [0f32; 9];
    let mut k = 0;
    for yy in y.saturating_sub(1)..(y + 2).min(h) {
        for xx in x.saturating_sub(1)..(x + 2).min(w) {
            let q = d[yy * w + xx];
            if q.is_finite() {
                v[k] = q;
                k += 1;
            }
        }
    }
    let s = &mut v[..k];
    s.sort_unstable_by(f32::total_cmp);
    s[k / 2]
}

// Path costs stay below the sentinels and four of them fit in an i16.
const _: () = assert!(CENSUS_MAX_COST as i16 + 2000 < BIG);

#[cfg(test)]
mod tests {
    use super::*;

    /// Median of 9 finite values by the 19-exchange network of Paeth (Graphics Gems, 1990): a
    /// second reference for the full windows of [`median3x3`].
    fn median9(mut p: [f32; 9]) -> f32 {
        let mut s = |a: usize, b: usize| {
            let (x, y) = (p[a], p[b]);
            p[a] = x.min(y);
            p[b] = x.max(y);
        };
        for (a, b) in [
            (1, 2),
            (4, 5),
            (7, 8),
            (0, 1),
            (3, 4),
            (6, 7),
            (1, 2),
            (4, 5),
            (7, 8),
            (0, 3),
            (5, 8),
            (4, 7),
            (3, 6),
            (1, 4),
            (2, 5),
            (4, 7),
            (4, 2),
            (6, 4),
            (4, 2),
        ] {
            s(a, b);
        }
        p[4]
    }

    use crate::synthetic::Texture;

    /// A rectified pair of `w × h` whose true disparity at left pixel `(x, y)` is `d(x, y)`.
    fn pair(w: u32, h: u32, seed: u64, d: impl Fn(f64, f64) -> f64) -> (GrayF32, GrayF32) {
        let t = Texture::new(seed);
        let left = t.render(w, h);
        // Right pixel (x, y) shows the surface point whose left pixel is x + d there;
        // solve x_l − d(x_l) = x by fixed-point iteration (smooth d).
        let right = t.render_warped(w, h, |x, y| {
            let mut xl = x;
            for _ in 0..20 {
                xl = x + d(xl, y);
            }
            (xl, y)
        });
        (left, right)
    }

    fn opts(nd: usize) -> SgmOptions {
        SgmOptions {
            max_disparity: nd,
            ..SgmOptions::default()
        }
    }

    #[test]
    fn constant_subpixel_disparity_is_recovered() {
        let (l, r) = pair(96, 64, 3, |_, _| 5.3);
        let m = sgm(&l, &r, &opts(16)).unwrap();
        let mut errs = Vec::new();
        for y in 4..60 {
            for x in 12..90 {
                let i = y * 96 + x;
                if m.status.data()[i] == PixelStatus::Valid {
                    errs.push((m.disparity.data()[i] - 5.3).abs());
                    assert!(m.sigma.data()[i].is_finite() && m.sigma.data()[i] > 0.0);
                }
            }
        }
        assert!(errs.len() > 56 * 78 * 9 / 10, "valid {}", errs.len());
        errs.sort_by(f32::total_cmp);
        let med = errs[errs.len() / 2];
        let p95 = errs[errs.len() * 95 / 100];
        // Census + parabola "pixel-locks" (Shimizu & Okutomi 2005) on this smooth texture:
        // about 0.2 px at a half-way disparity, far less at an integer one (below).
        assert!(med < 0.25 && p95 < 0.5, "median {med} p95 {p95}");
        assert!(m.density() > 0.99);
        let (l, r) = pair(96, 64, 4, |_, _| 7.0);
        let m = sgm(&l, &r, &opts(16)).unwrap();
        let mut e: Vec<f32> = m.disparity.data()[20 * 96..44 * 96]
            .iter()
            .map(|d| (d - 7.0).abs())
            .collect();
        e.sort_by(f32::total_cmp);
        assert!(
            e[e.len() / 2] < 0.05 && e[e.len() * 9 / 10] < 0.2,
            "{}",
            e[e.len() / 2]
        );
    }

    #[test]
    fn a_foreground_box_is_separated_and_its_occlusion_filled_with_background() {
        // Background at d = 4, a box at d = 12 over x ∈ [40, 70), y ∈ [20, 44).
        let inside = |x: f64, y: f64| (40.0..70.0).contains(&x) && (20.0..44.0).contains(&y);
        let t = Texture::new(11);
        let t2 = Texture::new(12);
        let val = |x: f64, y: f64| {
            if inside(x, y) {
                t2.value(x, y)
            } else {
                t.value(x, y)
            }
        };
        let left = Image::from_fn(112, 64, |x, y| val(f64::from(x), f64::from(y)) as f32).unwrap();
        // Right pixel: the box if its left pixel x + 12 is in the box, else background at x + 4.
        let right = Image::from_fn(112, 64, |x, y| {
            let (x, y) = (f64::from(x), f64::from(y));
            if inside(x + 12.0, y) {
                t2.value(x + 12.0, y) as f32
            } else {
                t.value(x + 4.0, y) as f32
            }
        })
        .unwrap();
        let m = sgm(&left, &right, &opts(32)).unwrap();
        let d = |x: usize, y: usize| m.disparity.data()[y * 112 + x];
        let st = |x: usize, y: usize| m.status.data()[y * 112 + x];
        let mut bad = 0;
        let mut n = 0;
        for y in 24..40 {
            for x in 44..66 {
                n += 1;
                bad += usize::from((d(x, y) - 12.0).abs() > 1.0);
            }
            for x in 76..108 {
                n += 1;
                bad += usize::from((d(x, y) - 4.0).abs() > 1.0);
            }
        }
        assert!(bad * 50 < n, "{bad} of {n} bad");
        // Left of the box, 8 background columns are hidden in the right image: occluded,
        // then filled with the background disparity.
        let occ: Vec<_> = (24..40)
            .flat_map(|y| (33..39).map(move |x| (x, y)))
            .filter(|&(x, y)| st(x, y) == PixelStatus::Filled)
            .collect();
        assert!(occ.len() > 40, "filled {}", occ.len());
        // Filled from the background side, never from the box (the background estimates
        // next to an occlusion are themselves off by up to ~3 px: the census window
        // straddles the occluding edge).
        let mut v: Vec<f32> = occ.iter().map(|&(x, y)| d(x, y)).collect();
        v.sort_by(f32::total_cmp);
        assert!(v.iter().all(|&d| d < 8.0), "{v:?}");
        assert!((v[v.len() / 2] - 4.0).abs() < 1.0, "{v:?}");
        assert!(
            occ.iter()
                .all(|&(x, y)| m.sigma.data()[y * 112 + x].is_infinite())
        );
        // Without filling they stay holes.
        let sparse = sgm(
            &left,
            &right,
            &SgmOptions {
                fill_holes: false,
                ..opts(32)
            },
        )
        .unwrap();
        assert!(
            occ.iter()
                .all(|&(x, y)| !sparse.disparity.data()[y * 112 + x].is_finite())
        );
    }

    #[test]
    fn one_and_two_threads_agree_bit_for_bit() {
        let (l, r) = pair(80, 48, 5, |x, _| 3.0 + x / 20.0);
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| sgm(&l, &r, &opts(16)).unwrap())
        };
        let (a, b) = (run(1), run(2));
        let bits = |m: &DisparityMap| -> Vec<u32> {
            m.disparity.data().iter().map(|v| v.to_bits()).collect()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.status, b.status);
        // A reused matcher gives the same map again.
        let mut m = SgmMatcher::new(opts(16));
        let first = m.compute(&l, &r).unwrap();
        let again = m.compute(&l, &r).unwrap();
        assert_eq!(bits(&first), bits(&again));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let (l, r) = pair(40, 30, 1, |_, _| 2.0);
        let small = Texture::new(1).render(39, 30);
        assert!(matches!(
            sgm(&l, &small, &opts(8)),
            Err(SgmError::SizeMismatch { .. })
        ));
        let flat = Image::filled(40, 30, 0.5f32).unwrap();
        assert_eq!(
            sgm(&flat, &r, &opts(8)).unwrap_err(),
            SgmError::Textureless { which: "left" }
        );
        assert_eq!(
            sgm(&l, &flat, &opts(8)).unwrap_err(),
            SgmError::Textureless { which: "right" }
        );
        for o in [
            opts(0),
            opts(41),
            SgmOptions {
                p1: 20,
                p2: 10,
                ..opts(8)
            },
            SgmOptions {
                uniqueness: 1.5,
                ..opts(8)
            },
            SgmOptions {
                sigma_scale: f32::NAN,
                ..opts(8)
            },
        ] {
            let e = sgm(&l, &r, &o).unwrap_err();
            assert!(matches!(e, SgmError::InvalidOption { .. }), "{e}");
        }
    }

    #[test]
    fn median_network_matches_sorting() {
        let mut state = 7u64;
        for _ in 0..200 {
            let mut v = [0f32; 9];
            for x in &mut v {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                *x = (state >> 40) as f32 % 17.0;
            }
            let mut s = v;
            s.sort_by(f32::total_cmp);
            assert_eq!(median9(v), s[4]);
        }
    }

    #[test]
    fn median_filter_matches_sorting_each_window() {
        let mut state = 11u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            state >> 33
        };
        for (w, h) in [(1, 1), (2, 7), (9, 2), (17, 13)] {
            let d: Vec<f32> = (0..w * h)
                .map(|_| {
                    let r = rnd();
                    if r % 7 == 0 {
                        f32::NAN
                    } else {
                        (r % 40) as f32 * 0.25
                    }
                })
                .collect();
            let got = median3x3(&d, w, h);
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    if !d[i].is_finite() {
                        assert!(got[i].is_nan());
                        continue;
                    }
                    let mut v = Vec::new();
                    for yy in y.saturating_sub(1)..(y + 2).min(h) {
                        for xx in x.saturating_sub(1)..(x + 2).min(w) {
                            if d[yy * w + xx].is_finite() {
                                v.push(d[yy * w + xx]);
                            }
                        }
                    }
                    if let Ok(nine) = <[f32; 9]>::try_from(v.as_slice()) {
                        assert_eq!(got[i], median9(nine));
                    }
                    v.sort_by(f32::total_cmp);
                    assert_eq!(got[i], v[v.len() / 2], "({x}, {y}) of {w} x {h}");
                }
            }
        }
    }

    /// Away from the borders (4 px; 48 px on the left, beyond the search), `a` agrees with
    /// `full` to 0.25 px at 98 % of the pixels and with the truth `d` to 0.5 px at 95 %.
    fn agrees_with_full_and_truth(
        a: &DisparityMap,
        full: &DisparityMap,
        d: impl Fn(f64, f64) -> f64,
    ) {
        let (w, h) = (a.disparity.width() as usize, a.disparity.height() as usize);
        let (mut n, mut agree, mut good) = (0, 0, 0);
        for y in 4..h - 4 {
            for x in 48..w - 4 {
                let i = y * w + x;
                let (p, q) = (a.disparity.data()[i], full.disparity.data()[i]);
                n += 1;
                agree += usize::from((p - q).abs() < 0.25);
                good += usize::from((f64::from(p) - d(x as f64, y as f64)).abs() < 0.5);
            }
        }
        assert!(agree * 100 > n * 98, "agree {agree} of {n}");
        assert!(good * 100 > n * 95, "good {good} of {n}");
    }

    #[test]
    fn coarse_row_limits_shrink_the_search_and_keep_the_map() {
        // A ground-plane-like pair: the disparity grows down the image (8 px at the top, 40
        // at the bottom) and the search covers 96.
        let (w, h) = (160u32, 96u32);
        let d = |_: f64, y: f64| 8.0 + 32.0 * y / 95.0;
        let (l, r) = pair(w, h, 9, d);
        let full = sgm(&l, &r, &opts(96)).unwrap();
        let lim_opts = SgmOptions {
            coarse_row_limits: true,
            ..opts(96)
        };
        let lim = coarse_row_limits(&l, &r, &lim_opts).unwrap();
        assert_eq!(lim.len(), h as usize);
        for (y, &m) in lim.iter().enumerate() {
            // Above the true disparity, below the full range where it is small.
            assert!(m as f64 > d(0.0, y as f64) + 1.0, "row {y}: {m}");
            if y < 40 {
                assert!(m < 60, "row {y}: {m}");
            }
        }
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| sgm(&l, &r, &lim_opts).unwrap())
        };
        let (a, b) = (run(1), run(2));
        let bits = |m: &DisparityMap| -> Vec<u32> {
            m.disparity.data().iter().map(|v| v.to_bits()).collect()
        };
        assert_eq!(bits(&a), bits(&b));
        assert!(a.searched_fraction < 0.6 && full.searched_fraction == 1.0);
        // Away from the borders the limited map agrees with the full one and the truth.
        agrees_with_full_and_truth(&a, &full, d);
        // Textureless images are still reported as such.
        let flat = GrayF32::filled(w, h, 0.5).unwrap();
        assert!(matches!(
            sgm(&flat, &r, &lim_opts),
            Err(SgmError::Textureless { which: "left" })
        ));
    }

    #[test]
    fn coarse_windows_shrink_the_search_and_keep_the_map() {
        // The disparity grows from 8 px on the left to 40 px on the right of a 96-px search.
        let (w, h) = (160u32, 80u32);
        let d = |x: f64, _: f64| 8.0 + 32.0 * x / 159.0;
        let (l, r) = pair(w, h, 13, d);
        let full = sgm(&l, &r, &opts(96)).unwrap();
        let win_opts = SgmOptions {
            coarse_windows: true,
            ..opts(96)
        };
        let (lo, lanes) = coarse_windows(&l, &r, &win_opts).unwrap().unwrap();
        assert_eq!(
            (lo.len(), lanes.len()),
            ((w * h) as usize, (w * h) as usize)
        );
        let mut narrow = 0;
        for y in 8..h as usize - 8 {
            for x in 48..w as usize - 8 {
                let i = y * w as usize + x;
                let (a, n) = (f64::from(lo[i]), f64::from(lanes[i]));
                // The window holds the true disparity and is whole vectors, starting ≤ x.
                let t = d(x as f64, y as f64);
                assert!(a <= t && t < a + n, "({x}, {y}): [{a}, {}) vs {t}", a + n);
                assert!(lanes[i] % 16 == 0 && lo[i] as usize <= x);
                narrow += usize::from(lanes[i] <= 32);
            }
        }
        assert!(narrow > 0, "some windows are narrow");
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| sgm(&l, &r, &win_opts).unwrap())
        };
        let (a, b) = (run(1), run(2));
        let bits = |m: &DisparityMap| -> Vec<u32> {
            m.disparity.data().iter().map(|v| v.to_bits()).collect()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.status, b.status);
        assert!(a.searched_fraction < 0.6, "{}", a.searched_fraction);
        agrees_with_full_and_truth(&a, &full, d);
        let flat = GrayF32::filled(w, h, 0.5).unwrap();
        assert!(matches!(
            sgm(&flat, &r, &win_opts),
            Err(SgmError::Textureless { which: "left" })
        ));
    }
}
