//! Predicted against true settled attitude on random poses: the comparison behind
//! `roverloc bench predict` and the demo's `attitude_prediction_rms_deg`.
//!
//! Truth is the simulator's quasi-static rocker-bogie settling on the true terrain
//! (`roverloc_sim::rover::rocker_bogie_settle`); the predictions are `roverloc-terrain`'s
//! four-wheel (seed 002 eq. 16) and rocker-bogie models on a DEM (a stereo DEM, or a stand-in).
//! Poses are drawn uniformly in a ring (optionally a sector) around a centre with uniform
//! headings, from a seeded generator, so a run is reproducible. A pose the simulator cannot
//! settle (a wheel off the true terrain) is drawn again; one the prediction cannot handle (a
//! hole of the DEM under a wheel, off the DEM) counts as `failed` for that predictor.

use nalgebra::Vector2;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use roverloc_sim::rover::{Suspension, rocker_bogie_settle, ypr_from_rotation};
use roverloc_sim::terrain::HeightField;
use roverloc_terrain::dem::Dem;
use roverloc_terrain::settle::four_wheel::predict_four_wheel;
use roverloc_terrain::settle::rocker_bogie::predict_rocker_bogie;
use roverloc_terrain::settle::{Prediction, RoverGeometry, SettleError};
use serde_json::{Value, json};

/// Which attitude model predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttitudeModel {
    /// Seed 002's four-corner-wheel model.
    FourWheel,
    /// Six-wheel rocker-bogie settling.
    RockerBogie,
}

impl AttitudeModel {
    /// Predicts with this model.
    ///
    /// # Errors
    /// [`SettleError`] (holes, off the DEM, non-finite input).
    pub fn predict(
        self,
        dem: &Dem,
        geom: &RoverGeometry,
        x: f64,
        y: f64,
        yaw: f64,
        hw: usize,
    ) -> Result<Prediction, SettleError> {
        match self {
            Self::FourWheel => predict_four_wheel(dem, geom, x, y, yaw, hw),
            Self::RockerBogie => predict_rocker_bogie(dem, geom, x, y, yaw, hw),
        }
    }
}

/// Where the random poses are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSampling {
    /// Centre `(x, y)` of the ring, world metres.
    pub centre: [f64; 2],
    /// Inner and outer radius, metres.
    pub range_m: [f64; 2],
    /// Sector `(bearing, half width)`, radians (bearing from north, clockwise); `None`: all
    /// bearings.
    pub sector: Option<(f64, f64)>,
    /// Poses wanted.
    pub poses: usize,
    /// Generator seed.
    pub seed: u64,
}

/// One predictor of a comparison.
pub struct Predictor<'a> {
    /// The DEM it predicts on.
    pub dem: &'a Dem,
    /// The model.
    pub model: AttitudeModel,
}

/// One compared pose (degrees).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AttitudeSample {
    /// Pose `(x, y)`, world metres, and heading (degrees).
    pub x: f64,
    /// East, metres.
    pub y: f64,
    /// Heading, degrees.
    pub yaw_deg: f64,
    /// True pitch, degrees.
    pub true_pitch_deg: f64,
    /// True roll, degrees.
    pub true_roll_deg: f64,
    /// Predicted pitch, degrees (NaN when the prediction failed).
    pub pitch_deg: f64,
    /// Predicted roll, degrees (NaN when the prediction failed).
    pub roll_deg: f64,
}

/// Errors of one predictor over the poses (degrees).
#[derive(Debug, Default, Clone)]
pub struct AttitudeStats {
    /// Predicted − true pitch, degrees, per predicted pose.
    pub dp: Vec<f64>,
    /// Predicted − true roll, degrees.
    pub dr: Vec<f64>,
    /// Pitch error over its σ, where σ was given.
    pub zp: Vec<f64>,
    /// Roll error over its σ.
    pub zr: Vec<f64>,
    /// Poses the predictor could not handle.
    pub failed: usize,
    /// The compared poses.
    pub samples: Vec<AttitudeSample>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

impl AttitudeStats {
    /// RMS of the pitch error, degrees (`None` without predictions).
    pub fn rms_pitch_deg(&self) -> Option<f64> {
        (!self.dp.is_empty()).then(|| rms(&self.dp))
    }

    /// RMS of the roll error, degrees (`None` without predictions).
    pub fn rms_roll_deg(&self) -> Option<f64> {
        (!self.dr.is_empty()).then(|| rms(&self.dr))
    }

    /// Appends another run's errors (not its samples).
    pub fn extend(&mut self, o: &AttitudeStats) {
        self.dp.extend(&o.dp);
        self.dr.extend(&o.dr);
        self.zp.extend(&o.zp);
        self.zr.extend(&o.zr);
        self.failed += o.failed;
    }

    /// The summary object: counts, mean / RMS / mean |·| / max |·| per angle, RMS of error/σ.
    pub fn json(&self) -> Value {
        let abs = |v: &[f64]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
        let max = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let one = |v: &[f64]| {
            if v.is_empty() {
                Value::Null
            } else {
                json!({ "mean": mean(v), "rms": rms(v), "mean_abs": mean(&abs(v)), "max_abs": max(v) })
            }
        };
        json!({
            "n": self.dp.len(),
            "failed": self.failed,
            "pitch_deg": one(&self.dp),
            "roll_deg": one(&self.dr),
            "rms_error_over_sigma": if self.zp.is_empty() { Value::Null } else { json!({ "pitch": rms(&self.zp), "roll": rms(&self.zr) }) },
        })
    }
}

/// Draws `sampling.poses` settleable poses on `terrain` and compares every predictor with the
/// true attitude there (module doc). One [`AttitudeStats`] per predictor, in order.
pub fn compare_attitude(
    terrain: &dyn HeightField,
    susp: &Suspension,
    geom: &RoverGeometry,
    hw: usize,
    predictors: &[Predictor<'_>],
    sampling: &PoseSampling,
) -> Vec<AttitudeStats> {
    let mut stats: Vec<AttitudeStats> = predictors.iter().map(|_| Default::default()).collect();
    let mut rng = StdRng::seed_from_u64(sampling.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 7);
    let [r0, r1] = sampling.range_m;
    let (mut done, mut tries) = (0, 0);
    while done < sampling.poses && tries < 20 * sampling.poses {
        tries += 1;
        // Uniform in the ring's area.
        let range: f64 = rng.random_range(r0 * r0..r1 * r1);
        let range = range.sqrt();
        let bearing = match sampling.sector {
            Some((b, w)) => b + rng.random_range(-w..w),
            None => rng.random_range(0.0..std::f64::consts::TAU),
        };
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        let (x, y) = (
            sampling.centre[0] + range * bearing.cos(),
            sampling.centre[1] + range * bearing.sin(),
        );
        let Ok(truth) = rocker_bogie_settle(susp, terrain, Vector2::new(x, y), yaw) else {
            continue;
        };
        let (_, tp, tr) = ypr_from_rotation(&truth.T_world_rover.r());
        done += 1;
        for (p, s) in predictors.iter().zip(&mut stats) {
            let mut sample = AttitudeSample {
                x,
                y,
                yaw_deg: yaw.to_degrees(),
                true_pitch_deg: tp.to_degrees(),
                true_roll_deg: tr.to_degrees(),
                pitch_deg: f64::NAN,
                roll_deg: f64::NAN,
            };
            match p.model.predict(p.dem, geom, x, y, yaw, hw) {
                Ok(pr) => {
                    let (ep, er) = ((pr.pitch - tp).to_degrees(), (pr.roll - tr).to_degrees());
                    s.dp.push(ep);
                    s.dr.push(er);
                    sample.pitch_deg = pr.pitch.to_degrees();
                    sample.roll_deg = pr.roll.to_degrees();
                    if let (Some(sp), Some(sr)) = (pr.sigma_pitch, pr.sigma_roll)
                        && sp > 0.0
                        && sr > 0.0
                    {
                        s.zp.push(ep / sp.to_degrees());
                        s.zr.push(er / sr.to_degrees());
                    }
                }
                Err(_) => s.failed += 1,
            }
            s.samples.push(sample);
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_geom::rover::RoverModel;
    use roverloc_terrain::dem::Georef;
    use roverloc_terrain::settle::SuspensionOptions;
    use roverloc_terrain::settle::clearance::default_half_window;

    /// A tilted plane: `h = a x + b y`.
    struct Plane(f64, f64);
    impl HeightField for Plane {
        fn height(&self, x: f64, y: f64) -> Option<f64> {
            (x.abs() < 6.0 && y.abs() < 6.0).then_some(self.0 * x + self.1 * y)
        }
    }

    #[test]
    fn on_a_plane_both_models_match_the_settled_truth_and_holes_count_as_failed() {
        let rover = RoverModel::yutu2_like();
        let susp = Suspension::for_rover(&rover).unwrap();
        let geom = RoverGeometry::from_model(&rover, &SuspensionOptions::default()).unwrap();
        let cell = 0.02;
        let hw = default_half_window(cell);
        let plane = Plane(0.08, -0.05);
        let g = Georef {
            north_edge: 5.0,
            west_edge: -5.0,
            cell,
        };
        let dem = Dem::from_fn(500, 500, g, |x, y| plane.height(x, y)).unwrap();
        // The same DEM with the eastern half missing.
        let mut e = dem.elevation().to_vec();
        for r in 0..500 {
            for c in 250..500 {
                e[r * 500 + c] = f32::NAN;
            }
        }
        let holed = Dem::new(500, 500, g, e).unwrap();
        let sampling = PoseSampling {
            centre: [0.0, 0.0],
            range_m: [1.0, 3.0],
            sector: None,
            poses: 40,
            seed: 3,
        };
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
                dem: &holed,
                model: AttitudeModel::RockerBogie,
            },
        ];
        let s = compare_attitude(&plane, &susp, &geom, hw, &preds, &sampling);
        assert_eq!(s[0].dp.len(), 40);
        // On a plane the rocker-bogie model gives the plane's attitude (the f32 DEM costs
        // < 1e-3°); the four-wheel model's roll, a tangent ratio of eq. 16, couples with the
        // pitch to second order (≈ 0.01° at these 3–5° tilts).
        assert!(s[1].rms_pitch_deg().unwrap() < 2e-3, "{:?}", s[1].json());
        assert!(s[1].rms_roll_deg().unwrap() < 2e-3, "{:?}", s[1].json());
        assert!(s[0].rms_pitch_deg().unwrap() < 2e-3, "{:?}", s[0].json());
        assert!(s[0].rms_roll_deg().unwrap() < 0.05, "{:?}", s[0].json());
        // The plane really tilts the rover (the test is not trivially zero).
        let tilt = s[0]
            .samples
            .iter()
            .map(|p| p.true_pitch_deg.abs())
            .fold(0.0, f64::max);
        assert!(tilt > 2.0, "{tilt}");
        // Poses over the hole fail, the others are predicted.
        assert!(s[2].failed > 5 && s[2].failed < 40, "{}", s[2].failed);
        assert_eq!(s[2].dp.len() + s[2].failed, 40);
        assert!(s[2].samples.iter().any(|p| p.pitch_deg.is_nan()));
        // Deterministic for a seed.
        let again = compare_attitude(&plane, &susp, &geom, hw, &preds[..1], &sampling);
        assert_eq!(again[0].dp, s[0].dp);
    }
}
