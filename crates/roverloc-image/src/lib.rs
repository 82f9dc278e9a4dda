//! roverloc image front end.
//!
//! Grey images over `u8`/`u16`/`f32` ([`Image`]), reading and writing PNG/TIFF/JPEG ([`io`]),
//! Gaussian filtering and pyramids ([`filter`], [`pyramid`]), Sobel/Scharr gradients
//! ([`gradient`]), bilinear/bicubic sampling ([`sample`]) and remapping with rectification
//! maps built from any [`roverloc_geom::camera::CameraModel`] ([`remap`]); stereo
//! rectification of any camera pair ([`rectify`]); Shi–Tomasi/Harris corners ([`corners`]),
//! FAST-9 ([`fast`]) and pyramidal Lucas–Kanade tracking ([`klt`]); SIFT features
//! ([`sift`]), descriptor matching ([`matching`]) and geometric verification of matches with
//! a fundamental matrix or homography ([`verify`]); area-based matching —
//! NCC along a search line ([`ncc`]), least-squares matching with precision ([`lsm`]), and
//! both with back-matching on the epipolar lines of a calibrated pair ([`epipolar_match`]);
//! tie-point tracks across images ([`tie_points`]); band-limited synthetic textures with
//! exact warps for tests and benchmarks ([`synthetic`]).
//!
//! Conventions (`docs/CONVENTIONS.md`): images are row-major, `x` (column) right, `y` (row)
//! down; the centre of the top-left pixel is `(0, 0)` — pixel `(i, j)` covers
//! `[i − ½, i + ½) × [j − ½, j + ½)`, as in OpenCV and the geometry harness. Intensities are
//! processed as `f32` in `[0, 1]` of full scale.

#![allow(non_snake_case)] // matrices are named as in the papers (R_src_dst, T_a_b)

pub mod census;
pub mod corners;
pub mod disparity_points;
pub mod epipolar_match;
pub mod fast;
pub mod filter;
pub mod global_shift;
pub mod gradient;
pub mod hole_filling;
pub mod image;
pub mod io;
pub mod klt;
pub mod lsm;
pub mod matching;
pub mod ncc;
pub mod orb;
pub mod pfm;
pub mod pyramid;
pub mod rectify;
pub mod remap;
pub mod sample;
pub mod sgm;
pub mod sift;
pub mod speckle;
pub mod synthetic;
pub mod tie_points;
pub mod verify;

pub use crate::image::{GrayF32, GrayU8, GrayU16, Image, ImageError};
