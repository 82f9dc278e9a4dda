//! Station-to-station localization (seed 000): the rover pose at station B relative to
//! station A from the terrain points both stations intersect, without an initial value.
//!
//! Problem: `S_A_B` (`p_A = s R p_B + t`) between the rover frames of two stations, with its
//! covariance, then `T_world_rover(B) = T_world_rover(A) · T_A_B`, chained over a traverse.
//!
//! Method:
//! 1. Station points: every tie point of a station with a Navcam-left observation, intersected
//!    at the adjusted poses ([`crate::block_adjustment`]). Its error has two parts, kept
//!    apart: image noise at the adjustment's σ̂0 (`cov_pixel_rover`, independent between
//!    points; range-dependent by construction, growing with the square of the distance), and
//!    the pose errors `δ_b` of the camera-pair blocks that saw it, *shared* by all points of a
//!    block: a point moves by `S_b [I, −[p]×] δ_b` (`S_b` the block's share of the views'
//!    information, `I` for a point of one stereo pair, which moves rigidly with it). The
//!    joint covariance of all blocks (cross covariances included,
//!    [`crate::block_adjustment::Adjustment::block_covariance`]) gives the marginal
//!    `cov_rover` (seed 002 eq. 7, "complete" error model) and, in step 4, the leg.
//! 2. Matches between stations: the points' SIFT descriptors (ratio test, mutual check) —
//!    globally, as seed 000 (no initial value), or, given the telemetered relative pose
//!    ([`LocalizeOptions::prior_T_A_B`]), guided: each point of B is moved into A's frame by
//!    the prior and matched among A's points within [`LocalizeOptions::prior_radius_m`]
//!    (ratio test among those candidates, one A point per B point). The prior only restricts
//!    the search; the pose comes from the points alone. Guided matching falls back to global
//!    matching when it finds too few matches (unless [`LocalizeOptions::guided_only`]).
//! 3. RANSAC (LO-RANSAC of [`roverloc_geom::ransac`]) on the 3D–3D matches: minimal samples of
//!    3 solved by Umeyama, residual the Mahalanobis distance of `p_A − (s R p_B + t)` under
//!    the marginal `Σ_A + R Σ_B Rᵀ` (threshold [`LocalizeOptions::inlier_mahalanobis`]);
//!    inliers refined by Umeyama.
//! 4. The rigorous WTLS similarity on the inliers ([`roverloc_geom::similarity::wtls()`]) with
//!    the marginal covariances as weights, giving `S_A_B`; Umeyama on the same inliers is kept
//!    as the seed's unweighted baseline. Its covariance ([`leg_covariance`]) is the
//!    first-order sandwich of that estimator: the independent errors (image noise, scaled by
//!    a variance factor `k ≥ 1`, plus the *keypoint identity* — the keypoints two stations
//!    metres apart detect are not exactly the same ground point — an angular error
//!    `σ_id` across each station's rays) and the block pose errors of both stations through
//!    the leg's sensitivities `S_A = ∂ξ/∂δ_A`, `S_B = ∂ξ/∂δ_B`. `k` and `σ_id²` are variance
//!    components estimated from the inliers' residuals (Förstner's iterated estimator): no
//!    station knows the identity error; on the simulator's 512-px stations it is 0.05–0.11°
//!    (about 0.5–1 px), 3–6× the image noise, and treating the points as independent with
//!    image noise alone made the leg covariance ~2.5× optimistic (NEES 15 for χ²₆).
//!    Last, a *range error common to all points of a station*: every point moves by `c r²`
//!    along its ray from the station's viewpoint, one `c` per station, as a disparity offset
//!    `Δd = c f b` shared by its stereo pairs would move it (stereo calibration on a real
//!    rover). It averages down over no number of points and leaves almost nothing in the
//!    residuals (a similarity with a free scale absorbs most of it), so it is not estimated
//!    from them: its σ is [`LocalizeOptions::common_range_sigma_per_m`], added through the
//!    leg's sensitivity to each station's `c`. Measured on the simulator (`roverloc bench
//!    stations --seeds 1,2,3,4,5 --stations 10`, 45 legs; station points corrected to the
//!    true camera poses, so the block pose errors are removed, and compared with the true
//!    relative pose): each point's remaining error matched its independent model (normalised
//!    squares 0.9 along the ray, 1.2 and 0.8 across), and the block part of the leg error
//!    matched its covariance (NEES 6.2 for χ²₆), but the independent part of the leg error
//!    was 1.6× its covariance (NEES 9.7; along-track 2.6× — the leg position NEES was 5.1
//!    for χ²₃), from a small correlation (≈ 0.01) of the points' along-ray errors, shared by
//!    all pairs of a station (a per-pair `c` explains far less); a fit of `c r²` to the
//!    true residuals of each leg gives `c` ≈ 4.5·10⁻⁴ /m RMS (mean 1.7·10⁻⁴ /m, and
//!    partly common to the two stations of a leg, which the model leaves out: it takes the
//!    stations' `c` as independent).
//! 5. Chaining: `T_world_k = T_world_{k−1} · T_{k−1,k}` with the right-tangent covariance
//!    `Σ_k = Ad(T_step⁻¹) Σ_{k−1} Ad(T_step⁻¹)ᵀ + Σ_step` ([`chain`]), plus in
//!    [`crate::pipeline::localize_traverse`] the cross terms of the block errors and of the
//!    common range error that two consecutive legs share.
//!
//! Conventions: `T_a_b` maps frame b into frame a; `rover_A`, `rover_B` the rover frames at
//! the stations. Failure modes: fewer than [`LocalizeOptions::min_inliers`] consistent matches
//! → [`NavError::TooFewTiePoints`]; solver failures → [`NavError::Similarity`].

use nalgebra::{DMatrix, Matrix3, Matrix6, SMatrix, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::lie::{Se3, So3};
use roverloc_geom::ransac::{Estimator, RansacOptions, lo_ransac};
use roverloc_geom::similarity::{WtlsOptions, umeyama, wtls};
use roverloc_image::matching::{MatchOptions, match_l2};
use roverloc_image::sift::Descriptor;

use crate::NavError;
use crate::block_adjustment::Adjustment;
use crate::station_ties::{CameraRole, StationSetup, StationTies, intersect_with_shares};

/// Default [`LocalizeOptions::common_range_sigma_per_m`]: measured on the simulator's 512-px
/// stations (module doc, step 4); a 0.064-px disparity offset at their `f b` = 590.6 px ·
/// 0.27 m ≈ 160 px·m (for other cameras scale by the ratio of `f b`).
pub const COMMON_RANGE_SIGMA_PER_M: f64 = 4.0e-4;

/// A terrain point of one station, in its rover frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StationPoint {
    /// Position, metres.
    pub p_rover: Vector3<f64>,
    /// Marginal covariance, m²: image noise plus the pose errors of the blocks that saw it.
    pub cov_rover: Matrix3<f64>,
    /// The image-noise part of `cov_rover` alone (independent between points), m².
    pub cov_pixel_rover: Matrix3<f64>,
    /// Sensitivity to the pose errors of the camera-pair blocks that saw the point
    /// ([`crate::station_ties::SharedIntersection::shares`]); shared by all points of a block.
    #[serde(default)]
    pub pose_shares: Vec<(usize, Matrix3<f64>)>,
    /// Descriptor (first Navcam-left observation).
    #[serde(with = "crate::station_products::descriptor_serde")]
    pub descriptor: Descriptor,
}

impl StationPoint {
    /// The 3×6 Jacobians `K_b = S_b [I, −[p]×]` of the point with respect to the pose error of
    /// each block that saw it (module doc, step 1).
    pub fn pose_jacobians(&self) -> impl Iterator<Item = (usize, SMatrix<f64, 3, 6>)> + '_ {
        let px = self.p_rover.cross_matrix();
        self.pose_shares.iter().map(move |(b, S)| {
            let mut k = SMatrix::<f64, 3, 6>::zeros();
            k.fixed_view_mut::<3, 3>(0, 0).copy_from(S);
            k.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(S * px)));
            (*b, k)
        })
    }
}

/// The station points of a station after its adjustment (module doc, step 1). `sigma_px`
/// is the image-point precision to use (normally the adjustment's σ̂0).
pub fn station_points(ties: &StationTies, adj: &Adjustment, sigma_px: f64) -> Vec<StationPoint> {
    use rayon::prelude::*;
    ties.points
        .par_iter()
        .filter_map(|p| {
            let d = p.descriptor?;
            if !p
                .observations
                .iter()
                .any(|(i, _)| ties.setup.images[*i].role == CameraRole::NavcamL)
            {
                return None;
            }
            let x =
                intersect_with_shares(&ties.setup, &adj.T_rover_cam, &p.observations, sigma_px)?;
            let mut sp = StationPoint {
                p_rover: x.p_rover,
                cov_rover: x.cov_pixel,
                cov_pixel_rover: x.cov_pixel,
                pose_shares: x.shares,
                descriptor: d,
            };
            sp.cov_rover += pose_part(&sp, adj, &ties.setup);
            Some(sp)
        })
        .collect()
}

/// `Σ_{b,c} K_b C_bc K_cᵀ` of a point from the joint block covariance, or from the per-block
/// marginals (cross terms left out) when the joint one is missing.
fn pose_part(p: &StationPoint, adj: &Adjustment, setup: &StationSetup) -> Matrix3<f64> {
    let ks: Vec<(usize, SMatrix<f64, 3, 6>)> = p.pose_jacobians().collect();
    let mut c = Matrix3::zeros();
    match &adj.block_covariance {
        Some(C) => {
            for (b, kb) in &ks {
                for (q, kq) in &ks {
                    if 6 * b.max(q) + 6 > C.nrows() {
                        continue;
                    }
                    let Cbq: Matrix6<f64> = C.fixed_view::<6, 6>(6 * b, 6 * q).into_owned();
                    c += kb * Cbq * kq.transpose();
                }
            }
        }
        None => {
            for (b, kb) in &ks {
                let img = (0..setup.images.len()).find(|&i| setup.block_of(i) == *b);
                if let Some(C) = img.and_then(|i| adj.pose_covariance.get(i).copied().flatten()) {
                    c += kb * C * kb.transpose();
                }
            }
        }
    }
    0.5 * (c + c.transpose())
}

/// Options of [`localize`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizeOptions {
    /// Ratio-test threshold of the descriptor matching.
    pub ratio: f32,
    /// RANSAC inlier threshold on the Mahalanobis distance (√χ²₃ at 99.9 % ≈ 4.03).
    pub inlier_mahalanobis: f64,
    /// Also accept residuals below this many metres (covariances can be optimistic).
    pub inlier_floor_m: f64,
    /// Fewest inliers for a solution.
    pub min_inliers: usize,
    /// Points farther than this from the rover are not used, metres.
    pub max_range_m: f64,
    /// RANSAC seed.
    pub seed: u64,
    /// Telemetered `T_A_B` to guide the matching (module doc, step 2); `None`: global.
    pub prior_T_A_B: Option<Se3>,
    /// Search radius of the guided matching, metres.
    pub prior_radius_m: f64,
    /// With a prior: use the guided matches even when there are few (no fall-back to global
    /// matching); the retry of a leg that failed the telemetry check.
    pub guided_only: bool,
    /// Stated precision of the telemetered relative pose (wheel odometry, IMU) of a leg:
    /// the covariance of a telemetry fall-back and of the telemetry check.
    pub telemetry: TelemetryUncertainty,
    /// Telemetry check: a leg whose pose differs from the telemetered one by more than this
    /// squared Mahalanobis distance (under the sum of both covariances) is not trusted
    /// (χ²₆ at 99.9 %: 22.46); `f64::INFINITY` turns the check off.
    pub telemetry_gate_chi2: f64,
    /// σ of a range error common to all points of a station (module doc, step 4): each
    /// point moves by `c r²` along its ray from the station's viewpoint, with one `c`
    /// (1/m) per station — what a disparity offset `Δd` shared by the station's stereo
    /// pairs does (`c = Δd / (f b)`, focal length `f` in pixels, baseline `b`). 0 leaves it
    /// out.
    pub common_range_sigma_per_m: f64,
}

/// Stated 1-σ precision of the telemetered relative pose `T_rover(A)_rover(B)` between two
/// stations: position `σ = fraction · distance + floor` on each axis, attitude σ about the
/// rover's x and y (tilt: IMU) and z (heading: gyro / sun sensor).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TelemetryUncertainty {
    /// Odometry position error per metre driven (slip), dimensionless.
    pub position_fraction: f64,
    /// Position error floor, metres.
    pub position_floor_m: f64,
    /// Tilt (roll, pitch) error, radians.
    pub tilt_sigma_rad: f64,
    /// Heading error, radians.
    pub heading_sigma_rad: f64,
}

impl Default for TelemetryUncertainty {
    fn default() -> Self {
        Self {
            position_fraction: 0.1,
            position_floor_m: 0.05,
            tilt_sigma_rad: 1f64.to_radians(),
            heading_sigma_rad: 1f64.to_radians(),
        }
    }
}

impl TelemetryUncertainty {
    /// The 6×6 covariance (right tangent `[ρ; φ]`) of a telemetered `T_A_B`.
    pub fn covariance(&self, T_A_B: &Se3) -> Matrix6<f64> {
        let sp = self.position_fraction * T_A_B.translation.norm() + self.position_floor_m;
        Matrix6::from_diagonal(&nalgebra::Vector6::new(
            sp * sp,
            sp * sp,
            sp * sp,
            self.tilt_sigma_rad.powi(2),
            self.tilt_sigma_rad.powi(2),
            self.heading_sigma_rad.powi(2),
        ))
    }
}

impl Default for LocalizeOptions {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            inlier_mahalanobis: 4.03,
            inlier_floor_m: 0.02,
            min_inliers: 6,
            max_range_m: 15.0,
            seed: 0,
            prior_T_A_B: None,
            prior_radius_m: 0.5,
            guided_only: false,
            telemetry: TelemetryUncertainty::default(),
            telemetry_gate_chi2: 22.46,
            common_range_sigma_per_m: COMMON_RANGE_SIGMA_PER_M,
        }
    }
}

/// A station-to-station solution.
#[derive(Debug, Clone, PartialEq)]
pub struct StationLocalization {
    /// `T_rover(A)_rover(B)` from WTLS (scale dropped).
    pub T_A_B: Se3,
    /// Its covariance and the parts it is made of (module doc, step 4): image noise of both
    /// stations' points plus the pose errors of their camera-pair blocks.
    pub leg: LegCovariance,
    /// WTLS scale (1 for a consistent metric reconstruction).
    pub scale: f64,
    /// The 7×7 WTLS covariance `[t, δθ, s]`.
    pub similarity_covariance: SMatrix<f64, 7, 7>,
    /// WTLS variance factor.
    pub variance_factor: Option<f64>,
    /// `T_A_B` by Umeyama on the same inliers (unweighted baseline).
    pub T_A_B_umeyama: Se3,
    /// Putative 3D–3D matches.
    pub matches: usize,
    /// Whether they came from the telemetry-guided matching (else global).
    pub guided: bool,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Seconds of the similarity stage (RANSAC + WTLS + Umeyama).
    pub time_similarity_s: f64,
    /// Seconds of the descriptor matching.
    pub time_matching_s: f64,
}

struct SimEstimator<'a> {
    a: &'a [Vector3<f64>],
    b: &'a [Vector3<f64>],
    ca: &'a [Matrix3<f64>],
    cb: &'a [Matrix3<f64>],
    floor2: f64,
}

type Sim = (f64, So3, Vector3<f64>);

impl Estimator for SimEstimator<'_> {
    type Model = Sim;
    const SAMPLE_SIZE: usize = 3;

    fn num_data(&self) -> usize {
        self.a.len()
    }

    fn fit(&self, sample: &[usize], models: &mut Vec<Sim>) {
        let a: Vec<_> = sample.iter().map(|&i| self.a[i]).collect();
        let b: Vec<_> = sample.iter().map(|&i| self.b[i]).collect();
        if let Ok(e) = umeyama(&b, &a)
            && (0.8..1.25).contains(&e.scale)
        {
            models.push((e.scale, e.rotation, e.translation));
        }
    }

    fn residual2(&self, m: &Sim, i: usize) -> f64 {
        let r = m.1.matrix();
        let e = self.a[i] - (m.0 * (r * self.b[i]) + m.2);
        if e.norm_squared() < self.floor2 {
            return 0.0;
        }
        let c = self.ca[i] + r * self.cb[i] * r.transpose() * (m.0 * m.0);
        match c.try_inverse() {
            Some(ci) => (e.transpose() * ci * e)[(0, 0)],
            None => f64::INFINITY,
        }
    }

    fn is_sample_good(&self, s: &[usize]) -> bool {
        let (p, q, r) = (self.b[s[0]], self.b[s[1]], self.b[s[2]]);
        (q - p).cross(&(r - p)).norm() > 0.05
    }

    fn refine(&self, _m: &Sim, inliers: &[usize]) -> Option<Sim> {
        let a: Vec<_> = inliers.iter().map(|&i| self.a[i]).collect();
        let b: Vec<_> = inliers.iter().map(|&i| self.b[i]).collect();
        umeyama(&b, &a)
            .ok()
            .map(|e| (e.scale, e.rotation, e.translation))
    }
}

/// Localizes station B relative to station A from their station points (module doc),
/// without the stations' block covariances: the leg covariance then treats the points'
/// marginal covariances as independent. See [`localize_stations`].
///
/// # Errors
/// [`NavError::TooFewTiePoints`] or [`NavError::Similarity`].
pub fn localize(
    a: &[StationPoint],
    b: &[StationPoint],
    opts: &LocalizeOptions,
) -> Result<StationLocalization, NavError> {
    localize_stations(&Side::points(a), &Side::points(b), opts)
}

/// One station of a leg for [`localize_stations`].
#[derive(Debug, Clone, Copy)]
pub struct Side<'a> {
    /// Its station points.
    pub points: &'a [StationPoint],
    /// The joint covariance of its camera-pair blocks
    /// ([`crate::block_adjustment::Adjustment::block_covariance`]).
    pub block_covariance: Option<&'a DMatrix<f64>>,
    /// Where its cameras look from (the mean left-Navcam centre), rover frame.
    pub viewpoint_rover: Vector3<f64>,
}

impl<'a> Side<'a> {
    /// Points alone (no block covariance, viewpoint at the rover origin).
    pub fn points(points: &'a [StationPoint]) -> Self {
        Self {
            points,
            block_covariance: None,
            viewpoint_rover: Vector3::zeros(),
        }
    }
}

/// Localizes station B relative to station A (module doc) with the joint covariances of
/// their camera-pair blocks (`block_a`, `block_b`), which give the correlated part of the
/// leg covariance.
///
/// # Errors
/// [`NavError::TooFewTiePoints`] or [`NavError::Similarity`].
pub fn localize_stations(
    sa: &Side,
    sb: &Side,
    opts: &LocalizeOptions,
) -> Result<StationLocalization, NavError> {
    let (a, b) = (sa.points, sb.points);
    let near = |p: &StationPoint| p.p_rover.norm() <= opts.max_range_m;
    let a: Vec<&StationPoint> = a.iter().filter(|p| near(p)).collect();
    let b: Vec<&StationPoint> = b.iter().filter(|p| near(p)).collect();
    let tm = std::time::Instant::now();
    let da: Vec<Descriptor> = a.iter().map(|p| p.descriptor).collect();
    let db: Vec<Descriptor> = b.iter().map(|p| p.descriptor).collect();
    let global = || {
        match_l2(
            &da,
            &db,
            &MatchOptions {
                ratio: opts.ratio,
                ..MatchOptions::default()
            },
        )
    };
    let (m, guided) = match &opts.prior_T_A_B {
        Some(T) => {
            let g = guided_matches(&a, &b, T, opts);
            if opts.guided_only || g.len() >= opts.min_inliers.max(3) * 2 {
                (g, true)
            } else {
                (global(), false)
            }
        }
        None => (global(), false),
    };
    let time_matching_s = tm.elapsed().as_secs_f64();
    let ts = std::time::Instant::now();
    let pa: Vec<Vector3<f64>> = m.iter().map(|x| a[x.query].p_rover).collect();
    let pb: Vec<Vector3<f64>> = m.iter().map(|x| b[x.train].p_rover).collect();
    let ca: Vec<Matrix3<f64>> = m.iter().map(|x| a[x.query].cov_rover).collect();
    let cb: Vec<Matrix3<f64>> = m.iter().map(|x| b[x.train].cov_rover).collect();
    if m.len() < opts.min_inliers.max(3) {
        return Err(NavError::TooFewTiePoints {
            what: "3D–3D matches between the stations".into(),
            needed: opts.min_inliers.max(3),
            got: m.len(),
        });
    }
    let est = SimEstimator {
        a: &pa,
        b: &pb,
        ca: &ca,
        cb: &cb,
        floor2: opts.inlier_floor_m.powi(2),
    };
    let ropts = RansacOptions {
        threshold: opts.inlier_mahalanobis,
        max_iterations: 2000,
        ..RansacOptions::default()
    };
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let r = lo_ransac(&est, &ropts, &mut rng).map_err(|e| NavError::Similarity(e.to_string()))?;
    let idx: Vec<usize> = (0..pa.len()).filter(|&i| r.inliers[i]).collect();
    if idx.len() < opts.min_inliers {
        return Err(NavError::TooFewTiePoints {
            what: "RANSAC inliers between the stations".into(),
            needed: opts.min_inliers,
            got: idx.len(),
        });
    }
    let sel = |v: &[Vector3<f64>]| idx.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let selc = |v: &[Matrix3<f64>]| idx.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let (src, dst, cs, cd) = (sel(&pb), sel(&pa), selc(&cb), selc(&ca));
    let w = wtls(&src, &dst, &cs, &cd, &WtlsOptions::default())
        .map_err(|e| NavError::Similarity(e.to_string()))?;
    let u = umeyama(&src, &dst).map_err(|e| NavError::Similarity(e.to_string()))?;
    let time_similarity_s = ts.elapsed().as_secs_f64();
    let C7 = w
        .covariance
        .ok_or_else(|| NavError::Similarity("WTLS gave no covariance".into()))?;
    let T_A_B = Se3::new(w.rotation, w.translation);
    let inl_a: Vec<&StationPoint> = idx.iter().map(|&i| a[m[i].query]).collect();
    let inl_b: Vec<&StationPoint> = idx.iter().map(|&i| b[m[i].train]).collect();
    let lc = leg_covariance(
        &T_A_B,
        w.scale,
        (&inl_a, sa),
        (&inl_b, sb),
        opts.common_range_sigma_per_m,
    )
    .ok_or_else(|| NavError::Similarity("the leg's normal matrix is singular".into()))?;
    Ok(StationLocalization {
        T_A_B,
        leg: lc,
        scale: w.scale,
        similarity_covariance: C7,
        variance_factor: w.variance_factor,
        T_A_B_umeyama: Se3::new(u.rotation, u.translation),
        matches: m.len(),
        guided,
        inliers: idx.len(),
        time_similarity_s,
        time_matching_s,
    })
}

/// `∂(s R exp(φ) p + t + Rρ)/∂[ρ, φ, σ]` at `(R, s)` (σ: relative scale change).
fn jacobian(R: &Matrix3<f64>, scale: f64, p: &Vector3<f64>) -> SMatrix<f64, 3, 7> {
    let mut J = SMatrix::<f64, 3, 7>::zeros();
    J.fixed_view_mut::<3, 3>(0, 0).copy_from(R);
    J.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-scale * R * p.cross_matrix()));
    J.fixed_view_mut::<3, 1>(0, 6).copy_from(&(scale * R * p));
    J
}

/// The parts of a leg's covariance (module doc, step 4).
#[derive(Debug, Clone, PartialEq)]
pub struct LegCovariance {
    /// Total (marginal), right tangent `[ρ; φ]` of `T_A_B`.
    pub covariance: Matrix6<f64>,
    /// The independent part (image noise and keypoint identity).
    pub pixel: Matrix6<f64>,
    /// `∂ξ/∂δ_A` (6 × 6·blocks of A; 0 columns without A's block covariance).
    pub sensitivity_a: DMatrix<f64>,
    /// `∂ξ/∂δ_B`.
    pub sensitivity_b: DMatrix<f64>,
    /// Estimated angular σ of the keypoint identity between the stations, radians.
    pub identity_sigma_rad: f64,
    /// Estimated factor on the image-noise variance (≥ 1).
    pub pixel_variance_factor: f64,
    /// `σ_c ∂ξ/∂c_A`: the leg's response to A's common range error at its σ; station B's `c`
    /// enters the next leg too, as its A ([`crate::pipeline::localize_traverse`] chains that
    /// cross term).
    pub common_range_a: nalgebra::Vector6<f64>,
    /// `σ_c ∂ξ/∂c_B`.
    pub common_range_b: nalgebra::Vector6<f64>,
}

impl LegCovariance {
    /// The part of [`LegCovariance::covariance`] from the range errors common to all points
    /// of each station ([`LocalizeOptions::common_range_sigma_per_m`]): `g_A g_Aᵀ + g_B g_Bᵀ`.
    pub fn common_range(&self) -> Matrix6<f64> {
        self.common_range_a * self.common_range_a.transpose()
            + self.common_range_b * self.common_range_b.transpose()
    }
}

/// The displacement `r² v = r d` of a point by a unit (1/m) common range error `c` (module
/// doc, step 4): along its ray `d = p − viewpoint` (`r = |d|`, `v = d / r`).
fn common_range_shift(p: &Vector3<f64>, viewpoint: &Vector3<f64>) -> Vector3<f64> {
    let d = p - viewpoint;
    d * d.norm()
}

/// Covariance of a unit (1 rad) angular displacement of a point seen from `viewpoint`:
/// `r² (I − v vᵀ)`, perpendicular to the ray.
fn lateral_unit(p: &Vector3<f64>, viewpoint: &Vector3<f64>) -> Matrix3<f64> {
    let d = p - viewpoint;
    let r2 = d.norm_squared();
    if r2 <= 0.0 {
        return Matrix3::zeros();
    }
    let v = d / r2.sqrt();
    (Matrix3::identity() - v * v.transpose()) * r2
}

/// First-order covariance of the similarity estimated from matched points `a[i] ≈ s R b[i] +
/// t` (weights `W_i = (Σ_a,i + s² R Σ_b,i Rᵀ)⁻¹` from the marginal covariances, as the WTLS),
/// by the sandwich `N⁻¹ (Σ_i J_iᵀ W_i Σ_ind,i W_i J_i + M_A C_A M_Aᵀ + M_B C_B M_Bᵀ) N⁻¹` in
/// `θ = [ρ, φ, σ]` (`T̂ exp([ρ; φ])`, `s = ŝ(1 + σ)`), scale marginalised (module doc,
/// step 4). The independent part `Σ_ind = k Σ_pix + σ_id² (U_a + s² R U_b Rᵀ)` adds to the
/// image noise the keypoint-identity error of the two stations (`U = r² (I − v vᵀ)`, across
/// the ray `v` from each side's viewpoint at range `r`); `k ≥ 1` and `σ_id² ≥ 0` are variance
/// components of the residuals (Förstner's iterated estimator, redundancy `3n − 7`; the
/// block pose errors leave almost nothing in the residuals of a similarity and are not
/// counted). A side without its block covariance `C` uses its points' marginal covariances
/// as independent. Each station's common range error (σ `common_range_sigma_per_m`, a
/// point moving by `c r²` along its ray from the side's viewpoint) adds
/// `σ_c² N⁻¹ m mᵀ N⁻¹` with `m = Σ_i J_iᵀ W_i r_i d_i` (A) or `−Σ_i J_iᵀ W_i s R r_i d_i`
/// (B). `None` when the normal matrix is singular.
pub fn leg_covariance(
    T_A_B: &Se3,
    scale: f64,
    (a, side_a): (&[&StationPoint], &Side),
    (b, side_b): (&[&StationPoint], &Side),
    common_range_sigma_per_m: f64,
) -> Option<LegCovariance> {
    type M7 = SMatrix<f64, 7, 7>;
    let (block_a, block_b) = (side_a.block_covariance, side_b.block_covariance);
    let R = T_A_B.r();
    let t = T_A_B.translation;
    let s2 = scale * scale;
    let cols = |c: Option<&DMatrix<f64>>| c.map_or(0, |c| c.nrows());
    let (na, nb) = (cols(block_a), cols(block_b));
    struct Row {
        JW: SMatrix<f64, 7, 3>,
        pix: Matrix3<f64>,
        unit: Matrix3<f64>,
        e: Vector3<f64>,
    }
    let mut rows = Vec::with_capacity(a.len());
    let mut N = M7::zeros();
    let mut Ma = DMatrix::<f64>::zeros(7, na);
    let mut Mb = DMatrix::<f64>::zeros(7, nb);
    // Sensitivities to each station's common range error c (a point moves by c r² v).
    let (mut ra, mut rb) = (SMatrix::<f64, 7, 1>::zeros(), SMatrix::<f64, 7, 1>::zeros());
    for (pa, pb) in a.iter().zip(b) {
        let J = jacobian(&R, scale, &pb.p_rover);
        let W = (pa.cov_rover + R * pb.cov_rover * R.transpose() * s2).try_inverse()?;
        let JW = J.transpose() * W;
        N += JW * J;
        let pix_a = if na > 0 {
            pa.cov_pixel_rover
        } else {
            pa.cov_rover
        };
        let pix_b = if nb > 0 {
            pb.cov_pixel_rover
        } else {
            pb.cov_rover
        };
        let mut Ua = DMatrix::<f64>::zeros(3, na);
        for (blk, K) in pa.pose_jacobians() {
            if 6 * blk + 6 <= na {
                Ua.view_mut((0, 6 * blk), (3, 6)).copy_from(&K);
            }
        }
        let mut Ub = DMatrix::<f64>::zeros(3, nb);
        for (blk, K) in pb.pose_jacobians() {
            if 6 * blk + 6 <= nb {
                Ub.view_mut((0, 6 * blk), (3, 6))
                    .copy_from(&(-(R * K * scale)));
            }
        }
        let JWd = DMatrix::from_fn(7, 3, |i, j| JW[(i, j)]);
        Ma += &JWd * &Ua;
        Mb += &JWd * &Ub;
        ra += JW * common_range_shift(&pa.p_rover, &side_a.viewpoint_rover);
        rb -= JW * (R * common_range_shift(&pb.p_rover, &side_b.viewpoint_rover) * scale);
        rows.push(Row {
            JW,
            pix: pix_a + R * pix_b * R.transpose() * s2,
            unit: lateral_unit(&pa.p_rover, &side_a.viewpoint_rover)
                + R * lateral_unit(&pb.p_rover, &side_b.viewpoint_rover) * R.transpose() * s2,
            e: pa.p_rover - (scale * (R * pb.p_rover) + t),
        });
    }
    let Ni = N.try_inverse()?;
    let Nid = DMatrix::from_fn(7, 7, |i, j| Ni[(i, j)]);
    let Sa = &Nid * &Ma;
    let Sb = &Nid * &Mb;
    // Variance components of the independent part, `Σ_ind = k Σ_pix + σ_id² U`: the image-noise
    // scale k (≥ 1: image noise is the lower bound) and the keypoint identity σ_id² (≥ 0),
    // by Förstner's iterated estimator: with `W = Σ_ind⁻¹` at the current values,
    // `Σ_i tr(W V_a W V_b) θ_b · (3n − 7)/3n = Σ_i eᵀ W V_a W e` for `V = (Σ_pix, U)`.
    let n = rows.len();
    let share = if 3 * n > 7 {
        (3 * n - 7) as f64 / (3 * n) as f64
    } else {
        1.0
    };
    let (mut k, mut var_id) = (1.0, 0.0);
    for _ in 0..20 {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for r in &rows {
            let Some(W) = (r.pix * k + r.unit * var_id).try_inverse() else {
                continue;
            };
            let (WP, WU) = (W * r.pix, W * r.unit);
            a11 += (WP * WP).trace();
            a12 += (WP * WU).trace();
            a22 += (WU * WU).trace();
            let We = W * r.e;
            b1 += (We.transpose() * r.pix * We)[(0, 0)];
            b2 += (We.transpose() * r.unit * We)[(0, 0)];
        }
        let (a11, a12, a22) = (a11 * share, a12 * share, a22 * share);
        let det = a11 * a22 - a12 * a12;
        let (mut kn, mut vn) = if det > 1e-12 * a11 * a22 {
            ((b1 * a22 - b2 * a12) / det, (a11 * b2 - a12 * b1) / det)
        } else {
            (b1 / a11, 0.0)
        };
        if kn < 1.0 {
            kn = 1.0;
            vn = (b2 - a12) / a22;
        }
        if vn.is_nan() || vn <= 0.0 {
            vn = 0.0;
            kn = (b1 / a11).max(1.0);
        }
        if !(kn.is_finite() && vn.is_finite()) {
            break;
        }
        let done = (kn - k).abs() < 1e-4 * k && (vn - var_id).abs() <= 1e-4 * var_id.max(1e-12);
        (k, var_id) = (kn, vn);
        if done {
            break;
        }
    }
    let mut P = M7::zeros();
    for r in &rows {
        P += r.JW * (r.pix * k + r.unit * var_id) * r.JW.transpose();
    }
    let pix = Ni * P * Ni;
    let (ga, gb) = (Ni * ra, Ni * rb);
    let range = (ga * ga.transpose() + gb * gb.transpose()) * common_range_sigma_per_m.powi(2);
    let mut total = DMatrix::from_fn(7, 7, |i, j| pix[(i, j)] + range[(i, j)]);
    if let Some(C) = block_a {
        total += &Sa * C * Sa.transpose();
    }
    if let Some(C) = block_b {
        total += &Sb * C * Sb.transpose();
    }
    let six = |m: &DMatrix<f64>| {
        let c = Matrix6::from_fn(|i, j| m[(i, j)]);
        0.5 * (c + c.transpose())
    };
    Some(LegCovariance {
        covariance: six(&total),
        pixel: six(&DMatrix::from_fn(7, 7, |i, j| pix[(i, j)])),
        sensitivity_a: Sa.rows(0, 6).into_owned(),
        sensitivity_b: Sb.rows(0, 6).into_owned(),
        identity_sigma_rad: var_id.sqrt(),
        pixel_variance_factor: k,
        common_range_a: nalgebra::Vector6::from_fn(|i, _| ga[i] * common_range_sigma_per_m),
        common_range_b: nalgebra::Vector6::from_fn(|i, _| gb[i] * common_range_sigma_per_m),
    })
}

/// Guided 3D matching (module doc, step 2): `query` indexes `a`, `train` indexes `b`.
fn guided_matches(
    a: &[&StationPoint],
    b: &[&StationPoint],
    T_A_B: &Se3,
    opts: &LocalizeOptions,
) -> Vec<roverloc_image::matching::Match> {
    use rayon::prelude::*;
    use roverloc_image::matching::{Match, MatchDescriptor};
    let r2 = opts.prior_radius_m * opts.prior_radius_m;
    // A's points sorted by x, for a window search.
    let mut order: Vec<usize> = (0..a.len()).collect();
    order.sort_by(|&i, &j| a[i].p_rover.x.total_cmp(&a[j].p_rover.x));
    let xs: Vec<f64> = order.iter().map(|&i| a[i].p_rover.x).collect();
    let mut m: Vec<Match> = b
        .par_iter()
        .enumerate()
        .filter_map(|(j, pb)| {
            let q = T_A_B.transform_point(&pb.p_rover);
            let lo = xs.partition_point(|x| *x < q.x - opts.prior_radius_m);
            let hi = xs.partition_point(|x| *x <= q.x + opts.prior_radius_m);
            let (mut d1, mut d2, mut best) = (f32::INFINITY, f32::INFINITY, usize::MAX);
            for &i in &order[lo..hi] {
                if (a[i].p_rover - q).norm_squared() > r2 {
                    continue;
                }
                let d = a[i].descriptor.distance(&pb.descriptor);
                if d < d1 {
                    d2 = d1;
                    d1 = d;
                    best = i;
                } else if d < d2 {
                    d2 = d;
                }
            }
            (best != usize::MAX && d1 < opts.ratio * d2).then_some(Match {
                query: best,
                train: j,
                distance: d1,
                ratio: d1 / d2,
            })
        })
        .collect();
    m.sort_by(|x, y| {
        x.query
            .cmp(&y.query)
            .then(x.distance.total_cmp(&y.distance))
    });
    m.dedup_by_key(|x| x.query);
    m
}

/// The 6×6 right-tangent covariance of `T = (R, t)` from a similarity's `[t, δθ, s]`
/// covariance: `ρ = Rᵀ δt`, `φ = δθ`, scale marginalised.
pub fn se3_covariance_from_similarity(T: &Se3, C7: &SMatrix<f64, 7, 7>) -> Matrix6<f64> {
    let mut J = Matrix6::zeros();
    J.fixed_view_mut::<3, 3>(0, 0).copy_from(&T.r().transpose());
    J.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&Matrix3::identity());
    let c6: Matrix6<f64> = C7.fixed_view::<6, 6>(0, 0).into_owned();
    let m = J * c6 * J.transpose();
    0.5 * (m + m.transpose())
}

/// One step of the chain: `(T_world_B, Σ_B)` from `(T_world_A, Σ_A)` and `(T_A_B, Σ_AB)`
/// (module doc, step 5).
pub fn chain(
    T_world_A: &Se3,
    cov_A: &Matrix6<f64>,
    T_A_B: &Se3,
    cov_AB: &Matrix6<f64>,
) -> (Se3, Matrix6<f64>) {
    let ad = T_A_B.inverse().adjoint();
    let m = ad * cov_A * ad.transpose() + cov_AB;
    (*T_world_A * *T_A_B, 0.5 * (m + m.transpose()))
}

/// Normalised estimation error squared of a position: `eᵀ Σ⁻¹ e` with `e = t_est − t_true`
/// (world frame) and `Σ = R Σ_ρρ Rᵀ` from the pose's right-tangent covariance; χ²(3)
/// distributed for a consistent estimator.
pub fn position_nees(T_est: &Se3, cov: &Matrix6<f64>, t_true: &Vector3<f64>) -> Option<f64> {
    let r = T_est.r();
    let c: Matrix3<f64> = r * cov.fixed_view::<3, 3>(0, 0) * r.transpose();
    let e = T_est.translation - t_true;
    c.try_inverse().map(|ci| (e.transpose() * ci * e)[(0, 0)])
}

/// Normalised error squared of a full pose, `ξᵀ Σ⁻¹ ξ` with `ξ = log(T_est⁻¹ T_true)`; χ²(6)
/// distributed for a consistent estimator.
pub fn pose_nees(T_est: &Se3, cov: &Matrix6<f64>, T_true: &Se3) -> Option<f64> {
    let xi = T_true.minus(T_est);
    cov.try_inverse()
        .map(|ci| (xi.transpose() * ci * xi)[(0, 0)])
}

/// Normalised error squared of the attitude alone, `φᵀ Σ_φφ⁻¹ φ` with `φ` the rotation part
/// of `log(T_est⁻¹ T_true)`; χ²(3) distributed for a consistent estimator.
pub fn rotation_nees(T_est: &Se3, cov: &Matrix6<f64>, T_true: &Se3) -> Option<f64> {
    let xi = T_true.minus(T_est);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let c: Matrix3<f64> = cov.fixed_view::<3, 3>(3, 3).into_owned();
    c.try_inverse()
        .map(|ci| (phi.transpose() * ci * phi)[(0, 0)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;
    use rand_distr::{Distribution, Normal};

    fn points(seed: u64, n: usize) -> (Vec<StationPoint>, Vec<StationPoint>, Se3) {
        let mut rng = StdRng::seed_from_u64(seed);
        let T_A_B = Se3::new(
            So3::exp(&Vector3::new(0.01, -0.02, 0.4)),
            Vector3::new(3.0, 1.0, 0.05),
        );
        let noise = Normal::new(0.0, 1.0).unwrap();
        let (mut a, mut b) = (vec![], vec![]);
        for i in 0..n {
            let p_b = Vector3::new(
                rng.random_range(1.0..8.0),
                rng.random_range(-4.0..4.0),
                rng.random_range(0.3..0.6),
            );
            let p_a = T_A_B.transform_point(&p_b);
            let sa = 0.002 * p_a.norm();
            let sb = 0.002 * p_b.norm();
            let mut d = [0.0f32; 128];
            for (k, v) in d.iter_mut().enumerate() {
                *v = ((i * 131 + k * 7) % 97) as f32;
            }
            let jitter = |s: f64, rng: &mut StdRng| {
                Vector3::new(
                    noise.sample(rng) * s,
                    noise.sample(rng) * s,
                    noise.sample(rng) * s,
                )
            };
            let mut qa = p_a + jitter(sa, &mut rng);
            if i % 5 == 0 {
                qa += Vector3::new(0.5, -0.4, 0.2); // 20 % gross outliers
            }
            a.push(StationPoint {
                p_rover: qa,
                cov_rover: Matrix3::identity() * sa * sa,
                cov_pixel_rover: Matrix3::identity() * sa * sa,
                pose_shares: vec![],
                descriptor: d,
            });
            b.push(StationPoint {
                p_rover: p_b + jitter(sb, &mut rng),
                cov_rover: Matrix3::identity() * sb * sb,
                cov_pixel_rover: Matrix3::identity() * sb * sb,
                pose_shares: vec![],
                descriptor: d,
            });
        }
        (a, b, T_A_B)
    }

    #[test]
    fn recovers_the_relative_pose_through_outliers_with_a_consistent_covariance() {
        let mut nees = vec![];
        for seed in 0..20 {
            let (a, b, truth) = points(seed, 60);
            let opts = LocalizeOptions {
                common_range_sigma_per_m: 0.0,
                ..LocalizeOptions::default()
            };
            let l = localize(&a, &b, &opts).unwrap();
            assert!(l.inliers >= 40 && l.inliers <= 50, "{}", l.inliers);
            let e = (l.T_A_B.translation - truth.translation).norm();
            assert!(e < 0.02, "seed {seed}: {e}");
            nees.push(pose_nees(&l.T_A_B, &l.leg.covariance, &truth).unwrap());
        }
        let mean = nees.iter().sum::<f64>() / nees.len() as f64;
        // χ²(6) has mean 6; 20 draws: the mean lies within about ±2.5 of it.
        assert!(mean > 3.0 && mean < 10.0, "mean NEES {mean}");
    }

    /// Two stations whose points come from two camera-pair blocks each; every trial draws
    /// the blocks' pose errors from a correlated block covariance (shared by all points of
    /// a block) and independent image noise.
    fn block_trial(rng: &mut StdRng, C: &DMatrix<f64>) -> (Vec<StationPoint>, Vec<StationPoint>) {
        let T_A_B = Se3::new(
            So3::exp(&Vector3::new(0.01, -0.02, 0.3)),
            Vector3::new(3.0, 0.5, 0.05),
        );
        let L = C.clone().cholesky().unwrap().l();
        let unit = Normal::new(0.0, 1.0).unwrap();
        let draw = |n: usize, rng: &mut StdRng| {
            let z = DMatrix::from_fn(n, 1, |_, _| unit.sample(rng));
            &L * z
        };
        let (da, db) = (draw(12, rng), draw(12, rng));
        let (mut a, mut b) = (vec![], vec![]);
        for i in 0..80 {
            let p_a = Vector3::new(
                5.0 + (i % 9) as f64 * 0.7,
                -4.0 + (i % 13) as f64 * 0.6,
                0.3 + 0.1 * (i % 4) as f64,
            );
            let p_b = T_A_B.inverse().transform_point(&p_a);
            let blk = i % 2;
            let mk = |p: Vector3<f64>, d: &DMatrix<f64>, rng: &mut StdRng| {
                let s = 0.001 * p.norm();
                let mut sp = StationPoint {
                    p_rover: p,
                    cov_rover: Matrix3::zeros(),
                    cov_pixel_rover: Matrix3::identity() * s * s,
                    pose_shares: vec![(blk, Matrix3::identity())],
                    descriptor: [0.0; 128],
                };
                let (_, K) = sp.pose_jacobians().next().unwrap();
                let delta = nalgebra::Vector6::from_fn(|k, _| d[(6 * blk + k, 0)]);
                let Cb: Matrix6<f64> = C.fixed_view::<6, 6>(6 * blk, 6 * blk).into_owned();
                sp.p_rover += K * delta
                    + Vector3::new(unit.sample(rng), unit.sample(rng), unit.sample(rng)) * s;
                sp.cov_rover = sp.cov_pixel_rover + K * Cb * K.transpose();
                sp
            };
            let mut pa = mk(p_a, &da, rng);
            let mut pb = mk(p_b, &db, rng);
            pa.descriptor[i % 128] = 1.0 + (i / 128) as f32;
            pb.descriptor = pa.descriptor;
            a.push(pa);
            b.push(pb);
        }
        (a, b)
    }

    #[test]
    fn the_leg_covariance_carries_the_shared_block_pose_errors() {
        // Block pose errors (0.05°, 1 mm) strongly correlated between the two blocks.
        let mut C = DMatrix::<f64>::zeros(12, 12);
        for k in 0..6 {
            let s2 = if k < 3 {
                1e-6
            } else {
                0.05f64.to_radians().powi(2)
            };
            C[(k, k)] = s2;
            C[(k + 6, k + 6)] = s2;
            C[(k, k + 6)] = 0.9 * s2;
            C[(k + 6, k)] = 0.9 * s2;
        }
        let truth = Se3::new(
            So3::exp(&Vector3::new(0.01, -0.02, 0.3)),
            Vector3::new(3.0, 0.5, 0.05),
        );
        let mut rng = StdRng::seed_from_u64(3);
        let (mut with, mut without) = (vec![], vec![]);
        for _ in 0..40 {
            let (a, b) = block_trial(&mut rng, &C);
            let side = |p| Side {
                points: p,
                block_covariance: Some(&C),
                viewpoint_rover: Vector3::zeros(),
            };
            let opts = LocalizeOptions {
                inlier_floor_m: 0.05,
                common_range_sigma_per_m: 0.0,
                ..LocalizeOptions::default()
            };
            let l = localize_stations(&side(&a), &side(&b), &opts).unwrap();
            assert!(l.inliers >= 70, "{}", l.inliers);
            with.push(pose_nees(&l.T_A_B, &l.leg.covariance, &truth).unwrap());
            let l = localize(&a, &b, &opts).unwrap();
            without.push(pose_nees(&l.T_A_B, &l.leg.covariance, &truth).unwrap());
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        // χ²₆: mean 6; 40 draws put the mean within about ±1.7 (95 %).
        let (m, m0) = (mean(&with), mean(&without));
        assert!(m > 4.0 && m < 8.5, "NEES with the block covariance {m}");
        // Treating the points as independent is far too optimistic.
        assert!(m0 > 3.0 * m, "NEES without {m0}, with {m}");
    }

    /// Every trial draws one range error `c` per station, shared by all its points (each
    /// moves by `c r²` along its ray from the station's viewpoint), plus independent noise.
    #[test]
    fn the_leg_covariance_carries_a_range_error_common_to_a_station() {
        let truth = Se3::new(
            So3::exp(&Vector3::new(0.01, -0.02, 0.2)),
            Vector3::new(3.0, 0.4, 0.05),
        );
        let sigma_c = 5e-4;
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut rng = StdRng::seed_from_u64(11);
        let viewpoint = Vector3::new(0.5, 0.0, -1.5);
        let (mut with, mut without) = (vec![], vec![]);
        for _ in 0..40 {
            let (ca, cb) = (
                sigma_c * unit.sample(&mut rng),
                sigma_c * unit.sample(&mut rng),
            );
            let (mut a, mut b) = (vec![], vec![]);
            for i in 0..80 {
                let yaw = (-60.0 + 120.0 * (i % 16) as f64 / 15.0).to_radians();
                let r = 5.0 + 0.1 * (i % 60) as f64;
                let p_a = Vector3::new(r * yaw.cos(), r * yaw.sin(), 0.2 * (i % 3) as f64);
                let p_b = truth.inverse().transform_point(&p_a);
                let mut d = [0.0f32; 128];
                d[i % 128] = 1.0 + (i / 128) as f32;
                let mut mk = |p: Vector3<f64>, c: f64| {
                    let s = 0.0005 * p.norm();
                    let noise = Vector3::new(
                        unit.sample(&mut rng),
                        unit.sample(&mut rng),
                        unit.sample(&mut rng),
                    ) * s;
                    StationPoint {
                        p_rover: p + common_range_shift(&p, &viewpoint) * c + noise,
                        cov_rover: Matrix3::identity() * s * s,
                        cov_pixel_rover: Matrix3::identity() * s * s,
                        pose_shares: vec![],
                        descriptor: d,
                    }
                };
                a.push(mk(p_a, ca));
                b.push(mk(p_b, cb));
            }
            let side = |p| Side {
                points: p,
                block_covariance: None,
                viewpoint_rover: viewpoint,
            };
            for (sc, out) in [(sigma_c, &mut with), (0.0, &mut without)] {
                let opts = LocalizeOptions {
                    inlier_floor_m: 0.1,
                    common_range_sigma_per_m: sc,
                    ..LocalizeOptions::default()
                };
                let l = localize_stations(&side(&a), &side(&b), &opts).unwrap();
                assert!(l.inliers >= 70, "{}", l.inliers);
                out.push(position_nees(&l.T_A_B, &l.leg.covariance, &truth.translation).unwrap());
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        // χ²₃: mean 3; 40 draws put the mean within about ±1.2 (95 %).
        let (m, m0) = (mean(&with), mean(&without));
        assert!(m > 1.8 && m < 4.2, "position NEES with the range term {m}");
        // Without it the leg position is far too optimistic.
        assert!(m0 > 3.0 * m, "position NEES without {m0}, with {m}");
    }

    #[test]
    fn too_few_matches_is_an_error() {
        let (a, b, _) = points(1, 4);
        assert!(matches!(
            localize(&a, &b, &LocalizeOptions::default()),
            Err(NavError::TooFewTiePoints { .. })
        ));
    }

    #[test]
    fn chaining_composes_poses_and_grows_the_covariance() {
        let T1 = Se3::new(
            So3::exp(&Vector3::new(0.0, 0.0, 0.3)),
            Vector3::new(1.0, 0.0, 0.0),
        );
        let c = Matrix6::identity() * 1e-4;
        let (T2, c2) = chain(&Se3::identity(), &Matrix6::zeros(), &T1, &c);
        assert_eq!(T2, T1);
        assert!((c2 - c).norm() < 1e-15);
        let (T3, c3) = chain(&T2, &c2, &T1, &c);
        assert!(((T3.translation) - (T1 * T1).translation).norm() < 1e-12);
        assert!(c3.trace() > c2.trace());
    }
}
