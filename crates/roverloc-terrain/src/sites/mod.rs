//! Sleep-site search and ranking (seed 002 §4.3 and beyond).
//!
//! Problem: find every DEM cell × heading where the parked rover meets the attitude limits
//! set by the solar wing and the heat loop (seed 002: yaw 161°–169°, pitch −4°–14°, roll
//! −2°–1.5°), the belly clearance, slope and roughness limits and the solar-wing sun condition,
//! then rank those sites by what operations care about.
//!
//! | step | file |
//! |---|---|
//! | the limits (TOML, degrees at the edge) and their validation | this file |
//! | slope and roughness of the rover-sized plane fit at every cell | [`plane_fit`] |
//! | solar-wing angle to the sun | [`solar_wing`] |
//! | full search over cells × headings, and its brute-force reference | [`search`] |
//! | path cost over a traversability grid (Dijkstra) | [`path`] |
//! | ranking and top-k | [`rank`] |
//!
//! Failure modes: [`SitesError`] — limits with min > max or non-finite, a rover larger than
//! the DEM, a bad heading step. Cells off the DEM, too close to its edge or over holes are
//! masked in the output, never an error.

pub mod path;
pub mod plane_fit;
pub mod rank;
pub mod search;
pub mod solar_wing;

use serde::{Deserialize, Serialize};

use crate::settle::SettleError;

/// Errors of the site search.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SitesError {
    /// A limit range with min > max, or a non-finite limit.
    #[error("limits: {field} = [{min}, {max}] (needs finite min ≤ max)")]
    BadRange {
        /// The field name in the limits file.
        field: &'static str,
        /// Min.
        min: f64,
        /// Max.
        max: f64,
    },
    /// A scalar limit out of its domain.
    #[error("limits: {field} = {value} ({why})")]
    BadValue {
        /// The field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// No cell of the DEM can hold the rover.
    #[error(
        "the rover (needs {need_rows} × {need_cols} cells around its centre) is larger than the DEM ({rows} × {cols} cells)"
    )]
    RoverLargerThanDem {
        /// Rows needed.
        need_rows: usize,
        /// Columns needed.
        need_cols: usize,
        /// DEM rows.
        rows: usize,
        /// DEM columns.
        cols: usize,
    },
    /// The rover geometry does not fit the model.
    #[error(transparent)]
    Settle(#[from] SettleError),
    /// The start position is off the DEM.
    #[error("the start position ({x}, {y}) is off the DEM")]
    StartOffDem {
        /// x.
        x: f64,
        /// y.
        y: f64,
    },
}

/// Site limits as written in `limits.toml` (degrees and metres; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Yaw window `[min, max]`, degrees clockwise from north (max − min ≤ 360; write
    /// `[350, 370]` for a window across north).
    pub yaw_deg: [f64; 2],
    /// Heading step within the window, degrees.
    pub yaw_step_deg: f64,
    /// Pitch window, degrees (nose-up positive).
    pub pitch_deg: [f64; 2],
    /// Roll window, degrees (right side down positive).
    pub roll_deg: [f64; 2],
    /// Smallest belly clearance, metres.
    pub min_clearance_m: f64,
    /// Largest slope of the rover-sized plane fit, degrees (also the driving limit).
    pub max_slope_deg: f64,
    /// Largest RMS residual of the rover-sized plane fit, metres (also the driving limit).
    pub max_roughness_m: f64,
    /// Smallest angle between the sunlight and the solar-wing plane, degrees (seed 002: 15°).
    pub min_wing_sun_angle_deg: f64,
    /// Solar-wing normal in the rover frame (the face that must see the sun).
    pub wing_normal_rover: [f64; 3],
    /// Sun azimuth, degrees clockwise from north (with `sun_elevation_deg`; without a sun the
    /// wing condition is not applied).
    pub sun_azimuth_deg: Option<f64>,
    /// Sun elevation above the horizon, degrees.
    pub sun_elevation_deg: Option<f64>,
}

impl Default for Limits {
    /// Seed 002's limits; clearance 0.10 m, slope 15°, roughness 0.05 m (assumed); wing normal
    /// out of the rover's left side (−y), which faces east at the seed's headings.
    fn default() -> Self {
        Self {
            yaw_deg: [161.0, 169.0],
            yaw_step_deg: 1.0,
            pitch_deg: [-4.0, 14.0],
            roll_deg: [-2.0, 1.5],
            min_clearance_m: 0.10,
            max_slope_deg: 15.0,
            max_roughness_m: 0.05,
            min_wing_sun_angle_deg: 15.0,
            wing_normal_rover: [0.0, -1.0, 0.0],
            sun_azimuth_deg: None,
            sun_elevation_deg: None,
        }
    }
}

/// Validated limits in radians (what the search uses).
#[derive(Debug, Clone, PartialEq)]
pub struct SiteLimits {
    /// Headings to try, radians.
    pub headings: Vec<f64>,
    /// Pitch window, radians.
    pub pitch: [f64; 2],
    /// Roll window, radians.
    pub roll: [f64; 2],
    /// `tan` of the pitch window (the search compares tangents: same order, no `atan`).
    pub tan_pitch: [f64; 2],
    /// `tan` of the roll window.
    pub tan_roll: [f64; 2],
    /// Smallest clearance, metres.
    pub min_clearance: f64,
    /// Largest slope, radians.
    pub max_slope: f64,
    /// Largest roughness, metres.
    pub max_roughness: f64,
    /// Sun direction (world NED, unit, towards the sun) and the smallest wing angle (rad).
    pub sun: Option<([f64; 3], f64)>,
    /// Unit wing normal, rover frame.
    pub wing_normal: [f64; 3],
}

impl Limits {
    /// Checks the limits and converts them.
    ///
    /// # Errors
    /// [`SitesError::BadRange`] / [`SitesError::BadValue`] naming the field.
    pub fn validate(&self) -> Result<SiteLimits, SitesError> {
        let range = |field: &'static str, r: [f64; 2], lo: f64, hi: f64| {
            if r.iter().all(|v| v.is_finite()) && r[0] <= r[1] && r[0] >= lo && r[1] <= hi {
                Ok([r[0].to_radians(), r[1].to_radians()])
            } else {
                Err(SitesError::BadRange {
                    field,
                    min: r[0],
                    max: r[1],
                })
            }
        };
        range("yaw_deg", self.yaw_deg, -720.0, 720.0)?;
        if self.yaw_deg[1] - self.yaw_deg[0] > 360.0 {
            return Err(SitesError::BadRange {
                field: "yaw_deg",
                min: self.yaw_deg[0],
                max: self.yaw_deg[1],
            });
        }
        let pitch = range("pitch_deg", self.pitch_deg, -89.0, 89.0)?;
        let roll = range("roll_deg", self.roll_deg, -89.0, 89.0)?;
        let pos = |field: &'static str, v: f64, why: &'static str| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(SitesError::BadValue {
                    field,
                    value: v,
                    why,
                })
            }
        };
        let step = pos("yaw_step_deg", self.yaw_step_deg, "must be positive")?;
        let n = ((self.yaw_deg[1] - self.yaw_deg[0]) / step + 1e-9).floor() as usize + 1;
        if n > 3600 {
            return Err(SitesError::BadValue {
                field: "yaw_step_deg",
                value: step,
                why: "gives more than 3600 headings",
            });
        }
        let mut headings: Vec<f64> = (0..n)
            .map(|k| (self.yaw_deg[0] + k as f64 * step).to_radians())
            .collect();
        // A full circle: the last heading repeats the first.
        if n > 1 && (self.yaw_deg[0] + (n - 1) as f64 * step - self.yaw_deg[0] - 360.0).abs() < 1e-9
        {
            headings.pop();
        }
        if !(self.min_clearance_m.is_finite()) {
            return Err(SitesError::BadValue {
                field: "min_clearance_m",
                value: self.min_clearance_m,
                why: "must be finite",
            });
        }
        let max_slope = pos("max_slope_deg", self.max_slope_deg, "must be positive")?;
        if max_slope >= 90.0 {
            return Err(SitesError::BadValue {
                field: "max_slope_deg",
                value: max_slope,
                why: "must be below 90",
            });
        }
        let max_roughness = pos("max_roughness_m", self.max_roughness_m, "must be positive")?;
        let nrm = self.wing_normal_rover;
        let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        if !(len.is_finite() && len > 0.0) {
            return Err(SitesError::BadValue {
                field: "wing_normal_rover",
                value: len,
                why: "needs a finite non-zero vector",
            });
        }
        let sun = match (self.sun_azimuth_deg, self.sun_elevation_deg) {
            (None, None) => None,
            (Some(az), Some(el)) => {
                if !(az.is_finite() && el.is_finite() && (-90.0..=90.0).contains(&el)) {
                    return Err(SitesError::BadRange {
                        field: "sun_azimuth_deg/sun_elevation_deg",
                        min: az,
                        max: el,
                    });
                }
                let a = self.min_wing_sun_angle_deg;
                if !(a.is_finite() && (-90.0..=90.0).contains(&a)) {
                    return Err(SitesError::BadValue {
                        field: "min_wing_sun_angle_deg",
                        value: a,
                        why: "must be within [-90, 90]",
                    });
                }
                Some((
                    solar_wing::sun_direction(az.to_radians(), el.to_radians()),
                    a.to_radians(),
                ))
            }
            _ => {
                return Err(SitesError::BadValue {
                    field: "sun_azimuth_deg/sun_elevation_deg",
                    value: f64::NAN,
                    why: "give both or neither",
                });
            }
        };
        Ok(SiteLimits {
            headings,
            pitch,
            roll,
            tan_pitch: [pitch[0].tan(), pitch[1].tan()],
            tan_roll: [roll[0].tan(), roll[1].tan()],
            min_clearance: self.min_clearance_m,
            max_slope: max_slope.to_radians(),
            max_roughness,
            sun,
            wing_normal: [nrm[0] / len, nrm[1] / len, nrm[2] / len],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_defaults_and_errors() {
        let l = Limits::default().validate().unwrap();
        assert_eq!(l.headings.len(), 9);
        assert!((l.headings[8].to_degrees() - 169.0).abs() < 1e-9);
        let full = Limits {
            yaw_deg: [0.0, 360.0],
            ..Default::default()
        }
        .validate()
        .unwrap();
        assert_eq!(full.headings.len(), 360);
        let bad = Limits {
            pitch_deg: [5.0, -4.0],
            ..Default::default()
        };
        assert_eq!(
            bad.validate(),
            Err(SitesError::BadRange {
                field: "pitch_deg",
                min: 5.0,
                max: -4.0
            })
        );
        let bad = Limits {
            roll_deg: [f64::NAN, 1.0],
            ..Default::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(SitesError::BadRange {
                field: "roll_deg",
                ..
            })
        ));
        let bad = Limits {
            yaw_step_deg: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(SitesError::BadValue {
                field: "yaw_step_deg",
                ..
            })
        ));
        let bad = Limits {
            sun_azimuth_deg: Some(90.0),
            ..Default::default()
        };
        assert!(bad.validate().is_err());
    }
}
