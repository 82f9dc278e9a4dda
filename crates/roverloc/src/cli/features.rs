//! `roverloc features`: SIFT (or ORB) keypoints of an image as CSV.
//!
//! ```text
//! roverloc features left.png --out left.features.csv --json
//! roverloc features left.png --max 2000 > left.features.csv
//! roverloc features left.png --detector orb --max 2000 --out left.orb.csv
//! ```
//!
//! With `--detector orb` the same columns hold the ORB keypoint: `scale` is half the patch
//! size in level-0 pixels, `response` the Harris response, `octave` the pyramid level.
//!
//! Columns: `x,y,scale,orientation_deg,response,octave` — level-0 pixels with `(0, 0)` the
//! centre of the top-left pixel, `scale` the keypoint σ in pixels (OpenCV's `size` is 2σ),
//! orientation in degrees from +x towards +y (y down), response the DoG contrast in `[0, 1]`
//! intensity units. Written atomically; without `--out` the CSV goes to stdout.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use roverloc_image::io::read_gray;
use roverloc_image::orb::{OrbFeatures, OrbOptions, orb};
use roverloc_image::sift::{SiftFeatures, SiftOptions, sift};
use serde_json::json;

use super::output::write_atomic;

/// Arguments of `roverloc features`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc features left.png --out left.features.csv --json\n  roverloc features left.png --max 2000 > left.features.csv"
)]
pub struct FeaturesArgs {
    /// The image (PNG, TIFF or JPEG; colour is converted to grey).
    image: PathBuf,
    /// Output CSV; without it the CSV goes to stdout (unless --json).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Detector: `sift` or `orb`.
    #[arg(long, value_enum, default_value = "sift")]
    detector: super::matching::DetectorArg,
    /// Keep at most N keypoints, the strongest (0: all for SIFT, 2000 for ORB).
    #[arg(long, default_value_t = 0)]
    max: usize,
    /// SIFT contrast threshold (OpenCV's 0.04; divided by the 3 layers per octave).
    #[arg(long, default_value_t = 0.04)]
    contrast_threshold: f64,
    /// SIFT edge threshold (ratio of principal curvatures).
    #[arg(long, default_value_t = 10.0)]
    edge_threshold: f64,
    /// Do not upsample the image ×2 before detection (faster, fewer small features).
    #[arg(long)]
    no_upsample: bool,
    /// Print a one-line JSON summary (counts, times) on stdout.
    #[arg(long)]
    json: bool,
}

/// The SIFT options of the shared flags.
pub fn sift_options(max: usize, contrast: f64, edge: f64, no_upsample: bool) -> SiftOptions {
    SiftOptions {
        max_features: max,
        contrast_threshold: contrast,
        edge_threshold: edge,
        upsample: !no_upsample,
        ..SiftOptions::default()
    }
}

/// One CSV row per keypoint: `(x, y, scale, orientation_rad, response, octave)`.
type Row = (f64, f64, f64, f64, f64, i64);

/// The keypoint rows as CSV in the columns of the module docs (orientation in degrees); the
/// response in fixed notation (SIFT's DoG contrast) or, with `scientific`, in exponent notation
/// (ORB's Harris response, often below 1e-4).
fn keypoints_csv(rows: impl Iterator<Item = Row>, scientific: bool) -> String {
    let mut s = String::from("x,y,scale,orientation_deg,response,octave\n");
    for (x, y, scale, orientation, response, octave) in rows {
        let deg = orientation.to_degrees();
        let _ = if scientific {
            writeln!(
                s,
                "{x:.3},{y:.3},{scale:.4},{deg:.3},{response:.6e},{octave}"
            )
        } else {
            writeln!(
                s,
                "{x:.3},{y:.3},{scale:.4},{deg:.3},{response:.6},{octave}"
            )
        };
    }
    s
}

/// SIFT keypoints as CSV (module docs).
pub fn features_csv(f: &SiftFeatures) -> String {
    keypoints_csv(
        f.keypoints.iter().map(|k| {
            (
                k.x,
                k.y,
                k.sigma,
                k.orientation,
                k.response,
                i64::from(k.octave),
            )
        }),
        false,
    )
}

/// ORB keypoints as CSV, in the same columns (module docs: `scale` is half the patch size).
pub fn orb_features_csv(f: &OrbFeatures) -> String {
    keypoints_csv(
        f.keypoints.iter().map(|k| {
            (
                k.x,
                k.y,
                0.5 * k.size,
                k.angle,
                f64::from(k.response),
                k.level as i64,
            )
        }),
        true,
    )
}

/// Runs `roverloc features`.
///
/// # Errors
/// An unreadable image (named), bad options, an unwritable output.
pub fn run(args: &FeaturesArgs) -> Result<ExitCode> {
    let t0 = Instant::now();
    let (img, _) = read_gray(&args.image)?;
    let t_read = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (n, csv) = match args.detector {
        super::matching::DetectorArg::Sift => {
            let opts = sift_options(
                args.max,
                args.contrast_threshold,
                args.edge_threshold,
                args.no_upsample,
            );
            let f = sift(&img, &opts)?;
            (f.len(), features_csv(&f))
        }
        super::matching::DetectorArg::Orb => {
            let opts = OrbOptions {
                max_features: if args.max == 0 {
                    super::matching::ORB_DEFAULT_FEATURES
                } else {
                    args.max
                },
                ..OrbOptions::default()
            };
            let f = orb(&img, &opts)?;
            (f.len(), orb_features_csv(&f))
        }
    };
    let t_sift = t1.elapsed().as_secs_f64();
    match &args.out {
        Some(p) => write_atomic(p, csv.as_bytes())?,
        None if !args.json => out!("{csv}"),
        None => {}
    }
    if n == 0 {
        eprintln!("{}: no features found", args.image.display());
    }
    if args.json {
        outln!(
            "{}",
            json!({
                "image": args.image.display().to_string(),
                "width": img.width(),
                "height": img.height(),
                "detector": format!("{:?}", args.detector).to_lowercase(),
                "features": n,
                "out": args.out.as_ref().map(|p| p.display().to_string()),
                "time_read_s": t_read,
                "time_sift_s": t_sift,
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}
