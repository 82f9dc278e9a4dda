//! Trajectory evaluation: ATE, RPE, KITTI drift and the start–end distance of an estimated
//! trajectory against ground truth, equal to evo and the KITTI devkit.
//!
//! Problem: score a VO/SLAM trajectory the way the community does, so that roverloc's numbers
//! can be put beside published ones. The reference is `bench/vo/score.py` in the shared
//! folder: evo (M. Grupp, <https://github.com/MichaelGrupp/evo>, 1.38) for ATE and RPE, and
//! the KITTI devkit definition for the drift; [`evaluate`] reproduces it number for number
//! (1e-6 relative or better on the shared trajectory files, `bench/vo_eval.sh`).
//!
//! | module | computes | source |
//! |---|---|---|
//! | [`association`] | pairs by line (KITTI) or nearest timestamp within `max_diff` (TUM, EuRoC) | evo `sync.associate_trajectories`; Sturm et al. IROS 2012 |
//! | [`ate`] | ATE RMSE/mean/median/max after SE(3) and Sim(3) alignment | Umeyama 1991; evo APE |
//! | [`rpe`] | RPE at 1 / 10 / 100 m of path (all pairs, ±10 %), translation m and %, rotation deg | Sturm et al. 2012 eq. 1; evo RPE |
//! | [`kitti_drift`] | KITTI t_err % and r_err deg/100 m over 100…800 m; short 10…50 m variant | KITTI odometry devkit |
//!
//! Method ([`evaluate`], as `score.py`): pair the poses; ATE with both alignments; the
//! relative metrics on the raw estimate (they are invariant to a global SE(3)), or with
//! [`EvalOptions::scale_align`] (monocular estimates) on the Sim(3)-aligned one; an RPE delta
//! is skipped when the ground-truth path is shorter than 1.1 × δ or no pair is δ ± 10 % apart
//! (pairs are taken along the estimate's path, as evo does by default); the KITTI drift at
//! 100…800 m, or, when the ground truth has no 100 m segment, the short 10…50 m variant. The
//! start–end distance (seed 004's quality measure for closed loops) is `|p_last − p_first|`
//! of the evaluated estimate, beside the ground truth's own gap.
//!
//! Measured (`bash bench/vo_eval.sh`, evo 1.38.1, 2026-12-13): on the 8 readable GT/estimate
//! pairs of `shared/data/vo/trajectories` (KITTI 00 ORB-SLAM2 and S-PTAM, KITTI 09/10
//! examples, TUM fr2_desk and fr1_xyz, EuRoC V1_02), raw and Sim(3)-aligned, every number
//! agrees with `score.sh` to 8e-13 relative or better; the frame-indexed KITTI examples
//! (13 fields) are refused by both.
//!
//! Deliberate differences from evo, none of which the shared files exercise: a zero
//! quaternion is an error (evo: identity); rotation blocks off orthonormality by more than
//! 1e-6 are evaluated with a warning (evo's RPE raises and `score.py` reports the delta as
//! skipped); fields may be separated by any run of blanks (evo: exactly one space); the
//! alignment's rotation comes from Horn's quaternion form, more accurate than an SVD on nearly
//! straight drives ([`ate::umeyama_alignment`]).
//!
//! Conventions: poses `T_world_body` as 4×4 matrices exactly as read (see
//! [`crate::trajectory_io`]); metres, seconds; angles in degrees in the report (field names say
//! so). Failure modes: the typed [`EvalError`]s (pairing, fewer than 3 pairs, degenerate
//! alignment such as a perfectly straight drive); a metric with nothing to measure is reported
//! as skipped with the reason, never as a number.

pub mod association;
pub mod ate;
pub mod kitti_drift;
pub mod rpe;

use nalgebra::{Matrix4, Vector3};

pub use association::{PairedPoses, pair_trajectories};
pub use ate::{AteStats, ErrorStats};
pub use kitti_drift::{DriftStats, KITTI_LENGTHS_M, KITTI_STEP_FRAMES, SHORT_LENGTHS_M};
pub use rpe::RpeStats;

use crate::trajectory_io::{Trajectory, TrajectoryError};

/// Errors of a trajectory evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A trajectory file could not be read.
    #[error(transparent)]
    Read(#[from] TrajectoryError),
    /// One trajectory has timestamps and the other not.
    #[error("both trajectories must be timestamped (tum/euroc) or both paired by line (kitti)")]
    MixedTiming,
    /// KITTI files with different line counts.
    #[error("kitti format pairs poses by line, but the counts differ (gt {gt}, est {est})")]
    CountMismatch {
        /// Ground-truth poses.
        gt: usize,
        /// Estimated poses.
        est: usize,
    },
    /// No timestamp of one trajectory lies within `max_diff` of one of the other.
    #[error(
        "no matching timestamps within {max_diff} s between the ground truth ({gt} poses) and the estimate ({est} poses)"
    )]
    NoMatches {
        /// The tolerance, seconds.
        max_diff: f64,
        /// Ground-truth poses.
        gt: usize,
        /// Estimated poses.
        est: usize,
    },
    /// Too few poses.
    #[error("too few {what}: need {needed}, got {got}")]
    TooFew {
        /// Of what.
        what: &'static str,
        /// Needed.
        needed: usize,
        /// Found.
        got: usize,
    },
    /// The Umeyama alignment is not determined (coincident or collinear positions).
    #[error("alignment: {0}")]
    Alignment(String),
    /// An option is out of range.
    #[error("invalid option: {0}")]
    Options(String),
}

/// Options of [`evaluate`]; the defaults are `bench/vo/score.py`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Timestamp association tolerance, seconds (TUM/EuRoC). Default 0.01.
    pub max_diff_s: f64,
    /// RPE deltas, metres of path. Default 1, 10, 100.
    pub rpe_deltas_m: Vec<f64>,
    /// RPE pair tolerance relative to the delta. Default 0.1.
    pub rpe_rel_tol: f64,
    /// Compute RPE, drift and start–end distance on the Sim(3)-aligned estimate (monocular).
    /// Default false.
    pub scale_align: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            max_diff_s: 0.01,
            rpe_deltas_m: vec![1.0, 10.0, 100.0],
            rpe_rel_tol: 0.1,
            scale_align: false,
        }
    }
}

/// RPE at one delta, or why it was skipped.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RpeEntry {
    /// The delta, metres.
    pub delta_m: f64,
    /// The statistics (`None` when skipped).
    pub stats: Option<RpeStats>,
    /// Why the delta was skipped.
    pub skipped: Option<String>,
}

/// Start–end distance (closed loops: seed 004's quality measure).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StartEnd {
    /// `|p_last − p_first|` of the evaluated estimate, metres.
    pub est_m: f64,
    /// The same of the ground truth, metres (≈ 0 for a closed loop).
    pub gt_m: f64,
    /// `est_m` in % of the ground-truth path length.
    pub est_pct_of_path: f64,
    /// Whether the ground truth closes the loop: `gt_m` below 1 % of its path.
    pub closed_loop: bool,
}

/// The evaluation of one estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Pose pairs evaluated.
    pub poses: usize,
    /// Poses in the ground-truth file.
    pub gt_poses: usize,
    /// Poses in the estimate's file.
    pub est_poses: usize,
    /// Ground-truth path length over the pairs, metres.
    pub gt_path_length_m: f64,
    /// ATE after SE(3) alignment.
    pub ate_se3: AteStats,
    /// ATE after Sim(3) alignment.
    pub ate_sim3: AteStats,
    /// What the relative metrics were computed on.
    pub relative_metrics_on: String,
    /// RPE per delta.
    pub rpe: Vec<RpeEntry>,
    /// KITTI drift at 100…800 m (`None`: ground truth shorter than 100 m).
    pub kitti_drift: Option<DriftStats>,
    /// The short 10…50 m variant, only when the KITTI lengths give no segment.
    pub kitti_drift_short: Option<DriftStats>,
    /// Start–end distances.
    pub start_end: StartEnd,
    /// Non-fatal findings of reading and pairing.
    pub warnings: Vec<String>,
}

fn translation(T: &Matrix4<f64>) -> Vector3<f64> {
    T.fixed_view::<3, 1>(0, 3).into_owned()
}

/// Path length of a sequence of positions.
pub fn path_length(positions: &[Vector3<f64>]) -> f64 {
    positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Evaluates `est` against `gt` (module doc, "Method").
///
/// # Errors
/// Pairing errors, fewer than 3 pairs, a degenerate alignment, invalid options.
pub fn evaluate(
    gt: &Trajectory,
    est: &Trajectory,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    if !(opts.max_diff_s >= 0.0 && opts.max_diff_s.is_finite()) {
        return Err(EvalError::Options(format!(
            "max_diff must be ≥ 0 s, got {}",
            opts.max_diff_s
        )));
    }
    if opts
        .rpe_deltas_m
        .iter()
        .any(|d| !(*d > 0.0 && d.is_finite()))
        || !(opts.rpe_rel_tol >= 0.0 && opts.rpe_rel_tol.is_finite())
    {
        return Err(EvalError::Options(
            "RPE deltas must be > 0 m and the tolerance ≥ 0".into(),
        ));
    }
    let paired = pair_trajectories(gt, est, opts.max_diff_s)?;
    let n = paired.gt.len();
    if n < 3 {
        return Err(EvalError::TooFew {
            what: "pose pairs",
            needed: 3,
            got: n,
        });
    }
    let mut warnings: Vec<String> = gt.warnings.iter().chain(&est.warnings).cloned().collect();
    if paired.timestamps.is_some() && n < est.len().min(gt.len()) {
        warnings.push(format!(
            "{n} pose pairs within {} s, of at most {} (gt {} poses, est {})",
            opts.max_diff_s,
            est.len().min(gt.len()),
            gt.len(),
            est.len()
        ));
    }
    let p_gt: Vec<Vector3<f64>> = paired.gt.iter().map(translation).collect();
    let p_est: Vec<Vector3<f64>> = paired.est.iter().map(translation).collect();
    let length = path_length(&p_gt);
    let (ate_se3, _) = ate::ate(&p_gt, &p_est, false)?;
    let (ate_sim3, sim) = ate::ate(&p_gt, &p_est, true)?;

    let est_rel: Vec<Matrix4<f64>> = if opts.scale_align {
        // evo's align(correct_scale=True): scale the translations, then left-multiply [R | t].
        let mut a = Matrix4::identity();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&sim.rotation);
        a.fixed_view_mut::<3, 1>(0, 3).copy_from(&sim.translation);
        paired
            .est
            .iter()
            .map(|T| {
                let mut S = *T;
                let t = translation(T) * sim.scale;
                S.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
                a * S
            })
            .collect()
    } else {
        paired.est.clone()
    };

    let rpe = opts
        .rpe_deltas_m
        .iter()
        .map(|&d| {
            if length <= d * 1.1 {
                return RpeEntry {
                    delta_m: d,
                    stats: None,
                    skipped: Some("GT path shorter than 1.1 x delta".into()),
                };
            }
            match rpe::rpe(&paired.gt, &est_rel, d, opts.rpe_rel_tol) {
                Some(s) => RpeEntry {
                    delta_m: d,
                    stats: Some(s),
                    skipped: None,
                },
                None => RpeEntry {
                    delta_m: d,
                    stats: None,
                    skipped: Some(format!(
                        "no pose pairs {d} m +-{} % apart (frame spacing too coarse?)",
                        100.0 * opts.rpe_rel_tol
                    )),
                },
            }
        })
        .collect();

    let kitti = kitti_drift::kitti_drift(&paired.gt, &est_rel, &KITTI_LENGTHS_M, KITTI_STEP_FRAMES);
    let short = if kitti.is_none() {
        kitti_drift::kitti_drift(&paired.gt, &est_rel, &SHORT_LENGTHS_M, KITTI_STEP_FRAMES)
    } else {
        None
    };

    let gap = |p: &[Matrix4<f64>]| (translation(&p[p.len() - 1]) - translation(&p[0])).norm();
    let (est_m, gt_m) = (gap(&est_rel), gap(&paired.gt));
    let start_end = StartEnd {
        est_m,
        gt_m,
        est_pct_of_path: if length > 0.0 {
            100.0 * est_m / length
        } else {
            f64::NAN
        },
        closed_loop: length > 0.0 && gt_m < 0.01 * length,
    };

    Ok(EvalReport {
        poses: n,
        gt_poses: gt.len(),
        est_poses: est.len(),
        gt_path_length_m: length,
        ate_se3,
        ate_sim3,
        relative_metrics_on: if opts.scale_align {
            "Sim(3)-aligned estimate".into()
        } else {
            "raw estimate (RPE/drift are invariant to a global SE(3))".into()
        },
        rpe,
        kitti_drift: kitti,
        kitti_drift_short: short,
        start_end,
        warnings,
    })
}

#[cfg(test)]
mod tests;
