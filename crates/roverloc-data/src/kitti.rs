//! KITTI odometry sequences: the rectified stereo rig from `calib.txt`, the frame list, the
//! frame times and the ground-truth poses.
//!
//! Layout (KITTI odometry devkit): `image_0/NNNNNN.png` (left grey camera), `image_1/`
//! (right), `calib.txt` with one `P0: …` / `P1: …` row of 12 numbers each (the `NAME:` prefix
//! may be missing, as in the shared excerpts), `times.txt` (seconds, one per frame,
//! optional), `poses.txt` (one row-major 3 × 4 `T_world_cam0` per frame, optional; the
//! devkit keeps it apart as `poses/NN.txt`).
//!
//! Conventions: `P_i = K [I | t_i]` with `t_1 = (−f b, 0, 0)` for the right camera, so the
//! baseline is `b = −(P1[0,3] − P0[0,3]) / f`. Errors name the file and line.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix3x4};

use crate::DataError;

/// A KITTI odometry sequence folder.
#[derive(Debug, Clone, PartialEq)]
pub struct KittiSequence {
    /// The folder.
    pub dir: PathBuf,
    /// Left camera matrix (pixels).
    pub K: Matrix3<f64>,
    /// Stereo baseline (metres).
    pub baseline_m: f64,
    /// Frame numbers present in `image_0/`, ascending.
    pub frames: Vec<usize>,
    /// Frame times (seconds) from `times.txt`, one per frame number; empty when absent.
    pub times: Vec<f64>,
}

/// The 12 numbers of a calib / poses row (an optional `NAME:` first).
fn parse_row_3x4(line: &str, path: &Path, line_no: usize) -> Result<Matrix3x4<f64>, DataError> {
    let what = format!("line {line_no}");
    let mut v = Vec::with_capacity(12);
    for t in line.split_whitespace().filter(|t| !t.ends_with(':')) {
        match t.parse::<f64>() {
            Ok(x) if x.is_finite() => v.push(x),
            _ => {
                return Err(DataError::field(
                    path,
                    what,
                    format!("`{t}` is not a finite number"),
                ));
            }
        }
    }
    if v.len() != 12 {
        return Err(DataError::field(
            path,
            what,
            format!("expected 12 numbers, got {}", v.len()),
        ));
    }
    Ok(Matrix3x4::from_row_slice(&v))
}

fn read(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl KittiSequence {
    /// Opens a sequence folder (module doc).
    ///
    /// # Errors
    /// [`DataError::Io`] for a missing `calib.txt` or `image_0/`, [`DataError::Field`] for a
    /// malformed row (file and line), a non-positive focal length or baseline, fewer than
    /// one frame, or a `times.txt` with fewer entries than frames.
    pub fn open(dir: &Path) -> Result<Self, DataError> {
        let calib = dir.join("calib.txt");
        let text = read(&calib)?;
        let rows: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| (i + 1, l))
            .collect();
        if rows.len() < 2 {
            return Err(DataError::field(
                &calib,
                "P0, P1",
                "expected the rows of the left and right cameras",
            ));
        }
        let p0 = parse_row_3x4(rows[0].1, &calib, rows[0].0)?;
        let p1 = parse_row_3x4(rows[1].1, &calib, rows[1].0)?;
        let K = p0.fixed_view::<3, 3>(0, 0).into_owned();
        let f = K[(0, 0)];
        let baseline_m = -(p1[(0, 3)] - p0[(0, 3)]) / f;
        if !(f > 0.0 && K[(1, 1)] > 0.0 && baseline_m > 0.0) {
            return Err(DataError::field(
                &calib,
                "P0, P1",
                format!("focal length {f} and baseline {baseline_m} must be positive"),
            ));
        }
        let left = dir.join("image_0");
        let mut frames: Vec<usize> = std::fs::read_dir(&left)
            .map_err(|source| DataError::Io {
                path: left.clone(),
                source,
            })?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.strip_suffix(".png")?.parse::<usize>().ok()
            })
            .collect();
        frames.sort_unstable();
        if frames.is_empty() {
            return Err(DataError::field(&left, "frames", "no NNNNNN.png images"));
        }
        let times_path = dir.join("times.txt");
        let times = if times_path.exists() {
            let t = read(&times_path)?;
            let mut out = Vec::new();
            for (i, l) in t.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let v = l.trim().parse::<f64>().ok().filter(|v| v.is_finite());
                out.push(v.ok_or_else(|| {
                    DataError::field(&times_path, format!("line {}", i + 1), "not a number")
                })?);
            }
            let needed = frames.last().map_or(0, |&k| k + 1);
            if out.len() < needed {
                return Err(DataError::field(
                    &times_path,
                    "times",
                    format!("{} entries for frames up to {}", out.len(), needed - 1),
                ));
            }
            out
        } else {
            vec![]
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            K,
            baseline_m,
            frames,
            times,
        })
    }

    /// The left (`camera` 0) or right (1) image of frame `k`.
    pub fn image_path(&self, camera: u32, k: usize) -> PathBuf {
        self.dir
            .join(format!("image_{camera}"))
            .join(format!("{k:06}.png"))
    }

    /// The time of frame `k`: `times.txt`, else `0.1 k` s (KITTI's 10 Hz).
    pub fn time(&self, k: usize) -> f64 {
        self.times.get(k).copied().unwrap_or(0.1 * k as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("roverloc-kitti-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("image_0")).unwrap();
        d
    }

    const CALIB: &str =
        "P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP1: 700 0 600 -378 0 700 180 0 0 0 1 0\n";

    #[test]
    fn reads_the_rig_frames_and_times() {
        let d = scratch("ok");
        std::fs::write(d.join("calib.txt"), CALIB).unwrap();
        for k in [2usize, 0, 1] {
            std::fs::write(d.join("image_0").join(format!("{k:06}.png")), b"").unwrap();
        }
        std::fs::write(d.join("times.txt"), "0.0\n0.1\n0.2\n").unwrap();
        let s = KittiSequence::open(&d).unwrap();
        assert_eq!(s.frames, vec![0, 1, 2]);
        assert!((s.baseline_m - 0.54).abs() < 1e-12);
        assert_eq!(s.K[(0, 2)], 600.0);
        assert_eq!(s.time(2), 0.2);
        assert!(s.image_path(1, 7).ends_with("image_1/000007.png"));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_files_name_file_and_line() {
        let d = scratch("bad");
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("calib.txt"), "{e}");
        std::fs::write(d.join("calib.txt"), "P0: 700 0 600\n\nP1: 1 2 x 4\n").unwrap();
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("calib.txt") && e.contains("line 1"), "{e}");
        std::fs::write(
            d.join("calib.txt"),
            "P0: 700 0 600 0 0 700 180 0 0 0 1 0\n\nP1: 1 2 x 4\n",
        )
        .unwrap();
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("`x`"), "{e}");
        // A right camera on the wrong side: negative baseline.
        std::fs::write(d.join("calib.txt"), CALIB.replace("-378", "378")).unwrap();
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("baseline"), "{e}");
        std::fs::write(d.join("calib.txt"), CALIB).unwrap();
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("no NNNNNN.png"), "{e}");
        std::fs::write(d.join("image_0/000000.png"), b"").unwrap();
        std::fs::write(d.join("image_0/000001.png"), b"").unwrap();
        std::fs::write(d.join("times.txt"), "0.0\n").unwrap();
        let e = KittiSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("times.txt") && e.contains("1 entries"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
