//! Precision of a bundle adjustment: the variance factor σ̂0² and the marginal covariances of
//! the camera-side variables (pose blocks, intrinsics) and, on request, of the points
//! ([`point_covariances`]).
//!
//! Problem: the a-posteriori covariance of the estimate, `Σ̂ = σ̂0² (JᵀJ)⁻¹` (seed 002 eqs.
//! 14–15), for the camera blocks only, without inverting the full normal matrix.
//!
//! Method: the camera block of `(JᵀJ)⁻¹` is the inverse of the Schur complement
//! `S = U − W V⁻¹ Wᵀ` (block matrix inversion; Triggs et al. 2000 §7; Agarwal et al. 2010).
//! `S` is built undamped at the solution with the engine's own code (`schur.rs`), factored
//! once (dense or sparse), and solved for the unit columns of each requested block.
//!
//! ```text
//! σ̂0² = 2F / (m − n)        F: final cost, m: scalar residuals, n: unknowns
//! Σ_pose = σ̂0² (S⁻¹)_pose    (6×6, right tangent space [ρ; φ] of T_ref_world)
//! ```
//!
//! With robust losses the Triggs-corrected Jacobian is used (as Ceres's covariance does).
//! Failure modes: a gauge freedom (nothing fixes the datum: no constant poses/points and no
//! priors) makes `S` singular → [`CovarianceError::Singular`]; `m ≤ n` →
//! [`CovarianceError::NoRedundancy`] for the a-posteriori factor (the a-priori covariances are
//! still meaningful with `scale_by_variance_factor: false`).

use faer::Mat;
use nalgebra::{DMatrix, Matrix3, Matrix6};

use crate::cholesky::{Factor, RcsSolver};
use crate::evaluate::{self, Linearization, State};
use crate::layout::{Layout, opt};
use crate::loss::Loss;
use crate::parameterization::PoseParameterization;
use crate::problem::{Problem, ProblemError};
use crate::residual::CameraModel;
use crate::schur::Normal;

/// Errors of [`covariance`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CovarianceError {
    /// The problem is malformed.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    /// The normal matrix is singular (gauge not fixed) or a point is unconstrained.
    #[error("normal matrix is singular (is the datum fixed?)")]
    Singular,
    /// No redundancy: as many unknowns as residuals or more.
    #[error("no redundancy: {residuals} residuals for {unknowns} unknowns")]
    NoRedundancy {
        /// Scalar residuals.
        residuals: usize,
        /// Unknowns.
        unknowns: usize,
    },
}

/// Options of [`covariance`].
#[derive(Clone, Debug, PartialEq)]
pub struct CovarianceOptions {
    /// Loss used in the solve (its Triggs-corrected Jacobian enters the normal matrix).
    pub loss: Loss,
    /// Scale by σ̂0² (a-posteriori) rather than returning `(JᵀJ)⁻¹` (a-priori).
    pub scale_by_variance_factor: bool,
}

impl Default for CovarianceOptions {
    fn default() -> Self {
        Self {
            loss: Loss::Trivial,
            scale_by_variance_factor: true,
        }
    }
}

/// Precision of the camera-side variables.
#[derive(Clone, Debug, PartialEq)]
pub struct Precision {
    /// σ̂0² = 2F/(m − n) (1.0 when not scaled and `m ≤ n`).
    pub variance_factor: f64,
    /// Redundancy `m − n`.
    pub redundancy: i64,
    /// 6×6 covariance of each pose block (`None` for constant blocks).
    pub poses: Vec<Option<Matrix6<f64>>>,
    /// Covariance of each intrinsics block (`None` for constant blocks).
    pub intrinsics: Vec<Option<DMatrix<f64>>>,
}

/// The undamped reduced system at the problem's parameters, factored, with σ̂0².
struct AtSolution {
    layout: Layout,
    normal: Normal,
    variance_factor: f64,
    redundancy: i64,
    factor: Factor,
}

fn at_solution<M: CameraModel>(
    problem: &Problem<M>,
    options: &CovarianceOptions,
) -> Result<AtSolution, CovarianceError> {
    problem.validate()?;
    faer::set_global_parallelism(faer::Par::Seq);
    let layout = Layout::new(problem);
    let state = State::from_problem(problem);
    let mut lin = Linearization::default();
    evaluate::linearize(
        problem,
        &layout,
        &state,
        &options.loss,
        PoseParameterization::RightSe3,
        &mut lin,
    );
    let mut normal = Normal::default();
    normal.build(&layout, &lin);
    let damp = vec![0.0; layout.n_unknowns()];
    if !normal.reduce(&layout, &damp) {
        return Err(CovarianceError::Singular);
    }
    let m = 2 * problem.observations.len() + 6 * problem.pose_priors.len();
    let n = layout.n_unknowns();
    let redundancy = m as i64 - n as i64;
    let variance_factor = if options.scale_by_variance_factor {
        if redundancy <= 0 {
            return Err(CovarianceError::NoRedundancy {
                residuals: m,
                unknowns: n,
            });
        }
        2.0 * lin.cost / redundancy as f64
    } else {
        1.0
    };
    let mut rcs = RcsSolver::new(&layout, layout.n_cam_scalar > 600);
    let factor = rcs.factor(&normal.s).ok_or(CovarianceError::Singular)?;
    Ok(AtSolution {
        layout,
        normal,
        variance_factor,
        redundancy,
        factor,
    })
}

/// Marginal 3×3 covariances of the points (`None` for constant points), with the variance
/// factor of [`covariance`]:
///
/// ```text
/// Σ_p = σ̂0² (V⁻¹ + Gᵀ S⁻¹ G),   G = W V⁻¹   (the point's column of the Schur elimination)
/// ```
///
/// One solve with the factor of `S` per point (3 right-hand sides), so meant for station-sized
/// blocks (tens of cameras, thousands of points), not for city-scale problems.
///
/// # Errors
/// See [`CovarianceError`].
pub fn point_covariances<M: CameraModel>(
    problem: &Problem<M>,
    options: &CovarianceOptions,
) -> Result<Vec<Option<Matrix3<f64>>>, CovarianceError> {
    let AtSolution {
        layout,
        normal,
        variance_factor,
        factor,
        ..
    } = at_solution(problem, options)?;
    let nc = layout.n_cam_scalar;
    let mut per_var = Vec::with_capacity(layout.n_var_points);
    for j in 0..layout.n_var_points {
        let mut g = Mat::<f64>::zeros(nc, 3);
        for &o in &layout.vpoint_obs[layout.vpoint_obs_ptr[j]..layout.vpoint_obs_ptr[j + 1]] {
            for &e in &layout.obs_entries[o as usize] {
                let Some(e) = opt(e) else { continue };
                let v = layout.entry_var[e] as usize;
                let (off, d) = (layout.entry_fg_offset[e], layout.var_dim[v]);
                for i in 0..d {
                    for k in 0..3 {
                        g[(layout.var_offset[v] + i, k)] += normal.g[off + 3 * i + k];
                    }
                }
            }
        }
        let mut x = g.clone();
        factor.solve_in_place(&mut x);
        let gtx = g.transpose() * &x;
        let c = Matrix3::from_fn(|i, k| {
            (normal.vinv[j][(i, k)] + 0.5 * (gtx[(i, k)] + gtx[(k, i)])) * variance_factor
        });
        if !c.iter().all(|v| v.is_finite()) {
            return Err(CovarianceError::Singular);
        }
        per_var.push(c);
    }
    Ok(layout
        .point_var
        .iter()
        .map(|&v| opt(v).map(|v| per_var[v]))
        .collect())
}

/// Joint covariance of all variable pose blocks (their cross-covariances included), with the
/// variance factor of [`covariance`]: `σ̂0² (S⁻¹)` restricted to the poses' 6-dof rows and
/// columns, in the right tangent `[ρ; φ]` of each `T_ref_world`. Returns the offset of each
/// pose block in the matrix (`None` for constant blocks) and the `6k × 6k` matrix.
///
/// # Errors
/// See [`CovarianceError`].
pub fn joint_pose_covariance<M: CameraModel>(
    problem: &Problem<M>,
    options: &CovarianceOptions,
) -> Result<(Vec<Option<usize>>, DMatrix<f64>), CovarianceError> {
    let AtSolution {
        layout,
        variance_factor,
        factor,
        ..
    } = at_solution(problem, options)?;
    let nc = layout.n_cam_scalar;
    let vars: Vec<usize> = layout.pose_var.iter().filter_map(|&v| opt(v)).collect();
    let mut offsets = Vec::with_capacity(layout.pose_var.len());
    let mut k = 0;
    for &v in &layout.pose_var {
        offsets.push(opt(v).map(|_| {
            k += 1;
            6 * (k - 1)
        }));
    }
    let n = 6 * vars.len();
    let mut rhs = Mat::<f64>::zeros(nc, n);
    for (a, &v) in vars.iter().enumerate() {
        for i in 0..6 {
            rhs[(layout.var_offset[v] + i, 6 * a + i)] = 1.0;
        }
    }
    factor.solve_in_place(&mut rhs);
    let row = |a: usize, i: usize| layout.var_offset[vars[a]] + i;
    let mut c = DMatrix::from_fn(n, n, |r, q| rhs[(row(r / 6, r % 6), q)] * variance_factor);
    c = 0.5 * (&c + c.transpose());
    if !c.iter().all(|v| v.is_finite()) {
        return Err(CovarianceError::Singular);
    }
    Ok((offsets, c))
}

/// Marginal covariances of the pose and intrinsics blocks at the problem's current parameters
/// (normally the solution of [`crate::solve`]).
///
/// # Errors
/// See [`CovarianceError`].
pub fn covariance<M: CameraModel>(
    problem: &Problem<M>,
    options: &CovarianceOptions,
) -> Result<Precision, CovarianceError> {
    let AtSolution {
        layout,
        variance_factor,
        redundancy,
        factor,
        ..
    } = at_solution(problem, options)?;
    let nc = layout.n_cam_scalar;
    // Columns of S⁻¹ for every variable, solved a block at a time.
    let mut block_cov: Vec<DMatrix<f64>> = Vec::with_capacity(layout.var_dim.len());
    for (a, &d) in layout.var_dim.iter().enumerate() {
        let off = layout.var_offset[a];
        let mut rhs = Mat::<f64>::zeros(nc, d);
        for k in 0..d {
            rhs[(off + k, k)] = 1.0;
        }
        factor.solve_in_place(&mut rhs);
        let c = DMatrix::from_fn(d, d, |i, k| {
            0.5 * (rhs[(off + i, k)] + rhs[(off + k, i)]) * variance_factor
        });
        if !c.iter().all(|v| v.is_finite()) {
            return Err(CovarianceError::Singular);
        }
        block_cov.push(c);
    }
    let poses = layout
        .pose_var
        .iter()
        .map(|&v| opt(v).map(|v| block_cov[v].fixed_view::<6, 6>(0, 0).into_owned()))
        .collect();
    let intrinsics = layout
        .intr_var
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            opt(v).map(|v| {
                let n = problem.intrinsics[k].params.len();
                let o = layout.intr_sub[k];
                block_cov[v].view((o, o), (n, n)).into_owned()
            })
        })
        .collect();
    Ok(Precision {
        variance_factor,
        redundancy,
        poses,
        intrinsics,
    })
}
