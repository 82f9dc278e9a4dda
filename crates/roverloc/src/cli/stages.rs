//! The mission stages of `roverloc run` and `roverloc demo` on the resumable runner
//! ([`super::runner`]): `adjust` per station, `localize` over the traverse, `terrain` per
//! localized station, `predict` on the last one; `summary.json` from what they persisted
//! (the report is rendered by the callers, `super::report`).
//!
//! - **adjust** (one unit per station of `dataset.toml`, outputs in `OUT/stations/NNN/`, NNN
//!   the station's position in the manifest): `adjustment.json` (the JSON of `roverloc
//!   adjust`, with the seed-002 errors when the data set has truth), `tie_points.csv`,
//!   `station.cbor` ([`StationProducts`]: station points with covariances and descriptors, the
//!   Navcam block's rotation covariance, the adjusted poses — all localization needs).
//!   Fingerprint: the `[pipeline]` options but `no_telemetry_guidance`, the rig file,
//!   `station.toml`, every image of the station, the truth file when present.
//! - **localize** (one unit, outputs in `OUT/`): `localization.json` (the JSON of `roverloc
//!   localize`, with `evaluation` when every station has truth), `trajectory_wtls.tum`,
//!   `trajectory_umeyama.tum`. Fingerprint: `[pipeline]`, `[localize]`, the adjust fingerprints
//!   of the stations it chains (in order), the truth file when used. Stations whose adjustment
//!   failed are left out: the leg goes from the last good station to the next good one.
//! - **terrain** (`[terrain]`; one unit per localized station, in its folder): the station
//!   DEM + σ, orthoimage and hillshade of `roverloc terrain` (`terrain.json`, `dem.tif`,
//!   `dem_sigma.tif`, `dom.tif`, `dom.png`, `hillshade.png`, optionally `points.ply`), the
//!   station placed at its localized pose with that pose's covariance in σ. Fingerprint:
//!   `[terrain]`, the station's adjust fingerprint, its localized pose and covariance.
//! - **predict** (`[predict]`; one unit, `OUT/sites/`): the site search of `roverloc predict
//!   --from` on the last station's DEM, from its localized pose (`sites.json`, `map.png`, the
//!   rasters). Fingerprint: `[predict]`, the rig, the limits file, the last terrain
//!   fingerprint and the pose. It runs only when the last adjusted station has a DEM.
//!
//! A station that cannot be read (e.g. `station.toml` without its telemetry), or whose
//! images cannot be decoded, fails its `adjust` unit: it is listed in `failed_stations` with
//! the error (file and field), logged as a warning, and the rest goes on; a failed terrain
//! or predict unit is listed the same way. Adding a stage is a [`Unit`], a [`Runner::run`]
//! closure that returns its outputs, and a read-back of them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::Matrix6;
use roverloc_data::{Dataset, Station};
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::PoseSpec;
use roverloc_nav::block_adjustment::AdjustMethod;
use roverloc_nav::pipeline::{localize_traverse, process_station};
use roverloc_nav::station_products::StationProducts;
use roverloc_nav::terrain::{TerrainOptions, station_terrain};
use roverloc_sim::rover::ypr_from_rotation;
use roverloc_terrain::gridding::GridOptions;
use roverloc_terrain::io::geotiff::read_dem;
use roverloc_terrain::settle::{RoverGeometry, SuspensionOptions};
use serde_json::{Value, json};

use super::localize::{evaluate_traverse, traverse_json, tum};
use super::mission::{Anchor, Mission};
use super::output::write_atomic;
use super::predict::{SiteSearchRequest, limits_source, load_limits, site_search};
use super::runner::{Fingerprint, Outcome, Output, Runner, Unit, read_cbor, read_json};
use super::station::{station_json, tie_points_csv};
use super::terrain::{product_files, terrain_json};

/// Format versions of the stages' outputs (enter the fingerprints).
const ADJUST_VERSION: u32 = 2;
const LOCALIZE_VERSION: u32 = 3;
const TERRAIN_VERSION: u32 = 2;
const PREDICT_VERSION: u32 = 1;
const ADJUST_OUTPUTS: [&str; 3] = ["adjustment.json", "tie_points.csv", "station.cbor"];
/// Outputs of `terrain` (plus `points.ply` with `[terrain] ply = true`).
const TERRAIN_OUTPUTS: [&str; 6] = [
    "terrain.json",
    "dem.tif",
    "dem_sigma.tif",
    "dom.tif",
    "dom.png",
    "hillshade.png",
];
/// Outputs of `predict` (in `OUT/sites/`).
const PREDICT_OUTPUTS: [&str; 10] = [
    "sites.json",
    "map.png",
    "feasible_headings.tif",
    "best_yaw_deg.tif",
    "pitch_deg.tif",
    "roll_deg.tif",
    "clearance_m.tif",
    "slope_deg.tif",
    "roughness_m.tif",
    "path_cost_m.tif",
];
const LOCALIZE_OUTPUTS: [&str; 3] = [
    "localization.json",
    "trajectory_wtls.tum",
    "trajectory_umeyama.tum",
];

/// How to run a mission.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Rerun every unit even when its outputs are up to date.
    pub force: bool,
    /// Draw progress bars (stderr).
    pub progress: bool,
}

/// How far a mission got (the exit code of `roverloc run`).
#[derive(Debug, Clone, PartialEq)]
pub enum Completion {
    /// Every station and stage completed (exit 0).
    Complete,
    /// Some stations failed; the traverse was localized over the others (exit 3).
    Partial,
    /// No traverse: fewer than two stations adjusted, or localization failed (exit 1).
    Nothing(String),
}

impl Completion {
    /// The documented exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Completion::Complete => 0,
            Completion::Partial => 3,
            Completion::Nothing(_) => 1,
        }
    }
}

/// What [`run_mission`] produced.
pub struct MissionRun {
    /// The summary (written to `summary.json` by the caller, who may add keys).
    pub summary: Value,
    /// How far it got.
    pub completion: Completion,
    /// The stations that adjusted, in traverse order, with their localized pose (world)
    /// when the traverse was localized.
    pub stations: Vec<(Station, Option<Se3>)>,
    /// Their station DEMs (`OUT/stations/NNN/dem.tif`, σ beside it), when the terrain stage
    /// made one.
    pub dems: Vec<Option<PathBuf>>,
    /// The site search's folder (`OUT/sites`), when it ran.
    pub sites_dir: Option<PathBuf>,
    /// The terrain stage's gridding method (`[terrain] method`).
    pub terrain_method: String,
}

/// A station whose adjustment is available.
struct Adjusted {
    folder: String,
    /// `NNN`, its output folder under `OUT/stations/`.
    dir_name: String,
    station: Station,
    products: StationProducts,
    json: Value,
    fingerprint: String,
}

/// The truth file of a data set, when it has one.
fn truth_file(ds: &Dataset) -> Option<PathBuf> {
    let t = ds.manifest.truth.as_ref()?;
    Some(ds.root.join(t).join("stations.toml")).filter(|p| p.is_file())
}

/// Reads station `k` and fingerprints its adjustment.
fn adjust_unit(
    ds: &Dataset,
    k: usize,
    dir: &Path,
    m: &Mission,
    truth: Option<&Path>,
) -> Result<(Unit, Station)> {
    let st = ds.station(k)?;
    st.check_images()?;
    // The options the adjustment uses (`no_telemetry_guidance` only concerns localize).
    let p = &m.pipeline;
    let options = json!({
        "joint_sigma_deg": p.joint_sigma_deg,
        "pixel_sigma_px": p.pixel_sigma_px,
        "max_features": p.max_features,
        "ties_per_link": p.ties_per_link,
    });
    let mut f = Fingerprint::new("adjust", ADJUST_VERSION)
        .json("pipeline", &options)?
        .file("rig", &ds.root.join(&ds.manifest.rig))?
        .file("station", &st.file)?;
    for p in &st.navcam_pairs {
        f = f.file("image", &p.left)?.file("image", &p.right)?;
    }
    if let Some(h) = &st.hazcam_pair {
        f = f.file("image", &h.left)?.file("image", &h.right)?;
    }
    if let Some(t) = truth {
        f = f.file("truth", t)?;
    }
    let unit = Unit {
        stage: "adjust",
        label: format!("station {k:03}"),
        dir: dir.to_path_buf(),
        outputs: ADJUST_OUTPUTS.to_vec(),
        fingerprint: f.finish(),
    };
    Ok((unit, st))
}

/// The `adjust` stage of station `k`: run or skip, then read its outputs back.
fn adjust(
    ds: &Dataset,
    k: usize,
    m: &Mission,
    truth: Option<&Path>,
    runner: &mut Runner,
) -> Result<Adjusted> {
    let dir = m.out.join("stations").join(format!("{k:03}"));
    let (unit, station) = match adjust_unit(ds, k, &dir, m, truth) {
        Ok(x) => x,
        Err(e) => {
            runner.fail("adjust", &dir, &ADJUST_OUTPUTS);
            return Err(e);
        }
    };
    let opts = m.pipeline.options()?;
    let outcome = runner.run(&unit, || {
        let r = process_station(&station, &ds.rig, &opts)?;
        let truth = ds.truth_of(station.index);
        Ok(vec![
            Output::json("adjustment.json", &station_json(&r, truth))?,
            Output::new("tie_points.csv", tie_points_csv(&r)),
            Output::cbor("station.cbor", &StationProducts::of(&r))?,
        ])
    });
    if let Outcome::Failed(e) = outcome {
        bail!("{e}");
    }
    Ok(Adjusted {
        folder: ds.manifest.stations[k].clone(),
        dir_name: format!("{k:03}"),
        products: read_cbor(&unit.output("station.cbor"))?,
        json: read_json(&unit.output("adjustment.json"))?,
        station,
        fingerprint: unit.fingerprint,
    })
}

/// The `localize` stage over the adjusted stations; returns `localization.json`.
fn localize(
    ds: &Dataset,
    good: &[Adjusted],
    m: &Mission,
    truth: Option<&Path>,
    runner: &mut Runner,
) -> Result<Value> {
    let truths: Option<Vec<_>> = good
        .iter()
        .map(|g| ds.truth_of(g.station.index).cloned())
        .collect();
    let mut f = Fingerprint::new("localize", LOCALIZE_VERSION)
        .json("pipeline", &m.pipeline)?
        .json("localize", &m.localize)?;
    for g in good {
        f = f.text("station", &format!("{} {}", g.folder, g.fingerprint));
    }
    if let (Some(t), Some(_)) = (truth, &truths) {
        f = f.file("truth", t)?;
    }
    let unit = Unit {
        stage: "localize",
        label: "traverse".into(),
        dir: m.out.clone(),
        outputs: LOCALIZE_OUTPUTS.to_vec(),
        fingerprint: f.finish(),
    };
    let outcome = runner.run(&unit, || {
        let T_first = match (m.localize.anchor, &truths) {
            (Anchor::Telemetry, _) => good[0].station.telemetry.T_world_rover,
            (Anchor::Truth, Some(t)) => t[0].T_world_rover,
            (Anchor::Truth, None) => bail!(
                "[localize] anchor = \"truth\" but the data set has no truth for station {}",
                good[0].folder
            ),
        };
        let pairs: Vec<_> = good.iter().map(|g| (&g.station, &g.products)).collect();
        let trav = localize_traverse(&pairs, T_first, &m.pipeline.localize_options());
        let times: Vec<f64> = good.iter().map(|g| g.station.time_s).collect();
        let mut v = traverse_json(&trav, &times);
        v["evaluation"] = truths
            .as_deref()
            .map_or(Value::Null, |t| evaluate_traverse(&trav, t));
        Ok(vec![
            Output::json("localization.json", &v)?,
            Output::new("trajectory_wtls.tum", tum(&times, &trav.T_world_rover)),
            Output::new(
                "trajectory_umeyama.tum",
                tum(&times, &trav.T_world_rover_umeyama),
            ),
        ])
    });
    if let Outcome::Failed(e) = outcome {
        bail!("{e}");
    }
    read_json(&unit.output("localization.json"))
}

/// `[terrain]` as terrain options with the station placed at `T_world_rover` (covariance
/// `cov`: its effect on the heights enters σ).
fn terrain_options(m: &Mission, T_world_rover: Se3, cov: Option<Matrix6<f64>>) -> TerrainOptions {
    let t = &m.terrain;
    TerrainOptions {
        cell_m: t.cell_m,
        half_size_m: t.half_size_m,
        max_range_m: t.half_size_m,
        include_hazcam: t.hazcam,
        keep_points: t.ply,
        T_world_rover: Some(T_world_rover),
        T_world_rover_covariance: cov,
        grid: GridOptions {
            method: t.method.method(),
            ..Default::default()
        },
        ..Default::default()
    }
}

/// A pose of `localization.json`'s `stations[k]` and its 6 × 6 covariance.
fn localized_pose(loc: &Value, k: usize) -> Option<(Se3, Option<Matrix6<f64>>)> {
    let s = &loc["stations"][k];
    let spec: PoseSpec = serde_json::from_value(s["T_world_rover"].clone()).ok()?;
    let T = spec.to_se3()?;
    let rows: Option<Vec<Vec<f64>>> = serde_json::from_value(s["covariance"].clone()).ok();
    let cov = rows
        .filter(|r| r.len() == 6 && r.iter().all(|row| row.len() == 6))
        .map(|r| Matrix6::from_fn(|i, j| r[i][j]))
        .filter(|c| c.iter().all(|v| v.is_finite()));
    Some((T, cov))
}

/// The `terrain` stage of one adjusted station placed at its localized pose; returns the
/// path of its `dem.tif` and the unit's fingerprint.
fn terrain(
    ds: &Dataset,
    g: &Adjusted,
    pose: (Se3, Option<Matrix6<f64>>),
    m: &Mission,
    runner: &mut Runner,
) -> Result<(PathBuf, String)> {
    let dir = m.out.join("stations").join(&g.dir_name);
    let mut outputs = TERRAIN_OUTPUTS.to_vec();
    if m.terrain.ply {
        outputs.push("points.ply");
    }
    let unit = Unit {
        stage: "terrain",
        label: format!("station {}", g.dir_name),
        dir,
        outputs,
        fingerprint: Fingerprint::new("terrain", TERRAIN_VERSION)
            .json("terrain", &m.terrain)?
            .text("adjust", &g.fingerprint)
            .json("T_world_rover", &PoseSpec::from_se3(&pose.0))?
            .json("covariance", &pose.1.map(|c| c.as_slice().to_vec()))?
            .finish(),
    };
    let opts = terrain_options(m, pose.0, pose.1);
    let ply = m.terrain.ply;
    let method = m.terrain.method.method();
    let outcome = runner.run(&unit, || {
        let t = station_terrain(&g.station, &ds.rig, Some(&g.products.adjustment), &opts)?;
        let mut out = vec![Output::json("terrain.json", &terrain_json(&t, method))?];
        for (name, bytes) in product_files(&t)? {
            if name != "points.ply" || ply {
                out.push(Output::new(name, bytes));
            }
        }
        Ok(out)
    });
    if let Outcome::Failed(e) = outcome {
        bail!("{e}");
    }
    Ok((unit.output("dem.tif"), unit.fingerprint))
}

/// The `predict` stage: the site search on `dem` from the rover's pose `T_world_rover`.
fn predict(
    ds: &Dataset,
    dem_path: &Path,
    terrain_fingerprint: &str,
    T_world_rover: &Se3,
    m: &Mission,
    runner: &mut Runner,
) -> Result<PathBuf> {
    let dir = m.out.join("sites");
    let p = &m.predict;
    let mut f = Fingerprint::new("predict", PREDICT_VERSION)
        .json("predict", p)?
        .file("rig", &ds.root.join(&ds.manifest.rig))?
        .text("terrain", terrain_fingerprint)
        .json("T_world_rover", &PoseSpec::from_se3(T_world_rover))?;
    if let Some(l) = &p.limits {
        f = f.file("limits", l)?;
    }
    let unit = Unit {
        stage: "predict",
        label: "last station".into(),
        dir: dir.clone(),
        outputs: PREDICT_OUTPUTS.to_vec(),
        fingerprint: f.finish(),
    };
    let outcome = runner.run(&unit, || {
        let dem = read_dem(dem_path, Some(&dem_path.with_file_name("dem_sigma.tif")))
            .with_context(|| format!("cannot read the DEM {}", dem_path.display()))?;
        let geom = RoverGeometry::from_model(&ds.rig, &SuspensionOptions::default())
            .context("rover geometry of the rig")?;
        let (yaw, _, _) = ypr_from_rotation(&T_world_rover.r());
        let req = SiteSearchRequest {
            limits: load_limits(p.limits.as_deref())?,
            limits_source: limits_source(p.limits.as_deref()),
            start: (
                T_world_rover.translation.x,
                T_world_rover.translation.y,
                yaw,
            ),
            model: p.model,
            top_k: p.top_k,
            verify_rocker_bogie: p.verify_rocker_bogie,
        };
        let found = site_search(&dem, &geom, &req, &dir)?;
        Ok(found
            .files
            .into_iter()
            .map(|(name, bytes)| Output::new(name, bytes))
            .collect())
    });
    if let Outcome::Failed(e) = outcome {
        bail!("{e}");
    }
    Ok(dir)
}

/// The numbers of a JSON array (others skipped; empty for a non-array).
pub fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_f64)
        .collect()
}

/// Mean, `None` for no values.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Runs the mission's stages (module doc) and assembles the summary.
///
/// # Errors
/// An unreadable data set or rig, invalid options, an output folder that cannot be written.
/// Failing stations are not errors (see [`Completion`]).
pub fn run_mission(m: &Mission, o: &RunOptions) -> Result<MissionRun> {
    let ds =
        Dataset::open(&m.dataset).with_context(|| format!("data set {}", m.dataset.display()))?;
    if m.localize.anchor == Anchor::Truth && ds.truth.is_empty() {
        bail!(
            "{}: [localize] anchor = \"truth\" but the data set {} has no truth",
            m.file
                .as_deref()
                .map_or("mission".into(), |p| p.display().to_string()),
            m.dataset.display()
        );
    }
    std::fs::create_dir_all(&m.out)
        .with_context(|| format!("cannot create {}", m.out.display()))?;
    let truth = truth_file(&ds);
    let mut runner = Runner::new(o.force, o.progress);
    let (mut good, mut warnings) = (vec![], vec![]);
    let mut failed: Vec<Value> = vec![];
    // A failed unit: logged, a warning, and an entry of `failed_stations`.
    let mut record = |warnings: &mut Vec<String>, msg: String, entry: Value| {
        tracing::warn!("{msg}");
        warnings.push(msg);
        failed.push(entry);
    };
    let n = ds.manifest.stations.len();
    runner.begin_stage("adjust", n);
    for k in 0..n {
        match adjust(&ds, k, m, truth.as_deref(), &mut runner) {
            Ok(a) => {
                warnings.extend(a.products.warnings.iter().cloned());
                good.push(a);
            }
            Err(e) => {
                let folder = &ds.manifest.stations[k];
                record(
                    &mut warnings,
                    format!("station {folder}: adjust failed: {e:#}; station left out"),
                    json!({"station": folder, "position": k, "stage": "adjust", "error": format!("{e:#}")}),
                );
            }
        }
    }
    runner.end_stage();
    // Why there is no traverse, if there is none.
    let mut nothing = None;
    let mut loc = Value::Null;
    if good.len() < 2 {
        nothing = Some(format!(
            "fewer than two stations could be adjusted ({} of {n}); no traverse",
            good.len()
        ));
    } else {
        runner.begin_stage("localize", 1);
        match localize(&ds, &good, m, truth.as_deref(), &mut runner) {
            Ok(v) => loc = v,
            Err(e) => {
                record(
                    &mut warnings,
                    format!("traverse: localize failed: {e:#}"),
                    json!({"station": null, "stage": "localize", "error": format!("{e:#}")}),
                );
                nothing = Some("localization failed".into());
            }
        }
        runner.end_stage();
    }
    // Terrain per localized station, at its localized pose: its DEM and unit fingerprint.
    let poses: Vec<Option<(Se3, Option<Matrix6<f64>>)>> =
        (0..good.len()).map(|j| localized_pose(&loc, j)).collect();
    let mut terrains: Vec<Option<(PathBuf, String)>> = vec![None; good.len()];
    if m.terrain.enabled && !loc.is_null() {
        runner.begin_stage("terrain", good.len());
        for (j, g) in good.iter().enumerate() {
            let Some(pose) = poses[j] else { continue };
            match terrain(&ds, g, pose, m, &mut runner) {
                Ok(t) => terrains[j] = Some(t),
                Err(e) => record(
                    &mut warnings,
                    format!("station {}: terrain failed: {e:#}", g.folder),
                    json!({"station": g.folder, "stage": "terrain", "error": format!("{e:#}")}),
                ),
            }
        }
        runner.end_stage();
    }
    // The site search on the last station's DEM (when the last station has one).
    let mut sites_dir = None;
    if m.predict.enabled
        && let (Some(Some((dem, fp))), Some(Some((pose, _))), Some(g)) =
            (terrains.last(), poses.last(), good.last())
    {
        runner.begin_stage("predict", 1);
        match predict(&ds, dem, fp, pose, m, &mut runner) {
            Ok(d) => sites_dir = Some(d),
            Err(e) => record(
                &mut warnings,
                format!("site search failed: {e:#}"),
                json!({"station": g.folder, "stage": "predict", "error": format!("{e:#}")}),
            ),
        }
        runner.end_stage();
    }
    let completion = match nothing {
        Some(why) => Completion::Nothing(why),
        None if failed.is_empty() => Completion::Complete,
        None => Completion::Partial,
    };
    warnings.extend(
        loc["warnings"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|w| w.as_str().map(String::from)),
    );
    let stations: Vec<Value> = good.iter().map(|g| g.json.clone()).collect();
    write_atomic(
        &m.out.join("stations.json"),
        (serde_json::to_string_pretty(&stations)? + "\n").as_bytes(),
    )?;
    let mut summary = summarize(&ds, m, &good, &loc, &runner, failed, warnings, &completion);
    let dems: Vec<Option<PathBuf>> = terrains.into_iter().map(|t| t.map(|t| t.0)).collect();
    summary["terrain"] = terrain_summary(&m.out, &good, &dems);
    summary["sites"] = match &sites_dir {
        Some(d) => sites_summary(d)?,
        None => Value::Null,
    };
    Ok(MissionRun {
        summary,
        completion,
        stations: good
            .into_iter()
            .zip(&poses)
            .map(|(g, p)| (g.station, p.map(|p| p.0)))
            .collect(),
        dems,
        sites_dir,
        terrain_method: serde_json::to_value(m.terrain.method)?
            .as_str()
            .unwrap_or_default()
            .to_string(),
    })
}

/// `summary.terrain`: per station the DEM files and `terrain.json`'s headline numbers.
fn terrain_summary(out: &Path, good: &[Adjusted], dems: &[Option<PathBuf>]) -> Value {
    let rel = |p: &Path| p.strip_prefix(out).unwrap_or(p).display().to_string();
    let stations: Vec<Value> = good
        .iter()
        .zip(dems)
        .filter_map(|(g, d)| {
            let d = d.as_ref()?;
            let t: Value = read_json(&d.with_file_name("terrain.json")).unwrap_or(Value::Null);
            Some(json!({
                "station": g.folder,
                "dem": rel(d),
                "method": t["method"],
                "points": t["points"],
                "grid": t["grid"],
                "gridding": t["gridding"],
                "timings_s": t["timings_s"],
            }))
        })
        .collect();
    if stations.is_empty() {
        Value::Null
    } else {
        json!({ "stations": stations })
    }
}

/// `summary.sites`: the search's counts and the ranked sites (from `sites.json`).
fn sites_summary(dir: &Path) -> Result<Value> {
    let s: Value = read_json(&dir.join("sites.json"))?;
    Ok(json!({
        "dir": "sites",
        "model": s["model"],
        "headings": s["headings"],
        "cells": s["cells"],
        "feasible_poses": s["feasible_poses"],
        "candidates": s["candidates"],
        "from": s["from"],
        "top": s["sites"].as_array().map(|v| v.iter().map(|x| json!({
            "rank": x["rank"], "x": x["x"], "y": x["y"], "yaw_deg": x["yaw_deg"],
            "pitch_deg": x["pitch_deg"], "roll_deg": x["roll_deg"], "clearance_m": x["clearance_m"],
            "margin_deg": x["margin_deg"], "path_cost_m": x["path_cost_m"],
        })).collect::<Vec<_>>()),
        "search_s": s["search_s"],
    }))
}

/// The summary (`docs/FORMATS.md`, "summary.json"), from the persisted outputs only.
fn summarize(
    ds: &Dataset,
    m: &Mission,
    good: &[Adjusted],
    loc: &Value,
    runner: &Runner,
    failed: Vec<Value>,
    warnings: Vec<String>,
    completion: &Completion,
) -> Value {
    // Mean errors over the left Navcams of all stations, per method (from adjustment.json).
    let mut pair_nees = serde_json::Map::new();
    let (mut pos, mut ang, mut sigma0) = (
        serde_json::Map::new(),
        serde_json::Map::new(),
        serde_json::Map::new(),
    );
    for key in AdjustMethod::ALL.map(AdjustMethod::key) {
        let (mut d, mut a, mut s0) = (vec![], vec![], vec![]);
        for g in good {
            let e = &g.json["errors"][key];
            d.extend(nums(&e["position_error_mm"]));
            a.extend(nums(&e["angle_error_deg"]));
            if key != "classical_tr"
                && let Some(x) = g.json["methods"][key]["sigma0_px"].as_f64()
            {
                s0.push(x);
            }
        }
        pos.insert(key.into(), json!(mean(&d)));
        pair_nees.insert(
            key.into(),
            json!(mean(
                &good
                    .iter()
                    .flat_map(|g| nums(&g.json["errors"][key]["pose_nees"]))
                    .collect::<Vec<_>>()
            )),
        );
        ang.insert(key.into(), json!(mean(&a)));
        sigma0.insert(key.into(), json!(mean(&s0)));
    }
    let proposed_s: Vec<f64> = good
        .iter()
        .filter_map(|g| g.json["methods"]["proposed"]["time_s"].as_f64())
        .collect();
    let similarity_s: Vec<f64> = loc["legs"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|l| l["time_similarity_s"].as_f64())
        .collect();
    let eval = &loc["evaluation"];
    let mut traverse = loc.clone();
    if let Some(t) = traverse.as_object_mut() {
        t.remove("evaluation");
    }
    let t_adjust = runner.seconds("adjust");
    let stages_s: serde_json::Map<String, Value> = runner
        .stages_json()
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| (k.clone(), v["seconds"].clone()))
        .collect();
    json!({
        "dataset": m.dataset.display().to_string(),
        "seed": ds.manifest.seed,
        "stations": good.len(),
        "stations_total": ds.manifest.stations.len(),
        "completion": match completion {
            Completion::Complete => "complete",
            Completion::Partial => "partial",
            Completion::Nothing(_) => "nothing",
        },
        "exit_code": completion.exit_code(),
        "failed_stations": failed,
        "stages": runner.stages_json(),
        "options": {
            "pipeline": m.pipeline,
            "localize": m.localize,
            "terrain": m.terrain,
            "predict": m.predict,
            "report": m.report,
        },
        "path_length_m": eval["path_length_m"],
        "relative_localization_error_pct": eval["relative_localization_error_pct"],
        "final_position_error_m": eval["final_position_error_m"],
        "navcam_position_error_mm": pos,
        "navcam_angle_error_deg": ang,
        "sigma0_px": sigma0,
        "mean_position_nees": eval["mean_position_nees"],
        "mean_leg_pose_nees": eval["mean_leg_pose_nees"],
        "mean_leg_position_nees": eval["mean_leg_position_nees"],
        "mean_leg_rotation_nees": eval["mean_leg_rotation_nees"],
        "mean_leg_position_z2_track": eval["mean_leg_position_z2_track"],
        "mean_pair_pose_nees": pair_nees,
        "legs": eval["legs"],
        "traverse": traverse,
        "warnings": warnings,
        "timings_s": {
            "stations": t_adjust,
            "localization": runner.seconds("localize"),
            "per_station": t_adjust / good.len().max(1) as f64,
            "proposed_adjustment_mean": mean(&proposed_s),
            "similarity_per_leg_mean": mean(&similarity_s),
            "stages": stages_s,
        },
    })
}
