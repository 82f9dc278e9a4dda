//! `roverloc vo SEQUENCE_DIR --format kitti --out TRAJ.txt`: frame-to-frame stereo visual
//! odometry ([`roverloc_nav::vo`]) over an image sequence, written as a KITTI (3 × 4
//! `T_world_cam0` rows, one per frame) or TUM (`t x y z qx qy qz qw`) trajectory.
//!
//! ```text
//! roverloc vo ../shared/data/vo/kitti_06_f000-050 --out traj.txt --json
//! ../shared/bench/vo/score.sh ../shared/data/vo/kitti_06_f000-050/poses.txt traj.txt --fmt kitti
//! ```
//!
//! A frame whose images cannot be read stops the run with the file named; a frame whose
//! motion cannot be estimated is kept (motion taken as zero), warned about and counted in
//! the summary. The trajectory is written atomically when the run completes.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use roverloc_data::KittiSequence;
use roverloc_image::io::read_gray;
use roverloc_nav::trajectory_io::{kitti_text, tum_text};
use roverloc_nav::vo::{PnpChoice, StereoRig, StereoVo, VoOptions};
use serde_json::json;

use super::output::write_atomic;

/// Sequence layouts `roverloc vo` reads.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SequenceFormat {
    /// KITTI odometry: image_0/, image_1/, calib.txt (times.txt optional).
    Kitti,
}

/// Trajectory file formats.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajFormat {
    /// One row-major 3 × 4 `T_world_cam` per frame.
    Kitti,
    /// `timestamp x y z qx qy qz qw` per frame.
    Tum,
}

/// The PnP solver of the motion step.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PnpArg {
    /// LO-RANSAC (P3P samples) + ML refinement.
    Default,
    /// The RANSAC inliers re-solved by seed 003's PLD algorithm.
    Pld,
}

/// Arguments of `roverloc vo`.
#[derive(Args, Debug)]
pub struct VoArgs {
    /// The sequence folder.
    sequence: PathBuf,
    /// Its layout.
    #[arg(long, value_enum, default_value_t = SequenceFormat::Kitti)]
    format: SequenceFormat,
    /// Output trajectory file.
    #[arg(long)]
    out: PathBuf,
    /// Trajectory format.
    #[arg(long, value_enum, default_value_t = TrajFormat::Kitti)]
    traj_format: TrajFormat,
    /// PnP solver.
    #[arg(long, value_enum, default_value_t = PnpArg::Default)]
    pnp: PnpArg,
    /// Corners per frame.
    #[arg(long, default_value_t = 1000)]
    corners: usize,
    /// Smallest stereo disparity of a point (pixels): farther points are left out.
    #[arg(long, default_value_t = VoOptions::default().min_disparity_px)]
    min_disparity: f64,
    /// Only the first N frames (0: all).
    #[arg(long, default_value_t = 0)]
    max_frames: usize,
    /// Print a JSON summary (per-frame statistics and timing) on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc vo`.
///
/// # Errors
/// An unreadable sequence (file named), an unwritable output.
pub fn run(args: &VoArgs) -> Result<ExitCode> {
    let mut seq = match args.format {
        SequenceFormat::Kitti => KittiSequence::open(&args.sequence)?,
    };
    if args.max_frames > 0 {
        seq.frames.truncate(args.max_frames);
    }
    let mut vo = StereoVo::new(
        StereoRig {
            K: seq.K,
            baseline_m: seq.baseline_m,
        },
        VoOptions {
            corners: args.corners,
            min_disparity_px: args.min_disparity,
            pnp: match args.pnp {
                PnpArg::Default => PnpChoice::Default,
                PnpArg::Pld => PnpChoice::Pld,
            },
            ..VoOptions::default()
        },
    )?;
    let bar = indicatif::ProgressBar::new(seq.frames.len() as u64);
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let (mut poses, mut times, mut frames, mut lost) = (Vec::new(), Vec::new(), Vec::new(), 0usize);
    let t0 = Instant::now();
    let mut compute_s = 0.0;
    for &k in &seq.frames {
        let (l, r) = (seq.image_path(0, k), seq.image_path(1, k));
        let (left, _) = read_gray(&l)?;
        let (right, _) = read_gray(&r)?;
        let tc = Instant::now();
        let step = vo
            .step(&left, &right)
            .with_context(|| format!("frame {k}"))?;
        let dt = tc.elapsed().as_secs_f64();
        compute_s += dt;
        if let Some(why) = &step.lost {
            lost += 1;
            tracing::warn!("frame {k}: motion not estimated ({why}); taken as zero");
        }
        poses.push(step.T_world_cam);
        times.push(seq.time(k));
        frames.push(json!({
            "frame": k, "with_depth": step.with_depth, "tracked": step.tracked,
            "inliers": step.inliers, "lost": step.lost, "seconds": dt,
        }));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let text = match args.traj_format {
        TrajFormat::Kitti => kitti_text(&poses),
        TrajFormat::Tum => tum_text(&times, &poses),
    };
    write_atomic(&args.out, text.as_bytes())?;
    let n = seq.frames.len();
    let summary = json!({
        "sequence": args.sequence.display().to_string(),
        "out": args.out.display().to_string(),
        "frames": n,
        "lost": lost,
        "pnp": format!("{:?}", args.pnp).to_lowercase(),
        "seconds": t0.elapsed().as_secs_f64(),
        "compute_seconds": compute_s,
        "frames_per_second": n as f64 / compute_s.max(1e-9),
        "per_frame": frames,
    });
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "{n} frames ({lost} without a motion estimate) → {}; {:.1} frames/s (images read apart)",
            args.out.display(),
            n as f64 / compute_s.max(1e-9)
        );
    }
    Ok(ExitCode::SUCCESS)
}
