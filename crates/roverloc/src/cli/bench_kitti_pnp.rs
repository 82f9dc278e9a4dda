//! `roverloc bench kitti-pnp`: seed 003's real-data check — the mean reprojection error of
//! every PnP method on points tracked through a KITTI stereo sequence (the seed's table:
//! FGO 1.634, EGN 5.420, SRF 1.642, ML 3.476, the PLD method 1.604 px), with each method's
//! frame-to-frame pose error against the KITTI ground truth beside it.
//!
//! ```text
//! roverloc bench kitti-pnp --data ../shared/data/vo/kitti_06_f000-050 --json
//! ```
//!
//! Data: a KITTI odometry folder (`image_0/`, `image_1/` rectified grey PNGs named
//! `NNNNNN.png`, `calib.txt` with the `P0` and `P1` rows, bare or prefixed `P0:`, and
//! `poses.txt` with one 3 × 4 `T_world_cam0` row per frame, optional).
//!
//! Method, per frame pair `(k, k + 1)`: Shi–Tomasi corners of the left image `k` (grid-
//! bucketed), their depth from the census SGM disparity of stereo pair `k` (`Z = f b / d`,
//! only valid disparities of at least `--min-disparity` px), KLT to the left image `k + 1`
//! with a forward–backward check; the 3-D points (camera `k`) and their pixels in `k + 1`
//! make the PnP problem. The default estimator with LO-RANSAC (P3P samples, 4 σ,
//! σ = `--sigma-px`) picks the inliers; every method then solves the inlier set alone, and
//! its reprojection error (pixels, mean over the inliers) is averaged over the pairs. The
//! pose error is that of `T_cam(k+1)_cam(k)` against `poses.txt`.
//!
//! Conventions: `T_a_b` maps points from frame b to frame a; camera frames as OpenCV (x right,
//! y down, z forward). A pair whose problem cannot be built (too few tracked points with
//! depth) is reported and skipped; a method that fails on a pair is counted as failed there.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Matrix3, Vector2, Vector3};
use roverloc_data::KittiSequence;
use roverloc_geom::lie::Se3;
use roverloc_geom::relpose::rotation_angle_between;
use roverloc_image::GrayF32;
use roverloc_image::corners::{CornerOptions, detect_corners};
use roverloc_image::io::read_gray;
use roverloc_image::klt::{KltOptions, track};
use roverloc_image::pyramid::Pyramid;
use roverloc_image::sgm::{SgmMatcher, SgmOptions};
use roverloc_nav::trajectory_io::{TrajectoryFormat, read_trajectory};
use serde_json::{Value, json};

use super::solve::pnp::{PnpProblem, pose_by_method};

/// The methods compared, by their `roverloc solve pnp --method` names, and the seed-003
/// column each stands for (if any).
const METHODS: [(&str, &str); 10] = [
    ("pld", "the seed's method (PLD criterion, DLT start)"),
    ("pld_ml", "PLD start + ML refinement"),
    ("epnp", "EPnP"),
    ("epnp_ml", "EPnP + Gauss–Newton/LM (the seed's EGN)"),
    ("sqpnp", "SQPnP"),
    ("sqpnp_ml", "SQPnP + ML refinement"),
    ("srpnp", "SRPnP (the seed's SRF)"),
    ("mlpnp", "MLPnP (the seed's ML)"),
    ("dlt", "DLT"),
    ("default", "default estimator (P3P starts + ML refinement)"),
];

/// Arguments of `roverloc bench kitti-pnp`.
#[derive(Args, Debug)]
pub struct BenchKittiPnpArgs {
    /// KITTI odometry folder (image_0/, image_1/, calib.txt, poses.txt).
    #[arg(long, default_value = "../shared/data/vo/kitti_06_f000-050")]
    data: PathBuf,
    /// Corners per frame.
    #[arg(long, default_value_t = 1000)]
    corners: usize,
    /// Disparity search range of the stereo matching (pixels).
    #[arg(long, default_value_t = 128)]
    max_disparity: usize,
    /// Smallest disparity kept (pixels): farther points are left out.
    #[arg(long, default_value_t = 4.0)]
    min_disparity: f64,
    /// Image noise σ (pixels) of the RANSAC threshold and the ML weights.
    #[arg(long, default_value_t = 1.0)]
    sigma_px: f64,
    /// Only the first N frame pairs (0: all).
    #[arg(long, default_value_t = 0)]
    max_pairs: usize,
    /// Print the per-pair rows and the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// `T_world_cam0` per frame from `poses.txt` (empty when the file is absent).
fn read_poses(path: &Path) -> Result<Vec<Se3>> {
    if !path.exists() {
        return Ok(vec![]);
    }
    let traj = read_trajectory(path, TrajectoryFormat::Kitti)?;
    traj.T_world_body
        .iter()
        .zip(&traj.lines)
        .map(|(m, line)| {
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            let t = m.fixed_view::<3, 1>(0, 3).into_owned();
            Se3::from_rt(&r, &t)
                .with_context(|| format!("{}:{line}: not a rotation", path.display()))
        })
        .collect()
}

fn image(seq: &KittiSequence, cam: u32, k: usize) -> Result<GrayF32> {
    Ok(read_gray(seq.image_path(cam, k))?.0)
}

/// Reprojection error (pixels) of `T_cam_world` at each point (infinite behind the camera).
fn reprojection_errors_px<'a>(
    K: &'a Matrix3<f64>,
    T: &'a Se3,
    p: &'a [Vector3<f64>],
    px: &'a [Vector2<f64>],
) -> impl Iterator<Item = f64> + 'a {
    p.iter().zip(px).map(move |(x, u)| {
        let c = K * T.transform_point(x);
        if c.z <= 0.0 {
            return f64::INFINITY;
        }
        (Vector2::new(c.x / c.z, c.y / c.z) - u).norm()
    })
}

/// Mean of [`reprojection_errors_px`].
fn mean_reprojection_px(K: &Matrix3<f64>, T: &Se3, p: &[Vector3<f64>], px: &[Vector2<f64>]) -> f64 {
    reprojection_errors_px(K, T, p, px).sum::<f64>() / p.len().max(1) as f64
}

/// Runs `roverloc bench kitti-pnp`.
///
/// # Errors
/// An unreadable folder, calibration or image (named); bad options.
pub fn run(args: &BenchKittiPnpArgs) -> Result<ExitCode> {
    if !(args.sigma_px > 0.0 && args.sigma_px.is_finite()) {
        bail!("--sigma-px must be a positive number of pixels");
    }
    let t0 = Instant::now();
    let seq = KittiSequence::open(&args.data)?;
    let (K, baseline) = (seq.K, seq.baseline_m);
    let poses = read_poses(&args.data.join("poses.txt"))?;
    let mut frames = seq.frames.clone();
    if args.max_pairs > 0 {
        frames.truncate(args.max_pairs + 1);
    }
    if frames.len() < 2 {
        bail!("{}: fewer than two frames", args.data.display());
    }
    let f = K[(0, 0)];
    let kopts = KltOptions {
        max_fb_error: Some(1.0),
        ..KltOptions::default()
    };
    let copts = CornerOptions {
        max_corners: args.corners,
        ..CornerOptions::default()
    };
    let mut sgm = SgmMatcher::new(SgmOptions {
        max_disparity: args.max_disparity,
        fill_holes: false,
        ..SgmOptions::default()
    });
    let mut rows = Vec::new();
    let mut next_left = image(&seq, 0, frames[0])?;
    for w in frames.windows(2) {
        let (k, k1) = (w[0], w[1]);
        let left = next_left;
        next_left = image(&seq, 0, k1)?;
        let right = image(&seq, 1, k)?;
        let disp = sgm
            .compute(&left, &right)
            .with_context(|| format!("stereo matching of frame {k}"))?;
        let corners = detect_corners(&left, &copts)?;
        let with_depth: Vec<([f64; 2], Vector3<f64>)> = corners
            .iter()
            .filter_map(|c| {
                let (x, y) = (c.x.round(), c.y.round());
                let (w, h) = (disp.disparity.width(), disp.disparity.height());
                if !(x >= 0.0 && y >= 0.0 && x < f64::from(w) && y < f64::from(h)) {
                    return None;
                }
                let d = f64::from(disp.disparity.get(x as u32, y as u32));
                (d.is_finite() && d >= args.min_disparity).then(|| {
                    let z = f * baseline / d;
                    let p = Vector3::new(
                        (c.x - K[(0, 2)]) * z / f,
                        (c.y - K[(1, 2)]) * z / K[(1, 1)],
                        z,
                    );
                    ([c.x, c.y], p)
                })
            })
            .collect();
        let levels = kopts.max_level + 1;
        let (p0, p1) = (
            Pyramid::new(&left, levels, 8),
            Pyramid::new(&next_left, levels, 8),
        );
        let pts: Vec<[f64; 2]> = with_depth.iter().map(|(u, _)| *u).collect();
        let tracked = track(&p0, &p1, &pts, &kopts)?;
        let (p_world, px): (Vec<Vector3<f64>>, Vec<Vector2<f64>>) = with_depth
            .iter()
            .zip(&tracked)
            .filter(|(_, t)| t.is_tracked())
            .map(|((_, p), t)| (*p, Vector2::new(t.point[0], t.point[1])))
            .unzip();
        let gt = (poses.len() > k1).then(|| poses[k1].inverse() * poses[k]);
        let mut row = json!({
            "frame": k, "corners": corners.len(), "with_depth": with_depth.len(),
            "tracked": p_world.len(),
        });
        let ransac = (p_world.len() >= 12)
            .then(|| PnpProblem::from_pixels(&K, p_world.clone(), &px, args.sigma_px, true))
            .transpose()
            .map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?
            .map(|p| pose_by_method("default", &p, true, 4.0));
        let T_ransac = match ransac {
            Some(Ok(T)) => T,
            other => {
                let why = match other {
                    Some(Err(e)) => e,
                    _ => format!("{} tracked points with depth (< 12)", p_world.len()),
                };
                tracing::warn!("frame {k}: skipped: {why}");
                row["error"] = json!(why);
                rows.push(row);
                continue;
            }
        };
        // Inliers of the robust pose: reprojection within 4 σ.
        let inl: Vec<usize> = reprojection_errors_px(&K, &T_ransac, &p_world, &px)
            .enumerate()
            .filter(|&(_, e)| e <= 4.0 * args.sigma_px)
            .map(|(i, _)| i)
            .collect();
        let pw: Vec<Vector3<f64>> = inl.iter().map(|&i| p_world[i]).collect();
        let ux: Vec<Vector2<f64>> = inl.iter().map(|&i| px[i]).collect();
        row["inliers"] = json!(inl.len());
        let problem = PnpProblem::from_pixels(&K, pw.clone(), &ux, args.sigma_px, false)
            .map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        let mut per = serde_json::Map::new();
        for (m, _) in METHODS {
            per.insert(
                m.to_string(),
                match pose_by_method(m, &problem, false, 4.0) {
                    Ok(T) => {
                        let mut v =
                            json!({"reprojection_px": mean_reprojection_px(&K, &T, &pw, &ux)});
                        if let Some(g) = &gt {
                            v["rotation_error_deg"] =
                                json!(rotation_angle_between(&T.r(), &g.r()).to_degrees());
                            v["translation_error_m"] =
                                json!((T.translation - g.translation).norm());
                        }
                        v
                    }
                    Err(e) => json!({"error": e}),
                },
            );
        }
        row["methods"] = Value::Object(per);
        rows.push(row);
    }
    let mut summary = serde_json::Map::new();
    for (m, what) in METHODS {
        let vals = |key: &str| -> Vec<f64> {
            rows.iter()
                .filter_map(|r| r["methods"][m][key].as_f64())
                .collect()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (rep, rot, tr) = (
            vals("reprojection_px"),
            vals("rotation_error_deg"),
            vals("translation_error_m"),
        );
        let failed = rows
            .iter()
            .filter(|r| r["methods"][m]["error"].is_string())
            .count();
        summary.insert(
            m.to_string(),
            json!({
                "what": what,
                "mean_reprojection_px": mean(&rep),
                "mean_rotation_error_deg": (!rot.is_empty()).then(|| mean(&rot)),
                "mean_translation_error_m": (!tr.is_empty()).then(|| mean(&tr)),
                "pairs": rep.len(),
                "failed": failed,
            }),
        );
    }
    let skipped = rows.iter().filter(|r| r["error"].is_string()).count();
    let out = json!({
        "data": args.data.display().to_string(),
        "pairs": rows.len(),
        "skipped": skipped,
        "methods": summary,
        "seconds": t0.elapsed().as_secs_f64(),
    });
    if args.json {
        println!("{}", json!({"summary": out, "pairs": rows}));
    } else {
        println!(
            "{} frame pairs ({} skipped), {}; mean over the pairs:",
            rows.len(),
            skipped,
            args.data.display()
        );
        println!("| method | reprojection px | rotation error ° | translation error m | failed |");
        println!("|---|---|---|---|---|");
        for (m, what) in METHODS {
            let s = &out["methods"][m];
            let g = |k: &str| s[k].as_f64().map_or("–".to_string(), |v| format!("{v:.4}"));
            println!(
                "| {m} ({what}) | {} | {} | {} | {} |",
                g("mean_reprojection_px"),
                g("mean_rotation_error_deg"),
                g("mean_translation_error_m"),
                s["failed"]
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
