//! `truth/stations.toml`: the true rover and camera poses of a simulated data set (or the
//! surveyed poses of a test field), for evaluation only — the pipelines never read it.
//!
//! Only the fields the evaluations use are read (`index`, `T_world_rover`, the true joint
//! angles and camera poses); other keys of the simulator's file are ignored.

use std::path::Path;

use roverloc_geom::lie::Se3;
use roverloc_geom::rover::PoseSpec;
use serde::Deserialize;

use crate::error::{DataError, parse_toml, read_text};

/// True poses of one Navcam pair.
#[derive(Debug, Clone, PartialEq)]
pub struct NavcamPairTruth {
    /// Pair index (matches [`crate::NavcamPair::index`]).
    pub index: usize,
    /// True mast joint angles, radians.
    pub joint_angles_rad: Vec<f64>,
    /// True `T_world_navcam_l`.
    pub T_world_navcam_l: Se3,
    /// True `T_world_navcam_r`.
    pub T_world_navcam_r: Se3,
}

/// True Hazcam poses.
#[derive(Debug, Clone, PartialEq)]
pub struct HazcamTruth {
    /// True `T_world_hazcam_l`.
    pub T_world_hazcam_l: Se3,
    /// True `T_world_hazcam_r`.
    pub T_world_hazcam_r: Se3,
}

/// True poses of one station.
#[derive(Debug, Clone, PartialEq)]
pub struct StationTruth {
    /// Station number.
    pub index: usize,
    /// True `T_world_rover`.
    pub T_world_rover: Se3,
    /// Navcam pairs.
    pub navcam_pairs: Vec<NavcamPairTruth>,
    /// Hazcam pair.
    pub hazcam: Option<HazcamTruth>,
}

impl StationTruth {
    /// True `T_rover_navcam_l` of pair `index`.
    pub fn T_rover_navcam_l(&self, index: usize) -> Option<Se3> {
        self.navcam_pairs
            .iter()
            .find(|p| p.index == index)
            .map(|p| self.T_world_rover.inverse() * p.T_world_navcam_l)
    }
}

#[derive(Deserialize)]
struct TruthFile {
    format_version: u32,
    #[serde(default)]
    station: Vec<TruthStationFile>,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct TruthStationFile {
    index: usize,
    T_world_rover: PoseSpec,
    #[serde(default)]
    navcam_pair: Vec<TruthPairFile>,
    hazcam_pair: Option<TruthHazcamFile>,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct TruthPairFile {
    index: usize,
    joint_angles_rad: Vec<f64>,
    T_world_navcam_l: PoseSpec,
    T_world_navcam_r: PoseSpec,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct TruthHazcamFile {
    T_world_hazcam_l: PoseSpec,
    T_world_hazcam_r: PoseSpec,
}

/// Reads a truth file (`truth/stations.toml`).
///
/// # Errors
/// [`DataError`] naming the file, line/column or field.
pub fn read_truth(path: &Path) -> Result<Vec<StationTruth>, DataError> {
    let text = read_text(path)?;
    truth_from_toml_str(&text, path)
}

/// Parses truth-file text; `path` names it in errors.
///
/// # Errors
/// As [`read_truth`].
pub fn truth_from_toml_str(text: &str, path: &Path) -> Result<Vec<StationTruth>, DataError> {
    let f: TruthFile = parse_toml(text, path)?;
    if f.format_version != 1 {
        return Err(DataError::field(
            path,
            "format_version",
            format!("version {} is not supported", f.format_version),
        ));
    }
    let pose = |p: &PoseSpec, field: String| {
        p.to_se3().ok_or_else(|| {
            DataError::field(path, field, "zero or non-finite quaternion or translation")
        })
    };
    let mut out = Vec::with_capacity(f.station.len());
    for (k, s) in f.station.iter().enumerate() {
        let mut pairs = Vec::with_capacity(s.navcam_pair.len());
        for (j, p) in s.navcam_pair.iter().enumerate() {
            pairs.push(NavcamPairTruth {
                index: p.index,
                joint_angles_rad: p.joint_angles_rad.clone(),
                T_world_navcam_l: pose(
                    &p.T_world_navcam_l,
                    format!("station[{k}].navcam_pair[{j}].T_world_navcam_l"),
                )?,
                T_world_navcam_r: pose(
                    &p.T_world_navcam_r,
                    format!("station[{k}].navcam_pair[{j}].T_world_navcam_r"),
                )?,
            });
        }
        let hazcam = match &s.hazcam_pair {
            Some(h) => Some(HazcamTruth {
                T_world_hazcam_l: pose(
                    &h.T_world_hazcam_l,
                    format!("station[{k}].hazcam_pair.T_world_hazcam_l"),
                )?,
                T_world_hazcam_r: pose(
                    &h.T_world_hazcam_r,
                    format!("station[{k}].hazcam_pair.T_world_hazcam_r"),
                )?,
            }),
            None => None,
        };
        out.push(StationTruth {
            index: s.index,
            T_world_rover: pose(&s.T_world_rover, format!("station[{k}].T_world_rover"))?,
            navcam_pairs: pairs,
            hazcam,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const TRUTH: &str = r#"format_version = 1
[[station]]
index = 0
time_s = 0.0
[station.T_world_rover]
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]
translation = [1.0, 0.0, 0.0]
[[station.navcam_pair]]
index = 0
joint_angles_rad = [0.0, 0.1, -0.5]
[station.navcam_pair.T_world_navcam_l]
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]
translation = [1.5, 0.0, -1.4]
[station.navcam_pair.T_world_navcam_r]
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]
translation = [1.5, 0.27, -1.4]
"#;

    #[test]
    fn reads_truth_and_names_bad_fields() {
        let t = truth_from_toml_str(TRUTH, Path::new("truth/stations.toml")).unwrap();
        assert_eq!(t.len(), 1);
        let T = t[0].T_rover_navcam_l(0).unwrap();
        assert!((T.translation - nalgebra::Vector3::new(0.5, 0.0, -1.4)).norm() < 1e-12);
        assert!(t[0].T_rover_navcam_l(1).is_none());
        let bad = TRUTH.replace(
            "rotation_wxyz = [1.0, 0.0, 0.0, 0.0]\ntranslation = [1.5, 0.27",
            "rotation_wxyz = [0.0, 0.0, 0.0, 0.0]\ntranslation = [1.5, 0.27",
        );
        let e = truth_from_toml_str(&bad, Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("station[0].navcam_pair[0].T_world_navcam_r"),
            "{e}"
        );
    }
}
