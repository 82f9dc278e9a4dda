//! Quasi-static settling of a six-wheel rocker-bogie rover on the DEM (the kinematics that
//! ACE bounds: Otsu et al. 2020, "Fast approximate clearance evaluation for rovers with
//! articulated suspension systems", FIELD-ANCHORS.md).
//!
//! Problem: the attitude, body height, rocker and bogie angles and belly clearance of a
//! rocker-bogie rover whose frame origin is at plan position `(x, y)` with heading `yaw`.
//!
//! Method: each wheel is a disc of radius r and width w; at a plan position its centre rests
//! at the **lowest height that does not penetrate the terrain**,
//! `z_c = max_{s, l} [h(p + s·fwd + l·lat) + √(r² − s²)]`, over samples of its footprint
//! (`s` every DEM cell along the wheel, `l ∈ {−w/2, 0, w/2}`). `h` is the *contact-patch
//! height*: with [`super::SuspensionOptions::contact_smoothing_m`] `= ρ > 0`, the Gaussian
//! (scale ρ), 1/σ²-weighted mean of the DEM cells within 2ρ of the sample (the local
//! weighted least-squares fit of a constant; it reproduces linear ground exactly away from
//! holes), with `ρ = 0` the bilinear DEM height. The max of raw noisy samples is biased up
//! and as noisy as one sample; on a stereo DEM the high-frequency DEM error, not the model,
//! dominates the attitude error (the demo's `attitude_prediction.error_budget`). Per side, in the
//! vertical plane along the heading, the bogie (middle and rear wheels, pivot B) takes the
//! angle of the line through its two wheel centres; the rocker (front wheel and B, body
//! pivot P) the angle of the line from B to the front wheel; the differential sets the body
//! pitch to the mean of the two rocker angles, the roll to `asin((P_left − P_right)/track)`
//! and the body height to the pivots' mean. Wheel plan positions depend on the articulation,
//! so the solution is iterated to a fixed point (≤ 30 iterations, change < 1e-9). The same
//! model (and pivot geometry, [`super::SuspensionOptions`]) is the simulator's ground truth;
//! here it runs on a DEM with holes and σ.
//!
//! σ of pitch and roll: the 2 × 6 Jacobian of the final pose step with respect to the six
//! wheel support heights (central differences, 0.1 mm) times the σ of each support (the σ
//! of the contact-patch height at its supporting sample), cells independent.
//!
//! Conventions: wheel order front-left, front-right, middle-left, middle-right, rear-left,
//! rear-right; rocker angle: front wheel up relative to the body; bogie angle: middle wheel up
//! relative to the rocker.
//!
//! Failure modes: [`SettleError::WheelOffDem`], [`SettleError::BellyOffDem`],
//! [`SettleError::Geometry`] (not six ordered wheels), [`SettleError::NonFinite`].

use nalgebra::{Vector2, Vector3};

use super::clearance::{belly_samples, clearance_at};
use super::{Prediction, RoverGeometry, SettleError, rotation_from_ypr};
use crate::dem::Dem;

#[inline]
fn rot2(a: f64, v: Vector2<f64>) -> Vector2<f64> {
    let (s, c) = a.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

fn rot_y(a: f64, v: Vector3<f64>) -> Vector3<f64> {
    let (s, c) = a.sin_cos();
    Vector3::new(c * v.x + s * v.z, v.y, -s * v.x + c * v.z)
}

/// Wheel centres (rover frame) for rocker angles and bogie angles `[left, right]`.
pub fn articulated_centres(
    geom: &RoverGeometry,
    w: &[Vector3<f64>; 6],
    rocker: [f64; 2],
    bogie: [f64; 2],
) -> [Vector3<f64>; 6] {
    let mut out = *w;
    for side in 0..2 {
        let y = w[side].y;
        let p = Vector3::new(geom.rocker_pivot_xz[0], y, geom.rocker_pivot_xz[1]);
        let b = Vector3::new(geom.bogie_pivot_xz[0], y, geom.bogie_pivot_xz[1]);
        let b_art = p + rot_y(rocker[side], b - p);
        out[side] = p + rot_y(rocker[side], w[side] - p);
        let ab = rocker[side] + bogie[side];
        out[2 + side] = b_art + rot_y(ab, w[2 + side] - b);
        out[4 + side] = b_art + rot_y(ab, w[4 + side] - b);
    }
    out
}

/// The smallest σ a cell's weight assumes, metres (a σ of 0 would take all the weight).
const SIGMA_FLOOR_M: f64 = 1e-4;

/// Contact-patch height at plan `q`: the Gaussian (scale `rho`), 1/σ²-weighted mean of the
/// DEM cells whose centres lie within `2 rho`, and its σ (`√Σ wₖ²σₖ²/Σ wₖ`, cells
/// independent). Holes inside the window are skipped; `q` itself must have a bilinear
/// height (so holes fail as without smoothing). `rho = 0`: the bilinear height and σ.
fn patch_height(dem: &Dem, q: Vector2<f64>, rho: f64) -> Option<(f64, Option<f64>)> {
    let h0 = dem.sample(q.x, q.y)?;
    if rho <= 0.0 {
        return Some((h0, dem.sample_sigma(q.x, q.y)));
    }
    let (gr, gc) = dem.grid_coords(q.x, q.y);
    let reach = 2.0 * rho / dem.cell();
    let (r0, r1) = ((gr - reach).ceil().max(0.0), (gr + reach).floor());
    let (c0, c1) = ((gc - reach).ceil().max(0.0), (gc + reach).floor());
    let (r1, c1) = (
        (r1 as usize).min(dem.rows() - 1),
        (c1 as usize).min(dem.cols() - 1),
    );
    let inv2 = 0.5 / (rho / dem.cell()).powi(2);
    let sig = dem.sigma();
    let (mut sw, mut swh, mut sw2s2) = (0.0, 0.0, 0.0);
    for r in r0 as usize..=r1 {
        for c in c0 as usize..=c1 {
            let h = f64::from(dem.at(r, c));
            if !h.is_finite() {
                continue;
            }
            let d2 = (r as f64 - gr).powi(2) + (c as f64 - gc).powi(2);
            if d2 > reach * reach {
                continue;
            }
            let s = sig.map_or(1.0, |s| f64::from(s[r * dem.cols() + c]));
            let s = if s.is_finite() {
                s.max(SIGMA_FLOOR_M)
            } else {
                1.0
            };
            let w = (-d2 * inv2).exp() / (s * s);
            sw += w;
            swh += w * h;
            sw2s2 += w * w * s * s;
        }
    }
    if sw <= 0.0 {
        return Some((h0, dem.sample_sigma(q.x, q.y)));
    }
    Some((swh / sw, sig.map(|_| sw2s2.sqrt() / sw)))
}

/// Resting height of a wheel centre at plan `p` and the σ of the DEM at its support.
fn wheel_support(
    dem: &Dem,
    p: Vector2<f64>,
    fwd: Vector2<f64>,
    geom: &RoverGeometry,
) -> Option<(f64, Option<f64>)> {
    let (radius, width) = (geom.wheel_radius, geom.wheel_width);
    let lat = Vector2::new(-fwd.y, fwd.x);
    let n = (((2.0 * radius) / dem.cell()).ceil() as usize).max(4) | 1;
    let mut best = (f64::NEG_INFINITY, None);
    for a in 0..n {
        let s = radius * (2.0 * a as f64 / (n - 1) as f64 - 1.0);
        let lift = (radius * radius - s * s).max(0.0).sqrt();
        for l in [-0.5 * width, 0.0, 0.5 * width] {
            let q = p + s * fwd + l * lat;
            let (h, sg) = patch_height(dem, q, geom.contact_smoothing)?;
            if h + lift > best.0 {
                best = (h + lift, sg);
            }
        }
    }
    Some(best)
}

/// One pose step: `(pitch, roll, mean pivot height, rocker, bogie)` from the wheels' along-
/// track positions and support heights (module doc).
fn pose_from_supports(
    geom: &RoverGeometry,
    w: &[Vector3<f64>; 6],
    along: &[f64; 6],
    support: &[f64; 6],
) -> (f64, f64, f64, [f64; 2], [f64; 2]) {
    let n2 = |v: &Vector3<f64>| Vector2::new(v.x, -v.z);
    let pn = Vector2::new(geom.rocker_pivot_xz[0], -geom.rocker_pivot_xz[1]);
    let bn = Vector2::new(geom.bogie_pivot_xz[0], -geom.bogie_pivot_xz[1]);
    let ang = |v: Vector2<f64>| v.y.atan2(v.x);
    let (mut phi_r, mut phi_b, mut pivot_up) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    for side in 0..2 {
        let f = Vector2::new(along[side], support[side]);
        let m = Vector2::new(along[2 + side], support[2 + side]);
        let r = Vector2::new(along[4 + side], support[4 + side]);
        let (f0, m0, r0) = (n2(&w[side]), n2(&w[2 + side]), n2(&w[4 + side]));
        let pb = ang(m - r) - ang(m0 - r0);
        let b = m + rot2(pb, bn - m0);
        let pr = ang(f - b) - ang(f0 - bn);
        pivot_up[side] = (f + rot2(pr, pn - f0)).y;
        phi_r[side] = pr;
        phi_b[side] = pb;
    }
    let pitch = 0.5 * (phi_r[0] + phi_r[1]);
    let track = w[1].y - w[0].y;
    let roll = ((pivot_up[0] - pivot_up[1]) / track)
        .clamp(-1.0, 1.0)
        .asin();
    (
        pitch,
        roll,
        0.5 * (pivot_up[0] + pivot_up[1]),
        [phi_r[0] - pitch, phi_r[1] - pitch],
        [phi_b[0] - phi_r[0], phi_b[1] - phi_r[1]],
    )
}

/// Rocker-bogie settling at plan position `(x, y)` (the rover-frame origin), heading `yaw`;
/// `hw` is the clearance window half width in cells (module doc).
///
/// # Errors
/// [`SettleError`].
pub fn predict_rocker_bogie(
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
    let w = geom.wheel_centres.ok_or(SettleError::Geometry(
        "the rocker-bogie model needs six wheels ordered front/middle/rear, left before right",
    ))?;
    let xy = Vector2::new(x, y);
    let fwd = Vector2::new(yaw.cos(), yaw.sin());
    let pmid_body = Vector3::new(
        geom.rocker_pivot_xz[0],
        0.5 * (w[0].y + w[1].y),
        geom.rocker_pivot_xz[1],
    );
    let (mut rocker, mut bogie) = ([0.0; 2], [0.0; 2]);
    let (mut pitch, mut roll, mut tz) = (0.0, 0.0, 0.0);
    let mut support = [0.0; 6];
    let mut sigma = [None; 6];
    let mut along = [0.0; 6];
    let place = |rocker, bogie, pitch: f64, roll: f64, tz: f64| {
        let r = rotation_from_ypr(yaw, pitch, roll);
        let t = Vector3::new(x, y, tz);
        articulated_centres(geom, &w, rocker, bogie).map(|c| r * c + t)
    };
    for _ in 0..30 {
        let centres = place(rocker, bogie, pitch, roll, tz);
        for k in 0..6 {
            let p = Vector2::new(centres[k].x, centres[k].y);
            let (s, sg) =
                wheel_support(dem, p, fwd, geom).ok_or(SettleError::WheelOffDem { wheel: k })?;
            support[k] = s;
            sigma[k] = sg;
            along[k] = (p - xy).dot(&fwd);
        }
        let (p, r, up_mid, rk, bg) = pose_from_supports(geom, &w, &along, &support);
        let new_tz = -up_mid - (rotation_from_ypr(yaw, p, r) * pmid_body).z;
        let change = (p - pitch).abs()
            + (r - roll).abs()
            + (new_tz - tz).abs()
            + (rk[0] - rocker[0]).abs()
            + (bg[0] - bogie[0]).abs()
            + (bg[1] - bogie[1]).abs();
        (pitch, roll, tz, rocker, bogie) = (p, r, new_tz, rk, bg);
        if change < 1e-9 {
            break;
        }
    }
    // Final contact misfit.
    let centres = place(rocker, bogie, pitch, roll, tz);
    let mut residual: f64 = 0.0;
    for k in 0..6 {
        let p = Vector2::new(centres[k].x, centres[k].y);
        let (s, _) =
            wheel_support(dem, p, fwd, geom).ok_or(SettleError::WheelOffDem { wheel: k })?;
        residual = residual.max((-centres[k].z - s).abs());
    }
    let r = rotation_from_ypr(yaw, pitch, roll);
    let h_ref = -(r * Vector3::new(0.0, 0.0, geom.contact_z)).z - tz;
    let samples = belly_samples(geom, dem.cell(), hw);
    let clearance = clearance_at(
        dem,
        geom,
        &samples,
        hw,
        x,
        y,
        yaw,
        pitch.tan(),
        roll.tan(),
        h_ref,
    );
    if clearance.is_nan() {
        return Err(SettleError::BellyOffDem);
    }
    let sig: Option<Vec<f64>> = sigma.iter().copied().collect();
    let (sigma_pitch, sigma_roll) = match sig {
        Some(s) => {
            let d = 1e-4;
            let (mut vp, mut vr) = (0.0, 0.0);
            for k in 0..6 {
                let (mut hi, mut lo) = (support, support);
                hi[k] += d;
                lo[k] -= d;
                let a = pose_from_supports(geom, &w, &along, &hi);
                let b = pose_from_supports(geom, &w, &along, &lo);
                vp += ((a.0 - b.0) / (2.0 * d) * s[k]).powi(2);
                vr += ((a.1 - b.1) / (2.0 * d) * s[k]).powi(2);
            }
            (Some(vp.sqrt()), Some(vr.sqrt()))
        }
        None => (None, None),
    };
    Ok(Prediction {
        pitch,
        roll,
        z_world: tz,
        clearance_m: clearance,
        sigma_pitch,
        sigma_roll,
        rocker: Some(rocker),
        bogie: Some(bogie),
        contact_residual_m: Some(residual),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;
    use crate::settle::SuspensionOptions;
    use roverloc_geom::rover::RoverModel;

    fn noisy_plane(sigma: f64, seed: u64) -> (Dem, Dem) {
        use rand::rngs::StdRng;
        use rand::{RngExt, SeedableRng};
        let g = Georef {
            north_edge: 3.0,
            west_edge: -3.0,
            cell: 0.02,
        };
        let plane = |x: f64, y: f64| 0.5 + 0.07 * x - 0.04 * y + 0.01 * (1.3 * x).sin();
        let clean = Dem::from_fn(300, 300, g, |x, y| Some(plane(x, y))).unwrap();
        let mut rng = StdRng::seed_from_u64(seed);
        // Box–Muller normals.
        let mut normal = || {
            let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let e: Vec<f32> = clean
            .elevation()
            .iter()
            .map(|h| (f64::from(*h) + sigma * normal()) as f32)
            .collect();
        let sig = vec![sigma as f32; e.len()];
        let noisy = Dem::new(300, 300, g, e).unwrap().with_sigma(sig).unwrap();
        (clean, noisy)
    }

    #[test]
    fn contact_patch_smoothing_keeps_smooth_ground_and_filters_dem_noise() {
        let raw =
            RoverGeometry::from_model(&RoverModel::yutu2_like(), &SuspensionOptions::default())
                .unwrap();
        let smooth = RoverGeometry {
            contact_smoothing: 0.04,
            ..raw.clone()
        };
        let (clean, noisy) = noisy_plane(0.005, 11);
        // Smooth ground: the patch mean of a near-linear surface is its value; both supports
        // give the same attitude (≪ 0.01°).
        let (mut e_raw, mut e_smooth, mut z_smooth) = (0.0, 0.0, 0.0);
        let n = 40;
        for k in 0..n {
            let a = k as f64 * 0.7;
            let (x, y, yaw) = (0.8 * a.cos(), 0.8 * (1.3 * a).sin(), a);
            let t = predict_rocker_bogie(&clean, &raw, x, y, yaw, 4).unwrap();
            let ts = predict_rocker_bogie(&clean, &smooth, x, y, yaw, 4).unwrap();
            assert!((t.pitch - ts.pitch).abs() < 2e-4 && (t.roll - ts.roll).abs() < 2e-4);
            let pr = predict_rocker_bogie(&noisy, &raw, x, y, yaw, 4).unwrap();
            let ps = predict_rocker_bogie(&noisy, &smooth, x, y, yaw, 4).unwrap();
            e_raw += (pr.pitch - t.pitch).powi(2) + (pr.roll - t.roll).powi(2);
            e_smooth += (ps.pitch - t.pitch).powi(2) + (ps.roll - t.roll).powi(2);
            // The propagated σ follows the error it describes.
            let sp = ps.sigma_pitch.unwrap().hypot(ps.sigma_roll.unwrap());
            z_smooth += ((ps.pitch - t.pitch).powi(2) + (ps.roll - t.roll).powi(2)) / (sp * sp);
        }
        // 5 mm white DEM noise: the σ-weighted patch halves the attitude error at least.
        assert!(e_smooth < 0.25 * e_raw, "{e_smooth} {e_raw}");
        let z = (z_smooth / n as f64).sqrt();
        assert!(z > 0.3 && z < 3.0, "{z}");
        // A hole under a wheel still fails with smoothing.
        let mut e = noisy.elevation().to_vec();
        for r in 0..300 {
            for c in 0..150 {
                e[r * 300 + c] = f32::NAN;
            }
        }
        let holed = Dem::new(300, 300, noisy.georef(), e).unwrap();
        assert!(matches!(
            predict_rocker_bogie(&holed, &smooth, 0.0, 0.0, 0.0, 4),
            Err(SettleError::WheelOffDem { .. })
        ));
    }

    #[test]
    fn a_bump_under_the_front_left_wheel() {
        let geom =
            RoverGeometry::from_model(&RoverModel::yutu2_like(), &SuspensionOptions::default())
                .unwrap();
        let g = Georef {
            north_edge: 2.0,
            west_edge: -2.0,
            cell: 0.02,
        };
        let dem = Dem::from_fn(200, 200, g, |x, y| {
            Some(if (x - 0.6).abs() < 0.3 && (y + 0.425).abs() < 0.2 {
                0.1
            } else {
                0.0
            })
        })
        .unwrap();
        let p = predict_rocker_bogie(&dem, &geom, 0.0, 0.0, 0.0, 4).unwrap();
        let rk = p.rocker.unwrap();
        assert!(rk[0] > 0.02 && (rk[0] + rk[1]).abs() < 1e-9, "{rk:?}");
        assert!(p.pitch > 0.0 && p.roll > 0.0, "{} {}", p.pitch, p.roll);
        assert!(p.contact_residual_m.unwrap() < 0.01);
        let mut four = RoverModel::yutu2_like();
        four.wheels.contacts.drain(2..4);
        let g4 = RoverGeometry::from_model(&four, &SuspensionOptions::default()).unwrap();
        assert!(matches!(
            predict_rocker_bogie(&dem, &g4, 0.0, 0.0, 0.0, 4),
            Err(SettleError::Geometry(_))
        ));
        assert!(matches!(
            predict_rocker_bogie(&dem, &geom, 1.5, 0.0, 0.0, 4),
            Err(SettleError::WheelOffDem { .. })
        ));
    }
}
