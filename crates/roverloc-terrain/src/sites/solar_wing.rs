//! The solar-wing condition of seed 002: the angle between the sunlight and the wing plane
//! must be at least 15° so that the wing charges at sunrise.
//!
//! Method: sun direction (world NED, unit vector towards the sun) from azimuth A (clockwise
//! from north) and elevation E: `s = (cos E cos A, cos E sin A, −sin E)`. The wing normal
//! `n_rover` (unit, rover frame, the face that must see the sun) rotates with the rover:
//! `n_world = R_world_rover·n_rover`. The angle between the ray and the wing plane is
//! `asin(s·n_world)`: positive when the lit face is the normal's face, 90° at normal incidence.
//!
//! Not here: the sun's direction from a date and a site (a lunar ephemeris); give the
//! azimuth and elevation.

/// Unit vector towards the sun (module doc).
pub fn sun_direction(azimuth: f64, elevation: f64) -> [f64; 3] {
    let (sa, ca) = azimuth.sin_cos();
    let (se, ce) = elevation.sin_cos();
    [ce * ca, ce * sa, -se]
}

/// Angle between the sunlight and the wing plane, radians, for the sines and cosines of yaw,
/// pitch and roll (`R = Rz·Ry·Rx`).
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn wing_sun_angle(
    sy: f64,
    cy: f64,
    sp: f64,
    cp: f64,
    sr: f64,
    cr: f64,
    n: &[f64; 3],
    s: &[f64; 3],
) -> f64 {
    let r = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ];
    let mut d = 0.0;
    for i in 0..3 {
        d += s[i] * (r[i][0] * n[0] + r[i][1] * n[1] + r[i][2] * n[2]);
    }
    d.clamp(-1.0, 1.0).asin()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn east_sun_on_a_left_wing_heading_south() {
        // Heading 180° (south): the left side (−y) faces east.
        let s = sun_direction(90f64.to_radians(), 0.0);
        let (sy, cy) = std::f64::consts::PI.sin_cos();
        let a = wing_sun_angle(sy, cy, 0.0, 1.0, 0.0, 1.0, &[0.0, -1.0, 0.0], &s);
        assert!((a.to_degrees() - 90.0).abs() < 1e-6, "{}", a.to_degrees());
        // Heading north: the wing faces west, the sun behind it.
        let b = wing_sun_angle(0.0, 1.0, 0.0, 1.0, 0.0, 1.0, &[0.0, -1.0, 0.0], &s);
        assert!((b.to_degrees() + 90.0).abs() < 1e-6);
        // Heading 165°: 75° off the wing plane… i.e. the ray is 75° from the plane.
        let (sy, cy) = 165f64.to_radians().sin_cos();
        let c = wing_sun_angle(sy, cy, 0.0, 1.0, 0.0, 1.0, &[0.0, -1.0, 0.0], &s);
        assert!((c.to_degrees() - 75.0).abs() < 1e-6, "{}", c.to_degrees());
    }
}
