//! `roverloc terrain STATION_DIR --out DIR`: the terrain products of one station — dense
//! stereo of every Navcam pair (and the Hazcam pair), points with covariance in the world
//! frame, the DEM with its σ, the orthoimage, a hillshade and the coloured point cloud.
//!
//! ```text
//! roverloc sim --out sim-data
//! roverloc terrain sim-data/stations/000 --out terrain-000 --method kriging --json
//! ```
//!
//! The station is block-adjusted first (seed 002's proposed method, as `roverloc adjust`)
//! unless `--telemetry` asks for the mast-chain poses; it is placed in the world at the
//! telemetered `T_world_rover` (`--truth-pose`: at the data set's true pose, for
//! evaluation). Writes into DIR, all computed before the first file is written and each
//! file atomically: `dem.tif` and `dem_sigma.tif` (float32 GeoTIFF, NaN no-data, local NED
//! frame in the citation; `docs/FORMATS.md`), `dom.tif` (grey 0–1, float32) and `dom.png`,
//! `hillshade.png`, `points.ply` (binary, world NED, grey as RGB) and `terrain.json`. With
//! truth in the data set (`truth/dem.toml`), the DEM is compared with the true terrain per
//! range band — at the post spacing the data set was written with (`roverloc sim
//! --dem-stride`); `roverloc bench terrain` evaluates against the full-resolution surface.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use roverloc_data::{find_dataset_root, load_station_dir};
use roverloc_nav::pipeline::process_station;
use roverloc_nav::terrain::{
    BandError, DEFAULT_BANDS, StationTerrain, TerrainOptions, station_terrain, terrain_errors,
};
use roverloc_terrain::gridding::{GridMethod, GridOptions};
use roverloc_terrain::hillshade::{MapImage, hillshade};
use roverloc_terrain::io::geotiff::encode_band;
use serde_json::{Value, json};

use super::output::write_atomic;
use super::station::{PipelineArgs, pose_json};

/// Gridding method on the command line and in `mission.toml` (`[terrain] method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodArg {
    /// Inverse-variance weighted mean.
    WeightedMean,
    /// Median.
    Median,
    /// Ordinary kriging with a fitted variogram.
    Kriging,
}

impl MethodArg {
    /// The library's method.
    pub fn method(self) -> GridMethod {
        match self {
            Self::WeightedMean => GridMethod::WeightedMean,
            Self::Median => GridMethod::Median,
            Self::Kriging => GridMethod::Kriging,
        }
    }
}

/// Arguments of `roverloc terrain`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc terrain sim-data/stations/000 --out terrain-000\n  roverloc terrain sim-data/stations/001 --out t1 --method kriging --cell-m 0.02 --json"
)]
pub struct TerrainArgs {
    /// Station folder (station.toml and its images; the rig beside it or in the data set).
    station: PathBuf,
    /// Rig file (TOML); default: rig.toml beside station.toml or the data set's.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "roverloc-terrain")]
    out: PathBuf,
    /// Gridding method.
    #[arg(long, value_enum, default_value = "weighted-mean")]
    method: MethodArg,
    /// DEM cell size, metres.
    #[arg(long, default_value_t = 0.02)]
    cell_m: f64,
    /// Half-width of the DEM square around the rover, metres.
    #[arg(long, default_value_t = 10.0)]
    half_size_m: f64,
    /// Fill holes surrounded by data within this many cells (0: none).
    #[arg(long, default_value_t = 0)]
    fill_radius_cells: usize,
    /// Use the telemetry (mast-chain) camera poses instead of block-adjusting the station.
    #[arg(long)]
    telemetry: bool,
    /// Match the Hazcam pair too (off by default: its short baseline and weak near-field
    /// texture make its points far worse than the Navcams'; see roverloc_nav::terrain).
    #[arg(long)]
    hazcam: bool,
    /// Place the station at the data set's true rover pose (simulated data; evaluation).
    #[arg(long)]
    truth_pose: bool,
    /// Use only these pairs (comma-separated: navcam-0, navcam-1, …, hazcam).
    #[arg(long, value_delimiter = ',')]
    pairs: Option<Vec<String>>,
    /// Search every row over the whole disparity range (no half-resolution row limits).
    #[arg(long)]
    full_range: bool,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// The per-band errors as JSON (millimetres).
pub fn bands_json(bands: &[BandError]) -> Value {
    let f = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    Value::Array(
        bands
            .iter()
            .map(|b| {
                json!({
                    "from_m": b.from_m, "to_m": b.to_m, "cells": b.cells,
                    "cells_in_band": b.cells_in_band,
                    "mae_mm": f(b.mae_m * 1e3), "rms_mm": f(b.rms_m * 1e3),
                    "bias_mm": f(b.bias_m * 1e3), "within_2sigma": f(b.within_2sigma),
                    "rms_err_over_sigma": f(b.rms_z),
                })
            })
            .collect(),
    )
}

/// The summary of a station's terrain (without errors).
pub fn terrain_json(t: &StationTerrain, method: GridMethod) -> Value {
    let g = t.dem.georef();
    json!({
        "station": t.station,
        "method": method.key(),
        "poses": if t.adjusted_poses { "block-adjusted (proposed)" } else { "telemetry" },
        "T_world_rover": pose_json(&t.T_world_rover),
        "grid": {
            "rows": t.dem.rows(), "cols": t.dem.cols(), "cell_m": g.cell,
            "north_edge_m": g.north_edge, "west_edge_m": g.west_edge,
            "frame": "world NED of the landing site; rows southwards, columns eastwards; elevation up (h = -z)",
        },
        "points": t.point_count,
        "gridding": t.grid,
        "pairs": t.pairs,
        "timings_s": t.timings,
        "warnings": t.warnings,
    })
}

/// Grey 0–1 raster → 8-bit grey PNG bytes (NaN black).
pub fn grey_png(width: usize, height: usize, v: &[f32]) -> Result<Vec<u8>> {
    let rgb = v
        .iter()
        .flat_map(|g| {
            let b = if g.is_nan() {
                0
            } else {
                (g.clamp(0.0, 1.0) * 255.0).round() as u8
            };
            [b, b, b]
        })
        .collect();
    MapImage { width, height, rgb }
        .to_png()
        .map_err(anyhow::Error::msg)
}

/// Binary little-endian PLY of the points (world NED, grey as RGB).
pub fn points_ply(t: &StationTerrain) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment roverloc station {} terrain points, world NED of the landing site (x north, y east, z down), metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        t.station,
        t.points.len()
    )
    .into_bytes();
    out.reserve(t.points.len() * 15);
    for p in &t.points {
        for v in p.p_world.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&[p.grey; 3]);
    }
    out
}

/// All product files of a station, as `(name, bytes)`.
///
/// # Errors
/// Encoder failures.
pub fn product_files(t: &StationTerrain) -> Result<Vec<(&'static str, Vec<u8>)>> {
    let dem = &t.dem;
    let sigma = dem.sigma().context("the DEM has no σ band")?;
    let shade = hillshade(dem, 135f64.to_radians(), 30f64.to_radians())
        .to_png()
        .map_err(anyhow::Error::msg)?;
    Ok(vec![
        ("dem.tif", encode_band(dem, dem.elevation())?),
        ("dem_sigma.tif", encode_band(dem, sigma)?),
        ("dom.tif", encode_band(dem, &t.dom)?),
        ("dom.png", grey_png(dem.cols(), dem.rows(), &t.dom)?),
        ("hillshade.png", shade),
        ("points.ply", points_ply(t)),
    ])
}

/// The truth DEM of a data set (`truth/dem.toml` + `dem.f32`, `crates/roverloc-sim/FORMAT.md`):
/// posts and a bilinear sampler.
pub struct TruthDem {
    rows: usize,
    cols: usize,
    origin: [f64; 2],
    /// Post spacing, metres.
    pub resolution: f64,
    h: Vec<f32>,
}

impl TruthDem {
    /// Reads `ROOT/truth/dem.toml` and its `dem.f32`; `None` when absent.
    ///
    /// # Errors
    /// Present but unreadable or inconsistent files.
    pub fn read(root: &Path) -> Result<Option<Self>> {
        let meta = root.join("truth").join("dem.toml");
        if !meta.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&meta)
            .with_context(|| format!("cannot read {}", meta.display()))?;
        let v: toml::Table =
            toml::from_str(&text).with_context(|| format!("{}: invalid TOML", meta.display()))?;
        let int = |k: &str| {
            v.get(k)
                .and_then(|x| x.as_integer())
                .filter(|x| *x >= 2)
                .map(|x| x as usize)
                .with_context(|| format!("{}: `{k}` missing or < 2", meta.display()))
        };
        let (rows, cols) = (int("rows")?, int("cols")?);
        let resolution = v
            .get("resolution_m")
            .and_then(|x| x.as_float())
            .filter(|x| *x > 0.0)
            .with_context(|| format!("{}: `resolution_m` missing or ≤ 0", meta.display()))?;
        let o = v
            .get("origin_m")
            .and_then(|x| x.as_array())
            .filter(|a| a.len() == 2)
            .with_context(|| format!("{}: `origin_m` must be [x, y]", meta.display()))?;
        let num = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
        let origin = [
            num(&o[0]).context("origin_m[0]")?,
            num(&o[1]).context("origin_m[1]")?,
        ];
        let data = root.join("truth").join("dem.f32");
        let bytes =
            std::fs::read(&data).with_context(|| format!("cannot read {}", data.display()))?;
        if bytes.len() != 4 * rows * cols {
            bail!(
                "{}: {} bytes, {rows} × {cols} float32 need {}",
                data.display(),
                bytes.len(),
                4 * rows * cols
            );
        }
        let h = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok(Some(Self {
            rows,
            cols,
            origin,
            resolution,
            h,
        }))
    }

    /// Elevation (bilinear between posts), `None` outside.
    pub fn height(&self, x: f64, y: f64) -> Option<f64> {
        let gi = (x - self.origin[0]) / self.resolution;
        let gj = (y - self.origin[1]) / self.resolution;
        if !(gi >= 0.0 && gj >= 0.0 && gi <= (self.rows - 1) as f64 && gj <= (self.cols - 1) as f64)
        {
            return None;
        }
        let (i, j) = (
            (gi.floor() as usize).min(self.rows - 2),
            (gj.floor() as usize).min(self.cols - 2),
        );
        let (u, v) = (gi - i as f64, gj - j as f64);
        let p = |a: usize, b: usize| f64::from(self.h[a * self.cols + b]);
        Some(
            (1.0 - u) * (1.0 - v) * p(i, j)
                + (1.0 - u) * v * p(i, j + 1)
                + u * (1.0 - v) * p(i + 1, j)
                + u * v * p(i + 1, j + 1),
        )
    }
}

/// Runs `roverloc terrain`.
///
/// # Errors
/// Bad station, rig or options; unreadable images; no terrain points; write failures.
pub fn run(args: &TerrainArgs) -> Result<ExitCode> {
    let t0 = Instant::now();
    let input = load_station_dir(&args.station, args.rig.as_deref())?;
    let method = args.method.method();
    let popts = args.pipeline.options()?;
    let adjustment = if args.telemetry {
        None
    } else {
        let opts = popts.clone();
        Some(
            process_station(&input.station, &input.rig, &opts)
                .with_context(|| format!("block adjustment of {}", args.station.display()))?,
        )
    };
    let t_adjust = t0.elapsed().as_secs_f64();
    let T_world_rover = if args.truth_pose {
        Some(
            input
                .truth
                .as_ref()
                .context("--truth-pose: the data set has no truth for this station")?
                .T_world_rover,
        )
    } else {
        None
    };
    let mut opts = TerrainOptions {
        cell_m: args.cell_m,
        half_size_m: args.half_size_m,
        max_range_m: args.half_size_m,
        include_hazcam: args.hazcam
            || args
                .pairs
                .as_ref()
                .is_some_and(|p| p.iter().any(|n| n == "hazcam")),
        T_world_rover,
        keep_points: true,
        only_pairs: args.pairs.clone(),
        adjust: popts.adjust.clone(),
        grid: GridOptions {
            method,
            fill_radius_cells: args.fill_radius_cells,
            ..GridOptions::default()
        },
        ..TerrainOptions::default()
    };
    opts.sgm.coarse_row_limits = !args.full_range;
    let t = station_terrain(
        &input.station,
        &input.rig,
        adjustment.as_ref().map(|r| &r.adjustment),
        &opts,
    )
    .with_context(|| format!("terrain of {}", args.station.display()))?;
    let mut summary = terrain_json(&t, method);
    summary["timings_s"]["adjustment"] = json!(t_adjust);
    let root = find_dataset_root(&args.station);
    let truth = match &root {
        Some(r) => TruthDem::read(r)?,
        None => None,
    };
    let rover_xy = [t.T_world_rover.translation.x, t.T_world_rover.translation.y];
    summary["errors"] = match &truth {
        Some(td) => {
            let mut bands = DEFAULT_BANDS.to_vec();
            bands.push((2.0, 6.0));
            let e = terrain_errors(&t.dem, &|x, y| td.height(x, y), rover_xy, &bands);
            json!({
                "truth": format!("truth/dem.f32 of the data set, posts {:.3} m apart (bilinear)", td.resolution),
                "bands": bands_json(&e),
            })
        }
        None => Value::Null,
    };
    let mut files = product_files(&t)?;
    let names: Vec<&str> = files.iter().map(|f| f.0).collect();
    summary["files"] = json!(names);
    summary["timings_s"]["total"] = json!(t0.elapsed().as_secs_f64());
    files.push((
        "terrain.json",
        (serde_json::to_string_pretty(&summary)? + "\n").into_bytes(),
    ));
    for (name, bytes) in &files {
        write_atomic(&args.out.join(name), bytes)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&summary)?);
    } else {
        outln!(
            "station {}: {} points from {} pairs → {} × {} DEM at {} m ({} method, {} poses), {} holes",
            t.station,
            t.point_count,
            t.pairs.iter().filter(|p| p.skipped.is_none()).count(),
            t.dem.rows(),
            t.dem.cols(),
            args.cell_m,
            method.key(),
            if t.adjusted_poses {
                "block-adjusted"
            } else {
                "telemetry"
            },
            t.grid.holes
        );
        if let Some(b) = summary["errors"]["bands"].as_array() {
            outln!(
                "errors against {}:",
                summary["errors"]["truth"].as_str().unwrap_or("")
            );
            for e in b {
                outln!(
                    "  {:>4}–{:<4} m  MAE {:>7.2} mm  RMS {:>7.2} mm  cells {:>8}  |err|<2σ {:.2}",
                    e["from_m"],
                    e["to_m"],
                    e["mae_mm"].as_f64().unwrap_or(f64::NAN),
                    e["rms_mm"].as_f64().unwrap_or(f64::NAN),
                    e["cells"],
                    e["within_2sigma"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
        for w in &t.warnings {
            outln!("warning: {w}");
        }
        outln!("wrote {}", args.out.display());
    }
    Ok(ExitCode::SUCCESS)
}
