//! Absolute trajectory error (ATE) after Umeyama alignment — evo's APE, translation part.
//!
//! Problem: how far the estimated positions lie from the true ones once the arbitrary world
//! frame of the estimate (and, for monocular VO, its scale) is removed.
//!
//! Method: the rigid (SE(3)) or similarity (Sim(3)) transform `S_gt_est` minimising
//! `Σ |p_gt,i − (s R p_est,i + t)|²` by Umeyama's closed form (Umeyama, "Least-squares
//! estimation of transformation parameters between two point patterns", IEEE TPAMI 13(4),
//! 1991), with the rotation in Horn's quaternion form for accuracy ([`umeyama_alignment`]);
//! for SE(3) s = 1 and `t = μ_gt − R μ_est` (the rotation does not depend on the scale). Errors `e_i = |p_gt,i − (s R p_est,i + t)|`;
//! RMSE `√(Σ e_i² / n)`, mean, median (mean of the two middle values for even n) and max, as
//! evo's `metrics.APE(PoseRelation.translation_part)` after `traj.align(ref, correct_scale)`.
//!
//! Failure modes: fewer than 3 pairs; coincident or collinear estimated positions (a straight
//! drive: the rotation about the line is not determined; evo fails there too) — typed
//! [`EvalError`].

use nalgebra::{Matrix3, Matrix4, Vector3};
use roverloc_geom::scatter::scatter_eigenvalues;

use super::EvalError;

/// A transform `p_gt = s R p_est + t` aligning the estimate to the ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// `R_gt_est`.
    pub rotation: Matrix3<f64>,
    /// `t_gt_est`, metres.
    pub translation: Vector3<f64>,
    /// Scale (1 for SE(3)).
    pub scale: f64,
}

impl Alignment {
    /// `s R p + t`.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * (p * self.scale) + self.translation
    }
}

/// Summary statistics of a set of errors, as evo's `get_all_statistics`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Largest.
    pub max: f64,
    /// Number of errors.
    pub n: usize,
}

impl ErrorStats {
    /// The statistics of `errors` (`None` when empty).
    pub fn of(errors: &[f64]) -> Option<Self> {
        let n = errors.len();
        if n == 0 {
            return None;
        }
        let nf = n as f64;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        Some(Self {
            rmse: (errors.iter().map(|e| e * e).sum::<f64>() / nf).sqrt(),
            mean: errors.iter().sum::<f64>() / nf,
            median,
            max: sorted[n - 1],
            n,
        })
    }
}

/// ATE of one alignment: the statistics and the alignment used.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AteStats {
    /// Translation error statistics, metres.
    pub error_m: ErrorStats,
    /// The alignment's scale (1 for SE(3)).
    pub scale: f64,
}

/// Umeyama alignment of `est` onto `gt` (`with_scale`: Sim(3), else SE(3)).
///
/// The rotation maximising `tr(Rᵀ H)` over SO(3) (`H = Σ (gtᵢ − μ_gt)(estᵢ − μ_est)ᵀ`) is
/// Umeyama's `U S Vᵀ`; it is computed here in Horn's equivalent quaternion form (the top
/// eigenvector of the symmetric 4×4 matrix of H; Horn, JOSA A 4(4), 1987), because nalgebra's
/// 3×3 SVD loses the rotation about the long axis of a nearly straight drive: the KITTI 04
/// ground truth aligned onto itself gave an ATE of 1.1e-6 m through
/// [`roverloc_geom::similarity::umeyama()`], 6.5e-14 m in evo, 0 here. The scale is
/// `Σ (gtᵢ − μ_gt)·R (estᵢ − μ_est) / Σ |estᵢ − μ_est|²` (Umeyama's `tr(D S) / σ²`).
///
/// # Errors
/// [`EvalError::TooFew`] below 3 pairs, [`EvalError::Alignment`] for coincident or collinear
/// positions in either set (the criterion of [`roverloc_geom::similarity`]).
pub fn umeyama_alignment(
    est: &[Vector3<f64>],
    gt: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Alignment, EvalError> {
    if est.len() < 3 || gt.len() != est.len() {
        return Err(EvalError::TooFew {
            what: "pose pairs for the alignment",
            needed: 3,
            got: est.len().min(gt.len()),
        });
    }
    for (what, pts) in [("estimated", est), ("ground-truth", gt)] {
        let (ev, mag) = scatter_eigenvalues(pts, None);
        let spread = ev[0].max(0.0).sqrt();
        if spread == 0.0 || spread <= 1e-12 * mag.max(1e-300) {
            return Err(EvalError::Alignment(format!(
                "the {what} positions coincide"
            )));
        }
        if ev[1].max(0.0).sqrt() <= 1e-7 * spread {
            return Err(EvalError::Alignment(format!(
                "the {what} positions are collinear (a straight line): the rotation about it is not determined"
            )));
        }
    }
    let n = est.len() as f64;
    let mu_est = est.iter().sum::<Vector3<f64>>() / n;
    let mu_gt = gt.iter().sum::<Vector3<f64>>() / n;
    // Horn's S_ab = Σ x_a y_b with x = est (source), y = gt (destination), centred.
    let mut m = Matrix3::zeros();
    let mut var_est = 0.0;
    for (e, g) in est.iter().zip(gt) {
        let (x, y) = (e - mu_est, g - mu_gt);
        m += x * y.transpose();
        var_est += x.norm_squared();
    }
    let (sxx, sxy, sxz) = (m[(0, 0)], m[(0, 1)], m[(0, 2)]);
    let (syx, syy, syz) = (m[(1, 0)], m[(1, 1)], m[(1, 2)]);
    let (szx, szy, szz) = (m[(2, 0)], m[(2, 1)], m[(2, 2)]);
    #[rustfmt::skip]
    let nm = Matrix4::new(
        sxx + syy + szz, syz - szy,        szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz,  sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,        -sxx + syy - szz, syz + szy,
        sxy - syx,       szx + sxz,        syz + szy,        -sxx - syy + szz,
    );
    let eig = nm.symmetric_eigen();
    let (imax, _) = eig.eigenvalues.argmax();
    let q = eig.eigenvectors.column(imax);
    let rotation = crate::trajectory_io::quaternion_matrix([q[0], q[1], q[2], q[3]])
        .ok_or_else(|| EvalError::Alignment("no rotation from the cross-covariance".into()))?;
    let scale = if with_scale {
        let mut num = 0.0;
        for (e, g) in est.iter().zip(gt) {
            num += (g - mu_gt).dot(&(rotation * (e - mu_est)));
        }
        num / var_est
    } else {
        1.0
    };
    if !(scale > 0.0 && scale.is_finite()) {
        return Err(EvalError::Alignment(format!(
            "scale {scale} is not positive"
        )));
    }
    Ok(Alignment {
        rotation,
        translation: mu_gt - rotation * (mu_est * scale),
        scale,
    })
}

/// ATE after aligning `est` onto `gt`; also returns the alignment.
///
/// # Errors
/// As [`umeyama_alignment`].
pub fn ate(
    gt: &[Vector3<f64>],
    est: &[Vector3<f64>],
    with_scale: bool,
) -> Result<(AteStats, Alignment), EvalError> {
    let a = umeyama_alignment(est, gt, with_scale)?;
    let errors: Vec<f64> = gt
        .iter()
        .zip(est)
        .map(|(g, e)| (a.apply(e) - g).norm())
        .collect();
    let error_m = ErrorStats::of(&errors).ok_or(EvalError::TooFew {
        what: "pose pairs",
        needed: 3,
        got: 0,
    })?;
    Ok((
        AteStats {
            error_m,
            scale: a.scale,
        },
        a,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_geom::lie::So3;

    fn helix(n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let f = i as f64 * 0.1;
                Vector3::new(10.0 * f.cos(), 10.0 * f.sin(), 0.5 * f)
            })
            .collect()
    }

    #[test]
    fn stats_match_hand_values() {
        let s = ErrorStats::of(&[3.0, 1.0, 4.0, 2.0]).unwrap();
        assert_eq!(s.median, 2.5);
        assert_eq!(s.max, 4.0);
        assert_eq!(s.mean, 2.5);
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(ErrorStats::of(&[5.0, 1.0, 2.0]).unwrap().median, 2.0);
        assert!(ErrorStats::of(&[]).is_none());
    }

    #[test]
    fn rigid_and_similar_copies_align_to_zero() {
        let gt = helix(50);
        let r = So3::exp(&Vector3::new(0.2, -0.5, 2.0));
        let t = Vector3::new(100.0, -3.0, 7.0);
        let rigid: Vec<_> = gt.iter().map(|p| r * *p + t).collect();
        let (s, _) = ate(&gt, &rigid, false).unwrap();
        assert!(s.error_m.rmse < 1e-12, "{s:?}");
        assert_eq!(s.scale, 1.0);
        let scaled: Vec<_> = gt.iter().map(|p| r * (*p * 0.3) + t).collect();
        let (s, _) = ate(&gt, &scaled, true).unwrap();
        assert!(s.error_m.rmse < 1e-12 && (s.scale - 1.0 / 0.3).abs() < 1e-12);
        // Without the scale the error is large.
        assert!(ate(&gt, &scaled, false).unwrap().0.error_m.rmse > 1.0);
    }

    #[test]
    fn known_offset_error() {
        // A constant offset is removed exactly; an alternating ±d one is left.
        let gt = helix(40);
        let d = 0.1;
        let est: Vec<_> = gt.iter().map(|p| p + Vector3::new(0.0, 0.0, 5.0)).collect();
        assert!(ate(&gt, &est, false).unwrap().0.error_m.rmse < 1e-12);
        let est: Vec<_> = gt
            .iter()
            .enumerate()
            .map(|(i, p)| p + Vector3::new(0.0, 0.0, if i % 2 == 0 { d } else { -d }))
            .collect();
        let s = ate(&gt, &est, false).unwrap().0;
        // The best alignment cannot undo an alternating offset: rmse stays close to d.
        assert!((s.error_m.rmse - d).abs() < 0.01 * d, "{s:?}");
    }

    #[test]
    fn degenerate_input_is_an_error() {
        let line: Vec<_> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            ate(&line, &line, false),
            Err(EvalError::Alignment(_))
        ));
        assert!(matches!(
            ate(&line[..2], &line[..2], false),
            Err(EvalError::TooFew {
                needed: 3,
                got: 2,
                ..
            })
        ));
    }
}
