//! `roverloc match`: SIFT (or ORB) on two images, ratio test and mutual check, and geometric
//! verification (fundamental matrix or homography, LO-RANSAC), writing the verified matches.
//!
//! ```text
//! roverloc match left.png right.png --out matches.csv --draw matches.png --json
//! roverloc match a.png b.png --out m.csv --model homography --threshold-px 2
//! roverloc match a.png b.png --out m.csv --detector orb --max-features 2000
//! ```
//!
//! The CSV starts with `x1,y1,x2,y2` (pixels, `(0, 0)` the centre of the top-left pixel), then
//! `distance,ratio,residual_px` (descriptor distance — L2 for SIFT, Hamming bits for ORB —,
//! Lowe ratio, Sampson distance or transfer error). No verified matches is a result, not a failure: the CSV then has only its header,
//! a message goes to stderr and the exit code is 0. Outputs are written atomically.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::{Args, ValueEnum};
use roverloc_image::GrayF32;
use roverloc_image::io::{read_gray, write_png_rgb8};
use roverloc_image::matching::{Match, MatchOptions, match_descriptors, match_l2};
use roverloc_image::orb::{OrbOptions, orb};
use roverloc_image::sift::sift;
use roverloc_image::verify::{GeometricModel, VerifyOptions, verify_matches};
use serde_json::json;

use super::features::sift_options;
use super::output::write_atomic;

/// Which model verifies the matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ModelArg {
    /// Fundamental matrix (any static scene).
    Fundamental,
    /// Homography (planar scene, pure rotation).
    Homography,
}

/// Feature detector and descriptor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DetectorArg {
    /// SIFT (scale-invariant, float descriptors; the quality choice).
    Sift,
    /// ORB (oriented FAST + rotated BRIEF, binary descriptors; the speed choice).
    Orb,
}

/// ORB's feature budget when `--max-features` is 0.
pub const ORB_DEFAULT_FEATURES: usize = 2000;

/// Arguments of `roverloc match`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc match left.png right.png --out matches.csv --draw matches.png --json\n  roverloc match a.png b.png --out m.csv --model homography --threshold-px 2"
)]
pub struct MatchArgs {
    /// First image.
    left: PathBuf,
    /// Second image.
    right: PathBuf,
    /// Output CSV of the verified matches.
    #[arg(long)]
    out: PathBuf,
    /// Also draw the verified matches side by side into this PNG.
    #[arg(long)]
    draw: Option<PathBuf>,
    /// Lowe's ratio test: keep d1 < ratio · d2.
    #[arg(long, default_value_t = 0.8)]
    ratio: f32,
    /// Skip the mutual (cross) check.
    #[arg(long)]
    no_mutual: bool,
    /// Inlier threshold in pixels (Sampson distance for F, transfer error for H).
    #[arg(long, default_value_t = 1.5)]
    threshold_px: f64,
    /// Geometric model of the verification.
    #[arg(long, value_enum, default_value_t = ModelArg::Fundamental)]
    model: ModelArg,
    /// Detector and descriptor.
    #[arg(long, value_enum, default_value_t = DetectorArg::Sift)]
    detector: DetectorArg,
    /// Keep at most N features per image, the strongest (0: all for SIFT, 2000 for ORB).
    #[arg(long, default_value_t = 0)]
    max_features: usize,
    /// Do not upsample the images ×2 before SIFT detection.
    #[arg(long)]
    no_upsample: bool,
    /// RANSAC seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print a one-line JSON summary (counts, times) on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc match`.
///
/// # Errors
/// An unreadable image (named), bad options, an unwritable output.
pub fn run(args: &MatchArgs) -> Result<ExitCode> {
    if !(args.ratio > 0.0 && args.ratio.is_finite()) {
        anyhow::bail!("--ratio must be a positive number");
    }
    if !(args.threshold_px > 0.0 && args.threshold_px.is_finite()) {
        anyhow::bail!("--threshold-px must be a positive number of pixels");
    }
    let t_total = Instant::now();
    let (img1, _) = read_gray(&args.left)?;
    let (img2, _) = read_gray(&args.right)?;
    let t_read = t_total.elapsed().as_secs_f64();
    let mopts = MatchOptions {
        ratio: args.ratio,
        mutual: !args.no_mutual,
        ..MatchOptions::default()
    };
    let detected = match args.detector {
        DetectorArg::Sift => {
            let sopts = sift_options(args.max_features, 0.04, 10.0, args.no_upsample);
            detect_and_match(
                || sift(&img1, &sopts),
                || sift(&img2, &sopts),
                |f| f.keypoints.iter().map(|k| [k.x, k.y]).collect(),
                |a, b| match_l2(&a.descriptors, &b.descriptors, &mopts),
            )?
        }
        DetectorArg::Orb => {
            let oopts = OrbOptions {
                max_features: if args.max_features == 0 {
                    ORB_DEFAULT_FEATURES
                } else {
                    args.max_features
                },
                ..OrbOptions::default()
            };
            detect_and_match(
                || orb(&img1, &oopts),
                || orb(&img2, &oopts),
                |f| f.keypoints.iter().map(|k| [k.x, k.y]).collect(),
                |a, b| match_descriptors(&a.descriptors, &b.descriptors, &mopts),
            )?
        }
    };
    let Detected {
        n1,
        n2,
        putative,
        t_detect1: t_sift1,
        t_detect2: t_sift2,
        t_match,
    } = detected.0;
    let (pts1, pts2) = detected.1;
    let x1: Vec<[f64; 2]> = putative.iter().map(|m| pts1[m.query]).collect();
    let x2: Vec<[f64; 2]> = putative.iter().map(|m| pts2[m.train]).collect();
    let vopts = VerifyOptions {
        model: match args.model {
            ModelArg::Fundamental => GeometricModel::Fundamental,
            ModelArg::Homography => GeometricModel::Homography,
        },
        threshold_px: args.threshold_px,
        seed: args.seed,
        ..VerifyOptions::default()
    };
    let t = Instant::now();
    let verification = verify_matches(&x1, &x2, &vopts);
    let t_verify = t.elapsed().as_secs_f64();
    let (verified, residuals, note): (Vec<usize>, Vec<f64>, Option<String>) = match &verification {
        Ok(v) => (
            (0..putative.len()).filter(|&i| v.inliers[i]).collect(),
            v.residuals.clone(),
            None,
        ),
        Err(e) => (Vec::new(), Vec::new(), Some(e.to_string())),
    };
    let mut csv = String::from("x1,y1,x2,y2,distance,ratio,residual_px\n");
    for &i in &verified {
        let m = &putative[i];
        let _ = writeln!(
            csv,
            "{:.3},{:.3},{:.3},{:.3},{:.5},{:.4},{:.4}",
            x1[i][0], x1[i][1], x2[i][0], x2[i][1], m.distance, m.ratio, residuals[i]
        );
    }
    write_atomic(&args.out, csv.as_bytes())?;
    if let Some(p) = &args.draw {
        let pairs: Vec<([f64; 2], [f64; 2])> = verified.iter().map(|&i| (x1[i], x2[i])).collect();
        let (w, h, rgb) = draw_matches(&img1, &img2, &pairs);
        write_png_rgb8(p, w, h, &rgb)?;
    }
    if verified.is_empty() {
        eprintln!(
            "no verified matches between {} and {} ({} and {} features, {} putative{})",
            args.left.display(),
            args.right.display(),
            n1,
            n2,
            putative.len(),
            note.as_deref()
                .map(|n| format!("; {n}"))
                .unwrap_or_default()
        );
    }
    if args.json {
        let v = verification.as_ref().ok();
        outln!(
            "{}",
            json!({
                "left": args.left.display().to_string(),
                "right": args.right.display().to_string(),
                "detector": format!("{:?}", args.detector).to_lowercase(),
                "features1": n1,
                "features2": n2,
                "putative": putative.len(),
                "verified": verified.len(),
                "inlier_ratio": if putative.is_empty() { 0.0 } else { verified.len() as f64 / putative.len() as f64 },
                "model": format!("{:?}", args.model).to_lowercase(),
                "matrix": v.map(|v| (0..3).map(|r| (0..3).map(|c| v.model[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>()),
                "ransac_iterations": v.map(|v| v.report.iterations),
                "note": note,
                "time_read_s": t_read,
                "time_sift1_s": t_sift1,
                "time_sift2_s": t_sift2,
                "time_match_s": t_match,
                "time_verify_s": t_verify,
                "time_total_s": t_total.elapsed().as_secs_f64(),
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Counts and times of the detection and matching stage.
struct Detected {
    n1: usize,
    n2: usize,
    putative: Vec<Match>,
    t_detect1: f64,
    t_detect2: f64,
    t_match: f64,
}

/// Positions of the features of both images.
type Positions = (Vec<[f64; 2]>, Vec<[f64; 2]>);

/// Detects features in both images (timed separately), matches them, and returns the counts,
/// the putative matches and the feature positions.
fn detect_and_match<F, E>(
    detect1: impl FnOnce() -> Result<F, E>,
    detect2: impl FnOnce() -> Result<F, E>,
    positions: impl Fn(&F) -> Vec<[f64; 2]>,
    matcher: impl FnOnce(&F, &F) -> Vec<Match>,
) -> Result<(Detected, Positions)>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let t = Instant::now();
    let f1 = detect1()?;
    let t_detect1 = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let f2 = detect2()?;
    let t_detect2 = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let putative = matcher(&f1, &f2);
    let t_match = t.elapsed().as_secs_f64();
    let (p1, p2) = (positions(&f1), positions(&f2));
    Ok((
        Detected {
            n1: p1.len(),
            n2: p2.len(),
            putative,
            t_detect1,
            t_detect2,
            t_match,
        },
        (p1, p2),
    ))
}

/// Side-by-side RGB image of the two grey images (left at x = 0, right at x = w₁), with a
/// line and end marks per match, colours cycling through a small palette.
fn draw_matches(a: &GrayF32, b: &GrayF32, pairs: &[([f64; 2], [f64; 2])]) -> (u32, u32, Vec<u8>) {
    let (w1, h1) = (a.width() as usize, a.height() as usize);
    let (w2, h2) = (b.width() as usize, b.height() as usize);
    let (w, h) = (w1 + w2, h1.max(h2));
    let mut rgb = vec![0u8; 3 * w * h];
    for (img, x0) in [(a, 0usize), (b, w1)] {
        for y in 0..img.height() as usize {
            for (x, v) in img.row(y as u32).iter().enumerate() {
                let g = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
                let o = 3 * (y * w + x0 + x);
                rgb[o..o + 3].copy_from_slice(&[g, g, g]);
            }
        }
    }
    const PALETTE: [[u8; 3]; 6] = [
        [0, 255, 0],
        [255, 64, 64],
        [64, 160, 255],
        [255, 220, 0],
        [255, 0, 255],
        [0, 255, 255],
    ];
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            let o = 3 * (y as usize * w + x as usize);
            rgb[o..o + 3].copy_from_slice(&c);
        }
    };
    for (k, (p, q)) in pairs.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let (xa, ya) = (p[0].round() as i64, p[1].round() as i64);
        let (xb, yb) = ((q[0] + w1 as f64).round() as i64, q[1].round() as i64);
        line(xa, ya, xb, yb, |x, y| put(x, y, c));
        for (x, y) in [(xa, ya), (xb, yb)] {
            for d in -2..=2 {
                put(x + d, y, c);
                put(x, y + d, c);
            }
        }
    }
    (w as u32, h as u32, rgb)
}

/// Bresenham's line from `(x0, y0)` to `(x1, y1)`, both ends included.
fn line(mut x0: i64, mut y0: i64, x1: i64, y1: i64, mut plot: impl FnMut(i64, i64)) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        plot(x0, y0);
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_include_both_ends_and_are_connected() {
        let mut pts = Vec::new();
        line(0, 0, 5, -2, |x, y| pts.push((x, y)));
        assert_eq!(pts.first(), Some(&(0, 0)));
        assert_eq!(pts.last(), Some(&(5, -2)));
        assert_eq!(pts.len(), 6);
        assert!(
            pts.windows(2)
                .all(|p| (p[1].0 - p[0].0).abs() <= 1 && (p[1].1 - p[0].1).abs() <= 1)
        );
    }
}
