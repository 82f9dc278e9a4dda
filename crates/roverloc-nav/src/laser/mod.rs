//! 2D laser odometry on CARMEN logs: scan-to-map matching against a multi-resolution
//! occupancy grid (hector mapping, Kohlbrecher et al. 2011; seed 004), fused with wheel
//! odometry in an EKF, optional loop closure on a pose graph over submaps, and the Kümmerle
//! et al. 2009 relation metric to score it.
//!
//! | module | holds | source |
//! |---|---|---|
//! | [`carmen`] | CARMEN log reader (FLASER, ROBOTLASER1, ODOM; file order; `.xz`) | CARMEN logger format |
//! | [`occupancy_grid`] | log-odds grids, several resolutions, bilinear map value + gradient | Kohlbrecher 2011 §IV-A |
//! | [`scan_matcher`] | Gauss–Newton scan-to-map matching coarse to fine, covariance from the Hessian | Kohlbrecher 2011 §IV-B |
//! | [`ekf`] | planar EKF: odometry prediction, scan-match update, Mahalanobis gating | Thrun et al., *Probabilistic Robotics* ch. 3, 5 |
//! | [`scan_to_map`] | the per-scan loop: prediction, matching, fusion, map updates | hector_mapping |
//! | [`pose_graph`] | SE(2) pose-graph LM on a sparse Cholesky, Huber on loop edges | Grisetti et al. 2010 |
//! | [`loop_closure`] | key scans, submaps, scan-to-submap constraints, graph optimisation | Hess et al. 2016 (Cartographer) |
//! | [`relation_metric`] | the relation-based error of Kümmerle et al. 2009 (= `metric.py`) | Kümmerle 2009 |
//! | [`simulate`] | rooms of wall segments and ray-cast scans (tests, benches) | — |
//!
//! Conventions: the planar frame of the log (`map`: x, y in metres, θ in radians
//! counter-clockwise, as CARMEN writes them; not the 3D NED world of the rest of roverloc);
//! poses are [`Pose2`] `T_map_laser` / `T_odom_robot`, mapping points of the second frame into
//! the first. Nothing here prints.

pub mod carmen;
pub mod ekf;
pub mod loop_closure;
pub mod occupancy_grid;
pub mod pose_graph;
pub mod relation_metric;
pub mod scan_matcher;
pub mod scan_to_map;
pub mod simulate;

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor();
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

/// A planar rigid transform `T_a_b` as (x, y, θ): `p_a = R(θ) p_b + (x, y)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x of frame b's origin in frame a, m.
    pub x: f64,
    /// y of frame b's origin in frame a, m.
    pub y: f64,
    /// Rotation angle, rad (counter-clockwise).
    pub theta: f64,
}

impl Pose2 {
    /// From components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// Maps a point of frame b into frame a.
    #[inline]
    pub fn transform(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [c * p[0] - s * p[1] + self.x, s * p[0] + c * p[1] + self.y]
    }

    /// `T_a_c = T_a_b ∘ T_b_c` (angle wrapped).
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let [x, y] = self.transform([other.x, other.y]);
        Pose2::new(x, y, wrap_angle(self.theta + other.theta))
    }

    /// `T_b_a`.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            -(c * self.x + s * self.y),
            s * self.x - c * self.y,
            wrap_angle(-self.theta),
        )
    }

    /// `self⁻¹ ∘ other`: `other` expressed in the frame of `self`.
    pub fn between(&self, other: &Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    /// From a logged pose.
    pub fn from_log(p: &carmen::LogPose) -> Pose2 {
        Pose2::new(p.x, p.y, p.theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_algebra() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(-0.3, 0.5, -2.9);
        let ab = a.compose(&b);
        let p = [0.4, 1.1];
        let q1 = ab.transform(p);
        let q2 = a.transform(b.transform(p));
        assert!((q1[0] - q2[0]).abs() < 1e-12 && (q1[1] - q2[1]).abs() < 1e-12);
        let i = a.compose(&a.inverse());
        assert!(i.x.abs() < 1e-12 && i.y.abs() < 1e-12 && i.theta.abs() < 1e-12);
        let d = a.between(&ab);
        assert!((d.x - b.x).abs() < 1e-12 && (d.y - b.y).abs() < 1e-12);
        assert!((wrap_angle(d.theta - b.theta)).abs() < 1e-12);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(wrap_angle(0.5), 0.5);
    }
}
