//! `roverloc bench terrain`: station DEMs of a simulated traverse against the true terrain —
//! issue 8's per-band table (1–2, 2–4, 4–6, 6–10 m and the 2–6 m target band) for every
//! gridding method, with timings.
//!
//! ```text
//! roverloc bench terrain --seed 1 --stations 2 --image-px 512 --out target/bench/terrain --json
//! ```
//!
//! The traverse is the demo's (`small_scene`, `small_rig`), rendered into `OUT/dataset` and
//! read back through `roverloc-data`. Every station is block-adjusted
//! (`roverloc_nav::pipeline::process_station`, proposed method) and its terrain built
//! (`roverloc_nav::terrain`) from the adjusted camera poses, placed at the **true**
//! `T_world_rover` so that the error measures the stereo reconstruction and the camera
//! poses in the rover frame, not the rover's localization. The truth is the simulator's
//! terrain in memory — the exact surface the renderer intersected (bilinear between 2-cm
//! posts) — sampled at every DEM cell centre, not the decimated `truth/dem.f32`. Rows:
//! `weighted-mean`, `median`, `kriging` (adjusted poses), `kriging-same-cells` (kriging
//! scored only on the cells the weighted mean measured, since kriging also fills holes) and
//! `weighted-mean-telemetry` (the mast-chain poses, to show what the block adjustment buys).
//! Bands pool the cells of all stations.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_data::Dataset;
use roverloc_nav::pipeline::process_station;
use roverloc_nav::terrain::{
    BandError, DEFAULT_BANDS, TerrainOptions, station_cloud, terrain_errors, terrain_from_cloud,
};
use roverloc_sim::dataset::{DatasetOptions, write_dataset};
use roverloc_sim::simulation::Simulation;
use roverloc_sim::terrain::HeightField;
use roverloc_terrain::dem::Dem;
use roverloc_terrain::gridding::{GridMethod, GridOptions};
use serde_json::{Value, json};

use super::output::write_atomic;
use super::station::{PipelineArgs, small_rig, small_scene};
use super::terrain::bands_json;

/// Arguments of `roverloc bench terrain`.
#[derive(Args, Debug)]
pub struct BenchTerrainArgs {
    /// Output folder (the data set and results.json).
    #[arg(long, default_value = "target/bench/terrain")]
    out: PathBuf,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stations.
    #[arg(long, default_value_t = 2)]
    stations: usize,
    /// Distance between stations, metres.
    #[arg(long, default_value_t = 3.0)]
    spacing_m: f64,
    /// Mast yaws of the Navcam pairs, degrees.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "-40,-20,0,20,40"
    )]
    yaw_deg: Vec<f64>,
    /// Image size, pixels.
    #[arg(long, default_value_t = 512)]
    image_px: u32,
    /// DEM cell size, metres.
    #[arg(long, default_value_t = 0.02)]
    cell_m: f64,
    /// Match the Hazcam pair too (off by default, see `roverloc terrain --help`).
    #[arg(long)]
    hazcam: bool,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the results as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Pooled band sums: n, Σ|e|, Σe², Σe, n(|e|<2σ), Σ(e/σ)².
#[derive(Clone, Default)]
struct Pool {
    s: Vec<[f64; 6]>,
    cells_in_band: Vec<usize>,
}

impl Pool {
    fn add(&mut self, e: &[BandError]) {
        if self.s.is_empty() {
            self.s = vec![[0.0; 6]; e.len()];
            self.cells_in_band = vec![0; e.len()];
        }
        for (k, b) in e.iter().enumerate() {
            if b.cells == 0 {
                self.cells_in_band[k] += b.cells_in_band;
                continue;
            }
            let n = b.cells as f64;
            let a = &mut self.s[k];
            a[0] += n;
            a[1] += n * b.mae_m;
            a[2] += n * b.rms_m * b.rms_m;
            a[3] += n * b.bias_m;
            a[4] += n * b.within_2sigma;
            a[5] += n * b.rms_z * b.rms_z;
            self.cells_in_band[k] += b.cells_in_band;
        }
    }

    fn bands(&self, bands: &[(f64, f64)]) -> Vec<BandError> {
        bands
            .iter()
            .enumerate()
            .map(|(k, &(lo, hi))| {
                let a = self.s.get(k).copied().unwrap_or([0.0; 6]);
                let n = a[0];
                let d = |v: f64| if n > 0.0 { v / n } else { f64::NAN };
                BandError {
                    from_m: lo,
                    to_m: hi,
                    cells: n as usize,
                    cells_in_band: self.cells_in_band.get(k).copied().unwrap_or(0),
                    mae_m: d(a[1]),
                    rms_m: d(a[2]).sqrt(),
                    bias_m: d(a[3]),
                    within_2sigma: d(a[4]),
                    rms_z: d(a[5]).sqrt(),
                }
            })
            .collect()
    }
}

/// Runs `roverloc bench terrain`.
///
/// # Errors
/// Bad options, simulation or pipeline failures.
pub fn run(args: &BenchTerrainArgs) -> Result<ExitCode> {
    if args.stations == 0 {
        bail!("--stations must be at least 1");
    }
    if !(128..=2048).contains(&args.image_px) {
        bail!("--image-px must be in [128, 2048] (got {})", args.image_px);
    }
    let t0 = Instant::now();
    let scene = small_scene(
        args.seed,
        args.stations.max(2),
        args.spacing_m,
        &args.yaw_deg,
    );
    scene.validate("bench scene")?;
    let sim = Simulation::new(&scene, small_rig(args.image_px)?).context("simulation")?;
    let root = args.out.join("dataset");
    write_dataset(
        &sim,
        &root,
        &DatasetOptions {
            overwrite: true,
            dem_stride: 8,
        },
        &mut |_| {},
    )
    .with_context(|| format!("writing {}", root.display()))?;
    let t_sim = t0.elapsed().as_secs_f64();
    let ds = Dataset::open(&root)?;
    let opts = args.pipeline.options()?;
    let mut bands = DEFAULT_BANDS.to_vec();
    bands.push((2.0, 6.0));
    let variants: [(&str, GridMethod, bool); 4] = [
        ("weighted-mean", GridMethod::WeightedMean, true),
        ("median", GridMethod::Median, true),
        ("kriging", GridMethod::Kriging, true),
        ("weighted-mean-telemetry", GridMethod::WeightedMean, false),
    ];
    let mut pools = vec![Pool::default(); variants.len()];
    // Kriging on exactly the cells the weighted mean measured (kriging also fills holes).
    let mut pool_same = Pool::default();
    let mut per_station = vec![];
    let truth = |x: f64, y: f64| sim.terrain.height(x, y);
    for k in 0..args.stations {
        let st = ds.station(k)?;
        let tr = ds
            .truth_of(st.index)
            .context("the bench data set has no truth")?;
        let ta = Instant::now();
        let r = process_station(&st, &ds.rig, &opts)
            .with_context(|| format!("station {}", st.index))?;
        let t_adjust = ta.elapsed().as_secs_f64();
        let topts = TerrainOptions {
            cell_m: args.cell_m,
            include_hazcam: args.hazcam,
            T_world_rover: Some(tr.T_world_rover),
            adjust: opts.adjust.clone(),
            ..TerrainOptions::default()
        };
        let cloud_adj = station_cloud(&st, &ds.rig, Some(&r.adjustment), &topts)?;
        let cloud_tel = station_cloud(&st, &ds.rig, None, &topts)?;
        let rover_xy = [
            tr.T_world_rover.translation.x,
            tr.T_world_rover.translation.y,
        ];
        let mut rows = vec![];
        let mut measured: Option<Vec<bool>> = None;
        for (v, &(name, method, adjusted)) in variants.iter().enumerate() {
            let cloud = if adjusted { &cloud_adj } else { &cloud_tel };
            let t = terrain_from_cloud(
                cloud,
                &GridOptions {
                    method,
                    ..GridOptions::default()
                },
            )?;
            let e = terrain_errors(&t.dem, &truth, rover_xy, &bands);
            pools[v].add(&e);
            if name == "weighted-mean" {
                measured = Some(t.dem.elevation().iter().map(|h| !h.is_nan()).collect());
            }
            if let (GridMethod::Kriging, Some(m)) = (method, &measured) {
                let mask = |b: &[f32]| -> Vec<f32> {
                    b.iter()
                        .zip(m)
                        .map(|(v, k)| if *k { *v } else { f32::NAN })
                        .collect()
                };
                let sigma = t.dem.sigma().context("kriging DEM without σ")?;
                let same = Dem::new(
                    t.dem.rows(),
                    t.dem.cols(),
                    t.dem.georef(),
                    mask(t.dem.elevation()),
                )?
                .with_sigma(mask(sigma))?;
                pool_same.add(&terrain_errors(&same, &truth, rover_xy, &bands));
            }
            rows.push(json!({
                "variant": name,
                "bands": bands_json(&e),
                "holes": t.grid.holes,
                "cells_filled": t.grid.cells_filled,
                "variogram": t.grid.variogram,
                "gridding_s": t.timings.gridding,
                "dom_s": t.timings.dom,
            }));
        }
        per_station.push(json!({
            "station": st.index,
            "points": cloud_adj.points.len(),
            "pairs": cloud_adj.pairs,
            "adjustment_s": t_adjust,
            "cloud_timings_s": cloud_adj.timings,
            "variants": rows,
            "warnings": cloud_adj.warnings,
        }));
    }
    let mut pooled: Vec<(&str, Vec<BandError>)> = variants
        .iter()
        .zip(&pools)
        .map(|(v, p)| (v.0, p.bands(&bands)))
        .collect();
    pooled.insert(3, ("kriging-same-cells", pool_same.bands(&bands)));
    let results = json!({
        "seed": args.seed,
        "stations": args.stations,
        "image_px": args.image_px,
        "cell_m": args.cell_m,
        "navcam_yaw_deg": args.yaw_deg,
        "hazcam": args.hazcam,
        "truth": "roverloc-sim terrain in memory (the rendered surface), at every DEM cell centre; stations at their true T_world_rover",
        "pooled": pooled.iter().map(|(n, b)| (n.to_string(), bands_json(b))).collect::<serde_json::Map<String, Value>>(),
        "per_station": per_station,
        "timings_s": {"simulate": t_sim, "total": t0.elapsed().as_secs_f64()},
    });
    write_atomic(
        &args.out.join("results.json"),
        (serde_json::to_string_pretty(&results)? + "\n").as_bytes(),
    )?;
    if args.json {
        outln!("{}", serde_json::to_string(&results)?);
    } else {
        outln!(
            "roverloc bench terrain — seed {}, {} stations, {} px, {} m cells; DEM − true terrain, pooled over stations",
            args.seed,
            args.stations,
            args.image_px,
            args.cell_m
        );
        outln!(
            "  {:<24} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "variant",
            "band m",
            "MAE mm",
            "RMS mm",
            "bias mm",
            "cells",
            "|e|<2σ"
        );
        for (name, b) in &pooled {
            for e in b {
                outln!(
                    "  {:<24} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9} {:>9.2}",
                    name,
                    format!("{}–{}", e.from_m, e.to_m),
                    e.mae_m * 1e3,
                    e.rms_m * 1e3,
                    e.bias_m * 1e3,
                    e.cells,
                    e.within_2sigma
                );
            }
        }
        outln!(
            "  target (issue 8): MAE < 8 mm over 2–6 m; seed 002: 10.4 mm check-point error over 2.0–6.1 m"
        );
        outln!("wrote {}", args.out.join("results.json").display());
    }
    Ok(ExitCode::SUCCESS)
}
