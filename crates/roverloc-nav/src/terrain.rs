//! Terrain products of one station: dense stereo of every camera pair, merged points with
//! covariance, the DEM (+ σ) around the rover and its orthoimage (DOM); and the DEM's
//! elevation error against a true surface per range band.
//!
//! # Problem
//!
//! After a station's block adjustment ([`crate::pipeline`]) the ground team wants the
//! terrain around the rover — seed 002's dense matching → forward intersection → DEM/DOM —
//! as a north-up raster in the world frame with a per-cell precision, for the pose
//! prediction of the next drive.
//!
//! # Method (per pair, then per station)
//!
//! 1. Poses `T_rover_cam` of both cameras: the block-adjusted ones (proposed method,
//!    [`Adjustment::T_rover_cam`]) when an adjustment is given, else the mast chain at the
//!    telemetered joint angles (Hazcam: its mount). `T_world_rover` from the telemetry unless
//!    [`TerrainOptions::T_world_rover`] overrides it.
//! 2. Rectification for any camera model (Fusiello et al. 2000,
//!    `roverloc_image::rectify`): the Navcams (pinhole + distortion) and the fisheye Hazcam
//!    are both remapped to a common ideal pinhole (bicubic). The Hazcam is optional and off
//!    by default ([`TerrainOptions::include_hazcam`] says why).
//! 3. Semi-global matching (`roverloc_image::sgm`, census, 8 paths, LR check, σ per pixel),
//!    the search range from [`TerrainOptions::min_depth_m`].
//! 4. Disparity → points in the rectified left frame with their first-order covariance
//!    (`roverloc_image::disparity_points`), rotated and translated into the world:
//!    `p_w = T_world_rover · T_rover_cam · R_rect_lᵀ · p_rect`, `Σ_w = R Σ Rᵀ`. With the
//!    pose covariance of the pair's left camera (right tangent of `T_cam_rover`,
//!    `δp_rover = −ρ + [p_rover]× φ`; the adjustment's, or the mast chain's from the
//!    joint-angle σ for telemetry poses), the induced variance of `h` is carried as the
//!    points' correlated part ([`GridPoint::common_var_h`]), which averaging does not reduce;
//!    so is that of the station's placement when [`TerrainOptions::T_world_rover_covariance`]
//!    is given (`δp_world = R_world_rover (ρ − [p_rover]× φ)`).
//! 5. All pairs are merged and gridded ([`roverloc_terrain::gridding`]) on a square of
//!    half-width [`TerrainOptions::half_size_m`] around the rover, cell edges on multiples
//!    of the cell size; points farther than [`TerrainOptions::max_range_m`] from the rover
//!    are dropped.
//! 6. DOM: every DEM cell centre is projected into the rectified left image of every pair;
//!    it is *seen* there when the disparity measured at that pixel agrees with the cell's
//!    (within `max(1 px, 3σ)`) — an occlusion test — and the nearest camera that sees it
//!    gives its grey value (bilinear).
//!
//! Error evaluation ([`terrain_errors`]): for every DEM cell with an elevation whose centre
//! lies in a range band (plan distance from the rover), `err = h_dem − h_true(x, y)`: mean
//! absolute, RMS, bias, count and the σ-consistency (fraction with `|err| < 2σ`, RMS of
//! `err/σ`).
//!
//! # Measured
//!
//! `roverloc bench terrain --seed S --stations 3` (S = 1, 2, 3; 512-px images, five Navcam
//! pairs at mast yaw −40…40°, 2-cm cells, block-adjusted poses, stations at their true
//! `T_world_rover`, truth = the rendered surface), mean over the seeds of the pooled MAE,
//! millimetres:
//!
//! | band | weighted mean | median | kriging (same cells) | telemetry poses (weighted mean) |
//! |---|---|---|---|---|
//! | 1–2 m | 2.49 | 2.50 | 2.46 | 6.42 |
//! | 2–4 m | 5.07 | 5.11 | 4.88 | 13.12 |
//! | 4–6 m | 8.44 | 8.49 | 7.98 | 23.46 |
//! | 6–10 m | 14.74 | 14.79 | 13.54 | 41.02 |
//! | **2–6 m** | **7.11** (6.10 / 7.68 / 7.54) | 7.15 | **6.76** (5.71 / 7.43 / 7.13) | 19.38 |
//!
//! σ-consistency (2–6 m): 95 % of the cells within 2σ, RMS of err/σ 1.07 (weighted mean),
//! 1.07 (kriging). Per station (shared 2-core machine): ~1.1 M points; rectification
//! 0.23–0.41 s, SGM 1.0–2.5 s, points 0.25–0.49 s; gridding of the 1001 × 1001 DEM: weighted
//! mean 0.07–0.18 s, median 0.11–0.21 s, kriging 0.53–1.15 s; DOM 0.04–0.11 s.
//!
//! # Conventions and failure modes
//!
//! World NED, `h = −z_world`, metres; images `L_0, R_0, …, H_l, H_r` as in
//! [`crate::station_ties::StationSetup`]. [`TerrainError`] for an unreadable image or one of
//! the wrong size, a pair that cannot be rectified, no points at all (every pair textureless
//! or outside the grid), gridding errors. A pair whose disparity map is almost empty
//! (density below [`TerrainOptions::min_density`], e.g. a textureless image) is skipped
//! with a warning. Deterministic for any thread count.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;
use roverloc_data::Station;
use roverloc_geom::camera::{Camera, CameraModel, Pinhole};
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::RoverModel;
use roverloc_geom::triangulation::stereo_precision::NormalCaseStereo;
use roverloc_image::disparity_points::disparity_points;
use roverloc_image::image::GrayF32;
use roverloc_image::rectify::{Rectification, rectification_maps, rectify};
use roverloc_image::remap::{Interpolation, remap};
use roverloc_image::sample::bilinear;
use roverloc_image::sgm::{DisparityMap, PixelStatus, SgmError, SgmOptions, sgm};
use roverloc_terrain::dem::Dem;
use roverloc_terrain::gridding::{
    GridError, GridOptions, GridPoint, GridSpec, GridStats, grid_points,
};

use crate::NavError;
use crate::block_adjustment::{AdjustOptions, Adjustment, chain_prior_covariance};
use crate::station_ties::StationSetup;

/// Options of [`station_terrain`].
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainOptions {
    /// DEM cell size, metres (seed 002: 2 cm).
    pub cell_m: f64,
    /// Half-width of the DEM square around the rover, metres.
    pub half_size_m: f64,
    /// Points farther than this from the rover (plan distance) are dropped, metres.
    pub max_range_m: f64,
    /// Gridding (method, hole filling, kriging).
    pub grid: GridOptions,
    /// Matcher; `max_disparity` is replaced per pair by the one of `min_depth_m`. Row
    /// limits from a half-resolution pass are on by default: a Navcam looking down at the
    /// terrain sees near ground (large disparity) only in its lower rows.
    pub sgm: SgmOptions,
    /// Nearest depth searched (sets the disparity range), metres.
    pub min_depth_m: f64,
    /// σ of the row coordinate after rectification, pixels.
    pub sigma_row_px: f64,
    /// Pairs whose valid-disparity fraction is below this are skipped (textureless).
    pub min_density: f64,
    /// Match the Hazcam pair too (rectified to a pinhole). Off by default: on the simulated
    /// 512-px rig its `f·B` is 10× smaller than the Navcams' (16.5 vs 159 px·m) and its
    /// near-field images carry little texture, so SGM's mismatches there dominate the DEM
    /// error (measured: 0.49 m MAE at 1–2 m from the Hazcam alone, 16 mm from one Navcam
    /// pair at telemetry poses; `roverloc terrain --pairs hazcam`).
    pub include_hazcam: bool,
    /// Carry the adjustment's pose covariance into σ (module docs, step 4).
    pub pose_covariance: bool,
    /// `T_world_rover` to place the station (default: the telemetry's).
    pub T_world_rover: Option<Se3>,
    /// Covariance of `T_world_rover` (6 × 6, right tangent `[ρ; φ]`, e.g. the localization's):
    /// its effect on `h`, common to all the station's points, is added to their correlated
    /// variance. `None`: the station's placement is taken as exact.
    pub T_world_rover_covariance: Option<nalgebra::Matrix6<f64>>,
    /// Keep the merged points (grey, world) for export.
    pub keep_points: bool,
    /// Use only the pairs of these names (`navcam-<index>`, `hazcam`); `None`: all.
    pub only_pairs: Option<Vec<String>>,
    /// Joint-angle and mast precision, for the pose covariance of the telemetry poses
    /// ([`crate::block_adjustment::chain_prior_covariance`]) when no adjustment is given.
    pub adjust: AdjustOptions,
}

impl Default for TerrainOptions {
    fn default() -> Self {
        Self {
            cell_m: 0.02,
            half_size_m: 10.0,
            max_range_m: 10.0,
            grid: GridOptions::default(),
            sgm: SgmOptions {
                coarse_row_limits: true,
                ..SgmOptions::default()
            },
            min_depth_m: 1.0,
            sigma_row_px: 0.1,
            min_density: 0.02,
            include_hazcam: false,
            pose_covariance: true,
            T_world_rover: None,
            T_world_rover_covariance: None,
            keep_points: false,
            only_pairs: None,
            adjust: AdjustOptions::default(),
        }
    }
}

/// Why a station's terrain cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum TerrainError {
    /// The station setup (mast chain) failed.
    #[error(transparent)]
    Nav(#[from] NavError),
    /// An image is unreadable or does not fit its camera.
    #[error("{}: {what}", path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A pair cannot be rectified.
    #[error("{pair}: rectification: {what}")]
    Rectify {
        /// Which pair.
        pair: String,
        /// Why.
        what: String,
    },
    /// A pair cannot be matched (other than for lack of texture).
    #[error("{pair}: matching: {source}")]
    Match {
        /// Which pair.
        pair: String,
        /// The matcher's error.
        source: SgmError,
    },
    /// No pair gave points inside the grid.
    #[error("no terrain points: {why}")]
    NoPoints {
        /// Why (per pair).
        why: String,
    },
    /// A bad option.
    #[error("invalid terrain option {name}: {what}")]
    BadOption {
        /// Which.
        name: &'static str,
        /// Why.
        what: String,
    },
    /// Gridding failed.
    #[error("gridding: {0}")]
    Grid(#[from] GridError),
}

/// What happened to one camera pair.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PairTerrain {
    /// `navcam-<index>` or `hazcam`.
    pub name: String,
    /// Baseline, metres.
    pub baseline_m: f64,
    /// Disparities searched.
    pub max_disparity: usize,
    /// Fraction of the `max_disparity` search done (the rest cut by the row limits).
    pub searched_fraction: f64,
    /// Fraction of the rectified left pixels with a valid disparity.
    pub density: f64,
    /// Points kept (inside the range and the grid's square).
    pub points: usize,
    /// Seconds: rectification (maps + remap), SGM, points.
    pub time_rectify_s: f64,
    /// SGM seconds.
    pub time_sgm_s: f64,
    /// Disparity → world points seconds.
    pub time_points_s: f64,
    /// Why the pair was skipped, if it was.
    pub skipped: Option<String>,
}

/// Per-stage seconds of [`station_terrain`] (the pair stages summed over pairs).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TerrainTimings {
    /// Reading the images.
    pub read: f64,
    /// Rectification.
    pub rectify: f64,
    /// SGM.
    pub sgm: f64,
    /// Points.
    pub points: f64,
    /// Gridding.
    pub gridding: f64,
    /// Orthoimage.
    pub dom: f64,
    /// Wall time (cloud + gridding + DOM).
    pub total: f64,
}

/// A merged point for export.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerrainPoint {
    /// World NED, metres.
    pub p_world: Vector3<f32>,
    /// Grey value 0–255 of the rectified left image.
    pub grey: u8,
}

/// The terrain of one station.
#[derive(Debug, Clone)]
pub struct StationTerrain {
    /// Station number.
    pub station: usize,
    /// The DEM with its σ band.
    pub dem: Dem,
    /// Orthoimage on the DEM's grid, grey 0–1, NaN where no camera sees the cell.
    pub dom: Vec<f32>,
    /// Gridding statistics.
    pub grid: GridStats,
    /// Points merged over all pairs (before gridding).
    pub point_count: usize,
    /// Per pair.
    pub pairs: Vec<PairTerrain>,
    /// The points, with [`TerrainOptions::keep_points`].
    pub points: Vec<TerrainPoint>,
    /// `T_world_rover` used.
    pub T_world_rover: Se3,
    /// Whether block-adjusted poses were used.
    pub adjusted_poses: bool,
    /// Seconds.
    pub timings: TerrainTimings,
    /// Warnings (skipped pairs).
    pub warnings: Vec<String>,
}

/// What the DOM needs of a matched pair.
#[derive(Debug, Clone)]
struct PairView {
    rect: Rectification,
    /// Rectified left frame → world.
    T_world_rect: Se3,
    left: GrayF32,
    map: DisparityMap,
}

fn read_image(path: &Path, cam: &Camera) -> Result<GrayF32, TerrainError> {
    let (img, _) = roverloc_image::io::read_gray(path).map_err(|e| TerrainError::Image {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    let (w, h) = cam.image_size();
    if img.size() != (w, h) {
        return Err(TerrainError::Image {
            path: path.to_path_buf(),
            what: format!(
                "{}×{} pixels, the rig's camera is {w}×{h}",
                img.width(),
                img.height()
            ),
        });
    }
    Ok(img)
}

fn check_options(opts: &TerrainOptions) -> Result<(), TerrainError> {
    let bad = |name, what: String| Err(TerrainError::BadOption { name, what });
    if !(opts.cell_m.is_finite() && opts.cell_m > 0.0) {
        return bad("cell_m", format!("{} (need > 0)", opts.cell_m));
    }
    if !(opts.half_size_m.is_finite() && opts.half_size_m >= 4.0 * opts.cell_m) {
        return bad(
            "half_size_m",
            format!("{} (need ≥ 4 cells)", opts.half_size_m),
        );
    }
    if (opts.half_size_m / opts.cell_m).powi(2) * 4.0 > 1.0e8 {
        return bad(
            "half_size_m / cell_m",
            format!(
                "{} × {} m cells is over 10⁸ cells",
                2.0 * opts.half_size_m,
                opts.cell_m
            ),
        );
    }
    if !(opts.min_depth_m.is_finite() && opts.min_depth_m > 0.0) {
        return bad("min_depth_m", format!("{} (need > 0)", opts.min_depth_m));
    }
    if opts.max_range_m.is_nan() || opts.max_range_m <= 0.0 {
        return bad("max_range_m", format!("{} (need > 0)", opts.max_range_m));
    }
    Ok(())
}

/// The merged points of a station's pairs and what the orthoimage needs (steps 1–4 of the
/// module docs); [`terrain_from_cloud`] grids it, several times if wanted (one per method).
#[derive(Debug, Clone)]
pub struct StationCloud {
    /// Station number.
    pub station: usize,
    /// The points with covariance, world frame.
    pub points: Vec<GridPoint>,
    /// The same points for export, with [`TerrainOptions::keep_points`].
    pub export: Vec<TerrainPoint>,
    /// The DEM grid.
    pub grid: GridSpec,
    /// Per pair.
    pub pairs: Vec<PairTerrain>,
    /// `T_world_rover` used.
    pub T_world_rover: Se3,
    /// Whether block-adjusted poses were used.
    pub adjusted_poses: bool,
    /// Seconds of the stages so far.
    pub timings: TerrainTimings,
    /// Warnings (skipped pairs).
    pub warnings: Vec<String>,
    views: Vec<PairView>,
}

/// Builds the terrain of one station (module docs): [`station_cloud`] then
/// [`terrain_from_cloud`] with `opts.grid`.
///
/// `adjustment` is the station's block adjustment ([`crate::pipeline::StationResult`]'s);
/// without it the telemetry poses are used.
///
/// # Errors
/// [`TerrainError`].
pub fn station_terrain(
    station: &Station,
    rig: &RoverModel,
    adjustment: Option<&Adjustment>,
    opts: &TerrainOptions,
) -> Result<StationTerrain, TerrainError> {
    let cloud = station_cloud(station, rig, adjustment, opts)?;
    terrain_from_cloud(&cloud, &opts.grid)
}

/// Steps 1–4 of the module docs: the merged points of a station.
///
/// # Errors
/// [`TerrainError`] (also [`TerrainError::NoPoints`] when no pair gave a point in the grid).
pub fn station_cloud(
    station: &Station,
    rig: &RoverModel,
    adjustment: Option<&Adjustment>,
    opts: &TerrainOptions,
) -> Result<StationCloud, TerrainError> {
    let t0 = Instant::now();
    check_options(opts)?;
    let setup = StationSetup::new(station, rig)?;
    let n_images = setup.images.len();
    let adjusted = adjustment.filter(|a| a.T_rover_cam.len() == n_images);
    // The Hazcam's adjusted pose only when it entered the adjustment.
    let from_adjustment =
        |i: usize| adjusted.filter(|a| setup.images[i].pair.is_some() || a.hazcam_used);
    let T_rover_cam = |i: usize| match from_adjustment(i) {
        Some(a) => a.T_rover_cam[i],
        None => setup.images[i].T_rover_cam,
    };
    let pose_cov = |i: usize| {
        if !opts.pose_covariance {
            return None;
        }
        match (from_adjustment(i), setup.images[i].pair) {
            (Some(a), _) => a.pose_covariance.get(i).copied().flatten(),
            (None, Some(k)) => {
                chain_prior_covariance(rig, &station.navcam_pairs[k].joint_angles_rad, &opts.adjust)
                    .ok()
            }
            (None, None) => None,
        }
    };
    let T_world_rover = opts
        .T_world_rover
        .unwrap_or(station.telemetry.T_world_rover);
    let rover_xy = [T_world_rover.translation.x, T_world_rover.translation.y];
    let grid = GridSpec::around(rover_xy[0], rover_xy[1], opts.half_size_m, opts.cell_m)?;
    // Pairs: (name, left image index).
    let mut pairs: Vec<(String, usize)> = station
        .navcam_pairs
        .iter()
        .enumerate()
        .map(|(k, p)| (format!("navcam-{}", p.index), 2 * k))
        .collect();
    if opts.include_hazcam && setup.has_hazcam {
        pairs.push(("hazcam".into(), 2 * setup.navcam_pairs));
    }
    if let Some(only) = &opts.only_pairs {
        pairs.retain(|(name, _)| only.contains(name));
        if pairs.is_empty() {
            return Err(TerrainError::BadOption {
                name: "only_pairs",
                what: format!("none of {only:?} is a pair of station {}", station.index),
            });
        }
    }
    let mut timings = TerrainTimings::default();
    let mut stats = vec![];
    let mut views = vec![];
    let mut all_points: Vec<GridPoint> = vec![];
    let mut export: Vec<TerrainPoint> = vec![];
    let mut warnings = vec![];
    for (name, il) in &pairs {
        let (im_l, im_r) = (&setup.images[*il], &setup.images[*il + 1]);
        let tr = Instant::now();
        let (raw_l, raw_r) = rayon::join(
            || read_image(&im_l.path, &im_l.camera),
            || read_image(&im_r.path, &im_r.camera),
        );
        let (raw_l, raw_r) = (raw_l?, raw_r?);
        timings.read += tr.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let (T_rl, T_rr) = (T_rover_cam(*il), T_rover_cam(*il + 1));
        let T_r_l = T_rr.inverse() * T_rl;
        let rect =
            rectify(&im_l.camera, &im_r.camera, &T_r_l).map_err(|e| TerrainError::Rectify {
                pair: name.clone(),
                what: e.to_string(),
            })?;
        let (ml, mr) = rectification_maps(&im_l.camera, &im_r.camera, &rect);
        let (left, right) = rayon::join(
            || remap(&raw_l, &ml, Interpolation::Bicubic, 0.0),
            || remap(&raw_r, &mr, Interpolation::Bicubic, 0.0),
        );
        let time_rectify_s = t1.elapsed().as_secs_f64();
        let f = rect.camera.params().fx;
        let width = left.width() as usize;
        let nd = ((f * rect.baseline / opts.min_depth_m / 16.0).ceil() as usize * 16)
            .clamp(16, (width / 2).max(16));
        let t2 = Instant::now();
        let sopts = SgmOptions {
            max_disparity: nd,
            ..opts.sgm.clone()
        };
        let mut pt = PairTerrain {
            name: name.clone(),
            baseline_m: rect.baseline,
            max_disparity: nd,
            searched_fraction: 1.0,
            density: 0.0,
            points: 0,
            time_rectify_s,
            time_sgm_s: 0.0,
            time_points_s: 0.0,
            skipped: None,
        };
        let map = match sgm(&left, &right, &sopts) {
            Ok(m) => m,
            Err(SgmError::Textureless { which }) => {
                let w = format!("{name}: the rectified {which} image is textureless; pair skipped");
                tracing::warn!("{w}");
                pt.skipped = Some(w.clone());
                warnings.push(w);
                stats.push(pt);
                continue;
            }
            Err(e) => {
                return Err(TerrainError::Match {
                    pair: name.clone(),
                    source: e,
                });
            }
        };
        pt.time_sgm_s = t2.elapsed().as_secs_f64();
        pt.searched_fraction = map.searched_fraction;
        let valid = map
            .status
            .data()
            .iter()
            .filter(|s| **s == PixelStatus::Valid)
            .count();
        pt.density = valid as f64 / map.status.data().len() as f64;
        if pt.density < opts.min_density {
            let w = format!(
                "{name}: only {:.1} % of the pixels matched (textureless or no overlap); pair skipped",
                100.0 * pt.density
            );
            tracing::warn!("{w}");
            pt.skipped = Some(w.clone());
            warnings.push(w);
            timings.rectify += pt.time_rectify_s;
            timings.sgm += pt.time_sgm_s;
            stats.push(pt);
            continue;
        }
        let t3 = Instant::now();
        let cam = rect.camera.params();
        let rig_n = NormalCaseStereo::new(rect.baseline, f).map_err(|e| TerrainError::Rectify {
            pair: name.clone(),
            what: e.to_string(),
        })?;
        let pts = disparity_points(&map, &rig_n, [cam.cx, cam.cy], opts.sigma_row_px, 0.5)
            .map_err(|e| TerrainError::Rectify {
                pair: name.clone(),
                what: e.to_string(),
            })?;
        // Rectified left frame → rover → world.
        let R_cam_rect = rect.R_rect_l.transpose();
        let R_rover_rect = roverloc_geom::lie::So3::from_matrix(&(T_rl.r() * R_cam_rect))
            .ok_or_else(|| TerrainError::Rectify {
                pair: name.clone(),
                what: "the rectifying rotation is not a rotation".into(),
            })?;
        let T_rover_rect = Se3::new(R_rover_rect, T_rl.translation);
        let T_world_rect = T_world_rover * T_rover_rect;
        let R_wr = T_world_rect.r();
        let R_world_rover = T_world_rover.r();
        let cov_pose = pose_cov(*il);
        let r2 = opts.max_range_m * opts.max_range_m;
        let converted: Vec<Option<(GridPoint, TerrainPoint)>> = pts
            .par_iter()
            .map(|p| {
                let p_w = T_world_rect.transform_point(&p.p_cam);
                let (dx, dy) = (p_w.x - rover_xy[0], p_w.y - rover_xy[1]);
                if dx * dx + dy * dy > r2 || grid.cell_of(p_w.x, p_w.y).is_none() {
                    return None;
                }
                let cov_w = R_wr * p.cov_cam * R_wr.transpose();
                let mut gp = GridPoint::new(p_w, 0.5 * (cov_w + cov_w.transpose()));
                let p_r = T_rover_rect.transform_point(&p.p_cam);
                if let Some(c) = &opts.T_world_rover_covariance {
                    // T_world_rover·exp(δ): δp_world = R_world_rover (ρ − [p_rover]× φ).
                    let mut J = nalgebra::Matrix3x6::<f64>::zeros();
                    J.fixed_view_mut::<3, 3>(0, 0)
                        .copy_from(&Matrix3::identity());
                    J.fixed_view_mut::<3, 3>(0, 3)
                        .copy_from(&-p_r.cross_matrix());
                    let jz = R_world_rover.row(2) * J;
                    gp.common_var_h += (jz * c * jz.transpose())[(0, 0)].max(0.0);
                }
                if let Some(c) = cov_pose {
                    let mut J = nalgebra::Matrix3x6::<f64>::zeros();
                    J.fixed_view_mut::<3, 3>(0, 0)
                        .copy_from(&-Matrix3::identity());
                    J.fixed_view_mut::<3, 3>(0, 3)
                        .copy_from(&p_r.cross_matrix());
                    let jz = R_world_rover.row(2) * J;
                    gp.common_var_h += (jz * c * jz.transpose())[(0, 0)].max(0.0);
                }
                let [u, v] = p.pixel;
                let grey = (left.get(u, v).clamp(0.0, 1.0) * 255.0).round() as u8;
                Some((
                    gp,
                    TerrainPoint {
                        p_world: p_w.cast::<f32>(),
                        grey,
                    },
                ))
            })
            .collect();
        for (g, e) in converted.into_iter().flatten() {
            all_points.push(g);
            if opts.keep_points {
                export.push(e);
            }
            pt.points += 1;
        }
        pt.time_points_s = t3.elapsed().as_secs_f64();
        timings.rectify += pt.time_rectify_s;
        timings.sgm += pt.time_sgm_s;
        timings.points += pt.time_points_s;
        tracing::debug!(
            "station {} {name}: density {:.3}, {} points",
            station.index,
            pt.density,
            pt.points
        );
        stats.push(pt);
        views.push(PairView {
            rect,
            T_world_rect,
            left,
            map,
        });
    }
    if all_points.is_empty() {
        let why: Vec<String> = stats
            .iter()
            .map(|p| {
                p.skipped
                    .clone()
                    .unwrap_or_else(|| format!("{}: no point within the DEM square", p.name))
            })
            .collect();
        return Err(TerrainError::NoPoints {
            why: why.join("; "),
        });
    }
    timings.total = t0.elapsed().as_secs_f64();
    Ok(StationCloud {
        station: station.index,
        points: all_points,
        export,
        grid,
        pairs: stats,
        T_world_rover,
        adjusted_poses: adjusted.is_some(),
        timings,
        warnings,
        views,
    })
}

/// Step 5–6 of the module docs: grids a station's cloud and makes its orthoimage. The
/// timings are the cloud's plus gridding and DOM.
///
/// # Errors
/// [`TerrainError::Grid`].
pub fn terrain_from_cloud(
    cloud: &StationCloud,
    grid: &GridOptions,
) -> Result<StationTerrain, TerrainError> {
    let mut timings = cloud.timings.clone();
    let tg = Instant::now();
    let (dem, gstats) = grid_points(&cloud.points, &cloud.grid, grid)?;
    timings.gridding = tg.elapsed().as_secs_f64();
    let td = Instant::now();
    let dom = orthoimage(&dem, &cloud.views);
    timings.dom = td.elapsed().as_secs_f64();
    timings.total += timings.gridding + timings.dom;
    Ok(StationTerrain {
        station: cloud.station,
        dem,
        dom,
        grid: gstats,
        point_count: cloud.points.len(),
        pairs: cloud.pairs.clone(),
        points: cloud.export.clone(),
        T_world_rover: cloud.T_world_rover,
        adjusted_poses: cloud.adjusted_poses,
        timings,
        warnings: cloud.warnings.clone(),
    })
}

/// The orthoimage of a DEM from the matched pairs (module docs, step 6).
fn orthoimage(dem: &Dem, views: &[PairView]) -> Vec<f32> {
    let cols = dem.cols();
    let T_rect_world: Vec<Se3> = views.iter().map(|v| v.T_world_rect.inverse()).collect();
    (0..dem.rows() * cols)
        .into_par_iter()
        .map(|k| {
            let (r, c) = (k / cols, k % cols);
            let h = dem.at(r, c);
            if h.is_nan() {
                return f32::NAN;
            }
            let (x, y) = dem.cell_centre(r, c);
            let p_w = Vector3::new(x, y, -f64::from(h));
            let mut best = (f64::INFINITY, f32::NAN);
            for (v, T) in views.iter().zip(&T_rect_world) {
                let p = T.transform_point(&p_w);
                if p.z <= 0.0 || p.norm() >= best.0 {
                    continue;
                }
                if let Some(g) = seen(v, &p) {
                    best = (p.norm(), g);
                }
            }
            best.1
        })
        .collect()
}

/// Grey value of rectified-left-frame point `p` in a pair's left image, if the pair sees it
/// (disparity check).
fn seen(v: &PairView, p: &Vector3<f64>) -> Option<f32> {
    let cam: &Pinhole = &v.rect.camera;
    let px: Vector2<f64> = cam.project(p)?;
    let (w, h) = v.left.size();
    let (u, vv) = (px.x.round(), px.y.round());
    if u < 0.0 || vv < 0.0 || u >= f64::from(w) || vv >= f64::from(h) {
        return None;
    }
    let (u, vv) = (u as u32, vv as u32);
    if v.map.status.get(u, vv) != PixelStatus::Valid {
        return None;
    }
    let d = f64::from(v.map.disparity.get(u, vv));
    let s = f64::from(v.map.sigma.get(u, vv));
    let d_exp = cam.params().fx * v.rect.baseline / p.z;
    if (d - d_exp).abs() > (3.0 * s).max(1.0) {
        return None;
    }
    bilinear(&v.left, px.x, px.y)
}

/// Error statistics of one range band.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BandError {
    /// Inner plan distance from the rover, metres.
    pub from_m: f64,
    /// Outer plan distance, metres.
    pub to_m: f64,
    /// DEM cells with an elevation and a truth value in the band.
    pub cells: usize,
    /// Cells of the band (with or without an elevation) on the DEM.
    pub cells_in_band: usize,
    /// Mean absolute error, metres.
    pub mae_m: f64,
    /// RMS error, metres.
    pub rms_m: f64,
    /// Mean error (DEM − truth), metres.
    pub bias_m: f64,
    /// Fraction of cells with `|err| < 2σ` (NaN without σ).
    pub within_2sigma: f64,
    /// RMS of `err/σ` (1 if σ is right; NaN without σ).
    pub rms_z: f64,
}

/// The range bands of issue 8: 1–2, 2–4, 4–6, 6–10 m.
pub const DEFAULT_BANDS: [(f64, f64); 4] = [(1.0, 2.0), (2.0, 4.0), (4.0, 6.0), (6.0, 10.0)];

/// Elevation errors of `dem` against the true surface `truth(x, y)` (elevation up, `None`
/// outside it) per plan-distance band from `rover_xy` (module docs). Bands may overlap
/// (e.g. a 2–6 m summary band).
pub fn terrain_errors(
    dem: &Dem,
    truth: &(dyn Fn(f64, f64) -> Option<f64> + Sync),
    rover_xy: [f64; 2],
    bands: &[(f64, f64)],
) -> Vec<BandError> {
    let sigma = dem.sigma();
    let cols = dem.cols();
    // Per band: n, n_band, Σ|e|, Σe², Σe, n_σ, n_2σ, Σz².
    let acc = (0..dem.rows())
        .into_par_iter()
        .map(|r| {
            let mut a = vec![[0.0f64; 8]; bands.len()];
            for c in 0..cols {
                let (x, y) = dem.cell_centre(r, c);
                let d = ((x - rover_xy[0]).powi(2) + (y - rover_xy[1]).powi(2)).sqrt();
                for (b, &(lo, hi)) in bands.iter().enumerate() {
                    if d < lo || d >= hi {
                        continue;
                    }
                    a[b][1] += 1.0;
                    let h = dem.at(r, c);
                    let Some(t) = truth(x, y) else { continue };
                    if h.is_nan() {
                        continue;
                    }
                    let e = f64::from(h) - t;
                    a[b][0] += 1.0;
                    a[b][2] += e.abs();
                    a[b][3] += e * e;
                    a[b][4] += e;
                    if let Some(s) = sigma.map(|s| f64::from(s[r * cols + c]))
                        && s > 0.0
                        && s.is_finite()
                    {
                        a[b][5] += 1.0;
                        a[b][6] += f64::from(u8::from(e.abs() < 2.0 * s));
                        a[b][7] += (e / s).powi(2);
                    }
                }
            }
            a
        })
        .collect::<Vec<_>>()
        .into_iter()
        // Summed in row order: the same bits for any thread count.
        .fold(vec![[0.0f64; 8]; bands.len()], |mut x, y| {
            for (a, b) in x.iter_mut().zip(&y) {
                for k in 0..8 {
                    a[k] += b[k];
                }
            }
            x
        });
    bands
        .iter()
        .zip(acc)
        .map(|(&(lo, hi), a)| {
            let n = a[0];
            let div = |v: f64, n: f64| if n > 0.0 { v / n } else { f64::NAN };
            BandError {
                from_m: lo,
                to_m: hi,
                cells: n as usize,
                cells_in_band: a[1] as usize,
                mae_m: div(a[2], n),
                rms_m: div(a[3], n).sqrt(),
                bias_m: div(a[4], n),
                within_2sigma: div(a[6], a[5]),
                rms_z: div(a[7], a[5]).sqrt(),
            }
        })
        .collect()
}

/// A truth function from a DEM raster (bilinear between cell centres).
pub fn dem_truth(truth: &Dem) -> impl Fn(f64, f64) -> Option<f64> + Sync + '_ {
    move |x, y| truth.sample(x, y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_data::{NavcamPair, Telemetry};
    use roverloc_geom::camera::Pinhole;
    use roverloc_image::image::Image;
    use roverloc_image::synthetic::Texture;

    /// True ground: a gentle slope, elevation up.
    fn ground(x: f64, y: f64) -> f64 {
        -0.6 + 0.05 * x - 0.02 * y
    }

    /// A rig with 256-px ideal Navcams (the built-in geometry).
    fn rig(px: u32) -> RoverModel {
        let mut rig = RoverModel::yutu2_like();
        let f = 512.0 / 23.45f64.to_radians().tan() * f64::from(px) / 1024.0;
        let c = (f64::from(px) - 1.0) / 2.0;
        let nav = Camera::Pinhole(Pinhole::ideal(px, px, f, f, c, c).unwrap());
        rig.cameras.navcam_l = nav.clone();
        rig.cameras.navcam_r = nav;
        rig
    }

    /// Renders what a camera at `T_world_cam` sees of the textured slope (ray–plane
    /// intersection, 2 × 2 supersampling).
    fn render(cam: &Camera, T_world_cam: &Se3, tex: &Texture) -> Image<u8> {
        let (w, h) = cam.image_size();
        let mut out = vec![0u8; (w * h) as usize];
        for v in 0..h {
            for u in 0..w {
                let mut acc = 0.0;
                for (a, b) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                    let d = cam
                        .unproject(&Vector2::new(f64::from(u) + a, f64::from(v) + b))
                        .unwrap();
                    let (o, d) = (T_world_cam.translation, T_world_cam.r() * d);
                    // Plane: z = −ground(x, y) = 0.6 − 0.05 x + 0.02 y.
                    let n = Vector3::new(0.05, -0.02, 1.0);
                    let t = (0.6 - n.dot(&o)) / n.dot(&d);
                    let p = o + t * d;
                    acc += if t > 0.0 {
                        tex.value(p.x * 150.0, p.y * 150.0)
                    } else {
                        0.0
                    };
                }
                out[(v * w + u) as usize] = (acc / 4.0 * 255.0).round().clamp(0.0, 255.0) as u8;
            }
        }
        Image::from_vec(w, h, out).unwrap()
    }

    fn station(dir: &Path, rig: &RoverModel, constant: bool) -> Station {
        let tex = Texture::new(5);
        let mut pairs = vec![];
        for (k, yaw) in [-15.0f64, 15.0].iter().enumerate() {
            let t = vec![0.0, yaw.to_radians(), (-30f64).to_radians()];
            let T_l = rig.T_rover_navcam_l(&t).unwrap();
            let T_r = T_l * rig.T_navcam_l_navcam_r();
            let (l, r) = (dir.join(format!("l{k}.png")), dir.join(format!("r{k}.png")));
            for (path, T, cam) in [
                (&l, T_l, &rig.cameras.navcam_l),
                (&r, T_r, &rig.cameras.navcam_r),
            ] {
                let mut img = render(cam, &T, &tex);
                if constant {
                    img = img.map(|_| 128);
                }
                roverloc_image::io::write_png_u8(path, &img).unwrap();
            }
            pairs.push(NavcamPair {
                index: k,
                left: l,
                right: r,
                joint_names: vec!["expand".into(), "yaw".into(), "pitch".into()],
                joint_angles_rad: t,
            });
        }
        Station {
            dir: dir.into(),
            file: dir.join("station.toml"),
            index: 0,
            time_s: 0.0,
            telemetry: Telemetry {
                imu_ypr_rad: [0.0; 3],
                odometry_position_m: Vector3::zeros(),
                odometer_distance_m: 0.0,
                T_world_rover: Se3::identity(),
            },
            navcam_pairs: pairs,
            hazcam_pair: None,
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("roverloc-terrain-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_textured_slope_is_reconstructed_with_consistent_sigma() {
        let dir = tmp("slope");
        let rig = rig(256);
        let st = station(&dir, &rig, false);
        let opts = TerrainOptions {
            half_size_m: 5.0,
            cell_m: 0.04,
            keep_points: true,
            ..TerrainOptions::default()
        };
        let t = station_terrain(&st, &rig, None, &opts).unwrap();
        assert_eq!(t.pairs.len(), 2);
        assert!(
            t.pairs
                .iter()
                .all(|p| p.skipped.is_none() && p.density > 0.5)
        );
        assert_eq!(t.points.len(), t.point_count);
        let errs = terrain_errors(
            &t.dem,
            &|x, y| Some(ground(x, y)),
            [0.0, 0.0],
            &[(1.5, 3.0), (3.0, 5.0)],
        );
        for e in &errs {
            assert!(e.cells > 500, "{e:?}");
            assert!(e.mae_m < 0.01, "{e:?}");
            assert!(e.rms_z > 0.2 && e.rms_z < 5.0, "{e:?}");
        }
        // Nearer is better.
        assert!(errs[0].mae_m < errs[1].mae_m);
        // The DOM has grey values where the DEM has elevations, and only there.
        let seen = t.dom.iter().filter(|g| !g.is_nan()).count();
        assert!(seen as f64 > 0.8 * (t.dem.rows() * t.dem.cols() - t.dem.holes()) as f64);
        assert!(
            t.dom
                .iter()
                .zip(t.dem.elevation())
                .all(|(g, h)| g.is_nan() || !h.is_nan())
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn textureless_and_mismatched_images_are_clear_errors() {
        let dir = tmp("flat");
        let rig = rig(128);
        let st = station(&dir, &rig, true);
        let e = station_terrain(&st, &rig, None, &TerrainOptions::default()).unwrap_err();
        assert!(matches!(e, TerrainError::NoPoints { .. }), "{e}");
        assert!(e.to_string().contains("textureless"), "{e}");
        // A rig whose cameras are bigger than the images.
        let big = super::tests::rig(160);
        let e = station_terrain(&st, &big, None, &TerrainOptions::default()).unwrap_err();
        assert!(matches!(e, TerrainError::Image { .. }), "{e}");
        assert!(e.to_string().contains("128×128 pixels"), "{e}");
        let bad = TerrainOptions {
            cell_m: 0.0,
            ..TerrainOptions::default()
        };
        assert!(matches!(
            station_terrain(&st, &rig, None, &bad),
            Err(TerrainError::BadOption { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn band_errors_count_and_measure() {
        let g = roverloc_terrain::dem::Georef {
            north_edge: 2.0,
            west_edge: -2.0,
            cell: 0.5,
        };
        let dem = Dem::from_fn(8, 8, g, |x, y| Some(ground(x, y) + 0.01)).unwrap();
        let dem = dem.with_sigma(vec![0.01; 64]).unwrap();
        let e = terrain_errors(
            &dem,
            &|x, y| Some(ground(x, y)),
            [0.0, 0.0],
            &[(0.0, 1.0), (0.0, 10.0)],
        );
        assert_eq!(e[1].cells, 64);
        assert!((e[1].mae_m - 0.01).abs() < 1e-6 && (e[1].bias_m - 0.01).abs() < 1e-6);
        assert!((e[1].rms_z - 1.0).abs() < 1e-3);
        assert_eq!(e[0].cells, e[0].cells_in_band);
        assert!(e[0].cells < 64);
    }
}
