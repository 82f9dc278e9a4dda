//! `roverloc bench msl-rotation`: Curiosity's left Navcam during a drive — the rotation
//! between consecutive frames from 5-point relative pose on the images alone, against the
//! rotation the rover's onboard attitude gives (issue 10's real Mars data check).
//!
//! ```text
//! roverloc bench msl-rotation --data ../shared/data/vo/msl_curiosityvo_sol0555 --json
//! ```
//!
//! Data: PDS3 EDR frames (`*.LBL` detached labels beside the images, as the data set keeps
//! them: `NAME1.LBL` labels `NAME_.jpg`), ordered by name (the spacecraft clock leads the
//! name). Each label gives the CAHVOR model in `ROVER_NAV_FRAME` and the rover's attitude
//! `R_site_rover` (`ROVER_COORD_SYSTEM_PARMS`, [`read_pds_frame`]).
//!
//! Method, per pair of frames `(i, j = i + step)`: SIFT features, mutual nearest neighbours
//! with Lowe's ratio test, the pixels turned into bearings in each camera's own frame
//! (`to_camera_frame` of its CAHVOR model, so the lens distortion is undone exactly), then
//! LO-RANSAC 5-point relative pose with ML refinement (`estimate_relative_pose`) →
//! `R_cj_ci`. The onboard rotation is `R_cj_ci = R_cj_rover_j · R_site_rover_jᵀ ·
//! R_site_rover_i · R_rover_ci`, with `R_rover_c` from each frame's model. Reported per pair:
//! the angle of `R_imageᵀ R_onboard` (the difference), the angles of both rotations, the
//! matches and inliers; summarised by the median and 90th percentile of the difference.
//!
//! The onboard attitude is not independent ground truth: it is the rover's own IMU and
//! visual-odometry solution, fine to about 0.1° between frames. Pairs without enough
//! matches (< 8) or where RANSAC fails are reported as failed and left out of the
//! statistics, the others still processed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::camera::pds::{read_pds_frame, read_pds_label};
use roverloc_geom::camera::{Camera, CameraModel};
use roverloc_geom::relpose::relative_pose::{RelativePoseOptions, estimate_relative_pose};
use roverloc_geom::relpose::rotation_angle_between;
use roverloc_image::GrayF32;
use roverloc_image::io::read_gray;
use roverloc_image::matching::{MatchOptions, match_l2};
use roverloc_image::sift::{SiftFeatures, sift};
use serde_json::json;

use super::features::sift_options;

/// Arguments of `roverloc bench msl-rotation`.
#[derive(Args, Debug)]
pub struct BenchMslRotationArgs {
    /// Folder of PDS3 frames (`*.LBL` + images).
    #[arg(long, default_value = "../shared/data/vo/msl_curiosityvo_sol0555")]
    data: PathBuf,
    /// Frame gap of the pairs (1: consecutive frames).
    #[arg(long, default_value_t = 1)]
    step: usize,
    /// Lowe's ratio of the descriptor matching.
    #[arg(long, default_value_t = 0.8)]
    ratio: f32,
    /// Image noise σ (pixels) for the relative pose's whitening.
    #[arg(long, default_value_t = 0.5)]
    sigma_px: f64,
    /// RANSAC inlier threshold in σ.
    #[arg(long, default_value_t = 4.0)]
    threshold_sigmas: f64,
    /// RANSAC seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the per-pair rows and the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// One frame: its image, its camera model in its own camera frame, `R_site_cam`.
struct Frame {
    name: String,
    image: GrayF32,
    camera: Camera,
    focal_px: f64,
    R_site_cam: Matrix3<f64>,
}

/// The image beside a detached label: `NAME1.LBL` → `NAME_.jpg` (or `.png`, `.JPG`).
fn image_of(label: &Path) -> Result<PathBuf> {
    let stem = label
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let base = &stem[..stem.len().saturating_sub(1)];
    for ext in ["jpg", "JPG", "png", "PNG"] {
        let p = label.with_file_name(format!("{base}_.{ext}"));
        if p.exists() {
            return Ok(p);
        }
    }
    bail!(
        "{}: no image {base}_.jpg / .png beside the label",
        label.display()
    )
}

fn load_frame(label: &Path) -> Result<Frame> {
    let model = read_pds_label(label)?;
    if model.reference_frame.as_deref() != Some("ROVER_NAV_FRAME") {
        bail!(
            "{}: camera model in {:?}, expected ROVER_NAV_FRAME",
            label.display(),
            model.reference_frame
        );
    }
    let rover = read_pds_frame(label, "ROVER_NAV_FRAME")?;
    let (camera, T_rover_cam, focal_px) = match &model.camera {
        Camera::Cahvor(c) => {
            let k = c.intrinsics().with_context(|| {
                format!("{}: degenerate CAHVOR (no intrinsics)", label.display())
            })?;
            (
                Camera::Cahvor(c.to_camera_frame()),
                c.camera_pose(),
                0.5 * (k.hs + k.vs),
            )
        }
        Camera::Cahv(c) => {
            let k = c
                .intrinsics()
                .with_context(|| format!("{}: degenerate CAHV (no intrinsics)", label.display()))?;
            (
                Camera::Cahv(c.to_camera_frame()),
                c.camera_pose(),
                0.5 * (k.hs + k.vs),
            )
        }
        other => bail!(
            "{}: a {} model; this check reads CAHV / CAHVOR",
            label.display(),
            other.model_name()
        ),
    };
    let image_path = image_of(label)?;
    let (image, _) = read_gray(&image_path)?;
    if (image.width(), image.height()) != camera.image_size() {
        bail!(
            "{}: image {}×{} but the model is for {:?}",
            image_path.display(),
            image.width(),
            image.height(),
            camera.image_size()
        );
    }
    Ok(Frame {
        name: label
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        image,
        camera,
        focal_px,
        R_site_cam: rover.rotation.to_rotation_matrix().into_inner() * T_rover_cam.r(),
    })
}

/// The result of one pair.
struct PairResult {
    matches: usize,
    inliers: usize,
    /// `R_cj_ci` from the images.
    R_image: Matrix3<f64>,
}

fn bearings(
    camera: &Camera,
    f: &SiftFeatures,
    idx: impl Iterator<Item = usize>,
) -> Vec<Option<Vector3<f64>>> {
    idx.map(|i| {
        let k = &f.keypoints[i];
        camera.unproject(&Vector2::new(k.x, k.y))
    })
    .collect()
}

fn relative_rotation(
    a: &Frame,
    fa: &SiftFeatures,
    b: &Frame,
    fb: &SiftFeatures,
    args: &BenchMslRotationArgs,
) -> Result<PairResult> {
    let mopts = MatchOptions {
        ratio: args.ratio,
        ..MatchOptions::default()
    };
    let matches = match_l2(&fa.descriptors, &fb.descriptors, &mopts);
    let ba = bearings(&a.camera, fa, matches.iter().map(|m| m.query));
    let bb = bearings(&b.camera, fb, matches.iter().map(|m| m.train));
    // Bearings in front of both cameras (the relative pose works on image-plane points).
    let (b1, b2): (Vec<_>, Vec<_>) = ba
        .into_iter()
        .zip(bb)
        .filter_map(|(x, y)| Some((x?, y?)))
        .filter(|(x, y)| x.z > 1e-6 && y.z > 1e-6)
        .unzip();
    if b1.len() < 8 {
        bail!("{} usable matches (< 8)", b1.len());
    }
    let sigma = args.sigma_px / (0.5 * (a.focal_px + b.focal_px));
    let opts = RelativePoseOptions::robust(sigma, args.threshold_sigmas);
    let mut rng = StdRng::seed_from_u64(args.seed);
    let r = estimate_relative_pose(&b1, &b2, &opts, &mut rng)?;
    Ok(PairResult {
        matches: b1.len(),
        inliers: r.inliers.iter().filter(|&&v| v).count(),
        R_image: r.estimate.T_cam2_cam1.r(),
    })
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Runs `roverloc bench msl-rotation`.
///
/// # Errors
/// A missing or empty data folder, an unreadable label or image (named), bad options.
pub fn run(args: &BenchMslRotationArgs) -> Result<ExitCode> {
    if args.step == 0 {
        bail!("--step must be at least 1");
    }
    if !(args.sigma_px > 0.0 && args.sigma_px.is_finite()) {
        bail!("--sigma-px must be a positive number of pixels");
    }
    let mut labels: Vec<PathBuf> = std::fs::read_dir(&args.data)
        .with_context(|| format!("cannot read {}", args.data.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("lbl")))
        .collect();
    labels.sort();
    if labels.len() <= args.step {
        bail!(
            "{}: {} labels, too few for pairs {} apart",
            args.data.display(),
            labels.len(),
            args.step
        );
    }
    let t0 = Instant::now();
    let frames = labels
        .iter()
        .map(|l| load_frame(l))
        .collect::<Result<Vec<_>>>()?;
    let sopts = sift_options(0, 0.04, 10.0, false);
    let features = frames
        .iter()
        .map(|f| sift(&f.image, &sopts).with_context(|| format!("SIFT on {}", f.name)))
        .collect::<Result<Vec<_>>>()?;
    let mut rows = Vec::new();
    let mut diffs = Vec::new();
    let mut failed = 0usize;
    for i in 0..frames.len() - args.step {
        let (a, b) = (&frames[i], &frames[i + args.step]);
        let R_onboard = b.R_site_cam.transpose() * a.R_site_cam;
        let onboard_deg = rotation_angle_between(&Matrix3::identity(), &R_onboard).to_degrees();
        match relative_rotation(a, &features[i], b, &features[i + args.step], args) {
            Ok(p) => {
                let diff = rotation_angle_between(&p.R_image, &R_onboard).to_degrees();
                let image_deg =
                    rotation_angle_between(&Matrix3::identity(), &p.R_image).to_degrees();
                diffs.push(diff);
                rows.push(json!({
                    "from": a.name, "to": b.name,
                    "matches": p.matches, "inliers": p.inliers,
                    "onboard_rotation_deg": onboard_deg,
                    "image_rotation_deg": image_deg,
                    "difference_deg": diff,
                }));
            }
            Err(e) => {
                failed += 1;
                tracing::warn!("{} → {}: {e:#}", a.name, b.name);
                rows.push(json!({
                    "from": a.name, "to": b.name,
                    "onboard_rotation_deg": onboard_deg,
                    "error": format!("{e:#}"),
                }));
            }
        }
    }
    let mut sorted = diffs.clone();
    sorted.sort_by(f64::total_cmp);
    let onboard: Vec<f64> = rows
        .iter()
        .filter_map(|r| r["onboard_rotation_deg"].as_f64())
        .collect();
    let mut onboard_sorted = onboard.clone();
    onboard_sorted.sort_by(f64::total_cmp);
    let summary = json!({
        "data": args.data.display().to_string(),
        "frames": frames.len(),
        "pairs": rows.len(),
        "failed": failed,
        "median_difference_deg": percentile(&sorted, 0.5),
        "p90_difference_deg": percentile(&sorted, 0.9),
        "max_difference_deg": sorted.last().copied().unwrap_or(f64::NAN),
        "median_onboard_rotation_deg": percentile(&onboard_sorted, 0.5),
        "seconds": t0.elapsed().as_secs_f64(),
    });
    if args.json {
        println!("{}", json!({"summary": summary, "pairs": rows}));
    } else {
        for r in &rows {
            match r["difference_deg"].as_f64() {
                Some(d) => println!(
                    "{} → {}: {} matches, {} inliers, onboard {:.3}°, images {:.3}°, difference {:.3}°",
                    r["from"].as_str().unwrap_or(""),
                    r["to"].as_str().unwrap_or(""),
                    r["matches"],
                    r["inliers"],
                    r["onboard_rotation_deg"].as_f64().unwrap_or(f64::NAN),
                    r["image_rotation_deg"].as_f64().unwrap_or(f64::NAN),
                    d
                ),
                None => println!(
                    "{} → {}: failed ({})",
                    r["from"].as_str().unwrap_or(""),
                    r["to"].as_str().unwrap_or(""),
                    r["error"].as_str().unwrap_or("")
                ),
            }
        }
        println!(
            "{} pairs ({} failed): difference to the onboard attitude median {:.3}°, p90 {:.3}°, max {:.3}° (onboard rotation median {:.3}°)",
            rows.len(),
            failed,
            summary["median_difference_deg"]
                .as_f64()
                .unwrap_or(f64::NAN),
            summary["p90_difference_deg"].as_f64().unwrap_or(f64::NAN),
            summary["max_difference_deg"].as_f64().unwrap_or(f64::NAN),
            summary["median_onboard_rotation_deg"]
                .as_f64()
                .unwrap_or(f64::NAN),
        );
    }
    Ok(ExitCode::SUCCESS)
}
