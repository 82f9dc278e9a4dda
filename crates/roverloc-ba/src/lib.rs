//! Sparse bundle adjustment for roverloc.
//!
//! Minimises `½ Σ ρ(|Σ^(−½)(π(T_cam_world · p_world) − pixel)|²) + ½ Σ |prior residuals|²` over
//! camera poses (SE(3), right perturbation or Ceres's additive angle-axis), intrinsics and points, with Levenberg–Marquardt in
//! Ceres's trust-region form, the points eliminated by the Schur complement, and the reduced
//! camera system solved by dense or sparse Cholesky (faer). Sources: Triggs et al. 2000
//! ("Bundle adjustment — a modern synthesis"), Agarwal et al. 2010 ("Bundle adjustment in the
//! large"), Ceres Solver's LM strategy.
//!
//! | module | holds |
//! |---|---|
//! | [`problem`] | the problem description: pose blocks, rigs, intrinsics, points, observations, priors |
//! | [`residual`] | the [`CameraModel`] contract, the BAL camera, reprojection and prior residuals |
//! | [`loss`] | Huber, Cauchy, soft-L1 and the Triggs correction |
//! | `layout` | variable numbering and the block structure of the reduced system |
//! | `evaluate` | residuals and Jacobians over all blocks (rayon) |
//! | `schur` | point elimination and back-substitution |
//! | `cholesky` | dense / sparse (reused symbolic) factorisation of the reduced system |
//! | `pcg` | block-Jacobi preconditioned conjugate gradients on the reduced system (option) |
//! | [`parameterization`] | how a step perturbs a pose block (right SE(3) or additive angle-axis) |
//! | `lm` | the Levenberg–Marquardt loop ([`solve`], [`SolverOptions`], [`Summary`]) |
//! | [`mod@covariance`] | σ̂0² and marginal camera covariances from the inverse Schur complement |
//! | [`io::bal`] | BAL files, plain or bzip2 |
//!
//! Conventions are roverloc's (`docs/CONVENTIONS.md`): `T_a_b` maps points from b into a, SE(3)
//! tangent `[ρ; φ]`, right perturbation, covariances in that tangent space. Results are
//! deterministic: one machine gives the same bits for any thread count.
//!
//! BAL dev set against Ceres 2.1 in the same session (`python bench/peers/ba_ceres.py`: 50
//! iterations at most, 1 thread, median CPU of 3 interleaved runs, costs scored by the shared
//! `score.py`; quiet 2-core machine), with the angle-axis pose parameterization that Ceres's
//! BAL setup uses ([`PoseParameterization`]):
//!
//! | problem | loss | final cost (steps) | Ceres (steps) | CPU ratio to Ceres |
//! |---|---|---|---|---|
//! | Ladybug 49-7776 | trivial | 1.334429e4 (32, converged) | 1.334432e4 (31) | 0.77 |
//! | Ladybug 49-7776 | Huber(1) | 7.648939e3 (50) | 7.649720e3 (30, converged) | 0.95 |
//! | Trafalgar 21-11315 | trivial | 3.037864e4 (8, converged) | 3.037865e4 (7) | 0.53 |
//! | Trafalgar 21-11315 | Huber(1) | 1.369897e4 (50) | 1.369897e4 (50) | 0.77 |
//! | Dubrovnik 3-7 | trivial | 1.349025e-2 (50) | 1.349025e-2 (50) | – |
//!
//! Two threads cut the wall time 1.5–1.9× (same bits).
//!
//! ```
//! use roverloc_ba::{SolverOptions, solve, io::bal::parse_bal};
//! // One camera at the origin looking down −Z (BAL), one point, two observations... a tiny
//! // problem just to show the calls.
//! let text = "1 1 1\n0 0 1.0 2.0\n0 0 0 0 0 0 500 0 0\n0.01 0.02 -5\n";
//! let mut problem = parse_bal(text).unwrap();
//! problem.poses[0].constant = true;
//! problem.intrinsics[0].constant = true;
//! let summary = solve(&mut problem, &SolverOptions::default()).unwrap();
//! assert!(summary.final_cost < 1e-12);
//! ```
#![allow(non_snake_case)]
#![deny(missing_docs)]

mod cholesky;
pub mod covariance;
mod evaluate;
pub mod io;
mod layout;
mod lm;
pub mod loss;
pub mod parameterization;
mod pcg;
pub mod problem;
pub mod residual;
mod schur;
#[cfg(test)]
mod testing;
#[cfg(test)]
mod tests;

pub use cholesky::LinearSolver;
pub use covariance::{
    CovarianceError, CovarianceOptions, Precision, covariance, joint_pose_covariance,
    point_covariances,
};
pub use lm::{IterationSummary, SolveError, SolverOptions, Summary, Termination, solve};
pub use loss::Loss;
pub use parameterization::PoseParameterization;
pub use pcg::PcgOptions;
pub use problem::{
    Camera, Intrinsics, Observation, Point, PoseBlock, PosePrior, Problem, ProblemError,
};
pub use residual::{BalCamera, CameraModel};
