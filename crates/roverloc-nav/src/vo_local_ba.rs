//! Keyframe stereo visual odometry with a sliding-window local bundle adjustment.
//!
//! # Problem
//!
//! The pose `T_world_cam` of the left camera of a rectified stereo pair at every frame of a
//! sequence, from the images alone (the first frame is the world frame), with less drift than
//! chaining frame-to-frame motions ([`crate::vo`]): the same scene points are measured in many
//! frames, and every measurement should count.
//!
//! # Method
//!
//! Standard keyframe stereo VO (seed 004's PnP variant of stereo VO, with the keyframe map and
//! the local bundle adjustment of ORB-SLAM2 / Mur-Artal & Tardós 2017 and the sliding windows of
//! Sibley et al. 2009, "Adaptive relative bundle adjustment"; Geiger et al. 2011 for the KLT
//! stereo front end):
//! 1. **Landmarks.** At a keyframe, Shi–Tomasi corners of the left image (away from the points
//!    already tracked) are tracked into the right image with the pyramidal KLT and a
//!    forward–backward check; a corner on its row (`|Δy| ≤ max_row_error_px`) with disparity
//!    `d ≥ min_disparity_px` becomes a landmark `X = (u − c_x) b / d`, `Y = (v − c_y) f_x b /
//!    (f_y d)`, `Z = f_x b / d` with the first-order covariance of `(u, v, d)` (σ² on `u`, `v`
//!    and the right `u_r`, so `2σ²` on `d = u − u_r`, which shares σ² with `u`), moved into the world frame with the keyframe's pose.
//! 2. **Tracking.** Every frame tracks the landmarks of the *last keyframe* from that keyframe's
//!    left image into its own (KLT, forward–backward), not from the previous frame, so a track
//!    does not accumulate the KLT's drift between keyframes. The KLT starts at each landmark's
//!    projection under a constant-velocity prediction (the last frame-to-frame motion
//!    repeated; [`LocalBaOptions::predict_motion`]) and, when that gives no pose, once more
//!    from zero flow: a rover turning in place moves the image by ~100 px a frame (5° at
//!    f = 1180 px), beyond the pyramid's reach from zero, and on the simulated 200 m traverses
//!    the turns lost frames without the prediction. When neither gives a pose (a wheel
//!    dropping off a rock pitches the camera by 10° in one frame), the KLT starts a third
//!    time at the images' dominant translation ([`roverloc_image::global_shift`],
//!    [`LocalBaOptions::global_shift`]). The pose `T_cam_world` is the
//!    default absolute-pose estimator on the landmarks' world positions (LO-RANSAC with P3P
//!    samples, ML refinement); each pixel's covariance is `σ²` plus, optionally
//!    ([`LocalBaOptions::point_covariance_in_pnp`]), the landmark's covariance projected at the
//!    previous pose.
//! 3. **Keyframe rule.** The frame becomes a keyframe when fewer than
//!    `kf_min_tracked_fraction` of the keyframe's landmarks are RANSAC inliers, or fewer than
//!    `kf_min_inliers`, or it moved more than `kf_max_distance_m` or turned more than
//!    `kf_max_angle_rad` from the keyframe, or `kf_max_frames` frames have passed. The inlier
//!    landmarks are re-observed there (the tracked left pixel and, by stereo KLT from it, the
//!    right pixel), and new landmarks fill the image (step 1).
//! 4. **Local BA.** At every keyframe, a windowed bundle adjustment on the project's engine
//!    ([`roverloc_ba::solve`]: Levenberg–Marquardt, points eliminated by the Schur
//!    complement, Huber loss) over the last `window` keyframe poses and every landmark they
//!    observe that has observations in at least two keyframes and at least one in a free
//!    keyframe. Each keyframe is a two-camera rig (left pose block, right camera at
//!    `T_right_left = [I | (−b, 0, 0)]`); every observation contributes its left and, where
//!    stereo matched, its right pixel (σ = `sigma_px`). The oldest `fixed` window keyframes,
//!    and any older keyframe that observes a window landmark, are held constant (the gauge).
//!    Afterwards observations with a left or right error above `outlier_px` are dropped, and
//!    landmarks no longer observed in the window are forgotten.
//! 5. **Self-calibration** ([`LocalBaOptions::self_calibrate`], on by default). The BA's
//!    projection has a radial term per camera, `u = f_x (1 + a) s x + c_x`, `v = f_y s y +
//!    c_y`, `s = 1 + k₁ (x² + y²)` on `(x, y) = (X/Z, Y/Z)` (`a`, the right camera's horizontal
//!    scale, with [`LocalBaOptions::calibrate_right_scale`]); `[k₁ left]` and `[k₁ right, a]`
//!    are free intrinsics blocks in every `calibrate_every`-th window with at least
//!    `calibrate_min_free` free keyframes, and every later stereo triangulation and PnP
//!    undistorts its pixels with the current values (fixed-point inversion). Stereo fixes the
//!    scale only through `b / d`; a radial error of the rectified images bends disparity and
//!    flow differently at the image edges, which motion across the window makes observable.
//!    On KITTI 06 the depth factor that makes a stereo point agree with the ground-truth
//!    motion falls from 1.01 near the image centre to 0.96 at the left and right edges (the
//!    same in both directions of tracking, so not a KLT bias; a known bias of KITTI's
//!    calibration, Krešo & Šegvić 2015), which gives every pose-only VO here a ≈ 1 % long
//!    scale; the self-calibration estimates `k₁ ≈ −0.03` from the images alone and brings the
//!    scale to 0.9996 (`README.md`, stereo VO table).
//! 6. **Trajectory.** A keyframe's pose is its latest BA estimate; any other frame keeps its
//!    pose relative to the keyframe it was tracked from (`T_kf_cam`), so
//!    [`LocalBaVo::trajectory`] returns `T_world_kf · T_kf_cam` with the refined keyframes (as
//!    ORB-SLAM2 writes its trajectories); [`LocalBaStep::step`] holds the online estimate.
//!
//! # Attitude prior
//!
//! [`LocalBaVo::step_with_attitude`] takes the camera's attitude from an IMU (the rover's
//! attitude composed with the camera's mounting), as onboard rover VO does (MER: Maimone et
//! al. 2007). Only the rotation between consecutive priors is used: it replaces the
//! constant-velocity rotation of the KLT prediction, and a frame whose pose fails is turned
//! by it (and moved on at the last velocity) instead of being left where the previous frame
//! was. A lost frame otherwise costs its whole rotation for the rest of the trajectory: on
//! the simulated 200 m traverses, wheels climbing rocks pitch the camera by up to 12° within
//! one 0.5 m frame, the ground's foreshortening changes beyond what a translation-only KLT
//! follows, and each such frame added its full pitch to the drift.
//!
//! # Cost
//!
//! A non-keyframe is one keyframe-to-frame KLT and one PnP; a keyframe adds corners, the
//! stereo KLT and the BA (one thread: the windows are small). The engine's reduced system is
//! built from pairs of observations of one point, so a point's left and right observations in
//! ten keyframes, and a free intrinsics block on each of them, make the BA the dearest step;
//! hence `calibrate_every`.
//!
//! # Conventions
//!
//! `T_a_b` maps points of frame b into frame a; OpenCV camera frames (x right, y down, z
//! forward); pixel-centre coordinates; metres. The right camera of the rectified pair has the
//! left camera's matrix and sits `baseline_m` along the left camera's +x axis.
//!
//! # Failure modes
//!
//! A frame whose pose cannot be estimated (too few tracked landmarks, RANSAC without a model)
//! keeps the previous frame's pose (motion taken as zero), is reported in [`VoStep::lost`], and
//! restarts the map: it becomes a keyframe with fresh landmarks, and the window starts over
//! from it (held fixed). A textureless frame therefore restarts the map at every frame until
//! texture returns. A BA that fails (non-finite cost, which the projection's far-pixel guard
//! prevents) keeps the PnP poses. Without motion no keyframe is added until `kf_max_frames`
//! frames have passed; the BA is then well posed through the stereo observations, and the
//! radial terms, which need motion to be observed, stay where the damped LM holds them
//! (tested). A calibration estimate that is not finite or reaches `|·| ≥ 0.5` is discarded.
//! Drift still grows without bound: there is no loop closure, and scale rests on the
//! calibrated baseline (the self-calibration has no term that changes `b`). Non-keyframe poses
//! are not refined by the BA, only carried with their keyframe.

use std::collections::BTreeMap;

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_ba::problem::Camera as BaCamera;
use roverloc_ba::{Intrinsics, Loss, Observation, Point, PoseBlock, Problem, SolverOptions};
use roverloc_geom::lie::{Se3, So3};
use roverloc_geom::pnp::absolute_pose::{
    AbsolutePoseOptions, Observations, estimate_absolute_pose,
};
use roverloc_image::GrayF32;
use roverloc_image::corners::{CornerOptions, SubPixel, detect_corners};
use roverloc_image::global_shift::{ShiftOptions, global_shift};
use roverloc_image::klt::{KltOptions, track, track_guided};
use roverloc_image::pyramid::Pyramid;

use crate::NavError;
use crate::vo::{StereoRig, VoOptions, VoStep, check_frame_size};

/// Pixel returned by [`Pinhole`] for points on or behind the camera's principal plane.
const FAR_PX: f64 = 1e6;

/// Options of [`LocalBaVo`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocalBaOptions {
    /// The front end (corners, stereo, KLT, PnP), shared with the frame-to-frame VO;
    /// `pnp` is not used (the default estimator runs).
    pub vo: VoOptions,
    /// Coarsest pyramid level of the keyframe-to-frame KLT.
    pub temporal_levels: usize,
    /// Start the keyframe-to-frame KLT at each landmark's pixel predicted by a
    /// constant-velocity motion (the last frame-to-frame motion repeated), and fall back to
    /// zero flow when that fails (module doc, step 2).
    pub predict_motion: bool,
    /// When neither the prediction nor zero flow gives a pose, start the KLT once more at
    /// the images' dominant translation ([`roverloc_image::global_shift`]).
    pub global_shift: bool,
    /// Keyframes in the BA window.
    pub window: usize,
    /// Oldest window keyframes held fixed (≥ 1).
    pub fixed: usize,
    /// A new keyframe when fewer than this fraction of the keyframe's landmarks are inliers.
    pub kf_min_tracked_fraction: f64,
    /// … or fewer inliers than this.
    pub kf_min_inliers: usize,
    /// … or the camera moved more than this from the keyframe (metres).
    pub kf_max_distance_m: f64,
    /// … or turned more than this (radians).
    pub kf_max_angle_rad: f64,
    /// … or this many frames have passed since it.
    pub kf_max_frames: usize,
    /// LM iterations of the local BA.
    pub ba_iterations: usize,
    /// At most this many landmarks in the BA, the longest tracks first (0: all).
    pub max_ba_points: usize,
    /// Huber threshold of the BA on each pixel residual (σ units).
    pub huber_sigmas: f64,
    /// Observations whose left or right error exceeds this after the BA are dropped (pixels).
    pub outlier_px: f64,
    /// Add each landmark's projected covariance to its pixel covariance in the PnP.
    pub point_covariance_in_pnp: bool,
    /// No new landmarks within this many pixels of the left and right image borders.
    pub border_px: f64,
    /// Estimate a radial term `k₁` of the rectified pair in the local BA (self-calibration,
    /// module doc) and undistort with it; `false` keeps `k₁ = 0`.
    pub self_calibrate: bool,
    /// Fewest free keyframes in a window for the calibration to be free in it.
    pub calibrate_min_free: usize,
    /// With `self_calibrate`, also the right camera's horizontal scale `a`.
    pub calibrate_right_scale: bool,
    /// The calibration is free in every this many keyframes' BA (and held in the others: a
    /// free intrinsics block makes the Schur complement several times dearer).
    pub calibrate_every: usize,
}

impl Default for LocalBaOptions {
    fn default() -> Self {
        Self {
            vo: VoOptions::default(),
            temporal_levels: 4,
            predict_motion: true,
            global_shift: true,
            window: 10,
            fixed: 1,
            kf_min_tracked_fraction: 0.7,
            kf_min_inliers: 150,
            kf_max_distance_m: 2.0,
            kf_max_angle_rad: 5f64.to_radians(),
            kf_max_frames: 10,
            ba_iterations: 5,
            max_ba_points: 0,
            huber_sigmas: 2.0,
            outlier_px: 3.0,
            point_covariance_in_pnp: true,
            border_px: 0.0,
            self_calibrate: true,
            calibrate_min_free: 3,
            calibrate_right_scale: true,
            calibrate_every: 3,
        }
    }
}

/// What the local BA did at a keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct BaReport {
    /// Keyframe poses adjusted.
    pub free_poses: usize,
    /// Landmarks adjusted.
    pub points: usize,
    /// Pixel observations (left and right counted apart).
    pub observations: usize,
    /// LM iterations.
    pub iterations: usize,
    /// Cost before and after (½ Σ ρ).
    pub initial_cost: f64,
    /// Cost after.
    pub final_cost: f64,
    /// Landmark observations dropped as outliers afterwards.
    pub rejected: usize,
    /// Wall time of the solve, seconds.
    pub seconds: f64,
    /// The self-calibration after the solve, `[k₁ left, k₁ right, a right]`.
    pub calibration: [f64; 3],
}

/// What [`LocalBaVo::step`] did for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalBaStep {
    /// Pose (online estimate, after this frame's BA when it is a keyframe) and tracking
    /// statistics; `with_depth` counts the reference keyframe's landmarks.
    pub step: VoStep,
    /// Whether the frame became a keyframe.
    pub keyframe: bool,
    /// Landmarks in the map after the frame.
    pub landmarks: usize,
    /// The local BA, at keyframes with at least one free pose.
    pub ba: Option<BaReport>,
}

/// One keyframe observation of a landmark.
#[derive(Debug, Clone, Copy)]
struct LmObs {
    kf: usize,
    left: Vector2<f64>,
    right: Option<Vector2<f64>>,
}

#[derive(Debug, Clone)]
struct Landmark {
    p_world: Vector3<f64>,
    cov_world: Matrix3<f64>,
    obs: Vec<LmObs>,
}

/// The last keyframe's left pyramid and the landmarks it tracks from.
struct Reference {
    kf: usize,
    /// Frame number of the keyframe.
    frame: u64,
    pyramid: Pyramid,
    ids: Vec<u64>,
    px: Vec<[f64; 2]>,
}

/// A frame of the trajectory: its reference keyframe and its pose relative to it.
#[derive(Debug, Clone, Copy)]
struct FrameRecord {
    kf: usize,
    T_kf_cam: Se3,
}

/// The rectified pinhole projection of the BA with a radial term and, for the right camera,
/// a horizontal scale: `x = X/Z`, `y = Y/Z`, `s = 1 + k₁ (x² + y²)`,
/// `u = f_x (1 + a) s x + c_x`, `v = f_y s y + c_y`. Parameters `[k₁]` (left camera, `a = 0`)
/// or `[k₁, a]` (`x_scale`); all zero for the calibrated images as they are.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pinhole {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    x_scale: bool,
}

impl Pinhole {
    /// The ideal (distortion-free) pixel of an observed pixel under `params` (fixed-point
    /// inversion of the radial term; exact for zero parameters).
    fn undistort(&self, px: [f64; 2], params: &[f64]) -> [f64; 2] {
        let (k1, a) = (params[0], params.get(1).copied().unwrap_or(0.0));
        let (xd, yd) = (
            (px[0] - self.cx) / (self.fx * (1.0 + a)),
            (px[1] - self.cy) / self.fy,
        );
        let (mut x, mut y) = (xd, yd);
        if k1 != 0.0 {
            for _ in 0..6 {
                let s = 1.0 + k1 * (x * x + y * y);
                (x, y) = (xd / s, yd / s);
            }
        }
        [self.fx * x + self.cx, self.fy * y + self.cy]
    }
}

impl roverloc_ba::CameraModel for Pinhole {
    fn num_params(&self) -> usize {
        if self.x_scale { 2 } else { 1 }
    }

    fn project(
        &self,
        params: &[f64],
        p: &Vector3<f64>,
        jac: Option<(&mut Matrix2x3<f64>, &mut [f64])>,
    ) -> Vector2<f64> {
        if p.z.is_nan() || p.z <= 1e-9 {
            // Behind the camera: a far pixel with zero Jacobians (a step there is rejected).
            if let Some((j, jp)) = jac {
                *j = Matrix2x3::zeros();
                jp.iter_mut().for_each(|v| *v = 0.0);
            }
            return Vector2::new(FAR_PX, FAR_PX);
        }
        let (k1, a) = (params[0], if self.x_scale { params[1] } else { 0.0 });
        let iz = 1.0 / p.z;
        let (x, y) = (p.x * iz, p.y * iz);
        let r2 = x * x + y * y;
        let s = 1.0 + k1 * r2;
        if let Some((j, jp)) = jac {
            // d(s·x, s·y)/d(x, y), then d(x, y)/dP.
            let D = Matrix2::new(
                s + 2.0 * k1 * x * x,
                2.0 * k1 * x * y,
                2.0 * k1 * x * y,
                s + 2.0 * k1 * y * y,
            );
            let F = Matrix2::new(self.fx * (1.0 + a), 0.0, 0.0, self.fy);
            let dxy = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
            *j = F * D * dxy;
            jp[0] = self.fx * (1.0 + a) * x * r2;
            jp[1] = self.fy * y * r2;
            if self.x_scale {
                jp[2] = self.fx * s * x;
                jp[3] = 0.0;
            }
        }
        Vector2::new(
            self.fx * (1.0 + a) * s * x + self.cx,
            self.fy * s * y + self.cy,
        )
    }
}

/// A stereo point `(u, v, d)` in the left camera with its covariance (module doc, step 1).
fn stereo_point(
    rig: &StereoRig,
    u: f64,
    v: f64,
    d: f64,
    sigma: f64,
) -> (Vector3<f64>, Matrix3<f64>) {
    let K = &rig.K;
    let (fx, fy, b) = (K[(0, 0)], K[(1, 1)], rig.baseline_m);
    let p = Vector3::new(
        (u - K[(0, 2)]) * b / d,
        (v - K[(1, 2)]) * fx * b / (fy * d),
        fx * b / d,
    );
    let J = Matrix3::new(
        b / d,
        0.0,
        -p.x / d,
        0.0,
        fx * b / (fy * d),
        -p.y / d,
        0.0,
        0.0,
        -p.z / d,
    );
    // u, v, u_r independent with σ²: d = u − u_r has 2σ² and shares σ² with u.
    let s2 = sigma * sigma;
    let cov_uvd = Matrix3::new(s2, 0.0, s2, 0.0, s2, 0.0, s2, 0.0, 2.0 * s2);
    let cov = J * cov_uvd * J.transpose();
    (p, cov)
}

/// Keyframe stereo VO with a sliding-window local BA (module doc). Feed the frames in order
/// with [`LocalBaVo::step`]; [`LocalBaVo::trajectory`] gives the refined poses.
pub struct LocalBaVo {
    rig: StereoRig,
    K_inv: Matrix3<f64>,
    cam: Pinhole,
    cam_right: Pinhole,
    /// Current parameters of the left (`[k₁]`) and right (`[k₁, a]`) camera models.
    calib: [Vec<f64>; 2],
    opts: LocalBaOptions,
    /// `T_world_cam` of every keyframe.
    keyframes: Vec<Se3>,
    landmarks: BTreeMap<u64, Landmark>,
    next_id: u64,
    reference: Option<Reference>,
    /// The keyframe the map last (re)started from: the window never reaches before it.
    map_start: usize,
    frames: Vec<FrameRecord>,
    /// `T_world_cam` of the last frame (online).
    T_world_cam: Se3,
    /// The last frame-to-frame motion `T_prev_cam` (`None` at the start and after a lost
    /// frame).
    motion: Option<Se3>,
    /// The attitude prior of the last frame ([`LocalBaVo::step_with_attitude`]).
    attitude_prev: Option<So3>,
    frame: u64,
}

impl LocalBaVo {
    /// A VO for this rig.
    ///
    /// # Errors
    /// [`NavError::Vo`] for a non-positive focal length or baseline, or bad options (field
    /// named).
    pub fn new(rig: StereoRig, opts: LocalBaOptions) -> Result<Self, NavError> {
        let K_inv = rig.K_inv()?;
        let K = &rig.K;
        let v = &opts.vo;
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let bad = if !(pos(v.sigma_px) && pos(v.threshold_sigmas) && pos(v.min_disparity_px)) {
            Some("sigma_px, threshold_sigmas and min_disparity_px must be positive")
        } else if opts.window < 2 || opts.fixed == 0 || opts.fixed >= opts.window {
            Some("window must be ≥ 2 and fixed in 1..window")
        } else if !(0.0..=1.0).contains(&opts.kf_min_tracked_fraction) {
            Some("kf_min_tracked_fraction must be in [0, 1]")
        } else if !(pos(opts.kf_max_distance_m)
            && pos(opts.kf_max_angle_rad)
            && pos(opts.huber_sigmas)
            && pos(opts.outlier_px))
        {
            Some(
                "kf_max_distance_m, kf_max_angle_rad, huber_sigmas and outlier_px must be positive",
            )
        } else if opts.border_px.is_nan() || opts.border_px < 0.0 {
            Some("border_px must be ≥ 0")
        } else if opts.kf_max_frames == 0 || opts.calibrate_every == 0 {
            Some("kf_max_frames and calibrate_every must be ≥ 1")
        } else {
            None
        };
        if let Some(what) = bad {
            return Err(NavError::Vo(format!("options: {what}")));
        }
        let cam = Pinhole {
            fx: K[(0, 0)],
            fy: K[(1, 1)],
            cx: K[(0, 2)],
            cy: K[(1, 2)],
            x_scale: false,
        };
        Ok(Self {
            rig,
            K_inv,
            cam,
            cam_right: Pinhole {
                x_scale: opts.calibrate_right_scale,
                ..cam
            },
            calib: [
                vec![0.0],
                vec![0.0; 1 + usize::from(opts.calibrate_right_scale)],
            ],
            opts,
            keyframes: Vec::new(),
            landmarks: BTreeMap::new(),
            next_id: 0,
            reference: None,
            map_start: 0,
            frames: Vec::new(),
            T_world_cam: Se3::identity(),
            motion: None,
            attitude_prev: None,
            frame: 0,
        })
    }

    /// `T_world_cam` of every frame so far, with the keyframes at their latest BA estimate
    /// (module doc, step 6).
    pub fn trajectory(&self) -> Vec<Se3> {
        self.frames
            .iter()
            .map(|f| self.keyframes[f.kf] * f.T_kf_cam)
            .collect()
    }

    /// Number of keyframes so far.
    pub fn keyframes(&self) -> usize {
        self.keyframes.len()
    }

    /// The current self-calibration: `[k₁ left, k₁ right, a right]` (zeros without it).
    pub fn calibration(&self) -> [f64; 3] {
        [
            self.calib[0][0],
            self.calib[1][0],
            self.calib[1].get(1).copied().unwrap_or(0.0),
        ]
    }

    fn klt(&self, levels: usize) -> KltOptions {
        KltOptions {
            max_level: levels,
            max_fb_error: Some(self.opts.vo.fb_px),
            ..KltOptions::default()
        }
    }

    /// Right-image pixels of `px` by stereo KLT; `None` where the track is lost, leaves its
    /// row or has too small a disparity.
    fn stereo_match(
        &self,
        left: &Pyramid,
        right: &GrayF32,
        px: &[[f64; 2]],
    ) -> Result<Vec<Option<Vector2<f64>>>, NavError> {
        if px.is_empty() {
            return Ok(Vec::new());
        }
        let kopts = self.klt(self.opts.vo.stereo_levels);
        let rpyr = Pyramid::new(right, kopts.max_level + 1, 8);
        let tr = track(left, &rpyr, px, &kopts).map_err(|e| NavError::Vo(e.to_string()))?;
        Ok(px
            .iter()
            .zip(&tr)
            .map(|(u, t)| {
                let ok = t.is_tracked()
                    && (t.point[1] - u[1]).abs() <= self.opts.vo.max_row_error_px
                    && u[0] - t.point[0] >= self.opts.vo.min_disparity_px;
                ok.then(|| Vector2::new(t.point[0], t.point[1]))
            })
            .collect())
    }

    /// Corners of `img` farther than the corner spacing from every pixel of `taken`, at most
    /// `max`.
    fn new_corners(
        &self,
        img: &GrayF32,
        taken: &[[f64; 2]],
        max: usize,
    ) -> Result<Vec<[f64; 2]>, NavError> {
        let copts = CornerOptions {
            max_corners: self.opts.vo.corners,
            subpixel: SubPixel::None,
            ..CornerOptions::default()
        };
        let corners = detect_corners(img, &copts).map_err(|e| NavError::Vo(e.to_string()))?;
        let cell = copts.min_distance.max(1.0);
        let (w, h) = img.size();
        let (gw, gh) = (
            (f64::from(w) / cell) as usize + 1,
            (f64::from(h) / cell) as usize + 1,
        );
        let idx = |p: &[f64; 2]| {
            (
                ((p[0].max(0.0) / cell) as usize).min(gw - 1),
                ((p[1].max(0.0) / cell) as usize).min(gh - 1),
            )
        };
        let mut grid: Vec<Vec<[f64; 2]>> = vec![Vec::new(); gw * gh];
        for p in taken {
            let (ix, iy) = idx(p);
            grid[iy * gw + ix].push(*p);
        }
        let d2 = cell * cell;
        let (lo, hi) = (
            self.opts.border_px,
            f64::from(w) - 1.0 - self.opts.border_px,
        );
        let mut out = Vec::new();
        for c in &corners {
            if out.len() >= max {
                break;
            }
            if c.x < lo || c.x > hi {
                continue;
            }
            let p = [c.x, c.y];
            let (ix, iy) = idx(&p);
            let close = (iy.saturating_sub(1)..=(iy + 1).min(gh - 1)).any(|jy| {
                (ix.saturating_sub(1)..=(ix + 1).min(gw - 1)).any(|jx| {
                    grid[jy * gw + jx]
                        .iter()
                        .any(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) < d2)
                })
            });
            if !close {
                out.push(p);
            }
        }
        Ok(out)
    }

    /// Processes the next frame (rectified left and right images).
    ///
    /// # Errors
    /// [`NavError::Vo`] when the images do not match each other or the previous frame's
    /// size; a frame whose pose fails is not an error (module doc).
    pub fn step(&mut self, left: &GrayF32, right: &GrayF32) -> Result<LocalBaStep, NavError> {
        self.step_with_attitude(left, right, None)
    }

    /// [`LocalBaVo::step`] with an attitude prior: `R_ref_cam`, the left camera's rotation
    /// in any fixed frame (an IMU's world frame composed with the camera's mounting), of which
    /// only the rotation from the previous frame's prior is used. It replaces the rotation of
    /// the constant-velocity prediction (step 2) and, when the frame's pose fails, the
    /// frame's rotation (module doc, "Attitude prior"); the estimate itself comes from the
    /// images. A `None` prior breaks the chain: the next frame has no relative prior.
    ///
    /// # Errors
    /// As [`LocalBaVo::step`].
    pub fn step_with_attitude(
        &mut self,
        left: &GrayF32,
        right: &GrayF32,
        R_ref_cam: Option<So3>,
    ) -> Result<LocalBaStep, NavError> {
        check_frame_size(
            left,
            right,
            self.reference.as_ref().map(|r| r.pyramid.levels[0].size()),
        )?;
        // The rotation from the previous frame's prior to this one's, in the camera frame.
        let prior_rel = match (&self.attitude_prev, &R_ref_cam) {
            (Some(a), Some(b)) => Some(a.inverse() * *b),
            _ => None,
        };
        self.attitude_prev = R_ref_cam;
        let levels = self.opts.vo.stereo_levels.max(self.opts.temporal_levels) + 1;
        let pyr = Pyramid::new(left, levels, 8);
        let mut out = LocalBaStep {
            step: VoStep::at(self.T_world_cam),
            keyframe: false,
            landmarks: 0,
            ba: None,
        };
        let Some(reference) = self.reference.take() else {
            // First frame: the world frame's keyframe.
            self.add_keyframe(self.T_world_cam, pyr, right, &[], &[], &mut out)?;
            self.frame += 1;
            return Ok(out);
        };
        out.step.with_depth = reference.ids.len();
        let T_world_prev = self.T_world_cam;
        let guesses = self.predicted_flow(&reference, prior_rel.as_ref());
        let mut tracked = match (
            self.track_pose(&reference, &pyr, guesses.as_deref()),
            &guesses,
        ) {
            // The prediction can be wrong where the motion changes (a turn starts or ends).
            (Err(_), Some(_)) => self.track_pose(&reference, &pyr, None),
            (r, _) => r,
        };
        if tracked.is_err()
            && self.opts.global_shift
            && let Ok(Some(shift)) =
                global_shift(&reference.pyramid, &pyr, &ShiftOptions::default())
        {
            // A jolt neither the prediction nor zero flow reaches: the images' dominant
            // translation is mostly the unpredicted rotation, so it is added to the predicted
            // flow (which keeps the parallax of the predicted translation) as the difference
            // from its median; without a prediction every track starts at the translation.
            let guesses = match &guesses {
                Some(g) if !g.is_empty() => {
                    let median = |c: usize| {
                        let mut v: Vec<f64> = g.iter().map(|f| f[c]).collect();
                        v.sort_by(f64::total_cmp);
                        v[v.len() / 2]
                    };
                    let d = [shift.flow[0] - median(0), shift.flow[1] - median(1)];
                    g.iter().map(|f| [f[0] + d[0], f[1] + d[1]]).collect()
                }
                _ => vec![shift.flow; reference.px.len()],
            };
            let retry = self.track_pose(&reference, &pyr, Some(&guesses));
            tracing::debug!(
                "frame {}: global shift {:?} (ZNCC {:.2}) from keyframe frame {}: {}",
                self.frame,
                shift.flow,
                shift.zncc,
                reference.frame,
                match &retry {
                    Ok(t) => format!("{} inliers", t.2.len()),
                    Err(e) => e.clone(),
                }
            );
            if retry.is_ok() {
                tracked = retry;
            }
        }
        match tracked {
            Ok((T_cam_world, tracked, inl_ids, inl_px)) => {
                out.step.tracked = tracked;
                out.step.inliers = inl_ids.len();
                let T_world_cam = T_cam_world.inverse();
                let T_kf_cam = self.keyframes[reference.kf].inverse() * T_world_cam;
                if self.needs_keyframe(&reference, &T_kf_cam, inl_ids.len()) {
                    self.add_keyframe(T_world_cam, pyr, right, &inl_ids, &inl_px, &mut out)?;
                } else {
                    self.T_world_cam = T_world_cam;
                    self.frames.push(FrameRecord {
                        kf: reference.kf,
                        T_kf_cam,
                    });
                    self.reference = Some(reference);
                }
            }
            Err(why) => {
                // Lost: keep the last pose (turned by the attitude prior, moved on at the
                // last velocity, when there is one) and restart the map from this frame.
                out.step.lost = Some(why);
                if let Some(R) = prior_rel {
                    let t = self.motion.map_or(Vector3::zeros(), |m| m.translation);
                    self.T_world_cam = self.T_world_cam * Se3::new(R, t);
                }
                self.landmarks.clear();
                self.add_keyframe(self.T_world_cam, pyr, right, &[], &[], &mut out)?;
            }
        }
        self.motion = out
            .step
            .lost
            .is_none()
            .then(|| T_world_prev.inverse() * self.T_world_cam);
        out.step.T_world_cam = self.T_world_cam;
        out.landmarks = self.landmarks.len();
        self.frame += 1;
        Ok(out)
    }

    /// Whether the frame at `T_kf_cam` from the reference keyframe with `inliers` tracked
    /// landmarks becomes a keyframe (module doc, step 3).
    fn needs_keyframe(&self, reference: &Reference, T_kf_cam: &Se3, inliers: usize) -> bool {
        let o = &self.opts;
        let since = self.frame - reference.frame;
        (inliers as f64) < o.kf_min_tracked_fraction * reference.ids.len() as f64
            || inliers < o.kf_min_inliers
            || T_kf_cam.translation.norm() > o.kf_max_distance_m
            || T_kf_cam.rotation.log().norm() > o.kf_max_angle_rad
            || since >= o.kf_max_frames as u64
    }

    /// The displacement of every reference pixel to where its landmark projects at the
    /// constant-velocity prediction `T_world_cam · motion`, the motion's rotation replaced by
    /// the attitude prior's `prior_rel` when there is one (the prior alone without a motion;
    /// `None` with neither or with [`LocalBaOptions::predict_motion`] off; zero for a landmark
    /// behind the camera).
    fn predicted_flow(
        &self,
        reference: &Reference,
        prior_rel: Option<&So3>,
    ) -> Option<Vec<[f64; 2]>> {
        use roverloc_ba::CameraModel;
        if !self.opts.predict_motion {
            return None;
        }
        let motion = match (self.motion, prior_rel) {
            (Some(m), Some(R)) => Se3::new(*R, m.translation),
            (Some(m), None) => m,
            // After a lost frame: the prior's rotation alone.
            (None, Some(R)) => Se3::new(*R, Vector3::zeros()),
            (None, None) => return None,
        };
        let T_cam_world = (self.T_world_cam * motion).inverse();
        let flow = reference
            .ids
            .iter()
            .zip(&reference.px)
            .map(|(id, px)| {
                let q = T_cam_world.transform_point(&self.landmarks[id].p_world);
                if q.z < 1e-3 {
                    return [0.0, 0.0];
                }
                let u = self.cam.project(&self.calib[0], &q, None);
                [u.x - px[0], u.y - px[1]]
            })
            .collect();
        Some(flow)
    }

    /// Tracks the reference keyframe's landmarks into `pyr` and solves `T_cam_world`: the
    /// pose, the tracked count, and the inlier landmarks with their pixels.
    #[allow(clippy::type_complexity)]
    fn track_pose(
        &self,
        reference: &Reference,
        pyr: &Pyramid,
        guesses: Option<&[[f64; 2]]>,
    ) -> Result<(Se3, usize, Vec<u64>, Vec<[f64; 2]>), String> {
        let min = self.opts.vo.min_inliers;
        if reference.ids.len() < min {
            return Err(format!("{} landmarks in the keyframe", reference.ids.len()));
        }
        let tr = track_guided(
            &reference.pyramid,
            pyr,
            &reference.px,
            guesses,
            &self.klt(self.opts.temporal_levels),
        )
        .map_err(|e| e.to_string())?;
        let (mut ids, mut px) = (Vec::new(), Vec::new());
        for (id, t) in reference.ids.iter().zip(&tr) {
            if t.is_tracked() {
                ids.push(*id);
                px.push(t.point);
            }
        }
        if ids.len() < min {
            return Err(format!("{} landmarks tracked", ids.len()));
        }
        let Kinv = &self.K_inv;
        let k2 = Kinv.fixed_view::<2, 2>(0, 0).into_owned();
        let pixel_cov = k2 * k2.transpose() * self.opts.vo.sigma_px.powi(2);
        let T_cam_world_prev = self.T_world_cam.inverse();
        let R = T_cam_world_prev.r();
        let (mut pts, mut obs, mut cov) = (Vec::new(), Vec::new(), Vec::new());
        for (id, x) in ids.iter().zip(&px) {
            let lm = &self.landmarks[id];
            let x = self.cam.undistort(*x, &self.calib[0]);
            let m = Kinv * Vector3::new(x[0], x[1], 1.0);
            pts.push(lm.p_world);
            obs.push(Vector2::new(m.x / m.z, m.y / m.z));
            let mut c = pixel_cov;
            if self.opts.point_covariance_in_pnp {
                let q = T_cam_world_prev.transform_point(&lm.p_world);
                if q.z > 1e-6 {
                    let iz = 1.0 / q.z;
                    let J = Matrix2x3::new(iz, 0.0, -q.x * iz * iz, 0.0, iz, -q.y * iz * iz);
                    c += J * R * lm.cov_world * R.transpose() * J.transpose();
                }
            }
            cov.push(c);
        }
        let mut rng = StdRng::seed_from_u64(self.opts.vo.seed.wrapping_add(self.frame));
        let est = estimate_absolute_pose(
            &pts,
            Observations::Normalized {
                obs: &obs,
                cov: &cov,
            },
            &AbsolutePoseOptions::robust(self.opts.vo.threshold_sigmas),
            &mut rng,
        )
        .map_err(|e| e.to_string())?;
        let (mut inl_ids, mut inl_px) = (Vec::new(), Vec::new());
        for (i, ok) in est.inliers.iter().enumerate() {
            if *ok {
                inl_ids.push(ids[i]);
                inl_px.push(px[i]);
            }
        }
        if inl_ids.len() < min {
            return Err(format!("{} RANSAC inliers", inl_ids.len()));
        }
        Ok((est.estimate.T_cam_world, ids.len(), inl_ids, inl_px))
    }

    /// Makes the frame a keyframe at `T_world_cam`: re-observes the tracked landmarks
    /// `ids` at `px`, adds new ones, runs the local BA and makes it the reference.
    fn add_keyframe(
        &mut self,
        T_world_cam: Se3,
        pyr: Pyramid,
        right: &GrayF32,
        ids: &[u64],
        px: &[[f64; 2]],
        out: &mut LocalBaStep,
    ) -> Result<(), NavError> {
        let kf = self.keyframes.len();
        let restart = ids.is_empty();
        if restart {
            self.map_start = kf;
        }
        self.keyframes.push(T_world_cam);
        let room = self.opts.vo.corners.saturating_sub(ids.len());
        let fresh = self.new_corners(&pyr.levels[0], px, room)?;
        let mut all: Vec<[f64; 2]> = px.to_vec();
        all.extend_from_slice(&fresh);
        let rights = self.stereo_match(&pyr, right, &all)?;
        for ((id, x), r) in ids.iter().zip(px).zip(&rights) {
            if let Some(lm) = self.landmarks.get_mut(id) {
                lm.obs.push(LmObs {
                    kf,
                    left: Vector2::new(x[0], x[1]),
                    right: *r,
                });
            }
        }
        let R = T_world_cam.r();
        for (x, r) in fresh.iter().zip(&rights[px.len()..]) {
            let Some(r) = r else { continue };
            let (ul, ur) = (
                self.cam.undistort(*x, &self.calib[0]),
                self.cam_right.undistort([r.x, r.y], &self.calib[1]),
            );
            let d = ul[0] - ur[0];
            if d < self.opts.vo.min_disparity_px {
                continue;
            }
            let (p, c) = stereo_point(&self.rig, ul[0], ul[1], d, self.opts.vo.sigma_px);
            self.landmarks.insert(
                self.next_id,
                Landmark {
                    p_world: T_world_cam.transform_point(&p),
                    cov_world: R * c * R.transpose(),
                    obs: vec![LmObs {
                        kf,
                        left: Vector2::new(x[0], x[1]),
                        right: Some(*r),
                    }],
                },
            );
            self.next_id += 1;
        }
        if !restart {
            out.ba = self.local_ba(kf);
        }
        self.forget(kf, restart);
        // The reference: every landmark observed here.
        let (mut rids, mut rpx) = (Vec::new(), Vec::new());
        for (id, lm) in &self.landmarks {
            if let Some(o) = lm.obs.last().filter(|o| o.kf == kf) {
                rids.push(*id);
                rpx.push([o.left.x, o.left.y]);
            }
        }
        self.reference = Some(Reference {
            kf,
            frame: self.frame,
            pyramid: pyr,
            ids: rids,
            px: rpx,
        });
        self.T_world_cam = self.keyframes[kf];
        self.frames.push(FrameRecord {
            kf,
            T_kf_cam: Se3::identity(),
        });
        out.keyframe = true;
        Ok(())
    }

    /// Drops landmarks without an observation in the window that follows keyframe `kf`
    /// (everything but `kf`'s own after a restart).
    fn forget(&mut self, kf: usize, restart: bool) {
        let first = if restart {
            kf
        } else {
            (kf + 2).saturating_sub(self.opts.window)
        };
        self.landmarks
            .retain(|_, lm| lm.obs.iter().any(|o| o.kf >= first));
    }

    /// The local BA after adding keyframe `kf` (module doc, step 4); `None` when nothing is
    /// free or the solve fails.
    fn local_ba(&mut self, kf: usize) -> Option<BaReport> {
        let o = &self.opts;
        // After a restart the window starts at the restart keyframe (the only one sharing
        // landmarks with the later ones), which is fixed like the world's first keyframe.
        let first = (kf + 1).saturating_sub(o.window).max(self.map_start);
        let first_free = first + o.fixed;
        if kf < first_free {
            return None;
        }
        let mut problem: Problem<Pinhole> = Problem::default();
        for (model, params) in [(self.cam, &self.calib[0]), (self.cam_right, &self.calib[1])] {
            problem.intrinsics.push(Intrinsics {
                model,
                params: params.clone(),
                constant: true,
            });
        }
        let T_right_left = Se3::new(
            roverloc_geom::lie::So3::identity(),
            Vector3::new(-self.rig.baseline_m, 0.0, 0.0),
        );
        // Pose blocks (and their left/right cameras) created on first use.
        let mut block_of: BTreeMap<usize, usize> = BTreeMap::new();
        let mut block_kf = Vec::new();
        let w = Matrix2::identity() / o.vo.sigma_px;
        let mut obs_of = Vec::new();
        // The landmarks seen in two keyframes or more, one of them free; with `max_ba_points`
        // the longest tracks (ties: the older landmark), in id order.
        let mut chosen: Vec<(usize, u64)> = self
            .landmarks
            .iter()
            .filter(|(_, lm)| lm.obs.len() >= 2 && lm.obs.iter().any(|x| x.kf >= first_free))
            .map(|(id, lm)| (lm.obs.len(), *id))
            .collect();
        if o.max_ba_points > 0 && chosen.len() > o.max_ba_points {
            chosen.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
            chosen.truncate(o.max_ba_points);
            chosen.sort_by_key(|c| c.1);
        }
        let point_ids: Vec<u64> = chosen.iter().map(|c| c.1).collect();
        for id in &point_ids {
            let lm = &self.landmarks[id];
            let j = problem.points.len();
            problem.points.push(Point {
                p_world: lm.p_world,
                constant: false,
            });
            for (k, ob) in lm.obs.iter().enumerate() {
                let b = *block_of.entry(ob.kf).or_insert_with(|| {
                    let b = problem.poses.len();
                    problem.poses.push(PoseBlock {
                        T_ref_world: self.keyframes[ob.kf].inverse(),
                        constant: ob.kf < first_free,
                    });
                    problem.cameras.push(BaCamera {
                        pose: b,
                        intrinsics: 0,
                        T_cam_ref: None,
                    });
                    problem.cameras.push(BaCamera {
                        pose: b,
                        intrinsics: 1,
                        T_cam_ref: Some(T_right_left),
                    });
                    block_kf.push(ob.kf);
                    b
                });
                problem.observations.push(Observation {
                    camera: 2 * b,
                    point: j,
                    pixel: ob.left,
                    sqrt_info: Some(w),
                });
                obs_of.push((j, k, false));
                if let Some(r) = ob.right {
                    problem.observations.push(Observation {
                        camera: 2 * b + 1,
                        point: j,
                        pixel: r,
                        sqrt_info: Some(w),
                    });
                    obs_of.push((j, k, true));
                }
            }
        }
        let free_poses = problem.poses.iter().filter(|p| !p.constant).count();
        if free_poses == 0 || problem.points.is_empty() {
            return None;
        }
        let calibrate = o.self_calibrate
            && free_poses >= o.calibrate_min_free
            && kf.is_multiple_of(o.calibrate_every);
        problem.intrinsics[0].constant = !calibrate;
        problem.intrinsics[1].constant = !calibrate;
        let sopts = SolverOptions {
            max_iterations: o.ba_iterations,
            loss: Loss::Huber(o.huber_sigmas),
            function_tolerance: 1e-5,
            // A window is small: one thread is faster than the pool's hand-offs.
            num_threads: 1,
            ..SolverOptions::default()
        };
        let summary = roverloc_ba::solve(&mut problem, &sopts).ok()?;
        if calibrate {
            let p = [
                problem.intrinsics[0].params.clone(),
                problem.intrinsics[1].params.clone(),
            ];
            if p.iter().flatten().all(|v| v.is_finite() && v.abs() < 0.5) {
                self.calib = p;
            }
        }
        for (b, k) in block_kf.iter().enumerate() {
            if !problem.poses[b].constant {
                self.keyframes[*k] = problem.poses[b].T_ref_world.inverse();
            }
        }
        // Write the points back and drop the observations that do not fit.
        let mut bad: Vec<Vec<bool>> = point_ids
            .iter()
            .map(|id| vec![false; self.landmarks[id].obs.len()])
            .collect();
        for (ob, &(j, k, _)) in problem.observations.iter().zip(&obs_of) {
            let T = problem.T_cam_world(ob.camera);
            let q = T.transform_point(&problem.points[ob.point].p_world);
            let (model, params) = if ob.camera % 2 == 0 {
                (&self.cam, &self.calib[0])
            } else {
                (&self.cam_right, &self.calib[1])
            };
            let e = roverloc_ba::CameraModel::project(model, params, &q, None) - ob.pixel;
            if e.norm().is_nan() || e.norm() > o.outlier_px {
                bad[j][k] = true;
            }
        }
        let mut rejected = 0;
        for (j, id) in point_ids.iter().enumerate() {
            let Some(lm) = self.landmarks.get_mut(id) else {
                continue;
            };
            lm.p_world = problem.points[j].p_world;
            let before = lm.obs.len();
            let mut k = 0;
            lm.obs.retain(|_| {
                k += 1;
                !bad[j][k - 1]
            });
            rejected += before - lm.obs.len();
        }
        self.landmarks.retain(|_, lm| !lm.obs.is_empty());
        Some(BaReport {
            free_poses,
            points: point_ids.len(),
            observations: problem.observations.len(),
            iterations: summary.iterations,
            initial_cost: summary.initial_cost,
            final_cost: summary.final_cost,
            rejected,
            seconds: summary.time_s,
            calibration: self.calibration(),
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use rand_distr::{Distribution, Normal};
    use roverloc_geom::lie::So3;
    use roverloc_image::synthetic::Texture;

    use super::*;
    use crate::vo::StereoVo;

    const W: u32 = 320;
    const H: u32 = 240;

    fn K() -> Matrix3<f64> {
        Matrix3::new(300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0)
    }

    /// A textured plane `n · p = 6` (tilted: depth grows towards the bottom rows) with the
    /// texture pre-sampled at 25 texels per metre (bilinear between texels, so the scene is
    /// one fixed function of the plane point), seen by cameras at `T_world_cam`.
    struct Scene {
        atlas: Vec<f32>,
        aw: usize,
        ah: usize,
        origin: (f64, f64),
    }

    impl Scene {
        const TEXELS_PER_M: f64 = 25.0;

        fn new(seed: u64) -> Self {
            let tex = Texture::new(seed);
            let (aw, ah, origin) = (500usize, 300usize, (-8.0, -6.0));
            let mut atlas = vec![0f32; aw * ah];
            for j in 0..ah {
                for i in 0..aw {
                    atlas[j * aw + i] = tex.value(i as f64, j as f64) as f32;
                }
            }
            Self {
                atlas,
                aw,
                ah,
                origin,
            }
        }

        fn sample(&self, x: f64, y: f64) -> f32 {
            let u = ((x - self.origin.0) * Self::TEXELS_PER_M).clamp(0.0, self.aw as f64 - 2.0);
            let v = ((y - self.origin.1) * Self::TEXELS_PER_M).clamp(0.0, self.ah as f64 - 2.0);
            let (i, j) = (u as usize, v as usize);
            let (a, b) = ((u - i as f64) as f32, (v - j as f64) as f32);
            let at = |i: usize, j: usize| self.atlas[j * self.aw + i];
            let top = at(i, j) + a * (at(i + 1, j) - at(i, j));
            let bot = at(i, j + 1) + a * (at(i + 1, j + 1) - at(i, j + 1));
            top + b * (bot - top)
        }

        /// The image of a camera at `T_world_cam` whose pixels follow the radial model
        /// `[k₁]` of [`Pinhole`] (`k1 = 0`: an ideal pinhole).
        fn render(&self, T_world_cam: &Se3, k1: f64, noise: f64, rng: &mut StdRng) -> GrayF32 {
            let n = Vector3::new(0.0, -0.15, 1.0);
            let (K, R, c) = (K(), T_world_cam.r(), T_world_cam.t());
            let cam = Pinhole {
                fx: K[(0, 0)],
                fy: K[(1, 1)],
                cx: K[(0, 2)],
                cy: K[(1, 2)],
                x_scale: false,
            };
            let normal = Normal::new(0.0, noise.max(1e-12)).unwrap();
            let mut img = GrayF32::from_fn(W, H, |u, v| {
                let q = cam.undistort([f64::from(u), f64::from(v)], &[k1]);
                let r = R * Vector3::new(
                    (q[0] - K[(0, 2)]) / K[(0, 0)],
                    (q[1] - K[(1, 2)]) / K[(1, 1)],
                    1.0,
                );
                let lambda = (6.0 - n.dot(&c)) / n.dot(&r);
                let p = c + lambda * r;
                self.sample(p.x, p.y)
            })
            .unwrap();
            if noise > 0.0 {
                for v in img.data_mut() {
                    *v += normal.sample(rng) as f32;
                }
            }
            img
        }
    }

    fn rig() -> StereoRig {
        StereoRig {
            K: K(),
            baseline_m: 0.3,
        }
    }

    /// The true `T_world_cam` of frame `k`: a sideways drive along +x with a slow yaw sway.
    fn truth(k: usize) -> Se3 {
        let t = k as f64;
        Se3::new(
            So3::exp(&Vector3::new(0.0, 0.03 * (t / 4.0).sin(), 0.0)),
            Vector3::new(0.12 * t, 0.01 * (t / 3.0).sin(), 0.02 * t),
        )
    }

    fn stereo_pair(scene: &Scene, T: &Se3, noise: f64, rng: &mut StdRng) -> (GrayF32, GrayF32) {
        distorted_pair(scene, T, 0.0, noise, rng)
    }

    fn distorted_pair(
        scene: &Scene,
        T: &Se3,
        k1: f64,
        noise: f64,
        rng: &mut StdRng,
    ) -> (GrayF32, GrayF32) {
        let T_left_right = Se3::new(So3::identity(), Vector3::new(0.3, 0.0, 0.0));
        (
            scene.render(T, k1, noise, rng),
            scene.render(&(*T * T_left_right), k1, noise, rng),
        )
    }

    fn test_options() -> LocalBaOptions {
        LocalBaOptions {
            vo: VoOptions {
                corners: 400,
                ..VoOptions::default()
            },
            kf_max_frames: 3,
            ..LocalBaOptions::default()
        }
    }

    /// RMS position error over a trajectory.
    fn rms(est: &[Se3], n: usize) -> f64 {
        let s: f64 = (0..n)
            .map(|k| (est[k].t() - truth(k).t()).norm_squared())
            .sum();
        (s / n as f64).sqrt()
    }

    #[test]
    fn local_ba_drifts_less_than_frame_to_frame_on_a_rendered_sequence() {
        let scene = Scene::new(3);
        let mut rng = StdRng::seed_from_u64(11);
        let n = 14;
        let frames: Vec<(GrayF32, GrayF32)> = (0..n)
            .map(|k| stereo_pair(&scene, &truth(k), 0.05, &mut rng))
            .collect();
        // Ideal pinholes: the calibration is held (its own test is the next one).
        let opts = LocalBaOptions {
            self_calibrate: false,
            ..test_options()
        };
        let mut f2f = StereoVo::new(rig(), opts.vo.clone()).unwrap();
        let mut lba = LocalBaVo::new(rig(), opts).unwrap();
        let mut f2f_poses = Vec::new();
        let mut bas = 0;
        for (k, (l, r)) in frames.iter().enumerate() {
            let a = f2f.step(l, r).unwrap();
            assert!(a.lost.is_none(), "f2f frame {k}: {:?}", a.lost);
            f2f_poses.push(a.T_world_cam);
            let b = lba.step(l, r).unwrap();
            assert!(
                b.step.lost.is_none(),
                "local BA frame {k}: {:?}",
                b.step.lost
            );
            if let Some(ba) = &b.ba {
                bas += 1;
                assert!(ba.final_cost <= ba.initial_cost, "{ba:?}");
            }
        }
        assert!(bas >= 3, "{bas} BA runs");
        let est = lba.trajectory();
        assert_eq!(est.len(), n);
        let (e_f2f, e_lba) = (rms(&f2f_poses, n), rms(&est, n));
        let end_f2f = (f2f_poses[n - 1].t() - truth(n - 1).t()).norm();
        let end_lba = (est[n - 1].t() - truth(n - 1).t()).norm();
        eprintln!("RMS f2f {e_f2f:.5} m, local BA {e_lba:.5} m; end {end_f2f:.5} / {end_lba:.5} m");
        assert!(e_lba < 0.7 * e_f2f, "RMS f2f {e_f2f} m, local BA {e_lba} m");
        assert!(
            end_lba < 0.8 * end_f2f,
            "end f2f {end_f2f} m, local BA {end_lba} m"
        );
        let path = (truth(n - 1).t() - truth(0).t()).norm();
        assert!(end_lba < 0.02 * path, "end error {end_lba} m over {path} m");
        // Ideal pinholes: the self-calibration stays near zero.
        let c = lba.calibration();
        assert!(c.iter().all(|v| v.abs() < 0.01), "{c:?}");
    }

    /// Images with a radial distortion the calibration does not know (`k₁ = −0.06`, about
    /// 3 px at the image corners): the self-calibration finds it, and the trajectory is
    /// better than with the calibration taken as it is.
    #[test]
    fn self_calibration_recovers_an_unknown_radial_term() {
        let scene = Scene::new(4);
        let mut rng = StdRng::seed_from_u64(5);
        let (n, k1) = (14, -0.06);
        let frames: Vec<(GrayF32, GrayF32)> = (0..n)
            .map(|k| distorted_pair(&scene, &truth(k), k1, 0.02, &mut rng))
            .collect();
        let run = |self_calibrate: bool| {
            let mut vo = LocalBaVo::new(
                rig(),
                LocalBaOptions {
                    self_calibrate,
                    ..test_options()
                },
            )
            .unwrap();
            for (l, r) in &frames {
                assert!(vo.step(l, r).unwrap().step.lost.is_none());
            }
            (rms(&vo.trajectory(), n), vo.calibration())
        };
        let (e_fixed, _) = run(false);
        let (e_cal, c) = run(true);
        eprintln!("RMS fixed {e_fixed:.5} m, self-calibrated {e_cal:.5} m, {c:?}");
        assert!(
            (c[0] - k1).abs() < 0.015 && (c[1] - k1).abs() < 0.015,
            "{c:?}"
        );
        assert!(c[2].abs() < 2e-3, "{c:?}");
        assert!(
            e_cal < 0.7 * e_fixed,
            "RMS fixed {e_fixed} m, self-calibrated {e_cal} m"
        );
    }

    #[test]
    fn a_still_camera_stays_put_and_is_adjusted() {
        let scene = Scene::new(5);
        let mut rng = StdRng::seed_from_u64(2);
        let mut vo = LocalBaVo::new(rig(), test_options()).unwrap();
        let mut bas = 0;
        for _ in 0..8 {
            let (l, r) = stereo_pair(&scene, &Se3::identity(), 0.01, &mut rng);
            let s = vo.step(&l, &r).unwrap();
            assert!(s.step.lost.is_none());
            bas += usize::from(s.ba.is_some());
        }
        // No motion: keyframes only by the frame-count rule, and the BA still runs on them.
        assert!(bas >= 2, "{bas} BA runs");
        for T in vo.trajectory() {
            assert!(T.t().norm() < 2e-3, "{:?}", T.t());
            assert!(T.rotation.log().norm() < 1e-3);
        }
        // Without motion the radial terms are barely observable; the damped LM keeps them
        // near the calibration (zero).
        let c = vo.calibration();
        assert!(c.iter().all(|v| v.abs() < 0.01), "{c:?}");
    }

    /// Frames `0..n` of scene 7 with frame 3 replaced by a textureless pair; `prior` feeds the
    /// true attitude to [`LocalBaVo::step_with_attitude`]. The lost frames and the trajectory.
    fn run_with_flat_frame_3(n: usize, prior: bool) -> (Vec<usize>, Vec<Se3>) {
        let scene = Scene::new(7);
        let flat = GrayF32::from_fn(W, H, |_, _| 0.5).unwrap();
        let mut rng = StdRng::seed_from_u64(3);
        let mut vo = LocalBaVo::new(rig(), test_options()).unwrap();
        let mut lost = Vec::new();
        for k in 0..n {
            let attitude = prior.then(|| truth(k).rotation);
            let s = if k == 3 {
                vo.step_with_attitude(&flat, &flat, attitude).unwrap()
            } else {
                let (l, r) = stereo_pair(&scene, &truth(k), 0.0, &mut rng);
                vo.step_with_attitude(&l, &r, attitude).unwrap()
            };
            if s.step.lost.is_some() {
                lost.push(k);
            }
        }
        (lost, vo.trajectory())
    }

    #[test]
    fn a_textureless_frame_restarts_the_map_and_the_sequence_goes_on() {
        let (lost, est) = run_with_flat_frame_3(7, false);
        // Frame 3 is lost (pose held); frame 4 finds no landmarks in the flat keyframe and is
        // lost too, restarting the map on texture; frames 5 and 6 track again.
        assert_eq!(lost, vec![3, 4]);
        assert_eq!(est.len(), 7);
        assert!(
            est[3].minus(&est[2]).norm() < 1e-12,
            "frame 3 keeps frame 2's pose"
        );
        // Motion after the restart is measured again: frames 4 → 6 move like the truth.
        let d_est = est[4].inverse() * est[6];
        let d_true = truth(4).inverse() * truth(6);
        assert!((d_est.t() - d_true.t()).norm() < 0.01, "{d_est:?}");
    }

    /// Two frames without texture, while the camera sways: without a prior they keep the
    /// last pose and the rest of the trajectory inherits the missed rotation; an attitude
    /// prior turns them.
    #[test]
    fn an_attitude_prior_turns_frames_whose_pose_fails() {
        let ((lost_a, est_a), (lost_b, est_b)) = (
            run_with_flat_frame_3(8, false),
            run_with_flat_frame_3(8, true),
        );
        assert_eq!(lost_a, vec![3, 4]);
        assert_eq!(lost_b, vec![3, 4]);
        let rot_err = |est: &[Se3]| (est[7].rotation.inverse() * truth(7).rotation).angle();
        let (a, b) = (rot_err(&est_a), rot_err(&est_b));
        eprintln!("rotation error at frame 7: {a:.5} rad without the prior, {b:.5} with it");
        assert!(a > 8e-3, "{a}");
        assert!(b < 2e-3, "{b}");
        // Frame 3 moved on at the last velocity (frame 4 has none: frame 3 was lost).
        assert!(
            (est_b[3].t() - truth(3).t()).norm() < 0.01,
            "{:?}",
            est_b[3]
        );
        assert!(est_a[3].minus(&est_a[2]).norm() < 1e-12);
    }

    #[test]
    fn bad_rigs_options_and_images_are_errors() {
        let bad = StereoRig {
            K: K(),
            baseline_m: -1.0,
        };
        assert!(LocalBaVo::new(bad, LocalBaOptions::default()).is_err());
        for opts in [
            LocalBaOptions {
                window: 1,
                ..LocalBaOptions::default()
            },
            LocalBaOptions {
                fixed: 0,
                ..LocalBaOptions::default()
            },
            LocalBaOptions {
                outlier_px: f64::NAN,
                ..LocalBaOptions::default()
            },
        ] {
            let e = LocalBaVo::new(rig(), opts).err().unwrap().to_string();
            assert!(e.contains("options"), "{e}");
        }
        let mut vo = LocalBaVo::new(rig(), LocalBaOptions::default()).unwrap();
        let tex = Texture::new(1);
        let (a, b) = (tex.render(W, H), tex.render(300, H));
        assert!(vo.step(&a, &b).unwrap_err().to_string().contains("differ"));
        vo.step(&a, &a).unwrap();
        let e = vo.step(&b, &b).unwrap_err().to_string();
        assert!(e.contains("previous frame"), "{e}");
    }

    #[test]
    fn pinhole_jacobian_matches_central_differences() {
        use roverloc_ba::CameraModel;
        let cam = Pinhole {
            fx: 700.0,
            fy: 690.0,
            cx: 600.0,
            cy: 180.0,
            x_scale: false,
        };
        let p = Vector3::new(1.2, -0.7, 4.0);
        let cases = [
            (cam, vec![0.0]),
            (cam, vec![-0.08]),
            (
                Pinhole {
                    x_scale: true,
                    ..cam
                },
                vec![0.05, 0.003],
            ),
        ];
        for (cam, params) in cases {
            let n = params.len();
            let mut J = Matrix2x3::zeros();
            let mut Jp = vec![0.0; 2 * n];
            let px = cam.project(&params, &p, Some((&mut J, &mut Jp)));
            assert_eq!(px, cam.project(&params, &p, None));
            for k in 0..3 {
                let (mut a, mut b) = (p, p);
                a[k] += 1e-6;
                b[k] -= 1e-6;
                let d = (cam.project(&params, &a, None) - cam.project(&params, &b, None)) / 2e-6;
                assert!((d - J.column(k)).norm() < 1e-5, "column {k}");
            }
            for k in 0..n {
                let (mut a, mut b) = (params.clone(), params.clone());
                a[k] += 1e-7;
                b[k] -= 1e-7;
                let d = (cam.project(&a, &p, None) - cam.project(&b, &p, None)) / 2e-7;
                let col = Vector2::new(Jp[2 * k], Jp[2 * k + 1]);
                assert!((d - col).norm() < 1e-4, "parameter {k}");
            }
            // Undistorting the projection gives the ideal pinhole pixel back.
            let ideal = cam.project(&vec![0.0; n], &p, None);
            let back = cam.undistort([px.x, px.y], &params);
            assert!((Vector2::new(back[0], back[1]) - ideal).norm() < 1e-6);
        }
        let (mut J, mut Jk) = (Matrix2x3::zeros(), [1.0; 2]);
        let q = cam.project(
            &[0.0],
            &Vector3::new(0.0, 0.0, -1.0),
            Some((&mut J, &mut Jk)),
        );
        assert!(q.x >= FAR_PX && J.iter().all(|v| *v == 0.0) && Jk == [0.0; 2]);
    }

    #[test]
    fn stereo_point_covariance_matches_monte_carlo() {
        let rig = StereoRig {
            K: Matrix3::new(700.0, 0.0, 600.0, 0.0, 700.0, 180.0, 0.0, 0.0, 1.0),
            baseline_m: 0.54,
        };
        let (u, v, d, s) = (800.0, 250.0, 40.0, 0.5);
        let (p, cov) = stereo_point(&rig, u, v, d, s);
        assert!((p.z - 700.0 * 0.54 / 40.0).abs() < 1e-12);
        let mut rng = StdRng::seed_from_u64(9);
        let g = Normal::new(0.0, s).unwrap();
        let n = 20000;
        let samples: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                let (ul, vl, ur) = (
                    u + g.sample(&mut rng),
                    v + g.sample(&mut rng),
                    u - d + g.sample(&mut rng),
                );
                stereo_point(&rig, ul, vl, ul - ur, s).0
            })
            .collect();
        let mean = samples.iter().sum::<Vector3<f64>>() / n as f64;
        let mc = samples
            .iter()
            .map(|x| (x - mean) * (x - mean).transpose())
            .sum::<Matrix3<f64>>()
            / (n - 1) as f64;
        for i in 0..3 {
            let rel = (mc[(i, i)] / cov[(i, i)] - 1.0).abs();
            assert!(rel < 0.05, "axis {i}: MC {} vs {}", mc[(i, i)], cov[(i, i)]);
        }
    }
}
