//! Traverse generator: stations every few metres and the drive between them, settled on the
//! true terrain.
//!
//! Problem: a data set needs a plausible rover path (stations where images are taken, a
//! dense drive for odometry and trajectories) that stays on the DEM and avoids slopes the
//! rover would not drive.
//!
//! Method: headings follow a random walk, `ψ_k = ψ_{k−1} + N(0, σ_ψ)`, the stations lie
//! `spacing_m` apart along them, and the path is centred on the DEM. The rover drives straight
//! from station k−1 to k with the segment's heading (sampled every `step_m`), arrives with
//! that heading (the station's yaw) and turns in place at the station before the next
//! segment: at once, or in steps of at most `turn_step_deg` (at `turn_rate_deg_per_s`) so
//! that a camera sequence can follow the turn. Every sample is settled by [`crate::rover::rocker_bogie_settle`]. A path with a
//! station outside the DEM minus `edge_margin_m`, or a sample whose pitch or roll exceeds
//! `max_tilt_deg`, is rejected and re-drawn (up to [`MAX_ATTEMPTS`] times).
//!
//! Time stamps: driving at `speed_m_per_s`, `dwell_s` at each station (time 0 = arrival at
//! station 0).
//!
//! Conventions: world NED, yaw clockwise from north. Failure modes: [`TraverseError`].

use nalgebra::Vector2;
use rand::RngExt;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::rover::{SettleError, Settled, Suspension, rocker_bogie_settle, ypr_from_rotation};
use crate::scene::TraverseConfig;
use crate::terrain::HeightField;

/// Attempts before giving up on a feasible path.
pub const MAX_ATTEMPTS: usize = 200;

/// Errors of the traverse generator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TraverseError {
    /// No path of the requested shape stayed on the DEM with tolerable tilt.
    #[error(
        "no feasible traverse after {attempts} attempts (last problem: {last}); reduce traverse.stations or traverse.spacing_m, or raise traverse.max_tilt_deg"
    )]
    Infeasible {
        /// Attempts made.
        attempts: usize,
        /// What rejected the last attempt.
        last: String,
    },
    /// A settling failed for another reason than leaving the terrain.
    #[error(transparent)]
    Settle(#[from] SettleError),
}

/// One sample of the drive.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSample {
    /// Time, seconds.
    pub time_s: f64,
    /// Index of the segment (0 at station 0, k while driving from station k−1 to k or
    /// turning at station k).
    pub segment: usize,
    /// Plan position of the rover-frame origin, metres.
    pub xy: Vector2<f64>,
    /// Heading, radians.
    pub yaw: f64,
    /// True settled state.
    pub settled: Settled,
}

/// A station: where the rover stops to take images.
#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    /// Station number, from 0.
    pub index: usize,
    /// Arrival time, seconds.
    pub time_s: f64,
    /// Index of the arrival sample in [`Traverse::drive`].
    pub drive_index: usize,
    /// Plan position, metres.
    pub xy: Vector2<f64>,
    /// Heading, radians.
    pub yaw: f64,
    /// True settled state (`T_world_rover`, suspension angles).
    pub settled: Settled,
}

/// A traverse with its truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Traverse {
    /// Stations in driving order.
    pub stations: Vec<Station>,
    /// The drive, densely sampled, in time order (stations included).
    pub drive: Vec<DriveSample>,
}

fn tilt_ok(s: &Settled, max_tilt: f64) -> bool {
    let (_, p, r) = ypr_from_rotation(&s.T_world_rover.r());
    p.abs() <= max_tilt && r.abs() <= max_tilt
}

/// Generates a traverse on a terrain whose plan extent is `lo..hi` (metres).
///
/// # Errors
/// [`TraverseError::Infeasible`] when no attempt succeeds.
pub fn generate_traverse(
    cfg: &TraverseConfig,
    terrain: &dyn HeightField,
    suspension: &Suspension,
    extent: ([f64; 2], [f64; 2]),
    rng: &mut StdRng,
) -> Result<Traverse, TraverseError> {
    let sigma = cfg.heading_sigma_deg.to_radians();
    let turn = Normal::new(0.0, sigma.max(1e-12)).map_err(|_| TraverseError::Infeasible {
        attempts: 0,
        last: "invalid heading sigma".into(),
    })?;
    let max_tilt = cfg.max_tilt_deg.to_radians();
    let (lo, hi) = extent;
    let m = cfg.edge_margin_m;
    let mut last = String::from("none");
    for _ in 0..MAX_ATTEMPTS {
        // Headings of the segments (segment k ends at station k); station 0 faces segment 1.
        let n = cfg.stations;
        let mut yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let mut pts = vec![Vector2::zeros()];
        let mut yaws = vec![yaw];
        for _ in 1..n {
            yaw += turn.sample(rng);
            let p = pts[pts.len() - 1] + cfg.spacing_m * Vector2::new(yaw.cos(), yaw.sin());
            pts.push(p);
            yaws.push(yaw);
        }
        if n > 1 {
            yaws[0] = yaws[1];
        }
        // Centre the path on the DEM, with a random shift inside the slack.
        let bmin = pts
            .iter()
            .fold(Vector2::repeat(f64::INFINITY), |a, p| a.inf(p));
        let bmax = pts
            .iter()
            .fold(Vector2::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
        let centre = 0.5 * (bmin + bmax);
        let slack = Vector2::new(
            0.5 * ((hi[0] - lo[0]) - 2.0 * m - (bmax.x - bmin.x)),
            0.5 * ((hi[1] - lo[1]) - 2.0 * m - (bmax.y - bmin.y)),
        );
        if slack.x < 0.0 || slack.y < 0.0 {
            last = "the path does not fit inside the DEM minus the edge margin".into();
            continue;
        }
        let mid = Vector2::new(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
        let shift = mid - centre
            + Vector2::new(
                rng.random_range(-0.5..=0.5) * slack.x,
                rng.random_range(-0.5..=0.5) * slack.y,
            );
        pts.iter_mut().for_each(|p| *p += shift);
        match drive(cfg, terrain, suspension, &pts, &yaws, max_tilt) {
            Ok(t) => return Ok(t),
            Err(Rejected::Problem(p)) => last = p,
            Err(Rejected::Fatal(e)) => return Err(e.into()),
        }
    }
    Err(TraverseError::Infeasible {
        attempts: MAX_ATTEMPTS,
        last,
    })
}

enum Rejected {
    Problem(String),
    Fatal(SettleError),
}

fn settle(
    suspension: &Suspension,
    terrain: &dyn HeightField,
    xy: Vector2<f64>,
    yaw: f64,
    max_tilt: f64,
) -> Result<Settled, Rejected> {
    match rocker_bogie_settle(suspension, terrain, xy, yaw) {
        Ok(s) if tilt_ok(&s, max_tilt) => Ok(s),
        Ok(_) => Err(Rejected::Problem(format!(
            "tilt above the limit at ({:.2}, {:.2})",
            xy.x, xy.y
        ))),
        Err(SettleError::OffTerrain { .. }) => {
            Err(Rejected::Problem("a wheel left the DEM".into()))
        }
        Err(e) => Err(Rejected::Fatal(e)),
    }
}

/// Steps of a turn in place by `turn` radians when no step may exceed `max_step` (0 when
/// `max_step` is 0: the turn happens at once).
fn turn_steps(turn: f64, max_step: f64) -> usize {
    if max_step > 0.0 && turn != 0.0 {
        (turn.abs() / max_step - 1e-9).ceil().max(1.0) as usize
    } else {
        0
    }
}

fn drive(
    cfg: &TraverseConfig,
    terrain: &dyn HeightField,
    suspension: &Suspension,
    pts: &[Vector2<f64>],
    yaws: &[f64],
    max_tilt: f64,
) -> Result<Traverse, Rejected> {
    let mut drive = Vec::new();
    let mut stations = Vec::new();
    let mut time = 0.0;
    for k in 0..pts.len() {
        if k > 0 {
            // Turn in place at station k−1 to the segment heading, then drive straight.
            let (a, b) = (pts[k - 1], pts[k]);
            let yaw = yaws[k];
            let turn = yaw - yaws[k - 1];
            let m = turn_steps(turn, cfg.turn_step_deg.to_radians());
            let dt = if m > 0 {
                turn.abs().to_degrees() / cfg.turn_rate_deg_per_s / m as f64
            } else {
                0.0
            };
            for j in 1..m {
                time += dt;
                let turn_yaw = yaws[k - 1] + turn * (j as f64 / m as f64);
                let settled = settle(suspension, terrain, a, turn_yaw, max_tilt)?;
                drive.push(DriveSample {
                    time_s: time,
                    segment: k,
                    xy: a,
                    yaw: turn_yaw,
                    settled,
                });
            }
            time += dt;
            let len = (b - a).norm();
            let steps = (len / cfg.step_m - 1e-9).ceil().max(1.0) as usize;
            for s in 0..steps {
                let xy = a + (b - a) * (s as f64 / steps as f64);
                if s > 0 {
                    time += len / steps as f64 / cfg.speed_m_per_s;
                }
                let settled = settle(suspension, terrain, xy, yaw, max_tilt)?;
                drive.push(DriveSample {
                    time_s: time,
                    segment: k,
                    xy,
                    yaw,
                    settled,
                });
            }
            time += len / steps as f64 / cfg.speed_m_per_s;
        }
        let settled = settle(suspension, terrain, pts[k], yaws[k], max_tilt)?;
        stations.push(Station {
            index: k,
            time_s: time,
            drive_index: drive.len(),
            xy: pts[k],
            yaw: yaws[k],
            settled: settled.clone(),
        });
        drive.push(DriveSample {
            time_s: time,
            segment: k,
            xy: pts[k],
            yaw: yaws[k],
            settled,
        });
        time += cfg.dwell_s;
    }
    Ok(Traverse { stations, drive })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use roverloc_geom::rover::RoverModel;

    struct Wavy;
    impl HeightField for Wavy {
        fn height(&self, x: f64, y: f64) -> Option<f64> {
            (x.abs() <= 10.0 && y.abs() <= 10.0)
                .then(|| 0.1 * (0.7 * x).sin() + 0.05 * (1.3 * y).cos())
        }
    }

    #[test]
    fn stations_are_spaced_seeded_and_on_the_terrain() {
        let susp = Suspension::for_rover(&RoverModel::yutu2_like()).unwrap();
        let cfg = TraverseConfig {
            stations: 4,
            spacing_m: 2.0,
            step_m: 0.5,
            edge_margin_m: 3.0,
            ..TraverseConfig::default()
        };
        let ext = ([-10.0, -10.0], [10.0, 10.0]);
        let a = generate_traverse(&cfg, &Wavy, &susp, ext, &mut StdRng::seed_from_u64(4)).unwrap();
        let b = generate_traverse(&cfg, &Wavy, &susp, ext, &mut StdRng::seed_from_u64(4)).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.stations.len(), 4);
        for w in a.stations.windows(2) {
            assert!(((w[1].xy - w[0].xy).norm() - 2.0).abs() < 1e-9);
            assert!(w[1].time_s > w[0].time_s + cfg.dwell_s);
        }
        for s in &a.stations {
            assert!(s.xy.x.abs() <= 7.0 && s.xy.y.abs() <= 7.0);
            assert_eq!(a.drive[s.drive_index].xy, s.xy);
        }
        assert_eq!(a.drive.len(), 1 + 3 * (4 + 1));
        assert!(a.drive.windows(2).all(|w| w[1].time_s >= w[0].time_s));
        // Turning in steps: the same stations, no heading jump above the step, time for each.
        let stepped_cfg = TraverseConfig {
            turn_step_deg: 2.0,
            turn_rate_deg_per_s: 0.5,
            heading_sigma_deg: 30.0,
            ..cfg.clone()
        };
        let instant = TraverseConfig {
            heading_sigma_deg: 30.0,
            ..cfg.clone()
        };
        let c =
            generate_traverse(&instant, &Wavy, &susp, ext, &mut StdRng::seed_from_u64(9)).unwrap();
        let d = generate_traverse(
            &stepped_cfg,
            &Wavy,
            &susp,
            ext,
            &mut StdRng::seed_from_u64(9),
        )
        .unwrap();
        let xy = |t: &Traverse| t.stations.iter().map(|s| s.xy).collect::<Vec<_>>();
        assert_eq!(xy(&c), xy(&d));
        let max_jump = |t: &Traverse| {
            t.drive
                .windows(2)
                .map(|w| (w[1].yaw - w[0].yaw).abs())
                .fold(0.0, f64::max)
                .to_degrees()
        };
        assert!(max_jump(&c) > 5.0, "{}", max_jump(&c));
        assert!(max_jump(&d) <= 2.0 + 1e-9, "{}", max_jump(&d));
        let turned: f64 = d
            .stations
            .windows(2)
            .map(|w| (w[1].yaw - w[0].yaw).abs().to_degrees())
            .sum();
        let extra = (d.stations[3].time_s - d.stations[0].time_s)
            - (c.stations[3].time_s - c.stations[0].time_s);
        assert!(
            (extra - turned / 0.5).abs() < 1e-6,
            "{extra} vs {}",
            turned / 0.5
        );
        assert!(d.drive.windows(2).all(|w| w[1].time_s > w[0].time_s));
        // A path that cannot fit is reported.
        let big = TraverseConfig {
            stations: 30,
            spacing_m: 5.0,
            heading_sigma_deg: 0.0,
            ..cfg
        };
        assert!(matches!(
            generate_traverse(&big, &Wavy, &susp, ext, &mut StdRng::seed_from_u64(1)),
            Err(TraverseError::Infeasible { .. })
        ));
    }
}
