//! Full search over every DEM cell × heading for feasible parking poses.
//!
//! Problem: for every cell centre O and every heading of the yaw window, predict the attitude
//! and clearance and test the limits ([`super::SiteLimits`]); report, per cell, how many
//! headings are feasible and the one with the largest attitude margin.
//!
//! Method ([`search`]): the four-corner model ([`crate::settle::four_wheel`]) evaluated with
//! the work shared across cells and headings:
//! - per **heading**, the corner offsets in grid units split into an integer cell offset and a
//!   fraction, so every cell uses the same four bilinear weights (computed once per heading),
//!   and the belly samples become integer cell offsets;
//! - per **row**, each corner's elevations for the whole row are one weighted sum of two
//!   shifted DEM rows (a contiguous, vectorisable loop), then `tan γp`, `tan γr` for the row;
//!   limits are compared on the tangents (monotone, no `atan` for rejected poses);
//! - per **search**, the slope/roughness plane fit ([`super::plane_fit`], summed-area tables)
//!   and the window-maximum raster of the clearance ([`crate::settle::clearance`]) are
//!   computed once for all headings; cells failing slope or roughness skip the heading loop;
//! - rows run in parallel (rayon); every cell's result depends only on its inputs, so the
//!   output is the same for any thread count.
//!
//! [`brute_force`] evaluates the same model pose by pose with straightforward code (direct
//! bilinear samples, direct window maxima) and must give the same bits; the tests check it.
//! The rocker-bogie model ([`Model::RockerBogie`]) is evaluated pose by pose
//! ([`crate::settle::rocker_bogie`]) — about a thousand times slower; the ranking re-checks
//! the best four-wheel sites with it instead ([`super::rank`]).
//!
//! A pose needs the corners' bilinear stencils and the belly windows inside the DEM; cells
//! closer to the edge, or whose plane-fit window leaves the DEM or holds a hole, are
//! [`CellStatus::Masked`].
//!
//! Measured (`roverloc bench predict --speed --size 1000 --repeats 3`, release, 1000 × 1000
//! cells of a simulator terrain): 9 headings 1.2–1.3 s wall / 0.60–0.65 s CPU, 360 headings
//! 15–18 s wall / 7.5–9.0 s CPU, on the shared 2-core machine at load average 9–11.
//!
//! Failure modes: [`SitesError::RoverLargerThanDem`] when no cell can hold the rover; the
//! rover geometry errors of [`crate::settle`].

use rayon::prelude::*;
use serde::Serialize;

use super::plane_fit::{PlaneFit, plane_fit};
use super::solar_wing::wing_sun_angle;
use super::{SiteLimits, SitesError};
use crate::dem::{Dem, bilinear_weights};
use crate::settle::clearance::{
    belly_rise, belly_samples, default_half_window, sincos_from_tan, window_max, window_max_raster,
};
use crate::settle::four_wheel::{corner_plan_offsets, corner_reference, corner_tangents};
use crate::settle::rocker_bogie::predict_rocker_bogie;
use crate::settle::{RoverGeometry, SettleError};

/// Which settling model the search evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// Seed 002's four corner wheels (fast, shared work).
    #[default]
    FourWheel,
    /// Rocker-bogie settling, pose by pose.
    RockerBogie,
}

/// Search options.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SearchOptions {
    /// Model.
    pub model: Model,
    /// Clearance window half width, cells (default about 8 cm).
    pub clearance_half_window: Option<usize>,
    /// Plane-fit window half size, cells (default: half the wheelbase plus a wheel radius).
    pub plane_half_window: Option<usize>,
}

/// What the search concluded about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CellStatus {
    /// Too close to the DEM edge, or the rover footprint holds a hole.
    Masked,
    /// Plane-fit slope above the limit.
    TooSteep,
    /// Plane-fit roughness above the limit.
    TooRough,
    /// No heading meets the attitude, clearance and wing limits.
    NoHeading,
    /// At least one heading is feasible.
    Feasible,
}

/// One evaluated feasible pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseEval {
    /// Index into the heading list.
    pub heading: u16,
    /// tan pitch.
    pub tan_pitch: f64,
    /// tan roll.
    pub tan_roll: f64,
    /// Reference elevation of the body (up), metres.
    pub h_ref: f64,
    /// Belly clearance, metres.
    pub clearance: f64,
    /// Wing–sun angle, radians (NaN without a sun).
    pub wing_angle: f64,
    /// Smallest distance of pitch and roll to their limits, radians.
    pub margin: f64,
}

/// The search output, one entry per DEM cell (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct SearchResult {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// The headings tried, radians.
    pub headings: Vec<f64>,
    /// Per-cell status.
    pub status: Vec<CellStatus>,
    /// Number of feasible headings per cell.
    pub feasible_headings: Vec<u16>,
    /// The feasible heading with the largest margin (first on ties) per cell.
    pub best: Vec<Option<PoseEval>>,
    /// Slope and roughness.
    pub plane: PlaneFit,
    /// The clearance window half width used, cells.
    pub clearance_half_window: usize,
}

impl SearchResult {
    /// Number of feasible cells.
    pub fn feasible_cells(&self) -> usize {
        self.status
            .iter()
            .filter(|s| **s == CellStatus::Feasible)
            .count()
    }

    /// Number of feasible (cell, heading) poses.
    pub fn feasible_poses(&self) -> u64 {
        self.feasible_headings.iter().map(|&n| n as u64).sum()
    }
}

/// Per-heading stencil (module doc).
#[derive(Debug, Clone)]
struct HeadingPlan {
    sy: f64,
    cy: f64,
    corners: [(isize, isize, [f64; 4]); 4],
    belly: Vec<(isize, isize, [f64; 2])>,
}

fn plan_headings(dem: &Dem, geom: &RoverGeometry, headings: &[f64], hw: usize) -> Vec<HeadingPlan> {
    let cell = dem.cell();
    let body = belly_samples(geom, cell, hw);
    headings
        .iter()
        .map(|&yaw| {
            let (sy, cy) = yaw.sin_cos();
            let off = corner_plan_offsets(geom, yaw);
            let corners = off.map(|o| {
                let (dr, dc) = (-o[0] / cell, o[1] / cell);
                let (fr, fc) = (dr.floor(), dc.floor());
                (fr as isize, fc as isize, bilinear_weights(dr - fr, dc - fc))
            });
            let belly = body
                .iter()
                .map(|b| {
                    let (dx, dy) = (cy * b[0] - sy * b[1], sy * b[0] + cy * b[1]);
                    (
                        (-dx / cell).round() as isize,
                        (dy / cell).round() as isize,
                        *b,
                    )
                })
                .collect();
            HeadingPlan {
                sy,
                cy,
                corners,
                belly,
            }
        })
        .collect()
}

/// `[row_lo, row_hi, col_lo, col_hi]`: cells `(r, c)` with `row_lo ≤ r ≤ rows − 1 − row_hi`
/// (and likewise columns) keep every stencil inside the DEM.
fn reach(plans: &[HeadingPlan], hw: usize) -> [isize; 4] {
    let hw = hw as isize;
    let mut m = [0isize; 4];
    for p in plans {
        for &(di, dj, _) in &p.corners {
            m = [
                m[0].max(-di),
                m[1].max(di + 1),
                m[2].max(-dj),
                m[3].max(dj + 1),
            ];
        }
        for &(bi, bj, _) in &p.belly {
            m = [
                m[0].max(hw - bi),
                m[1].max(bi + hw),
                m[2].max(hw - bj),
                m[3].max(bj + hw),
            ];
        }
    }
    m
}

struct Setup {
    plans: Vec<HeadingPlan>,
    hw: usize,
    plane: PlaneFit,
    lo_r: usize,
    hi_r: usize,
    lo_c: usize,
    hi_c: usize,
}

fn setup(
    dem: &Dem,
    geom: &RoverGeometry,
    limits: &SiteLimits,
    opts: &SearchOptions,
) -> Result<Setup, SitesError> {
    if opts.model == Model::RockerBogie && geom.wheel_centres.is_none() {
        return Err(
            SettleError::Geometry("the rocker-bogie model needs six ordered wheels").into(),
        );
    }
    let hw = opts
        .clearance_half_window
        .unwrap_or_else(|| default_half_window(dem.cell()));
    let plans = plan_headings(dem, geom, &limits.headings, hw);
    let m = reach(&plans, hw);
    let (rows, cols) = (dem.rows() as isize, dem.cols() as isize);
    let hi_r = rows - 1 - m[1];
    let hi_c = cols - 1 - m[3];
    if m[0] > hi_r || m[2] > hi_c {
        return Err(SitesError::RoverLargerThanDem {
            need_rows: (m[0] + m[1] + 1) as usize,
            need_cols: (m[2] + m[3] + 1) as usize,
            rows: dem.rows(),
            cols: dem.cols(),
        });
    }
    let half = opts.plane_half_window.unwrap_or_else(|| {
        ((geom.half_wheelbase + geom.wheel_radius) / dem.cell()).round() as usize
    });
    Ok(Setup {
        plans,
        hw,
        plane: plane_fit(dem, half),
        lo_r: m[0] as usize,
        hi_r: hi_r as usize,
        lo_c: m[2] as usize,
        hi_c: hi_c as usize,
    })
}

/// Status of a cell before the heading loop (`None`: go on with the headings).
fn cell_gate(
    s: &Setup,
    limits: &SiteLimits,
    cols: usize,
    r: usize,
    c: usize,
) -> Option<CellStatus> {
    if r < s.lo_r || r > s.hi_r || c < s.lo_c || c > s.hi_c {
        return Some(CellStatus::Masked);
    }
    let (sl, ro) = (s.plane.slope[r * cols + c], s.plane.roughness[r * cols + c]);
    if sl.is_nan() || ro.is_nan() {
        Some(CellStatus::Masked)
    } else if sl as f64 > limits.max_slope {
        Some(CellStatus::TooSteep)
    } else if ro as f64 > limits.max_roughness {
        Some(CellStatus::TooRough)
    } else {
        None
    }
}

/// The limits after the attitude passed: clearance, wing, margin (shared by search and
/// reference).
#[inline]
#[allow(clippy::too_many_arguments)]
fn finish_pose(
    limits: &SiteLimits,
    geom: &RoverGeometry,
    plan: &HeadingPlan,
    heading: usize,
    tp: f64,
    tr: f64,
    h_ref: f64,
    r: usize,
    c: usize,
    wmax: &dyn Fn(isize, isize) -> f32,
) -> Option<PoseEval> {
    let (sp, cp) = sincos_from_tan(tp);
    let (sr, cr) = sincos_from_tan(tr);
    let mut clearance = f64::INFINITY;
    for &(bi, bj, b) in &plan.belly {
        let m = wmax(r as isize + bi, c as isize + bj);
        let d = h_ref + belly_rise(b, sp, cp, sr, cr, geom.belly_height) - m as f64;
        if !(d >= limits.min_clearance) {
            return None;
        }
        clearance = clearance.min(d);
    }
    let wing_angle = match &limits.sun {
        Some((s, min)) => {
            let a = wing_sun_angle(plan.sy, plan.cy, sp, cp, sr, cr, &limits.wing_normal, s);
            if !(a >= *min) {
                return None;
            }
            a
        }
        None => f64::NAN,
    };
    let (p, rl) = (tp.atan(), tr.atan());
    let margin = (p - limits.pitch[0])
        .min(limits.pitch[1] - p)
        .min(rl - limits.roll[0])
        .min(limits.roll[1] - rl);
    Some(PoseEval {
        heading: heading as u16,
        tan_pitch: tp,
        tan_roll: tr,
        h_ref,
        clearance,
        wing_angle,
        margin,
    })
}

/// Exact clearance with early exit: `None` as soon as a sample is below the limit (or NaN).
#[inline]
#[allow(clippy::too_many_arguments)]
fn clearance_exact(
    limits: &SiteLimits,
    geom: &RoverGeometry,
    plan: &HeadingPlan,
    trig: [f64; 4],
    h_ref: f64,
    r: usize,
    c: usize,
    wmax: &dyn Fn(isize, isize) -> f32,
) -> Option<f64> {
    let [sp, cp, sr, cr] = trig;
    let mut clearance = f64::INFINITY;
    for &(bi, bj, b) in &plan.belly {
        let m = wmax(r as isize + bi, c as isize + bj);
        let d = h_ref + belly_rise(b, sp, cp, sr, cr, geom.belly_height) - m as f64;
        if !(d >= limits.min_clearance) {
            return None;
        }
        if d < clearance {
            clearance = d;
        }
    }
    Some(clearance)
}

/// [`finish_pose`] with the work cut down, same result: the clearance test first tries the
/// bound `h_ref + min(rise at the belly corners) − max(window maxima under the belly)` (≤ the
/// exact clearance: the rise is linear in the body offset and float rounding is monotone;
/// 1 nm of slack covers the rounding of the per-sample rise), and the exact clearance is
/// computed only when the bound fails or the pose becomes the cell's best.
#[inline]
#[allow(clippy::too_many_arguments)]
fn finish_pose_fast(
    limits: &SiteLimits,
    geom: &RoverGeometry,
    plan: &HeadingPlan,
    heading: usize,
    tp: f64,
    tr: f64,
    h_ref: f64,
    r: usize,
    c: usize,
    wmax: &dyn Fn(isize, isize) -> f32,
    belly_max: f32,
    best: &mut Option<PoseEval>,
    count: &mut u16,
    skip: &mut [f64; 4],
) {
    let (sp, cp) = sincos_from_tan(tp);
    let (sr, cr) = sincos_from_tan(tr);
    let trig = [sp, cp, sr, cr];
    let rise = |b: [f64; 2]| belly_rise(b, sp, cp, sr, cr, geom.belly_height);
    let [x0, x1] = geom.belly_x;
    let w = geom.belly_half_width;
    let min_rise = rise([x0, -w])
        .min(rise([x0, w]))
        .min(rise([x1, -w]))
        .min(rise([x1, w]))
        - 1e-9;
    let bound = h_ref + min_rise - belly_max as f64;
    let mut clearance = None;
    if !(bound >= limits.min_clearance) {
        match clearance_exact(limits, geom, plan, trig, h_ref, r, c, wmax) {
            Some(v) => clearance = Some(v),
            None => return,
        }
    }
    let wing_angle = match &limits.sun {
        Some((s, min)) => {
            let a = wing_sun_angle(plan.sy, plan.cy, sp, cp, sr, cr, &limits.wing_normal, s);
            if !(a >= *min) {
                return;
            }
            a
        }
        None => f64::NAN,
    };
    *count += 1;
    // A pose can beat the best margin m* only with pitch in (p0 + m*, p1 − m*) and roll in
    // (r0 + m*, r1 − m*); outside those (widened by 1 nrad against rounding) it cannot, and
    // the two `atan` are skipped.
    if tp <= skip[0] || tp >= skip[1] || tr <= skip[2] || tr >= skip[3] {
        return;
    }
    let (p, rl) = (tp.atan(), tr.atan());
    let margin = (p - limits.pitch[0])
        .min(limits.pitch[1] - p)
        .min(rl - limits.roll[0])
        .min(limits.roll[1] - rl);
    if best.is_none_or(|b| margin > b.margin) {
        let clearance = match clearance {
            Some(v) => v,
            // The bound held, so the exact clearance passes too.
            None => match clearance_exact(limits, geom, plan, trig, h_ref, r, c, wmax) {
                Some(v) => v,
                None => {
                    *count -= 1;
                    return;
                }
            },
        };
        *best = Some(PoseEval {
            heading: heading as u16,
            tan_pitch: tp,
            tan_roll: tr,
            h_ref,
            clearance,
            wing_angle,
            margin,
        });
        let m = margin - 1e-9;
        if m > 0.0 {
            *skip = [
                (limits.pitch[0] + m).tan(),
                (limits.pitch[1] - m).tan(),
                (limits.roll[0] + m).tan(),
                (limits.roll[1] - m).tan(),
            ];
        }
    }
}

/// Tangent bounds outside which a pose cannot beat a cell's best margin (none yet).
const NO_SKIP: [f64; 4] = [
    f64::NEG_INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::INFINITY,
];

#[inline]
fn attitude_ok(limits: &SiteLimits, tp: f64, tr: f64) -> bool {
    tp >= limits.tan_pitch[0]
        && tp <= limits.tan_pitch[1]
        && tr >= limits.tan_roll[0]
        && tr <= limits.tan_roll[1]
}

fn keep(best: &mut Option<PoseEval>, count: &mut u16, e: PoseEval) {
    *count += 1;
    if best.is_none_or(|b| e.margin > b.margin) {
        *best = Some(e);
    }
}

/// The full search (module doc).
///
/// # Errors
/// [`SitesError::RoverLargerThanDem`]; [`SitesError::Settle`] for a rover the model cannot use.
pub fn search(
    dem: &Dem,
    geom: &RoverGeometry,
    limits: &SiteLimits,
    opts: &SearchOptions,
) -> Result<SearchResult, SitesError> {
    let s = setup(dem, geom, limits, opts)?;
    let (rows, cols) = (dem.rows(), dem.cols());
    let wmax_raster = match opts.model {
        Model::FourWheel => window_max_raster(dem, s.hw),
        Model::RockerBogie => Vec::new(),
    };
    // The same with holes as +∞, for the clearance bound.
    let wmax_inf: Vec<f32> = wmax_raster
        .iter()
        .map(|x| if x.is_nan() { f32::INFINITY } else { *x })
        .collect();
    let e = dem.elevation();
    let n = s.hi_c + 1 - s.lo_c;
    let kp = 0.25 / geom.half_wheelbase;
    let kr = 0.25 / geom.half_track;
    let mut status = vec![CellStatus::Masked; rows * cols];
    let mut count = vec![0u16; rows * cols];
    let mut best: Vec<Option<PoseEval>> = vec![None; rows * cols];
    status
        .par_chunks_mut(cols)
        .zip(count.par_chunks_mut(cols))
        .zip(best.par_chunks_mut(cols))
        .enumerate()
        .for_each(|(r, ((st, cnt), bst))| {
            let mut open = vec![false; cols];
            for c in 0..cols {
                match cell_gate(&s, limits, cols, r, c) {
                    Some(g) => st[c] = g,
                    None => open[c] = true,
                }
            }
            if !open.iter().any(|&o| o) {
                return;
            }
            match opts.model {
                Model::FourWheel => {
                    let wmax = |i: isize, j: isize| wmax_raster[i as usize * cols + j as usize];
                    let mut h = vec![vec![0.0f64; n]; 4];
                    let mut tp = vec![0.0f64; n];
                    let mut tr = vec![0.0f64; n];
                    let mut belly_max = vec![0.0f32; n];
                    let mut skip = vec![NO_SKIP; n];
                    for (k, plan) in s.plans.iter().enumerate() {
                        for q in 0..4 {
                            let (di, dj, w) = plan.corners[q];
                            let rr = (r as isize + di) as usize;
                            let c0 = (s.lo_c as isize + dj) as usize;
                            let a0 = &e[rr * cols + c0..rr * cols + c0 + n + 1];
                            let a1 = &e[(rr + 1) * cols + c0..(rr + 1) * cols + c0 + n + 1];
                            // Same expression and order as `Dem::sample_cell_weights`.
                            let pairs = a0.windows(2).zip(a1.windows(2));
                            for (o, (p0, p1)) in h[q].iter_mut().zip(pairs) {
                                *o = w[0] * p0[0] as f64
                                    + w[1] * p1[0] as f64
                                    + w[2] * p0[1] as f64
                                    + w[3] * p1[1] as f64;
                            }
                        }
                        let (ha, hb, hc, hd) = (&h[0], &h[1], &h[2], &h[3]);
                        let quad = ha.iter().zip(hb).zip(hc.iter().zip(hd));
                        for ((p, t), ((a, b), (c, d))) in tp.iter_mut().zip(tr.iter_mut()).zip(quad)
                        {
                            *p = ((a + b) - (c + d)) * kp;
                            *t = ((a + c) - (b + d)) * kr;
                        }
                        // Largest window maximum under the belly samples, for the bound.
                        belly_max.fill(f32::NEG_INFINITY);
                        for &(bi, bj, _) in &plan.belly {
                            let rr = (r as isize + bi) as usize;
                            let c0 = (s.lo_c as isize + bj) as usize;
                            let src = &wmax_inf[rr * cols + c0..rr * cols + c0 + n];
                            // No NaN here (holes are +∞): a plain compare vectorises.
                            for (a, b) in belly_max.iter_mut().zip(src) {
                                *a = if *b > *a { *b } else { *a };
                            }
                        }
                        for i in 0..n {
                            let c = s.lo_c + i;
                            if !open[c] || !attitude_ok(limits, tp[i], tr[i]) {
                                continue;
                            }
                            let href = corner_reference([ha[i], hb[i], hc[i], hd[i]]);
                            finish_pose_fast(
                                limits,
                                geom,
                                plan,
                                k,
                                tp[i],
                                tr[i],
                                href,
                                r,
                                c,
                                &wmax,
                                belly_max[i],
                                &mut bst[c],
                                &mut cnt[c],
                                &mut skip[i],
                            );
                        }
                    }
                }
                Model::RockerBogie => {
                    for c in (0..cols).filter(|&c| open[c]) {
                        let (x, y) = dem.cell_centre(r, c);
                        for (k, &yaw) in limits.headings.iter().enumerate() {
                            if let Some(ev) = rocker_bogie_pose(dem, geom, limits, &s, k, yaw, x, y)
                            {
                                keep(&mut bst[c], &mut cnt[c], ev);
                            }
                        }
                    }
                }
            }
            for c in 0..cols {
                if open[c] {
                    st[c] = if cnt[c] > 0 {
                        CellStatus::Feasible
                    } else {
                        CellStatus::NoHeading
                    };
                }
            }
        });
    Ok(SearchResult {
        rows,
        cols,
        headings: limits.headings.clone(),
        status,
        feasible_headings: count,
        best,
        plane: s.plane,
        clearance_half_window: s.hw,
    })
}

#[allow(clippy::too_many_arguments)]
fn rocker_bogie_pose(
    dem: &Dem,
    geom: &RoverGeometry,
    limits: &SiteLimits,
    s: &Setup,
    k: usize,
    yaw: f64,
    x: f64,
    y: f64,
) -> Option<PoseEval> {
    let p = predict_rocker_bogie(dem, geom, x, y, yaw, s.hw).ok()?;
    let (tp, tr) = (p.pitch.tan(), p.roll.tan());
    if !attitude_ok(limits, tp, tr) || !(p.clearance_m >= limits.min_clearance) {
        return None;
    }
    let plan = &s.plans[k];
    let wing_angle = match &limits.sun {
        Some((sun, min)) => {
            let (sp, cp) = p.pitch.sin_cos();
            let (sr, cr) = p.roll.sin_cos();
            let a = wing_sun_angle(plan.sy, plan.cy, sp, cp, sr, cr, &limits.wing_normal, sun);
            if !(a >= *min) {
                return None;
            }
            a
        }
        None => f64::NAN,
    };
    let margin = (p.pitch - limits.pitch[0])
        .min(limits.pitch[1] - p.pitch)
        .min(p.roll - limits.roll[0])
        .min(limits.roll[1] - p.roll);
    Some(PoseEval {
        heading: k as u16,
        tan_pitch: tp,
        tan_roll: tr,
        h_ref: -(p.z_world) - geom.contact_z,
        clearance: p.clearance_m,
        wing_angle,
        margin,
    })
}

/// The brute-force reference of [`search`] for the four-wheel model: every cell, every
/// heading, each pose evaluated on its own with direct bilinear samples and direct window
/// maxima. Also returns every feasible `(cell index, pose)`.
///
/// # Errors
/// As [`search`].
pub fn brute_force(
    dem: &Dem,
    geom: &RoverGeometry,
    limits: &SiteLimits,
    opts: &SearchOptions,
) -> Result<(SearchResult, Vec<(usize, PoseEval)>), SitesError> {
    let s = setup(
        dem,
        geom,
        limits,
        &SearchOptions {
            model: Model::FourWheel,
            ..opts.clone()
        },
    )?;
    let (rows, cols) = (dem.rows(), dem.cols());
    let mut status = vec![CellStatus::Masked; rows * cols];
    let mut count = vec![0u16; rows * cols];
    let mut best: Vec<Option<PoseEval>> = vec![None; rows * cols];
    let mut all = Vec::new();
    let wmax = |i: isize, j: isize| window_max(dem, i, j, s.hw);
    for r in 0..rows {
        for c in 0..cols {
            let idx = r * cols + c;
            if let Some(g) = cell_gate(&s, limits, cols, r, c) {
                status[idx] = g;
                continue;
            }
            for (k, plan) in s.plans.iter().enumerate() {
                let mut h = [0.0; 4];
                for q in 0..4 {
                    let (di, dj, w) = plan.corners[q];
                    h[q] = dem.sample_cell_weights(
                        (r as isize + di) as usize,
                        (c as isize + dj) as usize,
                        &w,
                    );
                }
                let (tp, tr) = corner_tangents(h, geom);
                if !attitude_ok(limits, tp, tr) {
                    continue;
                }
                if let Some(ev) = finish_pose(
                    limits,
                    geom,
                    plan,
                    k,
                    tp,
                    tr,
                    corner_reference(h),
                    r,
                    c,
                    &wmax,
                ) {
                    all.push((idx, ev));
                    keep(&mut best[idx], &mut count[idx], ev);
                }
            }
            status[idx] = if count[idx] > 0 {
                CellStatus::Feasible
            } else {
                CellStatus::NoHeading
            };
        }
    }
    Ok((
        SearchResult {
            rows,
            cols,
            headings: limits.headings.clone(),
            status,
            feasible_headings: count,
            best,
            plane: s.plane,
            clearance_half_window: s.hw,
        },
        all,
    ))
}
