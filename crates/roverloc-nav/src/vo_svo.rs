//! Seed 004's essential-matrix stereo VO ("SVO"), a baseline of issue 10.
//!
//! # Problem
//!
//! The pose `T_world_cam` of the left camera of a rectified stereo pair at every frame, from
//! the images alone (the first frame is the world frame), by the motion of each camera from
//! its own two consecutive images — the epipolar geometry — with the stereo pair only fixing
//! the scale.
//!
//! # Method
//!
//! Seed 004 §3 (after its ref. \[12\]), frame to frame:
//! 1. Front end (shared with [`crate::vo`]): Shi–Tomasi corners of left image `k`, tracked into
//!    right image `k` (stereo KLT, forward–backward, same row, disparity ≥ `min_disparity_px`:
//!    the stereo point `X_lr¹`), and both tracked into images `k + 1` (left `k` → left `k+1`,
//!    right `k` → right `k+1`, KLT with the forward–backward check): the seed's "matching of
//!    features in all four images". A four-image track whose `k + 1` pair leaves its row
//!    (`|Δy| > max_row_error_px`) or has a negative disparity is dropped.
//! 2. No-parallax test: a rotation-only LO-RANSAC (2-point Kabsch,
//!    [`roverloc_geom::relpose::rotation_ransac`]) on the left tracks; when the median angle
//!    between `R b₁` and `b₂` over all left tracks is below `min_parallax_px` (pixels, at the
//!    focal length), the translation is unobservable (pure rotation, standing still), `E` is
//!    undefined and eq. (1) divides noise by noise: the motion is `(R, 0)` and the step is
//!    marked [`SvoCombination::RotationOnly`].
//! 3. Otherwise, per camera (left, right), `E` by the normalized 8-point in LO-RANSAC
//!    ([`roverloc_geom::relpose::eight_point_ransac()`]: 8-point samples, whitened Sampson
//!    distance at `threshold_sigmas` σ, cheirality picks one of the four SVD configurations)
//!    → `(R, t)` with `|t| = 1`.
//! 4. Scale, eq. (1): among that camera's RANSAC inliers that triangulate in front of both
//!    of its views with the unit translation (`X¹²`, the two-ray least-squares intersection
//!    [`roverloc_geom::relpose::decompose::intersect_depths`]), the `scale_points` (5) nearest
//!    by their stereo point give `μ = (1/5) Σ |X_lr¹| / |X_l¹²|` (left) and `λ` likewise for
//!    the right camera, with `X_lr¹` expressed in the right camera (`X − b eₓ`), so that both
//!    norms are taken from the same camera centre. `μ` and `λ` are the metric lengths of the
//!    cameras' translations (metres per frame), not dimensionless factors near 1.
//! 5. Combination: the right camera's motion is mapped into the left camera through the rig,
//!    `T_l2_l1 = T_l_r · T_r2_r1 · T_r_l` (`T_r_l` = translation `(−b, 0, 0)`); when it
//!    agrees with the left one (rotations within `max_rotation_disagreement_rad`,
//!    translations within `max_translation_disagreement` of their mean length) the two are
//!    averaged (rotation halfway along the geodesic, translations' mean:
//!    [`SvoCombination::Both`]); otherwise, or when only one camera has a motion, the one with
//!    more RANSAC inliers is used alone ([`SvoCombination::Left`] / [`SvoCombination::Right`]).
//!    The two estimates share the scene but not the image noise of the second camera, so
//!    averaging halves part of the variance; the consistency test keeps one camera's failure
//!    (a wrong cheirality pick, a bad scale from a mismatched near point) out of the
//!    average. `T_world_cam(k+1) = T_world_cam(k) · T_cam(k+1)_cam(k)⁻¹` (seed eq. 3).
//!
//! Source: seed 004 (§3, eqs. 1 and 3) and its ref. \[12\] for the scale from the 5 nearest
//! points; Hartley 1997 for the normalized 8-point. No refinement, no keyframes, no bundle
//! adjustment: the seed analyses this basic scheme (and finds it jagged and worse than PnP).
//!
//! # Conventions and failure modes
//!
//! `T_a_b` maps points from frame b to frame a; OpenCV camera frames; metres. A frame is
//! lost (motion taken as identity, reported in [`VoStep::lost`], the sequence goes on) with
//! fewer than `min_inliers` four-image tracks, or when neither camera gives a motion: fewer
//! than `min_inliers` RANSAC inliers, no model (planar scene: the 8-point's design is rank
//! deficient; pure rotation missed by step 2), fewer than `scale_points` inliers in front for
//! eq. (1). Outliers: RANSAC plus the cheirality test, but eq. (1) trusts its 5 nearest
//! inliers. A wrong temporal track among them biases one camera's scale (the consistency
//! test of step 5 catches it); a wrong stereo point biases `μ` and `λ` alike, since both
//! cameras share `X_lr¹`, and passes. Picking the 5 points with the *smallest* noisy stereo
//! depth also favours overestimated disparities, so eq. (1) is biased low. Drift grows
//! without bound.
//!
//! Measured (KITTI 06 frames 0–50, release, `roverloc vo --mode svo` then `roverloc eval`):
//! no frame lost, every frame `both`; `λ/μ` 1.000 ± 0.017; `μ` / ground-truth step length
//! median 0.965, mean 0.93 ± 0.11 with four frames at 0.5–0.8 (the jagged scale seed 004
//! reports); drift over 10–50 m 8.2 % and 2.34°/100 m, ATE (SE(3)) 1.49 m, against frame-to-
//! frame PnP's ([`crate::vo`]) 1.5 %, 2.19°/100 m, 0.20 m. 12–14 frames/s, 0.7–0.8× the
//! frame-to-frame PnP's rate (one more KLT pass, two RANSACs and one rotation RANSAC).

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::lie::Se3;
use roverloc_geom::ransac::RansacOptions;
use roverloc_geom::relpose::decompose::intersect_depths;
use roverloc_geom::relpose::{eight_point_ransac, rotation_angle_between, rotation_ransac};
use roverloc_image::GrayF32;
use roverloc_image::klt::track;
use roverloc_image::pyramid::Pyramid;

use crate::NavError;
use crate::vo::{
    StereoMatches, StereoRig, VoOptions, VoStep, check_frame_size, check_options, klt_options,
    stereo_matches,
};

/// Options of [`SvoVo`].
#[derive(Debug, Clone, PartialEq)]
pub struct SvoOptions {
    /// Front end, noise σ, RANSAC threshold (σ), `min_inliers`, seed (its `pnp` is unused).
    pub vo: VoOptions,
    /// Nearest points in eq. (1) (the seed: 5).
    pub scale_points: usize,
    /// Median parallax (pixels) below which the motion is taken as a pure rotation.
    pub min_parallax_px: f64,
    /// Largest angle between the left and the mapped right rotation for averaging (rad).
    pub max_rotation_disagreement_rad: f64,
    /// Largest `|t_l − t_r|` for averaging, as a fraction of their mean length.
    pub max_translation_disagreement: f64,
    /// RANSAC iterations (at least / at most).
    pub ransac_min_iterations: usize,
    /// See [`Self::ransac_min_iterations`].
    pub ransac_max_iterations: usize,
}

impl Default for SvoOptions {
    fn default() -> Self {
        Self {
            vo: VoOptions::default(),
            scale_points: 5,
            min_parallax_px: 1.0,
            max_rotation_disagreement_rad: 0.5_f64.to_radians(),
            max_translation_disagreement: 0.25,
            ransac_min_iterations: 50,
            ransac_max_iterations: 2000,
        }
    }
}

/// Which estimate the motion of a frame is (module doc, steps 2 and 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SvoCombination {
    /// The left and the mapped right motion, averaged.
    Both,
    /// The left camera's alone.
    Left,
    /// The right camera's (mapped into the left camera) alone.
    Right,
    /// No parallax: the rotation, translation zero.
    RotationOnly,
}

impl SvoCombination {
    /// Its name in reports (`both`, `left`, `right`, `rotation-only`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Both => "both",
            Self::Left => "left",
            Self::Right => "right",
            Self::RotationOnly => "rotation-only",
        }
    }
}

/// Why a frame has no motion (module doc).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SvoFailure {
    /// Too few four-image tracks.
    #[error("{0} four-image tracks")]
    TooFewTracks(usize),
    /// Neither camera gave a motion.
    #[error("left camera: {left}; right camera: {right}")]
    NoCamera {
        /// Why the left camera failed.
        left: String,
        /// Why the right camera failed.
        right: String,
    },
}

/// Tracks of the same points in the four images of two consecutive stereo frames (pixels),
/// with their stereo points `X_lr¹` in left camera 1.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FourViewTracks {
    /// Left image 1.
    pub left1: Vec<Vector2<f64>>,
    /// Right image 1.
    pub right1: Vec<Vector2<f64>>,
    /// Left image 2.
    pub left2: Vec<Vector2<f64>>,
    /// Right image 2.
    pub right2: Vec<Vector2<f64>>,
    /// Stereo points of frame 1 in left camera 1 (metres).
    pub points1: Vec<Vector3<f64>>,
}

/// The motion of one stereo frame to the next (module doc, steps 2–5).
#[derive(Debug, Clone, PartialEq)]
pub struct SvoMotion {
    /// `T_cam(k+1)_cam(k)` of the left camera, metric.
    pub T_cam2_cam1: Se3,
    /// Left scale `μ` (metres; `None` when the left camera has no motion or at no parallax).
    pub mu: Option<f64>,
    /// Right scale `λ` (metres; as `mu`).
    pub lambda: Option<f64>,
    /// RANSAC inliers of the left `E` (0 when it did not run or failed).
    pub inliers_left: usize,
    /// RANSAC inliers of the right `E`.
    pub inliers_right: usize,
    /// Tracks supporting the motion used (both: inliers of both; rotation only: of `R`).
    pub inliers: usize,
    /// Median left parallax after the rotation-only fit (pixels; NaN when that fit failed).
    pub parallax_px: f64,
    /// Which estimate the motion is.
    pub used: SvoCombination,
    /// Why a camera gave no motion (`None` when both did or at no parallax).
    pub camera_failure: Option<String>,
}

/// One camera's metric motion (module doc, steps 3–4).
struct CameraMotion {
    T: Se3,
    scale: f64,
    inliers: Vec<bool>,
}

/// `K⁻¹ [u, v, 1]ᵀ` (z = 1).
fn bearing(K_inv: &Matrix3<f64>, u: &Vector2<f64>) -> Vector3<f64> {
    let m = K_inv * Vector3::new(u.x, u.y, 1.0);
    m / m.z
}

/// Eq. (1): the mean of `|X_lr¹| / |X¹²|` over the `n` nearest inliers (by `|X_lr¹|`) that
/// triangulate in front of both views under the unit-length `T`.
fn scale_from_nearest(
    T: &Se3,
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    stereo: &[Vector3<f64>],
    inliers: &[bool],
    n: usize,
) -> Result<f64, String> {
    let mut cand: Vec<(f64, f64)> = (0..b1.len())
        .filter(|&i| inliers[i])
        .filter_map(|i| match intersect_depths(T, &b1[i], &b2[i]) {
            Some((l1, l2)) if l1 > 0.0 && l2 > 0.0 => {
                let r = stereo[i].norm();
                Some((r, r / (l1 * b1[i].norm())))
            }
            _ => None,
        })
        .collect();
    if cand.len() < n.max(1) {
        return Err(format!(
            "{} inliers in front for the scale ({n} needed)",
            cand.len()
        ));
    }
    cand.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(cand[..n].iter().map(|c| c.1).sum::<f64>() / n as f64)
}

fn ransac_options(opts: &SvoOptions) -> RansacOptions {
    RansacOptions {
        threshold: opts.vo.threshold_sigmas,
        min_iterations: opts.ransac_min_iterations,
        max_iterations: opts.ransac_max_iterations,
        ..RansacOptions::default()
    }
}

/// Steps 3–4 for one camera.
fn camera_motion(
    b1: &[Vector3<f64>],
    b2: &[Vector3<f64>],
    stereo: &[Vector3<f64>],
    sigma: f64,
    opts: &SvoOptions,
    rng: &mut StdRng,
) -> Result<CameraMotion, String> {
    let r =
        eight_point_ransac(b1, b2, sigma, &ransac_options(opts), rng).map_err(|e| e.to_string())?;
    let n_in = r.inliers.iter().filter(|b| **b).count();
    if n_in < opts.vo.min_inliers {
        return Err(format!("{n_in} RANSAC inliers"));
    }
    let scale = scale_from_nearest(
        &r.T_cam2_cam1,
        b1,
        b2,
        stereo,
        &r.inliers,
        opts.scale_points,
    )?;
    let T = Se3::new(r.T_cam2_cam1.rotation, r.T_cam2_cam1.translation * scale);
    Ok(CameraMotion {
        T,
        scale,
        inliers: r.inliers,
    })
}

/// Step 5's consistency test.
fn consistent(a: &Se3, b: &Se3, opts: &SvoOptions) -> bool {
    let rot = rotation_angle_between(&a.r(), &b.r());
    let mean = 0.5 * (a.translation.norm() + b.translation.norm());
    rot <= opts.max_rotation_disagreement_rad
        && (a.translation - b.translation).norm() <= opts.max_translation_disagreement * mean
}

/// The left camera's motion from the four-image tracks of two stereo frames (module doc,
/// steps 2–5); `rng` drives the RANSACs.
///
/// # Errors
/// [`SvoFailure`] when there is no motion (module doc).
pub fn estimate_motion(
    rig: &StereoRig,
    K_inv: &Matrix3<f64>,
    opts: &SvoOptions,
    tracks: &FourViewTracks,
    rng: &mut StdRng,
) -> Result<SvoMotion, SvoFailure> {
    let n = tracks.left1.len();
    if n < opts.vo.min_inliers.max(8) {
        return Err(SvoFailure::TooFewTracks(n));
    }
    let f = (rig.K[(0, 0)] * rig.K[(1, 1)]).sqrt();
    let sigma = opts.vo.sigma_px / f;
    let bs = |px: &[Vector2<f64>]| -> Vec<Vector3<f64>> {
        px.iter().map(|u| bearing(K_inv, u)).collect()
    };
    let (l1, l2, r1, r2) = (
        bs(&tracks.left1),
        bs(&tracks.left2),
        bs(&tracks.right1),
        bs(&tracks.right2),
    );
    // Step 2: no parallax → (R, 0).
    let rot = rotation_ransac(&l1, &l2, sigma, &ransac_options(opts), rng).ok();
    let parallax_px = rot.as_ref().map_or(f64::NAN, |r| {
        let mut a: Vec<f64> = l1
            .iter()
            .zip(&l2)
            .map(|(p, q)| f * q.normalize().cross(&(r.R * p.normalize())).norm())
            .collect();
        a.sort_by(f64::total_cmp);
        a[a.len() / 2]
    });
    if let Some(r) = &rot
        && parallax_px < opts.min_parallax_px
        && let Some(T) = Se3::from_rt(&r.R, &Vector3::zeros())
    {
        return Ok(SvoMotion {
            T_cam2_cam1: T,
            mu: None,
            lambda: None,
            inliers_left: 0,
            inliers_right: 0,
            inliers: r.inliers.iter().filter(|b| **b).count(),
            parallax_px,
            used: SvoCombination::RotationOnly,
            camera_failure: None,
        });
    }
    // Steps 3–4 per camera; the right camera's stereo points in its own frame.
    let b = rig.baseline_m;
    let stereo_r: Vec<Vector3<f64>> = tracks
        .points1
        .iter()
        .map(|p| p - Vector3::new(b, 0.0, 0.0))
        .collect();
    let left = camera_motion(&l1, &l2, &tracks.points1, sigma, opts, rng);
    let right = camera_motion(&r1, &r2, &stereo_r, sigma, opts, rng);
    // Step 5: the right motion in the left camera, T_l_r · T_r2_r1 · T_r_l.
    let T_r_l = Se3::new(
        roverloc_geom::lie::So3::identity(),
        Vector3::new(-b, 0.0, 0.0),
    );
    let count = |m: &[bool]| m.iter().filter(|x| **x).count();
    let mut out = SvoMotion {
        T_cam2_cam1: Se3::identity(),
        mu: left.as_ref().ok().map(|m| m.scale),
        lambda: right.as_ref().ok().map(|m| m.scale),
        inliers_left: left.as_ref().map_or(0, |m| count(&m.inliers)),
        inliers_right: right.as_ref().map_or(0, |m| count(&m.inliers)),
        inliers: 0,
        parallax_px,
        used: SvoCombination::Both,
        camera_failure: None,
    };
    match (left, right) {
        (Ok(l), Ok(r)) => {
            let T_r = T_r_l.inverse() * r.T * T_r_l;
            if consistent(&l.T, &T_r, opts) {
                out.T_cam2_cam1 = Se3::new(
                    l.T.rotation.interpolate(&T_r.rotation, 0.5),
                    0.5 * (l.T.translation + T_r.translation),
                );
                out.inliers = (0..n).filter(|&i| l.inliers[i] && r.inliers[i]).count();
            } else if out.inliers_left >= out.inliers_right {
                out.T_cam2_cam1 = l.T;
                out.inliers = out.inliers_left;
                out.used = SvoCombination::Left;
            } else {
                out.T_cam2_cam1 = T_r;
                out.inliers = out.inliers_right;
                out.used = SvoCombination::Right;
            }
        }
        (Ok(l), Err(why)) => {
            out.T_cam2_cam1 = l.T;
            out.inliers = out.inliers_left;
            out.used = SvoCombination::Left;
            out.camera_failure = Some(format!("right camera: {why}"));
        }
        (Err(why), Ok(r)) => {
            out.T_cam2_cam1 = T_r_l.inverse() * r.T * T_r_l;
            out.inliers = out.inliers_right;
            out.used = SvoCombination::Right;
            out.camera_failure = Some(format!("left camera: {why}"));
        }
        (Err(left), Err(right)) => return Err(SvoFailure::NoCamera { left, right }),
    }
    Ok(out)
}

/// What [`SvoVo::step`] did for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SvoStep {
    /// Pose, counts (`inliers`: [`SvoMotion::inliers`]) and the lost flag.
    pub step: VoStep,
    /// The motion's details (`None` for the first frame and lost frames).
    pub motion: Option<SvoMotion>,
}

/// The previous frame: both pyramids and its stereo matches.
struct Frame {
    left: Pyramid,
    right: Pyramid,
    stereo: StereoMatches,
}

/// Seed 004's SVO (module doc). Feed the frames in order with [`SvoVo::step`].
pub struct SvoVo {
    rig: StereoRig,
    K_inv: Matrix3<f64>,
    opts: SvoOptions,
    prev: Option<Frame>,
    T_world_cam: Se3,
    frame: u64,
}

impl SvoVo {
    /// An SVO for this rig.
    ///
    /// # Errors
    /// [`NavError::Vo`] for a non-positive focal length or baseline, or bad options.
    pub fn new(rig: StereoRig, opts: SvoOptions) -> Result<Self, NavError> {
        let K_inv = rig.K_inv()?;
        check_options(&opts.vo)?;
        if opts.scale_points == 0
            || !(opts.min_parallax_px >= 0.0
                && opts.max_rotation_disagreement_rad >= 0.0
                && opts.max_translation_disagreement >= 0.0)
            || opts.ransac_max_iterations == 0
            || opts.ransac_min_iterations > opts.ransac_max_iterations
        {
            return Err(NavError::Vo(
                "SVO options: scale_points ≥ 1, non-negative parallax and disagreement bounds, \
                 1 ≤ ransac_max_iterations ≥ ransac_min_iterations"
                    .into(),
            ));
        }
        Ok(Self {
            rig,
            K_inv,
            opts,
            prev: None,
            T_world_cam: Se3::identity(),
            frame: 0,
        })
    }

    /// The four-image tracks from the previous frame into `left`, `right` (module doc, step 1).
    fn tracks(
        &self,
        prev: &Frame,
        left: &Pyramid,
        right: &Pyramid,
    ) -> Result<FourViewTracks, String> {
        let kopts = klt_options(&self.opts.vo, 3);
        let s = &prev.stereo;
        let tl = track(&prev.left, left, &s.left_px, &kopts).map_err(|e| e.to_string())?;
        let tr = track(&prev.right, right, &s.right_px, &kopts).map_err(|e| e.to_string())?;
        let v = |p: &[f64; 2]| Vector2::new(p[0], p[1]);
        let mut t = FourViewTracks::default();
        for i in 0..s.points.len() {
            let (a, c) = (&tl[i], &tr[i]);
            if !a.is_tracked()
                || !c.is_tracked()
                || (a.point[1] - c.point[1]).abs() > self.opts.vo.max_row_error_px
                || a.point[0] < c.point[0]
            {
                continue;
            }
            t.left1.push(v(&s.left_px[i]));
            t.right1.push(v(&s.right_px[i]));
            t.left2.push(v(&a.point));
            t.right2.push(v(&c.point));
            t.points1.push(s.points[i]);
        }
        Ok(t)
    }

    /// Processes the next frame (rectified left and right images).
    ///
    /// # Errors
    /// [`NavError::Vo`] when the images do not match each other or the previous frame's
    /// size; a frame whose motion fails is not an error (module doc).
    pub fn step(&mut self, left: &GrayF32, right: &GrayF32) -> Result<SvoStep, NavError> {
        check_frame_size(
            left,
            right,
            self.prev.as_ref().map(|p| p.left.levels[0].size()),
        )?;
        let levels = self.opts.vo.stereo_levels.max(3) + 1;
        let (lp, rp) = (
            Pyramid::new(left, levels, 8),
            Pyramid::new(right, levels, 8),
        );
        let mut out = SvoStep {
            step: VoStep::at(self.T_world_cam),
            motion: None,
        };
        if let Some(prev) = &self.prev {
            out.step.with_depth = prev.stereo.points.len();
            let mut rng = StdRng::seed_from_u64(self.opts.vo.seed.wrapping_add(self.frame));
            let res = self.tracks(prev, &lp, &rp).and_then(|t| {
                out.step.tracked = t.left1.len();
                estimate_motion(&self.rig, &self.K_inv, &self.opts, &t, &mut rng)
                    .map_err(|e| e.to_string())
            });
            match res {
                Ok(m) => {
                    self.T_world_cam = self.T_world_cam * m.T_cam2_cam1.inverse();
                    out.step.inliers = m.inliers;
                    out.motion = Some(m);
                }
                Err(why) => out.step.lost = Some(why),
            }
            out.step.T_world_cam = self.T_world_cam;
        }
        let stereo = stereo_matches(&self.rig, &self.opts.vo, &lp, &rp)?;
        self.prev = Some(Frame {
            left: lp,
            right: rp,
            stereo,
        });
        self.frame += 1;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use rand::RngExt;
    use roverloc_geom::lie::So3;

    use super::*;

    fn rig() -> StereoRig {
        StereoRig {
            K: Matrix3::new(700.0, 0.0, 600.0, 0.0, 700.0, 185.0, 0.0, 0.0, 1.0),
            baseline_m: 0.54,
        }
    }

    /// `n` points 3…40 m in front of the rig at frame 1, seen in the four images after the
    /// left camera's motion `T_cam2_cam1`, pixel noise `sigma_px` (uniform, that σ), stereo
    /// points from the noisy frame-1 disparity, a fraction `outliers` of the frame-2 left
    /// and right tracks replaced by random pixels.
    fn tracks(rng: &mut StdRng, T: &Se3, n: usize, sigma_px: f64, outliers: f64) -> FourViewTracks {
        let r = rig();
        let (K, b) = (r.K, r.baseline_m);
        let proj = |p: &Vector3<f64>| {
            let q = K * p;
            Vector2::new(q.x / q.z, q.y / q.z)
        };
        let e = Vector3::new(b, 0.0, 0.0);
        let mut t = FourViewTracks::default();
        while t.left1.len() < n {
            let z = rng.random_range(3.0..40.0);
            let p = Vector3::new(
                rng.random_range(-0.8..0.8) * z,
                rng.random_range(-0.25..0.25) * z,
                z,
            );
            let q = T.transform_point(&p);
            if q.z < 1.0 {
                continue;
            }
            let mut nz = |u: Vector2<f64>| {
                let a = sigma_px * 3f64.sqrt();
                u + Vector2::new(rng.random_range(-a..a), rng.random_range(-a..a))
            };
            let (ul1, ur1) = (nz(proj(&p)), nz(proj(&(p - e))));
            let (mut ul2, mut ur2) = (nz(proj(&q)), nz(proj(&(q - e))));
            if rng.random_range(0.0..1.0) < outliers {
                ul2 = Vector2::new(rng.random_range(0.0..1200.0), rng.random_range(0.0..370.0));
            }
            if rng.random_range(0.0..1.0) < outliers {
                ur2 = Vector2::new(rng.random_range(0.0..1200.0), rng.random_range(0.0..370.0));
            }
            let d = ul1.x - ur1.x;
            if d < 2.0 {
                continue;
            }
            let zs = K[(0, 0)] * b / d;
            t.points1.push(Vector3::new(
                (ul1.x - K[(0, 2)]) * zs / K[(0, 0)],
                (ul1.y - K[(1, 2)]) * zs / K[(1, 1)],
                zs,
            ));
            t.left1.push(ul1);
            t.right1.push(ur1);
            t.left2.push(ul2);
            t.right2.push(ur2);
        }
        t
    }

    fn run(T: &Se3, sigma_px: f64, outliers: f64, seed: u64) -> Result<SvoMotion, SvoFailure> {
        let mut rng = StdRng::seed_from_u64(seed);
        let t = tracks(&mut rng, T, 400, sigma_px, outliers);
        let r = rig();
        estimate_motion(
            &r,
            &r.K_inv().unwrap(),
            &SvoOptions::default(),
            &t,
            &mut rng,
        )
    }

    /// A KITTI-like step: 1 m forward, a little sideways and down, a 2° turn.
    fn kitti_step() -> Se3 {
        // T_cam2_cam1 = (camera 2 in camera 1)⁻¹.
        Se3::new(
            So3::exp(&Vector3::new(0.003, 2f64.to_radians(), -0.002)),
            Vector3::new(0.05, 0.02, 1.0),
        )
        .inverse()
    }

    fn check(m: &SvoMotion, T: &Se3, what: &str) {
        let rot = rotation_angle_between(&m.T_cam2_cam1.r(), &T.r());
        let scale = m.T_cam2_cam1.translation.norm() / T.translation.norm();
        let dir = m
            .T_cam2_cam1
            .translation
            .normalize()
            .dot(&T.translation.normalize())
            .acos();
        assert!(
            rot < 0.1f64.to_radians(),
            "{what}: rotation error {rot} rad ({m:?})"
        );
        assert!((scale - 1.0).abs() < 0.04, "{what}: scale {scale} ({m:?})");
        assert!(dir < 0.03, "{what}: direction error {dir} rad ({m:?})");
        for s in [m.mu, m.lambda].into_iter().flatten() {
            assert!(
                (s / T.translation.norm() - 1.0).abs() < 0.06,
                "{what}: μ/λ {s}"
            );
        }
    }

    #[test]
    fn recovers_a_known_motion_with_pixel_noise() {
        let T = kitti_step();
        let m = run(&T, 0.3, 0.0, 1).unwrap();
        assert_eq!(m.used, SvoCombination::Both, "{m:?}");
        assert!(m.inliers > 350, "{m:?}");
        assert!(m.parallax_px > 5.0, "{m:?}");
        check(&m, &T, "noise 0.3 px");
    }

    #[test]
    fn thirty_percent_outliers_still_give_the_motion() {
        let T = kitti_step();
        let m = run(&T, 0.3, 0.3, 2).unwrap();
        check(&m, &T, "30 % outliers");
        // ~70 % of each camera's tracks are inliers; hardly an outlier accepted.
        assert!((250..=300).contains(&m.inliers_left), "{m:?}");
        assert!((250..=300).contains(&m.inliers_right), "{m:?}");
    }

    #[test]
    fn pure_rotation_and_standing_still_are_rotation_only() {
        for (what, R) in [
            ("pure rotation", So3::exp(&Vector3::new(0.01, 0.04, -0.005))),
            ("standing still", So3::identity()),
        ] {
            let T = Se3::new(R, Vector3::zeros());
            let m = run(&T, 0.2, 0.2, 3).unwrap();
            assert_eq!(m.used, SvoCombination::RotationOnly, "{what}: {m:?}");
            assert_eq!(m.T_cam2_cam1.translation, Vector3::zeros());
            assert!(
                rotation_angle_between(&m.T_cam2_cam1.r(), &R.matrix()) < 5e-4,
                "{what}"
            );
            assert!(m.mu.is_none() && m.lambda.is_none());
        }
    }

    #[test]
    fn a_failing_camera_leaves_the_other_and_too_few_tracks_are_lost() {
        let T = kitti_step();
        let mut rng = StdRng::seed_from_u64(4);
        let mut t = tracks(&mut rng, &T, 300, 0.3, 0.0);
        // The right camera's frame-2 tracks scrambled: it cannot give a motion.
        t.right2.reverse();
        let r = rig();
        let opts = SvoOptions::default();
        let m = estimate_motion(&r, &r.K_inv().unwrap(), &opts, &t, &mut rng).unwrap();
        assert_eq!(m.used, SvoCombination::Left, "{m:?}");
        check(&m, &T, "left only");
        t.left1.truncate(5);
        let e = estimate_motion(&r, &r.K_inv().unwrap(), &opts, &t, &mut rng).unwrap_err();
        assert_eq!(e, SvoFailure::TooFewTracks(5));
    }

    #[test]
    fn bad_options_are_errors_and_a_textureless_frame_is_lost() {
        let bad = SvoOptions {
            scale_points: 0,
            ..SvoOptions::default()
        };
        assert!(SvoVo::new(rig(), bad).is_err());
        let small = StereoRig {
            K: Matrix3::new(300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0),
            baseline_m: 0.3,
        };
        let mut vo = SvoVo::new(small, SvoOptions::default()).unwrap();
        let flat = GrayF32::from_fn(320, 240, |_, _| 0.5).unwrap();
        vo.step(&flat, &flat).unwrap();
        let s = vo.step(&flat, &flat).unwrap();
        assert!(s.step.lost.is_some());
        assert_eq!(s.step.T_world_cam, Se3::identity());
        let other = GrayF32::from_fn(300, 240, |_, _| 0.5).unwrap();
        assert!(vo.step(&flat, &other).is_err());
    }
}
