//! Pairing the poses of a ground-truth and an estimated trajectory.
//!
//! Problem: the metrics compare pose i of the estimate with pose i of the ground truth, so the
//! two must first be brought to the same length and order.
//!
//! Method: KITTI files (no timestamps) are paired by line and must have the same length.
//! Timestamped files (TUM, EuRoC) are associated by nearest timestamp within `max_diff`
//! seconds, exactly as evo's `sync.associate_trajectories` (nearest-time method, no offset):
//! the trajectory with fewer poses (the estimate on a tie) is walked in order; each of its
//! stamps takes the nearest stamp of the other (binary search when the other's stamps are
//! sorted, a linear scan otherwise; on an exact tie between two neighbours the earlier one)
//! if that is at most `max_diff` away. A stamp of the longer trajectory may be taken twice, as
//! in evo. Source: evo (M. Grupp, <https://github.com/MichaelGrupp/evo>), `core/sync.py`;
//! the 10 ms default is the TUM RGB-D benchmark's (Sturm et al., IROS 2012).
//!
//! Failure modes: one file timestamped and the other not, different line counts in KITTI
//! mode, no stamp within `max_diff` (typed [`EvalError`]).

use nalgebra::Matrix4;

use super::EvalError;
use crate::trajectory_io::Trajectory;

/// Ground truth and estimate with equal length, pose i of one belonging to pose i of the other.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedPoses {
    /// Ground-truth `T_world_body`, as read.
    pub gt: Vec<Matrix4<f64>>,
    /// Estimated `T_world_body`, as read.
    pub est: Vec<Matrix4<f64>>,
    /// The ground truth's timestamps of the pairs (timestamped input only).
    pub timestamps: Option<Vec<f64>>,
}

/// The indices into `stamps_1` and `stamps_2` of the matched stamps (evo's
/// `matching_time_indices` with no offset).
pub fn matching_time_indices(
    stamps_1: &[f64],
    stamps_2: &[f64],
    max_diff: f64,
) -> (Vec<usize>, Vec<usize>) {
    let mut i1 = vec![];
    let mut i2 = vec![];
    if stamps_2.is_empty() {
        return (i1, i2);
    }
    let sorted = stamps_2.windows(2).all(|w| w[1] - w[0] >= 0.0);
    if !sorted {
        tracing::warn!("timestamps are not sorted; associating by a linear scan");
        for (a, &s1) in stamps_1.iter().enumerate() {
            let mut best = 0;
            let mut best_d = f64::INFINITY;
            for (b, &s2) in stamps_2.iter().enumerate() {
                let d = (s2 - s1).abs();
                if d < best_d {
                    best_d = d;
                    best = b;
                }
            }
            if best_d <= max_diff {
                i1.push(a);
                i2.push(best);
            }
        }
        return (i1, i2);
    }
    let last = stamps_2.len() - 1;
    for (a, &s1) in stamps_1.iter().enumerate() {
        if s1 < stamps_2[0] - max_diff || s1 > stamps_2[last] + max_diff {
            continue;
        }
        let b = stamps_2.partition_point(|&s| s <= s1).min(last);
        let diff_ub = stamps_2[b] - s1;
        let diff_lb = if b > 0 {
            s1 - stamps_2[b - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            b
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            b - 1
        } else {
            continue;
        };
        i1.push(a);
        i2.push(best);
    }
    (i1, i2)
}

/// Pairs ground truth and estimate: by line (both untimed) or by timestamp (both timed).
///
/// # Errors
/// [`EvalError::MixedTiming`], [`EvalError::CountMismatch`], [`EvalError::NoMatches`].
pub fn pair_trajectories(
    gt: &Trajectory,
    est: &Trajectory,
    max_diff: f64,
) -> Result<PairedPoses, EvalError> {
    match (&gt.timestamps, &est.timestamps) {
        (None, None) => {
            if gt.len() != est.len() {
                return Err(EvalError::CountMismatch {
                    gt: gt.len(),
                    est: est.len(),
                });
            }
            Ok(PairedPoses {
                gt: gt.T_world_body.clone(),
                est: est.T_world_body.clone(),
                timestamps: None,
            })
        }
        (Some(tg), Some(te)) => {
            // evo starts from the trajectory with fewer poses (the second on a tie).
            let est_short = gt.len() >= est.len();
            let (short, long) = if est_short { (te, tg) } else { (tg, te) };
            let (is, il) = matching_time_indices(short, long, max_diff);
            if is.is_empty() {
                return Err(EvalError::NoMatches {
                    max_diff,
                    gt: gt.len(),
                    est: est.len(),
                });
            }
            let (ig, ie) = if est_short { (il, is) } else { (is, il) };
            Ok(PairedPoses {
                gt: ig.iter().map(|&i| gt.T_world_body[i]).collect(),
                est: ie.iter().map(|&i| est.T_world_body[i]).collect(),
                timestamps: Some(ig.iter().map(|&i| tg[i]).collect()),
            })
        }
        _ => Err(EvalError::MixedTiming),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_tolerance() {
        let a = [0.0, 1.0, 2.0, 3.0, 10.0];
        let b = [0.004, 0.995, 2.02, 3.0, 3.005];
        let (i, j) = matching_time_indices(&a, &b, 0.01);
        assert_eq!(i, vec![0, 1, 3]);
        assert_eq!(j, vec![0, 1, 3]);
        // Unsorted stamps: the linear scan gives the same pairs.
        let b2 = [3.005, 0.995, 2.02, 3.0, 0.004];
        let (i, j) = matching_time_indices(&a, &b2, 0.01);
        assert_eq!(i, vec![0, 1, 3]);
        assert_eq!(j, vec![4, 1, 3]);
        // A tie between two neighbours takes the earlier one.
        let (_, j) = matching_time_indices(&[1.5], &[1.0, 2.0], 0.5);
        assert_eq!(j, vec![0]);
        // Beyond the last stamp but within the tolerance.
        let (_, j) = matching_time_indices(&[3.009], &[1.0, 3.0], 0.01);
        assert_eq!(j, vec![1]);
    }

    #[test]
    fn pairing_errors() {
        let id = Matrix4::identity();
        let untimed = |n| Trajectory {
            T_world_body: vec![id; n],
            timestamps: None,
            lines: (1..=n).collect(),
            warnings: vec![],
        };
        let timed = |ts: Vec<f64>| Trajectory {
            T_world_body: vec![id; ts.len()],
            lines: (1..=ts.len()).collect(),
            timestamps: Some(ts),
            warnings: vec![],
        };
        assert!(matches!(
            pair_trajectories(&untimed(3), &untimed(4), 0.01),
            Err(EvalError::CountMismatch { gt: 3, est: 4 })
        ));
        assert!(matches!(
            pair_trajectories(&untimed(3), &timed(vec![0.0, 1.0, 2.0]), 0.01),
            Err(EvalError::MixedTiming)
        ));
        assert!(matches!(
            pair_trajectories(&timed(vec![0.0, 1.0]), &timed(vec![0.5, 1.5]), 0.01),
            Err(EvalError::NoMatches { .. })
        ));
        let p =
            pair_trajectories(&timed(vec![0.0, 1.0, 2.0]), &timed(vec![1.001, 2.0]), 0.01).unwrap();
        assert_eq!(p.timestamps, Some(vec![1.0, 2.0]));
    }
}
