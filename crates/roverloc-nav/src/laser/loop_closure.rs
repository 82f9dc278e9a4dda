//! Loop closure for the laser odometry: a pose graph over submaps with scan-to-submap
//! constraints, optimised with [`super::pose_graph`] (the graph-SLAM back end that hector
//! mapping lacks; the scheme of Cartographer, Hess et al. 2016, run once over a whole log).
//!
//! Problem: the scan-to-map odometry ([`super::scan_to_map`]) is locally accurate but drifts
//! over long loops; where the robot comes back, its scans should agree with what it mapped
//! before.
//!
//! Method (batch, after the odometry has run over the log):
//! 1. **Key scans**: a scan becomes a graph node when the odometry pose moved more than
//!    `key_distance` or turned more than `key_angle` since the last node; consecutive nodes
//!    are joined by the odometry's relative pose (σ growing with the step).
//! 2. **Submaps**: every `submap_nodes` consecutive nodes form a submap, a
//!    [`MultiResolutionGrid`] in the frame of its first node built from its scans at their
//!    odometry poses.
//! 3. **Constraints**: each node is matched ([`super::scan_matcher::match_scan`]) against the
//!    older submaps (not its own or the `skip_recent_submaps` before it) that have a node
//!    within `search_radius` of it, the nearest `max_candidates` first, starting from the
//!    relative pose the odometry gives. A match that fits (mean map residual at most
//!    `max_mean_residual`), is not degenerate (smallest Hessian eigenvalue of the position
//!    at least `min_position_information`) and corrects the odometry by less than
//!    `max_correction_m` / `max_correction_rad` becomes an edge from the submap's first
//!    node, with the matcher's covariance (scaled, floored) and a Huber kernel.
//! 4. **Optimisation**: LM on the graph, node 0 fixed; loop edges whose χ² still exceeds
//!    `outlier_chi2` afterwards are dropped and the graph optimised again.
//! 5. Every scan takes the correction of the node at or before it:
//!    `X_t' = X_k' · (X_k⁻¹ X_t)`.
//!
//! Conventions: poses are [`Pose2`] `T_map_laser` in the odometry's map frame; node 0 (the
//! first scan) keeps its pose, so the output frame is the odometry's.
//!
//! Failure modes: a log without revisits gives no loop edges and the odometry poses back
//! unchanged; scans without points become nodes but give no constraints; a wrong closure that
//! passes the tests is down-weighted by the kernel and, if still inconsistent, dropped.

use nalgebra::{Matrix2, Matrix3, Vector3};

use super::Pose2;
use super::carmen::LaserScan;
use super::occupancy_grid::{GridOptions, MultiResolutionGrid};
use super::pose_graph::{Edge, PoseGraphOptions, PoseGraphSummary, edge_error, optimize};
use super::scan_matcher::{MatcherOptions, match_scan};

/// Options of the loop closure.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopClosureOptions {
    /// A new node after this translation, m.
    pub key_distance: f64,
    /// A new node after this rotation, rad.
    pub key_angle: f64,
    /// Nodes per submap.
    pub submap_nodes: usize,
    /// The submaps' grids.
    pub grid: GridOptions,
    /// The scan-to-submap matcher.
    pub matcher: MatcherOptions,
    /// Submaps with a node within this distance of a node are its candidates, m.
    pub search_radius: f64,
    /// The node's own submap and this many before it are not candidates.
    pub skip_recent_submaps: usize,
    /// Candidates tried per node (nearest first).
    pub max_candidates: usize,
    /// Largest mean map residual of an accepted match.
    pub max_mean_residual: f64,
    /// Smallest eigenvalue of the position block of the match Hessian (Σ JᵀJ, m⁻²) of an
    /// accepted match: a corridor seen end-on constrains one direction only.
    pub min_position_information: f64,
    /// Largest correction of the odometry's relative pose by an accepted match, m.
    pub max_correction_m: f64,
    /// Largest correction of the odometry's relative heading, rad.
    pub max_correction_rad: f64,
    /// Scale on the matcher's covariance of a loop edge.
    pub closure_covariance_scale: f64,
    /// Floor of a loop edge's translational σ, m.
    pub closure_sigma_min_m: f64,
    /// Floor of a loop edge's rotational σ, rad.
    pub closure_sigma_min_rad: f64,
    /// Odometry edge: translational σ per step, m, plus this fraction of the step.
    pub odometry_sigma_m: f64,
    /// Odometry edge: translational σ per metre of the step.
    pub odometry_sigma_per_m: f64,
    /// Odometry edge: rotational σ per step, rad.
    pub odometry_sigma_rad: f64,
    /// Odometry edge: rotational σ per radian turned.
    pub odometry_sigma_per_rad: f64,
    /// Loop edges with a χ² above this after the first optimisation are dropped.
    pub outlier_chi2: f64,
    /// The optimiser.
    pub graph: PoseGraphOptions,
}

impl Default for LoopClosureOptions {
    fn default() -> Self {
        Self {
            key_distance: 0.2,
            key_angle: 0.2,
            submap_nodes: 25,
            grid: GridOptions::default(),
            matcher: MatcherOptions::default(),
            search_radius: 3.0,
            skip_recent_submaps: 1,
            max_candidates: 4,
            max_mean_residual: 0.3,
            min_position_information: 50.0,
            max_correction_m: 1.0,
            max_correction_rad: 0.3,
            closure_covariance_scale: 1.0,
            closure_sigma_min_m: 0.01,
            closure_sigma_min_rad: 0.2f64.to_radians(),
            odometry_sigma_m: 0.005,
            odometry_sigma_per_m: 0.02,
            odometry_sigma_rad: 0.1f64.to_radians(),
            odometry_sigma_per_rad: 0.01,
            outlier_chi2: 50.0,
            graph: PoseGraphOptions::default(),
        }
    }
}

/// Counters and costs of a loop-closure run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LoopClosureStats {
    /// Graph nodes (key scans).
    pub nodes: usize,
    /// Submaps.
    pub submaps: usize,
    /// Scan-to-submap matches tried.
    pub candidates: usize,
    /// Matches that passed the tests.
    pub accepted: usize,
    /// Loop edges dropped as outliers after the first optimisation.
    pub dropped: usize,
    /// Robust graph cost before optimisation.
    pub initial_cost: f64,
    /// Robust graph cost after.
    pub final_cost: f64,
    /// LM iterations over both rounds.
    pub iterations: usize,
}

/// Indices of the key scans among `poses`: the first, then every scan that moved or turned
/// enough since the last key scan.
pub fn key_scans(poses: &[Pose2], key_distance: f64, key_angle: f64) -> Vec<usize> {
    let mut keys = Vec::new();
    let mut last: Option<Pose2> = None;
    for (t, p) in poses.iter().enumerate() {
        let take = match last {
            None => true,
            Some(l) => {
                let d = l.between(p);
                d.x.hypot(d.y) > key_distance || d.theta.abs() > key_angle
            }
        };
        if take {
            keys.push(t);
            last = Some(*p);
        }
    }
    keys
}

fn diagonal_information(sigma_t: f64, sigma_r: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_r * sigma_r),
    ))
}

/// The information of a match with covariance `c` (over the pose in the submap frame, which
/// is the error frame of an edge from the submap's node up to a rotation the floors ignore).
fn closure_information(c: &Matrix3<f64>, o: &LoopClosureOptions) -> Option<Matrix3<f64>> {
    let mut c = c * o.closure_covariance_scale;
    let (fm, fr) = (
        o.closure_sigma_min_m.powi(2),
        o.closure_sigma_min_rad.powi(2),
    );
    c[(0, 0)] += fm;
    c[(1, 1)] += fm;
    c[(2, 2)] += fr;
    c.try_inverse().filter(|i| i.iter().all(|v| v.is_finite()))
}

/// The corrected poses and the graph's nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopClosureResult {
    /// Corrected `T_map_laser` of every scan.
    pub poses: Vec<Pose2>,
    /// Scan indices of the graph nodes (key scans).
    pub keys: Vec<usize>,
    /// What was done.
    pub stats: LoopClosureStats,
}

/// A map (all levels of `grid`) from the key scans `keys` of `scans` at `poses` (e.g. the
/// corrected ones), in the map frame.
pub fn map_from_scans(
    scans: &[LaserScan],
    poses: &[Pose2],
    keys: &[usize],
    grid: &GridOptions,
    min_range: f64,
    max_range: f64,
) -> MultiResolutionGrid {
    let centre = keys
        .first()
        .map_or([0.0, 0.0], |&k| [poses[k].x, poses[k].y]);
    let mut map = MultiResolutionGrid::new(grid.clone(), centre);
    for &k in keys {
        let p = poses[k];
        let world: Vec<[f64; 2]> = scans[k]
            .points(min_range, max_range)
            .iter()
            .map(|q| p.transform(*q))
            .collect();
        map.update([p.x, p.y], &world);
    }
    map
}

struct Submap {
    /// Node indices `[first, end)`.
    first: usize,
    end: usize,
    grid: MultiResolutionGrid,
}

/// Corrects the odometry poses `poses` (`T_map_laser` of each of `scans`, same length) by
/// loop closure (ranges outside `(min_range, max_range)` unused).
pub fn close_loops(
    scans: &[LaserScan],
    poses: &[Pose2],
    min_range: f64,
    max_range: f64,
    o: &LoopClosureOptions,
) -> LoopClosureResult {
    let n = poses.len().min(scans.len());
    let mut stats = LoopClosureStats::default();
    if n == 0 {
        return LoopClosureResult {
            poses: Vec::new(),
            keys: Vec::new(),
            stats,
        };
    }
    let keys = key_scans(&poses[..n], o.key_distance, o.key_angle);
    let points: Vec<Vec<[f64; 2]>> = keys
        .iter()
        .map(|&t| scans[t].points(min_range, max_range))
        .collect();
    let nodes: Vec<Pose2> = keys.iter().map(|&t| poses[t]).collect();
    stats.nodes = nodes.len();

    // Odometry edges.
    let mut edges: Vec<Edge> = nodes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let z = w[0].between(&w[1]);
            let st = o.odometry_sigma_m + o.odometry_sigma_per_m * z.x.hypot(z.y);
            let sr = o.odometry_sigma_rad + o.odometry_sigma_per_rad * z.theta.abs();
            Edge {
                i: k,
                j: k + 1,
                z,
                information: diagonal_information(st, sr),
                robust: false,
            }
        })
        .collect();

    // Submaps in the frame of their first node.
    let per = o.submap_nodes.max(1);
    let submaps: Vec<Submap> = (0..nodes.len().div_ceil(per))
        .map(|s| {
            let (first, end) = (s * per, ((s + 1) * per).min(nodes.len()));
            let origin_inv = nodes[first].inverse();
            let mut grid = MultiResolutionGrid::new(o.grid.clone(), [0.0, 0.0]);
            for k in first..end {
                let t = origin_inv.compose(&nodes[k]);
                let world: Vec<[f64; 2]> = points[k].iter().map(|p| t.transform(*p)).collect();
                grid.update([t.x, t.y], &world);
            }
            Submap { first, end, grid }
        })
        .collect();
    stats.submaps = submaps.len();

    // Scan-to-submap constraints.
    let r2 = o.search_radius * o.search_radius;
    let loop_start = edges.len();
    for (k, node) in nodes.iter().enumerate() {
        let own = k / per;
        let Some(last_candidate) = own.checked_sub(o.skip_recent_submaps + 1) else {
            continue;
        };
        let mut candidates: Vec<(f64, usize)> = submaps[..=last_candidate]
            .iter()
            .enumerate()
            .filter_map(|(s, sm)| {
                let d2 = nodes[sm.first..sm.end]
                    .iter()
                    .map(|q| (q.x - node.x).powi(2) + (q.y - node.y).powi(2))
                    .fold(f64::INFINITY, f64::min);
                (d2 <= r2).then_some((d2, s))
            })
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, s) in candidates.iter().take(o.max_candidates) {
            let sm = &submaps[s];
            let init = nodes[sm.first].between(node);
            stats.candidates += 1;
            let Some(m) = match_scan(&sm.grid, &points[k], init, &o.matcher) else {
                continue;
            };
            let corr = init.between(&m.T_map_laser);
            let hp = Matrix2::new(
                m.hessian[(0, 0)],
                m.hessian[(0, 1)],
                m.hessian[(1, 0)],
                m.hessian[(1, 1)],
            );
            let min_eig = hp.symmetric_eigenvalues().min();
            let ok = m.mean_residual <= o.max_mean_residual
                && min_eig >= o.min_position_information
                && corr.x.hypot(corr.y) <= o.max_correction_m
                && corr.theta.abs() <= o.max_correction_rad;
            if !ok {
                continue;
            }
            // The edge error is expressed in the frame of Z; rotate the match covariance
            // (over x, y of the pose in the submap frame) into it.
            let (sz, cz) = m.T_map_laser.theta.sin_cos();
            let r = Matrix3::new(cz, sz, 0.0, -sz, cz, 0.0, 0.0, 0.0, 1.0);
            let Some(information) = closure_information(&(r * m.covariance * r.transpose()), o)
            else {
                continue;
            };
            stats.accepted += 1;
            edges.push(Edge {
                i: sm.first,
                j: k,
                z: m.T_map_laser,
                information,
                robust: true,
            });
        }
    }

    let mut optimized = nodes.clone();
    if edges.len() > loop_start {
        let run = |poses: &mut Vec<Pose2>, edges: &[Edge]| -> Option<PoseGraphSummary> {
            optimize(poses, edges, &o.graph).ok()
        };
        if let Some(s1) = run(&mut optimized, &edges) {
            stats.initial_cost = s1.initial_cost;
            stats.final_cost = s1.final_cost;
            stats.iterations = s1.iterations;
            let before = edges.len();
            let mut k = 0;
            edges.retain(|e| {
                k += 1;
                if k <= loop_start {
                    return true;
                }
                let (r, _, _) = edge_error(e, &optimized[e.i], &optimized[e.j]);
                (r.transpose() * e.information * r)[0] <= o.outlier_chi2
            });
            stats.dropped = before - edges.len();
            if stats.dropped > 0 {
                let mut again = nodes.clone();
                if let Some(s2) = run(&mut again, &edges) {
                    optimized = again;
                    stats.final_cost = s2.final_cost;
                    stats.iterations += s2.iterations;
                }
            }
        }
    }

    // Every scan follows the node at or before it.
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    for t in 0..n {
        while k + 1 < keys.len() && keys[k + 1] <= t {
            k += 1;
        }
        out.push(optimized[k].compose(&nodes[k].between(&poses[t])));
    }
    LoopClosureResult {
        poses: out,
        keys,
        stats,
    }
}

#[cfg(test)]
mod tests {
    use super::super::simulate::{Room, flaser_scan};
    use super::*;

    fn scan(room: &Room, truth: &Pose2, k: usize) -> LaserScan {
        flaser_scan(room, truth, truth, 361, k as f64, k + 1)
    }

    /// Two laps around the room with odometry poses that drift in heading: the second lap's
    /// scans match the first lap's submaps and the graph pulls the drift out.
    #[test]
    fn two_laps_with_drift_are_pulled_back_onto_the_first() {
        let room = Room::l_shaped_with_pillars();
        let lap: Vec<Pose2> = (0..60)
            .map(|k| {
                let a = k as f64 / 60.0 * std::f64::consts::TAU;
                Pose2::new(
                    2.0 + 1.5 * a.cos(),
                    0.5 + 0.8 * a.sin(),
                    a + std::f64::consts::FRAC_PI_2,
                )
            })
            .collect();
        let truth: Vec<Pose2> = lap.iter().chain(lap.iter()).copied().collect();
        let scans: Vec<LaserScan> = truth
            .iter()
            .enumerate()
            .map(|(k, p)| scan(&room, p, k))
            .collect();
        // Odometry: the true increments with a heading bias.
        let mut odo = vec![truth[0]];
        for k in 1..truth.len() {
            let d = truth[k - 1].between(&truth[k]);
            odo.push(odo[k - 1].compose(&Pose2::new(d.x, d.y, d.theta + 0.002)));
        }
        let err = |p: &[Pose2]| {
            p.iter()
                .zip(&truth)
                .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y))
                .fold(0.0, f64::max)
        };
        let opts = LoopClosureOptions {
            submap_nodes: 10,
            key_distance: 0.0,
            key_angle: 0.0,
            ..Default::default()
        };
        let LoopClosureResult {
            poses: fixed,
            stats,
            ..
        } = close_loops(&scans, &odo, 0.1, 50.0, &opts);
        assert!(stats.accepted > 20, "{stats:?}");
        assert!(stats.final_cost < stats.initial_cost, "{stats:?}");
        let (before, after) = (err(&odo), err(&fixed));
        assert!(before > 0.3, "{before}");
        assert!(after < 0.3 * before, "{before} → {after} ({stats:?})");
        assert_eq!(fixed[0], odo[0]);
    }

    #[test]
    fn no_revisit_and_no_scans_leave_the_poses_alone() {
        let room = Room::l_shaped_with_pillars();
        let truth: Vec<Pose2> = (0..30)
            .map(|k| Pose2::new(-1.0 + 0.1 * k as f64, -0.5, 0.0))
            .collect();
        let scans: Vec<LaserScan> = truth
            .iter()
            .enumerate()
            .map(|(k, p)| scan(&room, p, k))
            .collect();
        let r = close_loops(&scans, &truth, 0.1, 50.0, &LoopClosureOptions::default());
        assert_eq!(r.stats.accepted, 0);
        assert!(r.stats.nodes > 10 && r.keys.len() == r.stats.nodes);
        for (a, b) in r.poses.iter().zip(&truth) {
            assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12);
        }
        let r = close_loops(&[], &[], 0.1, 50.0, &LoopClosureOptions::default());
        assert!(r.poses.is_empty() && r.stats.nodes == 0);
    }

    #[test]
    fn key_scans_follow_motion() {
        let poses: Vec<Pose2> = (0..11)
            .map(|k| Pose2::new(0.05 * k as f64, 0.0, 0.0))
            .collect();
        assert_eq!(key_scans(&poses, 0.12, 1.0), vec![0, 3, 6, 9]);
        let turn: Vec<Pose2> = (0..4)
            .map(|k| Pose2::new(0.0, 0.0, 0.3 * k as f64))
            .collect();
        assert_eq!(key_scans(&turn, 1.0, 0.2), vec![0, 1, 2, 3]);
    }
}
