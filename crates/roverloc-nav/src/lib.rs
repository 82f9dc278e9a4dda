//! Station pipelines of roverloc: what a ground team runs after every drive.
//!
//! | module | holds | source |
//! |---|---|---|
//! | [`camera_model`] | the roverloc camera models as fixed-intrinsics bundle-adjustment projections | — |
//! | [`station_ties`] | tie points of one station: SIFT, geometric check at the telemetry poses, tracks, forward intersection with covariance, the seed's selection rule | seed 002 §3–5 |
//! | [`block_adjustment`] | multiview block adjustment with joint-angle pseudo-observations; Classical-TR and BA+Geometry on the same tie points | seed 002 eqs. 8–15 |
//! | [`station_localization`] | 3D–3D matches between stations, RANSAC, WTLS similarity with covariance, chaining, NEES | seed 000 |
//! | [`pipeline`] | one station end to end (tie points → adjustment → station points) with warnings, evaluation against truth | — |
//!
//! The pipelines read data sets through `roverloc-data` only (never the simulator), so they
//! run the same on mission data arranged in the documented format (`docs/FORMATS.md`).
//! Conventions: `docs/CONVENTIONS.md` (`T_a_b` maps frame b into a, metres, radians,
//! right-perturbation covariances `[ρ; φ]`). Nothing here prints; progress and warnings go
//! through `tracing` and the returned reports.
#![allow(non_snake_case)]
#![deny(missing_docs)]

pub mod block_adjustment;
pub mod camera_model;
pub mod pipeline;
pub mod station_localization;
pub mod station_ties;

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
