//! Station-to-station localization (seed 000): the rover pose at station B relative to
//! station A from the terrain points both stations intersect, without an initial value.
//!
//! Problem: `S_A_B` (`p_A = s R p_B + t`) between the rover frames of two stations, with its
//! covariance, then `T_world_rover(B) = T_world_rover(A) · T_A_B`, chained over a traverse.
//!
//! Method:
//! 1. Station points: every tie point of a station with a Navcam-left observation, intersected
//!    at the adjusted poses ([`crate::block_adjustment`]) with its covariance — image noise at
//!    the adjustment's σ̂0 plus the pose covariances of the views (the "complete" error model
//!    of seed 002 eq. 7; range-dependent by construction: the covariance grows with the square
//!    of the distance).
//! 2. Matches between stations: the points' SIFT descriptors (ratio test, mutual check) —
//!    globally, as seed 000 (no initial value), or, given the telemetered relative pose
//!    ([`LocalizeOptions::prior_T_A_B`]), guided: each point of B is moved into A's frame by
//!    the prior and matched among A's points within [`LocalizeOptions::prior_radius_m`]
//!    (ratio test among those candidates, one A point per B point). The prior only restricts
//!    the search; the pose comes from the points alone. Guided matching falls back to global
//!    matching when it finds too few matches.
//! 3. RANSAC (LO-RANSAC of [`roverloc_geom::ransac`]) on the 3D–3D matches: minimal samples of
//!    3 solved by Umeyama, residual the Mahalanobis distance of `p_A − (s R p_B + t)` under
//!    `Σ_A + R Σ_B Rᵀ` (threshold [`LocalizeOptions::inlier_mahalanobis`]); inliers refined by
//!    Umeyama.
//! 4. The rigorous WTLS similarity on the inliers ([`roverloc_geom::similarity::wtls()`]) with
//!    both covariance sets, giving `S_A_B` and its 7×7 covariance `[t, δθ, s]`; Umeyama on the
//!    same inliers is kept as the seed's unweighted baseline.
//! 5. Chaining: `T_world_k = T_world_{k−1} · T_{k−1,k}` with the right-tangent covariance
//!    `Σ_k = Ad(T_step⁻¹) Σ_{k−1} Ad(T_step⁻¹)ᵀ + Σ_step`, where `Σ_step` maps `[δt, δθ]`
//!    into `[ρ; φ]` by `ρ = Rᵀ δt` (scale marginalised).
//!
//! Conventions: `T_a_b` maps frame b into frame a; `rover_A`, `rover_B` the rover frames at
//! the stations. Failure modes: fewer than [`LocalizeOptions::min_inliers`] consistent matches
//! → [`NavError::TooFewTiePoints`]; solver failures → [`NavError::Similarity`].

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::lie::{Se3, So3};
use roverloc_geom::ransac::{Estimator, RansacOptions, lo_ransac};
use roverloc_geom::similarity::{WtlsOptions, umeyama, wtls};
use roverloc_image::matching::{MatchOptions, match_l2};
use roverloc_image::sift::Descriptor;

use crate::NavError;
use crate::block_adjustment::Adjustment;
use crate::station_ties::{CameraRole, StationTies, intersect};

/// A terrain point of one station, in its rover frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StationPoint {
    /// Position, metres.
    pub p_rover: Vector3<f64>,
    /// Covariance, m².
    pub cov_rover: Matrix3<f64>,
    /// Descriptor (first Navcam-left observation).
    #[serde(with = "crate::station_products::descriptor_serde")]
    pub descriptor: Descriptor,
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
            let (q, c) = intersect(
                &ties.setup.images,
                &adj.T_rover_cam,
                &p.observations,
                sigma_px,
                Some(&adj.pose_covariance),
            )?;
            Some(StationPoint {
                p_rover: q,
                cov_rover: c,
                descriptor: d,
            })
        })
        .collect()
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
        }
    }
}

/// A station-to-station solution.
#[derive(Debug, Clone, PartialEq)]
pub struct StationLocalization {
    /// `T_rover(A)_rover(B)` from WTLS (scale dropped).
    pub T_A_B: Se3,
    /// Its 6×6 covariance (right tangent `[ρ; φ]`).
    pub covariance: Matrix6<f64>,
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

/// Localizes station B relative to station A from their station points (module doc).
///
/// # Errors
/// [`NavError::TooFewTiePoints`] or [`NavError::Similarity`].
pub fn localize(
    a: &[StationPoint],
    b: &[StationPoint],
    opts: &LocalizeOptions,
) -> Result<StationLocalization, NavError> {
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
    let m = match &opts.prior_T_A_B {
        Some(T) => {
            let g = guided_matches(&a, &b, T, opts);
            if g.len() >= opts.min_inliers.max(3) * 2 {
                g
            } else {
                global()
            }
        }
        None => global(),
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
    let covariance = se3_covariance_from_similarity(&T_A_B, &C7);
    Ok(StationLocalization {
        T_A_B,
        covariance,
        scale: w.scale,
        similarity_covariance: C7,
        variance_factor: w.variance_factor,
        T_A_B_umeyama: Se3::new(u.rotation, u.translation),
        matches: m.len(),
        inliers: idx.len(),
        time_similarity_s,
        time_matching_s,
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
                descriptor: d,
            });
            b.push(StationPoint {
                p_rover: p_b + jitter(sb, &mut rng),
                cov_rover: Matrix3::identity() * sb * sb,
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
            let l = localize(&a, &b, &LocalizeOptions::default()).unwrap();
            assert!(l.inliers >= 40 && l.inliers <= 50, "{}", l.inliers);
            let e = (l.T_A_B.translation - truth.translation).norm();
            assert!(e < 0.02, "seed {seed}: {e}");
            nees.push(pose_nees(&l.T_A_B, &l.covariance, &truth).unwrap());
        }
        let mean = nees.iter().sum::<f64>() / nees.len() as f64;
        // χ²(6) has mean 6; 20 draws: the mean lies within about ±2.5 of it.
        assert!(mean > 3.0 && mean < 10.0, "mean NEES {mean}");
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
