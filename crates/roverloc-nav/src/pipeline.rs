//! One station end to end — tie points ([`crate::station_ties`]), the three adjustment
//! methods ([`crate::block_adjustment`]), station points for localization
//! ([`crate::station_localization::station_points`]) — with the warnings a ground team needs
//! (too few tie points, no Hazcam pair, Navcam pairs not linked to the Hazcam) and, when the
//! data set has truth, the seed-002 Table-I errors of every method.

use std::time::Instant;

use roverloc_data::{Station, StationTruth};
use roverloc_geom::rover::RoverModel;

use crate::NavError;
use crate::block_adjustment::{
    AdjustMethod, AdjustOptions, Adjustment, adjust_station, pose_errors,
};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};
use roverloc_geom::lie::Se3;

use crate::station_localization::{
    LocalizeOptions, StationLocalization, StationPoint, chain, localize, station_points,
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
        let (mut d, mut a) = (vec![], vec![]);
        for p in &r.pairs {
            if let Some(t) = truth.T_rover_navcam_l(p.index) {
                let (e, g) = pose_errors(&p.T_rover_navcam_l, &t);
                d.push(e);
                a.push(g);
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
        }
    })
    .collect()
}

/// The part of a leg's covariance from the common rotation errors of the two stations' Navcam
/// blocks: a rotation δ of A's block about its pivot `m_A` moves `T_A_B` by the left
/// perturbation `[m_A × δ; δ]`, i.e. by `Ad(T⁻¹)[[m_A]×; I] δ` in its right tangent; one of B's
/// block by the right perturbation `−[[m_B]×; I] δ`.
pub fn frame_covariance<R: LocalizationInput>(T_A_B: &Se3, a: &R, b: &R) -> Matrix6<f64> {
    let lever = |m: &Vector3<f64>| {
        let mut j = SMatrix::<f64, 6, 3>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.cross_matrix());
        j.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&Matrix3::identity());
        j
    };
    let ja = T_A_B.inverse().adjoint() * lever(&a.frame_pivot_rover());
    let jb = -lever(&b.frame_pivot_rover());
    let m = ja * a.frame_rotation_covariance() * ja.transpose()
        + jb * b.frame_rotation_covariance() * jb.transpose();
    0.5 * (m + m.transpose())
}

/// One leg of a traverse.
#[derive(Debug, Clone)]
pub struct Leg {
    /// Station numbers (from, to).
    pub stations: (usize, usize),
    /// `T_rover(A)_rover(B)` used in the WTLS chain.
    pub T_A_B: Se3,
    /// Its covariance (right tangent).
    pub covariance: Matrix6<f64>,
    /// `T_A_B` by Umeyama (the telemetry's when the leg failed).
    pub T_A_B_umeyama: Se3,
    /// The localization, or why it failed (the leg then uses the telemetry).
    pub localization: Result<StationLocalization, String>,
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

/// Localizes consecutive stations and chains them from `T_world_first` (the first station's
/// pose, with zero covariance). With `opts.prior_T_A_B` set (to any value), every leg is
/// guided by the telemetered relative pose of its two stations. A leg without a solution falls back to the telemetry's
/// relative pose with a loose covariance (σ 10 % of the distance + 5 cm, 1°) and a warning.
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
    for w in stations.windows(2) {
        let ((sa, ra), (sb, rb)) = (w[0], w[1]);
        let lopts = LocalizeOptions {
            prior_T_A_B: opts
                .prior_T_A_B
                .map(|_| sa.telemetry.T_world_rover.inverse() * sb.telemetry.T_world_rover),
            ..opts.clone()
        };
        let l =
            localize(ra.station_points(), rb.station_points(), &lopts).map_err(|e| e.to_string());
        let (T, C, Tu) = match &l {
            Ok(x) => (
                x.T_A_B,
                x.covariance + frame_covariance(&x.T_A_B, ra, rb),
                x.T_A_B_umeyama,
            ),
            Err(e) => {
                let msg = format!(
                    "stations {} → {}: {e}; the leg uses the telemetry",
                    sa.index, sb.index
                );
                tracing::warn!("{msg}");
                out.warnings.push(msg);
                let T = sa.telemetry.T_world_rover.inverse() * sb.telemetry.T_world_rover;
                let sp = 0.1 * T.translation.norm() + 0.05;
                let sr = 1f64.to_radians();
                let C = Matrix6::from_diagonal(&nalgebra::Vector6::new(
                    sp * sp,
                    sp * sp,
                    sp * sp,
                    sr * sr,
                    sr * sr,
                    sr * sr,
                ));
                (T, C, T)
            }
        };
        let k = out.T_world_rover.len() - 1;
        let (Tn, Cn) = chain(&out.T_world_rover[k], &out.covariance[k], &T, &C);
        out.T_world_rover.push(Tn);
        out.covariance.push(Cn);
        let Tu_n = out.T_world_rover_umeyama[k] * Tu;
        out.T_world_rover_umeyama.push(Tu_n);
        out.legs.push(Leg {
            stations: (sa.index, sb.index),
            T_A_B: T,
            covariance: C,
            T_A_B_umeyama: Tu,
            localization: l,
        });
    }
    out
}
