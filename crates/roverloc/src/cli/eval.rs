//! `roverloc eval --gt GT --est EST`: trajectory evaluation equal to evo (ATE, RPE) and the
//! KITTI devkit (drift), as `bench/vo/score.sh` in the shared folder computes them
//! ([`roverloc_nav::trajectory_eval`]).
//!
//! ```text
//! roverloc eval --gt KITTI_00_gt.txt --est KITTI_00_ORB.txt
//! roverloc eval --gt groundtruth.txt --est traj.tum --format tum --max-diff 0.01 --json
//! roverloc eval --gt data.csv --gt-format euroc --est traj.tum --format tum
//! roverloc eval --gt gt.txt --est mono.txt --align sim3      # monocular: Sim(3) first
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, ValueEnum};
use roverloc_nav::trajectory_eval::{DriftStats, EvalOptions, EvalReport, evaluate};
use roverloc_nav::trajectory_io::{TrajectoryFormat, read_trajectory};
use serde_json::json;

use super::output::write_atomic;

/// Trajectory file formats on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// KITTI odometry: 12 numbers a line (3×4 `[R|t]`), paired by line.
    Kitti,
    /// TUM: `t tx ty tz qx qy qz qw`, associated by timestamp.
    Tum,
    /// EuRoC ASL ground-truth csv (`--gt-format` only).
    Euroc,
}

impl From<FormatArg> for TrajectoryFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Kitti => Self::Kitti,
            FormatArg::Tum => Self::Tum,
            FormatArg::Euroc => Self::Euroc,
        }
    }
}

/// Which alignment the relative metrics see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AlignArg {
    /// RPE, drift and start–end on the raw estimate (stereo/visual-inertial; invariant to SE(3)).
    Se3,
    /// RPE, drift and start–end on the Sim(3)-aligned estimate (monocular).
    Sim3,
}

/// Arguments of `roverloc eval`.
#[derive(Args, Debug)]
#[command(
    after_help = "Both ATEs (SE(3) and Sim(3) Umeyama) are always reported; --align picks what the relative metrics see.\n\nExamples:\n  roverloc eval --gt KITTI_00_gt.txt --est KITTI_00_ORB.txt\n  roverloc eval --gt groundtruth.txt --est traj.tum --format tum --json\n  roverloc eval --gt data.csv --gt-format euroc --est traj.tum --format tum"
)]
pub struct EvalArgs {
    /// Ground-truth trajectory file.
    #[arg(long)]
    gt: PathBuf,
    /// Estimated trajectory file.
    #[arg(long)]
    est: PathBuf,
    /// Format of the estimate (and of the ground truth unless --gt-format).
    #[arg(long, value_enum, default_value = "kitti")]
    format: FormatArg,
    /// Format of the ground truth (default: --format).
    #[arg(long, value_enum)]
    gt_format: Option<FormatArg>,
    /// Alignment before the relative metrics (RPE, drift, start–end).
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Timestamp association tolerance, seconds (tum/euroc).
    #[arg(long, default_value_t = 0.01)]
    max_diff: f64,
    /// RPE deltas, metres of path, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,10,100")]
    rpe_deltas: Vec<f64>,
    /// Also write the JSON report to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc eval`.
///
/// # Errors
/// Unreadable or malformed trajectory files (file, line, field), unpairable trajectories,
/// degenerate alignments.
pub fn run(args: &EvalArgs) -> Result<ExitCode> {
    if args.format == FormatArg::Euroc {
        anyhow::bail!("--format euroc is for ground truth only; use --gt-format euroc");
    }
    let gt_format = args.gt_format.unwrap_or(args.format);
    let gt = read_trajectory(&args.gt, gt_format.into())?;
    let est = read_trajectory(&args.est, args.format.into())?;
    let opts = EvalOptions {
        max_diff_s: args.max_diff,
        rpe_deltas_m: args.rpe_deltas.clone(),
        scale_align: args.align == AlignArg::Sim3,
        ..EvalOptions::default()
    };
    let r = evaluate(&gt, &est, &opts)?;
    for w in &r.warnings {
        tracing::warn!("{w}");
    }
    let mut v = serde_json::to_value(&r)?;
    v["gt"] = json!(args.gt.display().to_string());
    v["est"] = json!(args.est.display().to_string());
    v["format"] = json!(TrajectoryFormat::from(args.format).to_string());
    v["gt_format"] = json!(TrajectoryFormat::from(gt_format).to_string());
    if let Some(out) = &args.out {
        write_atomic(out, (serde_json::to_string_pretty(&v)? + "\n").as_bytes())?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&v)?);
    } else {
        print_table(&r, args)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_table(r: &EvalReport, args: &EvalArgs) -> Result<()> {
    outln!(
        "poses={} (gt {}, est {})  gt_path_length={:.2} m  format={}",
        r.poses,
        r.gt_poses,
        r.est_poses,
        r.gt_path_length_m,
        TrajectoryFormat::from(args.format)
    );
    outln!("ATE RMSE  SE(3)-aligned: {:.4} m", r.ate_se3.error_m.rmse);
    outln!(
        "ATE RMSE  Sim(3)-aligned: {:.4} m  (scale {:.4})",
        r.ate_sim3.error_m.rmse,
        r.ate_sim3.scale
    );
    outln!("relative metrics on: {}", r.relative_metrics_on);
    for e in &r.rpe {
        let key = format!("{}m", e.delta_m);
        match (&e.stats, &e.skipped) {
            (Some(s), _) => outln!(
                "RPE {key:>5}: trans RMSE {:.4} m ({:.2} %), rot RMSE {:.4} deg, pairs {}",
                s.trans_m.rmse,
                s.trans_rmse_pct_of_delta,
                s.rot_deg.rmse,
                s.pairs
            ),
            (None, Some(why)) => outln!("RPE {key:>5}: skipped: {why}"),
            (None, None) => {}
        }
    }
    let drift = |d: &DriftStats| -> String {
        format!(
            "t_err {:.3} %  r_err {:.4} deg/100m ({} segments)",
            d.t_err_pct, d.r_err_deg_per_100m, d.segments
        )
    };
    match (&r.kitti_drift, &r.kitti_drift_short) {
        (Some(d), _) => outln!("KITTI drift (100..800 m): {}", drift(d)),
        (None, Some(d)) => {
            outln!("KITTI drift: skipped: GT path shorter than 100 m");
            outln!(
                "KITTI-style drift, SHORT lengths 10..50 m (not leaderboard-comparable): {}",
                drift(d)
            );
        }
        (None, None) => outln!("KITTI drift: skipped: GT path shorter than 10 m"),
    }
    let se = &r.start_end;
    outln!(
        "start-end distance: est {:.4} m ({:.3} % of the GT path), gt {:.4} m{}",
        se.est_m,
        se.est_pct_of_path,
        se.gt_m,
        if se.closed_loop { " (closed loop)" } else { "" }
    );
    for w in &r.warnings {
        outln!("warning: {w}");
    }
    Ok(())
}
