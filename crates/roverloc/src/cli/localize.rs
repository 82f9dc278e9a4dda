//! `roverloc localize STATION_A STATION_B [STATION …]`: station-to-station localization
//! (seed 000) — every station is adjusted ([`roverloc_nav::pipeline::process_station`]), the
//! terrain points of consecutive stations are matched, RANSAC + WTLS give `T_rover(A)_rover(B)`
//! with its covariance, and the legs are chained from the first station's telemetered pose.
//!
//! ```text
//! roverloc localize sim-data/stations/000 sim-data/stations/001 --json
//! roverloc localize sim-data/stations/* --out loc
//! ```
//!
//! Writes `OUT/localization.json` and the trajectories `OUT/trajectory_wtls.tum`,
//! `OUT/trajectory_umeyama.tum` (`T_world_rover`, time = station time); with truth in the
//! data set also the errors, the relative localization error and the NEES (formats:
//! `docs/FORMATS.md`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_data::{StationTruth, load_station_dir};
use roverloc_geom::lie::Se3;
use roverloc_nav::pipeline::{TraverseLocalization, localize_traverse, process_station};
use roverloc_nav::station_localization::{pose_nees, position_nees, rotation_nees};
use serde_json::{Value, json};

use super::output::write_atomic;
use super::station::{PipelineArgs, mat6_json, pose_json};

/// Arguments of `roverloc localize`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc localize sim-data/stations/000 sim-data/stations/001\n  roverloc localize sim-data/stations/* --out loc --json"
)]
pub struct LocalizeArgs {
    /// Station folders in driving order (at least two).
    #[arg(required = true, num_args = 2..)]
    stations: Vec<PathBuf>,
    /// Rig file (TOML); default: found beside each station or in its data set.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "roverloc-localize")]
    out: PathBuf,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the result as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// Errors of a localized traverse against the truth, as JSON: per-leg errors and NEES, the
/// relative localization error (final position error / path length) of both chains.
pub fn evaluate_traverse(t: &TraverseLocalization, truth: &[StationTruth]) -> Value {
    let n = truth.len().min(t.T_world_rover.len());
    if n < 2 {
        return Value::Null;
    }
    // Compare in the first station's true frame (anchor the chains at the truth).
    let anchor = |T: &Se3| truth[0].T_world_rover * (t.T_world_rover[0].inverse() * *T);
    let mut path = 0.0;
    let mut legs = vec![];
    for k in 1..n {
        let truth_step = truth[k - 1].T_world_rover.inverse() * truth[k].T_world_rover;
        path += truth_step.translation.norm();
        let l = &t.legs[k - 1];
        let (e_track, s_track) = track_errors(&l.T_A_B, &l.covariance, &truth_step);
        legs.push(json!({
            "stations": [l.stations.0, l.stations.1],
            "position_error_m": (l.T_A_B.translation - truth_step.translation).norm(),
            "rotation_error_deg": (l.T_A_B.rotation * truth_step.rotation.inverse()).angle().to_degrees(),
            "umeyama_position_error_m": (l.T_A_B_umeyama.translation - truth_step.translation).norm(),
            "nees_pose": pose_nees(&l.T_A_B, &l.covariance, &truth_step),
            "nees_position": position_nees(&l.T_A_B, &l.covariance, &truth_step.translation),
            "nees_rotation": rotation_nees(&l.T_A_B, &l.covariance, &truth_step),
            "position_error_track_m": e_track,
            "position_sigma_track_m": s_track,
            "source": if l.uses_images() { "wtls" } else { "telemetry" },
            "distance_m": truth_step.translation.norm(),
        }));
    }
    let last = truth[n - 1].T_world_rover;
    let wtls = anchor(&t.T_world_rover[n - 1]);
    let ume = truth[0].T_world_rover
        * (t.T_world_rover_umeyama[0].inverse() * t.T_world_rover_umeyama[n - 1]);
    let ew = (wtls.translation - last.translation).norm();
    let eu = (ume.translation - last.translation).norm();
    // NEES of every chained station position (χ²(3): mean 3, 95 % below 7.81).
    let nees: Vec<Option<f64>> = (1..n)
        .map(|k| {
            // The covariance is in the right tangent, unchanged by the left anchor.
            let T = anchor(&t.T_world_rover[k]);
            position_nees(&T, &t.covariance[k], &truth[k].T_world_rover.translation)
        })
        .collect();
    let leg_nees: Vec<f64> = legs
        .iter()
        .filter_map(|l| l["nees_pose"].as_f64())
        .collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let of = |k: &str| -> Vec<f64> { legs.iter().filter_map(|l| l[k].as_f64()).collect() };
    let pos_nees: Vec<f64> = nees.iter().flatten().copied().collect();
    json!({
        "path_length_m": path,
        "final_position_error_m": {"wtls": ew, "umeyama": eu},
        "relative_localization_error_pct": {"wtls": 100.0 * ew / path, "umeyama": 100.0 * eu / path},
        "legs": legs,
        "position_nees": nees,
        "mean_position_nees": mean(&pos_nees),
        "position_nees_within_95pct": pos_nees.iter().filter(|v| **v <= 7.815).count(),
        "mean_leg_pose_nees": mean(&leg_nees),
        "leg_pose_nees_within_95pct": leg_nees.iter().filter(|v| **v <= 12.59).count(),
        "mean_leg_position_nees": mean(&of("nees_position")),
        "mean_leg_rotation_nees": mean(&of("nees_rotation")),
        "mean_leg_position_z2_track": mean_z2_track(&legs),
    })
}

/// The position error of a leg `e = t_est − t_true` (station A's frame) and its predicted σ
/// on the along-track (the true step's horizontal direction), cross-track and vertical
/// (A's z) axes, from `Σ = R Σ_ρρ Rᵀ` as in [`position_nees`].
fn track_errors(
    T_est: &Se3,
    cov: &nalgebra::Matrix6<f64>,
    truth_step: &Se3,
) -> ([f64; 3], [f64; 3]) {
    use nalgebra::{Matrix3, Vector3};
    let z = Vector3::z();
    let t = truth_step.translation;
    let h = t - z * t.z;
    let along = if h.norm() > 1e-9 {
        h.normalize()
    } else {
        Vector3::x()
    };
    let axes = [along, z.cross(&along), z];
    let r = T_est.r();
    let c: Matrix3<f64> = r * cov.fixed_view::<3, 3>(0, 0) * r.transpose();
    let e = T_est.translation - t;
    (
        axes.map(|u| u.dot(&e)),
        axes.map(|u| (u.transpose() * c * u)[(0, 0)].max(0.0).sqrt()),
    )
}

/// Mean over the legs of `(e/σ)²` per track axis (along, cross, vertical): 1 each for a
/// consistent covariance.
fn mean_z2_track(legs: &[Value]) -> Option<[f64; 3]> {
    let mut sum = [0.0; 3];
    let mut n = 0usize;
    for l in legs {
        let (Some(e), Some(s)) = (
            l["position_error_track_m"].as_array(),
            l["position_sigma_track_m"].as_array(),
        ) else {
            continue;
        };
        let z: Option<Vec<f64>> = e
            .iter()
            .zip(s)
            .map(|(e, s)| Some((e.as_f64()? / s.as_f64()?).powi(2)))
            .collect();
        if let Some(z) = z.filter(|z| z.len() == 3 && z.iter().all(|v| v.is_finite())) {
            for k in 0..3 {
                sum[k] += z[k];
            }
            n += 1;
        }
    }
    (n > 0).then(|| sum.map(|v| v / n as f64))
}

/// The JSON of a localized traverse.
pub fn traverse_json(t: &TraverseLocalization, times: &[f64]) -> Value {
    json!({
        "legs": t.legs.iter().map(|l| {
            let mut v = json!({
                "stations": [l.stations.0, l.stations.1],
                "source": if l.uses_images() { "wtls" } else { "telemetry" },
                "telemetry_check": l.telemetry_check,
                "fallback": l.fallback,
                "T_A_B": pose_json(&l.T_A_B),
                "covariance": mat6_json(&l.covariance),
                "T_A_B_umeyama": pose_json(&l.T_A_B_umeyama),
            });
            match &l.localization {
                Ok(x) => {
                    v["matches"] = json!(x.matches);
                    v["guided"] = json!(x.guided);
                    v["identity_sigma_deg"] = json!(x.leg.identity_sigma_rad.to_degrees());
                    v["pixel_variance_factor"] = json!(x.leg.pixel_variance_factor);
                    v["inliers"] = json!(x.inliers);
                    v["scale"] = json!(x.scale);
                    v["variance_factor"] = json!(x.variance_factor);
                    v["time_similarity_s"] = json!(x.time_similarity_s);
                    v["time_matching_s"] = json!(x.time_matching_s);
                }
                Err(e) => v["error"] = json!(e),
            }
            v
        }).collect::<Vec<_>>(),
        "stations": t.T_world_rover.iter().zip(&t.covariance).enumerate().map(|(k, (T, C))| json!({
            "time_s": times.get(k),
            "T_world_rover": pose_json(T),
            "covariance": mat6_json(C),
            "T_world_rover_umeyama": pose_json(&t.T_world_rover_umeyama[k]),
        })).collect::<Vec<_>>(),
        "warnings": t.warnings,
    })
}

/// TUM text of a trajectory.
pub fn tum(times: &[f64], poses: &[Se3]) -> String {
    let mut s = String::from("# T_world_rover at the stations: t tx ty tz qx qy qz qw\n");
    for (t, T) in times.iter().zip(poses) {
        let [w, x, y, z] = T.rotation.to_wxyz();
        let p = T.translation;
        s.push_str(&format!(
            "{t:.3} {:.9} {:.9} {:.9} {x:.12} {y:.12} {z:.12} {w:.12}\n",
            p.x, p.y, p.z
        ));
    }
    s
}

/// Runs `roverloc localize`.
///
/// # Errors
/// Bad station or rig files (naming file and field); every station failing.
pub fn run(args: &LocalizeArgs) -> Result<ExitCode> {
    let opts = args.pipeline.options()?;
    let mut inputs = vec![];
    let mut results = vec![];
    let mut warnings = vec![];
    for dir in &args.stations {
        let input = load_station_dir(dir, args.rig.as_deref())?;
        match process_station(&input.station, &input.rig, &opts) {
            Ok(r) => {
                warnings.extend(r.warnings.iter().cloned());
                results.push(r);
                inputs.push(input);
            }
            Err(e) => {
                let msg = format!("{}: {e:#}; station skipped", dir.display());
                tracing::warn!("{msg}");
                warnings.push(msg);
            }
        }
    }
    if results.len() < 2 {
        bail!(
            "fewer than two stations could be processed ({} of {})",
            results.len(),
            args.stations.len()
        );
    }
    let pairs: Vec<_> = inputs
        .iter()
        .map(|i| &i.station)
        .zip(results.iter())
        .collect();
    let t = localize_traverse(
        &pairs,
        inputs[0].station.telemetry.T_world_rover,
        &args.pipeline.localize_options(),
    );
    warnings.extend(t.warnings.iter().cloned());
    let times: Vec<f64> = inputs.iter().map(|i| i.station.time_s).collect();
    let truth: Option<Vec<StationTruth>> = inputs.iter().map(|i| i.truth.clone()).collect();
    let mut v = traverse_json(&t, &times);
    v["evaluation"] = truth
        .as_deref()
        .map_or(Value::Null, |tr| evaluate_traverse(&t, tr));
    v["warnings"] = json!(warnings);
    write_atomic(
        &args.out.join("localization.json"),
        (serde_json::to_string_pretty(&v)? + "\n").as_bytes(),
    )?;
    write_atomic(
        &args.out.join("trajectory_wtls.tum"),
        tum(&times, &t.T_world_rover).as_bytes(),
    )
    .context("trajectory")?;
    write_atomic(
        &args.out.join("trajectory_umeyama.tum"),
        tum(&times, &t.T_world_rover_umeyama).as_bytes(),
    )?;
    if args.json {
        outln!("{}", serde_json::to_string(&v)?);
    } else {
        outln!(
            "{:<10} {:>8} {:>8} {:>10}",
            "leg",
            "matches",
            "inliers",
            "source"
        );
        for l in &t.legs {
            let (m, i) = l
                .localization
                .as_ref()
                .map_or((0, 0), |x| (x.matches, x.inliers));
            outln!(
                "{:<10} {:>8} {:>8} {:>10}",
                format!("{}→{}", l.stations.0, l.stations.1),
                m,
                i,
                if l.uses_images() { "wtls" } else { "telemetry" }
            );
        }
        if let Some(e) = v["evaluation"].as_object() {
            outln!(
                "relative localization error: wtls {:.3} %, umeyama {:.3} % over {:.2} m; mean position NEES {:.2} (χ²₃ mean 3)",
                e["relative_localization_error_pct"]["wtls"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                e["relative_localization_error_pct"]["umeyama"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                e["path_length_m"].as_f64().unwrap_or(f64::NAN),
                e["mean_position_nees"].as_f64().unwrap_or(f64::NAN)
            );
        }
        for w in &warnings {
            outln!("warning: {w}");
        }
        outln!("wrote {}", args.out.join("localization.json").display());
    }
    Ok(ExitCode::SUCCESS)
}
