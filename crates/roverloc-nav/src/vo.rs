//! Frame-to-frame stereo visual odometry on a rectified image sequence.
//!
//! # Problem
//!
//! The pose `T_world_cam` of the left camera of a rectified stereo pair at every frame of a
//! sequence, from the images alone (the first frame is the world frame).
//!
//! # Method
//!
//! Seed 004's PnP variant of stereo VO, frame to frame (the baseline row of issue 10; the
//! keyframe / local-BA variant builds on it):
//! 1. Stereo at frame `k`: Shi–Tomasi corners of the left image (grid-bucketed, at integer
//!    pixels: the corner only places the KLT windows, which both later steps track from), tracked into
//!    the right image with the pyramidal KLT and a forward–backward check; a corner is kept
//!    when it stays on its row (`|Δy| ≤ max_row_error_px`, the images are rectified) with a
//!    disparity `d ≥ min_disparity_px`, and becomes the point `Z = f b / d`,
//!    `X = (u − c_x) Z / f_x`, `Y = (v − c_y) Z / f_y` in camera `k`.
//! 2. Temporal: the same corners tracked into the left image `k + 1` (KLT, forward–backward).
//! 3. Motion: `T_cam(k+1)_cam(k)` by the default absolute-pose estimator (LO-RANSAC with P3P
//!    samples at `threshold_sigmas` σ, ML refinement on the inliers; [`PnpChoice::Pld`]
//!    re-solves the inliers with seed 003's PLD algorithm), then
//!    `T_world_cam(k+1) = T_world_cam(k) · T_cam(k+1)_cam(k)⁻¹`.
//!
//! Source: Geiger et al. 2011 (StereoScan) for the frame-to-frame scheme; seeds 003/004.
//!
//! # Conventions and failure modes
//!
//! `T_a_b` maps points from frame b to frame a; OpenCV camera frames. A frame whose motion
//! cannot be estimated (too few points with depth or tracked, RANSAC without a model) keeps
//! the previous pose's velocity-free guess (the motion is taken as identity) and is reported
//! in [`VoStep::lost`]; the sequence continues from it. Drift grows without bound: there is
//! no keyframe map or loop closure.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::lie::Se3;
use roverloc_geom::pnp::absolute_pose::{
    AbsolutePoseOptions, Observations, estimate_absolute_pose,
};
use roverloc_geom::pnp::pld::{PldOptions, pld_pnp};
use roverloc_image::GrayF32;
use roverloc_image::corners::{CornerOptions, SubPixel, detect_corners};
use roverloc_image::klt::{KltOptions, track};
use roverloc_image::pyramid::Pyramid;

use crate::NavError;

/// A rectified stereo pair's geometry: the left camera matrix and the baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoRig {
    /// Left camera matrix (pixels); the right camera has the same, shifted by `baseline`
    /// along +x.
    pub K: Matrix3<f64>,
    /// Baseline (metres, > 0).
    pub baseline_m: f64,
}

impl StereoRig {
    /// `K⁻¹`, after checking that the focal lengths and the baseline are positive.
    ///
    /// # Errors
    /// [`NavError::Vo`] naming what is wrong.
    pub fn K_inv(&self) -> Result<Matrix3<f64>, NavError> {
        let K = &self.K;
        K.try_inverse()
            .filter(|_| {
                K[(0, 0)] > 0.0
                    && K[(1, 1)] > 0.0
                    && self.baseline_m > 0.0
                    && self.baseline_m.is_finite()
            })
            .ok_or_else(|| {
                NavError::Vo("stereo rig: focal lengths and baseline must be positive".into())
            })
    }
}

/// The PnP solver of the motion step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PnpChoice {
    /// LO-RANSAC + ML refinement (the default absolute-pose estimator).
    #[default]
    Default,
    /// The same inliers, re-solved by seed 003's PLD algorithm.
    Pld,
}

/// Options of [`StereoVo`].
#[derive(Debug, Clone, PartialEq)]
pub struct VoOptions {
    /// Corners per frame.
    pub corners: usize,
    /// Smallest disparity kept (pixels): farther points carry little motion information.
    pub min_disparity_px: f64,
    /// Largest row difference of a stereo track (pixels).
    pub max_row_error_px: f64,
    /// Forward–backward check of both KLT passes (pixels).
    pub fb_px: f64,
    /// Coarsest pyramid level of the stereo KLT (disparities up to ~`2^level · window/2`).
    pub stereo_levels: usize,
    /// Image noise σ (pixels) for the PnP whitening.
    pub sigma_px: f64,
    /// RANSAC inlier threshold (σ).
    pub threshold_sigmas: f64,
    /// Fewest RANSAC inliers for a motion to be accepted.
    pub min_inliers: usize,
    /// PnP solver.
    pub pnp: PnpChoice,
    /// RANSAC seed (per frame: seed + frame index).
    pub seed: u64,
}

impl Default for VoOptions {
    fn default() -> Self {
        Self {
            corners: 1000,
            min_disparity_px: 2.0,
            max_row_error_px: 1.0,
            fb_px: 1.0,
            stereo_levels: 5,
            sigma_px: 1.0,
            threshold_sigmas: 3.0,
            min_inliers: 12,
            pnp: PnpChoice::Default,
            seed: 1,
        }
    }
}

/// What [`StereoVo::step`] did for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VoStep {
    /// `T_world_cam` of this frame.
    pub T_world_cam: Se3,
    /// Points with stereo depth in the previous frame.
    pub with_depth: usize,
    /// Of those, tracked into this frame.
    pub tracked: usize,
    /// RANSAC inliers of the motion.
    pub inliers: usize,
    /// `Some(why)` when the motion could not be estimated (identity used).
    pub lost: Option<String>,
}

impl VoStep {
    /// A step at `T_world_cam` with nothing tracked yet.
    pub(crate) fn at(T_world_cam: Se3) -> Self {
        Self {
            T_world_cam,
            with_depth: 0,
            tracked: 0,
            inliers: 0,
            lost: None,
        }
    }
}

/// Checks that a frame's images have one size, the previous frame's (`previous`) if any.
///
/// # Errors
/// [`NavError::Vo`] naming both sizes.
pub fn check_frame_size(
    left: &GrayF32,
    right: &GrayF32,
    previous: Option<(u32, u32)>,
) -> Result<(), NavError> {
    if left.size() != right.size() {
        return Err(NavError::Vo(format!(
            "left image {:?} and right image {:?} differ in size",
            left.size(),
            right.size()
        )));
    }
    match previous {
        Some(p) if p != left.size() => Err(NavError::Vo(format!(
            "frame size {:?} differs from the previous frame's {p:?}",
            left.size()
        ))),
        _ => Ok(()),
    }
}

/// Checks the options both VO front ends share.
///
/// # Errors
/// [`NavError::Vo`] naming the fields.
pub(crate) fn check_options(opts: &VoOptions) -> Result<(), NavError> {
    if !(opts.sigma_px > 0.0 && opts.threshold_sigmas > 0.0 && opts.min_disparity_px > 0.0) {
        return Err(NavError::Vo(
            "options: sigma_px, threshold_sigmas and min_disparity_px must be positive".into(),
        ));
    }
    Ok(())
}

/// The pyramidal KLT with the forward–backward check of `opts`, down to level `levels`.
pub(crate) fn klt_options(opts: &VoOptions, levels: usize) -> KltOptions {
    KltOptions {
        max_level: levels,
        max_fb_error: Some(opts.fb_px),
        ..KltOptions::default()
    }
}

/// The stereo matches of one frame (module doc, step 1): left corners, where they were
/// tracked in the right image, and their points in the left camera.
pub(crate) struct StereoMatches {
    pub(crate) left_px: Vec<[f64; 2]>,
    pub(crate) right_px: Vec<[f64; 2]>,
    pub(crate) points: Vec<Vector3<f64>>,
}

/// Corners of the left pyramid's image tracked into the right pyramid (module doc, step 1;
/// `right` needs `opts.stereo_levels + 1` levels).
///
/// # Errors
/// [`NavError::Vo`] from the corner detector or the KLT.
pub(crate) fn stereo_matches(
    rig: &StereoRig,
    opts: &VoOptions,
    left: &Pyramid,
    right: &Pyramid,
) -> Result<StereoMatches, NavError> {
    let (K, f) = (&rig.K, rig.K[(0, 0)]);
    let err = |e: roverloc_image::image::ImageError| NavError::Vo(e.to_string());
    let corners = detect_corners(
        &left.levels[0],
        &CornerOptions {
            max_corners: opts.corners,
            // The left corner only places the windows that the stereo and temporal KLT
            // track from; its own sub-pixel position cancels out of both.
            subpixel: SubPixel::None,
            ..CornerOptions::default()
        },
    )
    .map_err(err)?;
    let px: Vec<[f64; 2]> = corners.iter().map(|c| [c.x, c.y]).collect();
    let tr = track(left, right, &px, &klt_options(opts, opts.stereo_levels)).map_err(err)?;
    let mut m = StereoMatches {
        left_px: Vec::new(),
        right_px: Vec::new(),
        points: Vec::new(),
    };
    for (u, t) in px.iter().zip(&tr) {
        let d = u[0] - t.point[0];
        if !t.is_tracked()
            || (t.point[1] - u[1]).abs() > opts.max_row_error_px
            || d < opts.min_disparity_px
        {
            continue;
        }
        let z = f * rig.baseline_m / d;
        m.left_px.push(*u);
        m.right_px.push(t.point);
        m.points.push(Vector3::new(
            (u[0] - K[(0, 2)]) * z / f,
            (u[1] - K[(1, 2)]) * z / K[(1, 1)],
            z,
        ));
    }
    Ok(m)
}

/// The previous frame: its left pyramid, its corners and their 3-D points.
struct Keyed {
    pyramid: Pyramid,
    pixels: Vec<[f64; 2]>,
    points: Vec<Vector3<f64>>,
}

/// Frame-to-frame stereo VO (module doc). Feed the frames in order with [`StereoVo::step`].
pub struct StereoVo {
    rig: StereoRig,
    /// `K⁻¹`, pixels → normalized coordinates.
    K_inv: Matrix3<f64>,
    opts: VoOptions,
    prev: Option<Keyed>,
    T_world_cam: Se3,
    frame: u64,
}

impl StereoVo {
    /// A VO for this rig.
    ///
    /// # Errors
    /// [`NavError::Vo`] for a non-positive focal length or baseline, or bad options.
    pub fn new(rig: StereoRig, opts: VoOptions) -> Result<Self, NavError> {
        let K_inv = rig.K_inv()?;
        check_options(&opts)?;
        Ok(Self {
            rig,
            K_inv,
            opts,
            prev: None,
            T_world_cam: Se3::identity(),
            frame: 0,
        })
    }

    fn klt(&self, levels: usize) -> KltOptions {
        klt_options(&self.opts, levels)
    }

    /// Corners of `left` with their stereo points (module doc, step 1); `left` keeps the
    /// pyramid for the next frame.
    fn stereo(&self, left: Pyramid, right: &GrayF32) -> Result<Keyed, NavError> {
        let rpyr = Pyramid::new(right, self.opts.stereo_levels + 1, 8);
        let m = stereo_matches(&self.rig, &self.opts, &left, &rpyr)?;
        Ok(Keyed {
            pyramid: left,
            pixels: m.left_px,
            points: m.points,
        })
    }

    /// `T_cam(k+1)_cam(k)` from the previous frame's points and this frame's left pyramid.
    fn motion(&self, prev: &Keyed, left: &Pyramid) -> Result<(Se3, usize, usize), String> {
        let tr =
            track(&prev.pyramid, left, &prev.pixels, &self.klt(3)).map_err(|e| e.to_string())?;
        let (p, u): (Vec<Vector3<f64>>, Vec<Vector2<f64>>) = prev
            .points
            .iter()
            .zip(&tr)
            .filter(|(_, t)| t.is_tracked())
            .map(|(p, t)| (*p, Vector2::new(t.point[0], t.point[1])))
            .unzip();
        let tracked = p.len();
        if tracked < self.opts.min_inliers {
            return Err(format!("{tracked} tracked points with depth"));
        }
        let (K, Kinv) = (&self.rig.K, &self.K_inv);
        let obs: Vec<Vector2<f64>> = u
            .iter()
            .map(|x| {
                let m = Kinv * Vector3::new(x.x, x.y, 1.0);
                Vector2::new(m.x / m.z, m.y / m.z)
            })
            .collect();
        let k2 = Kinv.fixed_view::<2, 2>(0, 0).into_owned();
        let cov: Vec<Matrix2<f64>> =
            vec![k2 * k2.transpose() * self.opts.sigma_px.powi(2); obs.len()];
        let mut rng = StdRng::seed_from_u64(self.opts.seed.wrapping_add(self.frame));
        let est = estimate_absolute_pose(
            &p,
            Observations::Normalized {
                obs: &obs,
                cov: &cov,
            },
            &AbsolutePoseOptions::robust(self.opts.threshold_sigmas),
            &mut rng,
        )
        .map_err(|e| e.to_string())?;
        let inl: Vec<usize> = (0..p.len()).filter(|&i| est.inliers[i]).collect();
        if inl.len() < self.opts.min_inliers {
            return Err(format!("{} RANSAC inliers", inl.len()));
        }
        let T = match self.opts.pnp {
            PnpChoice::Default => est.estimate.T_cam_world,
            PnpChoice::Pld => {
                let b: Vec<Vector3<f64>> = inl
                    .iter()
                    .map(|&i| Vector3::new(obs[i].x, obs[i].y, 1.0).normalize())
                    .collect();
                let w: Vec<Vector3<f64>> = inl.iter().map(|&i| p[i]).collect();
                let f = (K[(0, 0)] * K[(1, 1)]).sqrt();
                pld_pnp(
                    &b,
                    &w,
                    &PldOptions {
                        sigma_rad: self.opts.sigma_px / f,
                        ..PldOptions::default()
                    },
                )
                .map_err(|e| e.to_string())?
                .T_cam_world
            }
        };
        Ok((T, tracked, inl.len()))
    }

    /// Processes the next frame (rectified left and right images).
    ///
    /// # Errors
    /// [`NavError::Vo`] when the images do not match each other or the previous frame's
    /// size; a frame whose motion fails is not an error (module doc).
    pub fn step(&mut self, left: &GrayF32, right: &GrayF32) -> Result<VoStep, NavError> {
        check_frame_size(
            left,
            right,
            self.prev.as_ref().map(|p| p.pyramid.levels[0].size()),
        )?;
        let pyr = Pyramid::new(left, self.opts.stereo_levels.max(3) + 1, 8);
        let mut step = VoStep::at(self.T_world_cam);
        if let Some(prev) = &self.prev {
            step.with_depth = prev.points.len();
            match self.motion(prev, &pyr) {
                Ok((T_cur_prev, tracked, inliers)) => {
                    self.T_world_cam = self.T_world_cam * T_cur_prev.inverse();
                    step.tracked = tracked;
                    step.inliers = inliers;
                }
                Err(why) => step.lost = Some(why),
            }
            step.T_world_cam = self.T_world_cam;
        }
        self.prev = Some(self.stereo(pyr, right)?);
        self.frame += 1;
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use roverloc_image::synthetic::Texture;

    use super::*;

    /// A textured plane `n · p = 6` (tilted: depth grows towards the bottom rows) seen by a
    /// pinhole at `centre` looking along +z, rendered exactly (no resampling).
    fn render(tex: &Texture, K: &Matrix3<f64>, centre: Vector3<f64>) -> GrayF32 {
        let n = Vector3::new(0.0, -0.15, 1.0);
        GrayF32::from_fn(320, 240, |u, v| {
            let r = Vector3::new(
                (f64::from(u) - K[(0, 2)]) / K[(0, 0)],
                (f64::from(v) - K[(1, 2)]) / K[(1, 1)],
                1.0,
            );
            let lambda = (6.0 - n.dot(&centre)) / n.dot(&r);
            let p = centre + lambda * r;
            tex.value(p.x * 50.0, p.y * 50.0) as f32
        })
        .unwrap()
    }

    #[test]
    fn recovers_a_known_motion_on_a_rendered_plane() {
        let K = Matrix3::new(300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0);
        let rig = StereoRig { K, baseline_m: 0.3 };
        let tex = Texture::new(7);
        let mut vo = StereoVo::new(rig, VoOptions::default()).unwrap();
        let step = Vector3::new(0.05, 0.0, 0.3);
        let mut last = None;
        for k in 0..4 {
            let c = step * f64::from(k);
            let left = render(&tex, &K, c);
            let right = render(&tex, &K, c + Vector3::new(0.3, 0.0, 0.0));
            let s = vo.step(&left, &right).unwrap();
            assert!(s.lost.is_none() || k == 0, "frame {k}: {:?}", s.lost);
            last = Some(s);
        }
        let s = last.unwrap();
        assert!(s.inliers > 50, "{s:?}");
        // T_world_cam of frame 3 is the camera centre 3 · step (no rotation).
        let err = (s.T_world_cam.translation - step * 3.0).norm();
        assert!(
            err < 0.01,
            "position error {err} m after {} m",
            3.0 * step.norm()
        );
        let angle = s.T_world_cam.rotation.log().norm();
        assert!(angle < 2e-3, "rotation {angle} rad");
    }

    #[test]
    fn bad_rigs_and_images_are_errors() {
        let K = Matrix3::new(300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0);
        let bad = StereoRig { K, baseline_m: 0.0 };
        assert!(StereoVo::new(bad, VoOptions::default()).is_err());
        let rig = StereoRig { K, baseline_m: 0.3 };
        let opts = VoOptions {
            sigma_px: f64::NAN,
            ..VoOptions::default()
        };
        assert!(StereoVo::new(rig, opts).is_err());
        let mut vo = StereoVo::new(rig, VoOptions::default()).unwrap();
        let tex = Texture::new(1);
        let (a, b) = (tex.render(320, 240), tex.render(300, 240));
        assert!(vo.step(&a, &b).unwrap_err().to_string().contains("differ"));
        vo.step(&a, &a).unwrap();
        let e = vo.step(&b, &b).unwrap_err().to_string();
        assert!(e.contains("previous frame"), "{e}");
    }

    #[test]
    fn a_textureless_frame_is_lost_and_the_sequence_goes_on() {
        let K = Matrix3::new(300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0);
        let rig = StereoRig { K, baseline_m: 0.3 };
        let mut vo = StereoVo::new(rig, VoOptions::default()).unwrap();
        let flat = GrayF32::from_fn(320, 240, |_, _| 0.5).unwrap();
        vo.step(&flat, &flat).unwrap();
        let s = vo.step(&flat, &flat).unwrap();
        assert!(s.lost.is_some());
        assert_eq!(s.T_world_cam, Se3::identity());
    }
}
