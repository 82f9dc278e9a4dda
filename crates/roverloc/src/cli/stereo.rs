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
//! `--status` an 8-bit PNG of [`PixelStatus`] codes. All outputs are written atomically.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_image::io::{read_gray, write_png_u8, write_png_u16};
use roverloc_image::pfm::write_pfm;
use roverloc_image::sgm::{DisparityMap, PixelStatus, SgmOptions, sgm};
use roverloc_image::{GrayF32, Image};
use serde_json::json;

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
