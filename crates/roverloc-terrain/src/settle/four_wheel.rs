//! Seed 002's four-corner-wheel attitude (Ma et al., eq. 16; ALGORITHMS.md §2.7).
//!
//! Problem: pitch and roll of a rover whose centre is at plan position O = (x, y) with
//! heading γy, from the DEM alone.
//!
//! Method: the corner wheels A (front-left), B (front-right), C (rear-left), D (rear-right)
//! lie at `O + d·(cos(γy ∓ β), sin(γy ∓ β))` and `O + d·(cos(γy + π ± β), …)` (d the corner
//! distance, `tan β = (W/2)/(L/2)`; β = 35.3° for the built-in rover). Their elevations `h`
//! (up) are bilinear samples of the DEM (the seed's kriging is one option there; bilinear
//! between cell centres is used here and in the search). With pair means
//! `h_AB = (h_A + h_B)/2` etc. and the midpoints L and W apart on the plan:
//!
//! ```text
//! tan γp = (h_AB − h_CD)/L = ((h_A + h_B) − (h_C + h_D))·(1/(4·L/2))
//! tan γr = (h_AC − h_BD)/W = ((h_A + h_C) − (h_B + h_D))·(1/(4·W/2))
//! ```
//!
//! (the seed's signs for z down; here nose-up and right-side-down are positive). σ from the
//! DEM σ at the four contacts (independent): `σ(tan γp) = √(σ_A² + σ_B² + σ_C² + σ_D²)/(4·L/2)`,
//! `σ(γp) = σ(tan γp)·cos² γp`, likewise for roll. The body's reference point above the
//! contact centre is at `h_ref = mean(h_A … h_D)`, which sets the clearance
//! ([`super::clearance`]).
//!
//! Assumptions (the seed's): equal loads, rigid body, wheels as points, no suspension; a
//! rocker-bogie rover deviates where one wheel sits on a bump ([`super::rocker_bogie`]).
//!
//! Failure modes: [`SettleError::WheelOffDem`] (wheel 0–3 = A–D) when a contact needs a cell
//! off the DEM or a hole; [`SettleError::BellyOffDem`]; [`SettleError::NonFinite`].

use super::clearance::{belly_samples, clearance_at};
use super::{Prediction, RoverGeometry, SettleError};
use crate::dem::Dem;

/// Plan offsets (world x north, y east) of the corners A, B, C, D for a heading.
pub fn corner_plan_offsets(geom: &RoverGeometry, yaw: f64) -> [[f64; 2]; 4] {
    let (s, c) = yaw.sin_cos();
    let (l, w) = (geom.half_wheelbase, geom.half_track);
    [[l, -w], [l, w], [-l, -w], [-l, w]].map(|[fx, fy]| [c * fx - s * fy, s * fx + c * fy])
}

/// `(tan pitch, tan roll)` from the corner elevations (module doc); the one expression the
/// search and the per-pose model share.
#[inline]
pub fn corner_tangents(h: [f64; 4], geom: &RoverGeometry) -> (f64, f64) {
    let kp = 0.25 / geom.half_wheelbase;
    let kr = 0.25 / geom.half_track;
    let tp = ((h[0] + h[1]) - (h[2] + h[3])) * kp;
    let tr = ((h[0] + h[2]) - (h[1] + h[3])) * kr;
    (tp, tr)
}

/// The reference elevation of the body (mean of the corners).
#[inline]
pub fn corner_reference(h: [f64; 4]) -> f64 {
    ((h[0] + h[1]) + (h[2] + h[3])) * 0.25
}

/// σ of (pitch, roll) from the DEM σ at the four corners (module doc), given the predicted
/// tangents; `None` without a σ raster or where a σ is unknown.
pub fn four_wheel_sigma(
    dem: &Dem,
    geom: &RoverGeometry,
    x: f64,
    y: f64,
    yaw: f64,
    tan_pitch: f64,
    tan_roll: f64,
) -> Option<(f64, f64)> {
    let off = corner_plan_offsets(geom, yaw);
    let mut var = 0.0;
    for o in off {
        var += dem.sample_sigma(x + o[0], y + o[1])?.powi(2);
    }
    let n = var.sqrt();
    Some((
        n * 0.25 / geom.half_wheelbase / (1.0 + tan_pitch * tan_pitch),
        n * 0.25 / geom.half_track / (1.0 + tan_roll * tan_roll),
    ))
}

/// Four-wheel attitude at plan position `(x, y)`, heading `yaw` (module doc); `hw` is the
/// clearance window half width in cells.
///
/// # Errors
/// [`SettleError`].
pub fn predict_four_wheel(
    dem: &Dem,
    geom: &RoverGeometry,
    x: f64,
    y: f64,
    yaw: f64,
    hw: usize,
) -> Result<Prediction, SettleError> {
    if !(x.is_finite() && y.is_finite() && yaw.is_finite()) {
        return Err(SettleError::NonFinite);
    }
    let off = corner_plan_offsets(geom, yaw);
    let mut h = [0.0; 4];
    for k in 0..4 {
        h[k] = dem
            .sample(x + off[k][0], y + off[k][1])
            .ok_or(SettleError::WheelOffDem { wheel: k })?;
    }
    let (tp, tr) = corner_tangents(h, geom);
    let h_ref = corner_reference(h);
    let samples = belly_samples(geom, dem.cell(), hw);
    let clearance = clearance_at(dem, geom, &samples, hw, x, y, yaw, tp, tr, h_ref);
    if clearance.is_nan() {
        return Err(SettleError::BellyOffDem);
    }
    let (pitch, roll) = (tp.atan(), tr.atan());
    let (sigma_pitch, sigma_roll) = match four_wheel_sigma(dem, geom, x, y, yaw, tp, tr) {
        Some((a, b)) => (Some(a), Some(b)),
        None => (None, None),
    };
    // Origin of the rover frame: contact_z below… i.e. above the reference point along the
    // body z axis (up is −z).
    let r = super::rotation_from_ypr(yaw, pitch, roll);
    let z_world = -h_ref - r[(2, 2)] * geom.contact_z;
    Ok(Prediction {
        pitch,
        roll,
        z_world,
        clearance_m: clearance,
        sigma_pitch,
        sigma_roll,
        rocker: None,
        bogie: None,
        contact_residual_m: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;
    use crate::settle::SuspensionOptions;
    use roverloc_geom::rover::RoverModel;

    #[test]
    fn corners_follow_beta() {
        let geom =
            RoverGeometry::from_model(&RoverModel::yutu2_like(), &SuspensionOptions::default())
                .unwrap();
        let d = geom.half_wheelbase.hypot(geom.half_track);
        let beta = geom.half_track.atan2(geom.half_wheelbase);
        let yaw = 2.0;
        let off = corner_plan_offsets(&geom, yaw);
        // Seed eq. 16 corner placement: A at γy − β, B at γy + β, C at γy + π + β, D at γy + π − β.
        let want = [
            yaw - beta,
            yaw + beta,
            yaw + std::f64::consts::PI + beta,
            yaw + std::f64::consts::PI - beta,
        ];
        for k in 0..4 {
            assert!((off[k][0] - d * want[k].cos()).abs() < 1e-12);
            assert!((off[k][1] - d * want[k].sin()).abs() < 1e-12);
        }
        let g = Georef {
            north_edge: 3.0,
            west_edge: -3.0,
            cell: 0.02,
        };
        let dem = Dem::from_fn(300, 300, g, |_, _| Some(0.0)).unwrap();
        assert_eq!(
            predict_four_wheel(&dem, &geom, 2.9, 0.0, 0.0, 4),
            Err(SettleError::WheelOffDem { wheel: 0 })
        );
        assert_eq!(
            predict_four_wheel(&dem, &geom, f64::NAN, 0.0, 0.0, 4),
            Err(SettleError::NonFinite)
        );
        let p = predict_four_wheel(&dem, &geom, 0.0, 0.0, 0.0, 4).unwrap();
        assert!((p.clearance_m - 0.25).abs() < 1e-9 && p.pitch == 0.0 && p.roll == 0.0);
        assert!((p.z_world + 0.45).abs() < 1e-9);
    }
}
