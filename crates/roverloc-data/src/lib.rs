//! Data-set formats of roverloc: readers for the station data-set layout
//! (`crates/roverloc-sim/FORMAT.md`, version 1), which is also the layout real mission data are
//! arranged in for the station pipelines (`docs/FORMATS.md`).
//!
//! | module | reads |
//! |---|---|
//! | [`error`] | [`DataError`]: every error names the file and, where it can, the line, column and dotted field |
//! | [`dataset`] | `dataset.toml` (the manifest) and the data set as a whole: rig, station folders, truth |
//! | [`station`] | `stations/NNN/station.toml`: telemetry (IMU attitude, odometry, mast joint angles) and image lists |
//! | [`truth`] | `truth/stations.toml`: true rover and camera poses (evaluation only) |
//!
//! Conventions are roverloc's (`docs/CONVENTIONS.md`): `T_a_b` maps points from frame b into
//! frame a, world NED, poses in files as `{ rotation_wxyz, translation }`, radians and metres.
//! The pipelines read only the mission part; `truth/` reaches the evaluation through
//! [`truth`] alone.
#![allow(non_snake_case)]
#![deny(missing_docs)]

pub mod dataset;
pub mod error;
pub mod euroc;
pub mod kitti;
pub mod station;
pub mod truth;

pub use dataset::{
    Dataset, Manifest, SimSequence, StationInput, find_dataset_root, load_station_dir,
};
pub use error::DataError;
pub use kitti::KittiSequence;
pub use station::{HazcamPair, NavcamPair, Station, Telemetry};
pub use truth::{HazcamTruth, NavcamPairTruth, StationTruth};
