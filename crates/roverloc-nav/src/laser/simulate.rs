//! Simulated 2D laser scans for tests and benches: rooms made of wall segments, scans
//! ray-cast from known poses (exact ground truth for the matcher and the odometry).
//!
//! Method: for each beam, the nearest intersection of the ray with every segment (no noise;
//! callers add their own). Beam geometry as a CARMEN FLASER scan of `n` beams
//! ([`super::carmen::flaser_angle_increment`], centred on the laser x axis).
//!
//! Conventions: segments and poses in the map frame (m, rad counter-clockwise); returned
//! points in the laser frame (the built-in rooms keep their walls off the 5 cm cell borders, so
//! a test does not hinge on how a point exactly on a border rounds); a beam with no wall within `max_range` is `None` (a no-return).

use super::Pose2;
use super::carmen::{LaserMessage, LaserScan, LogPose, flaser_angle_increment};

/// A set of wall segments `[x0, y0, x1, y1]` in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// The walls.
    pub walls: Vec<[f64; 4]>,
}

impl Room {
    /// A closed polygon (consecutive vertices joined, last to first).
    pub fn polygon(vertices: &[[f64; 2]]) -> Self {
        let walls = (0..vertices.len())
            .map(|k| {
                let (a, b) = (vertices[k], vertices[(k + 1) % vertices.len()]);
                [a[0], a[1], b[0], b[1]]
            })
            .collect();
        Self { walls }
    }

    /// An L-shaped 12 × 8 m room with two square pillars and a short wall: enough structure
    /// to constrain x, y and heading everywhere.
    pub fn l_shaped_with_pillars() -> Self {
        let mut r = Self::polygon(&[
            [-2.013, -2.022],
            [10.018, -2.022],
            [10.018, 3.011],
            [5.027, 3.011],
            [5.027, 6.016],
            [-2.013, 6.016],
        ]);
        for (cx, cy, h) in [(4.012, 0.523, 0.31), (0.514, 4.021, 0.41)] {
            r.walls.extend(
                Self::polygon(&[
                    [cx - h, cy - h],
                    [cx + h, cy - h],
                    [cx + h, cy + h],
                    [cx - h, cy + h],
                ])
                .walls,
            );
        }
        r.walls.push([7.017, 3.011, 7.017, 1.5]);
        r
    }

    /// A straight corridor along x, `length` long and `width` wide, centred on the origin,
    /// open at both ends.
    pub fn corridor(length: f64, width: f64) -> Self {
        let (l, w) = (length / 2.0, width / 2.0);
        Self {
            walls: vec![[-l, -w, l, -w], [-l, w, l, w]],
        }
    }

    /// Distance along the ray from `o` in direction `d` (unit) to the nearest wall.
    pub fn ray_distance(&self, o: [f64; 2], d: [f64; 2]) -> Option<f64> {
        let mut best = f64::INFINITY;
        for w in &self.walls {
            let e = [w[2] - w[0], w[3] - w[1]];
            let den = d[0] * e[1] - d[1] * e[0];
            if den.abs() < 1e-12 {
                continue;
            }
            let q = [w[0] - o[0], w[1] - o[1]];
            let t = (q[0] * e[1] - q[1] * e[0]) / den;
            let u = (q[0] * d[1] - q[1] * d[0]) / den;
            if t > 1e-9 && (0.0..=1.0).contains(&u) && t < best {
                best = t;
            }
        }
        best.is_finite().then_some(best)
    }
}

/// Beam ranges of an `n`-beam scan from `T_map_laser` (`None`: no wall within `max_range`).
pub fn ray_cast_ranges(
    room: &Room,
    T_map_laser: &Pose2,
    n: usize,
    max_range: f64,
) -> Vec<Option<f64>> {
    let inc = flaser_angle_increment(n);
    let start = -0.5 * n.saturating_sub(1) as f64 * inc;
    (0..n)
        .map(|k| {
            let a = T_map_laser.theta + start + inc * k as f64;
            room.ray_distance([T_map_laser.x, T_map_laser.y], [a.cos(), a.sin()])
                .filter(|&r| r < max_range)
        })
        .collect()
}

/// The endpoints `p_laser` of an `n`-beam scan from `T_map_laser` (`None`: no return).
pub fn ray_cast_scan(
    room: &Room,
    T_map_laser: &Pose2,
    n: usize,
    max_range: f64,
) -> Vec<Option<[f64; 2]>> {
    let inc = flaser_angle_increment(n);
    let start = -0.5 * n.saturating_sub(1) as f64 * inc;
    ray_cast_ranges(room, T_map_laser, n, max_range)
        .into_iter()
        .enumerate()
        .map(|(k, r)| {
            let a = start + inc * k as f64;
            r.map(|r| [r * a.cos(), r * a.sin()])
        })
        .collect()
}

/// A FLASER-style scan of `beams` beams (1° or 0.5° spacing, centred on the laser x axis)
/// taken at `truth` in `room`, logging `odom` as both its laser and odometry pose; no-returns
/// as 81.83 m (the CARMEN maximum); stamped `timestamp`, line `line`.
pub fn flaser_scan(
    room: &Room,
    truth: &Pose2,
    odom: &Pose2,
    beams: usize,
    timestamp: f64,
    line: usize,
) -> LaserScan {
    let ranges = ray_cast_ranges(room, truth, beams, 30.0)
        .into_iter()
        .map(|r| r.unwrap_or(81.83))
        .collect();
    let inc = flaser_angle_increment(beams);
    let lp = LogPose {
        x: odom.x,
        y: odom.y,
        theta: odom.theta,
    };
    LaserScan {
        timestamp,
        ranges,
        start_angle: -0.5 * beams.saturating_sub(1) as f64 * inc,
        angle_increment: inc,
        max_range: None,
        laser_pose: lp,
        odom_pose: lp,
        message: LaserMessage::Flaser,
        line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_cast_hits_the_nearest_wall() {
        let room = Room::polygon(&[[-1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [-1.0, 1.0]]);
        let p = Pose2::new(0.0, 0.0, 0.0);
        let r = ray_cast_ranges(&room, &p, 181, 30.0);
        assert!((r[90].unwrap() - 3.0).abs() < 1e-12, "straight ahead");
        assert!((r[0].unwrap() - 1.0).abs() < 1e-12, "rightmost beam: −90°");
        assert!((r[180].unwrap() - 1.0).abs() < 1e-12);
        let pts = ray_cast_scan(
            &room,
            &Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            181,
            30.0,
        );
        assert!(
            (pts[90].unwrap()[0] - 1.0).abs() < 1e-12,
            "in the laser frame"
        );
        assert!(
            ray_cast_ranges(&room, &p, 181, 2.0)[90].is_none(),
            "beyond max range"
        );
    }
}
