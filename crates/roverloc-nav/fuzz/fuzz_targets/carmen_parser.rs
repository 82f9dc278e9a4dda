//! Fuzz target: the CARMEN reader must return `Ok` or a `CarmenError`, never panic, on any
//! bytes (truncated lines, huge beam counts, NaN/inf fields, invalid UTF-8); a parsed log's
//! scans must give finite points and survive the odometry and the loop closure.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use roverloc_nav::laser::carmen::parse_carmen;
use roverloc_nav::laser::loop_closure::{LoopClosureOptions, close_loops};
use roverloc_nav::laser::scan_to_map::{LaserOdometry, LaserOdometryOptions};

fuzz_target!(|data: &[u8]| {
    let Ok(log) = parse_carmen(data, Path::new("fuzz.clf")) else {
        return;
    };
    let mut odometry = LaserOdometry::new(LaserOdometryOptions::default());
    let mut poses = Vec::new();
    for scan in log.scans.iter().take(64) {
        assert!(scan.points(0.1, 50.0).iter().all(|p| p[0].is_finite() && p[1].is_finite()));
        poses.push(odometry.process(scan).T_map_laser);
    }
    let n = poses.len();
    let _ = close_loops(&log.scans[..n], &poses, 0.1, 50.0, &LoopClosureOptions::default());
});
