//! Station pipelines of roverloc: what a ground team runs after every drive.
//!
//! | module | holds | source |
//! |---|---|---|
//! | [`camera_model`] | the roverloc camera models as fixed-intrinsics bundle-adjustment projections | — |
//! | [`station_ties`] | tie points of one station: SIFT, geometric check at the telemetry poses, tracks, forward intersection with covariance, the seed's selection rule | seed 002 §3–5 |
//! | [`block_adjustment`] | multiview block adjustment with joint-angle pseudo-observations; Classical-TR and BA+Geometry on the same tie points | seed 002 eqs. 8–15 |
//! | [`station_localization`] | 3D–3D matches between stations, RANSAC, WTLS similarity with covariance, chaining, NEES | seed 000 |
//! | [`terrain`] | station DEM (+σ) and orthoimage: rectification, SGM, points with covariance, gridding; errors per range band | seed 002 (dense matching → forward intersection → DEM/DOM) |
//! | [`pipeline`] | one station end to end (tie points → adjustment → station points) with warnings, evaluation against truth; a traverse's legs with the telemetry check and correlated chaining | — |
//! | [`station_products`] | the persisted form of a processed station (bit-exact serde round trip) for resumable runs | — |
//! | [`laser`] | 2D laser odometry on CARMEN logs: scan-to-map matching on a multi-resolution occupancy grid, EKF with wheel odometry, the Kümmerle 2009 relation metric | seed 004, Kohlbrecher 2011 |
//! | [`trajectory_io`] | KITTI / TUM trajectory files (read, write), EuRoC ASL ground truth (read), errors with file and line | KITTI devkit, Sturm et al. 2012, evo `file_interface` |
//! | [`vo`] | frame-to-frame stereo VO (KLT stereo and tracking, PnP) | seeds 003/004, Geiger 2011 |
//! | [`vo_svo`] | seed 004's essential-matrix stereo VO ("SVO": 8-point RANSAC per camera, scale from the 5 nearest stereo points), a baseline | seed 004 §3 eq. 1, its ref. \[12\] |
//! | [`vo_local_ba`] | keyframe stereo VO with persistent landmarks and a sliding-window local BA | seed 004, ORB-SLAM2 |
//! | [`trajectory_eval`] | ATE (SE(3)/Sim(3) Umeyama), RPE at path deltas, KITTI drift (100…800 m and a short 10…50 m variant), start–end distance; equal to evo | evo, KITTI devkit, Umeyama 1991 |
//!
//! The pipelines read data sets through `roverloc-data` only (never the simulator), so they
//! run the same on mission data arranged in the documented format (`docs/FORMATS.md`).
//! Conventions: `docs/CONVENTIONS.md` (`T_a_b` maps frame b into a, metres, radians,
//! right-perturbation covariances `[ρ; φ]`). Nothing here prints; progress and warnings go
//! through `tracing` and the returned reports.
//!
//! Measured (release, shared 2-core machine under load; `roverloc bench stations --seeds
//! 1,2,3,4,5 --stations 10`: 7 Navcam pairs at mast yaw −60…60°, pitch −30°, 512-px images,
//! joint-angle noise 0.3°, stations 3 m apart), means over the 5 seeds of the means over all
//! left Navcams:
//!
//! | | Classical-TR | BA+Geometry | proposed |
//! |---|---|---|---|
//! | δ, mm | 3.41 | 27.6 (only stations with ≥ 8 Navcam–Hazcam ties; none in seeds 1 and 3) | 1.12 |
//! | angle error, deg | 0.467 | 0.754 | 0.137 |
//! | σ̂0, px | — | 0.190 | 0.194 |
//!
//! 1.3–2.8 s per station depending on the machine's load (1.33 s before and 1.36 s after the
//! covariance work in back-to-back runs on a quiet machine; SIFT 1.3–2.2 s of it, the
//! adjustment 0.05–0.2 s; `perf` of one station: SIFT 77 % — descriptors 40 %, detection
//! 22 %, blur 11 % — matching 12 %).
//! Localization over the 10-station traverses (45 legs): relative localization error 0.27 %
//! (WTLS; 0.17–0.40 % per seed) vs 0.50 % (Umeyama). Covariance consistency, against χ²
//! (95 % range of the mean of 45 draws in brackets): leg pose NEES 8.7 (χ²₆: 6 [5.0, 7.0];
//! 35/45 legs below the 95 % point 12.59), its attitude part 3.1 (χ²₃: 3 [2.3, 3.7]), its
//! position part 5.1 (χ²₃); chained position NEES 4.7 (χ²₃: 3; 37/45 below 7.81); the
//! proposed Navcam poses 4.4 (χ²₆). Before the leg covariance carried the shared block pose
//! errors and the keypoint identity ([`station_localization`] step 4), the leg NEES was 15.1
//! and the relative localization error 0.43 % / 1.14 %. The position part is still ~1.7×
//! optimistic, mostly along the drive direction (errors 10–18 mm against σ 5–6 mm), probably a
//! systematic part of the keypoint identity (the same blob seen obliquely from afar and
//! nearly from above) that no independent error model carries. 1.4–2.4 ms per leg for RANSAC +
//! WTLS + Umeyama + covariance. The Navcam ↔ Hazcam link is the weak part at 512 px: SIFT
//! finds almost no correct matches across the 3–4× scale change, so BA+Geometry rarely has a
//! datum.
#![allow(non_snake_case)]
#![deny(missing_docs)]

pub mod attitude_ekf;
pub mod block_adjustment;
pub mod camera_model;
pub mod euroc_stereo;
pub mod laser;
pub mod pipeline;
pub mod station_localization;
pub mod station_products;
pub mod station_ties;
pub mod terrain;
pub mod trajectory_eval;
pub mod trajectory_io;
pub mod vo;
pub mod vo_local_ba;
pub mod vo_svo;

use std::path::PathBuf;

/// Errors of the station pipelines.
#[derive(Debug, thiserror::Error)]
pub enum NavError {
    /// A data-set file is invalid.
    #[error(transparent)]
    Data(#[from] roverloc_data::DataError),
    /// The mast chain rejected a pair's joint angles.
    #[error("Navcam pair {pair}: {what}")]
    Mast {
        /// Pair index.
        pair: usize,
        /// The chain's message.
        what: String,
    },
    /// An image could not be read or does not fit its camera.
    #[error("{}: {what}", path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// Feature extraction failed.
    #[error("{}: features: {what}", path.display())]
    Features {
        /// The image.
        path: PathBuf,
        /// The detector's message.
        what: String,
    },
    /// The adjustment problem is invalid or could not be solved.
    #[error("block adjustment: {0}")]
    Problem(String),
    /// The similarity could not be estimated.
    #[error("similarity: {0}")]
    Similarity(String),
    /// Visual odometry: bad rig or options, images of the wrong size.
    #[error("visual odometry: {0}")]
    Vo(String),
    /// Too few tie points for a result.
    #[error("too few {what}: need {needed}, got {got}")]
    TooFewTiePoints {
        /// Which tie points.
        what: String,
        /// Needed.
        needed: usize,
        /// Found.
        got: usize,
    },
}
