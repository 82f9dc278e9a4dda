//! `roverloc demo`: the main job on a rendered simulated traverse.
//!
//! The simulator (`roverloc-sim`) renders a short traverse — at every station Navcam pairs at
//! several mast yaws and the Hazcam pair, with noisy joint-angle and IMU telemetry — and
//! writes it as a data set (`OUT/dataset`, `crates/roverloc-sim/FORMAT.md`). The pipelines then
//! read it back through `roverloc-data` like mission data: every station is block-adjusted
//! (seed 002: Classical-TR, BA+Geometry, the proposed method with joint-angle
//! pseudo-observations) and consecutive stations are localized from their images (seed 000:
//! 3D–3D tie points, RANSAC, WTLS; Umeyama as the baseline), chained from the first station's
//! true pose. `summary.json` holds the headline numbers against the truth:
//! `relative_localization_error_pct` {wtls, umeyama} (final position error / path length),
//! `navcam_position_error_mm` and `navcam_angle_error_deg` {classical_tr, ba_geometry,
//! proposed} (mean over the left Navcams of all stations; the angle is that of
//! `R_est·R_trueᵀ`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_data::Dataset;
use roverloc_nav::pipeline::{StationResult, evaluate, localize_traverse, process_station};
use roverloc_sim::dataset::{DatasetOptions, write_dataset};
use roverloc_sim::simulation::Simulation;
use serde_json::{Value, json};

use super::localize::{evaluate_traverse, traverse_json};
use super::output::write_atomic;
use super::station::{PipelineArgs, small_rig, small_scene, station_json};

/// Arguments of `roverloc demo`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc demo\n  roverloc demo --seed 7 --stations 5 --out my-run --json"
)]
pub struct DemoArgs {
    /// Output folder (created if missing); receives summary.json, the data set and trajectories.
    #[arg(long, default_value = "roverloc-out")]
    out: PathBuf,
    /// Seed of the simulated scene (same seed, same result bit for bit).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of stations (at least 2).
    #[arg(long, default_value_t = 3)]
    stations: usize,
    /// Distance between stations, metres.
    #[arg(long, default_value_t = 3.0)]
    spacing_m: f64,
    /// Mast yaws of the Navcam pairs at each station, degrees (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "-40,-20,0,20,40"
    )]
    yaw_deg: Vec<f64>,
    /// Image size of all cameras, pixels (same fields of view as the built-in 1024-px rig).
    #[arg(long, default_value_t = 512)]
    image_px: u32,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the summary as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// What [`run_dataset`] measured.
pub struct DatasetRun {
    /// The summary object (summary.json).
    pub summary: Value,
    /// Per-station JSON.
    pub stations: Vec<Value>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Processes every station of a data set, localizes the traverse and evaluates both against
/// the truth (the demo and `bench stations`).
///
/// # Errors
/// Unreadable data sets; fewer than two processed stations.
pub fn run_dataset(root: &Path, args: &PipelineArgs) -> Result<DatasetRun> {
    let opts = args.options()?;
    let ds = Dataset::open(root)?;
    let mut warnings = vec![];
    let mut done: Vec<(roverloc_data::Station, StationResult)> = vec![];
    let t0 = Instant::now();
    for k in 0..ds.manifest.stations.len() {
        let st = ds.station(k)?;
        match process_station(&st, &ds.rig, &opts) {
            Ok(r) => {
                warnings.extend(r.warnings.iter().cloned());
                done.push((st, r));
            }
            Err(e) => warnings.push(format!("station {}: {e}; skipped", st.index)),
        }
    }
    let t_adjust = t0.elapsed().as_secs_f64();
    if done.len() < 2 {
        bail!("fewer than two stations could be processed: {warnings:?}");
    }
    let truth: Vec<_> = done
        .iter()
        .map(|(s, _)| ds.truth_of(s.index).cloned())
        .collect::<Option<Vec<_>>>()
        .context("the data set has no truth for every station")?;
    let t1 = Instant::now();
    let pairs: Vec<_> = done.iter().map(|(s, r)| (s, r)).collect();
    let trav = localize_traverse(&pairs, truth[0].T_world_rover, &args.localize_options());
    let t_localize = t1.elapsed().as_secs_f64();
    warnings.extend(trav.warnings.iter().cloned());
    let eval = evaluate_traverse(&trav, &truth);
    // Mean errors over the left Navcams of all stations, per method.
    let mut pos = serde_json::Map::new();
    let mut ang = serde_json::Map::new();
    let mut sigma0 = serde_json::Map::new();
    for key in ["classical_tr", "ba_geometry", "proposed"] {
        let (mut d, mut a, mut s0) = (vec![], vec![], vec![]);
        for ((_, r), t) in done.iter().zip(&truth) {
            for e in evaluate(&r.adjustment, t) {
                if e.method == key {
                    d.extend(e.position_error_m.iter().map(|v| v * 1e3));
                    a.extend(e.angle_error_rad.iter().map(|v| v.to_degrees()));
                }
            }
            let m = match key {
                "classical_tr" => None,
                "ba_geometry" => r.adjustment.ba_geometry.as_ref(),
                _ => Some(&r.adjustment.proposed),
            };
            if let Some(x) = m.and_then(|m| m.sigma0_px) {
                s0.push(x);
            }
        }
        pos.insert(key.into(), json!(mean(&d)));
        ang.insert(key.into(), json!(mean(&a)));
        sigma0.insert(key.into(), json!(mean(&s0)));
    }
    let stations: Vec<Value> = done
        .iter()
        .zip(&truth)
        .map(|((_, r), t)| station_json(r, Some(t)))
        .collect();
    let times: Vec<f64> = done.iter().map(|(s, _)| s.time_s).collect();
    let sim_time: Vec<f64> = done
        .iter()
        .map(|(_, r)| r.adjustment.proposed.time_s)
        .collect();
    let similarity_s: Vec<f64> = trav
        .legs
        .iter()
        .filter_map(|l| l.localization.as_ref().ok().map(|x| x.time_similarity_s))
        .collect();
    let summary = json!({
        "seed": ds.manifest.seed,
        "stations": done.len(),
        "path_length_m": eval["path_length_m"],
        "relative_localization_error_pct": eval["relative_localization_error_pct"],
        "final_position_error_m": eval["final_position_error_m"],
        "navcam_position_error_mm": pos,
        "navcam_angle_error_deg": ang,
        "sigma0_px": sigma0,
        "mean_position_nees": eval["mean_position_nees"],
        "mean_leg_pose_nees": eval["mean_leg_pose_nees"],
        "legs": eval["legs"],
        "traverse": traverse_json(&trav, &times),
        "warnings": warnings,
        "timings_s": {
            "stations": t_adjust,
            "localization": t_localize,
            "per_station": t_adjust / done.len() as f64,
            "proposed_adjustment_mean": mean(&sim_time),
            "similarity_per_leg_mean": mean(&similarity_s),
        },
    });
    Ok(DatasetRun { summary, stations })
}

/// Simulates and writes the data set of the demo / bench into `target` (replacing it).
pub fn simulate_dataset(
    target: &Path,
    seed: u64,
    stations: usize,
    spacing_m: f64,
    yaw_deg: &[f64],
    image_px: u32,
) -> Result<f64> {
    let t0 = Instant::now();
    let scene = small_scene(seed, stations, spacing_m, yaw_deg);
    scene.validate("demo scene")?;
    let sim = Simulation::new(&scene, small_rig(image_px)?).context("simulation")?;
    write_dataset(
        &sim,
        target,
        &DatasetOptions {
            overwrite: true,
            dem_stride: 8,
        },
        &mut |_| {},
    )
    .with_context(|| format!("writing {}", target.display()))?;
    Ok(t0.elapsed().as_secs_f64())
}

/// Runs `roverloc demo`.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    if args.stations < 2 {
        bail!("--stations must be at least 2 (got {})", args.stations);
    }
    if !(args.spacing_m.is_finite() && args.spacing_m > 0.0 && args.spacing_m <= 10.0) {
        bail!(
            "--spacing-m must be in (0, 10] metres (got {})",
            args.spacing_m
        );
    }
    if args.yaw_deg.is_empty() || args.yaw_deg.iter().any(|y| y.is_nan() || y.abs() > 180.0) {
        bail!("--yaw-deg needs one or more yaws within ±180°");
    }
    if !(128..=2048).contains(&args.image_px) {
        bail!("--image-px must be in [128, 2048] (got {})", args.image_px);
    }
    let t0 = Instant::now();
    let root = args.out.join("dataset");
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message("rendering the traverse");
    let t_sim = simulate_dataset(
        &root,
        args.seed,
        args.stations,
        args.spacing_m,
        &args.yaw_deg,
        args.image_px,
    )?;
    bar.set_message("adjusting and localizing");
    let run = run_dataset(&root, &args.pipeline)?;
    bar.finish_and_clear();
    let mut summary = run.summary;
    summary["seed"] = json!(args.seed);
    summary["config"] = json!({
        "simulation": "rendered stations (roverloc-sim), read back through roverloc-data",
        "image_px": args.image_px,
        "navcam_yaw_deg": args.yaw_deg,
        "spacing_m": args.spacing_m,
        "joint_sigma_deg": args.pipeline.joint_sigma_deg,
        "pixel_sigma_px": args.pipeline.pixel_sigma_px,
    });
    summary["timings_s"]["simulate"] = json!(t_sim);
    let total = t0.elapsed().as_secs_f64();
    summary["timings_s"]["total"] = json!(total);
    summary["seconds_per_station"] = json!(total / args.stations as f64);
    write_atomic(
        &args.out.join("stations.json"),
        (serde_json::to_string_pretty(&run.stations)? + "\n").as_bytes(),
    )?;
    let text = serde_json::to_string_pretty(&summary).context("summary")? + "\n";
    write_atomic(&args.out.join("summary.json"), text.as_bytes())?;
    if args.json {
        outln!("{}", serde_json::to_string(&summary).context("summary")?);
    } else {
        outln!(
            "roverloc demo — seed {}, {} rendered stations, path {:.2} m",
            args.seed,
            args.stations,
            summary["path_length_m"].as_f64().unwrap_or(f64::NAN)
        );
        outln!("left-Navcam pose errors (mean over all pairs and stations):");
        outln!("  {:<14} {:>10} {:>12}", "method", "δ mm", "angle deg");
        for m in ["classical_tr", "ba_geometry", "proposed"] {
            outln!(
                "  {:<14} {:>10.3} {:>12.4}",
                m,
                summary["navcam_position_error_mm"][m]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                summary["navcam_angle_error_deg"][m]
                    .as_f64()
                    .unwrap_or(f64::NAN)
            );
        }
        outln!("relative localization error (final position error / path length):");
        for m in ["wtls", "umeyama"] {
            outln!(
                "  {:<14} {:>8.3} %",
                m,
                summary["relative_localization_error_pct"][m]
                    .as_f64()
                    .unwrap_or(f64::NAN)
            );
        }
        outln!("  seed 000 reports 4.59 % (Yutu, real images); seed 002's best δ is 2.1 mm");
        for w in summary["warnings"].as_array().into_iter().flatten() {
            outln!("warning: {}", w.as_str().unwrap_or_default());
        }
        outln!("wrote {}", args.out.join("summary.json").display());
    }
    Ok(ExitCode::SUCCESS)
}
