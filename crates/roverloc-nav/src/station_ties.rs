//! Tie points of one station: SIFT features in every Navcam and Hazcam image, pairwise matches
//! checked against the station's approximate geometry, multi-degree tracks, and their
//! forward intersection with covariance in the rover frame.
//!
//! Problem (seed 002 §3–4): link all Navcam pairs of a station and the Hazcam pair into one
//! image network — stereo partners within each pair, overlaps of neighbouring Navcam pairs,
//! and Navcam ↔ Hazcam (pinhole vs fisheye, different height) — so that a block adjustment
//! can refine the Navcam poses on the mast.
//!
//! Method:
//! 1. SIFT ([`roverloc_image::sift`]) on every image; descriptors matched per image pair by
//!    the ratio test with a mutual check ([`roverloc_image::matching`]).
//! 2. Image pairs: the stereo pairs (L/R of each Navcam pair, the Hazcam pair) and every
//!    cross pair whose optical axes (at the telemetry poses) are closer than
//!    [`TieOptions::navcam_overlap_deg`] (Navcam L–L) or [`TieOptions::hazcam_overlap_deg`]
//!    (Navcam L – Hazcam L).
//! 3. Geometric check with the approximate poses (mast chain at the telemetry angles, the
//!    calibrated Hazcam mount): the two rays are intersected (midpoint), the point must lie in
//!    front of both cameras within [`TieOptions::depth_range_m`] and reproject within
//!    [`TieOptions::stereo_tolerance_px`] (fixed stereo geometry, exact) or
//!    [`TieOptions::cross_tolerance_px`] (cross pairs carry the joint-angle error). A model-free
//!    check is used because the Hazcam is a fisheye (no fundamental matrix between pixels).
//!    Navcam L – Hazcam L (pinhole vs fisheye, 3–4× scale change) is matched *guided*: every
//!    left-Navcam feature with a stereo partner is intersected in its own pair, projected into
//!    the Hazcam at the approximate poses, and matched to the Hazcam feature within
//!    [`TieOptions::guided_radius_px`] whose descriptor is nearest, if that distance is below
//!    [`TieOptions::guided_ratio`] times the distance to the nearest other Hazcam feature
//!    within [`TieOptions::guided_context_px`] of the prediction.
//! 4. Tracks by union–find ([`roverloc_image::tie_points`]); a track with two features of one
//!    image is dropped.
//! 5. Forward intersection of every track ([`roverloc_geom::triangulation`]) in normalized
//!    coordinates of each camera (the pixel covariance mapped through the model's Jacobian;
//!    observations more than 75° off axis are not used), with its covariance.
//! 6. Selection (seed 002 §5.1: "the tie points should be selected from the lower part of the
//!    overlapping areas", where the intersection is most precise): for every link between two
//!    camera pairs, the [`TieOptions::max_ties_per_link`] tracks with the smallest position
//!    covariance are marked for the adjustment; tracks within one stereo pair only are kept
//!    for localization.
//!
//! Conventions: the station's `world` is the rover frame (`p_rover`); pixels are camera
//! pixels (centre of the top-left pixel is (0, 0)). Failure modes: an unreadable image is an
//! error; too few matches are a result (empty links, reported in [`TieStats`]).

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rayon::prelude::*;
use roverloc_data::Station;
use roverloc_geom::camera::{Camera, CameraModel};
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::RoverModel;
use roverloc_geom::triangulation::{Method, View, triangulate};
use roverloc_image::matching::{MatchOptions, match_l2};
use roverloc_image::sift::{Descriptor, SiftOptions, sift};
use roverloc_image::tie_points::{PairMatch, build_tracks};

use crate::NavError;

/// Which camera took an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraRole {
    /// Left Navcam.
    NavcamL,
    /// Right Navcam.
    NavcamR,
    /// Left Hazcam.
    HazcamL,
    /// Right Hazcam.
    HazcamR,
}

/// One image of a station with its camera and approximate pose.
#[derive(Debug, Clone)]
pub struct StationImage {
    /// The camera.
    pub role: CameraRole,
    /// Position of its Navcam pair in [`Station::navcam_pairs`] (`None` for the Hazcam).
    pub pair: Option<usize>,
    /// Camera model.
    pub camera: Camera,
    /// Approximate `T_rover_cam`: mast chain at the telemetry angles, or the Hazcam mount.
    pub T_rover_cam: Se3,
    /// Image file.
    pub path: PathBuf,
}

/// Images of a station in a fixed order: `L_0, R_0, L_1, R_1, …, H_l, H_r`.
#[derive(Debug, Clone)]
pub struct StationSetup {
    /// The images.
    pub images: Vec<StationImage>,
    /// Number of Navcam pairs.
    pub navcam_pairs: usize,
    /// Whether the Hazcam pair is present.
    pub has_hazcam: bool,
}

impl StationSetup {
    /// The images of a station with their telemetry poses.
    ///
    /// # Errors
    /// [`NavError::Mast`] when the mast chain rejects a pair's joint angles.
    pub fn new(station: &Station, rig: &RoverModel) -> Result<Self, NavError> {
        let mut images = Vec::new();
        let T_l_r = rig.T_navcam_l_navcam_r();
        for (k, p) in station.navcam_pairs.iter().enumerate() {
            let T = rig
                .T_rover_navcam_l(&p.joint_angles_rad)
                .map_err(|e| NavError::Mast {
                    pair: p.index,
                    what: e.to_string(),
                })?;
            images.push(StationImage {
                role: CameraRole::NavcamL,
                pair: Some(k),
                camera: rig.cameras.navcam_l.clone(),
                T_rover_cam: T,
                path: p.left.clone(),
            });
            images.push(StationImage {
                role: CameraRole::NavcamR,
                pair: Some(k),
                camera: rig.cameras.navcam_r.clone(),
                T_rover_cam: T * T_l_r,
                path: p.right.clone(),
            });
        }
        if let Some(h) = &station.hazcam_pair {
            images.push(StationImage {
                role: CameraRole::HazcamL,
                pair: None,
                camera: rig.cameras.hazcam_l.clone(),
                T_rover_cam: rig.T_rover_hazcam_l(),
                path: h.left.clone(),
            });
            images.push(StationImage {
                role: CameraRole::HazcamR,
                pair: None,
                camera: rig.cameras.hazcam_r.clone(),
                T_rover_cam: rig.T_rover_hazcam_r(),
                path: h.right.clone(),
            });
        }
        Ok(Self {
            images,
            navcam_pairs: station.navcam_pairs.len(),
            has_hazcam: station.hazcam_pair.is_some(),
        })
    }

    /// The camera-pair block of an image: Navcam pair position, or `navcam_pairs` for the
    /// Hazcam pair.
    pub fn block_of(&self, image: usize) -> usize {
        self.images[image].pair.unwrap_or(self.navcam_pairs)
    }

    /// Number of camera-pair blocks (Navcam pairs plus the Hazcam pair if present).
    pub fn blocks(&self) -> usize {
        self.navcam_pairs + usize::from(self.has_hazcam)
    }
}

/// Options of [`station_tie_points`].
#[derive(Debug, Clone, PartialEq)]
pub struct TieOptions {
    /// SIFT options (at most this many features per image, strongest first).
    pub sift: SiftOptions,
    /// Ratio-test threshold.
    pub ratio: f32,
    /// Reprojection tolerance within a stereo pair, pixels.
    pub stereo_tolerance_px: f64,
    /// Reprojection tolerance between different pairs (joint-angle errors), pixels.
    pub cross_tolerance_px: f64,
    /// Accepted intersection depths, metres.
    pub depth_range_m: (f64, f64),
    /// Navcam L–L pairs are matched when their optical axes are closer than this, degrees.
    pub navcam_overlap_deg: f64,
    /// Navcam L – Hazcam L pairs are matched when their axes are closer than this, degrees.
    pub hazcam_overlap_deg: f64,
    /// Tie points per link between two camera pairs used by the adjustment.
    pub max_ties_per_link: usize,
    /// Guided Navcam → Hazcam matching: search radius around the predicted pixel, pixels.
    pub guided_radius_px: f64,
    /// Guided matching: the best candidate's descriptor distance must be below this times the
    /// distance to the nearest other feature within [`TieOptions::guided_context_px`].
    pub guided_ratio: f32,
    /// Guided matching: the ratio test compares with the features within this many pixels of
    /// the predicted pixel (those a wrong match could come from given the pose errors);
    /// `f64::INFINITY` (default): the whole image. Measured (`roverloc bench stations
    /// --seeds 1,2,3,4,5 --stations 10`) with 48 px: the Hazcam enters the adjustment at
    /// most stations and BA+Geometry runs on all seeds (δ 20 mm, 0.65°), but the proposed
    /// method gets worse (δ 1.12 → 1.44 mm, 0.137 → 0.175°, pair-pose NEES 4.4 → 12.6): the
    /// extra Navcam–Hazcam ties or the Hazcam prior are less accurate than they are weighted.
    pub guided_context_px: f64,
    /// Image-point precision used for the intersection covariance, pixels.
    pub pixel_sigma_px: f64,
}

impl Default for TieOptions {
    fn default() -> Self {
        Self {
            // Lunar renders are dark and low in contrast: OpenCV's 0.04 finds ~80 features
            // in a 512-px Navcam image, 0.01 about 1100.
            sift: SiftOptions {
                max_features: 2000,
                contrast_threshold: 0.01,
                upsample: false,
                ..SiftOptions::default()
            },
            ratio: 0.8,
            stereo_tolerance_px: 1.5,
            cross_tolerance_px: 12.0,
            depth_range_m: (0.3, 40.0),
            navcam_overlap_deg: 40.0,
            hazcam_overlap_deg: 80.0,
            max_ties_per_link: 100,
            guided_radius_px: 8.0,
            guided_ratio: 0.9,
            guided_context_px: f64::INFINITY,
            pixel_sigma_px: 0.2,
        }
    }
}

/// Features of one image.
#[derive(Debug, Clone, Default)]
pub struct ImageFeatures {
    /// Keypoint pixels.
    pub pixels: Vec<Vector2<f64>>,
    /// Descriptors.
    pub descriptors: Vec<Descriptor>,
}

/// A tie point of the station.
#[derive(Debug, Clone)]
pub struct TiePoint {
    /// Observations: image index (into [`StationSetup::images`]) and pixel.
    pub observations: Vec<(usize, Vector2<f64>)>,
    /// Descriptor of its first Navcam-left observation (for matching across stations).
    pub descriptor: Option<Descriptor>,
    /// Forward intersection at the approximate poses, rover frame, metres.
    pub p_rover: Vector3<f64>,
    /// Its covariance, m² (image noise only).
    pub cov_rover: Matrix3<f64>,
    /// Selected for the block adjustment (links two camera pairs; selection rule).
    pub for_adjustment: bool,
}

/// Matching statistics of one image pair.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LinkStats {
    /// First image.
    pub a: usize,
    /// Second image.
    pub b: usize,
    /// Putative (ratio + mutual) matches.
    pub putative: usize,
    /// Matches passing the geometric check.
    pub accepted: usize,
}

/// Statistics of [`station_tie_points`].
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TieStats {
    /// Features per image.
    pub features: Vec<usize>,
    /// Matched image pairs.
    pub links: Vec<LinkStats>,
    /// Tracks kept.
    pub tracks: usize,
    /// Tracks dropped as inconsistent (two features of one image).
    pub inconsistent: usize,
    /// Tracks by degree (number of images).
    pub by_degree: BTreeMap<usize, usize>,
    /// Tracks spanning two or more camera pairs.
    pub cross_pair: usize,
    /// Tracks selected for the adjustment.
    pub selected: usize,
    /// Seconds in feature extraction.
    pub time_features_s: f64,
    /// Seconds in matching, tracks and intersection.
    pub time_matching_s: f64,
}

/// Tie points of a station with their images and statistics.
#[derive(Debug, Clone)]
pub struct StationTies {
    /// The images and approximate poses.
    pub setup: StationSetup,
    /// Tie points.
    pub points: Vec<TiePoint>,
    /// Statistics.
    pub stats: TieStats,
}

fn axis_angle_deg(a: &Se3, b: &Se3) -> f64 {
    let z = Vector3::z();
    let (za, zb) = (a.rotation * z, b.rotation * z);
    za.dot(&zb).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Image pairs to match: `(a, b, stereo)`.
fn image_pairs(setup: &StationSetup, opts: &TieOptions) -> Vec<(usize, usize, bool)> {
    let im = &setup.images;
    let mut out = Vec::new();
    for a in 0..im.len() {
        for b in a + 1..im.len() {
            let (ra, rb) = (im[a].role, im[b].role);
            let same_block = setup.block_of(a) == setup.block_of(b);
            let stereo = same_block
                && matches!(
                    (ra, rb),
                    (CameraRole::NavcamL, CameraRole::NavcamR)
                        | (CameraRole::HazcamL, CameraRole::HazcamR)
                );
            let angle = axis_angle_deg(&im[a].T_rover_cam, &im[b].T_rover_cam);
            let cross = !same_block
                && match (ra, rb) {
                    (CameraRole::NavcamL, CameraRole::NavcamL) => angle < opts.navcam_overlap_deg,
                    (CameraRole::NavcamL, CameraRole::HazcamL) => angle < opts.hazcam_overlap_deg,
                    _ => false,
                };
            if stereo || cross {
                out.push((a, b, stereo));
            }
        }
    }
    out
}

/// Midpoint intersection of two pixels at the given poses; the point if it lies in front of
/// both within the depth range and reprojects within `tol_px`.
pub fn check_pair(
    a: &StationImage,
    b: &StationImage,
    pa: &Vector2<f64>,
    pb: &Vector2<f64>,
    tol_px: f64,
    depth_range: (f64, f64),
) -> Option<Vector3<f64>> {
    let ra = a.camera.unproject_ray(pa)?;
    let rb = b.camera.unproject_ray(pb)?;
    let (oa, da) = (
        a.T_rover_cam.transform_point(&ra.origin),
        a.T_rover_cam.rotation * ra.direction,
    );
    let (ob, db) = (
        b.T_rover_cam.transform_point(&rb.origin),
        b.T_rover_cam.rotation * rb.direction,
    );
    // Closest points oa + s da, ob + t db.
    let w = oa - ob;
    let (aa, ab, bb) = (da.dot(&da), da.dot(&db), db.dot(&db));
    let (dw, ew) = (da.dot(&w), db.dot(&w));
    let den = aa * bb - ab * ab;
    if den.is_nan() || den <= 1e-12 {
        return None;
    }
    let s = (ab * ew - bb * dw) / den;
    let t = (aa * ew - ab * dw) / den;
    let ok = |d: f64| d > depth_range.0 && d < depth_range.1;
    if !(ok(s) && ok(t)) {
        return None;
    }
    let p = 0.5 * ((oa + s * da) + (ob + t * db));
    let qa = a
        .camera
        .project(&a.T_rover_cam.inverse().transform_point(&p))?;
    let qb = b
        .camera
        .project(&b.T_rover_cam.inverse().transform_point(&p))?;
    ((qa - pa).norm() <= tol_px && (qb - pb).norm() <= tol_px).then_some(p)
}

/// Forward intersection of observations at the given `T_rover_cam` poses, with covariance
/// (module doc, step 5). `pose_cov[i]` optionally adds the 6×6 covariance of the pose of
/// image `i` (right perturbation of `T_cam_rover`), each view's independently (for shared,
/// correlated pose errors use [`intersect_with_shares`]).
pub fn intersect(
    images: &[StationImage],
    T_rover_cam: &[Se3],
    observations: &[(usize, Vector2<f64>)],
    pixel_sigma_px: f64,
    pose_cov: Option<&[Option<nalgebra::Matrix6<f64>>]>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let views = intersection_views(images, T_rover_cam, observations, pixel_sigma_px)?;
    let views: Vec<View> = views
        .into_iter()
        .map(|(i, v)| match pose_cov.and_then(|p| p[i]) {
            Some(P) => v.with_pose_covariance(P),
            None => v,
        })
        .collect();
    let t = triangulate(&views, Method::Auto).ok()?;
    (t.min_depth_m > 0.2 && t.covariance.iter().all(|v| v.is_finite()))
        .then_some((t.p_world, t.covariance))
}

/// The views of a forward intersection: image index and view (normalized coordinates, the
/// pixel covariance mapped through the model's Jacobian); `None` with fewer than two usable.
fn intersection_views(
    images: &[StationImage],
    T_rover_cam: &[Se3],
    observations: &[(usize, Vector2<f64>)],
    pixel_sigma_px: f64,
) -> Option<Vec<(usize, View)>> {
    let mut views = Vec::with_capacity(observations.len());
    for (i, px) in observations {
        let cam = &images[*i].camera;
        let b = cam.unproject(px)?;
        if b.z < 0.26 {
            continue; // more than 75° off axis
        }
        let n = Vector2::new(b.x / b.z, b.y / b.z);
        let (_, J) = cam.project_with_jacobian(&Vector3::new(n.x, n.y, 1.0))?;
        let A = Matrix2::new(J[(0, 0)], J[(0, 1)], J[(1, 0)], J[(1, 1)]);
        let Ai = A.try_inverse()?;
        let cov = Ai * Ai.transpose() * (pixel_sigma_px * pixel_sigma_px);
        views.push((*i, View::new(T_rover_cam[*i].inverse(), n, cov)));
    }
    (views.len() >= 2).then_some(views)
}

/// A forward intersection that keeps the image-noise part of its covariance apart from the
/// pose errors of the camera-pair blocks it was seen from.
#[derive(Debug, Clone, PartialEq)]
pub struct SharedIntersection {
    /// The point, rover frame, metres.
    pub p_rover: Vector3<f64>,
    /// Covariance from image noise alone, m² (independent between points).
    pub cov_pixel: Matrix3<f64>,
    /// `(block, S_b)` per camera-pair block that saw the point (module doc of
    /// [`crate::station_localization`], step 1): a pose error `δ_b` of block `b` (right
    /// perturbation of its `T_cam_rover`) moves the point by `S_b [I, −[p]×] δ_b`, where
    /// `S_b = (Σ_i H_i)⁻¹ Σ_{i∈b} H_i` is the block's share of the views' information `H_i`.
    pub shares: Vec<(usize, Matrix3<f64>)>,
}

/// Forward intersection (as [`intersect`], without pose covariances) that also returns the
/// first-order effect of each camera-pair block's pose error on the point: all views of a
/// block move together, so the point moves with them (a point seen in one stereo pair only
/// moves rigidly with that pair, `S_b = I`).
pub fn intersect_with_shares(
    setup: &StationSetup,
    T_rover_cam: &[Se3],
    observations: &[(usize, Vector2<f64>)],
    pixel_sigma_px: f64,
) -> Option<SharedIntersection> {
    let views = intersection_views(&setup.images, T_rover_cam, observations, pixel_sigma_px)?;
    let plain: Vec<View> = views.iter().map(|(_, v)| *v).collect();
    let t = triangulate(&plain, Method::Auto).ok()?;
    if !(t.min_depth_m > 0.2 && t.covariance.iter().all(|v| v.is_finite())) {
        return None;
    }
    let p = t.p_world;
    let mut per_block: BTreeMap<usize, Matrix3<f64>> = BTreeMap::new();
    let mut total = Matrix3::zeros();
    for (i, v) in &views {
        let R = v.T_cam_world.r();
        let q = v.T_cam_world.transform_point(&p);
        // d(x/z, y/z)/dp_rover.
        let D = nalgebra::Matrix2x3::new(
            1.0 / q.z,
            0.0,
            -q.x / (q.z * q.z),
            0.0,
            1.0 / q.z,
            -q.y / (q.z * q.z),
        ) * R;
        let H = D.transpose() * v.cov_obs.try_inverse()? * D;
        *per_block
            .entry(setup.block_of(*i))
            .or_insert_with(Matrix3::zeros) += H;
        total += H;
    }
    let ti = total.try_inverse()?;
    let shares = per_block.into_iter().map(|(b, H)| (b, ti * H)).collect();
    Some(SharedIntersection {
        p_rover: p,
        cov_pixel: t.covariance,
        shares,
    })
}

/// SIFT features of every image of a station (in parallel).
///
/// # Errors
/// [`NavError::Image`] naming an unreadable image; [`NavError::Features`].
pub fn station_features(
    setup: &StationSetup,
    opts: &SiftOptions,
) -> Result<Vec<ImageFeatures>, NavError> {
    setup
        .images
        .par_iter()
        .map(|im| {
            let (img, _) = roverloc_image::io::read_gray(&im.path).map_err(|e| {
                // The reader's message may already start with the path.
                let what = e.to_string();
                let prefix = format!("{}: ", im.path.display());
                NavError::Image {
                    path: im.path.clone(),
                    what: what
                        .strip_prefix(&prefix)
                        .map_or(what.clone(), String::from),
                }
            })?;
            let (w, h) = im.camera.image_size();
            if img.size() != (w, h) {
                return Err(NavError::Image {
                    path: im.path.clone(),
                    what: format!(
                        "{}×{} pixels, the rig's camera is {w}×{h}",
                        img.width(),
                        img.height()
                    ),
                });
            }
            let f = sift(&img, opts).map_err(|e| NavError::Features {
                path: im.path.clone(),
                what: e.to_string(),
            })?;
            Ok(ImageFeatures {
                pixels: f.keypoints.iter().map(|k| Vector2::new(k.x, k.y)).collect(),
                descriptors: f.descriptors,
            })
        })
        .collect()
}

/// Tie points of a station (module doc).
///
/// # Errors
/// See [`station_features`] and [`StationSetup::new`].
pub fn station_tie_points(
    station: &Station,
    rig: &RoverModel,
    opts: &TieOptions,
) -> Result<StationTies, NavError> {
    let setup = StationSetup::new(station, rig)?;
    let t0 = std::time::Instant::now();
    let features = station_features(&setup, &opts.sift)?;
    let time_features_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let mut ties = tie_points_from_features(setup, &features, opts);
    ties.stats.time_features_s = time_features_s;
    ties.stats.time_matching_s = t1.elapsed().as_secs_f64();
    Ok(ties)
}

/// Steps 2–6 of the module doc on given features.
pub fn tie_points_from_features(
    setup: StationSetup,
    features: &[ImageFeatures],
    opts: &TieOptions,
) -> StationTies {
    let pairs = image_pairs(&setup, opts);
    let mopts = MatchOptions {
        ratio: opts.ratio,
        ..MatchOptions::default()
    };
    let is_guided = |a: usize, b: usize| {
        setup.images[a].role == CameraRole::NavcamL && setup.images[b].role == CameraRole::HazcamL
    };
    // Stereo points of every left-Navcam feature (for the guided matching).
    let stereo_points: Vec<Vec<Option<Vector3<f64>>>> = setup
        .images
        .par_iter()
        .enumerate()
        .map(|(a, im)| {
            let mut out = vec![None; features[a].pixels.len()];
            if im.role != CameraRole::NavcamL
                || !pairs.iter().any(|&(x, y, _)| x == a && is_guided(x, y))
            {
                return out;
            }
            let b = a + 1; // the right image of the pair
            let (fa, fb) = (&features[a], &features[b]);
            for m in match_l2(&fa.descriptors, &fb.descriptors, &mopts) {
                out[m.query] = check_pair(
                    im,
                    &setup.images[b],
                    &fa.pixels[m.query],
                    &fb.pixels[m.train],
                    opts.stereo_tolerance_px,
                    opts.depth_range_m,
                );
            }
            out
        })
        .collect();
    let results: Vec<(LinkStats, Vec<PairMatch>)> = pairs
        .par_iter()
        .map(|&(a, b, stereo)| {
            let (fa, fb) = (&features[a], &features[b]);
            let putative = if is_guided(a, b) {
                guided_matches(&setup.images[b], fa, fb, &stereo_points[a], opts)
            } else {
                match_l2(&fa.descriptors, &fb.descriptors, &mopts)
            };
            let tol = if stereo {
                opts.stereo_tolerance_px
            } else {
                opts.cross_tolerance_px
            };
            let accepted: Vec<_> = putative
                .iter()
                .filter(|m| {
                    check_pair(
                        &setup.images[a],
                        &setup.images[b],
                        &fa.pixels[m.query],
                        &fb.pixels[m.train],
                        tol,
                        opts.depth_range_m,
                    )
                    .is_some()
                })
                .map(|m| ((a as u32, m.query as u32), (b as u32, m.train as u32)))
                .collect();
            (
                LinkStats {
                    a,
                    b,
                    putative: putative.len(),
                    accepted: accepted.len(),
                },
                accepted,
            )
        })
        .collect();
    let mut stats = TieStats {
        features: features.iter().map(|f| f.pixels.len()).collect(),
        ..TieStats::default()
    };
    let mut all = Vec::new();
    for (s, m) in results {
        stats.links.push(s);
        all.extend(m);
    }
    let (tracks, report) = build_tracks(&all, 2);
    stats.inconsistent = report.inconsistent;
    let T: Vec<Se3> = setup.images.iter().map(|i| i.T_rover_cam).collect();
    let mut points: Vec<TiePoint> = tracks
        .par_iter()
        .filter_map(|t| {
            let obs: Vec<(usize, Vector2<f64>)> = t
                .observations
                .iter()
                .map(|&(i, f)| (i as usize, features[i as usize].pixels[f as usize]))
                .collect();
            let (p, cov) = intersect(&setup.images, &T, &obs, opts.pixel_sigma_px, None)?;
            let descriptor = t
                .observations
                .iter()
                .find(|(i, _)| setup.images[*i as usize].role == CameraRole::NavcamL)
                .map(|&(i, f)| features[i as usize].descriptors[f as usize]);
            Some(TiePoint {
                observations: obs,
                descriptor,
                p_rover: p,
                cov_rover: cov,
                for_adjustment: false,
            })
        })
        .collect();
    select_for_adjustment(&setup, &mut points, opts.max_ties_per_link);
    stats.tracks = points.len();
    for p in &points {
        *stats.by_degree.entry(p.observations.len()).or_default() += 1;
    }
    stats.cross_pair = points
        .iter()
        .filter(|p| blocks_of(&setup, p).len() > 1)
        .count();
    stats.selected = points.iter().filter(|p| p.for_adjustment).count();
    StationTies {
        setup,
        points,
        stats,
    }
}

/// Guided matching of the features `fa` (with stereo points `pts`, rover frame) into the
/// image `b` (module doc, step 3).
fn guided_matches(
    b: &StationImage,
    fa: &ImageFeatures,
    fb: &ImageFeatures,
    pts: &[Option<Vector3<f64>>],
    opts: &TieOptions,
) -> Vec<roverloc_image::matching::Match> {
    use roverloc_image::matching::MatchDescriptor;
    let T_b_rover = b.T_rover_cam.inverse();
    let r2 = opts.guided_radius_px * opts.guided_radius_px;
    let c2 = opts.guided_context_px.max(opts.guided_radius_px).powi(2);
    let mut out: Vec<roverloc_image::matching::Match> = Vec::new();
    for (q, p) in pts.iter().enumerate() {
        let Some(p) = p else { continue };
        let Some(pred) = b.camera.project(&T_b_rover.transform_point(p)) else {
            continue;
        };
        // Best candidate within the radius, and the two nearest descriptors within the
        // context radius (the features it could be confused with).
        let mut best = (usize::MAX, f32::INFINITY);
        let (mut g1, mut g2) = ((usize::MAX, f32::INFINITY), f32::INFINITY);
        for (j, (px, d)) in fb.pixels.iter().zip(&fb.descriptors).enumerate() {
            let e2 = (px - pred).norm_squared();
            if e2 > c2 {
                continue;
            }
            let dist = fa.descriptors[q].distance(d);
            if e2 <= r2 && dist < best.1 {
                best = (j, dist);
            }
            if dist < g1.1 {
                g2 = g1.1;
                g1 = (j, dist);
            } else if dist < g2 {
                g2 = dist;
            }
        }
        let other = if g1.0 == best.0 { g2 } else { g1.1 };
        if best.0 != usize::MAX && best.1 < opts.guided_ratio * other {
            out.push(roverloc_image::matching::Match {
                query: q,
                train: best.0,
                distance: best.1,
                ratio: best.1 / other,
            });
        }
    }
    // One Hazcam feature takes one Navcam feature: keep the nearest descriptor.
    out.sort_by(|x, y| {
        x.train
            .cmp(&y.train)
            .then(x.distance.total_cmp(&y.distance))
    });
    out.dedup_by_key(|m| m.train);
    out.sort_by_key(|m| m.query);
    out
}

fn blocks_of(setup: &StationSetup, p: &TiePoint) -> Vec<usize> {
    let mut b: Vec<usize> = p
        .observations
        .iter()
        .map(|(i, _)| setup.block_of(*i))
        .collect();
    b.sort_unstable();
    b.dedup();
    b
}

/// Step 6 of the module doc.
fn select_for_adjustment(setup: &StationSetup, points: &mut [TiePoint], per_link: usize) {
    let mut links: BTreeMap<(usize, usize), Vec<(f64, usize)>> = BTreeMap::new();
    for (k, p) in points.iter().enumerate() {
        let b = blocks_of(setup, p);
        for x in 0..b.len() {
            for y in x + 1..b.len() {
                links
                    .entry((b[x], b[y]))
                    .or_default()
                    .push((p.cov_rover.trace(), k));
            }
        }
    }
    for (_, mut v) in links {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, k) in v.iter().take(per_link) {
            points[k].for_adjustment = true;
        }
    }
}
