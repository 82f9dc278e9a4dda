//! `roverloc predict`: rover attitude from a DEM, and the sleep-site search.
//!
//! ```text
//! roverloc predict --dem DEM.tif --query POSES.csv --out ATTITUDE.csv [--model four-wheel|rocker-bogie]
//! roverloc predict --dem DEM.tif --rover rig.toml --limits limits.toml --from X,Y,YAW --out DIR [--json]
//! ```
//!
//! Query form: for each `x,y,yaw_deg` row of POSES.csv (world NED metres, yaw clockwise from
//! north in degrees; a header line naming the columns), the predicted attitude with the
//! chosen model: `x,y,yaw_deg,pitch_deg,roll_deg,clearance_m,sigma_pitch_deg,sigma_roll_deg,
//! rocker_left_deg,rocker_right_deg,bogie_left_deg,bogie_right_deg,status` (σ needs
//! `--sigma`, the suspension angles the rocker-bogie model; `status` is `ok` or why the pose
//! cannot be predicted, with NaN values).
//!
//! Search form: every DEM cell × heading of the yaw window (`--limits`, default seed 002's),
//! ranked from the current pose `--from X,Y,YAW_DEG`; writes into DIR: `sites.json` (the
//! ranked sites with attitude, margins, σ, rocker-bogie check and path), GeoTIFF rasters on
//! the DEM grid (`feasible_headings.tif`, `best_yaw_deg.tif`, `pitch_deg.tif`,
//! `roll_deg.tif`, `clearance_m.tif`, `slope_deg.tif`, `roughness_m.tif`, `path_cost_m.tif`;
//! NaN where not applicable) and `map.png` (hillshade; feasible cells green, sites red with
//! their heading, paths yellow, start blue). DEM conventions: `docs/FORMATS.md`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use roverloc_terrain::dem::Dem;
use roverloc_terrain::hillshade::hillshade;
use roverloc_terrain::io::geotiff::{encode_band, read_dem};
use roverloc_terrain::settle::clearance::default_half_window;
use roverloc_terrain::settle::four_wheel::predict_four_wheel;
use roverloc_terrain::settle::rocker_bogie::predict_rocker_bogie;
use roverloc_terrain::settle::{Prediction, RoverGeometry, SettleError, SuspensionOptions};
use roverloc_terrain::sites::Limits;
use roverloc_terrain::sites::rank::{RankOptions, rank};
use roverloc_terrain::sites::search::{CellStatus, Model, SearchOptions, search};
use serde_json::json;

use super::output::write_atomic;
use super::rig::load_rig;

/// Settling model (command line and `mission.toml`'s `[predict] model`).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelArg {
    /// Seed 002's four corner wheels (eq. 16).
    FourWheel,
    /// Six-wheel rocker-bogie settling.
    RockerBogie,
}

/// Arguments of `roverloc predict`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc predict --dem dem.tif --query poses.csv --out attitude.csv --model rocker-bogie\n  roverloc predict --dem dem.tif --limits limits.toml --from 0.5,-1.2,30 --out sites/ --json\n\nlimits.toml (all optional, defaults = seed 002): yaw_deg = [161, 169], yaw_step_deg = 1,\npitch_deg = [-4, 14], roll_deg = [-2, 1.5], min_clearance_m = 0.1, max_slope_deg = 15,\nmax_roughness_m = 0.05, min_wing_sun_angle_deg = 15, wing_normal_rover = [0, -1, 0],\nsun_azimuth_deg, sun_elevation_deg (without a sun the wing condition is off)."
)]
pub struct PredictArgs {
    /// DEM (float32 GeoTIFF, elevations up; docs/FORMATS.md).
    #[arg(long, value_name = "DEM.tif")]
    dem: PathBuf,
    /// Optional σ raster of the DEM (GeoTIFF on the same grid, metres).
    #[arg(long, value_name = "SIGMA.tif")]
    sigma: Option<PathBuf>,
    /// Poses to predict: CSV with columns x,y,yaw_deg.
    #[arg(long, value_name = "POSES.csv", conflicts_with_all = ["from", "limits"], required_unless_present = "from")]
    query: Option<PathBuf>,
    /// Current pose `X,Y,YAW_DEG` for the site search (path costs start here).
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    from: Option<String>,
    /// Site limits (TOML; see below).
    #[arg(long, value_name = "limits.toml")]
    limits: Option<PathBuf>,
    /// Rig file (TOML, `roverloc rig`); default the built-in rover.
    #[arg(long, value_name = "rig.toml", default_value = "builtin")]
    rover: PathBuf,
    /// Query: the model; search: the model of the full search (rocker-bogie is ~1000× slower).
    #[arg(long, value_enum, default_value = "four-wheel")]
    model: ModelArg,
    /// Search: number of ranked sites.
    #[arg(long, default_value_t = 5)]
    top_k: usize,
    /// Search: re-check the ranked sites with the rocker-bogie model (six-wheel rovers).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    verify_rocker_bogie: bool,
    /// Output: ATTITUDE.csv (query) or a directory (search).
    #[arg(long)]
    out: PathBuf,
    /// Print a one-line JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc predict`.
///
/// # Errors
/// Unreadable DEM, rig, limits or CSV files (naming file, line and field), bad limits, a
/// rover that does not fit the DEM, unwritable outputs.
pub fn run(args: &PredictArgs) -> Result<ExitCode> {
    let t0 = Instant::now();
    let dem = read_dem(&args.dem, args.sigma.as_deref())
        .with_context(|| format!("cannot read the DEM {}", args.dem.display()))?;
    let rover = load_rig(&args.rover)?;
    let geom = RoverGeometry::from_model(&rover, &SuspensionOptions::default())
        .with_context(|| format!("{}: rover geometry", args.rover.display()))?;
    tracing::info!(
        rows = dem.rows(),
        cols = dem.cols(),
        cell = dem.cell(),
        "DEM read"
    );
    match (&args.query, &args.from) {
        (Some(q), _) => run_query(args, &dem, &geom, q, t0),
        (None, Some(from)) => run_search(args, &dem, &geom, from, t0),
        (None, None) => bail!("give --query POSES.csv or --from X,Y,YAW"),
    }
}

/// Reads `x,y,yaw_deg` rows (header line naming the columns, any order).
fn read_poses(path: &Path) -> Result<Vec<(usize, [f64; 3])>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the poses CSV", path.display()))?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((hl, header)) = lines.next() else {
        bail!(
            "{}: empty CSV, expected a header `x,y,yaw_deg`",
            path.display()
        );
    };
    let names: Vec<String> = header
        .split(',')
        .map(|s| s.trim().trim_matches('"').to_ascii_lowercase())
        .collect();
    let cols = ["x", "y", "yaw_deg"];
    let mut idx = [0usize; 3];
    for (k, c) in cols.iter().enumerate() {
        idx[k] = names.iter().position(|n| n == c).with_context(|| {
            format!(
                "{}:{hl}: header has no column `{c}` (expected x,y,yaw_deg, found `{header}`)",
                path.display()
            )
        })?;
    }
    let mut out = Vec::new();
    for (ln, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut v = [0.0; 3];
        for k in 0..3 {
            let s = f.get(idx[k]).with_context(|| {
                format!("{}:{ln}: column `{}` missing", path.display(), cols[k])
            })?;
            v[k] = s
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .with_context(|| {
                    format!(
                        "{}:{ln}: column `{}`: `{s}` is not a finite number",
                        path.display(),
                        cols[k]
                    )
                })?;
        }
        out.push((ln, v));
    }
    Ok(out)
}

fn predict(
    model: ModelArg,
    dem: &Dem,
    geom: &RoverGeometry,
    x: f64,
    y: f64,
    yaw: f64,
) -> Result<Prediction, SettleError> {
    let hw = default_half_window(dem.cell());
    match model {
        ModelArg::FourWheel => predict_four_wheel(dem, geom, x, y, yaw, hw),
        ModelArg::RockerBogie => predict_rocker_bogie(dem, geom, x, y, yaw, hw),
    }
}

fn deg(v: Option<f64>) -> String {
    v.map_or("nan".into(), |r| format!("{:.6}", r.to_degrees()))
}

fn run_query(
    args: &PredictArgs,
    dem: &Dem,
    geom: &RoverGeometry,
    query: &Path,
    t0: Instant,
) -> Result<ExitCode> {
    let poses = read_poses(query)?;
    let mut csv = String::from(
        "x,y,yaw_deg,pitch_deg,roll_deg,clearance_m,sigma_pitch_deg,sigma_roll_deg,rocker_left_deg,rocker_right_deg,bogie_left_deg,bogie_right_deg,status\n",
    );
    let mut ok = 0;
    for (ln, [x, y, yaw_deg]) in &poses {
        let line = match predict(args.model, dem, geom, *x, *y, yaw_deg.to_radians()) {
            Ok(p) => {
                ok += 1;
                format!(
                    "{x},{y},{yaw_deg},{},{},{:.6},{},{},{},{},{},{},ok",
                    deg(Some(p.pitch)),
                    deg(Some(p.roll)),
                    p.clearance_m,
                    deg(p.sigma_pitch),
                    deg(p.sigma_roll),
                    deg(p.rocker.map(|r| r[0])),
                    deg(p.rocker.map(|r| r[1])),
                    deg(p.bogie.map(|r| r[0])),
                    deg(p.bogie.map(|r| r[1])),
                )
            }
            Err(e) => {
                tracing::warn!("{}:{ln}: {e}", query.display());
                format!("{x},{y},{yaw_deg},nan,nan,nan,nan,nan,nan,nan,nan,nan,{e}")
            }
        };
        csv.push_str(&line);
        csv.push('\n');
    }
    write_atomic(&args.out, csv.as_bytes())?;
    let model = match args.model {
        ModelArg::FourWheel => "four-wheel",
        ModelArg::RockerBogie => "rocker-bogie",
    };
    if args.json {
        outln!(
            "{}",
            json!({
                "mode": "query", "model": model, "poses": poses.len(), "predicted": ok,
                "failed": poses.len() - ok, "output": args.out.display().to_string(),
                "time_s": t0.elapsed().as_secs_f64(),
            })
        );
    } else {
        outln!(
            "{} poses, {ok} predicted ({model}); wrote {}",
            poses.len(),
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_from(s: &str) -> Result<(f64, f64, f64)> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 3 && v.iter().all(|x| x.is_finite()))
        .with_context(|| format!("--from `{s}`: expected X,Y,YAW_DEG (three finite numbers)"))?;
    Ok((v[0], v[1], v[2].to_radians()))
}

/// Where [`load_limits`] takes the limits from, for the outputs.
pub fn limits_source(path: Option<&Path>) -> String {
    path.map_or("default limits".into(), |p| p.display().to_string())
}

pub fn load_limits(path: Option<&Path>) -> Result<Limits> {
    let Some(p) = path else {
        return Ok(Limits::default());
    };
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("cannot read limits file {}", p.display()))?;
    toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start].lines().count().max(1))
            .unwrap_or(0);
        anyhow::anyhow!(
            "{}:{line}: {}",
            p.display(),
            e.message().trim_end().replace('\n', " ")
        )
    })
}

/// What the site search needs besides the DEM and the rover.
#[derive(Debug, Clone)]
pub struct SiteSearchRequest {
    /// The limits as configured (reported back in `sites.json`).
    pub limits: Limits,
    /// Where they came from, for error messages.
    pub limits_source: String,
    /// Current pose `(x, y, yaw)`, world metres and radians.
    pub start: (f64, f64, f64),
    /// Model of the full search.
    pub model: ModelArg,
    /// Ranked sites wanted.
    pub top_k: usize,
    /// Re-check the ranked sites with the rocker-bogie model.
    pub verify_rocker_bogie: bool,
}

/// What [`site_search`] found, and the files to write.
pub struct SiteSearchOutput {
    /// `(name, bytes)` of the output files: the rasters, `map.png`, `sites.json`.
    pub files: Vec<(&'static str, Vec<u8>)>,
    /// The `sites.json` object.
    pub summary: serde_json::Value,
    /// The ranking (sites with attitude, margins and paths).
    pub ranking: roverloc_terrain::sites::rank::Ranking,
}

/// The search form of `roverloc predict` as a function (also the mission's `predict`
/// stage): full search, ranking, and the bytes of the rasters, `map.png` and `sites.json`
/// (module doc) for the folder `dir` (named in `sites.json`); nothing is written.
///
/// # Errors
/// Bad limits, a rover that does not fit the DEM, encoder failures.
pub fn site_search(
    dem: &Dem,
    geom: &RoverGeometry,
    req: &SiteSearchRequest,
    dir: &Path,
) -> Result<SiteSearchOutput> {
    let t0 = Instant::now();
    let start = req.start;
    let limits_cfg = req.limits.clone();
    let limits = limits_cfg
        .validate()
        .with_context(|| req.limits_source.clone())?;
    let opts = SearchOptions {
        model: match req.model {
            ModelArg::FourWheel => Model::FourWheel,
            ModelArg::RockerBogie => Model::RockerBogie,
        },
        ..Default::default()
    };
    let t_search = Instant::now();
    let res = search(dem, geom, &limits, &opts).context("site search")?;
    let search_s = t_search.elapsed().as_secs_f64();
    let rank_opts = RankOptions {
        k: req.top_k,
        verify_rocker_bogie: req.verify_rocker_bogie,
        path: roverloc_terrain::sites::path::PathOptions {
            max_slope: limits.max_slope,
            max_roughness: limits.max_roughness,
            ..Default::default()
        },
        ..Default::default()
    };
    let t_rank = Instant::now();
    let ranking = rank(dem, geom, &limits, &res, start, &rank_opts).context("ranking")?;
    let rank_s = t_rank.elapsed().as_secs_f64();

    // Rasters.
    let n = dem.rows() * dem.cols();
    let mut feas = vec![f32::NAN; n];
    let (mut yaw, mut pitch, mut roll, mut clr) = (
        vec![f32::NAN; n],
        vec![f32::NAN; n],
        vec![f32::NAN; n],
        vec![f32::NAN; n],
    );
    for i in 0..n {
        if res.status[i] != CellStatus::Masked {
            feas[i] = res.feasible_headings[i] as f32;
        }
        if let Some(b) = res.best[i] {
            yaw[i] = res.headings[b.heading as usize].to_degrees() as f32;
            pitch[i] = b.tan_pitch.atan().to_degrees() as f32;
            roll[i] = b.tan_roll.atan().to_degrees() as f32;
            clr[i] = b.clearance as f32;
        }
    }
    let slope: Vec<f32> = res.plane.slope.iter().map(|s| s.to_degrees()).collect();
    let cost: Vec<f32> = (0..n)
        .map(|i| {
            let c = ranking.cost.cost_at(i / dem.cols(), i % dem.cols());
            if c.is_finite() { c as f32 } else { f32::NAN }
        })
        .collect();
    let mut files = vec![];
    for (name, band) in [
        ("feasible_headings.tif", &feas),
        ("best_yaw_deg.tif", &yaw),
        ("pitch_deg.tif", &pitch),
        ("roll_deg.tif", &roll),
        ("clearance_m.tif", &clr),
        ("slope_deg.tif", &slope),
        ("roughness_m.tif", &res.plane.roughness),
        ("path_cost_m.tif", &cost),
    ] {
        files.push((name, encode_band(dem, band)?));
    }

    // Map.
    let mut map = hillshade(dem, 135f64.to_radians(), 30f64.to_radians());
    for i in 0..n {
        if res.status[i] == CellStatus::Feasible {
            map.blend(
                (i / dem.cols()) as isize,
                (i % dem.cols()) as isize,
                [40, 200, 60],
                0.45,
            );
        }
    }
    let cell = dem.cell();
    let px = |x: f64, y: f64| {
        let (gr, gc) = dem.grid_coords(x, y);
        [gr, gc]
    };
    let rad = (0.03 / cell).max(1.0);
    for s in &ranking.sites {
        for w in s.path.windows(2) {
            map.line(
                px(w[0][0], w[0][1]),
                px(w[1][0], w[1][1]),
                rad * 0.5,
                [250, 220, 40],
            );
        }
    }
    for s in &ranking.sites {
        let a = px(s.x, s.y);
        let b = px(s.x + 0.5 * s.yaw.cos(), s.y + 0.5 * s.yaw.sin());
        map.line(a, b, rad * 0.5, [230, 40, 40]);
        map.disc(a[0], a[1], rad * 2.0, [230, 40, 40]);
    }
    let s0 = px(start.0, start.1);
    map.disc(s0[0], s0[1], rad * 2.0, [40, 90, 240]);
    let png = map.to_png().map_err(anyhow::Error::msg)?;
    files.push(("map.png", png));

    let deg = |r: f64| r.to_degrees();
    let sites: Vec<_> = ranking
        .sites
        .iter()
        .map(|s| {
            json!({
                "rank": s.rank, "x": s.x, "y": s.y, "cell": [s.cell.0, s.cell.1],
                "yaw_deg": deg(s.yaw), "pitch_deg": deg(s.pitch), "roll_deg": deg(s.roll),
                "clearance_m": s.clearance_m, "margin_deg": deg(s.margin),
                "sigma_pitch_deg": s.sigma_pitch.map(deg), "sigma_roll_deg": s.sigma_roll.map(deg),
                "wing_sun_angle_deg": if s.wing_angle.is_nan() { None } else { Some(deg(s.wing_angle)) },
                "feasible_headings": s.feasible_headings,
                "path_cost_m": s.path_cost_m, "distance_m": s.distance_m, "score": s.score,
                "rocker_bogie": s.rocker_bogie.as_ref().map(|p| json!({
                    "pitch_deg": deg(p.pitch), "roll_deg": deg(p.roll), "clearance_m": p.clearance_m,
                    "rocker_deg": p.rocker.map(|r| [deg(r[0]), deg(r[1])]),
                    "bogie_deg": p.bogie.map(|r| [deg(r[0]), deg(r[1])]),
                    "sigma_pitch_deg": p.sigma_pitch.map(deg), "sigma_roll_deg": p.sigma_roll.map(deg),
                })),
                "path": s.path,
            })
        })
        .collect();
    let count = |st: CellStatus| res.status.iter().filter(|s| **s == st).count();
    let summary = json!({
        "mode": "search",
        "dem": { "rows": dem.rows(), "cols": dem.cols(), "cell_m": cell, "holes": dem.holes() },
        "model": opts.model,
        "headings": res.headings.len(),
        "limits": limits_cfg,
        "from": { "x": start.0, "y": start.1, "yaw_deg": deg(start.2) },
        "cells": {
            "feasible": count(CellStatus::Feasible), "no_heading": count(CellStatus::NoHeading),
            "too_steep": count(CellStatus::TooSteep), "too_rough": count(CellStatus::TooRough),
            "masked": count(CellStatus::Masked),
        },
        "feasible_poses": res.feasible_poses(),
        "candidates": ranking.candidates,
        "unreachable": ranking.unreachable,
        "rejected_by_rocker_bogie": ranking.rejected_by_rocker_bogie,
        "sites": sites,
        "search_s": search_s,
        "rank_s": rank_s,
        "time_s": t0.elapsed().as_secs_f64(),
        "output": dir.display().to_string(),
    });
    files.push((
        "sites.json",
        (serde_json::to_string_pretty(&summary)? + "\n").into_bytes(),
    ));
    Ok(SiteSearchOutput {
        files,
        summary,
        ranking,
    })
}

fn run_search(
    args: &PredictArgs,
    dem: &Dem,
    geom: &RoverGeometry,
    from: &str,
    t0: Instant,
) -> Result<ExitCode> {
    let req = SiteSearchRequest {
        limits: load_limits(args.limits.as_deref())?,
        limits_source: limits_source(args.limits.as_deref()),
        start: parse_from(from)?,
        model: args.model,
        top_k: args.top_k,
        verify_rocker_bogie: args.verify_rocker_bogie,
    };
    let dir = &args.out;
    let SiteSearchOutput {
        files,
        mut summary,
        ranking,
        ..
    } = site_search(dem, geom, &req, dir)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (name, bytes) in &files {
        write_atomic(&dir.join(name), bytes)?;
    }
    summary["time_s"] = json!(t0.elapsed().as_secs_f64());
    let deg = |r: f64| r.to_degrees();
    let feasible_cells = summary["cells"]["feasible"].as_u64().unwrap_or(0);
    let search_s = summary["search_s"].as_f64().unwrap_or(f64::NAN);
    if args.json {
        let mut short = summary.clone();
        short["sites"] = json!(ranking.sites.len());
        outln!("{short}");
    } else {
        outln!(
            "{} × {} cells × {} headings: {feasible_cells} feasible cells ({} poses) in {search_s:.3} s",
            dem.rows(),
            dem.cols(),
            summary["headings"],
            summary["feasible_poses"]
        );
        for s in &ranking.sites {
            outln!(
                "#{} x {:.3} y {:.3} yaw {:.1}° pitch {:.2}° roll {:.2}° clearance {:.3} m margin {:.2}° path {:.2} m",
                s.rank,
                s.x,
                s.y,
                deg(s.yaw),
                deg(s.pitch),
                deg(s.roll),
                s.clearance_m,
                deg(s.margin),
                s.path_cost_m
            );
        }
        outln!("wrote {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
