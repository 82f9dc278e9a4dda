//! Multiview block adjustment of one station with the joint-angle poses as
//! pseudo-observations (seed 002 §4.2, eqs. 8–15), and the seed's comparison methods on the
//! same tie points.
//!
//! Problem: the Navcam poses on the mast, `T_rover_navcam_l` of every pair, from the mast
//! chain at the telemetered joint angles (σ 0.3°) are too imprecise for terrain mapping;
//! refine them with the tie points linking all Navcam pairs and the body-fixed Hazcam pair.
//!
//! Method (the station frame is the rover frame):
//! - Unknowns: one pose block per camera pair (`T_navcam_l_rover`, `T_hazcam_l_rover`; the
//!   right cameras ride on them with the calibrated, fixed stereo extrinsics) and the tie
//!   points. Image observations have covariance `σ_px² I` (σ_px 0.2 px, seed 002).
//! - **Proposed** (eqs. 10–12): a pose prior per Navcam pair at the mast chain's pose, with
//!   the joint-angle covariance propagated through the chain, `Σ = J Σ_θ Jᵀ + Σ_reg` (J by
//!   central differences in the prior's right tangent space; `Σ_reg` a small mast-calibration
//!   term that keeps it invertible); a pose prior on the Hazcam at its calibrated mount
//!   (σ φ/ω/κ = 0.1°/0.06°/0.06° about the camera's y/x/z axes, position σ
//!   [`AdjustOptions::hazcam_position_sigma_m`], an assumption: the seed gives none).
//! - **BA+Geometry** (seed: eq. 8 with the pseudo-observation matrix set to zero): no priors;
//!   the Hazcam pair is held at its calibration (the datum); Navcam pairs not linked to it
//!   through tie points cannot be adjusted and keep their chain pose (`adjusted = false`).
//! - **Classical-TR**: the chain pose itself.
//! - Solver: [`roverloc_ba::solve`] (LM). Outliers: a first robust (Huber) solve of the
//!   proposed problem; observations with a reprojection error above
//!   `max(outlier_floor_px, outlier_factor · RMS)` are dropped, and all methods then solve the
//!   same cleaned tie points with plain least squares. σ̂0 (eq. 14, in pixels: `σ_px·√(vf)`)
//!   and the pose covariances (eq. 15) come from [`roverloc_ba::covariance()`].
//!
//! Conventions: `T_a_b` maps frame b into frame a; pose covariances are 6×6 in the right
//! tangent space `[ρ; φ]`; reported `T_rover_navcam_l` covariances are in its own right
//! tangent (camera axes). Failure modes: [`NavError`] for an invalid problem or a singular
//! normal matrix; a station without a Hazcam pair, or with fewer than
//! [`AdjustOptions::min_hazcam_ties`] tie points linking it to the Navcams, leaves the Hazcam
//! out and has no BA+Geometry result.

use std::time::Instant;

use nalgebra::{Matrix3, Matrix6, Vector2, Vector3};
use roverloc_ba::problem::Camera as BaCamera;
use roverloc_ba::{
    CovarianceOptions, Intrinsics, Loss, Observation, Point, PoseBlock, PosePrior, Problem,
    SolverOptions,
};
use roverloc_data::Station;
use roverloc_geom::camera::CameraModel;
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::RoverModel;

use crate::NavError;
use crate::camera_model::FixedCamera;
use crate::station_ties::{CameraRole, StationTies};

/// The methods compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdjustMethod {
    /// Joint-angle poses only.
    ClassicalTr,
    /// Bundle adjustment without pseudo-observations.
    BaGeometry,
    /// Bundle adjustment with pseudo-observations (seed 002).
    Proposed,
}

impl AdjustMethod {
    /// Every method, in the order of seed 002's Table I.
    pub const ALL: [AdjustMethod; 3] = [
        AdjustMethod::ClassicalTr,
        AdjustMethod::BaGeometry,
        AdjustMethod::Proposed,
    ];

    /// Key used in files (`classical_tr`, `ba_geometry`, `proposed`).
    pub fn key(self) -> &'static str {
        match self {
            AdjustMethod::ClassicalTr => "classical_tr",
            AdjustMethod::BaGeometry => "ba_geometry",
            AdjustMethod::Proposed => "proposed",
        }
    }
}

/// Options of [`adjust_station`].
#[derive(Debug, Clone, PartialEq)]
pub struct AdjustOptions {
    /// Joint-angle precision σ_r, radians (seed 002: 0.3°).
    pub joint_sigma_rad: f64,
    /// Hazcam attitude precision (φ about camera y, ω about x, κ about z), radians
    /// (seed 002: 0.1°, 0.06°, 0.06°).
    pub hazcam_sigma_rad: [f64; 3],
    /// Hazcam position precision, metres (assumption).
    pub hazcam_position_sigma_m: f64,
    /// Mast calibration term added to the chain covariance: position σ, metres.
    pub mast_position_sigma_m: f64,
    /// Mast calibration term: rotation σ, radians.
    pub mast_rotation_sigma_rad: f64,
    /// Image-point precision σ_p, pixels (seed 002: 0.2 px).
    pub pixel_sigma_px: f64,
    /// LM iterations.
    pub max_iterations: usize,
    /// Outlier threshold: at least this many pixels …
    pub outlier_floor_px: f64,
    /// … or this many times the RMS reprojection error of the robust solve.
    pub outlier_factor: f64,
    /// Fewest tie points linking the Navcams to the Hazcam for the Hazcam to enter the
    /// adjustment; with fewer, its observations are left out (a handful of links cannot be
    /// told from mismatches) and BA+Geometry, which needs it as the datum, is not run.
    pub min_hazcam_ties: usize,
}

impl Default for AdjustOptions {
    fn default() -> Self {
        Self {
            joint_sigma_rad: 0.3f64.to_radians(),
            hazcam_sigma_rad: [
                0.1f64.to_radians(),
                0.06f64.to_radians(),
                0.06f64.to_radians(),
            ],
            hazcam_position_sigma_m: 0.5e-3,
            mast_position_sigma_m: 0.1e-3,
            mast_rotation_sigma_rad: 2e-5,
            pixel_sigma_px: 0.2,
            max_iterations: 30,
            outlier_floor_px: 1.0,
            outlier_factor: 3.0,
            min_hazcam_ties: 8,
        }
    }
}

/// The refined pose of one Navcam pair.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairPose {
    /// Pair index (from the station file).
    pub index: usize,
    /// `T_rover_navcam_l`.
    #[serde(with = "crate::station_products::se3_serde")]
    pub T_rover_navcam_l: Se3,
    /// Its 6×6 covariance (right tangent `[ρ; φ]`, camera axes), when estimated.
    pub covariance: Option<Matrix6<f64>>,
    /// Whether the method changed the pose (false: the chain pose was kept).
    pub adjusted: bool,
}

impl PairPose {
    /// σ of the camera position along the rover axes, metres.
    pub fn position_sigma_rover_m(&self) -> Option<Vector3<f64>> {
        let c = self.covariance?;
        let r = self.T_rover_navcam_l.r();
        let p: Matrix3<f64> = r * c.fixed_view::<3, 3>(0, 0) * r.transpose();
        Some(Vector3::new(p[(0, 0)], p[(1, 1)], p[(2, 2)]).map(f64::sqrt))
    }

    /// σ of the attitude about the camera axes x, y, z, radians.
    pub fn rotation_sigma_rad(&self) -> Option<Vector3<f64>> {
        let c = self.covariance?;
        Some(Vector3::new(c[(3, 3)], c[(4, 4)], c[(5, 5)]).map(f64::sqrt))
    }
}

/// Result of one method.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MethodResult {
    /// The method.
    pub method: AdjustMethod,
    /// Per Navcam pair.
    pub pairs: Vec<PairPose>,
    /// Refined `T_rover_hazcam_l`, if the station has a Hazcam pair.
    #[serde(with = "crate::station_products::se3_serde::option")]
    pub T_rover_hazcam_l: Option<Se3>,
    /// σ̂0 in pixels (eq. 14), for the adjustments.
    pub sigma0_px: Option<f64>,
    /// RMS reprojection error over the observations, pixels.
    pub rms_px: Option<f64>,
    /// Image observations used.
    pub observations: usize,
    /// Tie points used.
    pub points: usize,
    /// LM iterations.
    pub iterations: usize,
    /// Seconds (problem set-up, solve and covariance).
    pub time_s: f64,
}

/// The three methods on one station.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Adjustment {
    /// Classical-TR.
    pub classical_tr: MethodResult,
    /// BA+Geometry (`None` without a Hazcam pair or with too few Navcam–Hazcam ties).
    pub ba_geometry: Option<MethodResult>,
    /// Whether the Hazcam entered the adjustment ([`AdjustOptions::min_hazcam_ties`]).
    pub hazcam_used: bool,
    /// The proposed method.
    pub proposed: MethodResult,
    /// Observations rejected as outliers.
    pub rejected_observations: usize,
    /// `T_rover_cam` of every image of the setup under the proposed method.
    #[serde(with = "crate::station_products::se3_serde::vec")]
    pub T_rover_cam: Vec<Se3>,
    /// Covariance of each image's pose block under the proposed method (right tangent of
    /// `T_cam_rover`).
    pub pose_covariance: Vec<Option<Matrix6<f64>>>,
    /// Joint covariance of all camera-pair pose blocks under the proposed method, cross
    /// covariances included (`6·blocks` square, block `b` at rows `6b..6b+6`, right tangent of
    /// its left camera's `T_cam_rover`); `None` when it could not be computed. The tie points
    /// bind the blocks into one network, so their errors are strongly correlated: a common
    /// rotation of the whole block is what remains of the joint-angle errors.
    #[serde(default)]
    pub block_covariance: Option<nalgebra::DMatrix<f64>>,
}

impl Adjustment {
    /// The result of a method.
    pub fn method(&self, m: AdjustMethod) -> Option<&MethodResult> {
        match m {
            AdjustMethod::ClassicalTr => Some(&self.classical_tr),
            AdjustMethod::BaGeometry => self.ba_geometry.as_ref(),
            AdjustMethod::Proposed => Some(&self.proposed),
        }
    }
}

/// Covariance of the mast-chain pose `T_navcam_l_rover(θ)` in its right tangent space:
/// `J Σ_θ Jᵀ + Σ_reg`.
pub fn chain_prior_covariance(
    rig: &RoverModel,
    joint_angles: &[f64],
    opts: &AdjustOptions,
) -> Result<Matrix6<f64>, NavError> {
    let T = |a: &[f64]| {
        rig.T_rover_navcam_l(a)
            .map(|t| t.inverse())
            .map_err(|e| NavError::Mast {
                pair: usize::MAX,
                what: e.to_string(),
            })
    };
    let T0 = T(joint_angles)?;
    let h = 1e-6;
    let mut cov = Matrix6::zeros();
    for j in 0..joint_angles.len() {
        let (mut a, mut b) = (joint_angles.to_vec(), joint_angles.to_vec());
        a[j] += h;
        b[j] -= h;
        let d = (T(&a)?.minus(&T0) - T(&b)?.minus(&T0)) / (2.0 * h);
        cov += d * d.transpose() * opts.joint_sigma_rad.powi(2);
    }
    for k in 0..3 {
        cov[(k, k)] += opts.mast_position_sigma_m.powi(2);
        cov[(k + 3, k + 3)] += opts.mast_rotation_sigma_rad.powi(2);
    }
    Ok(cov)
}

/// Prior covariance of `T_hazcam_l_rover` (right tangent) from the calibration precision
/// given about the camera axes.
pub fn hazcam_prior_covariance(T_rover_hazcam_l: &Se3, opts: &AdjustOptions) -> Matrix6<f64> {
    // In the right tangent of T_rover_cam (camera axes): position isotropic, rotation
    // φ (y), ω (x), κ (z).
    let [phi, omega, kappa] = opts.hazcam_sigma_rad;
    let p2 = opts.hazcam_position_sigma_m.powi(2);
    let c = Matrix6::from_diagonal(&nalgebra::Vector6::new(
        p2,
        p2,
        p2,
        omega * omega,
        phi * phi,
        kappa * kappa,
    ));
    // (T exp(δ))⁻¹ = T⁻¹ exp(−Ad_T δ): the inverse's tangent covariance is Ad_T Σ Ad_Tᵀ.
    let ad = T_rover_hazcam_l.adjoint();
    let m = ad * c * ad.transpose();
    0.5 * (m + m.transpose())
}

/// Covariance of `T_rover_cam` (its right tangent) from that of `T_cam_rover`.
pub fn inverse_covariance(T_cam_rover: &Se3, cov: &Matrix6<f64>) -> Matrix6<f64> {
    let ad = T_cam_rover.adjoint();
    let m = ad * cov * ad.transpose();
    0.5 * (m + m.transpose())
}

struct Built {
    problem: Problem<FixedCamera>,
    /// (point index in ties, observation index in the point) per problem observation.
    obs_source: Vec<(usize, usize)>,
    /// Problem camera of each setup image.
    camera_of_image: Vec<usize>,
}

/// Union–find over camera-pair blocks linked by the used tie points; returns the blocks in
/// the component of `root`.
fn connected_to(ties: &StationTies, used: &[Vec<bool>], root: usize) -> Vec<bool> {
    let n = ties.setup.blocks();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for (k, pt) in ties.points.iter().enumerate() {
        let blocks: Vec<usize> = pt
            .observations
            .iter()
            .enumerate()
            .filter(|(o, _)| used[k][*o])
            .map(|(_, (i, _))| ties.setup.block_of(*i))
            .collect();
        for w in blocks.windows(2) {
            let (a, b) = (find(&mut parent, w[0]), find(&mut parent, w[1]));
            parent[a] = b;
        }
    }
    let r = find(&mut parent, root);
    (0..n).map(|b| find(&mut parent, b) == r).collect()
}

fn build(
    ties: &StationTies,
    used: &[Vec<bool>],
    station: &Station,
    rig: &RoverModel,
    method: AdjustMethod,
    opts: &AdjustOptions,
) -> Result<Built, NavError> {
    let setup = &ties.setup;
    let nb = setup.blocks();
    let hazcam_block = setup.has_hazcam.then_some(setup.navcam_pairs);
    let mut problem: Problem<FixedCamera> = Problem::default();
    // Intrinsics: one per image (fixed).
    for im in &setup.images {
        problem.intrinsics.push(Intrinsics {
            model: FixedCamera(im.camera.clone()),
            params: vec![],
            constant: true,
        });
    }
    let free: Vec<bool> = match (method, hazcam_block) {
        (AdjustMethod::BaGeometry, Some(h)) => {
            let mut c = connected_to(ties, used, h);
            c[h] = false;
            c
        }
        _ => vec![true; nb],
    };
    // Pose blocks: the left camera's pose T_cam_rover.
    let mut block_T = vec![Se3::identity(); nb];
    for (i, im) in setup.images.iter().enumerate() {
        if matches!(im.role, CameraRole::NavcamL | CameraRole::HazcamL) {
            block_T[setup.block_of(i)] = im.T_rover_cam.inverse();
        }
    }
    for (b, T) in block_T.iter().enumerate() {
        problem.poses.push(PoseBlock {
            T_ref_world: *T,
            constant: !free[b],
        });
    }
    let T_l_r = [rig.T_navcam_l_navcam_r(), rig.T_hazcam_l_hazcam_r()];
    let mut camera_of_image = Vec::with_capacity(setup.images.len());
    for (i, im) in setup.images.iter().enumerate() {
        let T_cam_ref = match im.role {
            CameraRole::NavcamL | CameraRole::HazcamL => None,
            CameraRole::NavcamR => Some(T_l_r[0].inverse()),
            CameraRole::HazcamR => Some(T_l_r[1].inverse()),
        };
        camera_of_image.push(problem.cameras.len());
        problem.cameras.push(BaCamera {
            pose: setup.block_of(i),
            intrinsics: i,
            T_cam_ref,
        });
    }
    if method == AdjustMethod::Proposed {
        for (k, p) in station.navcam_pairs.iter().enumerate() {
            let cov =
                chain_prior_covariance(rig, &p.joint_angles_rad, opts).map_err(|e| match e {
                    NavError::Mast { what, .. } => NavError::Mast {
                        pair: p.index,
                        what,
                    },
                    e => e,
                })?;
            problem.pose_priors.push(
                PosePrior::new(k, block_T[k], &cov)
                    .map_err(|e| NavError::Problem(e.to_string()))?,
            );
        }
        if let Some(h) = hazcam_block {
            let cov = hazcam_prior_covariance(&block_T[h].inverse(), opts);
            problem.pose_priors.push(
                PosePrior::new(h, block_T[h], &cov)
                    .map_err(|e| NavError::Problem(e.to_string()))?,
            );
        }
    }
    let w = nalgebra::Matrix2::identity() / opts.pixel_sigma_px;
    let mut obs_source = Vec::new();
    // Observations in free blocks, and (BA+Geometry) in the fixed Hazcam, which ties the
    // points to the datum.
    let keep = |i: usize| {
        let b = setup.block_of(i);
        free[b] || (method == AdjustMethod::BaGeometry && Some(b) == hazcam_block)
    };
    for (k, pt) in ties.points.iter().enumerate() {
        let obs: Vec<usize> = (0..pt.observations.len())
            .filter(|&o| used[k][o] && keep(pt.observations[o].0))
            .collect();
        let in_free = obs
            .iter()
            .any(|&o| free[setup.block_of(pt.observations[o].0)]);
        if obs.len() < 2 || !in_free {
            continue;
        }
        let j = problem.points.len();
        problem.points.push(Point {
            p_world: pt.p_rover,
            constant: false,
        });
        for &o in &obs {
            let (i, px) = pt.observations[o];
            problem.observations.push(Observation {
                camera: camera_of_image[i],
                point: j,
                pixel: px,
                sqrt_info: Some(w),
            });
            obs_source.push((k, o));
        }
    }
    problem
        .validate()
        .map_err(|e| NavError::Problem(e.to_string()))?;
    Ok(Built {
        problem,
        obs_source,
        camera_of_image,
    })
}

/// Reprojection error of every problem observation, pixels.
fn residuals_px(p: &Problem<FixedCamera>) -> Vec<f64> {
    p.observations
        .iter()
        .map(|o| {
            let cam = &p.cameras[o.camera];
            let T = p.T_cam_world(o.camera);
            let pc = T.transform_point(&p.points[o.point].p_world);
            match p.intrinsics[cam.intrinsics].model.0.project(&pc) {
                Some(q) => (q - o.pixel).norm(),
                None => f64::INFINITY,
            }
        })
        .collect()
}

/// A solved method: its result, the problem at the solution, the pose-block covariances and
/// (when asked for) their joint covariance.
type Solved = (
    MethodResult,
    Built,
    Vec<Option<Matrix6<f64>>>,
    Option<nalgebra::DMatrix<f64>>,
);

/// The joint covariance of all pose blocks (constant blocks: zero rows and columns).
fn joint_block_covariance(p: &Problem<FixedCamera>) -> Option<nalgebra::DMatrix<f64>> {
    match roverloc_ba::joint_pose_covariance(p, &CovarianceOptions::default()) {
        Ok((offsets, c)) => {
            let n = p.poses.len();
            let mut out = nalgebra::DMatrix::zeros(6 * n, 6 * n);
            for (a, oa) in offsets.iter().enumerate() {
                for (b, ob) in offsets.iter().enumerate() {
                    if let (Some(oa), Some(ob)) = (oa, ob) {
                        out.view_mut((6 * a, 6 * b), (6, 6))
                            .copy_from(&c.view((*oa, *ob), (6, 6)));
                    }
                }
            }
            Some(out)
        }
        Err(e) => {
            tracing::warn!("no joint pose covariance: {e}");
            None
        }
    }
}

fn solve_method(
    ties: &StationTies,
    used: &[Vec<bool>],
    station: &Station,
    rig: &RoverModel,
    method: AdjustMethod,
    opts: &AdjustOptions,
    want_cov: bool,
) -> Result<Solved, NavError> {
    let t0 = Instant::now();
    let mut b = build(ties, used, station, rig, method, opts)?;
    let sopts = SolverOptions {
        max_iterations: opts.max_iterations,
        num_threads: 1,
        ..SolverOptions::default()
    };
    let free_blocks = b.problem.poses.iter().filter(|p| !p.constant).count();
    let mut joint = None;
    let (summary_iters, sigma0, cov) = if b.problem.observations.is_empty() || free_blocks == 0 {
        (0, None, vec![None; b.problem.poses.len()])
    } else {
        let s = roverloc_ba::solve(&mut b.problem, &sopts)
            .map_err(|e| NavError::Problem(e.to_string()))?;
        let (sigma0, cov) = if want_cov {
            match roverloc_ba::covariance(&b.problem, &CovarianceOptions::default()) {
                Ok(p) => {
                    joint = joint_block_covariance(&b.problem);
                    (
                        Some(opts.pixel_sigma_px * p.variance_factor.sqrt()),
                        p.poses,
                    )
                }
                Err(e) => {
                    tracing::warn!("{}: no covariance: {e}", method.key());
                    (None, vec![None; b.problem.poses.len()])
                }
            }
        } else {
            (None, vec![None; b.problem.poses.len()])
        };
        (s.iterations, sigma0, cov)
    };
    let res = residuals_px(&b.problem);
    let rms = (!res.is_empty())
        .then(|| (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt());
    let pairs = station
        .navcam_pairs
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let T = b.problem.poses[k].T_ref_world;
            let adjusted = !b.problem.poses[k].constant;
            PairPose {
                index: p.index,
                T_rover_navcam_l: T.inverse(),
                covariance: cov[k].map(|c| inverse_covariance(&T, &c)),
                adjusted,
            }
        })
        .collect();
    let T_rover_hazcam_l = ties.setup.has_hazcam.then(|| {
        b.problem.poses[ties.setup.navcam_pairs]
            .T_ref_world
            .inverse()
    });
    let result = MethodResult {
        method,
        pairs,
        T_rover_hazcam_l,
        sigma0_px: sigma0,
        rms_px: rms,
        observations: b.problem.observations.len(),
        points: b.problem.points.len(),
        iterations: summary_iters,
        time_s: t0.elapsed().as_secs_f64(),
    };
    Ok((result, b, cov, joint))
}

/// Runs Classical-TR, BA+Geometry and the proposed method on the tie points of a station
/// (module doc).
///
/// # Errors
/// [`NavError`] for invalid joint angles or an invalid problem.
pub fn adjust_station(
    ties: &StationTies,
    station: &Station,
    rig: &RoverModel,
    opts: &AdjustOptions,
) -> Result<Adjustment, NavError> {
    let t0 = Instant::now();
    let mut used: Vec<Vec<bool>> = ties
        .points
        .iter()
        .map(|p| vec![p.for_adjustment; p.observations.len()])
        .collect();
    // The Hazcam link must be strong enough to be trusted.
    let hazcam_ties = |used: &[Vec<bool>]| {
        ties.points
            .iter()
            .zip(used)
            .filter(|(p, u)| {
                let blocks: Vec<usize> = p
                    .observations
                    .iter()
                    .zip(u.iter())
                    .filter(|(_, u)| **u)
                    .map(|((i, _), _)| ties.setup.block_of(*i))
                    .collect();
                blocks.contains(&ties.setup.navcam_pairs)
                    && blocks.iter().any(|b| *b < ties.setup.navcam_pairs)
            })
            .count()
    };
    let drop_hazcam = |used: &mut [Vec<bool>]| {
        for (p, u) in ties.points.iter().zip(used.iter_mut()) {
            for ((i, _), u) in p.observations.iter().zip(u.iter_mut()) {
                if ties.setup.block_of(*i) == ties.setup.navcam_pairs {
                    *u = false;
                }
            }
        }
    };
    let mut use_hazcam = ties.setup.has_hazcam && hazcam_ties(&used) >= opts.min_hazcam_ties;
    if ties.setup.has_hazcam && !use_hazcam {
        drop_hazcam(&mut used);
    }
    // Robust first pass of the proposed problem, then outlier removal.
    let mut b = build(ties, &used, station, rig, AdjustMethod::Proposed, opts)?;
    let mut rejected = 0;
    if !b.problem.observations.is_empty() {
        let sopts = SolverOptions {
            max_iterations: opts.max_iterations,
            loss: Loss::Huber(2.0),
            num_threads: 1,
            ..SolverOptions::default()
        };
        roverloc_ba::solve(&mut b.problem, &sopts).map_err(|e| NavError::Problem(e.to_string()))?;
        let res = residuals_px(&b.problem);
        let mut sorted: Vec<f64> = res.iter().copied().filter(|r| r.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        // Robust RMS from the median (1.4826 · MAD of a 2-D error ≈ 1.18 · median norm).
        let med = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let thr = opts.outlier_floor_px.max(opts.outlier_factor * 1.2 * med);
        for (r, &(k, o)) in res.iter().zip(&b.obs_source) {
            if (r.is_nan() || *r > thr) && used[k][o] {
                used[k][o] = false;
                rejected += 1;
            }
        }
    }
    if use_hazcam && hazcam_ties(&used) < opts.min_hazcam_ties {
        use_hazcam = false;
        drop_hazcam(&mut used);
    }
    let time_robust = t0.elapsed().as_secs_f64();
    let (mut proposed, built, cov, block_covariance) = solve_method(
        ties,
        &used,
        station,
        rig,
        AdjustMethod::Proposed,
        opts,
        true,
    )?;
    proposed.time_s += time_robust;
    let ba_geometry = if use_hazcam {
        Some(
            solve_method(
                ties,
                &used,
                station,
                rig,
                AdjustMethod::BaGeometry,
                opts,
                true,
            )?
            .0,
        )
    } else {
        None
    };
    let tc = Instant::now();
    let classical = MethodResult {
        method: AdjustMethod::ClassicalTr,
        pairs: station
            .navcam_pairs
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let T = ties.setup.images[2 * k].T_rover_cam;
                let cov = chain_prior_covariance(rig, &p.joint_angles_rad, opts)
                    .ok()
                    .map(|c| inverse_covariance(&T.inverse(), &c));
                PairPose {
                    index: p.index,
                    T_rover_navcam_l: T,
                    covariance: cov,
                    adjusted: false,
                }
            })
            .collect(),
        T_rover_hazcam_l: ties.setup.has_hazcam.then(|| rig.T_rover_hazcam_l()),
        sigma0_px: None,
        rms_px: None,
        observations: 0,
        points: 0,
        iterations: 0,
        time_s: tc.elapsed().as_secs_f64(),
    };
    let T_rover_cam = ties
        .setup
        .images
        .iter()
        .enumerate()
        .map(|(i, _)| {
            built
                .problem
                .T_cam_world(built.camera_of_image[i])
                .inverse()
        })
        .collect();
    let pose_covariance = (0..ties.setup.images.len())
        .map(|i| cov[ties.setup.block_of(i)])
        .collect();
    Ok(Adjustment {
        classical_tr: classical,
        ba_geometry,
        proposed,
        rejected_observations: rejected,
        hazcam_used: use_hazcam,
        T_rover_cam,
        pose_covariance,
        block_covariance,
    })
}

/// Errors of one pair's pose against the truth: position error δ (m) and the rotation angle
/// of `R_est · R_trueᵀ` (rad).
pub fn pose_errors(est: &Se3, truth: &Se3) -> (f64, f64) {
    (
        (est.translation - truth.translation).norm(),
        (est.rotation * truth.rotation.inverse()).angle(),
    )
}

/// Pixel of a point in an image of the setup at the given pose (for reports and tests).
pub fn project_in(
    camera: &roverloc_geom::camera::Camera,
    T_rover_cam: &Se3,
    p: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    camera.project(&T_rover_cam.inverse().transform_point(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::station_ties::{StationSetup, StationTies, TiePoint, TieStats, intersect};
    use nalgebra::Vector3;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal};
    use roverloc_data::{HazcamPair, NavcamPair, Station, Telemetry};

    /// A station of three Navcam pairs and the Hazcam over flat ground with exact image
    /// points (plus 0.2 px noise) at the true poses and joint-angle telemetry off by ~0.3°.
    fn synthetic(seed: u64) -> (Station, RoverModel, StationTies, Vec<Se3>) {
        let rig = RoverModel::yutu2_like();
        let mut rng = StdRng::seed_from_u64(seed);
        let n = Normal::new(0.0, 1.0).unwrap();
        let yaws = [-20.0f64, 0.0, 20.0];
        let mut pairs = vec![];
        let mut truth = vec![];
        for (k, y) in yaws.iter().enumerate() {
            let t = [0.0, y.to_radians(), (-30f64).to_radians()];
            truth.push(rig.T_rover_navcam_l(&t).unwrap());
            let s = 0.3f64.to_radians();
            let tel: Vec<f64> = t.iter().map(|a| a + s * n.sample(&mut rng)).collect();
            pairs.push(NavcamPair {
                index: k,
                left: format!("l{k}.png").into(),
                right: format!("r{k}.png").into(),
                joint_names: vec!["expand".into(), "yaw".into(), "pitch".into()],
                joint_angles_rad: tel,
            });
        }
        let station = Station {
            dir: ".".into(),
            file: "station.toml".into(),
            index: 0,
            time_s: 0.0,
            telemetry: Telemetry {
                imu_ypr_rad: [0.0; 3],
                odometry_position_m: Vector3::zeros(),
                odometer_distance_m: 0.0,
                T_world_rover: Se3::identity(),
            },
            navcam_pairs: pairs,
            hazcam_pair: Some(HazcamPair {
                left: "hl.png".into(),
                right: "hr.png".into(),
            }),
        };
        let setup = StationSetup::new(&station, &rig).unwrap();
        // True T_rover_cam of every image.
        let mut T_true = vec![];
        for T in &truth {
            T_true.push(*T);
            T_true.push(*T * rig.T_navcam_l_navcam_r());
        }
        T_true.push(rig.T_rover_hazcam_l());
        T_true.push(rig.T_rover_hazcam_r());
        let initial: Vec<Se3> = setup.images.iter().map(|i| i.T_rover_cam).collect();
        let mut points = vec![];
        for i in 0..40 {
            for j in 0..40 {
                let p = Vector3::new(
                    1.2 + 0.15 * i as f64,
                    -3.0 + 0.15 * j as f64,
                    0.6 + 0.02 * ((i * 7 + j * 3) % 5) as f64,
                );
                let mut obs = vec![];
                for (c, im) in setup.images.iter().enumerate() {
                    let Some(px) = im.camera.project(&T_true[c].inverse().transform_point(&p))
                    else {
                        continue;
                    };
                    if im.camera.contains_pixel(&px) {
                        let e = Vector2::new(n.sample(&mut rng), n.sample(&mut rng)) * 0.2;
                        obs.push((c, px + e));
                    }
                }
                let blocks: std::collections::BTreeSet<usize> =
                    obs.iter().map(|(c, _)| setup.block_of(*c)).collect();
                if obs.len() < 2 {
                    continue;
                }
                let Some((q, cov)) = intersect(&setup.images, &initial, &obs, 0.2, None) else {
                    continue;
                };
                points.push(TiePoint {
                    observations: obs,
                    descriptor: None,
                    p_rover: q,
                    cov_rover: cov,
                    for_adjustment: blocks.len() > 1 && (i + j) % 3 == 0,
                });
            }
        }
        let ties = StationTies {
            setup,
            points,
            stats: TieStats::default(),
        };
        (station, rig, ties, truth)
    }

    #[test]
    fn pseudo_observations_beat_the_joint_chain_and_geometry_alone() {
        let (mut tr, mut bg, mut pr) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for seed in 0..3 {
            let (station, rig, ties, truth) = synthetic(seed);
            let a = adjust_station(&ties, &station, &rig, &AdjustOptions::default()).unwrap();
            let bag = a.ba_geometry.as_ref().unwrap();
            assert!(bag.pairs.iter().all(|p| p.adjusted));
            for (k, T) in truth.iter().enumerate() {
                for (acc, r) in [
                    (&mut tr, &a.classical_tr),
                    (&mut bg, bag),
                    (&mut pr, &a.proposed),
                ] {
                    let (d, g) = pose_errors(&r.pairs[k].T_rover_navcam_l, T);
                    acc[0] += d / 9.0;
                    acc[1] += g / 9.0;
                }
            }
            // σ0 near the simulated 0.2 px.
            let s0 = a.proposed.sigma0_px.unwrap();
            assert!((0.15..0.3).contains(&s0), "σ0 {s0}");
            // The proposed pose σ is finite and small.
            let sp = a.proposed.pairs[0].position_sigma_rover_m().unwrap();
            assert!(sp.norm() < 5e-3, "{sp}");
        }
        eprintln!("mean δ / angle: TR {tr:?}, BA+G {bg:?}, proposed {pr:?}");
        assert!(
            pr[1] * 3.0 < tr[1],
            "angle: proposed {} vs TR {}",
            pr[1],
            tr[1]
        );
        assert!(
            pr[0] < tr[0],
            "position: proposed {} vs TR {}",
            pr[0],
            tr[0]
        );
        // As in seed 002's Table I: the proposed method beats BA+Geometry in position. Here the
        // Hazcam calibration is exact, so BA+Geometry's fixed Hazcam is a perfect datum and its
        // angles are at least as good; both beat the chain by far.
        assert!(pr[0] < bg[0], "position: proposed {pr:?} vs BA+G {bg:?}");
        assert!(bg[1] * 3.0 < tr[1], "angle: BA+G {} vs TR {}", bg[1], tr[1]);
    }

    #[test]
    fn chain_covariance_spans_the_joint_directions() {
        let rig = RoverModel::yutu2_like();
        let opts = AdjustOptions::default();
        let t = [0.0, 0.2, -0.5];
        let c = chain_prior_covariance(&rig, &t, &opts).unwrap();
        // A 0.3° pitch error moves the pose along the covariance's dominant directions.
        let T0 = rig.T_rover_navcam_l(&t).unwrap().inverse();
        let mut t2 = t;
        t2[2] += opts.joint_sigma_rad;
        let d = rig.T_rover_navcam_l(&t2).unwrap().inverse().minus(&T0);
        let m = (d.transpose() * c.try_inverse().unwrap() * d)[(0, 0)];
        assert!(
            (m - 1.0).abs() < 0.05,
            "Mahalanobis² of a 1σ joint error: {m}"
        );
        // Orthogonal to the joints, the covariance is the small calibration term.
        let eig = c.symmetric_eigen().eigenvalues;
        let small = eig.iter().filter(|e| **e < 1e-8).count();
        assert_eq!(small, 3, "{eig}");
    }
}
