//! The roverloc camera models (`roverloc_geom::camera::Camera`: pinhole + Brown–Conrady,
//! fisheye, CAHV*) as a bundle-adjustment projection ([`roverloc_ba::CameraModel`]) with fixed
//! (calibrated) intrinsics.
//!
//! Method: `project` is the model's own projection; `J_pixel_p_cam` its analytic Jacobian;
//! there are no free intrinsic parameters (`num_params() = 0`, the intrinsics block is
//! constant). Failure mode: a point the model cannot project (behind the camera, outside the
//! valid domain) gets a far-away pixel with a zero Jacobian, so its residual is large and an
//! LM step that moves a point there is rejected; the engine never sees a non-finite value.

use nalgebra::{Matrix2x3, Vector2, Vector3};
use roverloc_geom::camera::{Camera, CameraModel as _};

/// Pixel returned for points the model cannot project (see the module doc).
pub const UNPROJECTABLE_PX: f64 = 1e6;

/// A calibrated camera for [`roverloc_ba`].
#[derive(Debug, Clone, PartialEq)]
pub struct FixedCamera(pub Camera);

impl roverloc_ba::CameraModel for FixedCamera {
    fn num_params(&self) -> usize {
        0
    }

    fn project(
        &self,
        _params: &[f64],
        p_cam: &Vector3<f64>,
        jac: Option<(&mut Matrix2x3<f64>, &mut [f64])>,
    ) -> Vector2<f64> {
        match jac {
            Some((j, _)) => match self.0.project_with_jacobian(p_cam) {
                Some((px, J)) => {
                    *j = J;
                    px
                }
                None => {
                    *j = Matrix2x3::zeros();
                    Vector2::new(UNPROJECTABLE_PX, UNPROJECTABLE_PX)
                }
            },
            None => self
                .0
                .project(p_cam)
                .unwrap_or(Vector2::new(UNPROJECTABLE_PX, UNPROJECTABLE_PX)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_ba::CameraModel;
    use roverloc_geom::rover::RoverModel;

    #[test]
    fn jacobian_matches_central_differences_for_pinhole_and_fisheye() {
        let rig = RoverModel::yutu2_like();
        for cam in [rig.cameras.navcam_l, rig.cameras.hazcam_l] {
            let m = FixedCamera(cam);
            let p = Vector3::new(0.4, -0.3, 2.5);
            let mut J = Matrix2x3::zeros();
            let px = m.project(&[], &p, Some((&mut J, &mut [])));
            assert_eq!(px, m.project(&[], &p, None));
            let h = 1e-6;
            for k in 0..3 {
                let mut a = p;
                let mut b = p;
                a[k] += h;
                b[k] -= h;
                let d = (m.project(&[], &a, None) - m.project(&[], &b, None)) / (2.0 * h);
                assert!((d - J.column(k)).norm() < 1e-4 * (1.0 + d.norm()));
            }
            // Behind the camera: far pixel, zero Jacobian, finite.
            let q = m.project(&[], &Vector3::new(0.0, 0.0, -1.0), Some((&mut J, &mut [])));
            assert!(q.x >= UNPROJECTABLE_PX && J.iter().all(|v| *v == 0.0));
        }
    }
}
