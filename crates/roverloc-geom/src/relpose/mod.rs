//! Calibrated two-view relative pose: essential matrix, its decomposition, ML refinement and the
//! seed-000 relative orientation of a stereo rig.
//!
//! # Problem
//!
//! Two calibrated central cameras observe the same points. Camera 1 is the reference frame; the
//! relative pose `T_cam2_cam1 = (R, t)` maps camera-1 points into camera 2,
//!
//! ```text
//!   x_cam2 = R · x_cam1 + t                      (T_cam2_cam1, OpenCV camera axes)
//!   E = [t]× R,      b2ᵀ E b1 = 0                 (epipolar constraint)
//! ```
//!
//! for bearings `b1` (camera 1) and `b2` (camera 2) of one point: unit vectors, or normalized
//! image coordinates `[x, y, 1]` (`K⁻¹ [u, v, 1]ᵀ` of a pinhole). From images alone `t` is known
//! up to scale: the solvers return `|t| = 1` unless a metric baseline is given
//! ([`refine::with_known_baseline`], [`eiv_wtls`] with the calibrated baseline). This is the
//! convention of the geometry bench (`bench/geometry/README.md`: `x_cam2 = R x_cam1 + t`).
//!
//! # Solvers (one algorithm per file)
//!
//! | function | file | input | output | source |
//! |---|---|---|---|---|
//! | [`eight_point::eight_point`] | `eight_point.rs` | n ≥ 8 | one E, singular values (1, 1, 0) | Hartley 1997; seed 004 step 2 |
//! | [`eight_point_ransac::eight_point_ransac`], [`eight_point_ransac::rotation_ransac`] | `eight_point_ransac.rs` | n ≥ 8 (n ≥ 2), outliers | pose `|t| = 1` (rotation only) + inliers | seed 004 §3 (8-point + RANSAC) |
//! | [`five_point::five_point`] | `five_point.rs` | 5 | ≤ 10 E | Nistér 2004 (hidden variable, Sturm sequences) |
//! | [`decompose::decompose_essential`], [`decompose::select_by_cheirality`] | `decompose.rs` | E, n ≥ 1 | 4 candidates → 1 pose | Hartley & Zisserman 2004 §9.6.2; seed 004 step 3 |
//! | [`refine::refine_relative_pose`] | `refine.rs` (+ `refine_reprojection.rs`) | n ≥ 5, initial pose | ML pose, 5×5 covariance | Sampson / reprojection ML (Schur) |
//! | [`eiv_wtls::relative_orientation_eiv`] | `eiv_wtls.rs` | n ≥ 5, calibrated extrinsics | corrected extrinsics, 5×5 covariance | seed 000, ALGORITHMS.md §1.2 |
//! | [`wtls_prior::wtls_with_prior`] | `wtls_prior.rs` | linear EIV system + prior | x, ν | seed 000 eqs. 3–11 (inner WTLS) |
//!
//! # Covariances
//!
//! A relative pose has 5 degrees of freedom when `|t|` is unknown (or fixed by a known
//! baseline). Every covariance is reported as a [`RelposeCovariance`]: a 5×5 matrix in the
//! solver's own *reduced* parameters, the 6×5 Jacobian that maps them into the SE(3) right
//! tangent `[ρ; φ]` of `T_cam2_cam1` (`T = T̂ · exp(δ)`, see `docs/CONVENTIONS.md`), and the
//! resulting rank-5 6×6 tangent covariance. Covariances are a priori: they follow from the
//! stated observation noise (and prior), not scaled by the variance factor.
//!
//! # Failure modes
//!
//! Solvers taking slices return [`RelposeError`]: too few or mismatched correspondences,
//! non-finite values, bearings behind the image plane where a solver needs normalized
//! coordinates, pure rotation (no parallax: `t` is unobservable), a rank-deficient design
//! (planar scene or duplicated points for the 8-point), no candidate with the points in front
//! and invalid options. Minimal solvers ([`five_point::five_point`],
//! [`decompose::decompose_essential`]) return an empty list instead. Non-convergence is a
//! result ([`Termination::MaxIterations`]), not an error.

// `!(a > b)` is used on purpose throughout this module: unlike `a <= b` it is also true when
// either side is NaN, so a NaN input fails the check instead of slipping through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod decompose;
pub mod eight_point;
pub mod eight_point_ransac;
pub mod eiv_wtls;
pub mod five_point;
pub mod refine;
mod refine_reprojection;
pub mod relative_pose;
pub mod wtls_prior;

#[cfg(test)]
mod scenes;

pub use decompose::{decompose_essential, pose_from_essential, select_by_cheirality};
pub use eight_point::{eight_point, relative_pose_eight_point};
pub use eight_point_ransac::{eight_point_ransac, rotation_ransac};
pub use eiv_wtls::{EivEstimate, EivOptions, relative_orientation_eiv};
pub use five_point::{five_point, five_point_poses};
pub use refine::{RefineCost, RefineOptions, refine_relative_pose, with_known_baseline};
pub use wtls_prior::{WtlsOptions, WtlsSolution, wtls_with_prior};

use nalgebra::{Matrix3, Matrix3x2, Matrix5, Matrix6, Matrix6x5, Vector2, Vector3};

use crate::lie::{Se3, hat};

/// Why a relative-pose problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RelposeError {
    /// Fewer correspondences than the solver needs.
    #[error("too few correspondences: need at least {needed}, got {got}")]
    TooFew {
        /// Minimum number.
        needed: usize,
        /// Number given.
        got: usize,
    },
    /// The two bearing arrays have different lengths.
    #[error("length mismatch: {what} has {got} entries, expected {expected}")]
    LengthMismatch {
        /// Which input (`b2`).
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length (that of `b1`).
        expected: usize,
    },
    /// A coordinate is NaN or infinite, or a bearing has zero length.
    #[error("invalid value in {what} at index {index}")]
    NonFinite {
        /// Which input (`b1`, `b2`, `T_init`, `prior_covariance`, …).
        what: &'static str,
        /// Index of the correspondence (0 for a single value).
        index: usize,
    },
    /// A solver that works in normalized image coordinates got a bearing with `z ≤ 0` (on or
    /// behind the image plane of its camera).
    #[error("bearing {what}[{index}] does not meet the image plane z = 1 (z ≤ 0)")]
    OutsideImagePlane {
        /// Which input (`b1`, `b2`).
        what: &'static str,
        /// Index of the correspondence.
        index: usize,
    },
    /// The data do not determine the relative pose (for this solver).
    #[error("degenerate configuration: {0}")]
    Degenerate(RelposeDegeneracy),
    /// An option is out of range.
    #[error("invalid option `{name}`: {what}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// What is wrong.
        what: &'static str,
    },
}

/// Degenerate relative-pose configurations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RelposeDegeneracy {
    /// A rotation alone explains the correspondences (`b2 ∥ R b1` for all of them, to the
    /// solver's tolerance): the camera centres coincide or every point is at infinity, so the
    /// translation direction is unobservable.
    PureRotation,
    /// A given baseline or translation has zero length (e.g. calibrated extrinsics with
    /// `Bx = 0`, or a known baseline of 0 m).
    ZeroBaseline,
    /// The linear system has a null space of dimension > 1: a planar scene (rank 6 for the
    /// 8-point), duplicated correspondences, or too few distinct points.
    RankDeficient,
    /// No pose candidate puts a majority of the points in front of both cameras.
    NoSolutionInFront,
    /// The normal matrix of an iterative solver is singular at the solution.
    IllConditioned,
}

impl std::fmt::Display for RelposeDegeneracy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RelposeDegeneracy::PureRotation => {
                "pure rotation (no parallax; translation unobservable)"
            }
            RelposeDegeneracy::ZeroBaseline => "zero baseline",
            RelposeDegeneracy::RankDeficient => {
                "rank-deficient design (planar scene or duplicated points)"
            }
            RelposeDegeneracy::NoSolutionInFront => {
                "no candidate with the points in front of both cameras"
            }
            RelposeDegeneracy::IllConditioned => "singular normal matrix",
        })
    }
}

pub use crate::termination::Termination;

/// The covariance of a 5-dof relative pose.
///
/// `reduced` is the covariance of the solver's own 5 parameters `q` (documented by each
/// solver: [`refine`] uses `q = [α₁, α₂, φ₁, φ₂, φ₃]` with `t = t̂ + B α` to first order, `B`
/// an orthonormal basis ⊥ `t̂`, and `R = R̂ · exp(φ)`; [`eiv_wtls`] uses the seed's
/// `(By, Bz, φ, ω, κ)`). `J_tangent_reduced` maps a perturbation of `q` into the right tangent
/// `δ = [ρ; φ]` of `T_cam2_cam1` and `tangent = J · reduced · Jᵀ` is the 6×6 covariance in that
/// tangent. `tangent` has rank 5: the direction `ρ ∥ R̂ᵀ t̂` (a change of `|t|`) carries no
/// variance, because the scale is either fixed to `|t| = 1` or to a known baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct RelposeCovariance {
    /// 5×5 covariance of the reduced parameters (units: those of `t` for translation
    /// components, rad for angles; squared).
    pub reduced: Matrix5<f64>,
    /// `∂δ/∂q`: reduced parameters → `[ρ; φ]` tangent of `T_cam2_cam1`.
    pub J_tangent_reduced: Matrix6x5<f64>,
    /// 6×6 covariance in the `[ρ; φ]` right tangent of `T_cam2_cam1` (rank 5).
    pub tangent: Matrix6<f64>,
}

impl RelposeCovariance {
    /// Builds the covariance from the reduced 5×5 block and its Jacobian (computes `tangent`).
    pub fn from_reduced(reduced: Matrix5<f64>, J_tangent_reduced: Matrix6x5<f64>) -> Self {
        let tangent = J_tangent_reduced * reduced * J_tangent_reduced.transpose();
        Self {
            reduced,
            J_tangent_reduced,
            tangent: 0.5 * (tangent + tangent.transpose()),
        }
    }
}

/// A relative-pose estimate with its precision.
#[derive(Debug, Clone, PartialEq)]
pub struct RelposeEstimate {
    /// The pose `T_cam2_cam1` (`x_cam2 = R x_cam1 + t`); `|t| = 1` unless a metric baseline was
    /// given.
    pub T_cam2_cam1: Se3,
    /// Covariance of the 5 free parameters, when the solver computes it.
    pub covariance: Option<RelposeCovariance>,
    /// Final cost of the solver's own criterion (documented per solver; for the iterative ones
    /// the sum of squared whitened residuals, ≈ χ² with n − 5 degrees of freedom when the stated
    /// noise is right).
    pub cost: f64,
    /// Iterations of the last iterative stage (0 for closed forms).
    pub iterations: usize,
    /// How the last stage stopped.
    pub termination: Termination,
}

/// Checks the common inputs: equal lengths, at least `needed` correspondences, finite values and
/// non-zero bearings.
///
/// # Errors
/// [`RelposeError::LengthMismatch`], [`RelposeError::TooFew`], [`RelposeError::NonFinite`].
pub fn check_input(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    needed: usize,
) -> Result<(), RelposeError> {
    if b2.len() != b1.len() {
        return Err(RelposeError::LengthMismatch {
            what: "b2",
            got: b2.len(),
            expected: b1.len(),
        });
    }
    if b1.len() < needed {
        return Err(RelposeError::TooFew {
            needed,
            got: b1.len(),
        });
    }
    for (what, b) in [("b1", b1), ("b2", b2)] {
        if let Some(index) = b
            .iter()
            .position(|v| !v.iter().all(|x| x.is_finite()) || !(v.norm_squared() > 1e-300))
        {
            return Err(RelposeError::NonFinite { what, index });
        }
    }
    Ok(())
}

/// Normalized image coordinates `[x/z, y/z]` of every bearing.
///
/// # Errors
/// [`RelposeError::OutsideImagePlane`] for a bearing with `z ≤ 1e-12·|b|`.
pub fn to_image_plane(
    b: &[Vector3<f64>],
    what: &'static str,
) -> Result<Vec<Vector2<f64>>, RelposeError> {
    b.iter()
        .enumerate()
        .map(|(index, v)| {
            if v.z > 1e-12 * v.norm() {
                Ok(Vector2::new(v.x / v.z, v.y / v.z))
            } else {
                Err(RelposeError::OutsideImagePlane { what, index })
            }
        })
        .collect()
}

/// The rotation that best explains the correspondences without translation (Kabsch on unit
/// bearings: maximizes `Σ b2ᵀ R b1`) and the RMS angle of what it leaves, `|b̂2 × R b̂1|`
/// (radians).
pub fn fit_rotation_only(b1: &[Vector3<f64>], b2: &[Vector3<f64>]) -> (Matrix3<f64>, f64) {
    let mut m = Matrix3::zeros();
    for (p, q) in b1.iter().zip(b2) {
        m += q.normalize() * p.normalize().transpose();
    }
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return (Matrix3::identity(), f64::INFINITY);
    };
    let d = (u * v_t).determinant().signum();
    let R = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    let n = b1.len().max(1) as f64;
    let ss: f64 = b1
        .iter()
        .zip(b2)
        .map(|(p, q)| q.normalize().cross(&(R * p.normalize())).norm_squared())
        .sum();
    (R, (ss / n).sqrt())
}

/// Rejects pure rotation: the rotation-only fit ([`fit_rotation_only`]) leaves an RMS angle of
/// at most `tolerance_rad`.
///
/// # Errors
/// [`RelposeError::Degenerate`] with [`RelposeDegeneracy::PureRotation`].
pub fn check_not_pure_rotation(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    tolerance_rad: f64,
) -> Result<(), RelposeError> {
    let (_, rms) = fit_rotation_only(b1, b2);
    if rms <= tolerance_rad {
        return Err(RelposeError::Degenerate(RelposeDegeneracy::PureRotation));
    }
    Ok(())
}

/// The essential matrix `E = [t]× R` of `T_cam2_cam1` (`b2ᵀ E b1 = 0`).
pub fn essential_from_pose(T_cam2_cam1: &Se3) -> Matrix3<f64> {
    hat(&T_cam2_cam1.translation) * T_cam2_cam1.r()
}

/// An orthonormal basis `[e₁ e₂]` of the plane ⊥ `t` (any non-zero `t`): the tangent space of
/// the unit sphere at `t/|t|`.
pub fn tangent_basis(t: &Vector3<f64>) -> Matrix3x2<f64> {
    let n = t.normalize();
    let helper = if n.x.abs() < 0.6 {
        Vector3::x()
    } else if n.y.abs() < 0.6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let e1 = n.cross(&helper).normalize();
    let e2 = n.cross(&e1);
    Matrix3x2::from_columns(&[e1, e2])
}

/// Rotation angle between two rotation matrices, radians (for tests and reports).
pub fn rotation_angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) * 0.5;
    let s = vee_norm(&(a.transpose() * b));
    s.atan2(c)
}

fn vee_norm(m: &Matrix3<f64>) -> f64 {
    crate::lie::vee(m).norm()
}

/// Angle between two directions, radians (0 for parallel, π for opposite).
pub fn direction_angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_checks_are_typed() {
        let b = vec![Vector3::z(); 8];
        assert_eq!(
            check_input(&b, &b[..7], 8).unwrap_err(),
            RelposeError::LengthMismatch {
                what: "b2",
                got: 7,
                expected: 8
            }
        );
        assert_eq!(
            check_input(&b[..7], &b[..7], 8).unwrap_err(),
            RelposeError::TooFew { needed: 8, got: 7 }
        );
        let mut bad = b.clone();
        bad[3].y = f64::NAN;
        assert_eq!(
            check_input(&b, &bad, 8).unwrap_err(),
            RelposeError::NonFinite {
                what: "b2",
                index: 3
            }
        );
        bad[3] = Vector3::zeros();
        assert_eq!(
            check_input(&bad, &b, 8).unwrap_err(),
            RelposeError::NonFinite {
                what: "b1",
                index: 3
            }
        );
        let mut back = b.clone();
        back[5].z = -1.0;
        assert_eq!(
            to_image_plane(&back, "b1").unwrap_err(),
            RelposeError::OutsideImagePlane {
                what: "b1",
                index: 5
            }
        );
    }

    #[test]
    fn pure_rotation_is_detected_and_tangent_basis_is_orthonormal() {
        let R = crate::lie::So3::exp(&Vector3::new(0.1, -0.2, 0.05)).matrix();
        let b1: Vec<_> = (0..10)
            .map(|i| Vector3::new(0.1 * i as f64 - 0.4, 0.03 * (i * i) as f64 - 0.5, 1.0))
            .collect();
        let b2: Vec<_> = b1.iter().map(|b| R * b).collect();
        let (Rf, rms) = fit_rotation_only(&b1, &b2);
        assert!(rms < 1e-14 && rotation_angle_between(&R, &Rf) < 1e-12);
        assert_eq!(
            check_not_pure_rotation(&b1, &b2, 1e-10).unwrap_err(),
            RelposeError::Degenerate(RelposeDegeneracy::PureRotation)
        );
        for t in [
            Vector3::x(),
            Vector3::new(0.3, -2.0, 0.1),
            Vector3::new(0.0, 0.0, -1.0),
        ] {
            let B = tangent_basis(&t);
            assert!((B.transpose() * B - nalgebra::Matrix2::identity()).norm() < 1e-14);
            assert!((B.transpose() * t).norm() < 1e-14 * t.norm());
        }
    }
}
