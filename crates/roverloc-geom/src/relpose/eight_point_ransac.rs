//! Seed 004's robust essential matrix: the normalized 8-point algorithm inside LO-RANSAC, and
//! the rotation-only (2-point) RANSAC that tells a motion without parallax apart.
//!
//! # Problem
//!
//! `T_cam2_cam1 = (R, t)`, `|t| = 1` (`x_cam2 = R x_cam1 + t`, module [`super`]) from
//! correspondences with outliers, by the method seed 004 uses for its stereo VO "SVO"
//! (its §3: "the essential matrices … are computed using the normalized 8-point algorithm with
//! RANSAC outlier detection", after its ref. \[12\]); and, for the motions that make `E`
//! undefined (pure rotation, no motion), the rotation `R` alone (`x_cam2 = R x_cam1`).
//!
//! # Method
//!
//! - [`eight_point_ransac`]: LO-RANSAC ([`crate::ransac`]) with 8-correspondence samples, each
//!   solved by [`super::relative_pose_eight_point`] (normalized 8-point, projection onto the
//!   essential manifold, the four `(R, t)` of the SVD, cheirality by triangulation). MSAC on
//!   the whitened squared Sampson distance against `threshold²` (σ units); a match that
//!   triangulates behind a camera is an outlier (the cheirality test of
//!   [`super::relative_pose`]). Local optimisation and the final polish are the non-minimal
//!   8-point on the inliers — no Sampson/ML refinement: this is the seed's baseline, not the
//!   crate's default estimator ([`super::relative_pose::estimate_relative_pose`], 5-point
//!   RANSAC + ML).
//! - [`rotation_ransac`]: LO-RANSAC with 2-correspondence samples solved by Kabsch
//!   ([`super::fit_rotation_only`]), residual the angle `|b̂2 × R b̂1| / σ`, polish by Kabsch
//!   on the inliers.
//!
//! # Failure modes
//!
//! Fewer than 8 (resp. 2) correspondences, non-finite or behind-the-image-plane bearings, a
//! non-positive σ: [`RelposeError`]. No sample with a model (e.g. pure rotation, where the
//! cheirality of every candidate is a coin toss, or a planar scene):
//! `Degenerate(NoSolutionInFront)`. With noise a pure rotation can still give a model with
//! an arbitrary `t` (and possibly the twisted-pair `R`): test for parallax with
//! [`rotation_ransac`] first (as `roverloc_nav::vo_svo` does).

use nalgebra::{Matrix3, Vector3};
use rand::Rng;

use super::eight_point::relative_pose_eight_point;
use super::relative_pose::{PoseModel, depth_plausible, ransac_error, sampson2, to_normalized};
use super::{RelposeError, check_input, fit_rotation_only};
use crate::lie::Se3;
use crate::ransac::{Estimator, RansacOptions, RansacReport, lo_ransac};

/// The result of [`eight_point_ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct EightPointRansacResult {
    /// `T_cam2_cam1`, `|t| = 1`, the 8-point on the final inliers.
    pub T_cam2_cam1: Se3,
    /// Inlier mask.
    pub inliers: Vec<bool>,
    /// RANSAC statistics.
    pub report: RansacReport,
}

/// The result of [`rotation_ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct RotationRansacResult {
    /// `R` with `x_cam2 = R x_cam1` (Kabsch on the final inliers).
    pub R: Matrix3<f64>,
    /// Inlier mask.
    pub inliers: Vec<bool>,
    /// RANSAC statistics.
    pub report: RansacReport,
}

fn check_sigma(sigma: f64) -> Result<(), RelposeError> {
    if sigma.is_finite() && sigma > 0.0 {
        Ok(())
    } else {
        Err(RelposeError::InvalidOption {
            name: "sigma",
            what: "must be a positive number",
        })
    }
}

struct EightPoint {
    x1: Vec<Vector3<f64>>,
    x2: Vec<Vector3<f64>>,
    inv_var: f64,
    parallel_tol: f64,
    cheirality_below: f64,
}

impl EightPoint {
    fn solve(&self, idx: &[usize]) -> Option<PoseModel> {
        let b1: Vec<_> = idx.iter().map(|&i| self.x1[i]).collect();
        let b2: Vec<_> = idx.iter().map(|&i| self.x2[i]).collect();
        relative_pose_eight_point(&b1, &b2)
            .ok()
            .map(|e| PoseModel::new(e.T_cam2_cam1))
    }
}

impl Estimator for EightPoint {
    type Model = PoseModel;
    const SAMPLE_SIZE: usize = 8;

    fn num_data(&self) -> usize {
        self.x1.len()
    }

    fn fit(&self, sample: &[usize], models: &mut Vec<PoseModel>) {
        models.extend(self.solve(sample));
    }

    fn residual2(&self, m: &PoseModel, i: usize) -> f64 {
        let r2 = sampson2(&m.E, &self.x1[i], &self.x2[i]) * self.inv_var;
        if r2 < self.cheirality_below
            && !depth_plausible(&m.T, &self.x1[i], &self.x2[i], self.parallel_tol)
        {
            return f64::INFINITY;
        }
        r2
    }

    fn refine(&self, _m: &PoseModel, inliers: &[usize]) -> Option<PoseModel> {
        if inliers.len() < Self::SAMPLE_SIZE {
            return None;
        }
        self.solve(inliers)
    }
}

/// Seed 004's `E` by the normalized 8-point in LO-RANSAC (module doc). `b1`, `b2`: bearings
/// in front of both image planes; `sigma`: the observation noise in normalized image units
/// (σ_px / f); `opts.threshold` in σ units.
///
/// # Errors
/// [`RelposeError`] (module doc).
pub fn eight_point_ransac<R: Rng + ?Sized>(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    sigma: f64,
    opts: &RansacOptions,
    rng: &mut R,
) -> Result<EightPointRansacResult, RelposeError> {
    check_sigma(sigma)?;
    check_input(b1, b2, EightPoint::SAMPLE_SIZE)?;
    let est = EightPoint {
        x1: to_normalized(b1, "b1")?,
        x2: to_normalized(b2, "b2")?,
        inv_var: 1.0 / (sigma * sigma),
        parallel_tol: 4.0 * sigma,
        cheirality_below: opts.threshold * opts.threshold,
    };
    let res = lo_ransac(&est, opts, rng).map_err(ransac_error)?;
    Ok(EightPointRansacResult {
        T_cam2_cam1: res.model.T,
        inliers: res.inliers,
        report: res.report,
    })
}

struct RotationOnly<'a> {
    b1: &'a [Vector3<f64>],
    b2: &'a [Vector3<f64>],
    inv_var: f64,
}

impl RotationOnly<'_> {
    fn solve(&self, idx: &[usize]) -> Matrix3<f64> {
        let b1: Vec<_> = idx.iter().map(|&i| self.b1[i]).collect();
        let b2: Vec<_> = idx.iter().map(|&i| self.b2[i]).collect();
        fit_rotation_only(&b1, &b2).0
    }
}

impl Estimator for RotationOnly<'_> {
    type Model = Matrix3<f64>;
    const SAMPLE_SIZE: usize = 2;

    fn num_data(&self) -> usize {
        self.b1.len()
    }

    fn fit(&self, sample: &[usize], models: &mut Vec<Matrix3<f64>>) {
        // Two (nearly) parallel bearings leave the rotation about them free.
        let (p, q) = (
            self.b1[sample[0]].normalize(),
            self.b1[sample[1]].normalize(),
        );
        if p.cross(&q).norm() > 1e-6 {
            models.push(self.solve(sample));
        }
    }

    fn residual2(&self, R: &Matrix3<f64>, i: usize) -> f64 {
        let a = R * self.b1[i].normalize();
        self.b2[i].normalize().cross(&a).norm_squared() * self.inv_var
    }

    fn refine(&self, _R: &Matrix3<f64>, inliers: &[usize]) -> Option<Matrix3<f64>> {
        (inliers.len() >= Self::SAMPLE_SIZE).then(|| self.solve(inliers))
    }
}

/// The rotation `x_cam2 = R x_cam1` that explains the most correspondences without a
/// translation (module doc); `sigma` in radians (≈ σ_px / f), `opts.threshold` in σ units.
///
/// # Errors
/// [`RelposeError`] (module doc).
pub fn rotation_ransac<R: Rng + ?Sized>(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    sigma: f64,
    opts: &RansacOptions,
    rng: &mut R,
) -> Result<RotationRansacResult, RelposeError> {
    check_sigma(sigma)?;
    check_input(b1, b2, RotationOnly::SAMPLE_SIZE)?;
    let est = RotationOnly {
        b1,
        b2,
        inv_var: 1.0 / (sigma * sigma),
    };
    let res = lo_ransac(&est, opts, rng).map_err(ransac_error)?;
    Ok(RotationRansacResult {
        R: res.model,
        inliers: res.inliers,
        report: res.report,
    })
}

#[cfg(test)]
mod tests {
    use rand::RngExt;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    use super::*;
    use crate::lie::So3;
    use crate::relpose::{RelposeDegeneracy, direction_angle, rotation_angle_between};

    /// Normalized image points of `n` random scene points seen from camera 1 (identity) and
    /// camera 2 (`T`), noise `sigma` (normalized units), a fraction `outliers` replaced by
    /// random points of image 2.
    fn scene(
        rng: &mut StdRng,
        T: &Se3,
        n: usize,
        sigma: f64,
        outliers: f64,
    ) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<bool>) {
        let (mut b1, mut b2, mut good) = (vec![], vec![], vec![]);
        while b1.len() < n {
            let p = Vector3::new(
                rng.random_range(-4.0..4.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(4.0..20.0),
            );
            let q = T.transform_point(&p);
            let noise = |rng: &mut StdRng| {
                Vector3::new(
                    rng.random_range(-1.0..1.0) * sigma * 1.7,
                    rng.random_range(-1.0..1.0) * sigma * 1.7,
                    0.0,
                )
            };
            let x1 = p / p.z + noise(rng);
            let is_out = rng.random_range(0.0..1.0) < outliers;
            let x2 = if is_out {
                Vector3::new(
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.4..0.4),
                    1.0,
                )
            } else {
                q / q.z + noise(rng)
            };
            b1.push(x1);
            b2.push(x2);
            good.push(!is_out);
        }
        (b1, b2, good)
    }

    fn opts() -> RansacOptions {
        RansacOptions {
            threshold: 3.0,
            min_iterations: 100,
            ..RansacOptions::default()
        }
    }

    #[test]
    fn recovers_the_motion_with_30_percent_outliers() {
        let mut rng = StdRng::seed_from_u64(3);
        let T = Se3::new(
            So3::exp(&Vector3::new(0.02, -0.05, 0.01)),
            Vector3::new(0.1, 0.05, -1.0).normalize(),
        );
        let sigma = 0.5 / 700.0;
        let (b1, b2, good) = scene(&mut rng, &T, 300, sigma, 0.3);
        let r = eight_point_ransac(&b1, &b2, sigma, &opts(), &mut rng).unwrap();
        let rot = rotation_angle_between(&r.T_cam2_cam1.r(), &T.r());
        let dir = direction_angle(&r.T_cam2_cam1.translation, &T.translation);
        assert!(rot < 2e-3, "rotation error {rot} rad");
        assert!(dir < 0.03, "direction error {dir} rad");
        let wrong = (0..b1.len()).filter(|&i| r.inliers[i] && !good[i]).count();
        let kept = (0..b1.len()).filter(|&i| r.inliers[i] && good[i]).count();
        let n_good = good.iter().filter(|g| **g).count();
        assert!(wrong <= 3, "{wrong} outliers accepted");
        assert!(
            kept as f64 > 0.95 * n_good as f64,
            "{kept} of {n_good} inliers"
        );
    }

    #[test]
    fn rotation_ransac_finds_a_pure_rotation_and_refuses_a_translation() {
        let mut rng = StdRng::seed_from_u64(5);
        let sigma = 0.3 / 700.0;
        let R = So3::exp(&Vector3::new(0.03, 0.08, -0.02));
        let pure = Se3::new(R, Vector3::zeros());
        let (b1, b2, _) = scene(&mut rng, &pure, 200, sigma, 0.3);
        let r = rotation_ransac(&b1, &b2, sigma, &opts(), &mut rng).unwrap();
        assert!(rotation_angle_between(&r.R, &R.matrix()) < 5e-4);
        let n_in = r.inliers.iter().filter(|b| **b).count();
        assert!(n_in > 120, "{n_in} inliers");
        // The 8-point on the same data: no panic; a model, if any, is not trusted here.
        let _ = eight_point_ransac(&b1, &b2, sigma, &opts(), &mut rng);
        // A 1-unit forward motion at 4…20 units' depth leaves few points rotation-only.
        let moving = Se3::new(R, Vector3::new(0.0, 0.0, -1.0));
        let (b1, b2, _) = scene(&mut rng, &moving, 200, sigma, 0.0);
        let r = rotation_ransac(&b1, &b2, sigma, &opts(), &mut rng).unwrap();
        let n_in = r.inliers.iter().filter(|b| **b).count();
        assert!(n_in < 100, "{n_in} of 200 explained by a rotation");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let b = vec![Vector3::new(0.0, 0.0, 1.0); 7];
        assert!(matches!(
            eight_point_ransac(&b, &b, 1e-3, &opts(), &mut StdRng::seed_from_u64(1)),
            Err(RelposeError::TooFew { needed: 8, got: 7 })
        ));
        assert!(matches!(
            eight_point_ransac(&b, &b, 0.0, &opts(), &mut StdRng::seed_from_u64(1)),
            Err(RelposeError::InvalidOption { name: "sigma", .. })
        ));
        // Identical points: no sample has a model.
        let b = vec![Vector3::new(0.1, 0.2, 1.0); 20];
        assert!(matches!(
            eight_point_ransac(&b, &b, 1e-3, &opts(), &mut StdRng::seed_from_u64(1)),
            Err(RelposeError::Degenerate(
                RelposeDegeneracy::NoSolutionInFront
            ))
        ));
    }
}
