//! File formats at the edges of the crate.

pub mod geotiff;
