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
//! `R_est·R_trueᵀ`), and per stage `stages` / `timings_s.stages`.
//!
//! The stages run on the mission runner of `roverloc run` ([`super::stages`]): their outputs
//! land in `OUT/stations/NNN/` and `OUT/` as for a mission; `--resume` reuses those whose
//! inputs are unchanged.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_sim::dataset::{DatasetOptions, write_dataset};
use roverloc_sim::simulation::Simulation;
use serde_json::{Value, json};

use roverloc_data::Dataset;
use roverloc_nav::block_adjustment::AdjustMethod;

use super::mission::{Anchor, LocalizeSection, Mission, PredictSection, TerrainSection};
use super::report::{ReportExtras, write_report};
use super::run::write_summary;
use super::stages::{Completion, MissionRun, RunOptions, run_mission};
use super::station::{PipelineArgs, small_rig, small_scene};
use super::truth_eval::evaluate;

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
    /// Reuse the stage outputs already in OUT whose inputs are unchanged (default: rerun all).
    #[arg(long)]
    resume: bool,
    /// Random poses (2–6 m ahead of the last station) for `attitude_prediction_rms_deg`.
    #[arg(long, default_value_t = 200)]
    attitude_poses: usize,
    /// Print the summary as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// What [`run_dataset`] measured.
pub struct DatasetRun {
    /// The summary object (summary.json).
    pub summary: Value,
    /// How far the mission got.
    pub completion: Completion,
    /// The mission's products (stations, poses, DEMs, sites).
    pub run: MissionRun,
}

/// Runs the mission stages ([`super::stages`]) on a simulated data set with truth — every
/// station adjusted, the traverse localized from the first station's true pose — and
/// evaluates both against the truth (the demo and `bench stations`); with `terrain`, also the
/// terrain (per station) and predict (last station) stages. Outputs go to `out`; `resume`
/// skips the units whose inputs are unchanged.
///
/// # Errors
/// Unreadable data sets; fewer than two processed stations.
pub fn run_dataset(
    root: &Path,
    out: &Path,
    args: &PipelineArgs,
    resume: bool,
    progress: bool,
    terrain: bool,
) -> Result<DatasetRun> {
    args.options()?;
    let m = Mission {
        file: None,
        dataset: root.to_path_buf(),
        out: out.to_path_buf(),
        pipeline: args.clone(),
        localize: LocalizeSection {
            anchor: Anchor::Truth,
        },
        terrain: TerrainSection {
            enabled: terrain,
            ..Default::default()
        },
        predict: PredictSection {
            enabled: terrain,
            ..Default::default()
        },
        report: Default::default(),
    };
    let r = run_mission(
        &m,
        &RunOptions {
            force: !resume,
            progress,
        },
    )?;
    if let Completion::Nothing(why) = &r.completion {
        bail!("{why}: {:?}", r.summary["warnings"]);
    }
    Ok(DatasetRun {
        summary: r.summary.clone(),
        completion: r.completion.clone(),
        run: r,
    })
}

/// Simulates and writes the data set of the demo / bench into `target` (replacing it);
/// returns the seconds it took and the simulation (its true terrain scores the products).
pub fn simulate_dataset(
    target: &Path,
    seed: u64,
    stations: usize,
    spacing_m: f64,
    yaw_deg: &[f64],
    image_px: u32,
) -> Result<(f64, Simulation)> {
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
    Ok((t0.elapsed().as_secs_f64(), sim))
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
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    bar.set_message("rendering the traverse");
    let (t_sim, sim) = simulate_dataset(
        &root,
        args.seed,
        args.stations,
        args.spacing_m,
        &args.yaw_deg,
        args.image_px,
    )?;
    bar.finish_and_clear();
    let run = run_dataset(
        &root,
        &args.out,
        &args.pipeline,
        args.resume,
        !args.json,
        true,
    )?;
    let mut summary = run.summary;
    // Terrain and attitude against the truth.
    let t_eval = Instant::now();
    let ds = Dataset::open(&root)?;
    let truth_poses: Vec<_> = run
        .run
        .stations
        .iter()
        .map(|(s, _)| ds.truth_of(s.index).map(|t| t.T_world_rover))
        .collect::<Option<_>>()
        .context("the demo data set lacks the truth of a station")?;
    let method = serde_json::to_value(TerrainSection::default().method)?;
    let eval = evaluate(
        &run.run,
        &truth_poses,
        &sim.terrain,
        &sim.rover,
        method.as_str().unwrap_or("kriging"),
        args.attitude_poses,
        args.seed,
    )?;
    for (k, v) in eval.keys {
        summary[k] = v;
    }
    summary["timings_s"]["stages"]["evaluate"] = json!(t_eval.elapsed().as_secs_f64());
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
    summary["timings_s"]["stages"]["simulate"] = json!(t_sim);
    let total = t0.elapsed().as_secs_f64();
    summary["timings_s"]["total"] = json!(total);
    summary["seconds_per_station"] = json!(total / args.stations as f64);
    let t_report = Instant::now();
    let truth_xy = truth_poses
        .iter()
        .map(|t| Some([t.translation.x, t.translation.y]))
        .collect();
    let extras = ReportExtras {
        title: Some(format!(
            "roverloc demo — simulated traverse, seed {}",
            args.seed
        )),
        subtitle: Some(format!(
            "{} stations · {:.1} m path · {} Navcam pairs + 1 Hazcam pair per station at {} × {} px",
            args.stations,
            summary["path_length_m"].as_f64().unwrap_or(f64::NAN),
            args.yaw_deg.len(),
            args.image_px,
            args.image_px
        )),
        attitude: Some(&eval.samples),
        truth_xy,
    };
    let report = write_report(&args.out, &summary, &run.run, &extras)?;
    summary["timings_s"]["stages"]["report"] = json!(t_report.elapsed().as_secs_f64());
    summary["report"] = json!(report.display().to_string());
    write_summary(&args.out, &summary)?;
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
        for m in AdjustMethod::ALL.map(AdjustMethod::key) {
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
        outln!("stages (seconds): {}", summary["timings_s"]["stages"]);
        for w in summary["warnings"].as_array().into_iter().flatten() {
            outln!("warning: {}", w.as_str().unwrap_or_default());
        }
        outln!("wrote {}", args.out.join("summary.json").display());
    }
    Ok(ExitCode::from(run.completion.exit_code()))
}
