//! The default relative-pose estimator: initialise, optionally LO-RANSAC, refine to the ML
//! pose with its covariance (the PoseLib `robust.h` layer for two views).
//!
//! Problem: `x_cam2 = R x_cam1 + t`, `|t| = 1`, from bearings `b1`, `b2` in front of both
//! image planes (module [`super`]) with isotropic noise σ in normalized image units
//! (σ_px / f for a pinhole).
//!
//! Method:
//! - without outliers (`ransac: None`): the normalized 8-point essential matrix
//!   ([`super::eight_point::eight_point()`]) and its cheirality-checked decomposition give the start (the
//!   5-point RANSAC is the fallback when the 8-point fails or its refined cost is not
//!   plausible), then Levenberg–Marquardt on the Sampson error ([`super::refine`]), which is
//!   the ML criterion to first order;
//! - with outliers: LO-RANSAC ([`crate::ransac`]) with 5-point samples
//!   ([`super::five_point::five_point_poses`]), MSAC on the whitened squared Sampson error
//!   against `threshold²` (σ units), local optimisation by a few LM steps on the inliers, and
//!   the full refinement on the final inliers. Two tests keep mismatches that happen to lie
//!   near their epipolar lines out of the final set (both measured on the harness's 30 %
//!   outlier problems, where they bring the estimate from 1.12/1.43 to 1.06/0.99 × CRLB
//!   (rotation/translation, gold 1.07/0.98) on `stereo_rig` and from 1.22/1.34 to 1.05/1.05
//!   (gold 1.03/1.03) on `general`):
//!   - cheirality: a match that triangulates behind a camera (rays not parallel within 4 σ)
//!     is an outlier in the MSAC score and in the final classification;
//!   - prediction (leverage) test: a mismatch the pose has bent to fit has a small residual
//!     but a leverage near 1; its deleted residual `r / (1 − h)` (Cook & Weisberg 1982) is
//!     large, and it is rejected (`prediction_test`, with a group version against masking).
//!
//! Failure modes: the errors of the solvers ([`RelposeError`]); RANSAC without a model gives
//! `Degenerate(NoSolutionInFront)`.

use nalgebra::{Matrix3, Vector3};
use rand::Rng;

use super::decompose::intersect_depths;
use super::eight_point::relative_pose_eight_point;
use super::five_point::five_point_poses;
use super::refine::{RefineOptions, refine_relative_pose, sampson_influence};
use super::{
    RelposeDegeneracy, RelposeError, RelposeEstimate, check_input, essential_from_pose,
    to_image_plane,
};
use crate::lie::Se3;
use crate::ransac::{Estimator, RansacError, RansacOptions, RansacReport, lo_ransac};

/// Options of [`estimate_relative_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct RelativePoseOptions {
    /// Observation noise σ in normalized image units (σ_px / f), for whitening.
    pub sigma: f64,
    /// Final refinement (its `sigma` is overwritten by [`Self::sigma`]).
    pub refine: RefineOptions,
    /// `Some` runs LO-RANSAC with 5-point samples; `threshold` in σ units.
    pub ransac: Option<RansacOptions>,
}

impl Default for RelativePoseOptions {
    fn default() -> Self {
        Self {
            sigma: 1.0 / 800.0,
            refine: RefineOptions::default(),
            ransac: None,
        }
    }
}

impl RelativePoseOptions {
    /// Options with LO-RANSAC at `threshold_sigmas` for noise `sigma` (normalized units),
    /// with at least 100 iterations: a 5-point model from a noisy all-inlier sample is often
    /// too poor to reveal its inliers, so the adaptive bound alone (≈ 55 samples at 70 %
    /// inliers) stops too early (a measured failure mode, see the tests).
    pub fn robust(sigma: f64, threshold_sigmas: f64) -> Self {
        Self {
            sigma,
            ransac: Some(default_ransac(threshold_sigmas)),
            ..Self::default()
        }
    }
}

fn default_ransac(threshold: f64) -> RansacOptions {
    RansacOptions {
        threshold,
        min_iterations: 100,
        ..RansacOptions::default()
    }
}

/// The result of [`estimate_relative_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct RelativePoseResult {
    /// The ML pose `T_cam2_cam1` (`|t| = 1`) with its covariance.
    pub estimate: RelposeEstimate,
    /// Inlier mask (all true without RANSAC).
    pub inliers: Vec<bool>,
    /// RANSAC statistics when it ran.
    pub ransac: Option<RansacReport>,
}

/// Squared Sampson distance of one correspondence (normalized coordinates `x1`, `x2`, z = 1).
#[inline]
pub(super) fn sampson2(E: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
    let ex1 = E * x1;
    let etx2 = E.transpose() * x2;
    let e = x2.dot(&ex1);
    let d = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
    if d > 0.0 { e * e / d } else { f64::INFINITY }
}

struct RelposeRansac<'a> {
    b1: &'a [Vector3<f64>],
    b2: &'a [Vector3<f64>],
    x1: Vec<Vector3<f64>>,
    x2: Vec<Vector3<f64>>,
    inv_var: f64,
    sigma: f64,
    /// Whitened squared residuals below this are also checked for cheirality.
    cheirality_below: f64,
}

/// Whether a correspondence is geometrically possible under `T_cam2_cam1`: it triangulates in
/// front of both cameras, or its rays are parallel within `parallel_tol` (rad), a point too
/// far for its depth sign to be known at this noise.
///
/// A random mismatch that happens to lie near its epipolar line triangulates behind a camera
/// about half of the time; counting such a match as an inlier lets it pull the translation
/// direction (it acts as a very near point), a measured failure mode at 30 % outliers.
pub(super) fn depth_plausible(
    T: &Se3,
    b1: &Vector3<f64>,
    b2: &Vector3<f64>,
    parallel_tol: f64,
) -> bool {
    if let Some((l1, l2)) = intersect_depths(T, b1, b2)
        && l1 > 0.0
        && l2 > 0.0
    {
        return true;
    }
    let a = T.rotation * *b1;
    a.cross(b2).norm() <= parallel_tol * a.norm() * b2.norm()
}

/// Rounds of refinement, re-classification and prediction test after RANSAC.
const MAX_FINAL_ROUNDS: usize = 8;

/// Deleted-residual bound (σ units) of the prediction test. A mismatch that lies close to its
/// epipolar line for some nearby pose acts like a very near point: the pose bends to fit it
/// (leverage `h` ≈ 0.9–0.99), so its own residual is small but its deleted residual
/// `r / (1 − h)` is 5–80 σ. On the harness's 30 %-outlier problems (400, σ = 1 px) the largest
/// deleted residual of a true inlier was 3.8 σ; 4 σ removes a true inlier in well under 1 %
/// of such problems.
const PREDICTION_THRESHOLD: f64 = 4.0;

/// Leverage above which the high-leverage inliers are verified against the pose of the others
/// (the largest leverage of a true inlier on the harness's 30 %-outlier problems: median 0.24,
/// 90th percentile 0.31; of a mismatch the pose has bent to fit: 0.7–0.99).
const HIGH_LEVERAGE: f64 = 0.5;

impl RelposeRansac<'_> {
    /// The prediction test at `T` over the inliers `idx`; returns the correspondences to
    /// reject (see [`sampson_influence`]):
    /// 1. the one with the largest deleted residual `|r| / (1 − h)`, if that exceeds
    ///    [`PREDICTION_THRESHOLD`];
    /// 2. otherwise, if some leverage exceeds [`HIGH_LEVERAGE`], against masking (two
    ///    mismatches that hold the pose between them, one of them with a moderate leverage,
    ///    and a pose so nonlinear in the weak direction that the first-order deleted residual
    ///    is small): all inliers with `h > 2 p / n` (p = 5; Hoaglin & Welsch 1978) are left
    ///    out together, the pose is refined on the rest, and those left out whose residual at
    ///    that pose exceeds the same bound are rejected.
    fn prediction_test(&self, T: &Se3, idx: &[usize], opts: &RefineOptions) -> Vec<usize> {
        let b1: Vec<_> = idx.iter().map(|&i| self.b1[i]).collect();
        let b2: Vec<_> = idx.iter().map(|&i| self.b2[i]).collect();
        let Some(infl) = sampson_influence(T, &b1, &b2, self.sigma) else {
            return vec![];
        };
        let worst = infl
            .iter()
            .map(|(r, h)| r.abs() / (1.0 - h).max(1e-6))
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, d)) = worst
            && d > PREDICTION_THRESHOLD
        {
            return vec![idx[k]];
        }
        if !infl.iter().any(|(_, h)| *h > HIGH_LEVERAGE) {
            return vec![];
        }
        let h_out = 10.0 / idx.len() as f64;
        let (high, rest): (Vec<usize>, Vec<usize>) =
            (0..idx.len()).partition(|&k| infl[k].1 > h_out);
        if rest.len() < 12 {
            return vec![];
        }
        let rest: Vec<usize> = rest.iter().map(|&k| idx[k]).collect();
        let Ok(reduced) = self.refine_on(T, &rest, opts) else {
            return vec![];
        };
        let E = essential_from_pose(&reduced.T_cam2_cam1);
        let bound2 = PREDICTION_THRESHOLD * PREDICTION_THRESHOLD;
        high.iter()
            .map(|&k| idx[k])
            .filter(|&i| sampson2(&E, &self.x1[i], &self.x2[i]) * self.inv_var > bound2)
            .collect()
    }

    /// Refines `T` on the correspondences `idx` with the estimator's σ.
    fn refine_on(
        &self,
        T: &Se3,
        idx: &[usize],
        opts: &RefineOptions,
    ) -> Result<RelposeEstimate, RelposeError> {
        let b1: Vec<_> = idx.iter().map(|&i| self.b1[i]).collect();
        let b2: Vec<_> = idx.iter().map(|&i| self.b2[i]).collect();
        let opts = RefineOptions {
            sigma: self.sigma,
            ..*opts
        };
        refine_relative_pose(&b1, &b2, T, &opts)
    }
}

/// A RANSAC model: the pose and its essential matrix (computed once per model, not per
/// residual).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PoseModel {
    pub(super) T: Se3,
    pub(super) E: Matrix3<f64>,
}

impl PoseModel {
    pub(super) fn new(T: Se3) -> Self {
        Self {
            E: essential_from_pose(&T),
            T,
        }
    }
}

impl Estimator for RelposeRansac<'_> {
    type Model = PoseModel;
    const SAMPLE_SIZE: usize = 5;

    fn num_data(&self) -> usize {
        self.b1.len()
    }

    fn fit(&self, s: &[usize], models: &mut Vec<PoseModel>) {
        let b1 = [
            self.b1[s[0]],
            self.b1[s[1]],
            self.b1[s[2]],
            self.b1[s[3]],
            self.b1[s[4]],
        ];
        let b2 = [
            self.b2[s[0]],
            self.b2[s[1]],
            self.b2[s[2]],
            self.b2[s[3]],
            self.b2[s[4]],
        ];
        models.extend(five_point_poses(&b1, &b2).into_iter().map(PoseModel::new));
    }

    fn residual2(&self, m: &PoseModel, i: usize) -> f64 {
        let r2 = sampson2(&m.E, &self.x1[i], &self.x2[i]) * self.inv_var;
        if r2 < self.cheirality_below
            && !depth_plausible(&m.T, &self.x1[i], &self.x2[i], 4.0 * self.sigma)
        {
            return f64::INFINITY;
        }
        r2
    }

    fn refine(&self, m: &PoseModel, inliers: &[usize]) -> Option<PoseModel> {
        if inliers.len() < 6 {
            return None;
        }
        let opts = RefineOptions {
            max_iterations: 5,
            ..RefineOptions::default()
        };
        self.refine_on(&m.T, inliers, &opts)
            .ok()
            .map(|e| PoseModel::new(e.T_cam2_cam1))
    }
}

/// A RANSAC error as a [`RelposeError`] (no model: `Degenerate(NoSolutionInFront)`).
pub(super) fn ransac_error(e: RansacError) -> RelposeError {
    match e {
        RansacError::InvalidOption { name, what } => RelposeError::InvalidOption { name, what },
        RansacError::TooFew { needed, got } => RelposeError::TooFew { needed, got },
        RansacError::NoModel { .. } => {
            RelposeError::Degenerate(RelposeDegeneracy::NoSolutionInFront)
        }
    }
}

/// `[x/z, y/z, 1]` of every bearing ([`to_image_plane`] in homogeneous form).
pub(super) fn to_normalized(
    b: &[Vector3<f64>],
    what: &'static str,
) -> Result<Vec<Vector3<f64>>, RelposeError> {
    Ok(to_image_plane(b, what)?
        .into_iter()
        .map(|x| Vector3::new(x.x, x.y, 1.0))
        .collect())
}

/// Estimates `T_cam2_cam1` from correspondences (module doc).
///
/// # Errors
/// [`RelposeError`] for invalid input, degenerate configurations, or (RANSAC) no model.
pub fn estimate_relative_pose<R: Rng + ?Sized>(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    opts: &RelativePoseOptions,
    rng: &mut R,
) -> Result<RelativePoseResult, RelposeError> {
    if !(opts.sigma.is_finite() && opts.sigma > 0.0) {
        return Err(RelposeError::InvalidOption {
            name: "sigma",
            what: "must be a positive number",
        });
    }
    check_input(b1, b2, 5)?;
    let n = b1.len();
    let refine_opts = RefineOptions {
        sigma: opts.sigma,
        ..opts.refine
    };
    let ransac_opts = match &opts.ransac {
        None => {
            // 8-point start, Sampson refinement; accept when the cost is plausible for
            // outlier-free data (χ² with n − 5 dof, far tail at +8σ of the χ²).
            let direct = relative_pose_eight_point(b1, b2)
                .and_then(|e8| refine_relative_pose(b1, b2, &e8.T_cam2_cam1, &refine_opts));
            let dof = n as f64 - 5.0;
            match direct {
                Ok(e) if e.cost <= dof + 8.0 * (2.0 * dof.max(1.0)).sqrt() + 10.0 => {
                    return Ok(RelativePoseResult {
                        estimate: e,
                        inliers: vec![true; n],
                        ransac: None,
                    });
                }
                // Not plausible (a wrong minimum or a degenerate 8-point): fall back to RANSAC.
                _ => default_ransac(4.0),
            }
        }
        Some(r) => r.clone(),
    };
    let est = RelposeRansac {
        b1,
        b2,
        x1: to_normalized(b1, "b1")?,
        x2: to_normalized(b2, "b2")?,
        inv_var: 1.0 / (opts.sigma * opts.sigma),
        sigma: opts.sigma,
        cheirality_below: ransac_opts.threshold * ransac_opts.threshold,
    };
    let res = lo_ransac(&est, &ransac_opts, rng).map_err(ransac_error)?;
    // Final ML refinement on the inliers, re-classifying the inliers at the refined pose
    // until the set is stable: the RANSAC model's inlier set is close to, but not exactly, the
    // set the ML pose supports.
    // The final classification uses at most 3.29 σ, the 99.9 % two-sided bound of the
    // one-degree-of-freedom Sampson residual of an inlier: an outlier just outside the RANSAC
    // threshold (e.g. 10 px off its epipolar line, ≈ 7 σ of Sampson distance at 1 px) then
    // stays out of the ML estimate, at the cost of 0.1 % of the inliers.
    // Each round also runs the prediction test (`prediction_test`); what it rejects stays out.
    let final_threshold = ransac_opts.threshold.min(3.29);
    let tau2 = final_threshold * final_threshold;
    let mut rejected = vec![false; n];
    let classify = |T: &Se3, rejected: &[bool]| -> Vec<bool> {
        let m = PoseModel::new(*T);
        (0..n)
            .map(|i| !rejected[i] && est.residual2(&m, i) < tau2)
            .collect()
    };
    let mut T = res.model.T;
    let mut inliers = classify(&T, &rejected);
    let mut e = None;
    let mut used = inliers.clone();
    for _ in 0..MAX_FINAL_ROUNDS {
        let idx: Vec<usize> = (0..n).filter(|&i| inliers[i]).collect();
        let r = est.refine_on(&T, &idx, &refine_opts)?;
        T = r.T_cam2_cam1;
        e = Some(r);
        used.clone_from(&inliers);
        for k in est.prediction_test(&T, &idx, &refine_opts) {
            rejected[k] = true;
        }
        let next = classify(&T, &rejected);
        if next == inliers || next.iter().filter(|b| **b).count() < 6 {
            break;
        }
        inliers = next;
    }
    let inliers = used;
    let Some(e) = e else {
        return Err(RelposeError::Degenerate(
            RelposeDegeneracy::NoSolutionInFront,
        ));
    };
    Ok(RelativePoseResult {
        estimate: e,
        inliers,
        ransac: Some(res.report),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::So3;
    use rand::RngExt;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    /// World points (or bearings 1), observations (or bearings 2), truth, inlier mask.
    type Scene = (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Se3, Vec<bool>);

    fn scene(rng: &mut StdRng, n: usize, sigma: f64, outliers: f64) -> Scene {
        let T = Se3::new(
            So3::exp(&Vector3::new(0.05, -0.1, 0.02)),
            Vector3::new(1.0, 0.1, 0.2).normalize(),
        );
        let (mut b1, mut b2, mut truth) = (vec![], vec![], vec![]);
        while b1.len() < n {
            let p = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(4.0..8.0),
            );
            let q = T.transform_point(&p);
            if q.z < 0.5 {
                continue;
            }
            let noise = |rng: &mut StdRng| rng.random_range(-1.0..1.0) * sigma * 3f64.sqrt();
            b1.push(Vector3::new(
                p.x / p.z + noise(rng),
                p.y / p.z + noise(rng),
                1.0,
            ));
            if rng.random_range(0.0..1.0) < outliers {
                b2.push(Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.4..0.4),
                    1.0,
                ));
                truth.push(false);
            } else {
                b2.push(Vector3::new(
                    q.x / q.z + noise(rng),
                    q.y / q.z + noise(rng),
                    1.0,
                ));
                truth.push(true);
            }
        }
        (b1, b2, T, truth)
    }

    #[test]
    fn direct_and_robust_paths_find_the_pose() {
        let mut rng = StdRng::seed_from_u64(21);
        let sigma = 1.0 / 800.0;
        let (b1, b2, T, _) = scene(&mut rng, 100, sigma, 0.0);
        let r = estimate_relative_pose(
            &b1,
            &b2,
            &RelativePoseOptions {
                sigma,
                ..Default::default()
            },
            &mut rng,
        )
        .unwrap();
        assert!(r.ransac.is_none());
        assert!(r.estimate.T_cam2_cam1.rotation.minus(&T.rotation).norm() < 0.01);
        let (b1, b2, T, truth) = scene(&mut rng, 100, sigma, 0.3);
        let r =
            estimate_relative_pose(&b1, &b2, &RelativePoseOptions::robust(sigma, 4.0), &mut rng)
                .unwrap();
        // The robust estimate is the ML estimate on the true inliers (refined from the truth).
        let idx: Vec<usize> = (0..b1.len()).filter(|&i| truth[i]).collect();
        let (i1, i2): (Vec<_>, Vec<_>) = idx.iter().map(|&i| (b1[i], b2[i])).unzip();
        let ml = refine_relative_pose(
            &i1,
            &i2,
            &T,
            &RefineOptions {
                sigma,
                ..Default::default()
            },
        )
        .unwrap();
        let d_rot = r
            .estimate
            .T_cam2_cam1
            .rotation
            .minus(&ml.T_cam2_cam1.rotation)
            .norm();
        let d_t = r
            .estimate
            .T_cam2_cam1
            .translation
            .normalize()
            .dot(&ml.T_cam2_cam1.translation.normalize())
            .min(1.0)
            .acos();
        assert!(
            d_rot < 1e-3 && d_t < 5e-3,
            "robust vs inlier ML: {d_rot} rad, {d_t} rad"
        );
        let wrong = r.inliers.iter().zip(&truth).filter(|(a, b)| a != b).count();
        assert!(wrong < 10, "{wrong} wrong inlier labels");
    }

    #[test]
    fn matches_behind_a_camera_are_outliers() {
        // Every fifth match is replaced by the image (homogeneous, through the centre of
        // camera 2) of a point on the same camera-1 ray but behind camera 1: it lies exactly on
        // its epipolar line (Sampson residual 0), so only cheirality can tell it from an inlier.
        let mut rng = StdRng::seed_from_u64(33);
        let sigma = 1.0 / 800.0;
        let (b1, mut b2, T, _) = scene(&mut rng, 100, sigma, 0.0);
        let mut truth = vec![true; b1.len()];
        let mut planted = 0;
        for i in (0..b1.len()).step_by(5) {
            let q = T.transform_point(&(-2.0 * b1[i]));
            if q.z.abs() > 0.1 && (q.x / q.z).abs() < 0.6 && (q.y / q.z).abs() < 0.5 {
                b2[i] = q / q.z;
                truth[i] = false;
                planted += 1;
            }
        }
        assert!(planted >= 5, "only {planted} planted");
        let r =
            estimate_relative_pose(&b1, &b2, &RelativePoseOptions::robust(sigma, 4.0), &mut rng)
                .unwrap();
        for (i, (&got, &want)) in r.inliers.iter().zip(&truth).enumerate() {
            assert!(!got || want, "planted match {i} taken as an inlier");
        }
        assert!(r.estimate.T_cam2_cam1.rotation.minus(&T.rotation).norm() < 0.01);
        assert!(
            r.estimate
                .T_cam2_cam1
                .translation
                .normalize()
                .dot(&T.translation)
                > 0.999
        );
    }

    #[test]
    fn bad_input_is_typed() {
        let mut rng = StdRng::seed_from_u64(1);
        let b = vec![Vector3::new(0.0, 0.0, 1.0); 4];
        assert!(matches!(
            estimate_relative_pose(&b, &b, &RelativePoseOptions::default(), &mut rng),
            Err(RelposeError::TooFew { .. })
        ));
        let opts = RelativePoseOptions {
            sigma: -1.0,
            ..Default::default()
        };
        assert!(matches!(
            estimate_relative_pose(&b, &b, &opts, &mut rng),
            Err(RelposeError::InvalidOption { name: "sigma", .. })
        ));
    }
}
