//! Stereo rectification of a calibrated pair of any camera models.
//!
//! # Problem
//!
//! Two cameras (pinhole with distortion, fisheye, CAHV family) and their relative pose
//! `T_r_l` (left-camera points to right-camera points). Find a common ideal pinhole and a
//! rotation of each camera such that corresponding points lie on the same image row: then
//! dense stereo searches along rows, and depth is `z = f·b / d` with `d = u_l − u_r`.
//!
//! # Method
//!
//! Fusiello, Trucco & Verri 2000, "A compact algorithm for rectification of stereo pairs",
//! Machine Vision and Applications 12: the rectified frame's x axis is the baseline (the right
//! centre seen from the left), its y axis is perpendicular to x and to the mean of the two
//! optical axes, z completes the frame; both cameras are rotated to it (`R_rect_l`,
//! `R_rect_r = R_rect_l · R_l_r`), keeping their centres, so the baseline becomes
//! `(b, 0, 0)`. The common pinhole has the mean focal length of the two cameras at their
//! principal rays (numerical derivative of `project`) and, by default, the left image's size
//! with the principal point at the image centre. [`camera_map`] then builds each camera's
//! remap table.
//!
//! # Conventions and failure modes
//!
//! Rectified frames follow the OpenCV camera axes. [`RectifyError`] for a zero baseline, a
//! baseline along the viewing direction (forward motion cannot be rectified by rotation), or a
//! camera that does not project its own principal ray. The CAHVORE pupil shift is neglected
//! (directions are re-projected, see [`crate::remap`]).

use nalgebra::{Matrix3, Vector2, Vector3};
use roverloc_geom::camera::{CameraModel, Pinhole, PinholeParams};
use roverloc_geom::lie::Se3;

use crate::remap::{RemapTable, camera_map};

/// Why a pair cannot be rectified.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RectifyError {
    /// The camera centres coincide.
    #[error("zero baseline")]
    ZeroBaseline,
    /// The baseline is (nearly) along the mean viewing direction.
    #[error("the baseline is along the viewing direction ({angle_deg:.1}° from it)")]
    ForwardBaseline {
        /// Angle between the baseline and the mean optical axis, degrees.
        angle_deg: f64,
    },
    /// A camera's focal length could not be measured at its principal ray.
    #[error("{which} camera does not project its principal ray")]
    NoFocalLength {
        /// "left" or "right".
        which: &'static str,
    },
    /// The rectified pinhole is invalid.
    #[error("rectified camera: {0}")]
    Camera(String),
}

/// The rectification of a pair.
#[derive(Debug, Clone)]
pub struct Rectification {
    /// The common ideal pinhole of both rectified images.
    pub camera: Pinhole,
    /// Rotation from the left camera frame to the rectified left frame.
    pub R_rect_l: Matrix3<f64>,
    /// Rotation from the right camera frame to the rectified right frame.
    pub R_rect_r: Matrix3<f64>,
    /// Baseline `b` (the rectified right camera is at `(b, 0, 0)` in the rectified left
    /// frame), units of `T_r_l`.
    pub baseline: f64,
}

impl Rectification {
    /// Depth in the rectified left frame of a disparity `d = u_l − u_r` (pixels).
    pub fn depth_from_disparity(&self, d: f64) -> f64 {
        self.camera.params().fx * self.baseline / d
    }

    /// The rectified left pixel of a left-camera point, and of the same point in the right
    /// image (given in the left-camera frame).
    pub fn project_pair(&self, p_l: &Vector3<f64>) -> Option<(Vector2<f64>, Vector2<f64>)> {
        let a = self.camera.project(&(self.R_rect_l * p_l))?;
        let q = self.R_rect_l * p_l - Vector3::new(self.baseline, 0.0, 0.0);
        let b = self.camera.project(&q)?;
        Some((a, b))
    }
}

/// Focal length (pixels) of a camera at its principal ray, by a central difference of
/// `project` at `z = 1`.
fn focal_length<C: CameraModel + ?Sized>(cam: &C) -> Option<f64> {
    let h = 1e-4;
    let c = Vector3::new(0.0, 0.0, 1.0);
    let px = cam.project(&(c + Vector3::new(h, 0.0, 0.0)))?;
    let mx = cam.project(&(c - Vector3::new(h, 0.0, 0.0)))?;
    let py = cam.project(&(c + Vector3::new(0.0, h, 0.0)))?;
    let my = cam.project(&(c - Vector3::new(0.0, h, 0.0)))?;
    let f = 0.5 * ((px - mx).norm() + (py - my).norm()) / (2.0 * h);
    (f.is_finite() && f > 0.0).then_some(f)
}

/// Rectifies a pair (module docs). `T_r_l` maps left-camera points to right-camera points.
///
/// # Errors
/// See [`RectifyError`].
pub fn rectify<L, R>(cam_l: &L, cam_r: &R, T_r_l: &Se3) -> Result<Rectification, RectifyError>
where
    L: CameraModel + ?Sized,
    R: CameraModel + ?Sized,
{
    let R_r_l = T_r_l.rotation.matrix();
    // Right centre in the left frame: x_r = R x_l + t = 0 ⇒ x_l = −Rᵀ t.
    let c_r = -(R_r_l.transpose() * T_r_l.translation);
    let b = c_r.norm();
    if b.is_nan() || b <= 0.0 {
        return Err(RectifyError::ZeroBaseline);
    }
    let x = c_r / b;
    let mean_axis = (Vector3::z() + R_r_l.transpose() * Vector3::z()).normalize();
    let angle = x.dot(&mean_axis).clamp(-1.0, 1.0).acos();
    if angle < 20f64.to_radians() || angle > 160f64.to_radians() {
        return Err(RectifyError::ForwardBaseline {
            angle_deg: angle.to_degrees(),
        });
    }
    let y = mean_axis.cross(&x).normalize();
    let z = x.cross(&y);
    let R_rect_l = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let R_rect_r = R_rect_l * R_r_l.transpose();
    let fl = focal_length(cam_l).ok_or(RectifyError::NoFocalLength { which: "left" })?;
    let fr = focal_length(cam_r).ok_or(RectifyError::NoFocalLength { which: "right" })?;
    let f = 0.5 * (fl + fr);
    let (w, h) = cam_l.image_size();
    let camera = Pinhole::new(PinholeParams {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (f64::from(w) - 1.0) / 2.0,
        cy: (f64::from(h) - 1.0) / 2.0,
        ..PinholeParams::default()
    })
    .map_err(|e| RectifyError::Camera(e.to_string()))?;
    Ok(Rectification {
        camera,
        R_rect_l,
        R_rect_r,
        baseline: b,
    })
}

/// The remap tables `(left, right)` that produce the rectified images from the raw ones.
pub fn rectification_maps<L, R>(
    cam_l: &L,
    cam_r: &R,
    rect: &Rectification,
) -> (RemapTable, RemapTable)
where
    L: CameraModel + Sync + ?Sized,
    R: CameraModel + Sync + ?Sized,
{
    (
        camera_map(cam_l, &rect.camera, &rect.R_rect_l.transpose()),
        camera_map(cam_r, &rect.camera, &rect.R_rect_r.transpose()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remap::{Interpolation, remap};
    use crate::synthetic::Texture;
    use roverloc_geom::lie::So3;

    fn cam(f: f64, k1: f64) -> Pinhole {
        Pinhole::new(PinholeParams {
            width: 200,
            height: 150,
            fx: f,
            fy: f * 1.01,
            cx: 101.0,
            cy: 73.0,
            k1,
            ..PinholeParams::default()
        })
        .unwrap()
    }

    #[test]
    fn rows_align_and_disparity_gives_depth() {
        let (cl, cr) = (cam(180.0, -0.05), cam(182.0, 0.03));
        // Right camera 0.3 m to the right, toed in and slightly rolled.
        let R = So3::exp(&Vector3::new(0.01, -0.03, 0.02));
        let c_r = Vector3::new(0.3, 0.005, -0.01);
        let T_r_l = Se3::new(R, -(R.matrix() * c_r));
        let rect = rectify(&cl, &cr, &T_r_l).unwrap();
        assert!((rect.baseline - c_r.norm()).abs() < 1e-12);
        let (ml, mr) = rectification_maps(&cl, &cr, &rect);
        for p in [
            Vector3::new(0.2, 0.1, 3.0),
            Vector3::new(-0.5, 0.3, 6.0),
            Vector3::new(0.0, -0.2, 2.0),
        ] {
            let (a, b) = rect.project_pair(&p).unwrap();
            assert!((a.y - b.y).abs() < 1e-9, "rows {a} {b}");
            let z = rect.depth_from_disparity(a.x - b.x);
            assert!(((rect.R_rect_l * p).z - z).abs() < 1e-9);
            // The tables send the rectified pixels back to where the raw cameras see p.
            let raw_l = cl.project(&p).unwrap();
            let raw_r = cr.project(&T_r_l.transform_point(&p)).unwrap();
            let (u, v) = (a.x.round() as u32, a.y.round() as u32);
            let [x, y] = ml.get(u, v);
            assert!((f64::from(x) - raw_l.x).abs() < 1.5 && (f64::from(y) - raw_l.y).abs() < 1.5);
            let (u, v) = (b.x.round() as u32, b.y.round() as u32);
            let [x, y] = mr.get(u, v);
            assert!((f64::from(x) - raw_r.x).abs() < 1.5 && (f64::from(y) - raw_r.y).abs() < 1.5);
        }
        // Remapping works end to end.
        let img = Texture::new(4).render(200, 150);
        assert_eq!(
            remap(&img, &ml, Interpolation::Bicubic, 0.0).size(),
            (200, 150)
        );
    }

    #[test]
    fn a_fisheye_pair_rectifies_to_a_pinhole_with_aligned_rows() {
        use roverloc_geom::camera::{Fisheye, FisheyeParams};
        // A Hazcam-like Kannala–Brandt pair (about 110° across), 0.1 m baseline, toed in.
        let fish = |k1: f64| {
            Fisheye::new(FisheyeParams {
                width: 240,
                height: 180,
                fx: 110.0,
                fy: 110.0,
                cx: 119.5,
                cy: 89.5,
                k1,
                k2: 0.002,
                ..FisheyeParams::default()
            })
            .unwrap()
        };
        let (cl, cr) = (fish(-0.02), fish(-0.015));
        let R = So3::exp(&Vector3::new(0.0, 0.05, 0.01));
        let c_r = Vector3::new(0.1, 0.002, 0.0);
        let T_r_l = Se3::new(R, -(R.matrix() * c_r));
        let rect = rectify(&cl, &cr, &T_r_l).unwrap();
        let (ml, mr) = rectification_maps(&cl, &cr, &rect);
        for p in [
            Vector3::new(0.3, 0.2, 1.0),
            Vector3::new(-0.4, 0.1, 1.5),
            Vector3::new(0.0, 0.0, 3.0),
        ] {
            let (a, b) = rect.project_pair(&p).unwrap();
            assert!((a.y - b.y).abs() < 1e-9);
            assert!(((rect.R_rect_l * p).z - rect.depth_from_disparity(a.x - b.x)).abs() < 1e-9);
            let raw_l = cl.project(&p).unwrap();
            let raw_r = cr.project(&T_r_l.transform_point(&p)).unwrap();
            let [x, y] = ml.get(a.x.round() as u32, a.y.round() as u32);
            assert!((f64::from(x) - raw_l.x).abs() < 1.5 && (f64::from(y) - raw_l.y).abs() < 1.5);
            let [x, y] = mr.get(b.x.round() as u32, b.y.round() as u32);
            assert!((f64::from(x) - raw_r.x).abs() < 1.5 && (f64::from(y) - raw_r.y).abs() < 1.5);
        }
    }

    #[test]
    fn degenerate_pairs_are_typed() {
        let c = cam(180.0, 0.0);
        let same = Se3::identity();
        assert_eq!(
            rectify(&c, &c, &same).unwrap_err(),
            RectifyError::ZeroBaseline
        );
        let forward = Se3::new(So3::identity(), Vector3::new(0.0, 0.0, -1.0));
        assert!(matches!(
            rectify(&c, &c, &forward),
            Err(RectifyError::ForwardBaseline { .. })
        ));
    }
}
