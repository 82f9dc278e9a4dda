//! Subcommands of the `roverloc` binary, one module each, plus shared output helpers.

pub mod ba;
pub mod bench_match_sim;
pub mod bench_pnp;
pub mod bench_predict;
pub mod bench_stereo;
pub mod camera;
pub mod demo;
pub mod features;
pub mod matching;
pub mod output;
pub mod predict;
pub mod rig;
pub mod sim;
pub mod solve;
pub mod stereo;
