//! How a pose block is perturbed by a step: the local parameterization of SE(3).
//!
//! Problem: Levenberg–Marquardt steps live in a 6-vector tangent space, and the damping
//! `diag(JᵀJ)/Δ` depends on which coordinates the 6-vector has. Two choices are offered:
//!
//! - [`PoseParameterization::RightSe3`] (default, roverloc's convention): `T ⊞ δ = T·exp(δ)`,
//!   `δ = [ρ; φ]` in the body frame of the pose block. Covariances are reported in this space.
//! - [`PoseParameterization::AngleAxisTranslation`]: the 6 numbers are the translation `t` and
//!   the angle-axis vector `r = log(R)` of `T_ref_world` themselves, updated additively,
//!   `t' = t + δt`, `R' = exp(r + δr)` — exactly what Ceres does with the 9-parameter BAL
//!   camera blocks (`SnavelyReprojectionError`, no manifold). Both reach the same minima on
//!   well-posed problems; on weakly determined ones (gauge-free BAL problems such as
//!   Dubrovnik 3-7, where LM crawls along a flat valley) the iterates after a fixed number of
//!   steps depend on the coordinates, and this choice follows Ceres's path.
//!
//! Method: the residual Jacobians are always computed for the right perturbation, then mapped by
//! the chain rule. To first order
//!
//! ```text
//! T(t + δt, exp(r + δr)) = T·exp([Rᵀ δt; 𝒥_r(r) δr])
//! ```
//!
//! (`exp(r + δr) = R·exp(𝒥_r(r) δr)`, and `t + δt = t + R ρ` for `ρ = Rᵀ δt`), so
//! `J_new = J_right · blockdiag(Rᵀ, 𝒥_r(r))` (`tangent_map`).
//!
//! Failure modes: near `|r| = π` the angle-axis vector of `R` is re-extracted by `log` at every
//! linearisation (branch `|r| ≤ π`), so a step that crosses π is taken from the other branch —
//! harmless, since the map above is recomputed at the same point.

use nalgebra::{Matrix3, Vector3, Vector6};
use roverloc_geom::lie::{Se3, So3, so3_right_jacobian};

/// The local parameterization of pose blocks; see the module doc.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseParameterization {
    /// `T·exp(δ)`, `δ = [ρ; φ]` (roverloc's convention).
    #[default]
    RightSe3,
    /// Additive on `(t, log R)` of `T_ref_world`, as Ceres's BAL setup.
    AngleAxisTranslation,
}

/// The maps `(A_ρ, A_φ)` with `J_new = [J_ρ·A_ρ | J_φ·A_φ]` for a pose `T`, where `J_ρ, J_φ` are
/// the right-perturbation Jacobian columns; `None` for [`PoseParameterization::RightSe3`].
pub(crate) fn tangent_map(
    kind: PoseParameterization,
    T: &Se3,
) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
    match kind {
        PoseParameterization::RightSe3 => None,
        PoseParameterization::AngleAxisTranslation => {
            let r = T.rotation.log();
            Some((T.r().transpose(), so3_right_jacobian(&r)))
        }
    }
}

/// `T ⊞ δ` in the parameterization `kind`.
pub(crate) fn plus(kind: PoseParameterization, T: &Se3, delta: &Vector6<f64>) -> Se3 {
    match kind {
        PoseParameterization::RightSe3 => T.plus(delta),
        PoseParameterization::AngleAxisTranslation => {
            let dt = Vector3::new(delta[0], delta[1], delta[2]);
            let dr = Vector3::new(delta[3], delta[4], delta[5]);
            Se3::new(So3::exp(&(T.rotation.log() + dr)), T.t() + dt)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chain-rule map agrees with central differences of the additive update.
    #[test]
    fn tangent_map_matches_finite_differences() {
        let T = Se3::new(
            So3::exp(&Vector3::new(0.7, -1.9, 0.4)),
            Vector3::new(1.0, -2.0, 3.0),
        );
        let (a_rho, a_phi) =
            tangent_map(PoseParameterization::AngleAxisTranslation, &T).expect("map");
        let h = 1e-6;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = h;
            let xp = plus(PoseParameterization::AngleAxisTranslation, &T, &d).minus(&T);
            d[k] = -h;
            let xm = plus(PoseParameterization::AngleAxisTranslation, &T, &d).minus(&T);
            let numeric = (xp - xm) / (2.0 * h);
            let mut e = Vector6::zeros();
            e[k] = 1.0;
            let (top, bottom) = if k < 3 {
                (a_rho * Vector3::new(e[0], e[1], e[2]), Vector3::zeros())
            } else {
                (Vector3::zeros(), a_phi * Vector3::new(e[3], e[4], e[5]))
            };
            let analytic = Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z);
            assert!(
                (numeric - analytic).norm() < 1e-7,
                "column {k}: {numeric:?} vs {analytic:?}"
            );
        }
    }

    #[test]
    fn right_se3_is_the_identity_map() {
        let T = Se3::identity();
        assert!(tangent_map(PoseParameterization::RightSe3, &T).is_none());
        let d = Vector6::new(0.1, 0.2, 0.3, 0.01, 0.02, 0.03);
        let a = plus(PoseParameterization::RightSe3, &T, &d);
        assert!((a.minus(&T.plus(&d))).norm() < 1e-15);
    }
}
