//! One station end to end — tie points ([`crate::station_ties`]), the three adjustment
//! methods ([`crate::block_adjustment`]), station points for localization
//! ([`crate::station_localization::station_points`]) — with the warnings a ground team needs
//! (too few tie points, no Hazcam pair, Navcam pairs not linked to the Hazcam) and, when the
//! data set has truth, the seed-002 Table-I errors of every method (and the NEES of each
//! method's pair poses). A traverse ([`localize_traverse`]) localizes consecutive stations,
//! checks every leg against the telemetered relative pose (Mahalanobis gate under both
//! covariances; on failure a telemetry-guided retry, then the telemetry with a typed
//! [`LegFallback`]) and chains the legs with the cross covariance of the block pose errors
//! and of the common range error ([`crate::station_localization`], step 4) consecutive legs
//! share.

use std::time::Instant;

use roverloc_data::{Station, StationTruth};
use roverloc_geom::rover::RoverModel;

use crate::NavError;
use crate::block_adjustment::{
    AdjustMethod, AdjustOptions, Adjustment, adjust_station, pose_errors,
};
use nalgebra::{DMatrix, Matrix3, Matrix6, SMatrix, Vector3};
use roverloc_geom::lie::Se3;

use crate::station_localization::{
    LocalizeOptions, Side, StationLocalization, StationPoint, localize_stations, pose_nees,
    station_points,
};
use crate::station_ties::{StationTies, TieOptions, station_tie_points};

/// Options of [`process_station`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StationOptions {
    /// Tie points.
    pub ties: TieOptions,
    /// Adjustment.
    pub adjust: AdjustOptions,
    /// Warn when fewer adjustment tie points than this link the station's camera pairs.
    pub min_tie_points: usize,
}

/// A processed station.
#[derive(Debug, Clone)]
pub struct StationResult {
    /// Station number.
    pub index: usize,
    /// Tie points.
    pub ties: StationTies,
    /// The three methods.
    pub adjustment: Adjustment,
    /// Station points (rover frame) for localization.
    pub points: Vec<StationPoint>,
    /// Warnings (also logged).
    pub warnings: Vec<String>,
    /// Covariance of a common rotation of the whole Navcam block (rover axes, rad²): the mean
    /// of the proposed per-pair attitude covariances. The station points share this error,
    /// which their own covariances (independent per point) cannot carry.
    pub frame_rotation_covariance: Matrix3<f64>,
    /// Pivot of that rotation: the mean left-Navcam centre (rover frame).
    pub frame_pivot_rover: Vector3<f64>,
    /// Seconds for the whole station.
    pub time_s: f64,
}

/// What station-to-station localization uses of a processed station: its station points and
/// the common rotation error of its Navcam block. Implemented by [`StationResult`] and by its
/// persisted form [`crate::station_products::StationProducts`], so that a traverse can be
/// localized from stations adjusted in an earlier run.
pub trait LocalizationInput {
    /// Station points (rover frame).
    fn station_points(&self) -> &[StationPoint];
    /// [`StationResult::frame_rotation_covariance`].
    fn frame_rotation_covariance(&self) -> Matrix3<f64>;
    /// [`StationResult::frame_pivot_rover`].
    fn frame_pivot_rover(&self) -> Vector3<f64>;
    /// The joint covariance of the station's camera-pair pose blocks
    /// ([`Adjustment::block_covariance`]).
    fn block_covariance(&self) -> Option<&DMatrix<f64>>;
}

impl LocalizationInput for StationResult {
    fn station_points(&self) -> &[StationPoint] {
        &self.points
    }
    fn frame_rotation_covariance(&self) -> Matrix3<f64> {
        self.frame_rotation_covariance
    }
    fn frame_pivot_rover(&self) -> Vector3<f64> {
        self.frame_pivot_rover
    }
    fn block_covariance(&self) -> Option<&DMatrix<f64>> {
        self.adjustment.block_covariance.as_ref()
    }
}

/// Errors of one method against the truth (seed 002 Table I).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MethodErrors {
    /// Method key.
    pub method: &'static str,
    /// Left-Navcam position error δ of each pair, metres.
    pub position_error_m: Vec<f64>,
    /// Rotation angle of `R_est·R_trueᵀ` of each pair, radians.
    pub angle_error_rad: Vec<f64>,
    /// Mean δ, metres.
    pub mean_position_error_m: f64,
    /// Mean angle error, radians.
    pub mean_angle_error_rad: f64,
    /// Normalised error squared `ξᵀ Σ⁻¹ ξ`, `ξ = log(T_est⁻¹ T_true)`, of each pair with a
    /// covariance (χ²₆ for a consistent estimate: mean 6, 95 % below 12.59).
    pub pose_nees: Vec<f64>,
}

/// Processes one station (module doc).
///
/// # Errors
/// [`NavError`] for unreadable images, invalid joint angles or an unsolvable problem.
pub fn process_station(
    station: &Station,
    rig: &RoverModel,
    opts: &StationOptions,
) -> Result<StationResult, NavError> {
    let t0 = Instant::now();
    let mut warnings = Vec::new();
    if station.navcam_pairs.is_empty() {
        return Err(NavError::TooFewTiePoints {
            what: format!("Navcam pairs at station {}", station.index),
            needed: 1,
            got: 0,
        });
    }
    if station.hazcam_pair.is_none() {
        warnings.push(format!(
            "station {}: no Hazcam pair — BA+Geometry is skipped and the proposed adjustment relies on the joint-angle priors and the Navcam overlaps",
            station.index
        ));
    }
    let ties = station_tie_points(station, rig, &opts.ties)?;
    if ties.stats.selected < opts.min_tie_points {
        warnings.push(format!(
            "station {}: only {} tie points link its camera pairs (at least {} wanted); the adjusted poses stay close to the joint-angle poses",
            station.index, ties.stats.selected, opts.min_tie_points
        ));
    }
    let adjustment = adjust_station(&ties, station, rig, &opts.adjust)?;
    if station.hazcam_pair.is_some() && !adjustment.hazcam_used {
        warnings.push(format!(
            "station {}: fewer than {} tie points link the Navcams to the Hazcam; the Hazcam is left out and BA+Geometry is not run",
            station.index, opts.adjust.min_hazcam_ties
        ));
    }
    if let Some(g) = &adjustment.ba_geometry {
        let not: Vec<usize> = g
            .pairs
            .iter()
            .filter(|p| !p.adjusted)
            .map(|p| p.index)
            .collect();
        if !not.is_empty() {
            warnings.push(format!(
                "station {}: Navcam pairs {not:?} share no tie points with the Hazcam; BA+Geometry keeps their joint-angle poses",
                station.index
            ));
        }
    }
    let sigma = adjustment
        .proposed
        .sigma0_px
        .unwrap_or(opts.adjust.pixel_sigma_px)
        .max(opts.adjust.pixel_sigma_px);
    let points = station_points(&ties, &adjustment, sigma);
    let (mut frame_rotation_covariance, mut frame_pivot_rover) =
        (Matrix3::zeros(), Vector3::zeros());
    let n = adjustment.proposed.pairs.len().max(1) as f64;
    for p in &adjustment.proposed.pairs {
        let r = p.T_rover_navcam_l.r();
        if let Some(c) = p.covariance {
            frame_rotation_covariance += r * c.fixed_view::<3, 3>(3, 3) * r.transpose() / n;
        }
        frame_pivot_rover += p.T_rover_navcam_l.translation / n;
    }
    for w in &warnings {
        tracing::warn!("{w}");
    }
    Ok(StationResult {
        index: station.index,
        ties,
        adjustment,
        points,
        warnings,
        frame_rotation_covariance,
        frame_pivot_rover,
        time_s: t0.elapsed().as_secs_f64(),
    })
}

/// Errors of every method against the station's truth (pairs without truth are skipped).
pub fn evaluate(adj: &Adjustment, truth: &StationTruth) -> Vec<MethodErrors> {
    [
        AdjustMethod::ClassicalTr,
        AdjustMethod::BaGeometry,
        AdjustMethod::Proposed,
    ]
    .into_iter()
    .filter_map(|m| adj.method(m))
    .map(|r| {
        let (mut d, mut a, mut nees) = (vec![], vec![], vec![]);
        for p in &r.pairs {
            if let Some(t) = truth.T_rover_navcam_l(p.index) {
                let (e, g) = pose_errors(&p.T_rover_navcam_l, &t);
                d.push(e);
                a.push(g);
                if let Some(x) = p
                    .covariance
                    .and_then(|c| pose_nees(&p.T_rover_navcam_l, &c, &t))
                {
                    nees.push(x);
                }
            }
        }
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        MethodErrors {
            method: r.method.key(),
            mean_position_error_m: mean(&d),
            mean_angle_error_rad: mean(&a),
            position_error_m: d,
            angle_error_rad: a,
            pose_nees: nees,
        }
    })
    .collect()
}

/// The part of a leg's covariance from the common rotation errors of the two stations' Navcam
/// blocks: a rotation δ of A's block about its pivot `m_A` moves `T_A_B` by the left
/// perturbation `[m_A × δ; δ]`, i.e. by `Ad(T⁻¹)[[m_A]×; I] δ` in its right tangent; one of B's
/// block by the right perturbation `−[[m_B]×; I] δ`. An approximation for stations without
/// the joint block covariance ([`LocalizationInput::block_covariance`]), which
/// [`localize_traverse`] uses instead when both stations have it.
pub fn frame_covariance<R: LocalizationInput>(T_A_B: &Se3, a: &R, b: &R) -> Matrix6<f64> {
    frame_covariance_of(T_A_B, a, true) + frame_covariance_of(T_A_B, b, false)
}

/// One side of [`frame_covariance`]: station `r` as A (`as_a`) or as B.
fn frame_covariance_of<R: LocalizationInput>(T_A_B: &Se3, r: &R, as_a: bool) -> Matrix6<f64> {
    let mut j = SMatrix::<f64, 6, 3>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&r.frame_pivot_rover().cross_matrix());
    j.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&Matrix3::identity());
    let j = if as_a {
        T_A_B.inverse().adjoint() * j
    } else {
        -j
    };
    let m = j * r.frame_rotation_covariance() * j.transpose();
    0.5 * (m + m.transpose())
}

/// Why a leg does not use its image-based solution.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LegFallback {
    /// No solution (too few tie points, solver failure).
    NoSolution {
        /// The error.
        error: String,
    },
    /// The solution disagrees with the telemetered relative pose beyond the gate
    /// ([`LocalizeOptions::telemetry_gate_chi2`]), also after a telemetry-guided retry.
    TelemetryMismatch {
        /// Squared Mahalanobis distance of the rejected solution from the telemetry.
        mahalanobis2: f64,
        /// The gate.
        threshold: f64,
        /// Position difference, metres.
        position_difference_m: f64,
        /// Rotation difference, degrees.
        rotation_difference_deg: f64,
    },
}

impl std::fmt::Display for LegFallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LegFallback::NoSolution { error } => write!(f, "{error}"),
            LegFallback::TelemetryMismatch {
                mahalanobis2,
                threshold,
                position_difference_m,
                rotation_difference_deg,
            } => write!(
                f,
                "the image solution is {position_difference_m:.3} m / {rotation_difference_deg:.2}° from the telemetry (Mahalanobis² {mahalanobis2:.1} > {threshold:.1})"
            ),
        }
    }
}

/// The check of a leg's image solution against the telemetered relative pose.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TelemetryCheck {
    /// Squared Mahalanobis distance `ξᵀ (Σ_leg + Σ_tel)⁻¹ ξ`, `ξ = log(T_tel⁻¹ T_est)`.
    pub mahalanobis2: f64,
    /// Position difference, metres.
    pub position_difference_m: f64,
    /// Rotation difference, degrees.
    pub rotation_difference_deg: f64,
    /// Whether it passed the gate.
    pub passed: bool,
    /// Whether the solution kept is that of the telemetry-guided retry.
    pub retried: bool,
}

/// Checks `T_est` (covariance `cov`) against the telemetered `T_tel` (covariance `cov_tel`).
pub fn telemetry_check(
    T_est: &Se3,
    cov: &Matrix6<f64>,
    T_tel: &Se3,
    cov_tel: &Matrix6<f64>,
    gate: f64,
) -> TelemetryCheck {
    // First order: ξ = log(T_tel⁻¹ T_est) has covariance Σ_est + Σ_tel for a small ξ.
    let xi = T_est.minus(T_tel);
    let c = cov + cov_tel;
    let d2 = c
        .try_inverse()
        .map_or(f64::INFINITY, |ci| (xi.transpose() * ci * xi)[(0, 0)]);
    TelemetryCheck {
        mahalanobis2: d2,
        position_difference_m: (T_est.translation - T_tel.translation).norm(),
        rotation_difference_deg: (T_est.rotation * T_tel.rotation.inverse())
            .angle()
            .to_degrees(),
        passed: d2 <= gate,
        retried: false,
    }
}

/// One leg of a traverse.
#[derive(Debug, Clone)]
pub struct Leg {
    /// Station numbers (from, to).
    pub stations: (usize, usize),
    /// `T_rover(A)_rover(B)` used in the WTLS chain.
    pub T_A_B: Se3,
    /// Its covariance (right tangent), marginal.
    pub covariance: Matrix6<f64>,
    /// `T_A_B` by Umeyama (the telemetry's when the leg fell back).
    pub T_A_B_umeyama: Se3,
    /// The localization (the one kept, or the rejected one when the leg fell back), or the
    /// error.
    pub localization: Result<StationLocalization, String>,
    /// Its check against the telemetry (`None` without a solution).
    pub telemetry_check: Option<TelemetryCheck>,
    /// Why the leg uses the telemetry (`None`: it uses the image solution).
    pub fallback: Option<LegFallback>,
}

impl Leg {
    /// Whether the leg uses its image-based solution.
    pub fn uses_images(&self) -> bool {
        self.fallback.is_none()
    }
}

/// A localized traverse.
#[derive(Debug, Clone)]
pub struct TraverseLocalization {
    /// Legs between consecutive stations.
    pub legs: Vec<Leg>,
    /// `T_world_rover` of every station, WTLS chain.
    pub T_world_rover: Vec<Se3>,
    /// Covariances of the chain (right tangent), accumulated.
    pub covariance: Vec<Matrix6<f64>>,
    /// `T_world_rover` of every station, Umeyama chain.
    pub T_world_rover_umeyama: Vec<Se3>,
    /// Warnings.
    pub warnings: Vec<String>,
}

/// One leg's image solution: localization at the telemetered prior (or none), its leg
/// covariance (with the frame approximation for stations without block covariance).
fn solve_leg<R: LocalizationInput>(
    ra: &R,
    rb: &R,
    lopts: &LocalizeOptions,
) -> Result<(StationLocalization, Matrix6<f64>), String> {
    let (ca, cb) = (ra.block_covariance(), rb.block_covariance());
    let side_a = Side {
        points: ra.station_points(),
        block_covariance: ca,
        viewpoint_rover: ra.frame_pivot_rover(),
    };
    let side_b = Side {
        points: rb.station_points(),
        block_covariance: cb,
        viewpoint_rover: rb.frame_pivot_rover(),
    };
    let l = localize_stations(&side_a, &side_b, lopts).map_err(|e| e.to_string())?;
    let mut C = l.leg.covariance;
    if ca.is_none() {
        C += frame_covariance_of(&l.T_A_B, ra, true);
    }
    if cb.is_none() {
        C += frame_covariance_of(&l.T_A_B, rb, false);
    }
    Ok((l, C))
}

/// Localizes consecutive stations and chains them from `T_world_first` (the first station's
/// pose, with zero covariance). With `opts.prior_T_A_B` set (to any value), every leg is
/// guided by the telemetered relative pose of its two stations.
///
/// Every image solution is checked against the telemetered relative pose
/// ([`telemetry_check`], covariance [`LocalizeOptions::telemetry`], gate
/// [`LocalizeOptions::telemetry_gate_chi2`]). A leg that fails the check is solved again with
/// telemetry-guided matches only (the usual cause is a wrong RANSAC consensus among global
/// matches, e.g. across a long leg bridging a failed station); if that fails too, or there
/// is no solution at all, the leg falls back to the telemetry's relative pose with its stated
/// covariance, a warning and a typed [`LegFallback`].
///
/// Chaining keeps the correlation between consecutive legs: station k's block pose errors
/// `δ_k` enter the leg into k (as B) and the leg out of k (as A), so the chain carries the
/// cross covariance `X_k = Cov(ξ_k, δ_k)`: `Σ_{k+1} = A Σ_k Aᵀ + Σ_leg + A X_k S_Aᵀ +
/// S_A X_kᵀ Aᵀ`, `X_{k+1} = S_B C_{k+1}` (`A = Ad(T_leg⁻¹)`, `S_A`, `S_B` the leg's
/// sensitivities to the block errors, `C` the block covariance). Station k's common range
/// error `c_k` is shared the same way: with `x_k = Cov(ξ_world_k, c_k)/σ_c = g_B` of the leg
/// into k, the leg out of k adds `A x_k g_Aᵀ + g_A x_kᵀ Aᵀ`
/// ([`crate::station_localization::LegCovariance::common_range_a`]).
pub fn localize_traverse<R: LocalizationInput>(
    stations: &[(&Station, &R)],
    T_world_first: Se3,
    opts: &LocalizeOptions,
) -> TraverseLocalization {
    let mut out = TraverseLocalization {
        legs: vec![],
        T_world_rover: vec![T_world_first],
        covariance: vec![Matrix6::zeros()],
        T_world_rover_umeyama: vec![T_world_first],
        warnings: vec![],
    };
    // Cov(ξ_world_k, δ_k) of the current station, and Cov(ξ_world_k, c_k) / σ_c.
    let mut X = DMatrix::<f64>::zeros(6, 0);
    let mut x_range = nalgebra::Vector6::<f64>::zeros();
    for w in stations.windows(2) {
        let ((sa, ra), (sb, rb)) = (w[0], w[1]);
        let T_tel = sa.telemetry.T_world_rover.inverse() * sb.telemetry.T_world_rover;
        let C_tel = opts.telemetry.covariance(&T_tel);
        let lopts = LocalizeOptions {
            prior_T_A_B: opts.prior_T_A_B.map(|_| T_tel),
            ..opts.clone()
        };
        let first = solve_leg(ra, rb, &lopts);
        let check = |x: &(StationLocalization, Matrix6<f64>)| {
            telemetry_check(&x.0.T_A_B, &x.1, &T_tel, &C_tel, opts.telemetry_gate_chi2)
        };
        let mut chosen: Result<(StationLocalization, Matrix6<f64>), String> = first;
        let mut tcheck = chosen.as_ref().ok().map(check);
        if let Some(c) = tcheck.filter(|c| !c.passed) {
            let msg = format!(
                "stations {} → {}: the image solution is {:.3} m / {:.2}° from the telemetry (Mahalanobis² {:.1} > {:.1}); retrying with telemetry-guided matches",
                sa.index,
                sb.index,
                c.position_difference_m,
                c.rotation_difference_deg,
                c.mahalanobis2,
                opts.telemetry_gate_chi2
            );
            tracing::warn!("{msg}");
            out.warnings.push(msg);
            let retry_opts = LocalizeOptions {
                prior_T_A_B: Some(T_tel),
                guided_only: true,
                ..opts.clone()
            };
            if let Ok(r) = solve_leg(ra, rb, &retry_opts) {
                let rc = check(&r);
                if rc.passed {
                    chosen = Ok(r);
                    tcheck = Some(TelemetryCheck {
                        retried: true,
                        ..rc
                    });
                }
            }
        }
        let fallback = match (&chosen, &tcheck) {
            (Err(e), _) => Some(LegFallback::NoSolution { error: e.clone() }),
            (Ok(_), Some(c)) if !c.passed => Some(LegFallback::TelemetryMismatch {
                mahalanobis2: c.mahalanobis2,
                threshold: opts.telemetry_gate_chi2,
                position_difference_m: c.position_difference_m,
                rotation_difference_deg: c.rotation_difference_deg,
            }),
            _ => None,
        };
        let k = out.T_world_rover.len() - 1;
        let used = chosen.as_ref().ok().filter(|_| fallback.is_none());
        let (T, C, Tu, Cn, Xn, xr) = match used {
            Some((l, C)) => {
                let to = |m: &Matrix6<f64>| DMatrix::from_fn(6, 6, |i, j| m[(i, j)]);
                let Ad = to(&l.T_A_B.inverse().adjoint());
                let mut m = &Ad * to(&out.covariance[k]) * Ad.transpose() + to(C);
                if X.ncols() > 0 && X.ncols() == l.leg.sensitivity_a.ncols() {
                    let cross = &Ad * &X * l.leg.sensitivity_a.transpose();
                    m += &cross + cross.transpose();
                }
                let cross_range = &Ad * to(&(x_range * l.leg.common_range_a.transpose()));
                m += &cross_range + cross_range.transpose();
                let Cn = Matrix6::from_fn(|i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
                let Xn = match rb.block_covariance() {
                    Some(Cb) if l.leg.sensitivity_b.ncols() == Cb.nrows() => {
                        &l.leg.sensitivity_b * Cb
                    }
                    _ => DMatrix::zeros(6, 0),
                };
                (l.T_A_B, *C, l.T_A_B_umeyama, Cn, Xn, l.leg.common_range_b)
            }
            None => {
                let why = fallback
                    .as_ref()
                    .map_or_else(|| "no solution".to_string(), ToString::to_string);
                let msg = format!(
                    "stations {} → {}: {why}; the leg uses the telemetry",
                    sa.index, sb.index
                );
                tracing::warn!("{msg}");
                out.warnings.push(msg);
                let A = T_tel.inverse().adjoint();
                let m = A * out.covariance[k] * A.transpose() + C_tel;
                (
                    T_tel,
                    C_tel,
                    T_tel,
                    0.5 * (m + m.transpose()),
                    DMatrix::zeros(6, 0),
                    nalgebra::Vector6::zeros(),
                )
            }
        };
        X = Xn;
        x_range = xr;
        out.T_world_rover.push(out.T_world_rover[k] * T);
        out.covariance.push(Cn);
        let Tu_n = out.T_world_rover_umeyama[k] * Tu;
        out.T_world_rover_umeyama.push(Tu_n);
        out.legs.push(Leg {
            stations: (sa.index, sb.index),
            T_A_B: T,
            covariance: C,
            T_A_B_umeyama: Tu,
            localization: chosen.map(|x| x.0),
            telemetry_check: tcheck,
            fallback,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal};
    use roverloc_data::Telemetry;
    use roverloc_geom::lie::So3;

    struct Input {
        points: Vec<StationPoint>,
    }

    impl LocalizationInput for Input {
        fn station_points(&self) -> &[StationPoint] {
            &self.points
        }
        fn frame_rotation_covariance(&self) -> Matrix3<f64> {
            Matrix3::zeros()
        }
        fn frame_pivot_rover(&self) -> Vector3<f64> {
            Vector3::zeros()
        }
        fn block_covariance(&self) -> Option<&DMatrix<f64>> {
            None
        }
    }

    fn station(index: usize, T_world_rover: Se3) -> Station {
        Station {
            dir: ".".into(),
            file: "station.toml".into(),
            index,
            time_s: index as f64,
            telemetry: Telemetry {
                imu_ypr_rad: [0.0; 3],
                odometry_position_m: T_world_rover.translation,
                odometer_distance_m: 3.0,
                T_world_rover,
            },
            navcam_pairs: vec![],
            hazcam_pair: None,
        }
    }

    fn descriptor(i: usize) -> roverloc_image::sift::Descriptor {
        let mut d = [0.0f32; 128];
        for (k, v) in d.iter_mut().enumerate() {
            *v = ((i * 131 + k * 7) % 97) as f32;
        }
        d
    }

    fn point(p: Vector3<f64>, i: usize, sigma: f64) -> StationPoint {
        StationPoint {
            p_rover: p,
            cov_rover: Matrix3::identity() * sigma * sigma,
            cov_pixel_rover: Matrix3::identity() * sigma * sigma,
            pose_shares: vec![],
            descriptor: descriptor(i),
        }
    }

    /// Station A's points and B's: `n_true` points at the true relative pose and `n_ghost`
    /// (a repeated texture) whose descriptors match a geometry `T_ghost` instead.
    fn scene(n_true: usize, n_ghost: usize, T_true: &Se3, T_ghost: &Se3) -> (Input, Input) {
        let mut rng = StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.002).unwrap();
        let (mut a, mut b) = (vec![], vec![]);
        for i in 0..n_true + n_ghost {
            let x = Vector3::new(
                4.0 + (i % 7) as f64 * 0.9,
                -4.0 + (i % 11) as f64 * 0.8,
                0.4 + 0.3 * ((i * 5) % 3) as f64,
            );
            let T = if i < n_true { T_true } else { T_ghost };
            let j = Vector3::new(noise.sample(&mut rng), noise.sample(&mut rng), 0.0);
            a.push(point(x + j, i, 0.003));
            b.push(point(T.inverse().transform_point(&x), i, 0.003));
        }
        (Input { points: a }, Input { points: b })
    }

    #[test]
    fn a_solution_far_from_the_telemetry_is_retried_guided_then_falls_back() {
        let T_true = Se3::new(
            So3::exp(&Vector3::new(0.0, 0.0, 0.05)),
            Vector3::new(3.0, 0.2, 0.0),
        );
        let T_ghost = Se3::new(
            So3::exp(&Vector3::new(0.0, 0.0, 0.15)),
            Vector3::new(3.8, -0.6, 0.0),
        );
        let sa = station(0, Se3::identity());
        // Telemetry close to the truth (3 cm, 0.3°).
        let T_tel = T_true
            * Se3::new(
                So3::exp(&Vector3::new(0.0, 0.0, 0.005)),
                Vector3::new(0.03, 0.0, 0.0),
            );
        let sb = station(1, T_tel);
        let opts = LocalizeOptions::default(); // global matching, no prior
        // The ghost texture outnumbers the true matches: global RANSAC picks it, the check
        // rejects it, the telemetry-guided retry finds the true pose.
        let (a, b) = scene(20, 40, &T_true, &T_ghost);
        let t = localize_traverse(&[(&sa, &a), (&sb, &b)], Se3::identity(), &opts);
        let leg = &t.legs[0];
        let c = leg.telemetry_check.unwrap();
        assert!(leg.uses_images(), "{:?}", leg.fallback);
        assert!(c.retried && c.passed, "{c:?}");
        assert!((leg.T_A_B.translation - T_true.translation).norm() < 0.02);
        assert!(t.warnings.iter().any(|w| w.contains("retrying")));
        // Ghosts alone: no consistent guided solution either → telemetry, typed reason.
        let (a, b) = scene(0, 40, &T_true, &T_ghost);
        let t = localize_traverse(&[(&sa, &a), (&sb, &b)], Se3::identity(), &opts);
        let leg = &t.legs[0];
        assert!(!leg.uses_images());
        assert!(
            matches!(leg.fallback, Some(LegFallback::TelemetryMismatch { mahalanobis2, threshold, .. }) if mahalanobis2 > threshold),
            "{:?}",
            leg.fallback
        );
        assert_eq!(leg.T_A_B, T_tel);
        assert_eq!(leg.covariance, opts.telemetry.covariance(&T_tel));
        // A correct solution passes unchanged.
        let (a, b) = scene(40, 0, &T_true, &T_ghost);
        let t = localize_traverse(&[(&sa, &a), (&sb, &b)], Se3::identity(), &opts);
        let c = t.legs[0].telemetry_check.unwrap();
        assert!(c.passed && !c.retried && t.legs[0].uses_images());
        assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    }

    /// Three stations in a row, each with one range error `c` common to its points (drawn
    /// per trial): station 1's enters both legs with errors of the same sign along the
    /// track, and only the chained covariance with that cross term predicts the error of
    /// station 2 along the track.
    #[test]
    fn the_chain_carries_the_range_error_shared_by_consecutive_legs() {
        let sigma_c = 2e-4;
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut rng = StdRng::seed_from_u64(5);
        let truth: Vec<Se3> = (0..3)
            .map(|k| {
                Se3::new(
                    So3::exp(&Vector3::new(0.0, 0.0, 0.03 * k as f64)),
                    Vector3::new(3.0 * k as f64, 0.2 * k as f64, 0.0),
                )
            })
            .collect();
        let stations: Vec<Station> = truth
            .iter()
            .enumerate()
            .map(|(k, T)| station(k, *T))
            .collect();
        let opts = LocalizeOptions {
            inlier_floor_m: 0.1,
            common_range_sigma_per_m: sigma_c,
            ..LocalizeOptions::default()
        };
        let (mut with, mut without) = (vec![], vec![]);
        for _ in 0..200 {
            let inputs: Vec<Input> = truth
                .iter()
                .map(|T| {
                    let c = sigma_c * unit.sample(&mut rng);
                    let points = (0..90)
                        .map(|i| {
                            let x = Vector3::new(
                                8.0 + (i % 9) as f64 * 0.7,
                                -4.0 + (i % 10) as f64 * 0.9,
                                0.5 + 0.2 * (i % 3) as f64,
                            );
                            let p = T.inverse().transform_point(&x);
                            let s = 0.0003 * p.norm();
                            let e = Vector3::new(
                                unit.sample(&mut rng),
                                unit.sample(&mut rng),
                                unit.sample(&mut rng),
                            );
                            // The viewpoint is the rover origin: c r² along the ray.
                            point(p + p * p.norm() * c + e * s, i, s)
                        })
                        .collect();
                    Input { points }
                })
                .collect();
            let pairs: Vec<(&Station, &Input)> = stations.iter().zip(&inputs).collect();
            let t = localize_traverse(&pairs, Se3::identity(), &opts);
            assert!(t.legs.iter().all(Leg::uses_images), "{:?}", t.warnings);
            // Normalised squared error of station 2 along the track (world x).
            let T2 = &t.T_world_rover[2];
            let z2 = |C: &Matrix6<f64>| {
                let c: Matrix3<f64> = T2.r() * C.fixed_view::<3, 3>(0, 0) * T2.r().transpose();
                (T2.translation.x - truth[2].translation.x).powi(2) / c[(0, 0)]
            };
            with.push(z2(&t.covariance[2]));
            // The same legs chained without the cross term.
            let (_, c1) = crate::station_localization::chain(
                &Se3::identity(),
                &Matrix6::zeros(),
                &t.legs[0].T_A_B,
                &t.legs[0].covariance,
            );
            let (_, c2) = crate::station_localization::chain(
                &t.T_world_rover[1],
                &c1,
                &t.legs[1].T_A_B,
                &t.legs[1].covariance,
            );
            without.push(z2(&c2));
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (m, m0) = (mean(&with), mean(&without));
        // χ²₁: mean 1; 200 draws put the mean within about ±0.2 (95 %).
        assert!(
            m > 0.75 && m < 1.35,
            "chained along-track z² {m} (without the cross term {m0})"
        );
        assert!(m0 > 1.8, "without the cross term {m0}, with {m}");
    }

    #[test]
    fn no_solution_falls_back_to_the_telemetry_with_its_covariance() {
        let sa = station(0, Se3::identity());
        let sb = station(1, Se3::new(So3::identity(), Vector3::new(3.0, 0.0, 0.0)));
        let (a, b) = (Input { points: vec![] }, Input { points: vec![] });
        let opts = LocalizeOptions::default();
        let t = localize_traverse(&[(&sa, &a), (&sb, &b)], Se3::identity(), &opts);
        assert!(matches!(
            t.legs[0].fallback,
            Some(LegFallback::NoSolution { .. })
        ));
        assert!(t.legs[0].telemetry_check.is_none());
        let sp = 0.1 * 3.0 + 0.05;
        assert!((t.covariance[1][(0, 0)] - sp * sp).abs() < 1e-12);
    }
}
