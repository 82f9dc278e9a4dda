//! Relative pose error (RPE) at a travelled-distance delta — evo's RPE with `delta_unit`
//! metres, all pairs.
//!
//! Problem: the drift of an odometry over a given distance, independent of the world frame.
//!
//! Method (Sturm et al., "A benchmark for the evaluation of RGB-D SLAM systems", IROS 2012,
//! eq. 1; pair selection and numerics as evo's `metrics.RPE(delta, Unit.meters,
//! rel_delta_tol, all_pairs=True)`):
//! 1. Pairs from the **estimate's** path (evo's default `pairs_from_reference=False`): with
//!    `d_k` the distance travelled up to pose k, every start i takes the `j > i` whose
//!    `d_j − d_i` is nearest to δ (the first on a tie) and keeps the pair if
//!    `|d_j − d_i − δ| ≤ tol · δ`. The distances are monotone, so the nearest is found by
//!    binary search (equal to evo's full scan, tested).
//! 2. `E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)` with Q the ground truth, P the estimate and the
//!    rigid inverse `[Rᵀ, −Rᵀ t]` on the matrices as read.
//! 3. Translation error `|t(E_ij)|`; rotation error the angle of `R(E_ij)` as scipy's
//!    `Rotation.from_matrix(...).magnitude()` computes it ([`rotation_angle`]).
//!
//! Failure modes: no pair within the tolerance gives `None` (the caller reports the delta as
//! skipped, as `bench/vo/score.py` does).

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::ate::ErrorStats;

/// RPE at one delta.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RpeStats {
    /// The delta, metres.
    pub delta_m: f64,
    /// Number of pose pairs.
    pub pairs: usize,
    /// Translation error statistics, metres.
    pub trans_m: ErrorStats,
    /// Translation RMSE in % of the delta.
    pub trans_rmse_pct_of_delta: f64,
    /// Rotation error statistics, degrees.
    pub rot_deg: ErrorStats,
}

/// Accumulated path distances `d_k` (evo's `geometry.accumulated_distances`).
pub fn accumulated_distances(positions: &[Vector3<f64>]) -> Vec<f64> {
    let mut d = Vec::with_capacity(positions.len());
    let mut acc = 0.0;
    d.push(0.0);
    for w in positions.windows(2) {
        acc += (w[0] - w[1]).norm();
        d.push(acc);
    }
    d.truncate(positions.len());
    d
}

/// Pose pairs `(i, j)` about `delta` metres of path apart (step 1 of the module doc).
pub fn pairs_by_path(positions: &[Vector3<f64>], delta: f64, tol: f64) -> Vec<(usize, usize)> {
    let d = accumulated_distances(positions);
    let n = d.len();
    let mut pairs = vec![];
    for i in 0..n.saturating_sub(1) {
        // g(j) = (d_j − d_i) − δ, monotone in j (rounding keeps the order).
        let g = |j: usize| (d[j] - d[i]) - delta;
        let rest = &d[i + 1..];
        let p = i + 1 + rest.partition_point(|&dj| (dj - d[i]) - delta < 0.0);
        let best = if p == n {
            // The last run of equal values below δ: its first index.
            first_equal(&d, i, n - 1, delta)
        } else if p > i + 1 && g(p - 1).abs() <= g(p).abs() {
            first_equal(&d, i, p - 1, delta)
        } else {
            p
        };
        if g(best).abs() <= tol {
            pairs.push((i, best));
        }
    }
    pairs
}

/// The first index j in `(i, k]` whose `(d_j − d_i) − δ` equals (as computed) that of k.
fn first_equal(d: &[f64], i: usize, k: usize, delta: f64) -> usize {
    let v = (d[k] - d[i]) - delta;
    i + 1 + d[i + 1..=k].partition_point(|&dj| (dj - d[i]) - delta < v)
}

/// `[Rᵀ, −Rᵀ t]` of a 4×4 rigid matrix (evo's `se3_inverse`).
pub fn rigid_inverse(T: &Matrix4<f64>) -> Matrix4<f64> {
    let r_t: Matrix3<f64> = T.fixed_view::<3, 3>(0, 0).transpose();
    let t: Vector3<f64> = T.fixed_view::<3, 1>(0, 3).into_owned();
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_t);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-(r_t * t)));
    out
}

/// Rotation angle (radians, in [0, π]) of a near-rotation matrix, as scipy's
/// `Rotation.from_matrix(m).magnitude()`: if `m mᵀ` is not the identity to `1e-12 + 1e-5·|I|`
/// per entry, `m` is replaced by its nearest rotation `U Vᵀ` (SVD); then the quaternion by
/// Shepperd's largest-pivot rule, normalised, and `θ = 2 atan2(|v|, |w|)`.
pub fn rotation_angle(m: &Matrix3<f64>) -> f64 {
    let g = m * m.transpose();
    let orthogonal = (0..3).all(|r| {
        (0..3).all(|c| {
            let e = if r == c { 1.0 } else { 0.0 };
            (g[(r, c)] - e).abs() <= 1e-12 + 1e-5 * e
        })
    });
    let m = if orthogonal {
        *m
    } else {
        let svd = m.svd(true, true);
        match (svd.u, svd.v_t) {
            (Some(u), Some(v_t)) => u * v_t,
            _ => *m,
        }
    };
    let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let decision = [m[(0, 0)], m[(1, 1)], m[(2, 2)], tr];
    // First maximum, as numpy's argmax.
    let mut choice = 0;
    for (k, v) in decision.iter().enumerate() {
        if *v > decision[choice] {
            choice = k;
        }
    }
    // [x, y, z, w]
    let q = match choice {
        0 => [
            1.0 - tr + 2.0 * m[(0, 0)],
            m[(1, 0)] + m[(0, 1)],
            m[(2, 0)] + m[(0, 2)],
            m[(2, 1)] - m[(1, 2)],
        ],
        1 => [
            m[(1, 0)] + m[(0, 1)],
            1.0 - tr + 2.0 * m[(1, 1)],
            m[(2, 1)] + m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
        ],
        2 => [
            m[(2, 0)] + m[(0, 2)],
            m[(2, 1)] + m[(1, 2)],
            1.0 - tr + 2.0 * m[(2, 2)],
            m[(1, 0)] - m[(0, 1)],
        ],
        _ => [
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
            1.0 + tr,
        ],
    };
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let v = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() / norm;
    let w = (q[3] / norm).abs();
    2.0 * v.atan2(w)
}

/// RPE of `est` against `gt` (paired poses) at `delta_m` metres with relative tolerance
/// `rel_tol`; `None` when no pair qualifies.
pub fn rpe(
    gt: &[Matrix4<f64>],
    est: &[Matrix4<f64>],
    delta_m: f64,
    rel_tol: f64,
) -> Option<RpeStats> {
    let positions: Vec<Vector3<f64>> = est
        .iter()
        .map(|T| T.fixed_view::<3, 1>(0, 3).into_owned())
        .collect();
    let pairs = pairs_by_path(&positions, delta_m, delta_m * rel_tol);
    if pairs.is_empty() {
        return None;
    }
    let mut et = Vec::with_capacity(pairs.len());
    let mut er = Vec::with_capacity(pairs.len());
    for &(i, j) in &pairs {
        let q_rel = rigid_inverse(&gt[i]) * gt[j];
        let p_rel = rigid_inverse(&est[i]) * est[j];
        let e = rigid_inverse(&q_rel) * p_rel;
        et.push(e.fixed_view::<3, 1>(0, 3).norm());
        er.push(rotation_angle(&e.fixed_view::<3, 3>(0, 0).into_owned()).to_degrees());
    }
    let trans_m = ErrorStats::of(&et)?;
    Some(RpeStats {
        delta_m,
        pairs: pairs.len(),
        trans_rmse_pct_of_delta: 100.0 * trans_m.rmse / delta_m,
        trans_m,
        rot_deg: ErrorStats::of(&er)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use roverloc_geom::lie::{Se3, So3};

    /// evo's `filter_pairs_by_path(all_pairs=True)`, literally.
    fn pairs_brute(positions: &[Vector3<f64>], delta: f64, tol: f64) -> Vec<(usize, usize)> {
        let d = accumulated_distances(positions);
        let mut out = vec![];
        for i in 0..d.len().saturating_sub(1) {
            let mut best = i + 1;
            let mut best_v = f64::INFINITY;
            for j in i + 1..d.len() {
                let v = ((d[j] - d[i]) - delta).abs();
                if v < best_v {
                    best_v = v;
                    best = j;
                }
            }
            if best_v <= tol {
                out.push((i, best));
            }
        }
        out
    }

    #[test]
    fn binary_search_pairs_equal_the_full_scan() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for case in 0..40 {
            let n = rng.random_range(2..120);
            let mut p = Vector3::zeros();
            let positions: Vec<_> = (0..n)
                .map(|_| {
                    // Standing still now and then (equal distances), integer steps for ties.
                    let step = match rng.random_range(0..4) {
                        0 => 0.0,
                        1 => 1.0,
                        _ => rng.random_range(0.0..2.0),
                    };
                    p += Vector3::new(step, 0.0, 0.0);
                    p
                })
                .collect();
            for delta in [0.5, 1.0, 3.0, 10.0, 1000.0] {
                for tol in [0.0, 0.1 * delta, 0.5] {
                    assert_eq!(
                        pairs_by_path(&positions, delta, tol),
                        pairs_brute(&positions, delta, tol),
                        "case {case} delta {delta} tol {tol}"
                    );
                }
            }
        }
        assert!(pairs_by_path(&[], 1.0, 0.1).is_empty());
        assert!(pairs_by_path(&[Vector3::zeros()], 1.0, 0.1).is_empty());
    }

    #[test]
    fn rotation_angle_of_rotations_and_near_rotations() {
        for phi in [
            Vector3::new(1e-9, 0.0, 0.0),
            Vector3::new(0.003, -0.002, 0.001),
            Vector3::new(1.0, 2.0, -0.5),
            Vector3::new(0.0, 0.0, 3.1),
        ] {
            let r = So3::exp(&phi).matrix();
            let a = rotation_angle(&r);
            assert!(
                (a - phi.norm()).abs() < 1e-12 * phi.norm().max(1.0),
                "{phi:?} {a}"
            );
            // A non-orthonormal matrix gives the angle of its nearest rotation.
            let mut m = r;
            m[(0, 1)] += 1e-6;
            let svd = m.svd(true, true);
            let near = svd.u.unwrap() * svd.v_t.unwrap();
            assert!((rotation_angle(&m) - rotation_angle(&near)).abs() < 1e-14);
        }
        assert_eq!(rotation_angle(&Matrix3::identity()), 0.0);
    }

    #[test]
    fn identical_and_rigidly_moved_estimates_have_zero_rpe() {
        let gt: Vec<Matrix4<f64>> = (0..60)
            .map(|i| {
                let f = i as f64;
                Se3::new(
                    So3::exp(&Vector3::new(0.0, 0.0, 0.05 * f)),
                    Vector3::new(
                        10.0 * (0.05 * f).sin(),
                        10.0 * (1.0 - (0.05 * f).cos()),
                        0.0,
                    ),
                )
                .matrix()
            })
            .collect();
        let off = Se3::new(
            So3::exp(&Vector3::new(0.3, 0.1, -1.0)),
            Vector3::new(5.0, 6.0, 7.0),
        )
        .matrix();
        let moved: Vec<_> = gt.iter().map(|T| off * T).collect();
        for est in [&gt, &moved] {
            let s = rpe(&gt, est, 5.0, 0.1).unwrap();
            assert!(s.pairs > 40);
            assert!(s.trans_m.rmse < 1e-12 && s.rot_deg.rmse < 1e-9, "{s:?}");
        }
        assert!(rpe(&gt, &gt, 1000.0, 0.1).is_none());
    }

    #[test]
    fn known_heading_error() {
        // Straight drive along x, 1 m a pose; the estimate turns by ω per pose about z.
        let w = 0.001;
        let gt: Vec<Matrix4<f64>> = (0..30)
            .map(|i| Se3::new(So3::identity(), Vector3::new(i as f64, 0.0, 0.0)).matrix())
            .collect();
        let est: Vec<Matrix4<f64>> = (0..30)
            .map(|i| {
                Se3::new(
                    So3::exp(&Vector3::new(0.0, 0.0, w * i as f64)),
                    Vector3::new(i as f64, 0.0, 0.0),
                )
                .matrix()
            })
            .collect();
        // ±5 %: the start i = 20 (9 m left, within ±10 %) finds no partner.
        let s = rpe(&gt, &est, 10.0, 0.05).unwrap();
        assert_eq!(s.pairs, 20);
        assert!(
            (s.rot_deg.rmse - (10.0 * w).to_degrees()).abs() < 1e-10,
            "{s:?}"
        );
        // Translation: |R(−ωi)(10 x̂) − 10 x̂| = 2·10·sin(ωi/2), i = 0..19.
        let expect: Vec<f64> = (0..20).map(|i| 20.0 * (w * i as f64 / 2.0).sin()).collect();
        let rmse = (expect.iter().map(|e| e * e).sum::<f64>() / 20.0).sqrt();
        assert!(
            (s.trans_m.rmse - rmse).abs() < 1e-12,
            "{} {rmse}",
            s.trans_m.rmse
        );
    }
}
