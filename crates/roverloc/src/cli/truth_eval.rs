//! The demo's comparisons of the terrain products with the simulator's truth:
//! `dem_mae_mm_2_6m` (and the per-band Table IV) and `attitude_prediction_rms_deg`.
//!
//! A station's DEM lies in the world frame as the rover *estimated* it (placed at its
//! localized pose `T̂_world_rover`); the true terrain lies in the true world frame. To score the
//! reconstruction rather than the localization (whose error `relative_localization_error_pct`
//! reports), the truth is carried into the station's estimated frame:
//! `T_corr = T_world_rover · T̂_world_rover⁻¹` maps an estimated-frame point to the true frame,
//! and [`StationFrameTerrain`] answers "height of the true surface at plan `(x, y)` of the
//! estimated frame" by a fixed point on `h`: map `(x, y, −h)` to the true frame, compare with
//! the true height there, correct `h` by the gap over `R_corr[2,2]` (three steps reach
//! 1e-9 m for the sub-degree rotations of a localized station). Both the DEM error and the
//! true rover settling (for the attitude) are evaluated on that field, so the two numbers
//! measure the station's DEM, in its own frame.

use anyhow::{Context, Result};
use nalgebra::Vector3;
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::RoverModel;
use roverloc_nav::terrain::{BandError, DEFAULT_BANDS, terrain_errors};
use roverloc_sim::rover::Suspension;
use roverloc_sim::terrain::HeightField;
use roverloc_terrain::io::geotiff::read_dem;
use roverloc_terrain::settle::clearance::default_half_window;
use roverloc_terrain::settle::{RoverGeometry, SuspensionOptions};
use serde_json::{Value, json};

use super::attitude_eval::{
    AttitudeModel, AttitudeSample, AttitudeStats, PoseSampling, Predictor, compare_attitude,
};
use super::stages::{MissionRun, ypr};

/// The true terrain seen from a station's estimated frame (module doc).
pub struct StationFrameTerrain<'a> {
    truth: &'a dyn HeightField,
    T_corr: Se3,
}

impl<'a> StationFrameTerrain<'a> {
    /// `T_world_rover` true, `T_est` the station's estimate.
    pub fn new(truth: &'a dyn HeightField, T_true: &Se3, T_est: &Se3) -> Self {
        Self {
            truth,
            T_corr: *T_true * T_est.inverse(),
        }
    }
}

impl HeightField for StationFrameTerrain<'_> {
    fn height(&self, x: f64, y: f64) -> Option<f64> {
        let r33 = self.T_corr.r()[(2, 2)];
        let mut h = self.truth.height(x, y)?;
        for _ in 0..3 {
            let p = self.T_corr.transform_point(&Vector3::new(x, y, -h));
            let gap = self.truth.height(p.x, p.y)? + p.z;
            h += gap / r33;
        }
        Some(h)
    }
}

/// Band errors pooled over stations (cell-weighted).
#[derive(Default, Clone)]
struct Pool {
    cells: f64,
    abs: f64,
    sq: f64,
    bias: f64,
    within: f64,
}

impl Pool {
    fn add(&mut self, b: &BandError) {
        let n = b.cells as f64;
        if n == 0.0 {
            return;
        }
        self.cells += n;
        self.abs += b.mae_m * n;
        self.sq += b.rms_m * b.rms_m * n;
        self.bias += b.bias_m * n;
        if b.within_2sigma.is_finite() {
            self.within += b.within_2sigma * n;
        }
    }

    fn json(&self, lo: f64, hi: f64) -> Value {
        let d = |v: f64| (self.cells > 0.0).then(|| v / self.cells);
        json!({
            "from_m": lo, "to_m": hi, "cells": self.cells as u64,
            "mae_mm": d(self.abs).map(|v| v * 1e3),
            "rms_mm": d(self.sq).map(|v| v.sqrt() * 1e3),
            "bias_mm": d(self.bias).map(|v| v * 1e3),
            "within_2sigma": d(self.within),
        })
    }
}

/// What [`evaluate`] adds to the demo's summary, and the attitude samples for the report.
pub struct TruthEvaluation {
    /// `terrain_errors` (Table IV rows), `terrain_errors_per_station`, `dem_mae_mm_2_6m`,
    /// `attitude_prediction_rms_deg`, `attitude_prediction`.
    pub keys: Vec<(&'static str, Value)>,
    /// Rocker-bogie predictions on the last DEM against truth.
    pub samples: Vec<AttitudeSample>,
}

/// Scores the run's station DEMs and the attitude prediction on the last one (module doc).
/// `truth_poses[j]` is the true `T_world_rover` of `run.stations[j]`.
///
/// # Errors
/// An unreadable DEM, a rig without a rocker-bogie geometry.
pub fn evaluate(
    run: &MissionRun,
    truth_poses: &[Se3],
    terrain: &dyn HeightField,
    rig: &RoverModel,
    method: &str,
    poses: usize,
    seed: u64,
) -> Result<TruthEvaluation> {
    let mut bands: Vec<(f64, f64)> = DEFAULT_BANDS.to_vec();
    bands.push((2.0, 6.0));
    let mut pools = vec![Pool::default(); bands.len()];
    let mut per_station = vec![];
    let mut last = None;
    for (j, ((station, est), dem)) in run.stations.iter().zip(&run.dems).enumerate() {
        let (Some(est), Some(dem_path), Some(tru)) = (est, dem, truth_poses.get(j)) else {
            continue;
        };
        let dem = read_dem(dem_path, Some(&dem_path.with_file_name("dem_sigma.tif")))
            .with_context(|| format!("cannot read {}", dem_path.display()))?;
        let field = StationFrameTerrain::new(terrain, tru, est);
        let truth = |x: f64, y: f64| field.height(x, y);
        let e = terrain_errors(&dem, &truth, [est.translation.x, est.translation.y], &bands);
        for (p, b) in pools.iter_mut().zip(&e) {
            p.add(b);
        }
        let b26 = &e[bands.len() - 1];
        per_station.push(json!({
            "station": station.index,
            "mae_mm_2_6m": b26.mae_m * 1e3, "rms_mm_2_6m": b26.rms_m * 1e3,
            "bias_mm_2_6m": b26.bias_m * 1e3, "cells_2_6m": b26.cells,
            "within_2sigma_2_6m": b26.within_2sigma,
        }));
        last = Some((dem, *est, *tru));
    }
    let mut keys = vec![];
    let table: Vec<Value> = bands
        .iter()
        .zip(&pools)
        .map(|(&(lo, hi), p)| p.json(lo, hi))
        .collect();
    let mae26 = table.last().and_then(|b| b["mae_mm"].as_f64());
    keys.push(("terrain_method", json!(method)));
    keys.push((
        "terrain_errors",
        json!([{ "method": format!("{method}, block-adjusted poses"), "bands": table }]),
    ));
    keys.push(("terrain_errors_per_station", json!(per_station)));
    keys.push(("dem_mae_mm_2_6m", json!(mae26)));
    let mut samples = vec![];
    if let Some((dem, est, tru)) = last {
        let susp = Suspension::for_rover(rig).context("simulator suspension of the rig")?;
        let geom = RoverGeometry::from_model(rig, &SuspensionOptions::default())
            .context("rover geometry of the rig")?;
        let hw = default_half_window(dem.cell());
        let field = StationFrameTerrain::new(terrain, &tru, &est);
        let (yaw, _, _) = ypr(&est.r());
        let sampling = PoseSampling {
            centre: [est.translation.x, est.translation.y],
            range_m: [2.0, 6.0],
            // The Navcams look ahead; the DEM is dense within ±50° of the heading.
            sector: Some((yaw, 50f64.to_radians())),
            poses,
            seed,
        };
        let preds = [
            Predictor {
                dem: &dem,
                model: AttitudeModel::RockerBogie,
            },
            Predictor {
                dem: &dem,
                model: AttitudeModel::FourWheel,
            },
        ];
        let mut s = compare_attitude(&field, &susp, &geom, hw, &preds, &sampling);
        let four: AttitudeStats = s.pop().unwrap_or_default();
        let rb: AttitudeStats = s.pop().unwrap_or_default();
        keys.push((
            "attitude_prediction_rms_deg",
            json!({
                "pitch": rb.rms_pitch_deg(), "roll": rb.rms_roll_deg(),
                "n": rb.dp.len(), "model": "rocker_bogie",
            }),
        ));
        keys.push((
            "attitude_prediction",
            json!({
                "truth": "roverloc-sim rocker-bogie settling on the true terrain, in the last station's frame",
                "dem": "the last station's DEM",
                "poses": poses, "range_m": [2.0, 6.0], "sector_half_width_deg": 50.0,
                "rocker_bogie": rb.json(), "four_wheel": four.json(),
            }),
        ));
        samples = rb.samples;
    } else {
        keys.push(("attitude_prediction_rms_deg", Value::Null));
    }
    Ok(TruthEvaluation { keys, samples })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_geom::lie::So3;

    struct Bumps;
    impl HeightField for Bumps {
        fn height(&self, x: f64, y: f64) -> Option<f64> {
            Some(0.1 * (0.7 * x).sin() + 0.05 * (1.3 * y).cos() + 0.02 * x)
        }
    }

    #[test]
    fn the_station_frame_field_is_the_true_surface_seen_through_the_pose_error() {
        let T_true = Se3::new(
            So3::exp(&Vector3::new(0.01, -0.2, 1.0)),
            Vector3::new(3.0, 1.0, -0.2),
        );
        let err = Se3::new(
            So3::exp(&Vector3::new(0.003, -0.002, 0.004)),
            Vector3::new(0.02, -0.01, 0.015),
        );
        let T_est = T_true * err;
        let f = StationFrameTerrain::new(&Bumps, &T_true, &T_est);
        let T_corr = T_true * T_est.inverse();
        for (x, y) in [(3.0, 1.0), (5.5, -2.0), (0.3, 4.2)] {
            let h = f.height(x, y).unwrap();
            // The estimated-frame point lies on the true surface once mapped to the true frame.
            let p = T_corr.transform_point(&Vector3::new(x, y, -h));
            assert!(
                (Bumps.height(p.x, p.y).unwrap() + p.z).abs() < 1e-9,
                "{x} {y}"
            );
            // And the correction is real: it differs from the uncorrected height.
            assert!((h - Bumps.height(x, y).unwrap()).abs() > 1e-3);
        }
        // No pose error: the truth itself.
        let same = StationFrameTerrain::new(&Bumps, &T_true, &T_true);
        assert!((same.height(1.0, 2.0).unwrap() - Bumps.height(1.0, 2.0).unwrap()).abs() < 1e-12);
    }
}
