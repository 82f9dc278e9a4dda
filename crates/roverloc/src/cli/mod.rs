//! Subcommands of the `roverloc` binary, one module each, plus shared output helpers.

pub mod adjust;
pub mod ba;
pub mod bench_match_sim;
pub mod bench_pnp;
pub mod bench_predict;
pub mod bench_stations;
pub mod bench_stereo;
pub mod bench_terrain;
pub mod camera;
pub mod demo;
pub mod features;
pub mod localize;
pub mod matching;
pub mod mission;
pub mod output;
pub mod predict;
pub mod rig;
pub mod run;
pub mod runner;
pub mod sim;
pub mod solve;
pub mod stages;
pub mod station;
pub mod stereo;
pub mod terrain;
