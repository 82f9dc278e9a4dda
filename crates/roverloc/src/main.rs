//! `roverloc`: planetary-rover visual localization and terrain-based pose prediction.
//!
//! A thin binary over the library crates (see `docs/ARCHITECTURE.md`). Exit codes: 0 success,
//! 1 a failure of the run (bad input, unsolvable problem), 2 a usage error (from clap), 3 a
//! partial mission (`run`, `demo`: some stations failed, the rest completed).
#![allow(non_snake_case)]

/// `println!` that returns a broken pipe as an error (handled as success in `main`) instead
/// of panicking, for output piped into `head` and the like. Use inside functions returning
/// `anyhow::Result`.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!` with the same broken-pipe handling as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)?
    }};
}

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// mimalloc instead of the system allocator: it keeps freed pages for reuse, where glibc
/// returns each large buffer (an image, a pyramid level, a cost volume) with `munmap` and
/// every thread pays a TLB shootdown for it (`roverloc vo` on KITTI spent 45 % of its time
/// in the kernel so; 2.3× faster without).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Planetary-rover visual localization and terrain-based pose prediction.
///
/// Examples:
///   roverloc demo                                  # the built-in simulated traverse
///   roverloc demo --seed 7 --stations 5 --out out/ # another traverse
///   roverloc run --config mission.toml             # the pipeline on a drive's data (resumable)
///   roverloc adjust sim-data/stations/000 --json    # seed-002 block adjustment of a station
///   roverloc localize sim-data/stations/000 sim-data/stations/001   # seed-000 localization
///   roverloc solve similarity --problems data/similarity.stripped.jsonl --out results.jsonl
///   roverloc match left.png right.png --out matches.csv --draw matches.png --json
///   roverloc stereo left.png right.png --max-disp 64 --out disp.pfm --json
///   roverloc ba problem-49-7776-pre.txt.bz2 --out solved.txt --loss huber --json
///   roverloc camera project --model NLB_xxx.LBL --points points.csv --out pixels.csv
///   roverloc terrain sim-data/stations/000 --out terrain-000 --json  # station DEM/DOM
///   roverloc predict --dem dem.tif --from 0.5,-1.2,30 --out sites/ --json
///   roverloc eval --gt KITTI_00_gt.txt --est KITTI_00_ORB.txt   # ATE, RPE, KITTI drift (= evo)
///   roverloc laser intel.clf.xz --out intel.txt --json   # 2D laser odometry on a CARMEN log
#[derive(Parser, Debug)]
#[command(name = "roverloc", version, about, long_about = None, verbatim_doc_comment)]
struct Cli {
    /// Log level for diagnostics on stderr (error, warn, info, debug, trace); `RUST_LOG` overrides.
    #[arg(long, global = true, default_value = "warn")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the main job on the built-in simulated rover traverse: poses, terrain, sleep sites, summary.json and report.html.
    Demo(cli::demo::DemoArgs),
    /// Run the mission pipeline on a data set described by a mission file (resumable).
    Run(cli::run::RunArgs),
    /// Solve batches of geometry problems in the benchmark harness's JSON Lines format.
    Solve(cli::solve::SolveArgs),
    /// Project points or unproject pixels through a camera model (PDS label, M20 metadata, JSON/TOML).
    Camera(cli::camera::CameraArgs),
    /// Show a rover rig (mast chain, mounts, intrinsics, wheels) and its camera poses.
    Rig(cli::rig::RigArgs),
    /// Simulate a traverse on a procedural lunar terrain and write a data set with ground truth.
    Sim(cli::sim::SimArgs),
    /// Detect SIFT keypoints in an image and write them as CSV.
    Features(cli::features::FeaturesArgs),
    /// Match two images (SIFT, ratio + mutual check, fundamental-matrix RANSAC) and write the verified matches.
    Match(cli::matching::MatchArgs),
    /// Dense disparity of a rectified stereo pair by semi-global matching (PFM or 16-bit PNG).
    Stereo(cli::stereo::StereoArgs),
    /// Frame-to-frame stereo visual odometry on an image sequence → KITTI/TUM trajectory.
    Vo(cli::vo::VoArgs),
    /// 2D laser odometry on a CARMEN log (scan-to-map matching + odometry EKF) → `timestamp x y theta` per scan.
    Laser(cli::laser::LaserArgs),
    /// Bundle adjustment of a BAL problem file (plain or .bz2); writes the refined BAL file.
    Ba(cli::ba::BaArgs),
    /// Rover attitude on a DEM (--query) or the ranked sleep-site search (--from).
    Predict(cli::predict::PredictArgs),
    /// Block adjustment of one station (seed 002): Classical-TR, BA+Geometry and joint-angle pseudo-observations.
    Adjust(cli::adjust::AdjustArgs),
    /// Station-to-station localization (seed 000) over two or more stations, chained.
    Localize(cli::localize::LocalizeArgs),
    /// Terrain products of a station: DEM + σ (GeoTIFF), orthoimage, hillshade, point cloud.
    Terrain(cli::terrain::TerrainArgs),
    /// Trajectory evaluation equal to evo: ATE (SE(3)/Sim(3)), RPE, KITTI drift, start–end distance.
    Eval(cli::eval::EvalArgs),
    /// Benchmarks that reproduce the seeds' experiments.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Seed 003's synthetic PnP protocol for every PnP method (tables, JSON, SVG plots).
    Pnp(cli::bench_pnp::BenchPnpArgs),
    /// Seed 003's KITTI check: reprojection error of every PnP method on tracked stereo points.
    KittiPnp(cli::bench_kitti_pnp::BenchKittiPnpArgs),
    /// Image matching on rendered simulator images, scored against true correspondences.
    MatchSim(cli::bench_match_sim::BenchMatchSimArgs),
    /// Curiosity Navcam drive frames: 5-point relative rotation against the onboard attitude.
    MslRotation(cli::bench_msl_rotation::BenchMslRotationArgs),
    /// Attitude prediction against the simulator's settled attitude, and site-search speed.
    Predict(cli::bench_predict::BenchPredictArgs),
    /// Semi-global matching timed on the stereo benchmark pairs; maps for score_dir.py.
    Stereo(cli::bench_stereo::BenchStereoArgs),
    /// The station pipeline (adjustment and localization) on several simulated traverses.
    Stations(cli::bench_stations::BenchStationsArgs),
    /// Station DEMs on a simulated traverse: elevation error per range band for every gridding method.
    Terrain(cli::bench_terrain::BenchTerrainArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let result = match &cli.command {
        Command::Demo(args) => cli::demo::run(args),
        Command::Run(args) => cli::run::run(args),
        Command::Solve(args) => cli::solve::run(args),
        Command::Camera(args) => cli::camera::run(args).map(|()| ExitCode::SUCCESS),
        Command::Rig(args) => cli::rig::run(args),
        Command::Bench(BenchCommand::Pnp(args)) => cli::bench_pnp::run(args),
        Command::Bench(BenchCommand::KittiPnp(args)) => cli::bench_kitti_pnp::run(args),
        Command::Bench(BenchCommand::MatchSim(args)) => cli::bench_match_sim::run(args),
        Command::Bench(BenchCommand::MslRotation(args)) => cli::bench_msl_rotation::run(args),
        Command::Bench(BenchCommand::Predict(args)) => cli::bench_predict::run(args),
        Command::Predict(args) => cli::predict::run(args),
        Command::Sim(args) => cli::sim::run(args),
        Command::Features(args) => cli::features::run(args),
        Command::Match(args) => cli::matching::run(args),
        Command::Ba(args) => cli::ba::run(args),
        Command::Stereo(args) => cli::stereo::run(args),
        Command::Vo(args) => cli::vo::run(args),
        Command::Laser(args) => cli::laser::run(args),
        Command::Bench(BenchCommand::Stereo(args)) => cli::bench_stereo::run(args),
        Command::Adjust(args) => cli::adjust::run(args),
        Command::Localize(args) => cli::localize::run(args),
        Command::Bench(BenchCommand::Stations(args)) => cli::bench_stations::run(args),
        Command::Terrain(args) => cli::terrain::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Bench(BenchCommand::Terrain(args)) => cli::bench_terrain::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            if is_broken_pipe(&err) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {err:#}");
            ExitCode::from(1)
        }
    }
}

fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
