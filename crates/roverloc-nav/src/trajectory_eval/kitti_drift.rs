//! KITTI odometry drift: mean translational (%) and rotational (deg/m) error over
//! sub-sequences of fixed lengths.
//!
//! Problem: the KITTI odometry leaderboard's numbers (Geiger et al., "Are we ready for
//! autonomous driving? The KITTI vision benchmark suite", CVPR 2012; devkit
//! `evaluate_odometry.cpp`), which evo does not compute.
//!
//! Method (the devkit's `calcSequenceErrors`, as `bench/vo/score.py` implements it):
//! `d_k` = ground-truth distance travelled to pose k; for every first frame f = 0, step,
//! 2·step, … and every length L: last = the first frame with `d_last > d_f + L` (none: the
//! segment is skipped); `E = (G_f⁻¹ G_last)⁻¹ (P_f⁻¹ P_last)` with general 4×4 inverses of the
//! matrices as read; `t_err = |t(E)| / L`, `r_err = acos(clamp((tr R(E) − 1) / 2, −1, 1)) / L`.
//! The result averages over **all** segments of all lengths (the devkit's sequence mean), and
//! per length. KITTI's lengths are 100…800 m, step 10 frames ([`KITTI_LENGTHS_M`]); for
//! sequences shorter than 100 m roverloc reports the same statistic at 10…50 m
//! ([`SHORT_LENGTHS_M`]), which is **not** comparable with the leaderboard.
//!
//! Failure modes: no segment (ground-truth path shorter than the smallest length) gives
//! `None`; a singular pose matrix (impossible for a rotation block that passed the reader's
//! check) counts as no segment.

use std::collections::BTreeMap;

use nalgebra::{Matrix4, Vector3};

use super::rpe::accumulated_distances;

/// The KITTI leaderboard's segment lengths, metres.
pub const KITTI_LENGTHS_M: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];
/// roverloc's short variant for sequences under 100 m (not leaderboard-comparable).
pub const SHORT_LENGTHS_M: [f64; 5] = [10.0, 20.0, 30.0, 40.0, 50.0];
/// The devkit's step between first frames.
pub const KITTI_STEP_FRAMES: usize = 10;

/// Drift over one set of lengths.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DriftStats {
    /// The segment lengths, metres.
    pub lengths_m: Vec<f64>,
    /// Number of segments found.
    pub segments: usize,
    /// Mean translational error, % of the segment length.
    pub t_err_pct: f64,
    /// Mean rotational error, degrees per 100 m.
    pub r_err_deg_per_100m: f64,
    /// Mean rotational error, degrees per metre.
    pub r_err_deg_per_m: f64,
    /// Per length (key: the length in metres, as text): segments and the two means.
    pub per_length: BTreeMap<String, LengthDrift>,
    /// Whether these are KITTI's lengths (100…800 m), i.e. comparable with the leaderboard.
    pub comparable_to_leaderboard: bool,
}

/// Drift at one segment length.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LengthDrift {
    /// Number of segments.
    pub n: usize,
    /// Mean translational error, %.
    pub t_err_pct: f64,
    /// Mean rotational error, degrees per 100 m.
    pub r_err_deg_per_100m: f64,
}

/// The drift of `est` against `gt` (paired poses) over `lengths_m`, first frames every `step`.
pub fn kitti_drift(
    gt: &[Matrix4<f64>],
    est: &[Matrix4<f64>],
    lengths_m: &[f64],
    step: usize,
) -> Option<DriftStats> {
    let positions: Vec<Vector3<f64>> = gt
        .iter()
        .map(|T| T.fixed_view::<3, 1>(0, 3).into_owned())
        .collect();
    let dist = accumulated_distances(&positions);
    let n = gt.len().min(est.len());
    let mut t_errs = vec![];
    let mut r_errs = vec![];
    let mut per_len: Vec<(Vec<f64>, Vec<f64>)> = vec![(vec![], vec![]); lengths_m.len()];
    for first in (0..n).step_by(step.max(1)) {
        for (k, &len) in lengths_m.iter().enumerate() {
            let limit = dist[first] + len;
            let last = dist[..n].partition_point(|&d| d <= limit);
            if last >= n {
                continue;
            }
            let (Some(gf), Some(ef)) = (gt[first].try_inverse(), est[first].try_inverse()) else {
                continue;
            };
            let dg = gf * gt[last];
            let de = ef * est[last];
            let Some(dg_inv) = dg.try_inverse() else {
                continue;
            };
            let e = dg_inv * de;
            let c = ((e[(0, 0)] + e[(1, 1)] + e[(2, 2)] - 1.0) / 2.0).clamp(-1.0, 1.0);
            let te = e.fixed_view::<3, 1>(0, 3).norm() / len;
            let re = c.acos() / len;
            t_errs.push(te);
            r_errs.push(re);
            per_len[k].0.push(te);
            per_len[k].1.push(re);
        }
    }
    if t_errs.is_empty() {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let per_length = lengths_m
        .iter()
        .zip(&per_len)
        .filter(|(_, (t, _))| !t.is_empty())
        .map(|(len, (t, r))| {
            (
                format!("{len}"),
                LengthDrift {
                    n: t.len(),
                    t_err_pct: 100.0 * mean(t),
                    r_err_deg_per_100m: mean(r).to_degrees() * 100.0,
                },
            )
        })
        .collect();
    Some(DriftStats {
        lengths_m: lengths_m.to_vec(),
        segments: t_errs.len(),
        t_err_pct: 100.0 * mean(&t_errs),
        r_err_deg_per_100m: mean(&r_errs).to_degrees() * 100.0,
        r_err_deg_per_m: mean(&r_errs).to_degrees(),
        per_length,
        comparable_to_leaderboard: lengths_m == KITTI_LENGTHS_M,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_geom::lie::{Se3, So3};

    fn straight(n: usize) -> Vec<Matrix4<f64>> {
        (0..n)
            .map(|i| Se3::new(So3::identity(), Vector3::new(i as f64, 0.0, 0.0)).matrix())
            .collect()
    }

    #[test]
    fn identity_has_zero_drift() {
        let gt = straight(90);
        let s = kitti_drift(&gt, &gt, &SHORT_LENGTHS_M, 10).unwrap();
        assert_eq!(s.t_err_pct, 0.0);
        assert_eq!(s.r_err_deg_per_100m, 0.0);
        assert!(!s.comparable_to_leaderboard);
        assert!(kitti_drift(&gt, &gt, &KITTI_LENGTHS_M, 10).is_none());
    }

    #[test]
    fn known_scale_drift() {
        // 1 m a frame, the estimate 1 % too long: last = first + L + 1 (first d > d_f + L), so
        // t_err = 1 % · (L + 1) / L exactly.
        let gt = straight(61);
        let est: Vec<_> = gt
            .iter()
            .map(|T| {
                let mut E = *T;
                E[(0, 3)] *= 1.01;
                E
            })
            .collect();
        let s = kitti_drift(&gt, &est, &SHORT_LENGTHS_M, 10).unwrap();
        let mut expect = vec![];
        let mut per = BTreeMap::new();
        for len in SHORT_LENGTHS_M {
            let firsts = (0..61)
                .step_by(10)
                .filter(|f| f + len as usize + 1 < 61)
                .count();
            per.insert(format!("{len}"), firsts);
            expect.extend(std::iter::repeat_n(0.01 * (len + 1.0) / len, firsts));
        }
        let mean = expect.iter().sum::<f64>() / expect.len() as f64;
        assert_eq!(s.segments, expect.len());
        assert!(
            (s.t_err_pct - 100.0 * mean).abs() < 1e-12,
            "{} {}",
            s.t_err_pct,
            100.0 * mean
        );
        assert_eq!(s.r_err_deg_per_100m, 0.0);
        for (k, n) in per {
            assert_eq!(s.per_length[&k].n, n);
        }
    }

    #[test]
    fn known_heading_drift() {
        // The estimate turns by ω per frame: the angle of a segment is (L + 1) ω.
        let w = 1e-4;
        let gt = straight(61);
        let est: Vec<_> = (0..61)
            .map(|i| {
                Se3::new(
                    So3::exp(&Vector3::new(0.0, 0.0, w * i as f64)),
                    Vector3::new(i as f64, 0.0, 0.0),
                )
                .matrix()
            })
            .collect();
        let s = kitti_drift(&gt, &est, &[20.0], 10).unwrap();
        assert_eq!(s.segments, 4); // first frames 0, 10, 20, 30 (last 21…51 < 61)
        let expect = (21.0 * w / 20.0).to_degrees() * 100.0;
        assert!(
            (s.r_err_deg_per_100m - expect).abs() < 1e-6 * expect,
            "{} {expect}",
            s.r_err_deg_per_100m
        );
    }
}
