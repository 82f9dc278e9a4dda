//! Evaluation of all residual blocks — cost, and residuals with loss-corrected Jacobians — in
//! parallel over observations (rayon), with every sum taken in a fixed order so that the result
//! does not depend on the thread count.
//!
//! Cost convention (Ceres, BAL): `½ Σ_obs ρ(|r|²) + ½ Σ_priors |r|²`.

use nalgebra::{Matrix2x3, Matrix2x6, Matrix6, Vector2, Vector3, Vector6};
use rayon::prelude::*;
use roverloc_geom::lie::Se3;

use crate::layout::Layout;
use crate::loss::{Corrector, Loss};
use crate::parameterization::{PoseParameterization, tangent_map};
use crate::problem::Problem;
use crate::residual::{CameraModel, pose_prior, reprojection};

/// The parameters being optimised.
#[derive(Clone, Debug)]
pub(crate) struct State {
    pub poses: Vec<Se3>,
    pub params: Vec<f64>,
    pub points: Vec<Vector3<f64>>,
}

impl State {
    pub(crate) fn from_problem<M: CameraModel>(problem: &Problem<M>) -> Self {
        Self {
            poses: problem.poses.iter().map(|p| p.T_ref_world).collect(),
            params: problem
                .intrinsics
                .iter()
                .flat_map(|k| k.params.iter().copied())
                .collect(),
            points: problem.points.iter().map(|p| p.p_world).collect(),
        }
    }

    pub(crate) fn write_back<M: CameraModel>(&self, problem: &mut Problem<M>, layout: &Layout) {
        for (p, t) in problem.poses.iter_mut().zip(&self.poses) {
            p.T_ref_world = *t;
        }
        for (i, k) in problem.intrinsics.iter_mut().enumerate() {
            let o = layout.intr_offset[i];
            let n = k.params.len();
            k.params.copy_from_slice(&self.params[o..o + n]);
        }
        for (p, q) in problem.points.iter_mut().zip(&self.points) {
            p.p_world = *q;
        }
    }
}

/// Per-observation linearisation (loss-corrected).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ObsLin {
    pub r: Vector2<f64>,
    pub J_point: Matrix2x3<f64>,
    /// ρ(|r|²) of the uncorrected residual.
    pub rho: f64,
}

/// All residuals and Jacobians at one point.
#[derive(Clone, Debug, Default)]
pub(crate) struct Linearization {
    pub obs: Vec<ObsLin>,
    /// Camera-side Jacobians `[J_pose (2×6) | J_params (2×n)]`, column-major,
    /// `layout.jcam_stride` values per observation.
    pub J_cam: Vec<f64>,
    pub prior_r: Vec<Vector6<f64>>,
    pub prior_J: Vec<Matrix6<f64>>,
    pub cost: f64,
}

/// Observations per parallel chunk (fixed, so sums do not depend on the thread count).
const CHUNK: usize = 256;

#[inline]
fn obs_inputs<'a, M: CameraModel>(
    problem: &'a Problem<M>,
    layout: &Layout,
    state: &'a State,
    o: usize,
) -> (&'a M, &'a [f64], &'a Se3, Option<&'a Se3>, &'a Vector3<f64>) {
    let obs = &problem.observations[o];
    let cam = &problem.cameras[obs.camera];
    let k = &problem.intrinsics[cam.intrinsics];
    let off = layout.intr_offset[cam.intrinsics];
    (
        &k.model,
        &state.params[off..off + k.params.len()],
        &state.poses[cam.pose],
        cam.T_cam_ref.as_ref(),
        &state.points[obs.point],
    )
}

fn prior_cost<M: CameraModel>(problem: &Problem<M>, state: &State) -> f64 {
    problem
        .pose_priors
        .iter()
        .map(|p| {
            let r = pose_prior::evaluate(&state.poses[p.pose], &p.T_ref_world, &p.sqrt_info, None);
            0.5 * r.norm_squared()
        })
        .sum()
}

/// The cost at `state` (no Jacobians).
pub(crate) fn cost<M: CameraModel>(
    problem: &Problem<M>,
    layout: &Layout,
    state: &State,
    loss: &Loss,
) -> f64 {
    let n = problem.observations.len();
    let chunks: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut s = 0.0;
            for o in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let (model, params, T, Tc, p) = obs_inputs(problem, layout, state, o);
                let obs = &problem.observations[o];
                let r = reprojection::evaluate(
                    model,
                    params,
                    T,
                    Tc,
                    p,
                    &obs.pixel,
                    obs.sqrt_info.as_ref(),
                    None,
                );
                s += loss.rho(r.norm_squared());
            }
            s
        })
        .collect();
    0.5 * chunks.iter().sum::<f64>() + prior_cost(problem, state)
}

/// Maps the right-perturbation pose columns `[J_ρ | J_φ]` of `J` (any number of rows) into the
/// coordinates of the pose parameterization (`parameterization.rs`).
fn map_pose_columns<const R: usize>(
    J: &mut nalgebra::SMatrix<f64, R, 6>,
    map: &(nalgebra::Matrix3<f64>, nalgebra::Matrix3<f64>),
) {
    let rho = J.fixed_view::<R, 3>(0, 0) * map.0;
    let phi = J.fixed_view::<R, 3>(0, 3) * map.1;
    J.fixed_view_mut::<R, 3>(0, 0).copy_from(&rho);
    J.fixed_view_mut::<R, 3>(0, 3).copy_from(&phi);
}

/// Residuals, loss-corrected Jacobians and the cost at `state`, into `lin`, with the pose
/// columns in the coordinates of `param`.
pub(crate) fn linearize<M: CameraModel>(
    problem: &Problem<M>,
    layout: &Layout,
    state: &State,
    loss: &Loss,
    param: PoseParameterization,
    lin: &mut Linearization,
) {
    let maps: Vec<_> = state.poses.iter().map(|T| tangent_map(param, T)).collect();
    let n = problem.observations.len();
    let stride = layout.jcam_stride;
    lin.obs.resize(n, ObsLin::default());
    lin.J_cam.resize(n * stride, 0.0);
    lin.obs
        .par_chunks_mut(CHUNK)
        .zip(lin.J_cam.par_chunks_mut(CHUNK * stride))
        .enumerate()
        .for_each(|(c, (obs_chunk, jc_chunk))| {
            for (i, (ol, jc)) in obs_chunk
                .iter_mut()
                .zip(jc_chunk.chunks_mut(stride))
                .enumerate()
            {
                let o = c * CHUNK + i;
                let (model, params, T, Tc, p) = obs_inputs(problem, layout, state, o);
                let obs = &problem.observations[o];
                let np = 2 * params.len();
                let jc = &mut jc[..12 + np];
                let mut J_pose = Matrix2x6::zeros();
                let mut r = reprojection::evaluate(
                    model,
                    params,
                    T,
                    Tc,
                    p,
                    &obs.pixel,
                    obs.sqrt_info.as_ref(),
                    Some((&mut J_pose, &mut ol.J_point, &mut jc[12..])),
                );
                if let Some(map) = &maps[problem.cameras[obs.camera].pose] {
                    map_pose_columns(&mut J_pose, map);
                }
                jc[..12].copy_from_slice(J_pose.as_slice());
                let s = r.norm_squared();
                let rho = loss.evaluate(s);
                ol.rho = rho[0];
                let corr = Corrector::new(s, rho);
                if !corr.is_identity() {
                    corr.correct_jacobians(&r, jc, &mut ol.J_point);
                    corr.correct_residual(&mut r);
                }
                ol.r = r;
            }
        });
    lin.prior_r.clear();
    lin.prior_J.clear();
    let mut prior = 0.0;
    for p in &problem.pose_priors {
        let mut j = Matrix6::zeros();
        let r = pose_prior::evaluate(
            &state.poses[p.pose],
            &p.T_ref_world,
            &p.sqrt_info,
            Some(&mut j),
        );
        if let Some(map) = &maps[p.pose] {
            map_pose_columns(&mut j, map);
        }
        prior += 0.5 * r.norm_squared();
        lin.prior_r.push(r);
        lin.prior_J.push(j);
    }
    let sums: Vec<f64> = lin
        .obs
        .par_chunks(CHUNK)
        .map(|c| c.iter().map(|o| o.rho).sum::<f64>())
        .collect();
    lin.cost = 0.5 * sums.iter().sum::<f64>() + prior;
}
