//! Gauss–Newton scan-to-map matching, coarse to fine (hector mapping: Kohlbrecher et al. 2011
//! §IV-B, eqs. 5–13; `../shared/docs/ALGORITHMS.md` §4.4).
//!
//! Problem: the laser pose ξ = (p_x, p_y, ψ) in the map (`T_map_laser`) that best aligns the
//! scan endpoints `s_i` (laser frame) with the occupied cells of the map.
//!
//! Method: minimise `Σ_i [1 − M(S_i(ξ))]²` with `S_i(ξ) = R(ψ) s_i + p` and M the bilinear
//! map value ([`super::occupancy_grid`]). One Gauss–Newton step:
//!
//! ```text
//! J_i = ∇M(S_i) · ∂S_i/∂ξ,   ∂S_i/∂ξ = | 1  0  −sinψ s_ix − cosψ s_iy |
//!                                      | 0  1   cosψ s_ix − sinψ s_iy |
//! H = Σ J_iᵀ J_i,   Δξ = H⁻¹ Σ J_iᵀ [1 − M(S_i)]
//! ```
//!
//! run from the coarsest level to the finest (hector's code: 1 + 3 steps per coarse level,
//! 1 + 5 on the finest), the angular step clamped to 0.2 rad, a small Levenberg damping on H
//! so that a degenerate scan (a corridor) does not step far along its unconstrained direction.
//! A weak prior `|ξ − ξ₀|²` on the start ξ₀ (σ 0.5 m, 0.5 rad: thousands of times weaker than
//! what a scan of walls gives) is added to every step's normal equations, so that a direction
//! the scan does not constrain (a corridor's axis) stays where it started instead of sliding
//! along the weak gradients of a rasterised wall (measured 8 m in the corridor test without).
//! The result carries the finest-level Hessian H (information, 1/m² and 1/rad²) and a
//! covariance `σ̂² H⁻¹` with `σ̂² = Σ r_i² / (n − 3)`, floored (the map value residuals are
//! not Gaussian; the EKF treats this as a scale, see [`super::ekf`]).
//!
//! Conventions: poses are [`Pose2`] `T_map_laser`; the covariance is over (x, y, ψ) of that
//! pose in the map frame (not the right tangent space: the EKF works on the same parameters).
//!
//! Failure modes: fewer than [`MatcherOptions::min_points`] points, or a Hessian without a
//! usable inverse on the finest level, give `None` (the caller keeps its prediction); an empty
//! map gives zero gradients, hence an unchanged pose and a huge covariance.

use nalgebra::{Matrix3, Vector3};

use super::Pose2;
use super::occupancy_grid::{MultiResolutionGrid, OccupancyGrid};

/// Options of the matcher.
#[derive(Debug, Clone, PartialEq)]
pub struct MatcherOptions {
    /// Gauss–Newton steps on each coarser level.
    pub coarse_iterations: usize,
    /// Gauss–Newton steps on the finest level.
    pub fine_iterations: usize,
    /// Largest angular step per iteration, rad.
    pub max_angle_step: f64,
    /// Levenberg damping added to H's diagonal, relative to its trace / 3.
    pub damping: f64,
    /// Fewest points to attempt a match.
    pub min_points: usize,
    /// Floor of the residual variance σ̂² of the covariance.
    pub min_residual_variance: f64,
    /// σ of a weak prior holding the pose to the start, m (along a corridor, where the scan
    /// says nothing, it keeps the pose from sliding; ∞: none).
    pub prior_sigma_m: f64,
    /// σ of the prior on the heading, rad.
    pub prior_sigma_rad: f64,
}

impl Default for MatcherOptions {
    fn default() -> Self {
        Self {
            coarse_iterations: 8,
            fine_iterations: 12,
            max_angle_step: 0.2,
            damping: 1e-6,
            min_points: 10,
            min_residual_variance: 1e-3,
            prior_sigma_m: 0.5,
            prior_sigma_rad: 0.5,
        }
    }
}

/// The result of one match.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchResult {
    /// The estimated `T_map_laser`.
    pub T_map_laser: Pose2,
    /// Σ JᵀJ at the solution on the finest level.
    pub hessian: Matrix3<f64>,
    /// Covariance of (x, y, ψ): σ̂² H⁻¹.
    pub covariance: Matrix3<f64>,
    /// Mean of `1 − M` over the points at the solution (0: every endpoint on an occupied cell).
    pub mean_residual: f64,
    /// Points used.
    pub points: usize,
}

/// H, g = Σ Jᵀ r, Σ r² and Σ r at pose `xi` on one level.
fn normal_equations(
    grid: &OccupancyGrid,
    points: &[[f64; 2]],
    xi: &Pose2,
) -> (Matrix3<f64>, Vector3<f64>, f64, f64) {
    let (s, c) = xi.theta.sin_cos();
    let mut h = [0.0f64; 6];
    let mut g = [0.0f64; 3];
    let (mut rr, mut r_sum) = (0.0, 0.0);
    for p in points {
        let q = [c * p[0] - s * p[1] + xi.x, s * p[0] + c * p[1] + xi.y];
        let (m, grad) = grid.value_and_gradient(q);
        let r = 1.0 - m;
        let dpsi = grad[0] * (-s * p[0] - c * p[1]) + grad[1] * (c * p[0] - s * p[1]);
        let j = [grad[0], grad[1], dpsi];
        h[0] += j[0] * j[0];
        h[1] += j[0] * j[1];
        h[2] += j[0] * j[2];
        h[3] += j[1] * j[1];
        h[4] += j[1] * j[2];
        h[5] += j[2] * j[2];
        g[0] += j[0] * r;
        g[1] += j[1] * r;
        g[2] += j[2] * r;
        rr += r * r;
        r_sum += r;
    }
    let hm = Matrix3::new(h[0], h[1], h[2], h[1], h[3], h[4], h[2], h[4], h[5]);
    (hm, Vector3::new(g[0], g[1], g[2]), rr, r_sum)
}

/// One damped Gauss–Newton step; false when H is not invertible.
fn step(h: &Matrix3<f64>, g: &Vector3<f64>, xi: &mut Pose2, opts: &MatcherOptions) -> bool {
    let lambda = opts.damping * h.trace() / 3.0;
    let hd = h + Matrix3::identity() * lambda.max(1e-12);
    let Some(d) = hd.cholesky().map(|c| c.solve(g)) else {
        return false;
    };
    if !d.iter().all(|v| v.is_finite()) {
        return false;
    }
    xi.x += d[0];
    xi.y += d[1];
    xi.theta += d[2].clamp(-opts.max_angle_step, opts.max_angle_step);
    true
}

/// Matches `points_laser` (endpoints in the laser frame, m) against the map, starting at
/// `T_map_laser_init`; `None` when there are too few points or the finest Hessian is singular.
pub fn match_scan(
    map: &MultiResolutionGrid,
    points_laser: &[[f64; 2]],
    T_map_laser_init: Pose2,
    opts: &MatcherOptions,
) -> Option<MatchResult> {
    if points_laser.len() < opts.min_points.max(3) || map.levels.is_empty() {
        return None;
    }
    let mut xi = T_map_laser_init;
    let (wm, wr) = (opts.prior_sigma_m.powi(-2), opts.prior_sigma_rad.powi(-2));
    let prior = [wm, wm, wr];
    for (k, grid) in map.levels.iter().enumerate().rev() {
        let iterations = if k == 0 {
            opts.fine_iterations
        } else {
            opts.coarse_iterations
        };
        for _ in 0..iterations {
            let (mut h, mut g, _, _) = normal_equations(grid, points_laser, &xi);
            let pull = [
                T_map_laser_init.x - xi.x,
                T_map_laser_init.y - xi.y,
                super::wrap_angle(T_map_laser_init.theta - xi.theta),
            ];
            for (k, w) in prior.iter().enumerate() {
                h[(k, k)] += w;
                g[k] += w * pull[k];
            }
            if !step(&h, &g, &mut xi, opts) {
                break;
            }
        }
    }
    xi.theta = super::wrap_angle(xi.theta);
    // The finest level's pass at the solution also gives the mean residual.
    let (h, _, rr, r_sum) = normal_equations(&map.levels[0], points_laser, &xi);
    let n = points_laser.len();
    let sigma2 = (rr / (n as f64 - 3.0)).max(opts.min_residual_variance);
    let covariance = h
        .try_inverse()
        .filter(|c| c.iter().all(|v| v.is_finite()) && c[(0, 0)] > 0.0)?
        * sigma2;
    Some(MatchResult {
        T_map_laser: xi,
        hessian: h,
        covariance,
        mean_residual: r_sum / n as f64,
        points: n,
    })
}

/// Mean of `1 − M` on the finest level over `points_laser` placed at `T_map_laser`: how well
/// a pose fits the map (0: every endpoint on an occupied cell; 1: none near one; NaN for no
/// points).
pub fn mean_residual(
    map: &MultiResolutionGrid,
    points_laser: &[[f64; 2]],
    T_map_laser: &Pose2,
) -> f64 {
    let s: f64 = points_laser
        .iter()
        .map(|p| {
            1.0 - map.levels[0]
                .value_and_gradient(T_map_laser.transform(*p))
                .0
        })
        .sum();
    s / points_laser.len() as f64
}

#[cfg(test)]
mod tests {
    use super::super::occupancy_grid::GridOptions;
    use super::super::simulate::{Room, ray_cast_scan};
    use super::*;

    fn room() -> Room {
        Room::l_shaped_with_pillars()
    }

    fn map_from(room: &Room, poses: &[Pose2]) -> MultiResolutionGrid {
        let mut map = MultiResolutionGrid::new(GridOptions::default(), [0.0, 0.0]);
        for p in poses {
            let pts: Vec<[f64; 2]> = ray_cast_scan(room, p, 361, 30.0)
                .into_iter()
                .flatten()
                .map(|q| p.transform(q))
                .collect();
            map.update([p.x, p.y], &pts);
        }
        map
    }

    #[test]
    fn recovers_a_known_pose_from_an_offset_start() {
        let room = room();
        let truth = Pose2::new(2.0, 1.5, 0.3);
        let map = map_from(
            &room,
            &[Pose2::new(1.8, 1.4, 0.2), Pose2::new(2.3, 1.6, 0.4)],
        );
        let pts: Vec<[f64; 2]> = ray_cast_scan(&room, &truth, 361, 30.0)
            .into_iter()
            .flatten()
            .collect();
        for start in [
            Pose2::new(2.15, 1.4, 0.38),
            Pose2::new(1.8, 1.65, 0.2),
            Pose2::new(2.0, 1.5, 0.3),
        ] {
            let r = match_scan(&map, &pts, start, &MatcherOptions::default()).unwrap();
            let e = r.T_map_laser;
            assert!(
                (e.x - truth.x).hypot(e.y - truth.y) < 0.01,
                "start {start:?}: {e:?}"
            );
            assert!((e.theta - truth.theta).abs() < 0.2f64.to_radians(), "{e:?}");
            assert!(r.mean_residual < 0.2, "{}", r.mean_residual);
            let c = r.covariance;
            assert!(c[(0, 0)] > 0.0 && c[(0, 0)].sqrt() < 0.05 && c[(2, 2)].sqrt() < 0.02);
        }
    }

    #[test]
    fn degenerate_inputs_give_none_or_keep_the_pose() {
        let room = room();
        let map = map_from(&room, &[Pose2::new(2.0, 1.5, 0.0)]);
        let start = Pose2::new(2.0, 1.5, 0.0);
        assert!(match_scan(&map, &[], start, &MatcherOptions::default()).is_none());
        assert!(match_scan(&map, &[[1.0, 0.0]; 5], start, &MatcherOptions::default()).is_none());
        // An empty map: no gradient anywhere → no usable Hessian.
        let empty = MultiResolutionGrid::new(GridOptions::default(), [0.0, 0.0]);
        let pts: Vec<[f64; 2]> = (0..50).map(|k| [1.0, 0.02 * k as f64]).collect();
        assert!(match_scan(&empty, &pts, start, &MatcherOptions::default()).is_none());
    }

    #[test]
    fn a_corridor_is_uncertain_along_its_axis() {
        // Two long parallel walls (y = ±1): x along the corridor is unobservable.
        let room = Room::corridor(40.0, 2.03);
        let truth = Pose2::new(0.0, 0.1, 0.05);
        // The walls mapped from x = −10 … 10 m, the scan sees them out to 8 m: its endpoints
        // all lie on straight, mapped wall.
        let mapped: Vec<Pose2> = (-5..=5)
            .map(|k| Pose2::new(2.0 * k as f64, 0.1, 0.0))
            .collect();
        let map = map_from(&room, &mapped);
        let pts: Vec<[f64; 2]> = ray_cast_scan(&room, &truth, 181, 8.0)
            .into_iter()
            .flatten()
            .collect();
        let start = Pose2::new(0.05, 0.13, 0.07);
        let r = match_scan(&map, &pts, start, &MatcherOptions::default()).unwrap();
        // Across the corridor and in heading: recovered; along it: not far from the start.
        assert!(
            (r.T_map_laser.y - truth.y).abs() < 0.01,
            "{:?}",
            r.T_map_laser
        );
        assert!((r.T_map_laser.theta - truth.theta).abs() < 0.01);
        // Along it nothing pulls: the pose stays near the start, where a wheel-odometry prior
        // would hold it (the EKF weighs by this covariance).
        assert!(
            (r.T_map_laser.x - start.x).abs() < 0.5,
            "{:?}",
            r.T_map_laser
        );
        let c = r.covariance;
        // The rasterised walls still give x a little information (σ_x ≈ 6 σ_y measured).
        assert!(c[(0, 0)] > 10.0 * c[(1, 1)], "{c}");
    }
}
