//! Ranking of feasible sites and the top-k list.
//!
//! Problem: of the (often many thousand) feasible cells, operations want a few good,
//! distinct parking poses: reachable at low cost, with margin to the limits and a confident
//! attitude prediction.
//!
//! Method: every feasible cell of a [`super::search::SearchResult`] is a candidate with its
//! best heading. Its score (metres; lower is better) is
//!
//! ```text
//! score = path cost + turn_cost·|Δyaw| − margin_weight·min(margin°, margin_cap°) + sigma_weight·max(σp°, σr°)
//! ```
//!
//! with the path cost from [`super::path`] (unreachable candidates are dropped), Δyaw from
//! the current heading, the attitude margin of the search and σ from the DEM σ at the four
//! corner contacts (0 without a σ raster). Candidates are taken in score order (ties by cell
//! index), skipping those closer than `min_separation_m` to a site already taken; with
//! `verify_rocker_bogie` each one is re-settled with the rocker-bogie model
//! ([`crate::settle::rocker_bogie`]) and dropped if that prediction breaks a limit. The
//! first k survivors are the sites, each with its path.
//!
//! Failure modes: [`SitesError::StartOffDem`].

use serde::Serialize;

use super::path::{CostMap, PathOptions, cost_map};
use super::search::{CellStatus, SearchResult};
use super::solar_wing::wing_sun_angle;
use super::{SiteLimits, SitesError};
use crate::dem::Dem;
use crate::settle::four_wheel::four_wheel_sigma;
use crate::settle::rocker_bogie::predict_rocker_bogie;
use crate::settle::{Prediction, RoverGeometry};

/// Ranking options.
#[derive(Debug, Clone, PartialEq)]
pub struct RankOptions {
    /// Sites to return.
    pub k: usize,
    /// Smallest distance between two returned sites, metres.
    pub min_separation_m: f64,
    /// Score bonus per degree of attitude margin, metres.
    pub margin_weight_m_per_deg: f64,
    /// Margin above this counts no more, degrees.
    pub margin_cap_deg: f64,
    /// Score penalty per degree of attitude σ, metres.
    pub sigma_weight_m_per_deg: f64,
    /// Score penalty per radian of heading change, metres.
    pub turn_cost_m_per_rad: f64,
    /// Re-check each site with the rocker-bogie model (six-wheel rovers).
    pub verify_rocker_bogie: bool,
    /// Traversability.
    pub path: PathOptions,
}

impl Default for RankOptions {
    fn default() -> Self {
        Self {
            k: 5,
            min_separation_m: 0.5,
            margin_weight_m_per_deg: 1.0,
            margin_cap_deg: 3.0,
            sigma_weight_m_per_deg: 2.0,
            turn_cost_m_per_rad: 0.5,
            verify_rocker_bogie: true,
            path: PathOptions::default(),
        }
    }
}

/// A ranked site.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Site {
    /// 1-based rank.
    pub rank: usize,
    /// DEM cell (row, column).
    pub cell: (usize, usize),
    /// World x (north), metres.
    pub x: f64,
    /// World y (east), metres.
    pub y: f64,
    /// Heading, radians.
    pub yaw: f64,
    /// Four-wheel pitch, radians.
    pub pitch: f64,
    /// Four-wheel roll, radians.
    pub roll: f64,
    /// Four-wheel belly clearance, metres.
    pub clearance_m: f64,
    /// Attitude margin to the limits, radians.
    pub margin: f64,
    /// σ of pitch, radians (DEM σ).
    pub sigma_pitch: Option<f64>,
    /// σ of roll, radians.
    pub sigma_roll: Option<f64>,
    /// Wing–sun angle, radians (NaN without a sun).
    pub wing_angle: f64,
    /// Feasible headings at this cell.
    pub feasible_headings: u16,
    /// Path cost from the start, metres of effort.
    pub path_cost_m: f64,
    /// Straight-line distance from the start, metres.
    pub distance_m: f64,
    /// Score (lower is better).
    pub score: f64,
    /// Path from the start, world `(x, y)` of the grid nodes.
    pub path: Vec<[f64; 2]>,
    /// The rocker-bogie prediction at the site (when verified).
    pub rocker_bogie: Option<Prediction>,
}

/// The ranking.
#[derive(Debug, Clone)]
pub struct Ranking {
    /// The sites, best first.
    pub sites: Vec<Site>,
    /// Feasible cells considered.
    pub candidates: usize,
    /// Feasible cells the rover cannot reach.
    pub unreachable: usize,
    /// Candidates dropped by the rocker-bogie re-check.
    pub rejected_by_rocker_bogie: usize,
    /// The path costs.
    pub cost: CostMap,
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

/// Ranks the feasible cells of `result` from the start pose `(x, y, yaw)` (module doc).
///
/// # Errors
/// [`SitesError::StartOffDem`].
pub fn rank(
    dem: &Dem,
    geom: &RoverGeometry,
    limits: &SiteLimits,
    result: &SearchResult,
    start: (f64, f64, f64),
    opts: &RankOptions,
) -> Result<Ranking, SitesError> {
    let (gr, gc) = dem.grid_coords(start.0, start.1);
    let (sr, sc) = (gr.round(), gc.round());
    if !(sr >= 0.0 && sc >= 0.0 && sr < dem.rows() as f64 && sc < dem.cols() as f64) {
        return Err(SitesError::StartOffDem {
            x: start.0,
            y: start.1,
        });
    }
    let cost = cost_map(dem, &result.plane, (sr as usize, sc as usize), &opts.path);
    let hw = result.clearance_half_window;
    let cols = dem.cols();
    let mut cands = Vec::new();
    let mut unreachable = 0;
    for (idx, st) in result.status.iter().enumerate() {
        if *st != CellStatus::Feasible {
            continue;
        }
        let Some(b) = result.best[idx] else { continue };
        let (r, c) = (idx / cols, idx % cols);
        let pc = cost.cost_at(r, c);
        if !pc.is_finite() {
            unreachable += 1;
            continue;
        }
        let yaw = result.headings[b.heading as usize];
        let (x, y) = dem.cell_centre(r, c);
        let sig = four_wheel_sigma(dem, geom, x, y, yaw, b.tan_pitch, b.tan_roll);
        let smax = sig.map_or(0.0, |(a, b)| a.max(b).to_degrees());
        let score = pc + opts.turn_cost_m_per_rad * wrap(yaw - start.2).abs()
            - opts.margin_weight_m_per_deg * b.margin.to_degrees().min(opts.margin_cap_deg)
            + opts.sigma_weight_m_per_deg * smax;
        cands.push((score, idx, sig));
    }
    let candidates = cands.len() + unreachable;
    cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut sites: Vec<Site> = Vec::new();
    let mut rejected = 0;
    for (score, idx, sig) in cands {
        if sites.len() >= opts.k {
            break;
        }
        let (r, c) = (idx / cols, idx % cols);
        let (x, y) = dem.cell_centre(r, c);
        if sites
            .iter()
            .any(|s| (s.x - x).hypot(s.y - y) < opts.min_separation_m)
        {
            continue;
        }
        let b = result.best[idx].expect("feasible cells have a best pose");
        let yaw = result.headings[b.heading as usize];
        let rb = if opts.verify_rocker_bogie && geom.wheel_centres.is_some() {
            match predict_rocker_bogie(dem, geom, x, y, yaw, hw) {
                Ok(p) if rocker_bogie_ok(limits, &p, yaw) => Some(p),
                _ => {
                    rejected += 1;
                    continue;
                }
            }
        } else {
            None
        };
        let path = cost
            .path_to(r, c, dem)
            .into_iter()
            .map(|(i, j)| {
                let (px, py) = dem.cell_centre(i, j);
                [px, py]
            })
            .collect();
        sites.push(Site {
            rank: sites.len() + 1,
            cell: (r, c),
            x,
            y,
            yaw,
            pitch: b.tan_pitch.atan(),
            roll: b.tan_roll.atan(),
            clearance_m: b.clearance,
            margin: b.margin,
            sigma_pitch: sig.map(|s| s.0),
            sigma_roll: sig.map(|s| s.1),
            wing_angle: b.wing_angle,
            feasible_headings: result.feasible_headings[idx],
            path_cost_m: cost.cost_at(r, c),
            distance_m: (x - start.0).hypot(y - start.1),
            score,
            path,
            rocker_bogie: rb,
        });
    }
    Ok(Ranking {
        sites,
        candidates,
        unreachable,
        rejected_by_rocker_bogie: rejected,
        cost,
    })
}

/// Whether a rocker-bogie prediction meets the limits.
pub fn rocker_bogie_ok(limits: &SiteLimits, p: &Prediction, yaw: f64) -> bool {
    let ok = p.pitch >= limits.pitch[0]
        && p.pitch <= limits.pitch[1]
        && p.roll >= limits.roll[0]
        && p.roll <= limits.roll[1]
        && p.clearance_m >= limits.min_clearance;
    let wing = match &limits.sun {
        Some((s, min)) => {
            let (sy, cy) = yaw.sin_cos();
            let (sp, cp) = p.pitch.sin_cos();
            let (sr, cr) = p.roll.sin_cos();
            wing_sun_angle(sy, cy, sp, cp, sr, cr, &limits.wing_normal, s) >= *min
        }
        None => true,
    };
    ok && wing
}
