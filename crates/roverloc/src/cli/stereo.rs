//! `roverloc stereo`: dense disparity of a rectified pair by semi-global matching.
//!
//! ```text
//! roverloc stereo left.png right.png --max-disp 64 --out disp.pfm --json
//! roverloc stereo left.png right.png --max-disp 128 --out disp.png --sigma sigma.pfm --no-fill
//! ```
//!
//! The output format follows the extension: `.pfm` (float32, `inf` = no estimate, the
//! stereo benchmark's preferred format) or `.png` (16-bit, value = round(256 · d), 0 = no
//! estimate; a valid disparity below 1/512 px is written as 1 so it stays valid). The
//! disparity is `d = x_left − x_right` in pixels of the given images, for the left image.
//! `--sigma` writes the per-pixel standard deviation (PFM, `inf` where not measured),
//! `--status` an 8-bit PNG of [`PixelStatus`] codes, `--ply` the measured pixels (not the
//! filled ones) as a binary PLY point cloud with per-point covariance, given the rectified
//! camera (`--camera FX,CX,CY`) and baseline. All outputs are written atomically.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_geom::triangulation::stereo_precision::NormalCaseStereo;
use roverloc_image::disparity_points::disparity_points;
use roverloc_image::io::{read_gray, write_png_u8, write_png_u16};
use roverloc_image::pfm::write_pfm;
use roverloc_image::sgm::{DisparityMap, PixelStatus, SgmOptions, sgm};
use roverloc_image::{GrayF32, Image};
use serde_json::json;

use super::output::write_atomic;

/// Matcher options shared by `roverloc stereo` and `roverloc bench stereo`.
#[derive(Args, Debug, Clone)]
pub struct SgmArgs {
    /// Penalty of a 1-px disparity step (census cost units).
    #[arg(long, default_value_t = SgmOptions::default().p1)]
    pub p1: u16,
    /// Penalty of a larger disparity jump (before adaptation to the intensity step).
    #[arg(long, default_value_t = SgmOptions::default().p2)]
    pub p2: u16,
    /// Intensity step (grey levels) that halves P2; 0 = constant P2.
    #[arg(long, default_value_t = SgmOptions::default().p2_gamma)]
    pub p2_gamma: f32,
    /// Uniqueness margin of the winner (fraction).
    #[arg(long, default_value_t = SgmOptions::default().uniqueness)]
    pub uniqueness: f32,
    /// Largest left–right disagreement in pixels (negative: no check).
    #[arg(long, default_value_t = SgmOptions::default().lr_max_diff, allow_hyphen_values = true)]
    pub lr_max_diff: f32,
    /// Largest speckle removed (pixels; 0: none).
    #[arg(long, default_value_t = SgmOptions::default().speckle_size)]
    pub speckle_size: usize,
    /// Skip the 3 × 3 median.
    #[arg(long)]
    pub no_median: bool,
    /// Leave the holes (occlusions, mismatches) empty instead of filling them.
    #[arg(long)]
    pub no_fill: bool,
    /// Search each row only up to the largest disparity a half-resolution pass finds
    /// around it (faster where the depth varies with the row, as on terrain).
    #[arg(long)]
    pub coarse_row_limits: bool,
    /// Search each pixel only in a window of disparities around what a half-resolution
    /// pass finds near it (tSGM; faster where the range is large).
    #[arg(long)]
    pub coarse_windows: bool,
}

impl SgmArgs {
    /// The matcher options for `max_disp` disparities.
    pub fn options(&self, max_disp: usize) -> SgmOptions {
        SgmOptions {
            max_disparity: max_disp,
            p1: self.p1,
            p2: self.p2,
            p2_gamma: self.p2_gamma,
            uniqueness: self.uniqueness,
            lr_max_diff: self.lr_max_diff,
            speckle_size: self.speckle_size,
            median: !self.no_median,
            fill_holes: !self.no_fill,
            coarse_row_limits: self.coarse_row_limits,
            coarse_windows: self.coarse_windows,
            ..SgmOptions::default()
        }
    }
}

/// Arguments of `roverloc stereo`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc stereo left.png right.png --max-disp 64 --out disp.pfm --json\n  roverloc stereo left.png right.png --max-disp 128 --out disp.png --sigma sigma.pfm --no-fill"
)]
pub struct StereoArgs {
    /// Rectified left (reference) image.
    left: PathBuf,
    /// Rectified right image.
    right: PathBuf,
    /// Number of disparities searched: d in [0, N).
    #[arg(long)]
    max_disp: usize,
    /// Output disparity map: .pfm (float32) or .png (16-bit, value = 256·d, 0 = none).
    #[arg(long)]
    out: PathBuf,
    /// Also write the disparity standard deviation (pixels) as PFM.
    #[arg(long)]
    sigma: Option<PathBuf>,
    /// Also write the per-pixel status as an 8-bit PNG (0 valid, 1 ambiguous, 2 occluded,
    /// 3 speckle, 4 filled).
    #[arg(long)]
    status: Option<PathBuf>,
    /// Also write the measured pixels as a binary PLY point cloud (rectified left camera
    /// frame, metres; grey colour; covariance cxx cxy cxz cyy cyz czz). Needs --camera and
    /// --baseline.
    #[arg(long, requires_all = ["camera", "baseline"])]
    ply: Option<PathBuf>,
    /// Rectified pinhole of the pair as FX,CX,CY (pixels), for --ply.
    #[arg(long, value_delimiter = ',')]
    camera: Option<Vec<f64>>,
    /// Baseline of the rectified pair (metres), for --ply.
    #[arg(long)]
    baseline: Option<f64>,
    /// Standard deviation of the row (rectification error) for the point covariances, pixels.
    #[arg(long, default_value_t = 0.3)]
    sigma_row_px: f64,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[command(flatten)]
    sgm: SgmArgs,
    /// Print a one-line JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// Output format of a disparity map, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DispFormat {
    /// Float PFM.
    Pfm,
    /// 16-bit PNG, ×256.
    Png16,
}

/// The disparity format for `path`.
///
/// # Errors
/// An extension other than `.pfm` or `.png`.
pub fn disp_format(path: &Path) -> Result<DispFormat> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("pfm") => Ok(DispFormat::Pfm),
        Some("png") => Ok(DispFormat::Png16),
        _ => bail!(
            "{}: the output must end in .pfm or .png (16-bit, 256 × disparity)",
            path.display()
        ),
    }
}

/// Writes a disparity map (non-finite = no estimate) in `format`, atomically.
///
/// # Errors
/// An unwritable file.
pub fn write_disparity(path: &Path, disp: &GrayF32, format: DispFormat) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create directory {}", dir.display()))?;
    }
    match format {
        DispFormat::Pfm => {
            let out = disp.map(|v| if v.is_finite() { v } else { f32::INFINITY });
            write_pfm(path, &out)?;
        }
        DispFormat::Png16 => {
            let out = disp.map(|v| {
                if v.is_finite() && v >= 0.0 {
                    (256.0 * v).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            });
            write_png_u16(path, &out)?;
        }
    }
    Ok(())
}

/// Runs `f` in a rayon pool of `threads` workers (0: the global pool).
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    if threads == 0 {
        return Ok(f());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the thread pool")?;
    Ok(pool.install(f))
}

fn count(map: &DisparityMap, s: PixelStatus) -> usize {
    map.status.data().iter().filter(|&&v| v == s).count()
}

/// Runs `roverloc stereo`.
///
/// # Errors
/// Unreadable or mismatched images, bad options, an unwritable output.
pub fn run(args: &StereoArgs) -> Result<ExitCode> {
    let format = disp_format(&args.out)?;
    if let Some(c) = &args.camera
        && c.len() != 3
    {
        bail!("--camera needs FX,CX,CY (3 numbers), got {}", c.len());
    }
    let t0 = Instant::now();
    let (left, _) = read_gray(&args.left)?;
    let (right, _) = read_gray(&args.right)?;
    let t_read = t0.elapsed().as_secs_f64();
    let opts = args.sgm.options(args.max_disp);
    let t = Instant::now();
    let map = with_threads(args.threads, || sgm(&left, &right, &opts))?.with_context(|| {
        format!(
            "matching {} with {}",
            args.left.display(),
            args.right.display()
        )
    })?;
    let t_match = t.elapsed().as_secs_f64();
    write_disparity(&args.out, &map.disparity, format)?;
    if let Some(p) = &args.sigma {
        write_disparity(p, &map.sigma, DispFormat::Pfm)?;
    }
    if let Some(p) = &args.status {
        let img: Image<u8> = map.status.map(|s| s as u8);
        write_png_u8(p, &img)?;
    }
    let n_points = match (&args.ply, &args.camera, args.baseline) {
        (Some(p), Some(cam), Some(b)) => {
            Some(write_ply(p, &map, &left, cam, b, args.sigma_row_px)?)
        }
        _ => None,
    };
    let (w, h) = left.size();
    tracing::info!(t_match, density = map.density(), "stereo done");
    if args.json {
        let n = (w as usize * h as usize) as f64;
        let frac = |s| count(&map, s) as f64 / n;
        outln!(
            "{}",
            json!({
                "left": args.left, "right": args.right, "out": args.out,
                "width": w, "height": h, "max_disp": args.max_disp,
                "density": map.density(),
                "valid": frac(PixelStatus::Valid),
                "filled": frac(PixelStatus::Filled),
                "occluded": frac(PixelStatus::Occluded),
                "ambiguous": frac(PixelStatus::Ambiguous),
                "speckle": frac(PixelStatus::Speckle),
                "ply_points": n_points,
                "time_s": {"read": t_read, "match": t_match, "total": t0.elapsed().as_secs_f64()},
            })
        );
    } else {
        outln!(
            "{} × {}, {} disparities: density {:.1} % ({:.1} % filled), {:.3} s → {}",
            w,
            h,
            args.max_disp,
            100.0 * map.density(),
            100.0 * count(&map, PixelStatus::Filled) as f64 / (w as f64 * h as f64),
            t_match,
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the measured pixels of `map` as a binary little-endian PLY (atomically); returns
/// the number of points.
fn write_ply(
    path: &Path,
    map: &DisparityMap,
    left: &GrayF32,
    camera: &[f64],
    baseline_m: f64,
    sigma_row_px: f64,
) -> Result<usize> {
    let rig = NormalCaseStereo::new(baseline_m, camera[0])
        .with_context(|| format!("--camera {camera:?} --baseline {baseline_m}"))?;
    let pts = disparity_points(map, &rig, [camera[1], camera[2]], sigma_row_px, 0.5)
        .context("disparity to points")?;
    let mut buf = format!(
        "ply\nformat binary_little_endian 1.0\ncomment roverloc stereo: rectified left camera frame (x right, y down, z forward), metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty float cxx\nproperty float cxy\nproperty float cxz\nproperty float cyy\nproperty float cyz\nproperty float czz\nend_header\n",
        pts.len()
    )
    .into_bytes();
    for p in &pts {
        for v in p.p_cam.iter() {
            buf.extend_from_slice(&(*v as f32).to_le_bytes());
        }
        let g = (left.get(p.pixel[0], p.pixel[1]).clamp(0.0, 1.0) * 255.0).round() as u8;
        buf.extend_from_slice(&[g, g, g]);
        let c = &p.cov_cam;
        for (i, j) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)] {
            buf.extend_from_slice(&(c[(i, j)] as f32).to_le_bytes());
        }
    }
    write_atomic(path, &buf)?;
    Ok(pts.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_image::synthetic::Texture;

    #[test]
    fn formats_and_ply() {
        assert_eq!(disp_format(Path::new("a.PFM")).unwrap(), DispFormat::Pfm);
        assert_eq!(disp_format(Path::new("a.png")).unwrap(), DispFormat::Png16);
        assert!(disp_format(Path::new("a.tif")).is_err());
        let t = Texture::new(2);
        let l = t.render(64, 40);
        let r = t.render_warped(64, 40, |x, y| (x + 6.0, y));
        let opts = SgmOptions {
            max_disparity: 16,
            ..SgmOptions::default()
        };
        let map = sgm(&l, &r, &opts).unwrap();
        let dir = std::env::temp_dir().join(format!("roverloc-stereo-{}", std::process::id()));
        let p = dir.join("c.ply");
        let n = write_ply(&p, &map, &l, &[100.0, 31.5, 19.5], 0.2, 0.3).unwrap();
        assert!(n > 64 * 40 / 2, "{n}");
        let bytes = std::fs::read(&p).unwrap();
        let text = String::from_utf8_lossy(&bytes[..400]);
        assert!(text.contains(&format!("element vertex {n}")));
        let header = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        assert_eq!(bytes.len() - header, n * (12 + 3 + 24));
        // Median z of the points: B f / d = 0.2 · 100 / 6.
        let mut z: Vec<f32> = bytes[header..]
            .chunks_exact(39)
            .map(|r| f32::from_le_bytes(r[8..12].try_into().unwrap()))
            .collect();
        z.sort_by(f32::total_cmp);
        assert!(
            (z[z.len() / 2] - 20.0 / 6.0).abs() < 0.05,
            "{}",
            z[z.len() / 2]
        );
        write_disparity(&dir.join("d.png"), &map.disparity, DispFormat::Png16).unwrap();
        write_disparity(&dir.join("d.pfm"), &map.disparity, DispFormat::Pfm).unwrap();
        let back = roverloc_image::pfm::read_pfm(dir.join("d.pfm")).unwrap();
        assert!(
            back.data()
                .iter()
                .zip(map.disparity.data())
                .all(|(a, b)| a == b || (!a.is_finite() && !b.is_finite()))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
