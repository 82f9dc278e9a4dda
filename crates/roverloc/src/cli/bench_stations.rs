//! `roverloc bench stations`: the station pipeline on several simulated data sets — seed 002's
//! Table I (left-Navcam position error δ, angle error, σ0, time per station for Classical-TR,
//! BA+Geometry and the proposed method) and seed 000's relative localization error with its
//! NEES, one row per seed plus the mean.
//!
//! ```text
//! roverloc bench stations --seeds 1,2,3,4,5 --stations 10 --out target/bench/stations --json
//! ```
//!
//! Data sets are rendered into `OUT/seed-N` (reused when present) and the results written to
//! `OUT/results.json`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use serde_json::{Value, json};

use super::demo::{run_dataset, simulate_dataset};
use super::output::write_atomic;
use super::station::PipelineArgs;

/// Arguments of `roverloc bench stations`.
#[derive(Args, Debug)]
pub struct BenchStationsArgs {
    /// Output folder (data sets and results.json).
    #[arg(long, default_value = "target/bench/stations")]
    out: PathBuf,
    /// Scene seeds (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "1,2,3,4,5"
    )]
    seeds: Vec<u64>,
    /// Stations per traverse.
    #[arg(long, default_value_t = 10)]
    stations: usize,
    /// Distance between stations, metres.
    #[arg(long, default_value_t = 3.0)]
    spacing_m: f64,
    /// Mast yaws of the Navcam pairs, degrees.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "-60,-40,-20,0,20,40,60"
    )]
    yaw_deg: Vec<f64>,
    /// Image size, pixels.
    #[arg(long, default_value_t = 512)]
    image_px: u32,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Reuse the stages of an earlier run in `OUT/seed-N-run` whose inputs are unchanged
    /// (e.g. the adjusted stations, when only the localization changed); the time per
    /// station then counts only what was recomputed.
    #[arg(long)]
    resume: bool,
    /// Print the results as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc bench stations`.
pub fn run(args: &BenchStationsArgs) -> Result<ExitCode> {
    let mut rows = vec![];
    for &seed in &args.seeds {
        let root = args.out.join(format!("seed-{seed}"));
        if !root.join("dataset.toml").is_file() {
            eprintln!("rendering {}", root.display());
            simulate_dataset(
                &root,
                seed,
                args.stations,
                args.spacing_m,
                &args.yaw_deg,
                args.image_px,
            )?;
        }
        let run_out = args.out.join(format!("seed-{seed}-run"));
        let r = run_dataset(&root, &run_out, &args.pipeline, args.resume, false, false)?;
        let mut s = r.summary;
        s["seed"] = json!(seed);
        if !args.json {
            let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
            outln!(
                "seed {seed}: δ mm TR {:.3} / BA+G {:.3} / proposed {:.3}; angle deg {:.4} / {:.4} / {:.4}; σ0 {:.3} / {:.3} px; {:.2} s/station; rel. loc. error wtls {:.3} % umeyama {:.3} %; mean NEES pos {:.2} leg {:.2}",
                f(&s["navcam_position_error_mm"]["classical_tr"]),
                f(&s["navcam_position_error_mm"]["ba_geometry"]),
                f(&s["navcam_position_error_mm"]["proposed"]),
                f(&s["navcam_angle_error_deg"]["classical_tr"]),
                f(&s["navcam_angle_error_deg"]["ba_geometry"]),
                f(&s["navcam_angle_error_deg"]["proposed"]),
                f(&s["sigma0_px"]["ba_geometry"]),
                f(&s["sigma0_px"]["proposed"]),
                f(&s["timings_s"]["per_station"]),
                f(&s["relative_localization_error_pct"]["wtls"]),
                f(&s["relative_localization_error_pct"]["umeyama"]),
                f(&s["mean_position_nees"]),
                f(&s["mean_leg_pose_nees"]),
            );
        }
        s.as_object_mut().map(|o| o.remove("traverse"));
        rows.push(s);
    }
    let mean_of = |path: &[&str]| {
        let v: Vec<f64> = rows
            .iter()
            .filter_map(|r| {
                let mut x = r;
                for p in path {
                    x = match p.parse::<usize>() {
                        Ok(i) => &x[i],
                        Err(_) => &x[*p],
                    };
                }
                x.as_f64()
            })
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut mean = serde_json::Map::new();
    for (name, path) in [
        (
            "navcam_position_error_mm.classical_tr",
            &["navcam_position_error_mm", "classical_tr"][..],
        ),
        (
            "navcam_position_error_mm.ba_geometry",
            &["navcam_position_error_mm", "ba_geometry"],
        ),
        (
            "navcam_position_error_mm.proposed",
            &["navcam_position_error_mm", "proposed"],
        ),
        (
            "navcam_angle_error_deg.classical_tr",
            &["navcam_angle_error_deg", "classical_tr"],
        ),
        (
            "navcam_angle_error_deg.ba_geometry",
            &["navcam_angle_error_deg", "ba_geometry"],
        ),
        (
            "navcam_angle_error_deg.proposed",
            &["navcam_angle_error_deg", "proposed"],
        ),
        ("sigma0_px.ba_geometry", &["sigma0_px", "ba_geometry"]),
        ("sigma0_px.proposed", &["sigma0_px", "proposed"]),
        ("seconds_per_station", &["timings_s", "per_station"]),
        (
            "similarity_s_per_leg",
            &["timings_s", "similarity_per_leg_mean"],
        ),
        (
            "relative_localization_error_pct.wtls",
            &["relative_localization_error_pct", "wtls"],
        ),
        (
            "relative_localization_error_pct.umeyama",
            &["relative_localization_error_pct", "umeyama"],
        ),
        ("mean_position_nees", &["mean_position_nees"]),
        ("mean_leg_pose_nees", &["mean_leg_pose_nees"]),
        ("mean_leg_position_nees", &["mean_leg_position_nees"]),
        ("mean_leg_rotation_nees", &["mean_leg_rotation_nees"]),
        (
            "mean_leg_position_z2_along",
            &["mean_leg_position_z2_track", "0"],
        ),
        (
            "mean_leg_position_z2_cross",
            &["mean_leg_position_z2_track", "1"],
        ),
        (
            "mean_leg_position_z2_vertical",
            &["mean_leg_position_z2_track", "2"],
        ),
        (
            "mean_pair_pose_nees.proposed",
            &["mean_pair_pose_nees", "proposed"],
        ),
        (
            "mean_pair_pose_nees.classical_tr",
            &["mean_pair_pose_nees", "classical_tr"],
        ),
    ] {
        mean.insert(name.into(), json!(mean_of(path)));
    }
    let out = json!({"seeds": args.seeds, "stations": args.stations, "rows": rows, "mean": mean});
    write_atomic(
        &args.out.join("results.json"),
        (serde_json::to_string_pretty(&out)? + "\n").as_bytes(),
    )?;
    if args.json {
        outln!("{}", serde_json::to_string(&out)?);
    } else {
        outln!("mean over seeds: {}", serde_json::to_string(&mean)?);
    }
    Ok(ExitCode::SUCCESS)
}
