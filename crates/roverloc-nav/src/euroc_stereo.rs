//! A EuRoC sequence as a rectified stereo source for [`crate::vo`]: the raw, distorted
//! `cam0`/`cam1` images are remapped once per frame to the common pinhole of a Fusiello
//! rectification ([`roverloc_image::rectify`]), so the VO sees what it sees on KITTI: a
//! rectified pair with `K` and a baseline.
//!
//! Frames: the VO's poses are of the rectified left camera `rect`; `T_cam0_rect` (a pure
//! rotation, `R_rect_l⁻¹`) and the calibration's `T_body_cam0` give the body (IMU) poses that
//! EuRoC's ground truth is expressed in: `T_world_body(k) = T_body_rect · T_rect0_rectk ·
//! T_body_rect⁻¹` with the first body pose as the world.
//!
//! Failure modes: a pair that cannot be rectified (zero or forward baseline) and unreadable
//! or wrongly sized images are errors naming the file.

use std::path::Path;

use roverloc_data::euroc::EurocSequence;
use roverloc_geom::lie::{Se3, So3};
use roverloc_image::GrayF32;
use roverloc_image::io::read_gray;
use roverloc_image::rectify::{Rectification, rectification_maps, rectify};
use roverloc_image::remap::{Interpolation, RemapTable, remap};

use crate::NavError;
use crate::vo::StereoRig;

/// The rectified view of a EuRoC sequence.
#[derive(Debug, Clone)]
pub struct EurocStereo {
    /// The sequence.
    pub sequence: EurocSequence,
    /// The rectification of cam0/cam1.
    pub rectification: Rectification,
    maps: (RemapTable, RemapTable),
}

fn image_error(path: &Path, what: impl Into<String>) -> NavError {
    NavError::Image {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

impl EurocStereo {
    /// Rectifies the pair of `sequence`.
    ///
    /// # Errors
    /// The pair cannot be rectified ([`roverloc_image::rectify::RectifyError`]).
    pub fn new(sequence: EurocSequence) -> Result<Self, NavError> {
        let (c0, c1) = (&sequence.cam0.camera, &sequence.cam1.camera);
        let rectification = rectify(c0, c1, &sequence.T_cam1_cam0()).map_err(|e| {
            image_error(
                &sequence.root.join("cam1/sensor.yaml"),
                format!("stereo rectification: {e}"),
            )
        })?;
        let maps = rectification_maps(c0, c1, &rectification);
        Ok(Self {
            sequence,
            rectification,
            maps,
        })
    }

    /// The rectified rig the VO runs on.
    pub fn rig(&self) -> StereoRig {
        StereoRig {
            K: self.rectification.camera.k_matrix(),
            baseline_m: self.rectification.baseline,
        }
    }

    /// `T_body_rect`: the rectified left camera in the body (IMU) frame.
    pub fn T_body_rect(&self) -> Se3 {
        let R_cam0_rect = So3::from_matrix(&self.rectification.R_rect_l.transpose())
            .expect("a rectification rotation is a rotation");
        self.sequence.cam0.T_body_cam * Se3::new(R_cam0_rect, nalgebra::Vector3::zeros())
    }

    /// The rectified `(left, right)` images of frame `k` (bilinear; black outside the raw
    /// images).
    ///
    /// # Errors
    /// An unreadable image, or one whose size is not its camera's.
    pub fn frame(&self, k: usize) -> Result<(GrayF32, GrayF32), NavError> {
        let (p0, p1) = self.sequence.image_paths(k);
        let load = |p: &Path, cam: &roverloc_geom::camera::Pinhole| -> Result<GrayF32, NavError> {
            let (img, _) = read_gray(p).map_err(|e| image_error(p, e.to_string()))?;
            let params = cam.params();
            if (img.width(), img.height()) != (params.width, params.height) {
                return Err(image_error(
                    p,
                    format!(
                        "{} × {} pixels, the calibration says {} × {}",
                        img.width(),
                        img.height(),
                        params.width,
                        params.height
                    ),
                ));
            }
            Ok(img)
        };
        let (a, b) = (
            load(&p0, &self.sequence.cam0.camera)?,
            load(&p1, &self.sequence.cam1.camera)?,
        );
        Ok((
            remap(&a, &self.maps.0, Interpolation::Bilinear, 0.0),
            remap(&b, &self.maps.1, Interpolation::Bilinear, 0.0),
        ))
    }

    /// `T_world_body` of every frame from the VO's `T_world_rect` poses (world = first rect
    /// frame), re-expressed with the first body pose as the world.
    pub fn body_poses(&self, T_world_rect: &[Se3]) -> Vec<Se3> {
        let t = self.T_body_rect();
        let ti = t.inverse();
        T_world_rect.iter().map(|p| t * *p * ti).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_image::corners::{CornerOptions, detect_corners};
    use roverloc_image::klt::{KltOptions, track};
    use roverloc_image::pyramid::Pyramid;
    use std::path::PathBuf;

    /// The shared 10-frame excerpt: after rectification, corners tracked from the left into
    /// the right image stay on their row (the raw images are 13 px apart).
    #[test]
    fn the_euroc_pair_rectifies_onto_rows() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/vo/euroc_v1_01_easy_10f");
        if !dir.is_dir() {
            println!("SKIP: {} not found", dir.display());
            return;
        }
        let s = EurocStereo::new(EurocSequence::open(&dir).unwrap()).unwrap();
        let rig = s.rig();
        assert!((rig.baseline_m - 0.110).abs() < 0.002, "{}", rig.baseline_m);
        let (l, r) = s.frame(0).unwrap();
        let corners = detect_corners(
            &l,
            &CornerOptions {
                max_corners: 300,
                ..CornerOptions::default()
            },
        )
        .unwrap();
        assert!(corners.len() > 100, "{}", corners.len());
        let row_error = |l: &GrayF32, r: &GrayF32| {
            let (pl, pr) = (Pyramid::new(l, 4, 8), Pyramid::new(r, 4, 8));
            let pts: Vec<[f64; 2]> = corners.iter().map(|c| [c.x, c.y]).collect();
            let tracked = track(&pl, &pr, &pts, &KltOptions::default()).unwrap();
            let mut dy: Vec<f64> = pts
                .iter()
                .zip(&tracked)
                .filter(|(_, t)| t.is_tracked())
                .map(|(p, t)| (t.point[1] - p[1]).abs())
                .collect();
            assert!(dy.len() > 80, "{} tracked", dy.len());
            dy.sort_by(f64::total_cmp);
            (dy[dy.len() / 2], dy[dy.len() * 9 / 10])
        };
        let (median, p90) = row_error(&l, &r);
        let (p0, p1) = s.sequence.image_paths(0);
        let (raw_l, raw_r) = (read_gray(&p0).unwrap().0, read_gray(&p1).unwrap().0);
        let (raw_median, raw_p90) = row_error(&raw_l, &raw_r);
        println!(
            "|Δy| rectified: median {median:.3}, p90 {p90:.3} px; raw: {raw_median:.3}, {raw_p90:.3} px"
        );
        // Measured 0.21 px (p90 1.4 px: KLT mistracks on repetitive texture, no
        // forward–backward check here); the raw pair is 12.8 px apart in rows.
        assert!(median < 0.3, "median |Δy| {median} px, p90 {p90}");
        assert!(
            raw_median > 10.0 * median,
            "raw {raw_median} (p90 {raw_p90}) vs rectified {median} px"
        );
        // T_body_rect is cam0 rotated: same centre.
        assert!(
            (s.T_body_rect().translation - s.sequence.cam0.T_body_cam.translation).norm() < 1e-12
        );
    }
}
