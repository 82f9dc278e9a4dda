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
use roverloc_sim::rover::{Suspension, ypr_from_rotation};
use roverloc_sim::terrain::HeightField;
use roverloc_terrain::dem::Dem;
use roverloc_terrain::io::geotiff::read_dem;
use roverloc_terrain::settle::clearance::default_half_window;
use roverloc_terrain::settle::{RoverGeometry, SuspensionOptions};
use serde_json::{Value, json};

use super::attitude_eval::{
    AttitudeModel, AttitudeSample, AttitudeStats, PoseSampling, Predictor, compare_attitude,
};
use super::stages::MissionRun;

/// The true terrain seen from a station's estimated frame (module doc).
pub struct StationFrameTerrain<'a> {
    truth: &'a dyn HeightField,
    /// `T_world(true)_world(est)`: estimated-frame points into the true frame.
    T_corr: Se3,
}

impl<'a> StationFrameTerrain<'a> {
    /// `truth` in the true world frame (elevation up, metres); the station's true and
    /// estimated `T_world_rover`.
    pub fn new(
        truth: &'a dyn HeightField,
        T_world_rover_true: &Se3,
        T_world_rover_est: &Se3,
    ) -> Self {
        Self {
            truth,
            T_corr: *T_world_rover_true * T_world_rover_est.inverse(),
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
        let (yaw, _, _) = ypr_from_rotation(&est.r());
        let sampling = PoseSampling {
            centre: [est.translation.x, est.translation.y],
            range_m: [2.0, 6.0],
            // The Navcams look ahead; the DEM is dense within ±50° of the heading.
            sector: Some((yaw, 50f64.to_radians())),
            poses,
            seed,
        };
        let budget = BudgetDems::new(&dem, &field)?;
        let rbp = |dem| Predictor {
            dem,
            model: AttitudeModel::RockerBogie,
        };
        let preds = [
            rbp(&dem),
            Predictor {
                dem: &dem,
                model: AttitudeModel::FourWheel,
            },
            rbp(&budget.truth_grid),
            rbp(&budget.truth_grid_holes),
            rbp(&budget.truth_plus_low),
            rbp(&budget.truth_plus_high),
            rbp(&budget.truth_plus_fine),
            rbp(&budget.truth_plus_mid),
        ];
        let s = compare_attitude(&field, &susp, &geom, hw, &preds, &sampling);
        let names = [
            "rocker_bogie",
            "four_wheel",
            "truth_on_grid",
            "truth_on_grid_with_holes",
            "truth_plus_low_freq_dem_error",
            "truth_plus_high_freq_dem_error",
            "truth_plus_fine_dem_error",
            "truth_plus_mid_freq_dem_error",
        ];
        let centre = sampling.centre;
        let mut error_budget = serde_json::Map::new();
        error_budget.insert("about".into(), json!(BUDGET_ABOUT));
        let (slope, corr, cells) = budget.fine_relief;
        error_budget.insert(
            "fine_error_on_fine_relief".into(),
            json!({ "slope": slope, "correlation": corr, "cells": cells }),
        );
        for (name, st) in names.iter().zip(&s).skip(2) {
            let mut o = st.json();
            o["by_range"] = by_range(st, centre);
            error_budget.insert((*name).into(), o);
        }
        let mut s = s.into_iter();
        let rb: AttitudeStats = s.next().unwrap_or_default();
        let four: AttitudeStats = s.next().unwrap_or_default();
        let mut rb_json = rb.json();
        rb_json["by_range"] = by_range(&rb, centre);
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
                "rocker_bogie": rb_json, "four_wheel": four.json(),
                "error_budget": Value::Object(error_budget),
            }),
        ));
        samples = rb.samples;
    } else {
        keys.push(("attitude_prediction_rms_deg", Value::Null));
    }
    Ok(TruthEvaluation { keys, samples })
}

const BUDGET_ABOUT: &str = "rocker-bogie on: the true surface sampled at the DEM's cell centres \
(model and grid mismatch), the same with the DEM's holes, the true surface plus the DEM \
error low-passed over a 1 m box (tilts and offsets), plus the rest of the DEM error, split \
into scales below a 0.2 m box (fine, the contact patch) and between 0.2 m and 1 m (mid)";

/// Half width of the box that splits the DEM error into low and high frequencies, metres
/// (about the rover's half wheelbase: what tilts the whole rover vs. what moves one wheel).
const LOW_PASS_HALF_M: f64 = 0.5;

/// Half width of the box below which the DEM error counts as fine (about the contact patch:
/// what a wheel footprint could average out), metres.
const FINE_HALF_M: f64 = 0.1;

/// The DEMs of the error budget, all on the station DEM's grid (module doc of the keys in
/// `BUDGET_ABOUT`).
struct BudgetDems {
    truth_grid: Dem,
    truth_grid_holes: Dem,
    truth_plus_low: Dem,
    truth_plus_high: Dem,
    truth_plus_fine: Dem,
    truth_plus_mid: Dem,
    /// Regression of the fine DEM error on the fine true relief (same box): slope,
    /// correlation, cells. A negative slope is relief the DEM flattens.
    fine_relief: (f64, f64, usize),
}

impl BudgetDems {
    fn new(dem: &Dem, field: &dyn HeightField) -> Result<Self> {
        let (rows, cols, g) = (dem.rows(), dem.cols(), dem.georef());
        let truth_grid = Dem::from_fn(rows, cols, g, |x, y| field.height(x, y))?;
        let t = truth_grid.elevation();
        let e = dem.elevation();
        let n = rows * cols;
        let err: Vec<f64> = (0..n).map(|k| f64::from(e[k]) - f64::from(t[k])).collect();
        let low = box_mean_nan(
            &err,
            rows,
            cols,
            (LOW_PASS_HALF_M / g.cell).round() as usize,
        );
        let mid = box_mean_nan(&err, rows, cols, (FINE_HALF_M / g.cell).round() as usize);
        let tf: Vec<f64> = t.iter().map(|h| f64::from(*h)).collect();
        let t_mid = box_mean_nan(&tf, rows, cols, (FINE_HALF_M / g.cell).round() as usize);
        let (mut sxx, mut sxy, mut syy, mut m) = (0.0, 0.0, 0.0, 0usize);
        for k in 0..n {
            let (x, y) = (tf[k] - t_mid[k], err[k] - mid[k]);
            if x.is_finite() && y.is_finite() {
                sxx += x * x;
                sxy += x * y;
                syy += y * y;
                m += 1;
            }
        }
        let fine_relief = (sxy / sxx, sxy / (sxx * syy).sqrt(), m);
        let holes: Vec<f32> = (0..n)
            .map(|k| if e[k].is_nan() { f32::NAN } else { t[k] })
            .collect();
        let plus = |f: &dyn Fn(usize) -> f64| -> Vec<f32> {
            (0..n)
                .map(|k| {
                    if err[k].is_nan() {
                        f32::NAN
                    } else {
                        (f64::from(t[k]) + f(k)) as f32
                    }
                })
                .collect()
        };
        Ok(Self {
            truth_plus_low: Dem::new(rows, cols, g, plus(&|k| low[k]))?,
            truth_plus_high: Dem::new(rows, cols, g, plus(&|k| err[k] - low[k]))?,
            truth_plus_fine: Dem::new(rows, cols, g, plus(&|k| err[k] - mid[k]))?,
            truth_plus_mid: Dem::new(rows, cols, g, plus(&|k| mid[k] - low[k]))?,
            truth_grid_holes: Dem::new(rows, cols, g, holes)?,
            fine_relief,
            truth_grid,
        })
    }
}

/// Mean of the finite values in a `(2h+1)²` box around each cell (NaN where none), by summed
/// area tables.
fn box_mean_nan(v: &[f64], rows: usize, cols: usize, h: usize) -> Vec<f64> {
    let w = cols + 1;
    let (mut s, mut c) = (vec![0.0; (rows + 1) * w], vec![0.0; (rows + 1) * w]);
    for r in 0..rows {
        for k in 0..cols {
            let x = v[r * cols + k];
            let (a, b) = if x.is_finite() { (x, 1.0) } else { (0.0, 0.0) };
            let i = (r + 1) * w + k + 1;
            s[i] = a + s[i - 1] + s[i - w] - s[i - w - 1];
            c[i] = b + c[i - 1] + c[i - w] - c[i - w - 1];
        }
    }
    let mut out = vec![f64::NAN; rows * cols];
    for r in 0..rows {
        let (r0, r1) = (r.saturating_sub(h), (r + h + 1).min(rows));
        for k in 0..cols {
            let (k0, k1) = (k.saturating_sub(h), (k + h + 1).min(cols));
            let q = |t: &[f64]| t[r1 * w + k1] - t[r0 * w + k1] - t[r1 * w + k0] + t[r0 * w + k0];
            let n = q(&c);
            if n > 0.0 {
                out[r * cols + k] = q(&s) / n;
            }
        }
    }
    out
}

/// RMS pitch / roll error (degrees) of the predicted samples by range from `centre`.
fn by_range(st: &AttitudeStats, centre: [f64; 2]) -> Value {
    let bands = [(2.0, 3.0), (3.0, 4.0), (4.0, 5.0), (5.0, 6.0)];
    let rows: Vec<Value> = bands
        .iter()
        .map(|&(lo, hi)| {
            let (mut n, mut sp, mut sr) = (0usize, 0.0, 0.0);
            for p in &st.samples {
                let r = (p.x - centre[0]).hypot(p.y - centre[1]);
                if r >= lo && r < hi && p.pitch_deg.is_finite() {
                    n += 1;
                    sp += (p.pitch_deg - p.true_pitch_deg).powi(2);
                    sr += (p.roll_deg - p.true_roll_deg).powi(2);
                }
            }
            let d = |v: f64| (n > 0).then(|| (v / n as f64).sqrt());
            json!({ "from_m": lo, "to_m": hi, "n": n, "rms_pitch_deg": d(sp), "rms_roll_deg": d(sr) })
        })
        .collect();
    Value::Array(rows)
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
    fn box_mean_skips_holes_and_the_budget_splits_the_dem_error() {
        // 3 × 4 grid, one hole: the 3 × 3 box means of the finite neighbours.
        let v = [
            1.0,
            2.0,
            3.0,
            4.0,
            5.0,
            f64::NAN,
            7.0,
            8.0,
            9.0,
            10.0,
            11.0,
            12.0,
        ];
        let m = box_mean_nan(&v, 3, 4, 1);
        assert!((m[0] - (1.0 + 2.0 + 5.0) / 3.0).abs() < 1e-12);
        assert!((m[5] - (1.0 + 2.0 + 3.0 + 5.0 + 7.0 + 9.0 + 10.0 + 11.0) / 8.0).abs() < 1e-12);
        assert!(box_mean_nan(&[f64::NAN; 4], 2, 2, 1)[0].is_nan());
        // A DEM = truth + a constant offset + a checkerboard: the low band takes the offset,
        // the fine band the checkerboard (away from the edges), the parts add up.
        let g = roverloc_terrain::dem::Georef {
            north_edge: 1.0,
            west_edge: -1.0,
            cell: 0.02,
        };
        let truth = Dem::from_fn(100, 100, g, |x, y| Bumps.height(x, y)).unwrap();
        let mut e = truth.elevation().to_vec();
        for (k, h) in e.iter_mut().enumerate() {
            *h += 0.01
                + if (k / 100 + k % 100) % 2 == 0 {
                    0.002
                } else {
                    -0.002
                };
        }
        e[5050] = f32::NAN;
        let dem = Dem::new(100, 100, g, e).unwrap();
        let b = BudgetDems::new(&dem, &Bumps).unwrap();
        let k = 50 * 100 + 20;
        let at = |d: &Dem| f64::from(d.elevation()[k]) - f64::from(truth.elevation()[k]);
        assert!(
            (at(&b.truth_plus_low) - 0.01).abs() < 1e-4,
            "{}",
            at(&b.truth_plus_low)
        );
        assert!(at(&b.truth_plus_mid).abs() < 1e-4);
        assert!((at(&b.truth_plus_fine).abs() - 0.002).abs() < 1e-4);
        assert!(at(&b.truth_grid).abs() < 1e-6);
        assert!(b.truth_grid_holes.elevation()[5050].is_nan());
        assert!(b.truth_plus_high.elevation()[5050].is_nan());
        // The checkerboard does not follow the relief.
        assert!(b.fine_relief.1.abs() < 0.2, "{:?}", b.fine_relief);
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
