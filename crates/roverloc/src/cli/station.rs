//! Shared parts of `roverloc adjust`, `roverloc localize`, `roverloc demo` and
//! `roverloc bench stations`: option flags, the JSON of a processed station (format:
//! `docs/FORMATS.md`, "Station pipeline outputs"), the Table-I text, the tie-point CSV, and the
//! small rendered scene used by the demo and the bench.

use std::fmt::Write as _;

use clap::Args;
use nalgebra::{Matrix6, Vector3};
use roverloc_data::StationTruth;
use roverloc_geom::camera::{Camera, Fisheye, FisheyeParams, Pinhole};
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::{PoseSpec, RoverModel};
use roverloc_nav::block_adjustment::{AdjustMethod, MethodResult};
use roverloc_nav::pipeline::{MethodErrors, StationOptions, StationResult, evaluate};
use roverloc_sim::scene::SceneConfig;
use serde_json::{Value, json};

/// Flags of the station pipeline shared by `adjust`, `localize` and `demo`; also the
/// `[pipeline]` section of `mission.toml` (same names, underscores; [`Default`] gives the
/// flags' defaults).
#[derive(Args, Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineArgs {
    /// Joint-angle precision σ_r of the mast telemetry, degrees (seed 002: 0.3).
    #[arg(long, default_value_t = 0.3)]
    pub joint_sigma_deg: f64,
    /// Image-point precision σ_p, pixels (seed 002: 0.2).
    #[arg(long, default_value_t = 0.2)]
    pub pixel_sigma_px: f64,
    /// SIFT features per image (strongest first).
    #[arg(long, default_value_t = 2000)]
    pub max_features: usize,
    /// Tie points per link between two camera pairs used by the adjustment.
    #[arg(long, default_value_t = 100)]
    pub ties_per_link: usize,
    /// Match stations globally by descriptors only (seed 000, no initial value) instead of
    /// guiding the search with the telemetered relative pose.
    #[arg(long)]
    pub no_telemetry_guidance: bool,
}

impl Default for PipelineArgs {
    fn default() -> Self {
        Self {
            joint_sigma_deg: 0.3,
            pixel_sigma_px: 0.2,
            max_features: 2000,
            ties_per_link: 100,
            no_telemetry_guidance: false,
        }
    }
}

impl PipelineArgs {
    /// Localization options (the prior's value is replaced per leg by the telemetry).
    pub fn localize_options(&self) -> roverloc_nav::station_localization::LocalizeOptions {
        roverloc_nav::station_localization::LocalizeOptions {
            prior_T_A_B: (!self.no_telemetry_guidance).then(Se3::identity),
            ..Default::default()
        }
    }

    /// Validated options.
    pub fn options(&self) -> anyhow::Result<StationOptions> {
        if !(self.joint_sigma_deg.is_finite() && self.joint_sigma_deg > 0.0) {
            anyhow::bail!(
                "--joint-sigma-deg must be positive (got {})",
                self.joint_sigma_deg
            );
        }
        if !(self.pixel_sigma_px.is_finite() && self.pixel_sigma_px > 0.0) {
            anyhow::bail!(
                "--pixel-sigma-px must be positive (got {})",
                self.pixel_sigma_px
            );
        }
        let mut o = StationOptions {
            min_tie_points: 10,
            ..StationOptions::default()
        };
        o.adjust.joint_sigma_rad = self.joint_sigma_deg.to_radians();
        o.adjust.pixel_sigma_px = self.pixel_sigma_px;
        o.ties.pixel_sigma_px = self.pixel_sigma_px;
        o.ties.sift.max_features = self.max_features;
        o.ties.max_ties_per_link = self.ties_per_link;
        Ok(o)
    }
}

/// A pose as `{ rotation_wxyz, translation }`.
pub fn pose_json(T: &Se3) -> Value {
    let p = PoseSpec::from_se3(T);
    json!({"rotation_wxyz": p.rotation_wxyz, "translation": p.translation})
}

/// A 6×6 matrix as six rows.
pub fn mat6_json(m: &Matrix6<f64>) -> Value {
    json!(
        (0..6)
            .map(|i| (0..6).map(|j| m[(i, j)]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

fn vec3(v: Option<Vector3<f64>>) -> Value {
    v.map_or(Value::Null, |v| json!([v.x, v.y, v.z]))
}

fn method_json(r: &MethodResult) -> Value {
    json!({
        "sigma0_px": r.sigma0_px,
        "rms_reprojection_px": r.rms_px,
        "observations": r.observations,
        "points": r.points,
        "iterations": r.iterations,
        "time_s": r.time_s,
        "pairs": r.pairs.iter().map(|p| json!({
            "index": p.index,
            "adjusted": p.adjusted,
            "T_rover_navcam_l": pose_json(&p.T_rover_navcam_l),
            "covariance": p.covariance.as_ref().map(mat6_json),
            "sigma_position_rover_m": vec3(p.position_sigma_rover_m()),
            "sigma_rotation_camera_rad": vec3(p.rotation_sigma_rad()),
        })).collect::<Vec<_>>(),
        "T_rover_hazcam_l": r.T_rover_hazcam_l.as_ref().map(pose_json),
    })
}

fn errors_json(e: &[MethodErrors]) -> Value {
    e.iter()
        .map(|m| {
            (
                m.method.to_string(),
                json!({
                    "mean_position_error_mm": m.mean_position_error_m * 1e3,
                    "mean_angle_error_deg": m.mean_angle_error_rad.to_degrees(),
                    "position_error_mm": m.position_error_m.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
                    "angle_error_deg": m.angle_error_rad.iter().map(|v| v.to_degrees()).collect::<Vec<_>>(),
                    "pose_nees": m.pose_nees,
                }),
            )
        })
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// The JSON of a processed station (and its errors when truth is given).
pub fn station_json(r: &StationResult, truth: Option<&StationTruth>) -> Value {
    let a = &r.adjustment;
    let mut methods = serde_json::Map::new();
    for m in [
        AdjustMethod::ClassicalTr,
        AdjustMethod::BaGeometry,
        AdjustMethod::Proposed,
    ] {
        if let Some(x) = a.method(m) {
            methods.insert(m.key().into(), method_json(x));
        }
    }
    let s = &r.ties.stats;
    json!({
        "station": r.index,
        "navcam_pairs": r.ties.setup.navcam_pairs,
        "hazcam_pair": r.ties.setup.has_hazcam,
        "tie_points": {
            "features_per_image": s.features,
            "tracks": s.tracks,
            "cross_pair": s.cross_pair,
            "selected_for_adjustment": s.selected,
            "inconsistent_dropped": s.inconsistent,
            "by_degree": s.by_degree.iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "links": s.links,
            "station_points": r.points.len(),
        },
        "rejected_observations": a.rejected_observations,
        "methods": methods,
        "errors": truth.map(|t| errors_json(&evaluate(a, t))),
        "warnings": r.warnings,
        "timings_s": {
            "features": s.time_features_s,
            "matching": s.time_matching_s,
            "adjustment": a.proposed.time_s + a.ba_geometry.as_ref().map_or(0.0, |g| g.time_s),
            "total": r.time_s,
        },
    })
}

/// The tie points of a station as CSV: `id,x_m,y_m,z_m,sigma_m,degree,for_adjustment,images`
/// (rover frame at the telemetry poses; `images` lists the image indices, `;`-separated).
pub fn tie_points_csv(r: &StationResult) -> String {
    let mut s = String::from("id,x_m,y_m,z_m,sigma_m,degree,for_adjustment,images\n");
    for (k, p) in r.ties.points.iter().enumerate() {
        let ims: Vec<String> = p.observations.iter().map(|(i, _)| i.to_string()).collect();
        let _ = writeln!(
            s,
            "{k},{:.5},{:.5},{:.5},{:.5},{},{},{}",
            p.p_rover.x,
            p.p_rover.y,
            p.p_rover.z,
            p.cov_rover.trace().sqrt(),
            p.observations.len(),
            u8::from(p.for_adjustment),
            ims.join(";")
        );
    }
    s
}

/// A Table-I-like text of one station: per method δ (mm), angle error (deg), σ0, time.
pub fn table_text(r: &StationResult, truth: Option<&StationTruth>) -> String {
    let mut s = String::new();
    let errs = truth.map(|t| evaluate(&r.adjustment, t));
    let _ = writeln!(
        s,
        "{:<14} {:>10} {:>12} {:>9} {:>7} {:>8}",
        "method", "δ mm", "angle deg", "σ0 px", "obs", "time s"
    );
    for m in [
        AdjustMethod::ClassicalTr,
        AdjustMethod::BaGeometry,
        AdjustMethod::Proposed,
    ] {
        let Some(x) = r.adjustment.method(m) else {
            continue;
        };
        let e = errs
            .as_ref()
            .and_then(|v| v.iter().find(|e| e.method == m.key()));
        let f = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |v| format!("{v:.p$}"));
        let _ = writeln!(
            s,
            "{:<14} {:>10} {:>12} {:>9} {:>7} {:>8.3}",
            m.key(),
            f(e.map(|e| e.mean_position_error_m * 1e3), 2),
            f(e.map(|e| e.mean_angle_error_rad.to_degrees()), 4),
            f(x.sigma0_px, 3),
            x.observations,
            x.time_s
        );
    }
    s
}

/// The rig of the demo and the bench: the built-in rover with `px`-pixel cameras (the same
/// fields of view as the 1024-pixel built-in ones).
pub fn small_rig(px: u32) -> anyhow::Result<RoverModel> {
    let mut rig = RoverModel::yutu2_like();
    let s = f64::from(px) / 1024.0;
    let c = (f64::from(px) - 1.0) / 2.0;
    let f_nav = 512.0 / 23.45f64.to_radians().tan() * s;
    let nav = Camera::Pinhole(Pinhole::ideal(px, px, f_nav, f_nav, c, c)?);
    let haz = Camera::Fisheye(Fisheye::new(FisheyeParams {
        width: px,
        height: px,
        fx: 330.0 * s,
        fy: 330.0 * s,
        cx: c,
        cy: c,
        ..FisheyeParams::default()
    })?);
    rig.cameras.navcam_l = nav.clone();
    rig.cameras.navcam_r = nav;
    rig.cameras.hazcam_l = haz.clone();
    rig.cameras.hazcam_r = haz;
    Ok(rig)
}

/// The scene of the demo and the bench: the built-in scene on a coarser, smaller DEM (faster
/// to generate), `stations` stations `spacing_m` apart, Navcam pairs at the given mast yaws.
pub fn small_scene(seed: u64, stations: usize, spacing_m: f64, yaw_deg: &[f64]) -> SceneConfig {
    let mut s = SceneConfig {
        seed,
        ..SceneConfig::default()
    };
    s.terrain.resolution_m = 0.02;
    s.terrain.size_m = (stations as f64 * spacing_m + 32.0).max(40.96);
    s.traverse.stations = stations;
    s.traverse.spacing_m = spacing_m;
    s.traverse.heading_sigma_deg = 10.0;
    s.capture.navcam_yaw_deg = yaw_deg.to_vec();
    s.capture.hazcam = true;
    s.check_points.navcam_per_station = 0;
    s.check_points.hazcam_per_station = 0;
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        pipeline: PipelineArgs,
    }

    #[test]
    fn default_is_the_flags_defaults() {
        let f = Flags::try_parse_from(["x"]).unwrap();
        assert_eq!(f.pipeline, PipelineArgs::default());
    }
}
