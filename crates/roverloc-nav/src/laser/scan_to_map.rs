//! Laser odometry by scan-to-map matching (hector mapping's loop, Kohlbrecher et al. 2011),
//! optionally fused with wheel odometry in the planar EKF ([`super::ekf`]).
//!
//! Per scan, in file order:
//! 1. endpoints: the usable returns ([`LaserScan::points`], `min_range < r < max_range`);
//! 2. prediction of `T_map_laser`: with odometry, the EKF prediction by the odometry increment
//!    of the scan's own odometry pose (`u = mount⁻¹ (T_odom_robot(k−1)⁻¹ T_odom_robot(k)) mount`,
//!    the mount `T_robot_laser` read from the first scan); without, a constant-velocity guess
//!    (the last increment, `constant_velocity`) or the last pose;
//! 3. Gauss–Newton matching against the map ([`super::scan_matcher`]) from each start: the
//!    prediction, with odometry also the constant-velocity guess (the CSAIL odometry's heading
//!    is poor in fast turns), with `multiple_starts` also the last pose; the lowest mean map
//!    residual wins. When even that fit is worse than `retry_residual_ratio` × the running
//!    typical residual, starts turned by `rotation_starts` are tried and one replaces it when
//!    it fits better by `retry_margin` (a turn faster than the matcher's basin);
//! 4. with odometry, the match updates the EKF; a match the χ² gate rejects is still taken
//!    (an EKF reset, counted as `overruled`) when it fits the map better than the prediction
//!    by `fit_margin`: the map, not the odometry, judges a match (on Intel and CSAIL the odometry
//!    noise model would otherwise gate out good matches in turns and keep a wrong prediction);
//!    without odometry, the match is the pose;
//! 5. the scan is integrated into every map level when the pose moved more than
//!    `map_update_distance` or turned more than `map_update_angle` since the last integration
//!    (hector: 0.4 m / 0.9 rad) — between updates every scan is matched against the same
//!    map, so standing still does not drift.
//!
//! The first scan starts the map at the logged laser pose (the output frame is the log's
//! odometry frame at the first scan; the relation metric ignores it).
//!
//! Failure modes: a scan with too few points or a singular match keeps the prediction
//! (counted in [`OdometryStats`]); nothing panics on empty or all-max-range scans.

use nalgebra::Matrix3;

use super::Pose2;
use super::carmen::LaserScan;
use super::ekf::{EkfOptions, PlanarEkf, UpdateOutcome};
use super::occupancy_grid::{GridOptions, MultiResolutionGrid};
use super::scan_matcher::{MatcherOptions, match_scan, mean_residual};

/// Options of the odometry.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserOdometryOptions {
    /// The map.
    pub grid: GridOptions,
    /// The matcher.
    pub matcher: MatcherOptions,
    /// The filter (used with odometry).
    pub ekf: EkfOptions,
    /// Shortest range used, m.
    pub min_range: f64,
    /// Ranges at or beyond are no-returns, m.
    pub max_range: f64,
    /// Map integration after this translation since the last one, m.
    pub map_update_distance: f64,
    /// Map integration after this rotation since the last one, rad.
    pub map_update_angle: f64,
    /// Predict with the wheel odometry and fuse in the EKF.
    pub use_odometry: bool,
    /// Constant velocity: without odometry, predict by the last increment (else by the last
    /// pose); with odometry, also match from that guess.
    pub constant_velocity: bool,
    /// Scale on the matcher's covariance before the EKF update.
    pub match_covariance_scale: f64,
    /// Also match from the last pose, keeping the match with the lowest mean residual.
    pub multiple_starts: bool,
    /// A match the EKF gates out is still taken when its mean map residual is below the
    /// prediction's by more than this (the map, not the odometry, is the judge of a match).
    pub fit_margin: f64,
    /// Further starts: the first start turned by these angles, rad (fast turns).
    pub rotation_starts: Vec<f64>,
    /// Turned starts are tried when the best fit's mean residual exceeds this multiple of the
    /// running typical one.
    pub retry_residual_ratio: f64,
    /// A turned start's match replaces the best one only when its mean residual is lower by
    /// more than this.
    pub retry_margin: f64,
}

impl Default for LaserOdometryOptions {
    fn default() -> Self {
        Self {
            grid: GridOptions::default(),
            matcher: MatcherOptions::default(),
            ekf: EkfOptions::default(),
            min_range: 0.1,
            max_range: 50.0,
            map_update_distance: 0.4,
            map_update_angle: 0.9,
            use_odometry: true,
            constant_velocity: true,
            match_covariance_scale: 1.0,
            multiple_starts: false,
            fit_margin: 0.0,
            rotation_starts: vec![-0.5, -0.25, 0.25, 0.5],
            retry_residual_ratio: 1.5,
            retry_margin: 0.05,
        }
    }
}

/// Counters over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct OdometryStats {
    /// Scans processed.
    pub scans: usize,
    /// Scans matched.
    pub matched: usize,
    /// Scans not matched (too few points, singular): prediction kept.
    pub unmatched: usize,
    /// Matches gated out by the EKF.
    pub rejected: usize,
    /// EKF resets onto the match after repeated rejections.
    pub resets: usize,
    /// Gated-out matches accepted because they fit the map better than the prediction.
    pub overruled: usize,
    /// Scans whose match came from a turned start.
    pub turned_starts: usize,
    /// Map integrations.
    pub map_updates: usize,
}

/// The estimate after one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanEstimate {
    /// The laser pose in the map.
    pub T_map_laser: Pose2,
    /// The robot (odometry base) pose in the map: `T_map_laser ∘ mount⁻¹`.
    pub T_map_robot: Pose2,
    /// Whether the scan was matched.
    pub matched: bool,
    /// The EKF's verdict on the match (with odometry).
    pub outcome: Option<UpdateOutcome>,
    /// Whether the scan was integrated into the map.
    pub map_updated: bool,
}

/// The running odometry: map, filter, last poses.
#[derive(Debug, Clone)]
pub struct LaserOdometry {
    /// Options.
    pub options: LaserOdometryOptions,
    map: Option<MultiResolutionGrid>,
    ekf: PlanarEkf,
    T_robot_laser: Pose2,
    last_odom: Pose2,
    last_increment: Pose2,
    last_map_update: Pose2,
    typical_residual: f64,
    /// Counters.
    pub stats: OdometryStats,
}

impl LaserOdometry {
    /// A new, empty run.
    pub fn new(options: LaserOdometryOptions) -> Self {
        let ekf = PlanarEkf::new(Pose2::default(), Matrix3::zeros(), options.ekf.clone());
        Self {
            options,
            map: None,
            ekf,
            T_robot_laser: Pose2::default(),
            last_odom: Pose2::default(),
            last_increment: Pose2::default(),
            last_map_update: Pose2::default(),
            typical_residual: f64::NAN,
            stats: OdometryStats::default(),
        }
    }

    /// The laser mount `T_robot_laser` (from the first scan).
    pub fn mount(&self) -> Pose2 {
        self.T_robot_laser
    }

    /// The map (after the first scan).
    pub fn map(&self) -> Option<&MultiResolutionGrid> {
        self.map.as_ref()
    }

    fn integrate(&mut self, T_map_laser: Pose2, points: &[[f64; 2]]) {
        let map = self.map.as_mut().expect("map exists after the first scan");
        let world: Vec<[f64; 2]> = points.iter().map(|p| T_map_laser.transform(*p)).collect();
        map.update([T_map_laser.x, T_map_laser.y], &world);
        self.last_map_update = T_map_laser;
        self.stats.map_updates += 1;
    }

    /// Processes the next scan (file order).
    pub fn process(&mut self, scan: &LaserScan) -> ScanEstimate {
        let o = &self.options;
        let points = scan.points(o.min_range, o.max_range);
        let odom = Pose2::from_log(&scan.odom_pose);
        self.stats.scans += 1;
        if self.map.is_none() {
            let laser = Pose2::from_log(&scan.laser_pose);
            self.T_robot_laser = odom.between(&laser);
            self.map = Some(MultiResolutionGrid::new(o.grid.clone(), [laser.x, laser.y]));
            self.ekf = PlanarEkf::new(laser, Matrix3::zeros(), o.ekf.clone());
            self.last_odom = odom;
            self.integrate(laser, &points);
            return self.estimate(false, None, true);
        }
        let previous = self.ekf.state;
        // Candidate starts: the prediction (odometry or constant velocity) and the last pose;
        // the match with the lowest mean residual wins.
        let mut starts = Vec::with_capacity(3);
        if o.use_odometry {
            let u_robot = self.last_odom.between(&odom);
            let u = self
                .T_robot_laser
                .inverse()
                .compose(&u_robot)
                .compose(&self.T_robot_laser);
            self.ekf.predict(&u);
            starts.push(self.ekf.state);
            if o.constant_velocity {
                starts.push(previous.compose(&self.last_increment));
            }
        } else if o.constant_velocity {
            self.ekf.state = self.ekf.state.compose(&self.last_increment);
            starts.push(self.ekf.state);
        }
        if o.multiple_starts || starts.is_empty() {
            starts.push(previous);
        }
        let first = starts[0];
        self.last_odom = odom;
        let map = self.map.as_ref().expect("map exists");
        let best = |starts: &mut dyn Iterator<Item = Pose2>| {
            starts
                .filter_map(|s| match_scan(map, &points, s, &o.matcher))
                .min_by(|a, b| a.mean_residual.total_cmp(&b.mean_residual))
        };
        let mut result = best(&mut starts.iter().copied());
        // A fit much worse than usual: a fast turn may have left the prediction outside the
        // basin; try turned starts, and take one only when it fits clearly better.
        let typical = self.typical_residual;
        if let Some(r) = &result
            && !o.rotation_starts.is_empty()
            && typical.is_finite()
            && r.mean_residual > o.retry_residual_ratio * typical
        {
            let turned = o
                .rotation_starts
                .iter()
                .map(|&d| Pose2::new(first.x, first.y, first.theta + d));
            if let Some(t) = best(&mut turned.into_iter())
                && t.mean_residual < r.mean_residual - o.fit_margin.max(0.0) - o.retry_margin
            {
                self.stats.turned_starts += 1;
                result = Some(t);
            }
        }
        if let Some(r) = &result
            && r.mean_residual.is_finite()
        {
            self.typical_residual = if typical.is_finite() {
                typical + 0.05 * (r.mean_residual - typical)
            } else {
                r.mean_residual
            };
        }
        let (matched, outcome) = match &result {
            None => {
                self.stats.unmatched += 1;
                (false, None)
            }
            Some(r) if o.use_odometry => {
                let r_cov = r.covariance * o.match_covariance_scale;
                let predicted = self.ekf.state;
                let mut out = self.ekf.update(&r.T_map_laser, &r_cov);
                if let UpdateOutcome::Rejected(d2) = out
                    && r.mean_residual + o.fit_margin < mean_residual(map, &points, &predicted)
                {
                    // The map overrules the odometry: the match fits it clearly better than
                    // the prediction does (wheel slip, a bad odometry heading).
                    self.ekf.reset_to(&r.T_map_laser, &r_cov);
                    out = UpdateOutcome::Overruled(d2);
                }
                match out {
                    UpdateOutcome::Rejected(_) => self.stats.rejected += 1,
                    UpdateOutcome::Reset(_) => self.stats.resets += 1,
                    UpdateOutcome::Overruled(_) => self.stats.overruled += 1,
                    UpdateOutcome::Accepted(_) => {}
                }
                (true, Some(out))
            }
            Some(r) => {
                self.ekf.state = r.T_map_laser;
                (true, None)
            }
        };
        if matched {
            self.stats.matched += 1;
        }
        let now = self.ekf.state;
        self.last_increment = previous.between(&now);
        let moved = self.last_map_update.between(&now);
        let update = moved.x.hypot(moved.y) > self.options.map_update_distance
            || moved.theta.abs() > self.options.map_update_angle;
        if update && matched {
            self.integrate(now, &points);
        }
        self.estimate(matched, outcome, update && matched)
    }

    fn estimate(
        &self,
        matched: bool,
        outcome: Option<UpdateOutcome>,
        map_updated: bool,
    ) -> ScanEstimate {
        let T_map_laser = self.ekf.state;
        ScanEstimate {
            T_map_laser,
            T_map_robot: T_map_laser.compose(&self.T_robot_laser.inverse()),
            matched,
            outcome,
            map_updated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::simulate::{Room, flaser_scan};
    use super::*;

    fn scan_at(room: &Room, truth: &Pose2, odom: &Pose2, k: usize) -> LaserScan {
        flaser_scan(room, truth, odom, 181, k as f64 * 0.1, k + 1)
    }

    /// A drive through the simulated room with biased odometry (3 % scale, a heading drift):
    /// the scan-to-map odometry tracks the truth with and without the odometry prior.
    #[test]
    fn tracks_a_simulated_drive_with_and_without_odometry() {
        let room = Room::l_shaped_with_pillars();
        let truth: Vec<Pose2> = (0..120)
            .map(|k| {
                let s = k as f64 / 119.0;
                // Along the long leg, then a turn up into the short leg.
                if s < 0.6 {
                    Pose2::new(-1.0 + 12.0 * s, -0.8 + 0.5 * s, 0.2 * s)
                } else {
                    let a = (s - 0.6) / 0.4;
                    Pose2::new(6.2 - 3.0 * a, -0.5 + 4.5 * a, 0.12 + 1.9 * a)
                }
            })
            .collect();
        let mut odom = vec![truth[0]];
        for k in 1..truth.len() {
            let d = truth[k - 1].between(&truth[k]);
            let biased = Pose2::new(1.03 * d.x, d.y, d.theta + 0.004);
            odom.push(odom[k - 1].compose(&biased));
        }
        for use_odometry in [true, false] {
            let mut lo = LaserOdometry::new(LaserOdometryOptions {
                use_odometry,
                map_update_distance: 0.2,
                map_update_angle: 0.2,
                ..LaserOdometryOptions::default()
            });
            let mut worst: f64 = 0.0;
            for k in 0..truth.len() {
                let e = lo.process(&scan_at(&room, &truth[k], &odom[k], k));
                // The map starts at the first logged pose, which is the true one here.
                let d = (e.T_map_laser.x - truth[k].x).hypot(e.T_map_laser.y - truth[k].y);
                worst = worst.max(d);
            }
            // Measured: 0.058 m with odometry (the matcher's weak prior leans towards the 3 %
            // biased prediction where the room's long walls say little; 0.020 m without the
            // prior), 0.028 m without; the odometry alone ends 0.4 m off.
            assert!(worst < 0.08, "use_odometry {use_odometry}: worst {worst}");
            assert_eq!(lo.stats.unmatched, 0);
            assert!(lo.stats.map_updates > 10, "{:?}", lo.stats);
        }
    }

    #[test]
    fn empty_and_max_range_scans_keep_the_prediction() {
        let room = Room::l_shaped_with_pillars();
        let p = Pose2::new(1.0, 1.0, 0.0);
        let mut lo = LaserOdometry::new(LaserOdometryOptions::default());
        lo.process(&scan_at(&room, &p, &p, 0));
        let mut blind = scan_at(&room, &p, &Pose2::new(1.1, 1.0, 0.0), 1);
        blind.ranges.iter_mut().for_each(|r| *r = 81.83);
        let e = lo.process(&blind);
        assert!(!e.matched);
        assert!(
            (e.T_map_laser.x - 1.1).abs() < 1e-9,
            "odometry prediction kept"
        );
        let mut empty = blind.clone();
        empty.ranges.clear();
        empty.ranges.push(f64::NAN);
        assert!(!lo.process(&empty).matched);
        assert_eq!(lo.stats.unmatched, 2);
    }
}
