//! `roverloc vo SEQUENCE_DIR --format kitti --out TRAJ.txt`: stereo visual odometry over an
//! image sequence — keyframes with a sliding-window local BA ([`roverloc_nav::vo_local_ba`],
//! `--mode local-ba`, the default), frame to frame ([`roverloc_nav::vo`], `--mode f2f`) or by
//! seed 004's essential-matrix baseline ([`roverloc_nav::vo_svo`], `--mode svo`) —
//! written as a KITTI (3 × 4 `T_world_cam0` rows, one per frame) or TUM (`t x y z qx qy qz
//! qw`) trajectory.
//!
//! ```text
//! roverloc vo ../shared/data/vo/kitti_06_f000-050 --out traj.txt --json
//! roverloc eval --gt ../shared/data/vo/kitti_06_f000-050/poses.txt --est traj.txt
//! ```
//!
//! `--format sim` reads the image sequence of a `roverloc sim` data set (`sequence/`, KITTI
//! layout) and adds to the summary the evaluation against the simulator's truth
//! (`truth_eval`: ATE, RPE, KITTI drift, as `roverloc eval` gives them).
//!
//! A frame whose images cannot be read (missing, corrupt, or another size than the first
//! frame's) is skipped with a warning and listed in the summary (`skipped`); the VO goes on
//! from the last good frame, and the trajectory has no row for it (TUM rows keep their time
//! stamps; a KITTI trajectory is then shorter than the sequence). `--strict` stops at such a
//! frame instead, with the file named. A frame whose motion cannot be estimated is kept
//! (motion taken as zero; with `--imu`, rotated by the attitude prior and moved on at the last
//! velocity), warned about and counted in the summary. The trajectory is written atomically
//! when the run completes; with the local BA it holds the keyframes at their final BA
//! estimate and every other frame relative to its keyframe.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use roverloc_data::euroc::EurocSequence;
use roverloc_data::{KittiSequence, SimSequence};
use roverloc_geom::lie::So3;
use roverloc_image::GrayF32;
use roverloc_image::io::read_gray;
use roverloc_nav::euroc_stereo::EurocStereo;
use roverloc_nav::trajectory_eval::{EvalOptions, EvalReport, evaluate};
use roverloc_nav::trajectory_io::{
    Trajectory, TrajectoryFormat, kitti_text, read_trajectory, tum_text,
};
use roverloc_nav::vo::{PnpChoice, StereoRig, StereoVo, VoOptions, VoStep, check_frame_size};
use roverloc_nav::vo_local_ba::{LocalBaOptions, LocalBaVo};
use roverloc_nav::vo_svo::{SvoOptions, SvoVo};
use roverloc_sim::scene::SceneConfig;
use serde_json::json;

use super::output::write_atomic;

/// Sequence layouts `roverloc vo` reads.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SequenceFormat {
    /// KITTI odometry: image_0/, image_1/, calib.txt (times.txt optional).
    Kitti,
    /// EuRoC MAV / ASL: mav0/cam0, mav0/cam1 (sensor.yaml, data.csv, data/); the raw pair is
    /// rectified, and the trajectory is of the body (IMU) frame, as EuRoC's ground truth.
    Euroc,
    /// A `roverloc sim` data set (the folder with `dataset.toml`): its `sequence/` in KITTI
    /// layout, scored against its truth.
    Sim,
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

/// The VO method.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeArg {
    /// Keyframes, persistent landmarks and a sliding-window local bundle adjustment.
    LocalBa,
    /// Frame-to-frame PnP chaining.
    F2f,
    /// Seed 004's essential-matrix baseline ("SVO"): 8-point RANSAC per camera, the scale
    /// from the 5 nearest stereo points (eq. 1), frame to frame.
    Svo,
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
    /// Trajectory format (default: kitti for KITTI input, tum for EuRoC).
    #[arg(long, value_enum)]
    traj_format: Option<TrajFormat>,
    /// VO method.
    #[arg(long, value_enum, default_value_t = ModeArg::LocalBa)]
    mode: ModeArg,
    /// PnP solver (`--mode f2f`; the local BA always runs the default estimator).
    #[arg(long, value_enum, default_value_t = PnpArg::Default)]
    pnp: PnpArg,
    /// Keyframes in the local BA window (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().window)]
    window: usize,
    /// A new keyframe at the latest after this many frames (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().kf_max_frames)]
    kf_max_frames: usize,
    /// A new keyframe when fewer than this fraction of its landmarks are tracked inliers
    /// (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().kf_min_tracked_fraction)]
    kf_min_fraction: f64,
    /// A new keyframe at the latest after this many metres (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().kf_max_distance_m)]
    kf_max_distance: f64,
    /// LM iterations of the local BA (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().ba_iterations)]
    ba_iterations: usize,
    /// At most this many landmarks in the local BA, the longest tracks first (0: all).
    #[arg(long, default_value_t = LocalBaOptions::default().max_ba_points)]
    max_ba_points: usize,
    /// No new landmarks within this many pixels of the left and right image borders
    /// (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().border_px)]
    border: f64,
    /// Weight the PnP by each landmark's projected covariance as well (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().point_covariance_in_pnp, action = clap::ArgAction::Set)]
    point_cov_pnp: bool,
    /// Estimate a radial term of each rectified camera in the local BA (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().self_calibrate, action = clap::ArgAction::Set)]
    self_calibrate: bool,
    /// With `--self-calibrate true`, also the right camera's horizontal scale.
    #[arg(long, default_value_t = LocalBaOptions::default().calibrate_right_scale, action = clap::ArgAction::Set)]
    calibrate_right_scale: bool,
    /// Free the self-calibration in every N-th keyframe's BA only (`--mode local-ba`).
    #[arg(long, default_value_t = LocalBaOptions::default().calibrate_every)]
    calibrate_every: usize,
    /// Corners per frame.
    #[arg(long, default_value_t = 1000)]
    corners: usize,
    /// Smallest stereo disparity of a point (pixels): farther points are left out.
    #[arg(long, default_value_t = VoOptions::default().min_disparity_px)]
    min_disparity: f64,
    /// Only the first N frames (0: all).
    #[arg(long, default_value_t = 0)]
    max_frames: usize,
    /// Stop at a frame whose images cannot be read, instead of skipping it with a warning.
    #[arg(long)]
    strict: bool,
    /// Use the IMU attitude as a prior (`--mode local-ba`, `--format sim`: the data set's
    /// odometry.tum with the Navcam's mounting from rig.toml and scene.toml): it predicts each
    /// frame's rotation for the tracker and turns a frame whose motion cannot be estimated.
    #[arg(long)]
    imu: bool,
    /// Print a JSON summary (per-frame statistics and timing) on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc vo`.
///
/// # Errors
/// An unreadable sequence (file named), an unwritable output.
pub fn run(args: &VoArgs) -> Result<ExitCode> {
    let mut truth_poses = None;
    let mut attitude: Option<Vec<Option<So3>>> = None;
    if args.imu && (args.format != SequenceFormat::Sim || args.mode != ModeArg::LocalBa) {
        anyhow::bail!(
            "--imu needs --format sim and --mode local-ba (the other layouts and methods take no attitude prior yet)"
        );
    }
    let source = match args.format {
        SequenceFormat::Kitti | SequenceFormat::Sim => {
            let mut seq = if args.format == SequenceFormat::Sim {
                let s = SimSequence::open(&args.sequence)?;
                if args.imu {
                    attitude = Some(sim_attitudes(&s)?);
                }
                truth_poses = s.truth_poses;
                s.sequence
            } else {
                KittiSequence::open(&args.sequence)?
            };
            if args.max_frames > 0 {
                seq.frames.truncate(args.max_frames);
            }
            Source::Kitti(seq)
        }
        SequenceFormat::Euroc => {
            let mut seq = EurocSequence::open(&args.sequence)?;
            if !seq.unpaired.is_empty() {
                tracing::warn!(
                    "{}: {} time stamps in only one camera's data.csv (first {}): skipped",
                    args.sequence.display(),
                    seq.unpaired.len(),
                    seq.unpaired[0]
                );
            }
            if args.max_frames > 0 {
                seq.frames.truncate(args.max_frames);
            }
            Source::Euroc(Box::new(EurocStereo::new(seq)?))
        }
    };
    let rig = source.rig();
    let vo_opts = VoOptions {
        corners: args.corners,
        min_disparity_px: args.min_disparity,
        pnp: match args.pnp {
            PnpArg::Default => PnpChoice::Default,
            PnpArg::Pld => PnpChoice::Pld,
        },
        ..VoOptions::default()
    };
    let mut vo = match args.mode {
        ModeArg::F2f => Method::F2f(Box::new(StereoVo::new(rig, vo_opts)?)),
        ModeArg::Svo => Method::Svo(Box::new(SvoVo::new(
            rig,
            SvoOptions {
                vo: vo_opts,
                ..SvoOptions::default()
            },
        )?)),
        ModeArg::LocalBa => Method::LocalBa(Box::new(LocalBaVo::new(
            rig,
            LocalBaOptions {
                vo: vo_opts,
                window: args.window,
                kf_max_frames: args.kf_max_frames,
                kf_max_distance_m: args.kf_max_distance,
                ba_iterations: args.ba_iterations,
                max_ba_points: args.max_ba_points,
                kf_min_tracked_fraction: args.kf_min_fraction,
                border_px: args.border,
                point_covariance_in_pnp: args.point_cov_pnp,
                self_calibrate: args.self_calibrate,
                calibrate_right_scale: args.calibrate_right_scale,
                calibrate_every: args.calibrate_every,
                ..LocalBaOptions::default()
            },
        )?)),
    };
    let n = source.len();
    let bar = indicatif::ProgressBar::new(n as u64);
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let (mut poses, mut times, mut frames, mut lost) = (Vec::new(), Vec::new(), Vec::new(), 0usize);
    let (mut ids, mut skipped, mut size) = (Vec::new(), Vec::new(), None);
    let (mut keyframes, mut ba_s) = (0usize, 0.0);
    let t0 = Instant::now();
    let mut compute_s = 0.0;
    for i in 0..n {
        let k = source.frame_id(i);
        let (left, right) = match source.images(i).and_then(|p| same_size(p, &mut size)) {
            Ok(p) => p,
            Err(e) if !args.strict => {
                tracing::warn!("frame {k} skipped: {e:#}");
                skipped.push(k);
                bar.inc(1);
                continue;
            }
            Err(e) => return Err(e.context(format!("frame {k}"))),
        };
        let tc = Instant::now();
        let prior = attitude.as_ref().and_then(|a| a[i]);
        let (step, extra, svo) = vo
            .step(&left, &right, prior)
            .with_context(|| format!("frame {k}"))?;
        let dt = tc.elapsed().as_secs_f64();
        compute_s += dt;
        if let Some(why) = &step.lost {
            lost += 1;
            let taken = if prior.is_some() {
                "rotation from the IMU prior"
            } else {
                "taken as zero"
            };
            tracing::warn!("frame {k}: motion not estimated ({why}); {taken}");
        }
        poses.push(step.T_world_cam);
        times.push(source.time(i));
        ids.push(k);
        let mut row = json!({
            "frame": k, "with_depth": step.with_depth, "tracked": step.tracked,
            "inliers": step.inliers, "lost": step.lost, "seconds": dt,
        });
        if let Some(x) = extra {
            keyframes += usize::from(x.keyframe);
            ba_s += x.ba_seconds.unwrap_or(0.0);
            row["keyframe"] = json!(x.keyframe);
            row["landmarks"] = json!(x.landmarks);
            row["ba"] = x.ba;
        }
        if let Some(serde_json::Value::Object(m)) = svo {
            for (key, v) in m {
                row[key] = v;
            }
        }
        frames.push(row);
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Method::LocalBa(v) = &vo {
        // The keyframes at their final BA estimate (module doc).
        poses = v.trajectory();
    }
    if let Source::Euroc(e) = &source {
        poses = e.body_poses(&poses);
    }
    let traj_format = args.traj_format.unwrap_or(match args.format {
        SequenceFormat::Kitti | SequenceFormat::Sim => TrajFormat::Kitti,
        SequenceFormat::Euroc => TrajFormat::Tum,
    });
    if poses.is_empty() {
        anyhow::bail!(
            "{}: none of the {n} frames could be read",
            args.sequence.display()
        );
    }
    if !skipped.is_empty() && traj_format == TrajFormat::Kitti {
        tracing::warn!(
            "{} skipped frames have no row in the KITTI trajectory; --traj-format tum keeps the time stamps",
            skipped.len()
        );
    }
    let text = match traj_format {
        TrajFormat::Kitti => kitti_text(&poses),
        TrajFormat::Tum => tum_text(&times, &poses),
    };
    write_atomic(&args.out, text.as_bytes())?;
    let truth_eval = match &truth_poses {
        Some(path) => Some(evaluate_against_truth(path, &ids, &poses)?),
        None => None,
    };
    let mut summary = json!({
        "sequence": args.sequence.display().to_string(),
        "out": args.out.display().to_string(),
        "frames": n,
        "lost": lost,
        "skipped": skipped,
        "imu": args.imu,
        "mode": match args.mode {
            ModeArg::LocalBa => "local-ba",
            ModeArg::F2f => "f2f",
            ModeArg::Svo => "svo",
        },
        "pnp": format!("{:?}", args.pnp).to_lowercase(),
        "keyframes": keyframes,
        "ba_seconds": ba_s,
        "seconds": t0.elapsed().as_secs_f64(),
        "compute_seconds": compute_s,
        "frames_per_second": n as f64 / compute_s.max(1e-9),
        "per_frame": frames,
    });
    if let Some(r) = &truth_eval {
        summary["truth_eval"] = serde_json::to_value(r)?;
    }
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "{n} frames ({lost} without a motion estimate, {} skipped) → {}; {:.1} frames/s (images read apart)",
            skipped.len(),
            args.out.display(),
            n as f64 / compute_s.max(1e-9)
        );
        if let Some(r) = &truth_eval {
            let drift = r.kitti_drift.as_ref().or(r.kitti_drift_short.as_ref());
            println!(
                "against the truth: ATE (SE(3)) {:.4} m over {:.1} m{}",
                r.ate_se3.error_m.rmse,
                r.gt_path_length_m,
                drift.map_or(String::new(), |d| format!(
                    ", drift {:.3} % and {:.3} °/100 m ({} segments of {:?} m)",
                    d.t_err_pct, d.r_err_deg_per_100m, d.segments, d.lengths_m
                ))
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Largest difference between a frame's time and its telemetry row's, seconds.
const ODOMETRY_TIME_TOLERANCE_S: f64 = 5e-3;

/// The left Navcam's attitude `R_world_cam` at every frame of a simulated sequence: the
/// telemetered rover attitude (`odometry.tum`, the IMU's) at the frame's time, composed with
/// the mast's `R_rover_navcam_l` at the sequence's joints (`scene.toml` `capture`); `None`
/// where no telemetry row has the frame's time.
fn sim_attitudes(s: &SimSequence) -> Result<Vec<Option<So3>>> {
    let need = |p: &Option<std::path::PathBuf>, what: &str| {
        p.clone()
            .with_context(|| format!("--imu: the data set's dataset.toml names no {what}"))
    };
    let (odo_path, scene_path) = (need(&s.odometry, "odometry")?, need(&s.scene, "scene")?);
    let rig = roverloc_data::dataset::read_rig(&s.rig)?;
    let text = std::fs::read_to_string(&scene_path)
        .with_context(|| format!("reading {}", scene_path.display()))?;
    let scene = SceneConfig::from_toml_str(&text, &scene_path.display().to_string())?;
    let c = &scene.capture;
    let joints = [
        c.mast_expand_deg.to_radians(),
        0.0,
        c.sequence_pitch_deg.to_radians(),
    ];
    let R_rover_cam = rig
        .T_rover_navcam_l(&joints)
        .with_context(|| format!("{}: the sequence's mast joints", scene_path.display()))?
        .rotation;
    let odo = read_trajectory(&odo_path, TrajectoryFormat::Tum)?;
    let times = odo.timestamps.clone().unwrap_or_default();
    let seq = &s.sequence;
    let out = seq
        .frames
        .iter()
        .map(|&k| {
            let t = seq.time(k);
            // odometry.tum has millisecond time stamps; drive samples are ≥ 1 s apart.
            let j = times.partition_point(|&x| x < t - ODOMETRY_TIME_TOLERANCE_S);
            (j < times.len() && (times[j] - t).abs() <= ODOMETRY_TIME_TOLERANCE_S)
                .then(|| {
                    So3::from_matrix(&odo.T_world_body[j].fixed_view::<3, 3>(0, 0).into_owned())
                })
                .flatten()
                .map(|R_world_rover| R_world_rover * R_rover_cam)
        })
        .collect::<Vec<_>>();
    let missing = out.iter().filter(|a| a.is_none()).count();
    if missing > 0 {
        tracing::warn!(
            "--imu: {missing} of {} frames have no telemetry row at their time in {}",
            out.len(),
            odo_path.display()
        );
    }
    Ok(out)
}

/// The pair unless the VO would refuse its size ([`check_frame_size`]: the two differ, or
/// differ from the first frame's `size`, which the first call sets).
fn same_size(
    (left, right): (GrayF32, GrayF32),
    size: &mut Option<(u32, u32)>,
) -> Result<(GrayF32, GrayF32)> {
    check_frame_size(&left, &right, *size)?;
    size.get_or_insert(left.size());
    Ok((left, right))
}

/// The estimate of frames `ids` scored against the simulator's KITTI truth file (one row per
/// frame number).
fn evaluate_against_truth(
    path: &std::path::Path,
    ids: &[usize],
    poses: &[roverloc_geom::lie::Se3],
) -> Result<EvalReport> {
    let gt_all = read_trajectory(path, TrajectoryFormat::Kitti)?;
    let pick = |k: usize| {
        gt_all.T_world_body.get(k).copied().with_context(|| {
            format!(
                "{}: no truth for frame {k} ({} rows)",
                path.display(),
                gt_all.len()
            )
        })
    };
    let gt = Trajectory {
        T_world_body: ids.iter().map(|&k| pick(k)).collect::<Result<_>>()?,
        timestamps: None,
        lines: ids.iter().map(|k| k + 1).collect(),
        warnings: gt_all.warnings.clone(),
    };
    let est = Trajectory {
        T_world_body: poses.iter().map(|T| T.matrix()).collect(),
        timestamps: None,
        lines: (1..=poses.len()).collect(),
        warnings: vec![],
    };
    Ok(evaluate(&gt, &est, &EvalOptions::default())?)
}

/// Where the rectified stereo frames come from.
enum Source {
    Kitti(KittiSequence),
    Euroc(Box<EurocStereo>),
}

impl Source {
    fn len(&self) -> usize {
        match self {
            Source::Kitti(s) => s.frames.len(),
            Source::Euroc(e) => e.sequence.frames.len(),
        }
    }

    fn rig(&self) -> StereoRig {
        match self {
            Source::Kitti(s) => StereoRig {
                K: s.K,
                baseline_m: s.baseline_m,
            },
            Source::Euroc(e) => e.rig(),
        }
    }

    /// The frame's number in the sequence (KITTI's image index; EuRoC's position).
    fn frame_id(&self, i: usize) -> usize {
        match self {
            Source::Kitti(s) => s.frames[i],
            Source::Euroc(_) => i,
        }
    }

    fn time(&self, i: usize) -> f64 {
        match self {
            Source::Kitti(s) => s.time(s.frames[i]),
            Source::Euroc(e) => e.sequence.time(i),
        }
    }

    fn images(&self, i: usize) -> Result<(roverloc_image::GrayF32, roverloc_image::GrayF32)> {
        match self {
            Source::Kitti(s) => {
                let k = s.frames[i];
                let (left, _) = read_gray(s.image_path(0, k))?;
                let (right, _) = read_gray(s.image_path(1, k))?;
                Ok((left, right))
            }
            Source::Euroc(e) => Ok(e.frame(i)?),
        }
    }
}

/// The local-BA extras of one frame.
struct LocalBaExtra {
    keyframe: bool,
    landmarks: usize,
    ba: serde_json::Value,
    ba_seconds: Option<f64>,
}

/// The VO running.
enum Method {
    F2f(Box<StereoVo>),
    LocalBa(Box<LocalBaVo>),
    Svo(Box<SvoVo>),
}

impl Method {
    fn step(
        &mut self,
        left: &roverloc_image::GrayF32,
        right: &roverloc_image::GrayF32,
        attitude: Option<So3>,
    ) -> Result<(VoStep, Option<LocalBaExtra>, Option<serde_json::Value>), roverloc_nav::NavError>
    {
        match self {
            Method::F2f(v) => Ok((v.step(left, right)?, None, None)),
            Method::Svo(v) => {
                let s = v.step(left, right)?;
                let m = s.motion.as_ref();
                let svo = json!({
                    "mu": m.and_then(|m| m.mu), "lambda": m.and_then(|m| m.lambda),
                    "inliers_left": m.map(|m| m.inliers_left),
                    "inliers_right": m.map(|m| m.inliers_right),
                    "parallax_px": m.map(|m| m.parallax_px).filter(|p| p.is_finite()),
                    "svo_used": m.map(|m| m.used.as_str()),
                    "camera_failure": m.and_then(|m| m.camera_failure.clone()),
                });
                Ok((s.step, None, Some(svo)))
            }
            Method::LocalBa(v) => {
                let s = v.step_with_attitude(left, right, attitude)?;
                let ba = s.ba.as_ref().map_or(serde_json::Value::Null, |b| {
                    json!({
                        "free_poses": b.free_poses, "points": b.points,
                        "observations": b.observations, "iterations": b.iterations,
                        "initial_cost": b.initial_cost, "final_cost": b.final_cost,
                        "rejected": b.rejected, "seconds": b.seconds, "calibration": b.calibration,
                    })
                });
                let extra = LocalBaExtra {
                    keyframe: s.keyframe,
                    landmarks: s.landmarks,
                    ba_seconds: s.ba.as_ref().map(|b| b.seconds),
                    ba,
                };
                Ok((s.step, Some(extra), None))
            }
        }
    }
}
