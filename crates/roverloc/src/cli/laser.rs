//! `roverloc laser LOG.clf[.xz] --out TRAJ.txt`: 2D laser odometry by scan-to-map matching
//! on a multi-resolution occupancy grid, fused with the log's wheel odometry in an EKF
//! ([`roverloc_nav::laser`]); writes `timestamp x y theta` per scan (the format of
//! `../shared/bench/laser/README.md`), the finest map as a PNG, and with `--relations` the
//! Kümmerle et al. 2009 relation error (the same numbers as `metric.py`).
//!
//! ```text
//! roverloc laser ../shared/data/laser/intel.clf.xz --out intel.txt --json
//! roverloc laser ../shared/data/laser/mit-csail.clf.xz --out csail.txt --no-odometry \
//!     --relations ../shared/data/laser/mit-csail.relations
//! python ../shared/bench/laser/metric.py intel.txt ../shared/data/laser/intel.relations
//! ```
//!
//! Timing: the CPU time of the per-scan loop on this thread (`/proc/thread-self/schedstat`;
//! wall time where that is unavailable), parsing and decompression excluded, as in
//! `run_peers.py`; real-time factor = log duration / that time.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use roverloc_image::GrayU8;
use roverloc_image::io::write_png_u8;
use roverloc_nav::laser::Pose2;
use roverloc_nav::laser::carmen::{CarmenLog, read_carmen};
use roverloc_nav::laser::loop_closure::{
    LoopClosureOptions, LoopClosureResult, close_loops, map_from_scans,
};
use roverloc_nav::laser::occupancy_grid::MultiResolutionGrid;
use roverloc_nav::laser::relation_metric::{RelationError, evaluate, read_relations};
use roverloc_nav::laser::scan_to_map::{LaserOdometry, LaserOdometryOptions, OdometryStats};
use serde_json::json;

use super::output::write_atomic;

/// Arguments of `roverloc laser`.
#[derive(Args, Debug)]
pub struct LaserArgs {
    /// CARMEN log (.clf, or .clf.xz).
    #[arg(value_name = "LOG")]
    carmen_log: PathBuf,
    /// Output trajectory: `timestamp x y theta` per scan.
    #[arg(long)]
    out: PathBuf,
    /// Map PNG (finest level; white free, black occupied, grey unknown). Default: OUT with
    /// the extension `.map.png`.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Ignore the wheel odometry (no prior, no EKF): scan matching alone.
    #[arg(long)]
    no_odometry: bool,
    /// Score against a Kümmerle `.relations` file (nearest stamp within 1e-4 s).
    #[arg(long)]
    relations: Option<PathBuf>,
    /// Cell size of the finest map level, m.
    #[arg(long, default_value_t = LaserOdometryOptions::default().grid.resolution)]
    resolution: f64,
    /// Map levels (each halves the resolution).
    #[arg(long, default_value_t = LaserOdometryOptions::default().grid.levels)]
    levels: usize,
    /// Integrate a scan into the map after this translation, m.
    #[arg(long, default_value_t = LaserOdometryOptions::default().map_update_distance)]
    map_update_distance: f64,
    /// Integrate a scan into the map after this rotation, rad.
    #[arg(long, default_value_t = LaserOdometryOptions::default().map_update_angle)]
    map_update_angle: f64,
    /// Ranges at or beyond are no-returns, m.
    #[arg(long, default_value_t = LaserOdometryOptions::default().max_range)]
    max_range: f64,
    /// No constant-velocity guess: without odometry predict by the last pose instead of the
    /// last increment; with odometry match from the odometry prediction alone.
    #[arg(long)]
    no_constant_velocity: bool,
    /// Scale on the matcher's covariance before the EKF update.
    #[arg(long, default_value_t = LaserOdometryOptions::default().match_covariance_scale)]
    match_covariance_scale: f64,
    /// EKF gate on the innovation's Mahalanobis distance² (χ²₃).
    #[arg(long, default_value_t = LaserOdometryOptions::default().ekf.gate)]
    gate: f64,
    /// Also match from the last pose, keeping the best fit.
    #[arg(long)]
    multiple_starts: bool,
    /// A gated-out match is still taken when its mean map residual beats the prediction's by
    /// more than this (residuals lie in [0, 1]: 1 or more never overrules the gate).
    #[arg(long, default_value_t = LaserOdometryOptions::default().fit_margin)]
    fit_margin: f64,
    /// Turned match starts: the prediction turned by these angles, rad (comma-separated;
    /// tried when the fit is much worse than usual, see --retry-residual-ratio).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true,
          default_values_t = LaserOdometryOptions::default().rotation_starts)]
    rotation_starts: Vec<f64>,
    /// Turned starts are tried when the best fit's residual exceeds this multiple of the typical one.
    #[arg(long, default_value_t = LaserOdometryOptions::default().retry_residual_ratio)]
    retry_residual_ratio: f64,
    /// A turned start wins only when its residual is lower by more than this.
    #[arg(long, default_value_t = LaserOdometryOptions::default().retry_margin)]
    retry_margin: f64,
    /// σ of the matcher's weak prior on its start, m (inf: none).
    #[arg(long, default_value_t = LaserOdometryOptions::default().matcher.prior_sigma_m)]
    prior_sigma_m: f64,
    /// σ of the matcher's weak prior on its start heading, rad (inf: none).
    #[arg(long, default_value_t = LaserOdometryOptions::default().matcher.prior_sigma_rad)]
    prior_sigma_rad: f64,
    /// Gauss–Newton steps per coarse level.
    #[arg(long, default_value_t = LaserOdometryOptions::default().matcher.coarse_iterations)]
    coarse_iterations: usize,
    /// Gauss–Newton steps on the finest level.
    #[arg(long, default_value_t = LaserOdometryOptions::default().matcher.fine_iterations)]
    fine_iterations: usize,
    /// Close loops: a pose graph over submaps with scan-to-submap constraints, optimised
    /// after the odometry (the map PNG is then drawn at the corrected poses).
    #[arg(long)]
    loop_closure: bool,
    /// Loop closure: submaps with a node within this distance are candidates, m.
    #[arg(long, default_value_t = LoopClosureOptions::default().search_radius)]
    lc_search_radius: f64,
    /// Loop closure: largest mean map residual of an accepted scan-to-submap match.
    #[arg(long, default_value_t = LoopClosureOptions::default().max_mean_residual)]
    lc_max_residual: f64,
    /// Loop closure: nodes per submap.
    #[arg(long, default_value_t = LoopClosureOptions::default().submap_nodes)]
    lc_submap_nodes: usize,
    /// Only the first N scans (0: all).
    #[arg(long, default_value_t = 0)]
    max_scans: usize,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// What one run produced.
pub struct LaserRun {
    /// `(timestamp, T_map_robot)` per scan, file order.
    pub trajectory: Vec<(f64, Pose2)>,
    /// Counters.
    pub stats: OdometryStats,
    /// CPU seconds of the per-scan loop (wall seconds when CPU time is unavailable).
    pub cpu_s: f64,
    /// Whether `cpu_s` is CPU time.
    pub cpu_time: bool,
    /// Wall seconds of the loop.
    pub wall_s: f64,
    /// The odometry (its map).
    pub odometry: LaserOdometry,
    /// `T_map_laser` per scan (after loop closure when it ran).
    pub laser_poses: Vec<Pose2>,
    /// The loop closure's result, when it ran.
    pub loop_closure: Option<LoopClosureResult>,
}

/// CPU time of this thread, s (Linux `/proc/thread-self/schedstat`, ns resolution).
pub fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Runs the odometry over the scans of `log` in file order, then the loop closure when
/// `loop_closure` is given (its time counted in `cpu_s`).
pub fn run_odometry(
    log: &CarmenLog,
    options: LaserOdometryOptions,
    loop_closure: Option<&LoopClosureOptions>,
    max_scans: usize,
) -> LaserRun {
    let n = if max_scans > 0 {
        max_scans.min(log.scans.len())
    } else {
        log.scans.len()
    };
    let (min_range, max_range) = (options.min_range, options.max_range);
    let mut odometry = LaserOdometry::new(options);
    let mut laser_poses = Vec::with_capacity(n);
    let cpu0 = thread_cpu_seconds();
    let t0 = Instant::now();
    for scan in &log.scans[..n] {
        laser_poses.push(odometry.process(scan).T_map_laser);
    }
    let loop_closure =
        loop_closure.map(|o| close_loops(&log.scans[..n], &laser_poses, min_range, max_range, o));
    if let Some(lc) = &loop_closure {
        laser_poses.clone_from(&lc.poses);
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu = cpu0.and_then(|a| thread_cpu_seconds().map(|b| b - a));
    let mount_inv = odometry.mount().inverse();
    let trajectory = log.scans[..n]
        .iter()
        .zip(&laser_poses)
        .map(|(s, p)| (s.timestamp, p.compose(&mount_inv)))
        .collect();
    LaserRun {
        trajectory,
        stats: odometry.stats.clone(),
        cpu_s: cpu.unwrap_or(wall_s),
        cpu_time: cpu.is_some(),
        wall_s,
        odometry,
        laser_poses,
        loop_closure,
    }
}

/// The trajectory text: a header, then `timestamp x y theta` (6 and 6 decimals).
pub fn trajectory_text(trajectory: &[(f64, Pose2)], source: &Path) -> String {
    let mut s = format!(
        "# roverloc laser {}: timestamp x y theta (ipc_timestamp, m, m, rad; one line per scan, file order)\n",
        source.display()
    );
    for (t, p) in trajectory {
        let _ = writeln!(s, "{t:.6} {:.6} {:.6} {:.6}", p.x, p.y, p.theta);
    }
    s
}

/// Writes the finest level of `map` as an 8-bit PNG (north = +y up; white free, black
/// occupied, grey unknown).
pub fn write_map_png(map: &MultiResolutionGrid, path: &Path) -> Result<()> {
    let g = &map.levels[0];
    let (w, h) = g.size();
    let img = GrayU8::from_fn(w as u32, h as u32, |x, y| {
        let p = g.probability(x as i64, (h - 1 - y as usize) as i64);
        (255.0 * (1.0 - p)).round().clamp(0.0, 255.0) as u8
    })?;
    write_png_u8(path, &img).with_context(|| format!("cannot write {}", path.display()))
}

/// Relation error summary as JSON.
pub fn metric_json(e: &RelationError) -> serde_json::Value {
    serde_json::to_value(e).unwrap_or(serde_json::Value::Null)
}

/// Runs `roverloc laser`.
///
/// # Errors
/// An unreadable or malformed log (file and line named), an unwritable output.
pub fn run(args: &LaserArgs) -> Result<ExitCode> {
    let t_read = Instant::now();
    let log = read_carmen(&args.carmen_log)?;
    let read_s = t_read.elapsed().as_secs_f64();
    anyhow::ensure!(
        !log.scans.is_empty(),
        "{}: no laser scans (FLASER/ROBOTLASER1)",
        args.carmen_log.display()
    );
    let relations = args
        .relations
        .as_ref()
        .map(|p| read_relations(p))
        .transpose()?;
    let mut options = LaserOdometryOptions {
        use_odometry: !args.no_odometry,
        map_update_distance: args.map_update_distance,
        map_update_angle: args.map_update_angle,
        max_range: args.max_range,
        constant_velocity: !args.no_constant_velocity,
        multiple_starts: args.multiple_starts,
        fit_margin: args.fit_margin,
        rotation_starts: args.rotation_starts.clone(),
        retry_residual_ratio: args.retry_residual_ratio,
        retry_margin: args.retry_margin,
        match_covariance_scale: args.match_covariance_scale,
        ..LaserOdometryOptions::default()
    };
    options.ekf.gate = args.gate;
    options.matcher.coarse_iterations = args.coarse_iterations;
    options.matcher.fine_iterations = args.fine_iterations;
    options.matcher.prior_sigma_m = args.prior_sigma_m;
    options.matcher.prior_sigma_rad = args.prior_sigma_rad;
    options.grid.resolution = args.resolution;
    options.grid.levels = args.levels;
    anyhow::ensure!(
        args.resolution > 0.0 && args.resolution.is_finite() && (1..=8).contains(&args.levels),
        "--resolution must be > 0 and --levels in 1..=8"
    );
    if options.use_odometry && !log.has_odometry() {
        tracing::warn!(
            "{}: no odometry in the log; running without",
            args.carmen_log.display()
        );
        options.use_odometry = false;
    }
    let lc_options = args.loop_closure.then(|| LoopClosureOptions {
        search_radius: args.lc_search_radius,
        max_mean_residual: args.lc_max_residual,
        submap_nodes: args.lc_submap_nodes.max(1),
        grid: options.grid.clone(),
        ..LoopClosureOptions::default()
    });
    let run = run_odometry(&log, options.clone(), lc_options.as_ref(), args.max_scans);
    let map_path = args
        .map
        .clone()
        .unwrap_or_else(|| args.out.with_extension("map.png"));
    let corrected_map = run.loop_closure.as_ref().map(|lc| {
        let n = run.laser_poses.len();
        map_from_scans(
            &log.scans[..n],
            &run.laser_poses,
            &lc.keys,
            &options.grid,
            options.min_range,
            options.max_range,
        )
    });
    if let Some(map) = corrected_map.as_ref().or(run.odometry.map()) {
        write_map_png(map, &map_path)?;
    }
    write_atomic(
        &args.out,
        trajectory_text(&run.trajectory, &args.carmen_log).as_bytes(),
    )?;
    let scans = run.trajectory.len();
    let duration = {
        let (lo, hi) = run
            .trajectory
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (t, _)| {
                (lo.min(*t), hi.max(*t))
            });
        if scans > 1 { hi - lo } else { 0.0 }
    };
    let rtf = duration / run.cpu_s.max(1e-9);
    let metric = relations
        .as_ref()
        .map(|r| evaluate(&run.trajectory, r, 1e-4))
        .transpose()?;
    if args.json {
        let summary = json!({
            "log": args.carmen_log.display().to_string(),
            "out": args.out.display().to_string(),
            "map": map_path.display().to_string(),
            "scans": scans,
            "odometry_messages": log.odometry.len(),
            "use_odometry": options.use_odometry,
            "duration_s": duration,
            "read_s": read_s,
            "cpu_s": run.cpu_s,
            "cpu_time_measured": run.cpu_time,
            "wall_s": run.wall_s,
            "real_time_factor": rtf,
            "stats": run.stats,
            "resolution": options.grid.resolution,
            "levels": options.grid.levels,
            "metric": metric.as_ref().map(metric_json),
            "loop_closure": run.loop_closure.as_ref().map(|lc| &lc.stats),
        });
        outln!("{summary}");
    } else {
        outln!(
            "{scans} scans ({} matched, {} gated out) → {}; map {}; {:.2} s CPU, real-time factor {:.0}",
            run.stats.matched,
            run.stats.rejected,
            args.out.display(),
            map_path.display(),
            run.cpu_s,
            rtf
        );
        if let Some(m) = &metric {
            outln!(
                "relations {} matched {} ({:.2} %): trans {:.4} ± {:.4} m (max {:.3}), rot {:.3} ± {:.3}°",
                m.relations,
                m.matched,
                100.0 * m.coverage,
                m.trans_abs_mean,
                m.trans_abs_std,
                m.trans_max,
                m.rot_abs_mean_deg,
                m.rot_abs_std_deg
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
