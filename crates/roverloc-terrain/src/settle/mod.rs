//! Rover–terrain settling on a DEM: the attitude, belly clearance and suspension angles a
//! rover takes at a plan position and heading, with σ propagated from the DEM σ.
//!
//! | model | file | source |
//! |---|---|---|
//! | four corner wheels (seed 002 eq. 16, β = 35.3° for the built-in rover) | [`four_wheel`] | Ma et al. (seed 002 §4.3), ALGORITHMS.md §2.7 |
//! | six-wheel rocker-bogie, quasi-static, lowest supported configuration | [`rocker_bogie`] | the kinematics ACE bounds (Otsu et al. 2020, FIELD-ANCHORS.md) |
//! | belly clearance against the local terrain maximum | [`clearance`] | — |
//!
//! Conventions (`docs/CONVENTIONS.md`): world NED, elevation up `h = −z_world`, yaw clockwise
//! from north seen from above, pitch positive nose-up, roll positive right side down,
//! `R_world_rover = Rz(yaw)·Ry(pitch)·Rx(roll)`. The rover geometry comes from the rig
//! ([`RoverGeometry::from_model`]); what the rig does not carry (suspension pivots, belly box,
//! wheel width) comes from [`SuspensionOptions`].
//!
//! Failure modes: [`SettleError`] — a wheel or the belly off the DEM or over a hole, a
//! non-finite input, a wheel layout the model cannot use.

pub mod clearance;
pub mod four_wheel;
pub mod rocker_bogie;

use nalgebra::Vector3;
use roverloc_geom::rover::RoverModel;
use serde::Serialize;

/// Errors of the settling models.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettleError {
    /// A wheel (index in the rover's wheel order; corners A–D = 0–3 for the four-wheel model)
    /// needs DEM samples off the raster or on a hole.
    #[error("wheel {wheel} is off the DEM or over a hole")]
    WheelOffDem {
        /// Wheel index.
        wheel: usize,
    },
    /// The belly footprint leaves the DEM or covers a hole.
    #[error("the belly footprint is off the DEM or over a hole")]
    BellyOffDem,
    /// A non-finite position or heading.
    #[error("non-finite rover position or heading")]
    NonFinite,
    /// The wheel layout cannot carry the model.
    #[error("rover geometry: {0}")]
    Geometry(&'static str),
}

/// What the rig does not say about the chassis (metres, rover frame).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SuspensionOptions {
    /// Wheel width.
    pub wheel_width_m: f64,
    /// Bogie pivot above the middle/rear wheel centres (midway between them).
    pub bogie_pivot_above_m: f64,
    /// Rocker pivot above the mean wheel-centre height (at `x = (x_front + 2 x_bogie)/3`).
    pub rocker_pivot_above_m: f64,
    /// Belly box: forward extent from the body centre.
    pub belly_front_m: f64,
    /// Belly box: rearward extent from the body centre.
    pub belly_rear_m: f64,
    /// Belly box: half width.
    pub belly_half_width_m: f64,
    /// Belly bottom above the wheel contact plane on flat ground.
    pub belly_height_m: f64,
    /// Contact-patch smoothing of the rocker-bogie wheel support: the DEM height under each
    /// footprint sample is the σ-weighted Gaussian mean of the DEM cells within 2× this
    /// scale (metres; 0: the bilinear DEM height, as the max of raw samples).
    pub contact_smoothing_m: f64,
}

impl Default for SuspensionOptions {
    /// The built-in rover's chassis (assumed values, the same as the simulator's
    /// `Suspension::for_rover`): 0.15 m wide wheels, bogie pivot 0.10 m and rocker pivot
    /// 0.20 m above the wheel centres, belly 1.0 m × 0.6 m, 0.25 m above the ground; no
    /// contact-patch smoothing (on rocky ground it flattens real relief more than it
    /// filters a stereo DEM's correlated error; it pays on DEMs with cell-scale white noise).
    fn default() -> Self {
        Self {
            wheel_width_m: 0.15,
            bogie_pivot_above_m: 0.10,
            rocker_pivot_above_m: 0.20,
            belly_front_m: 0.5,
            belly_rear_m: 0.5,
            belly_half_width_m: 0.3,
            belly_height_m: 0.25,
            contact_smoothing_m: 0.0,
        }
    }
}

/// The rover geometry the settling models use (rover frame, metres).
#[derive(Debug, Clone, PartialEq)]
pub struct RoverGeometry {
    /// L/2 of the corner wheels.
    pub half_wheelbase: f64,
    /// W/2 of the corner wheels.
    pub half_track: f64,
    /// Rover-frame z of the wheel contacts on flat ground (the body origin is this far above).
    pub contact_z: f64,
    /// Wheel radius.
    pub wheel_radius: f64,
    /// Wheel width.
    pub wheel_width: f64,
    /// Six wheel centres at rest (front-left, front-right, middle-left, middle-right,
    /// rear-left, rear-right), if the rover has six wheels.
    pub wheel_centres: Option<[Vector3<f64>; 6]>,
    /// Left rocker pivot (x, z).
    pub rocker_pivot_xz: [f64; 2],
    /// Left bogie pivot (x, z) at rest.
    pub bogie_pivot_xz: [f64; 2],
    /// Belly box x range `[rear, front]`.
    pub belly_x: [f64; 2],
    /// Belly half width.
    pub belly_half_width: f64,
    /// Belly bottom height above the contact plane.
    pub belly_height: f64,
    /// Contact-patch smoothing scale of the wheel support, metres
    /// ([`SuspensionOptions::contact_smoothing_m`]).
    pub contact_smoothing: f64,
}

impl RoverGeometry {
    /// From a rig's wheels (`RoverModel::wheels`: contacts in the rover frame, radius) and
    /// the chassis options.
    ///
    /// # Errors
    /// [`SettleError::Geometry`] for fewer than 4 wheels, a non-positive wheelbase, track or
    /// radius, or non-finite / non-positive chassis options.
    pub fn from_model(rover: &RoverModel, opts: &SuspensionOptions) -> Result<Self, SettleError> {
        let c = &rover.wheels.contacts;
        if c.len() < 4 || !c.len().is_multiple_of(2) {
            return Err(SettleError::Geometry("need an even number (≥ 4) of wheels"));
        }
        let g = rover.corner_geometry();
        let r = rover.wheels.radius;
        let finite = c.iter().flatten().all(|v| v.is_finite());
        if !(finite && g.half_wheelbase > 0.0 && g.half_track > 0.0 && r > 0.0) {
            return Err(SettleError::Geometry(
                "corner wheels need a positive wheelbase, track and radius",
            ));
        }
        let o = opts;
        let pos = [
            o.wheel_width_m,
            o.belly_front_m + o.belly_rear_m,
            o.belly_half_width_m,
            o.belly_height_m,
        ];
        if !(pos.iter().all(|v| v.is_finite() && *v > 0.0)
            && o.bogie_pivot_above_m.is_finite()
            && o.rocker_pivot_above_m.is_finite()
            && o.contact_smoothing_m.is_finite()
            && o.contact_smoothing_m >= 0.0)
        {
            return Err(SettleError::Geometry(
                "chassis options must be finite and the sizes positive",
            ));
        }
        let contact_z = c.iter().map(|p| p[2]).sum::<f64>() / c.len() as f64;
        let (mut wheel_centres, mut rp, mut bp) = (None, [0.0; 2], [0.0; 2]);
        if c.len() == 6 {
            let w: [Vector3<f64>; 6] =
                std::array::from_fn(|k| Vector3::new(c[k][0], c[k][1], c[k][2] - r));
            let ordered =
                (0..3).all(|k| w[2 * k + 1].y > w[2 * k].y) && w[0].x > w[2].x && w[2].x > w[4].x;
            if ordered {
                let (f, m, rr) = (w[0], w[2], w[4]);
                let xb = 0.5 * (m.x + rr.x);
                let zb = 0.5 * (m.z + rr.z) - o.bogie_pivot_above_m;
                let xp = (f.x + 2.0 * xb) / 3.0;
                let zp = (f.z + m.z + rr.z) / 3.0 - o.rocker_pivot_above_m;
                wheel_centres = Some(w);
                rp = [xp, zp];
                bp = [xb, zb];
            }
        }
        Ok(Self {
            half_wheelbase: g.half_wheelbase,
            half_track: g.half_track,
            contact_z,
            wheel_radius: r,
            wheel_width: o.wheel_width_m,
            wheel_centres,
            rocker_pivot_xz: rp,
            bogie_pivot_xz: bp,
            belly_x: [-o.belly_rear_m, o.belly_front_m],
            belly_half_width: o.belly_half_width_m,
            belly_height: o.belly_height_m,
            contact_smoothing: o.contact_smoothing_m,
        })
    }

    /// The plan radius that holds every wheel footprint and the belly, metres.
    pub fn plan_radius(&self) -> f64 {
        let wheels = match &self.wheel_centres {
            Some(w) => w
                .iter()
                .map(|p| (p.x.abs() + self.wheel_radius).hypot(p.y.abs() + 0.5 * self.wheel_width))
                .fold(0.0, f64::max),
            None => self.half_wheelbase.hypot(self.half_track),
        };
        let belly = self.belly_x[0]
            .abs()
            .max(self.belly_x[1].abs())
            .hypot(self.belly_half_width);
        wheels.max(belly)
    }
}

/// A predicted rover state on the DEM.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// Pitch, radians (positive nose-up).
    pub pitch: f64,
    /// Roll, radians (positive right side down).
    pub roll: f64,
    /// World z of the rover-frame origin (down), metres.
    pub z_world: f64,
    /// Smallest vertical distance between the belly bottom and the local terrain maximum,
    /// metres ([`clearance`]).
    pub clearance_m: f64,
    /// σ of pitch from the DEM σ, radians (`None` without a σ raster).
    pub sigma_pitch: Option<f64>,
    /// σ of roll from the DEM σ, radians.
    pub sigma_roll: Option<f64>,
    /// Rocker angles `[left, right]`, radians (rocker-bogie only).
    pub rocker: Option<[f64; 2]>,
    /// Bogie angles `[left, right]` relative to the rockers, radians (rocker-bogie only).
    pub bogie: Option<[f64; 2]>,
    /// Largest wheel-centre height misfit against its support, metres (rocker-bogie only).
    pub contact_residual_m: Option<f64>,
}

/// `R = Rz(yaw)·Ry(pitch)·Rx(roll)` as a matrix.
pub fn rotation_from_ypr(yaw: f64, pitch: f64, roll: f64) -> nalgebra::Matrix3<f64> {
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    nalgebra::Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_rover_geometry() {
        let g = RoverGeometry::from_model(&RoverModel::yutu2_like(), &SuspensionOptions::default())
            .unwrap();
        assert!((g.half_track.atan2(g.half_wheelbase).to_degrees() - 35.3).abs() < 0.05);
        assert!(g.wheel_centres.is_some());
        assert!((g.contact_z - 0.45).abs() < 1e-12);
        let r = rotation_from_ypr(0.3, -0.2, 0.1);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        // Pitch up raises the nose: the forward axis gets a negative (up) z.
        assert!(rotation_from_ypr(0.0, 0.1, 0.0)[(2, 0)] < 0.0);
        // Roll positive: the right axis (y) points down (positive z).
        assert!(rotation_from_ypr(0.0, 0.0, 0.1)[(2, 1)] > 0.0);
        let mut four = RoverModel::yutu2_like();
        four.wheels.contacts.truncate(3);
        assert!(RoverGeometry::from_model(&four, &SuspensionOptions::default()).is_err());
        let bad = SuspensionOptions {
            belly_height_m: -1.0,
            ..Default::default()
        };
        assert!(RoverGeometry::from_model(&RoverModel::yutu2_like(), &bad).is_err());
    }
}
