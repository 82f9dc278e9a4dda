//! `roverloc bench predict`: accuracy of the attitude prediction against the simulator's
//! true settled attitude, and the speed of the full site search.
//!
//! ```text
//! roverloc bench predict --seeds 1,2,3 --poses 200 --json          # accuracy
//! roverloc bench predict --speed --size 1000 --repeats 5 --json    # search speed
//! ```
//!
//! Accuracy: for each seed, the simulator generates a lunar terrain (`roverloc-sim`, 12 m
//! square at 1 cm posts, default craters, rocks and roughness). Truth is the simulator's
//! rocker-bogie settling on that true terrain (`roverloc_sim::rover::rocker_bogie_settle`).
//! The DEM for prediction stands in for a stereo DEM (the one from roverloc's dense stereo
//! does not exist yet): 2 cm cells over 11.2 m × 11.2 m, each the true surface at the cell
//! centre plus noise shaped like stereo error from a Navcam station at the DEM centre. The
//! stereo range error `σ_R = R²·σd/(B·f)` (σd = 0.25 px, B = 0.27 m, f = 1180.6 px) lies
//! along the line of sight, which dips `H/R` below the horizontal (Navcam height H = 1.45 m),
//! so the elevation error is `σ(R) = √(σ0² + (σ_R·H/R)²) = √(σ0² + (R·H·σd/(B·f))²)` with a
//! floor σ0 = 1 mm (3.5 mm at 3 m, 5 mm at 4.5 m); white noise smoothed by a 3 × 3 box (the
//! correlation of a matching window) and rescaled to σ(R); the σ raster is that σ(R). Poses:
//! random positions at 1.5–4.5 m from the station, random headings; both models of
//! `roverloc-terrain` predict on the DEM (and, to separate model from DEM error, on the
//! noise-free DEM). Reported: mean and RMS of δγp, δγr (predicted − true) and of their
//! absolute values, degrees, and the RMS of δ/σ (σ calibration).
//!
//! Speed: a `size × size` DEM at 2 cm sampled from a simulator terrain; `search` with the
//! four-wheel model over the yaw window 161°–169° at 1° (9 headings) and 0°–359° (360), and the
//! ranking; median wall time of `repeats` runs on all cores (rayon), and the median CPU time
//! (all threads) — on a shared machine the CPU time over the core count is the wall time the
//! search would take with the cores to itself.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use roverloc_geom::rover::RoverModel;
use roverloc_sim::rover::Suspension;
use roverloc_sim::scene::TerrainConfig;
use roverloc_sim::terrain::{HeightField, Terrain};
use roverloc_terrain::dem::{Dem, Georef};
use roverloc_terrain::io::geotiff::{encode_band, encode_dem};
use roverloc_terrain::settle::clearance::default_half_window;
use roverloc_terrain::settle::{RoverGeometry, SuspensionOptions};
use roverloc_terrain::sites::Limits;
use roverloc_terrain::sites::rank::{RankOptions, rank};
use roverloc_terrain::sites::search::{SearchOptions, search};
use serde_json::{Value, json};

use super::attitude_eval::{
    AttitudeModel, AttitudeStats, PoseSampling, Predictor, compare_attitude,
};
use super::output::write_atomic;

/// Arguments of `roverloc bench predict`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc bench predict --seeds 1,2,3 --poses 200 --json\n  roverloc bench predict --speed --size 1000 --repeats 5 --json"
)]
pub struct BenchPredictArgs {
    /// Terrain seeds (comma-separated).
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// Random poses per seed.
    #[arg(long, default_value_t = 200)]
    poses: usize,
    /// Stereo disparity noise σd, pixels (0: noise-free DEM).
    #[arg(long, default_value_t = 0.25)]
    disparity_sigma_px: f64,
    /// Accuracy: contact-patch smoothing scale of the rocker-bogie wheel support, metres
    /// (`SuspensionOptions::contact_smoothing_m`; 0: the max of raw bilinear samples).
    #[arg(long, default_value_t = 0.0)]
    contact_smoothing_m: f64,
    /// Measure the search speed instead of the accuracy.
    #[arg(long)]
    speed: bool,
    /// Speed: DEM side, cells (2 cm).
    #[arg(long, default_value_t = 1000)]
    size: usize,
    /// Speed: runs per configuration (the median is reported).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Accuracy: also write the first seed's noisy DEM as this GeoTIFF (and its σ raster
    /// beside it as `<stem>.sigma.tif`), for `roverloc predict`.
    #[arg(long, value_name = "DEM.tif")]
    write_dem: Option<std::path::PathBuf>,
    /// Write the report (JSON) here too.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

const CELL: f64 = 0.02;

fn sim_terrain(seed: u64, size_m: f64) -> Result<Terrain> {
    let cfg = TerrainConfig {
        size_m,
        resolution_m: 0.01,
        ..TerrainConfig::default()
    };
    Terrain::generate(&cfg, seed).context("simulator terrain")
}

/// The stand-in stereo DEM (module doc): `n × n` cells of 2 cm centred on the origin.
fn noisy_dem(terrain: &Terrain, n: usize, sigma_d: f64, seed: u64) -> Result<(Dem, Dem)> {
    let half = 0.5 * n as f64 * CELL;
    let g = Georef {
        north_edge: half,
        west_edge: -half,
        cell: CELL,
    };
    let truth = Dem::from_fn(n, n, g, |x, y| terrain.height(x, y))?;
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_d3e0);
    let white: Vec<f64> = (0..n * n)
        .map(|_| StandardNormal.sample(&mut rng))
        .collect();
    let (b, f, s0, mast_h) = (0.27, 1180.6, 0.001, 1.45);
    let mut e = truth.elevation().to_vec();
    let mut sig = vec![0f32; n * n];
    for r in 0..n {
        for c in 0..n {
            let mut acc = 0.0;
            let mut k = 0.0;
            for i in r.saturating_sub(1)..=(r + 1).min(n - 1) {
                for j in c.saturating_sub(1)..=(c + 1).min(n - 1) {
                    acc += white[i * n + j];
                    k += 1.0;
                }
            }
            let (x, y) = truth.cell_centre(r, c);
            let range = x.hypot(y).max(1.0);
            let s = if sigma_d > 0.0 {
                (s0 * s0 + (range * mast_h * sigma_d / (b * f)).powi(2)).sqrt()
            } else {
                0.0
            };
            // A k-box mean of unit normals has σ 1/√k.
            e[r * n + c] += (acc / k * k.sqrt() * s) as f32;
            sig[r * n + c] = s as f32;
        }
    }
    let noisy = Dem::new(n, n, g, e)?.with_sigma(sig)?;
    Ok((noisy, truth))
}

/// Runs `roverloc bench predict`.
///
/// # Errors
/// Simulator or search failures, an unwritable report.
pub fn run(args: &BenchPredictArgs) -> Result<ExitCode> {
    let report = if args.speed {
        speed(args)?
    } else {
        accuracy(args)?
    };
    if let Some(p) = &args.out {
        write_atomic(p, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    if args.json {
        outln!("{report}");
    } else {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(ExitCode::SUCCESS)
}

fn accuracy(args: &BenchPredictArgs) -> Result<Value> {
    let rover = RoverModel::yutu2_like();
    let susp = Suspension::for_rover(&rover).context("simulator suspension")?;
    let chassis = SuspensionOptions {
        contact_smoothing_m: args.contact_smoothing_m,
        ..SuspensionOptions::default()
    };
    let geom = RoverGeometry::from_model(&rover, &chassis)
        .context("--contact-smoothing-m must be finite and ≥ 0")?;
    let hw = default_half_window(CELL);
    let names = [
        "four_wheel",
        "rocker_bogie",
        "four_wheel_noise_free",
        "rocker_bogie_noise_free",
    ];
    let mut stats: Vec<AttitudeStats> = (0..4).map(|_| AttitudeStats::default()).collect();
    let mut per_seed = Vec::new();
    let t0 = Instant::now();
    for &seed in &args.seeds {
        let terrain = sim_terrain(seed, 12.0)?;
        let (dem, clean) = noisy_dem(&terrain, 560, args.disparity_sigma_px, seed)?;
        if let (Some(p), true) = (&args.write_dem, seed == args.seeds[0]) {
            write_atomic(p, &encode_dem(&dem)?)?;
            let sp = p.with_extension("sigma.tif");
            write_atomic(&sp, &encode_band(&dem, dem.sigma().unwrap_or(&[]))?)?;
        }
        let preds = [
            Predictor {
                dem: &dem,
                model: AttitudeModel::FourWheel,
            },
            Predictor {
                dem: &dem,
                model: AttitudeModel::RockerBogie,
            },
            Predictor {
                dem: &clean,
                model: AttitudeModel::FourWheel,
            },
            Predictor {
                dem: &clean,
                model: AttitudeModel::RockerBogie,
            },
        ];
        let sampling = PoseSampling {
            centre: [0.0, 0.0],
            range_m: [1.5, 4.5],
            sector: None,
            poses: args.poses,
            seed,
        };
        let seed_stats = compare_attitude(&terrain, &susp, &geom, hw, &preds, &sampling);
        let mut o = serde_json::Map::new();
        o.insert("seed".into(), json!(seed));
        for (k, s) in seed_stats.into_iter().enumerate() {
            o.insert(names[k].into(), s.json());
            stats[k].extend(&s);
        }
        per_seed.push(Value::Object(o));
    }
    let mut total = serde_json::Map::new();
    for (k, s) in stats.iter().enumerate() {
        total.insert(names[k].into(), s.json());
    }
    Ok(json!({
        "bench": "predict-accuracy",
        "truth": "roverloc-sim rocker_bogie_settle on the true terrain (12 m, 1 cm posts)",
        "dem": {
            "cell_m": CELL, "size_cells": 560,
            "noise": "stereo-like: sigma(R) = sqrt(0.001^2 + (R * 1.45 m * sd/(0.27 m * 1180.6 px))^2), 3x3-correlated",
            "disparity_sigma_px": args.disparity_sigma_px,
        },
        "contact_smoothing_m": args.contact_smoothing_m,
        "poses_per_seed": args.poses, "range_m": [1.5, 4.5],
        "seeds": args.seeds,
        "all": Value::Object(total),
        "per_seed": per_seed,
        "time_s": t0.elapsed().as_secs_f64(),
    }))
}

/// CPU time (user + system, all threads) of this process, seconds (Linux `/proc`; 1/100 s).
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let u: f64 = f.get(11)?.parse().ok()?;
    let s: f64 = f.get(12)?.parse().ok()?;
    Some((u + s) / 100.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn speed(args: &BenchPredictArgs) -> Result<Value> {
    let rover = RoverModel::yutu2_like();
    let geom = RoverGeometry::from_model(&rover, &SuspensionOptions::default())?;
    let side_m = args.size as f64 * CELL + 0.5;
    let terrain = sim_terrain(1, side_m)?;
    let (dem, _) = noisy_dem(&terrain, args.size, 0.0, 1)?;
    let mut runs = Vec::new();
    for (name, lim) in [
        ("yaw 161-169 at 1 deg", Limits::default()),
        (
            "yaw 0-359 at 1 deg",
            Limits {
                yaw_deg: [0.0, 359.0],
                ..Limits::default()
            },
        ),
    ] {
        let limits = lim.validate()?;
        let mut times = Vec::new();
        let mut rank_times = Vec::new();
        let mut last = None;
        let mut cpu = Vec::new();
        for _ in 0..args.repeats.max(1) {
            let t = Instant::now();
            let c0 = process_cpu_s();
            let res = search(&dem, &geom, &limits, &SearchOptions::default())?;
            times.push(t.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (c0, process_cpu_s()) {
                cpu.push(b - a);
            }
            let t = Instant::now();
            let ranking = rank(
                &dem,
                &geom,
                &limits,
                &res,
                (0.0, 0.0, 0.0),
                &RankOptions::default(),
            )?;
            rank_times.push(t.elapsed().as_secs_f64());
            last = Some((
                res.feasible_cells(),
                res.feasible_poses(),
                ranking.sites.len(),
            ));
        }
        let (fc, fp, ns) = last.expect("at least one run");
        runs.push(json!({
            "config": name, "headings": limits.headings.len(),
            "poses": (dem.rows() * dem.cols() * limits.headings.len()) as u64,
            "search_median_s": median(times.clone()), "search_s": times,
            "search_cpu_median_s": if cpu.is_empty() { Value::Null } else { json!(median(cpu)) },
            "rank_median_s": median(rank_times.clone()),
            "feasible_cells": fc, "feasible_poses": fp, "sites": ns,
        }));
    }
    Ok(json!({
        "bench": "predict-speed",
        "dem": { "rows": dem.rows(), "cols": dem.cols(), "cell_m": CELL, "source": "roverloc-sim terrain seed 1, noise-free" },
        "model": "four-wheel",
        "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "runs": runs,
    }))
}
