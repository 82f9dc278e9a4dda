//! Disparity map → 3-D points in the rectified left camera frame, each with its covariance.
//!
//! # Problem
//!
//! A dense disparity map of a rectified pair (from [`crate::sgm`]) with a standard deviation
//! per pixel; the rectified pinhole (focal `f`, principal point `(c_x, c_y)`) and baseline
//! `B`. Wanted: the point of every measured pixel and its 3 × 3 covariance, for DEM gridding
//! and for weighting points by their precision.
//!
//! # Method
//!
//! The normal-case intersection `z = B f / d` and its exact first-order covariance from
//! `roverloc_geom::triangulation::stereo_precision` (seed 002 eq. 1–2, corrected there): the
//! disparity's σ is split evenly between the left and right columns
//! (`σ_u,l = σ_u,r = σ_d / √2`), the row gets `sigma_row_px` (rectification error), focal
//! length and baseline are taken as exact.
//!
//! # Conventions and failure modes
//!
//! Points in the rectified **left** camera frame (OpenCV axes: x right, y down, z forward),
//! metres if `B` is. Only [`PixelStatus::Valid`] pixels with finite σ and `d ≥ min_disparity`
//! become points: filled pixels are guesses without a precision and are left out. An invalid
//! rig or σ is a [`TriangulationError`].

use nalgebra::{Matrix3, Vector3};
use roverloc_geom::triangulation::TriangulationError;
use roverloc_geom::triangulation::stereo_precision::{
    NormalCaseStereo, StereoMeasurement, StereoPixelNoise,
};

use crate::sgm::{DisparityMap, PixelStatus};

/// One point of a disparity map.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityPoint {
    /// Left pixel `(column, row)`.
    pub pixel: [u32; 2],
    /// Disparity, pixels.
    pub disparity_px: f64,
    /// The point in the rectified left camera frame.
    pub p_cam: Vector3<f64>,
    /// Its covariance (units of `p_cam`, squared).
    pub cov_cam: Matrix3<f64>,
}

/// The points of the measured pixels of `map` (module docs).
///
/// # Errors
/// An invalid rig (non-positive baseline or focal length), a negative or non-finite
/// `sigma_row_px`.
pub fn disparity_points(
    map: &DisparityMap,
    rig: &NormalCaseStereo,
    principal_point: [f64; 2],
    sigma_row_px: f64,
    min_disparity: f64,
) -> Result<Vec<DisparityPoint>, TriangulationError> {
    NormalCaseStereo::new(rig.baseline_m, rig.focal_px)?;
    if !(sigma_row_px >= 0.0 && sigma_row_px.is_finite()) {
        return Err(TriangulationError::InvalidParameter {
            name: "sigma_row_px",
            value: sigma_row_px,
        });
    }
    let (w, _) = map.disparity.size();
    let mut out = Vec::new();
    let status = map.status.data();
    for (i, (&d, &s)) in map
        .disparity
        .data()
        .iter()
        .zip(map.sigma.data())
        .enumerate()
    {
        let d = f64::from(d);
        if status[i] != PixelStatus::Valid
            || !s.is_finite()
            || d.is_nan()
            || d < min_disparity
            || d <= 0.0
        {
            continue;
        }
        let (u, v) = ((i % w as usize) as u32, (i / w as usize) as u32);
        let m = StereoMeasurement {
            x_px: f64::from(u) - principal_point[0],
            y_px: f64::from(v) - principal_point[1],
            disparity_px: d,
        };
        let su = f64::from(s) / std::f64::consts::SQRT_2;
        let noise = StereoPixelNoise {
            sigma_u_left_px: su,
            sigma_u_right_px: su,
            sigma_v_left_px: sigma_row_px,
            sigma_v_right_px: sigma_row_px,
            sigma_focal_px: 0.0,
            sigma_baseline_m: 0.0,
        };
        out.push(DisparityPoint {
            pixel: [u, v],
            disparity_px: d,
            p_cam: rig.point_cam(&m)?,
            cov_cam: rig.covariance(&m, &noise)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;

    #[test]
    fn points_and_covariances_follow_the_normal_case() {
        // 3 × 2 map: two valid pixels, one filled, one hole, one ambiguous, one too small.
        let disp = Image::from_vec(3, 2, vec![20.0, 10.0, 5.0, f32::NAN, 8.0, 0.5]).unwrap();
        let sigma =
            Image::from_vec(3, 2, vec![0.2, 0.4, f32::INFINITY, f32::INFINITY, 0.3, 0.2]).unwrap();
        let v = PixelStatus::Valid;
        let status = Image::from_vec(
            3,
            2,
            vec![
                v,
                v,
                PixelStatus::Filled,
                PixelStatus::Occluded,
                PixelStatus::Ambiguous,
                v,
            ],
        )
        .unwrap();
        let map = DisparityMap {
            disparity: disp,
            sigma,
            confidence: Image::filled(3, 2, 0.5).unwrap(),
            status,
            searched_fraction: 1.0,
            timing: Default::default(),
        };
        let rig = NormalCaseStereo::new(0.4, 800.0).unwrap();
        let pts = disparity_points(&map, &rig, [1.0, 0.5], 0.1, 1.0).unwrap();
        assert_eq!(pts.len(), 2);
        let p = &pts[0];
        assert_eq!(p.pixel, [0, 0]);
        // z = B f / d = 0.4 · 800 / 20 = 16 m, x = z (u − cx)/f, y = z (v − cy)/f.
        assert!((p.p_cam - Vector3::new(-0.02, -0.01, 16.0)).norm() < 1e-12);
        // Depth σ ≈ z² σ_d / (B f) = 256 · 0.2 / 320 = 0.16 m.
        let sz = p.cov_cam[(2, 2)].sqrt();
        assert!((sz - 0.16).abs() < 1e-3, "{sz}");
        // Half the disparity σ, four times the depth variance ratio: (z₂/z₁)² σ₂/σ₁ = 8 × σ.
        let sz2 = pts[1].cov_cam[(2, 2)].sqrt();
        assert!((sz2 / sz - 8.0).abs() < 0.01, "{}", sz2 / sz);
        assert!(
            pts.iter()
                .all(|p| p.cov_cam.symmetric_eigenvalues().min() >= 0.0)
        );
        assert!(disparity_points(&map, &rig, [0.0, 0.0], -1.0, 1.0).is_err());
    }
}
