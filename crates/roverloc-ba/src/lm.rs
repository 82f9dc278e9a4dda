//! Levenberg–Marquardt on the manifold with Ceres's trust-region schedule.
//!
//! Problem: minimise `F(x) = ½ Σ ρ(|r_i(x)|²) + ½ Σ |r_prior(x)|²` over pose blocks (SE(3),
//! right perturbation `T ⊞ δ = T·exp(δ)` or Ceres's additive angle-axis, `parameterization.rs`),
//! intrinsics and points (Euclidean `x + δ`).
//!
//! Method (Ceres `trust_region_minimizer.cc` + `levenberg_marquardt_strategy.cc`, the setup of
//! Agarwal et al. 2010 "Bundle adjustment in the large"):
//! 1. Linearise (robust losses folded in by the Triggs correction, `loss.rs`).
//! 2. Solve `(JᵀJ + D/Δ) δ = −Jᵀr` with the points eliminated (`schur.rs`, `cholesky.rs`), where
//!    `D_i = max(c_i, m·(1 + √c_i)²)` for the squared column norms `c_i` of `J` and
//!    `m = min_lm_diagonal` — Ceres's `diag(JᵀJ)` clamped in Jacobi-scaled coordinates.
//! 3. Step quality `q = (F(x) − F(x ⊞ δ)) / (−(Jδ)ᵀ(r + ½Jδ))`. If `q > min_relative_decrease`
//!    the step is taken and `Δ ← min(Δ / max(⅓, 1 − (2q − 1)³), Δ_max)`, `ν ← 2`; otherwise
//!    (or if the linear solve fails or the model predicts no decrease) `Δ ← Δ/ν`, `ν ← 2ν`.
//!    Initial `Δ = 10⁴`.
//! 4. Stop (converged) when `|ΔF| ≤ function_tolerance · F`, `max|g| ≤ gradient_tolerance`, or
//!    `|δ| ≤ parameter_tolerance · (|x| + parameter_tolerance)`; stop after `max_iterations`
//!    attempted steps (taken or not, as Ceres counts them) with [`Termination::MaxIterations`].
//!
//! Determinism: every reduction has a fixed order, so one machine gives the same bits for any
//! thread count. Failure modes: a non-finite initial cost is an error; a step that cannot be
//! computed shrinks the trust region; the trust region collapsing below its minimum ends the
//! solve as [`Termination::Failure`] with the last good parameters written back.

use std::time::Instant;

use nalgebra::{Vector3, Vector6};

use crate::cholesky::{LinearSolver, RcsSolver};
use crate::evaluate::{self, Linearization, State};
use crate::layout::{Layout, opt};
use crate::loss::Loss;
use crate::parameterization::{self, PoseParameterization};
use crate::pcg::PcgOptions;
use crate::problem::{Problem, ProblemError};
use crate::residual::CameraModel;
use crate::schur::Normal;

/// Options of [`solve`]. Defaults are Ceres's.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SolverOptions {
    /// Maximum number of attempted steps.
    pub max_iterations: usize,
    /// Robust loss on every observation (priors are never robustified).
    pub loss: Loss,
    /// Relative cost-change tolerance.
    pub function_tolerance: f64,
    /// Max-norm gradient tolerance.
    pub gradient_tolerance: f64,
    /// Relative step-size tolerance.
    pub parameter_tolerance: f64,
    /// Initial trust-region radius Δ (1/μ of the LM damping).
    pub initial_trust_region_radius: f64,
    /// Largest trust-region radius.
    pub max_trust_region_radius: f64,
    /// Smallest trust-region radius before giving up.
    pub min_trust_region_radius: f64,
    /// Step-quality threshold for accepting a step.
    pub min_relative_decrease: f64,
    /// Lower clamp of the (Jacobi-scaled) LM diagonal.
    pub min_lm_diagonal: f64,
    /// Upper clamp of the (Jacobi-scaled) LM diagonal.
    pub max_lm_diagonal: f64,
    /// Reduced camera system factorisation.
    pub linear_solver: LinearSolver,
    /// With [`LinearSolver::Auto`], the largest number of camera-side unknowns solved densely.
    pub dense_max_unknowns: usize,
    /// Worker threads; 0 uses rayon's global pool.
    pub num_threads: usize,
    /// Local parameterization of the pose blocks (`parameterization.rs`).
    pub pose_parameterization: PoseParameterization,
    /// Tolerance and iteration cap of [`LinearSolver::Iterative`].
    pub pcg: PcgOptions,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            loss: Loss::Trivial,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_trust_region_radius: 1e4,
            max_trust_region_radius: 1e16,
            min_trust_region_radius: 1e-32,
            min_relative_decrease: 1e-3,
            min_lm_diagonal: 1e-6,
            max_lm_diagonal: 1e32,
            linear_solver: LinearSolver::Auto,
            dense_max_unknowns: 600,
            num_threads: 0,
            pose_parameterization: PoseParameterization::RightSe3,
            pcg: PcgOptions::default(),
        }
    }
}

impl SolverOptions {
    /// Checks the options.
    ///
    /// # Errors
    /// [`SolveError::InvalidOptions`] naming the field.
    pub fn validate(&self) -> Result<(), SolveError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let bad = if !self.loss.is_valid() {
            Some("loss scale")
        } else if !(pos(self.initial_trust_region_radius)
            && pos(self.max_trust_region_radius)
            && self.min_trust_region_radius >= 0.0
            && self.initial_trust_region_radius <= self.max_trust_region_radius)
        {
            Some("trust region radius")
        } else if !(self.function_tolerance >= 0.0
            && self.gradient_tolerance >= 0.0
            && self.parameter_tolerance >= 0.0)
        {
            Some("tolerance")
        } else if !(pos(self.min_lm_diagonal) && self.min_lm_diagonal <= self.max_lm_diagonal) {
            Some("lm diagonal")
        } else {
            None
        };
        match bad {
            Some(field) => Err(SolveError::InvalidOptions { field }),
            None => Ok(()),
        }
    }
}

/// Errors of [`solve`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SolveError {
    /// The problem is malformed.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    /// An option is out of range.
    #[error("invalid solver option: {field}")]
    InvalidOptions {
        /// The offending option.
        field: &'static str,
    },
    /// The cost at the initial parameters is NaN or infinite.
    #[error("initial cost is not finite")]
    NonFiniteInitialCost,
    /// The thread pool could not be built.
    #[error("cannot build a thread pool of {0} threads")]
    ThreadPool(usize),
}

/// How the solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// A tolerance was met.
    Converged,
    /// The iteration limit was reached; the last accepted parameters are written back.
    MaxIterations,
    /// The trust region collapsed (no acceptable step could be found).
    Failure,
}

/// One attempted step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IterationSummary {
    /// Cost after the iteration (the accepted one).
    pub cost: f64,
    /// Whether the step was taken.
    pub step_taken: bool,
    /// Trust-region radius used for the step.
    pub trust_region_radius: f64,
    /// Step quality (NaN when the step could not be computed).
    pub relative_decrease: f64,
}

/// Result of [`solve`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Cost at the initial parameters (`½ Σ ρ(|r|²)`).
    pub initial_cost: f64,
    /// Cost at the returned parameters.
    pub final_cost: f64,
    /// Attempted steps.
    pub iterations: usize,
    /// Steps taken.
    pub successful_steps: usize,
    /// How it stopped.
    pub termination: Termination,
    /// Which linear solver ran.
    pub linear_solver: LinearSolver,
    /// Camera-side unknowns (size of the reduced system).
    pub reduced_unknowns: usize,
    /// All unknowns.
    pub unknowns: usize,
    /// Scalar residuals (2 per observation, 6 per prior).
    pub residuals: usize,
    /// Wall time of the solve, seconds.
    pub time_s: f64,
    /// Per attempted step.
    pub per_iteration: Vec<IterationSummary>,
}

/// Applies the step `(dc, dp)` to `state`.
pub(crate) fn apply_step<M: CameraModel>(
    problem: &Problem<M>,
    layout: &Layout,
    state: &State,
    dc: &[f64],
    dp: &[Vector3<f64>],
    param: PoseParameterization,
    out: &mut State,
) {
    out.clone_from(state);
    for (i, T) in out.poses.iter_mut().enumerate() {
        if let Some(v) = opt(layout.pose_var[i]) {
            let o = layout.var_offset[v];
            let d = Vector6::from_column_slice(&dc[o..o + 6]);
            *T = parameterization::plus(param, T, &d);
        }
    }
    for (i, k) in problem.intrinsics.iter().enumerate() {
        if let Some(v) = opt(layout.intr_var[i]) {
            let o = layout.var_offset[v] + layout.intr_sub[i];
            let po = layout.intr_offset[i];
            for j in 0..k.params.len() {
                out.params[po + j] += dc[o + j];
            }
        }
    }
    for (i, p) in out.points.iter_mut().enumerate() {
        if let Some(j) = opt(layout.point_var[i]) {
            *p += dp[j];
        }
    }
}

/// The model cost change `−(Jδ)ᵀ(r + ½Jδ)` (positive for a predicted decrease).
fn model_cost_change<M: CameraModel>(
    problem: &Problem<M>,
    layout: &Layout,
    lin: &Linearization,
    dc: &[f64],
    dp: &[Vector3<f64>],
) -> f64 {
    use rayon::prelude::*;
    let n = problem.observations.len();
    const CHUNK: usize = 256;
    let st = layout.jcam_stride;
    let parts: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut acc = 0.0;
            for o in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let ol = &lin.obs[o];
                let mut jd = nalgebra::Vector2::zeros();
                for e in layout.obs_entries[o] {
                    let Some(e) = opt(e) else { continue };
                    let v = layout.entry_var[e] as usize;
                    let dim = layout.var_dim[v];
                    let x = &dc[layout.var_offset[v]..][..dim];
                    let jc = &lin.J_cam[o * st + layout.entry_jstart[e] as usize..][..2 * dim];
                    for k in 0..dim {
                        jd.x += jc[2 * k] * x[k];
                        jd.y += jc[2 * k + 1] * x[k];
                    }
                }
                if let Some(j) = opt(layout.obs_point_var[o]) {
                    jd += ol.J_point * dp[j];
                }
                acc -= jd.dot(&(ol.r + 0.5 * jd));
            }
            acc
        })
        .collect();
    let mut total: f64 = parts.iter().sum();
    for (pi, &v) in layout.prior_var.iter().enumerate() {
        if let Some(v) = opt(v) {
            let d = Vector6::from_column_slice(&dc[layout.var_offset[v]..][..6]);
            let jd = lin.prior_J[pi] * d;
            total -= jd.dot(&(lin.prior_r[pi] + 0.5 * jd));
        }
    }
    total
}

fn state_norm(state: &State) -> f64 {
    let mut s = 0.0;
    for T in &state.poses {
        s += T.translation.norm_squared() + T.rotation.log().norm_squared();
    }
    s += state.params.iter().map(|v| v * v).sum::<f64>();
    s += state.points.iter().map(|p| p.norm_squared()).sum::<f64>();
    s.sqrt()
}

/// Solves `problem` in place: on return it holds the refined parameters (the last accepted
/// iterate, also when not converged).
///
/// # Errors
/// Invalid problem or options, or a non-finite initial cost.
pub fn solve<M: CameraModel>(
    problem: &mut Problem<M>,
    options: &SolverOptions,
) -> Result<Summary, SolveError> {
    problem.validate()?;
    options.validate()?;
    faer::set_global_parallelism(faer::Par::Seq);
    if options.num_threads > 0 {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(options.num_threads)
            .build()
            .map_err(|_| SolveError::ThreadPool(options.num_threads))?;
        pool.install(|| solve_inner(problem, options))
    } else {
        solve_inner(problem, options)
    }
}

fn solve_inner<M: CameraModel>(
    problem: &mut Problem<M>,
    options: &SolverOptions,
) -> Result<Summary, SolveError> {
    let t0 = Instant::now();
    let layout = Layout::new(problem);
    let used_solver = match options.linear_solver {
        LinearSolver::Auto if layout.n_cam_scalar > options.dense_max_unknowns => {
            LinearSolver::Sparse
        }
        LinearSolver::Auto => LinearSolver::Dense,
        other => other,
    };
    let mut rcs = match used_solver {
        LinearSolver::Iterative => RcsSolver::iterative(&layout, options.pcg),
        other => RcsSolver::new(&layout, other == LinearSolver::Sparse),
    };
    let loss = options.loss;
    let param = options.pose_parameterization;
    let mut state = State::from_problem(problem);
    let mut candidate = state.clone();
    let mut lin = Linearization::default();
    let mut normal = Normal::default();
    evaluate::linearize(problem, &layout, &state, &loss, param, &mut lin);
    let initial_cost = lin.cost;
    if !initial_cost.is_finite() {
        return Err(SolveError::NonFiniteInitialCost);
    }
    normal.build(&layout, &lin);
    let mut cost = initial_cost;
    let mut radius = options.initial_trust_region_radius;
    let mut decrease_factor = 2.0;
    let mut iterations = 0;
    let mut successful_steps = 0;
    let mut per_iteration = Vec::new();
    let n_unknowns = layout.n_unknowns();
    let mut damp = vec![0.0; n_unknowns];
    let termination = loop {
        let gmax = normal
            .g_cam
            .iter()
            .map(|v| v.abs())
            .chain(normal.g_pt.iter().flat_map(|g| g.iter().map(|v| v.abs())))
            .fold(0.0f64, f64::max);
        if gmax <= options.gradient_tolerance {
            break Termination::Converged;
        }
        if iterations >= options.max_iterations {
            break Termination::MaxIterations;
        }
        if radius < options.min_trust_region_radius {
            break Termination::Failure;
        }
        iterations += 1;
        for (d, &c) in damp.iter_mut().zip(&normal.col_norm2) {
            // Ceres: diag of the Jacobi-scaled JᵀJ, clamped, divided by Δ; back in unscaled
            // coordinates (scale 1/(1+√c)).
            let s = 1.0 + c.sqrt();
            let scaled = (c / (s * s)).clamp(options.min_lm_diagonal, options.max_lm_diagonal);
            *d = scaled * s * s / radius;
        }
        let step = if normal.reduce(&layout, &damp) {
            rcs.solve(&normal.s, &normal.rhs).map(|dc| {
                let dp = normal.back_substitute(&layout, &dc);
                (dc, dp)
            })
        } else {
            None
        };
        let mut record = IterationSummary {
            cost,
            step_taken: false,
            trust_region_radius: radius,
            relative_decrease: f64::NAN,
        };
        let accepted = match step {
            None => false,
            Some((dc, dp)) => {
                let model = model_cost_change(problem, &layout, &lin, &dc, &dp);
                if !(model > 0.0 && model.is_finite()) {
                    false
                } else {
                    let step_norm = (dc.iter().map(|v| v * v).sum::<f64>()
                        + dp.iter().map(|p| p.norm_squared()).sum::<f64>())
                    .sqrt();
                    let xn = state_norm(&state);
                    if step_norm <= options.parameter_tolerance * (xn + options.parameter_tolerance)
                    {
                        per_iteration.push(record);
                        break Termination::Converged;
                    }
                    apply_step(problem, &layout, &state, &dc, &dp, param, &mut candidate);
                    let new_cost = evaluate::cost(problem, &layout, &candidate, &loss);
                    let q = (cost - new_cost) / model;
                    record.relative_decrease = q;
                    let f_converged = new_cost.is_finite()
                        && (cost - new_cost).abs() <= options.function_tolerance * cost;
                    if new_cost.is_finite() && (q > options.min_relative_decrease || f_converged) {
                        std::mem::swap(&mut state, &mut candidate);
                        successful_steps += 1;
                        cost = new_cost;
                        record.cost = cost;
                        record.step_taken = true;
                        if f_converged {
                            per_iteration.push(record);
                            break Termination::Converged;
                        }
                        radius = (radius / (1.0f64 / 3.0).max(1.0 - (2.0 * q - 1.0).powi(3)))
                            .min(options.max_trust_region_radius);
                        decrease_factor = 2.0;
                        true
                    } else {
                        false
                    }
                }
            }
        };
        tracing::debug!(
            iteration = iterations,
            cost = record.cost,
            radius = record.trust_region_radius,
            relative_decrease = record.relative_decrease,
            taken = record.step_taken,
            "lm step"
        );
        per_iteration.push(record);
        if accepted {
            evaluate::linearize(problem, &layout, &state, &loss, param, &mut lin);
            cost = lin.cost;
            normal.build(&layout, &lin);
        } else {
            radius /= decrease_factor;
            decrease_factor *= 2.0;
        }
    };
    state.write_back(problem, &layout);
    Ok(Summary {
        initial_cost,
        final_cost: cost,
        iterations,
        successful_steps,
        termination,
        linear_solver: used_solver,
        reduced_unknowns: layout.n_cam_scalar,
        unknowns: n_unknowns,
        residuals: 2 * problem.observations.len() + 6 * problem.pose_priors.len(),
        time_s: t0.elapsed().as_secs_f64(),
        per_iteration,
    })
}
