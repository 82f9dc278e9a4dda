//! # roverloc-terrain
//!
//! Terrain products for rover operations: the georeferenced DEM raster, rover–terrain
//! settling on it, and the search for (and ranking of) sites where the rover can park.
//!
//! | module | what |
//! |---|---|
//! | [`dem`] | [`dem::Dem`]: elevations (+ optional σ) on north-up square cells, NaN holes, bilinear sampling |
//! | [`gridding`] | points with covariances → DEM + σ: weighted mean, median, kriging; hole filling |
//! | [`variogram`] | empirical semivariogram, spherical / exponential fit by weighted least squares |
//! | [`kriging`] | local-neighbourhood ordinary kriging with measurement error, kriging σ |
//! | [`io::geotiff`] | float32 GeoTIFF read/write with georeference and no-data |
//! | [`hillshade`] | shaded-relief map image with overlays, PNG bytes |
//! | [`settle`] | attitude from the DEM: seed 002's four-corner model, rocker-bogie settling, clearance, σ |
//! | [`sites`] | full search over cells × headings, feasibility, path cost, ranked sites |
//!
//! Conventions (`docs/CONVENTIONS.md`, `docs/FORMATS.md`): world NED (x north, y east, z
//! down), elevation up (`h = −z_world`), metres and radians; yaw clockwise from north, pitch
//! nose-up positive, roll right-side-down positive. Raster rows run north to south, columns
//! west to east, values at cell centres. Results are deterministic for any thread count.
#![allow(non_snake_case)]
#![warn(rustdoc::broken_intra_doc_links)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod dem;
pub mod gridding;
pub mod hillshade;
pub mod io;
pub mod kriging;
pub mod settle;
pub mod sites;
pub mod variogram;
