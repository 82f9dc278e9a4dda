//! `stations/NNN/station.toml`: what the rover reports at one station — IMU attitude,
//! dead-reckoned position, the telemetered pose, the mast joint angles of every Navcam pair and
//! the image file names (format: `crates/roverloc-sim/FORMAT.md`, `docs/FORMATS.md`).
//!
//! Checks (each failure a [`DataError::Field`] naming the file and the dotted field): the
//! format version, finite numbers, a valid quaternion, joint angles within ±π, unique pair
//! indices, non-empty image names, and — with [`Station::check_images`] — that every listed
//! image exists. Joint names are compared with a rig by [`Station::check_against_rig`].

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use roverloc_geom::lie::Se3;
use roverloc_geom::rover::{PoseSpec, RoverModel};
use serde::Deserialize;

use crate::error::{DataError, parse_toml, read_text};

/// The telemetry of a station.
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    /// IMU / sun-sensor attitude `(yaw, pitch, roll)`, radians (`R = Rz·Ry·Rx`).
    pub imu_ypr_rad: [f64; 3],
    /// Dead-reckoned position of the rover origin, world frame, metres.
    pub odometry_position_m: Vector3<f64>,
    /// Wheel odometer distance since the previous station, metres.
    pub odometer_distance_m: f64,
    /// The telemetered pose `T_world_rover`.
    pub T_world_rover: Se3,
}

/// One Navcam stereo pair of a station.
#[derive(Debug, Clone, PartialEq)]
pub struct NavcamPair {
    /// Pair index within the station.
    pub index: usize,
    /// Left image (path joined to the station folder).
    pub left: PathBuf,
    /// Right image.
    pub right: PathBuf,
    /// Mast joint names, in the order of `joint_angles_rad`.
    pub joint_names: Vec<String>,
    /// Mast joint angles from telemetry, radians.
    pub joint_angles_rad: Vec<f64>,
}

/// The Hazcam stereo pair (body-fixed cameras).
#[derive(Debug, Clone, PartialEq)]
pub struct HazcamPair {
    /// Left image (path joined to the station folder).
    pub left: PathBuf,
    /// Right image.
    pub right: PathBuf,
}

/// A station: telemetry and image lists.
#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    /// The station folder.
    pub dir: PathBuf,
    /// The `station.toml` file.
    pub file: PathBuf,
    /// Station number.
    pub index: usize,
    /// Arrival time, seconds.
    pub time_s: f64,
    /// Telemetry.
    pub telemetry: Telemetry,
    /// Navcam pairs, in file order.
    pub navcam_pairs: Vec<NavcamPair>,
    /// The Hazcam pair, if taken.
    pub hazcam_pair: Option<HazcamPair>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StationFile {
    format_version: u32,
    station: usize,
    time_s: f64,
    telemetry: TelemetryFile,
    #[serde(default)]
    navcam_pair: Vec<NavcamPairFile>,
    hazcam_pair: Option<HazcamPairFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
struct TelemetryFile {
    imu_yaw_rad: f64,
    imu_pitch_rad: f64,
    imu_roll_rad: f64,
    odometry_position_m: [f64; 3],
    odometer_distance_m: f64,
    T_world_rover: PoseSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NavcamPairFile {
    index: usize,
    left: String,
    right: String,
    joint_names: Vec<String>,
    joint_angles_rad: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HazcamPairFile {
    left: String,
    right: String,
}

/// The station-file format version read here.
pub const FORMAT_VERSION: u32 = 1;

impl Station {
    /// Reads `dir/station.toml` (module doc for the checks; images are not opened).
    ///
    /// # Errors
    /// [`DataError`] naming the file, line/column or field.
    pub fn read(dir: &Path) -> Result<Self, DataError> {
        let file = dir.join("station.toml");
        let text = read_text(&file)?;
        Self::from_toml_str(&text, dir, &file)
    }

    /// Parses station-file text; `dir` is the folder image names are relative to and `file`
    /// the name used in errors.
    ///
    /// # Errors
    /// As [`Self::read`].
    pub fn from_toml_str(text: &str, dir: &Path, file: &Path) -> Result<Self, DataError> {
        let f: StationFile = parse_toml(text, file)?;
        let bad = |field: &str, what: &str| DataError::field(file, field, what);
        if f.format_version != FORMAT_VERSION {
            return Err(bad(
                "format_version",
                &format!(
                    "version {} is not supported (this reader knows {FORMAT_VERSION})",
                    f.format_version
                ),
            ));
        }
        if !f.time_s.is_finite() {
            return Err(bad("time_s", "not a finite number"));
        }
        let t = &f.telemetry;
        for (name, v) in [
            ("telemetry.imu_yaw_rad", t.imu_yaw_rad),
            ("telemetry.imu_pitch_rad", t.imu_pitch_rad),
            ("telemetry.imu_roll_rad", t.imu_roll_rad),
            ("telemetry.odometer_distance_m", t.odometer_distance_m),
        ] {
            if !v.is_finite() {
                return Err(bad(name, "not a finite number"));
            }
        }
        if t.imu_pitch_rad.abs() > std::f64::consts::FRAC_PI_2
            || t.imu_roll_rad.abs() > std::f64::consts::FRAC_PI_2
        {
            return Err(bad(
                "telemetry.imu_pitch_rad",
                "pitch and roll must lie within ±π/2 (telemetry out of range)",
            ));
        }
        if t.odometer_distance_m < 0.0 {
            return Err(bad("telemetry.odometer_distance_m", "negative distance"));
        }
        if !t.odometry_position_m.iter().all(|v| v.is_finite()) {
            return Err(bad("telemetry.odometry_position_m", "not finite"));
        }
        let T_world_rover = t.T_world_rover.to_se3().ok_or_else(|| {
            bad(
                "telemetry.T_world_rover",
                "zero or non-finite quaternion or translation",
            )
        })?;
        let mut navcam_pairs = Vec::with_capacity(f.navcam_pair.len());
        for (k, p) in f.navcam_pair.into_iter().enumerate() {
            let field = |s: &str| format!("navcam_pair[{k}].{s}");
            if navcam_pairs.iter().any(|q: &NavcamPair| q.index == p.index) {
                return Err(bad(&field("index"), "duplicate pair index"));
            }
            if p.left.trim().is_empty() {
                return Err(bad(&field("left"), "empty image name"));
            }
            if p.right.trim().is_empty() {
                return Err(bad(&field("right"), "empty image name"));
            }
            if p.joint_names.len() != p.joint_angles_rad.len() {
                return Err(bad(
                    &field("joint_angles_rad"),
                    &format!(
                        "{} angles for {} joint names",
                        p.joint_angles_rad.len(),
                        p.joint_names.len()
                    ),
                ));
            }
            if let Some(j) = p
                .joint_angles_rad
                .iter()
                .position(|a| !(a.is_finite() && a.abs() <= std::f64::consts::PI))
            {
                return Err(bad(
                    &field("joint_angles_rad"),
                    &format!(
                        "angle {j} ({}) is not finite or outside ±π (telemetry out of range)",
                        p.joint_angles_rad[j]
                    ),
                ));
            }
            navcam_pairs.push(NavcamPair {
                index: p.index,
                left: dir.join(p.left),
                right: dir.join(p.right),
                joint_names: p.joint_names,
                joint_angles_rad: p.joint_angles_rad,
            });
        }
        let hazcam_pair = match f.hazcam_pair {
            Some(h) => {
                if h.left.trim().is_empty() || h.right.trim().is_empty() {
                    return Err(bad("hazcam_pair", "empty image name"));
                }
                Some(HazcamPair {
                    left: dir.join(h.left),
                    right: dir.join(h.right),
                })
            }
            None => None,
        };
        Ok(Station {
            dir: dir.to_path_buf(),
            file: file.to_path_buf(),
            index: f.station,
            time_s: f.time_s,
            telemetry: Telemetry {
                imu_ypr_rad: [t.imu_yaw_rad, t.imu_pitch_rad, t.imu_roll_rad],
                odometry_position_m: Vector3::from(t.odometry_position_m),
                odometer_distance_m: t.odometer_distance_m,
                T_world_rover,
            },
            navcam_pairs,
            hazcam_pair,
        })
    }

    /// Checks that the joint names of every pair are the rig's mast joints, in order.
    ///
    /// # Errors
    /// [`DataError::Field`] naming the pair.
    pub fn check_against_rig(&self, rig: &RoverModel) -> Result<(), DataError> {
        let names = rig.mast.joint_names();
        for (k, p) in self.navcam_pairs.iter().enumerate() {
            if p.joint_names
                .iter()
                .map(String::as_str)
                .ne(names.iter().copied())
            {
                return Err(DataError::field(
                    &self.file,
                    format!("navcam_pair[{k}].joint_names"),
                    format!(
                        "{:?} differ from the rig's mast joints {:?}",
                        p.joint_names, names
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks that every listed image file exists.
    ///
    /// # Errors
    /// [`DataError::Field`] naming the entry and the missing path.
    pub fn check_images(&self) -> Result<(), DataError> {
        for (k, p) in self.navcam_pairs.iter().enumerate() {
            for (side, path) in [("left", &p.left), ("right", &p.right)] {
                if !path.is_file() {
                    return Err(DataError::field(
                        &self.file,
                        format!("navcam_pair[{k}].{side}"),
                        format!("image {} does not exist", path.display()),
                    ));
                }
            }
        }
        if let Some(h) = &self.hazcam_pair {
            for (side, path) in [("left", &h.left), ("right", &h.right)] {
                if !path.is_file() {
                    return Err(DataError::field(
                        &self.file,
                        format!("hazcam_pair.{side}"),
                        format!("image {} does not exist", path.display()),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const STATION: &str = r#"# a station
format_version = 1
station = 3
time_s = 12.5

[telemetry]
imu_yaw_rad = 0.1
imu_pitch_rad = 0.02
imu_roll_rad = -0.01
odometry_position_m = [1.0, 2.0, -0.4]
odometer_distance_m = 4.1

[telemetry.T_world_rover]
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]
translation = [1.0, 2.0, -0.4]

[[navcam_pair]]
index = 0
left = "navcam_l_00.png"
right = "navcam_r_00.png"
joint_names = ["expand", "yaw", "pitch"]
joint_angles_rad = [0.0, -0.35, -0.52]

[[navcam_pair]]
index = 1
left = "navcam_l_01.png"
right = "navcam_r_01.png"
joint_names = ["expand", "yaw", "pitch"]
joint_angles_rad = [0.0, 0.0, -0.52]

[hazcam_pair]
left = "hazcam_l.png"
right = "hazcam_r.png"
"#;

    fn parse(text: &str) -> Result<Station, DataError> {
        Station::from_toml_str(text, Path::new("st"), Path::new("st/station.toml"))
    }

    #[test]
    fn reads_a_station() {
        let s = parse(STATION).unwrap();
        assert_eq!(s.index, 3);
        assert_eq!(s.navcam_pairs.len(), 2);
        assert_eq!(s.navcam_pairs[1].left, Path::new("st/navcam_l_01.png"));
        assert_eq!(s.navcam_pairs[0].joint_angles_rad, vec![0.0, -0.35, -0.52]);
        assert!(s.hazcam_pair.is_some());
        assert_eq!(s.telemetry.T_world_rover.translation.y, 2.0);
        s.check_against_rig(&RoverModel::yutu2_like()).unwrap();
        // The images are not there.
        let e = s.check_images().unwrap_err().to_string();
        assert!(e.contains("navcam_pair[0].left"), "{e}");
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let e = parse(&STATION.replace("time_s = 12.5", "time_s = \"x\""))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("st/station.toml: line 4"), "{e}");
        let e = parse(&STATION.replace("[0.0, 0.0, -0.52]", "[0.0, 4.0, -0.52]"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("navcam_pair[1].joint_angles_rad") && e.contains("out of range"),
            "{e}"
        );
        let e = parse(&STATION.replace("[0.0, 0.0, -0.52]", "[0.0, -0.52]"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 angles for 3 joint names"), "{e}");
        let e = parse(&STATION.replace("imu_pitch_rad = 0.02", "imu_pitch_rad = 2.0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("telemetry.imu_pitch_rad"), "{e}");
        let e = parse(&STATION.replace("rotation_wxyz = [1.0,", "rotation_wxyz = [0.0,"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("telemetry.T_world_rover"), "{e}");
        let e = parse(&STATION.replace("format_version = 1", "format_version = 2"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("format_version"), "{e}");
        let e = parse(&STATION.replace("index = 1", "index = 0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("duplicate"), "{e}");
        let e = parse(&STATION.replace("odometer_distance_m = 4.1", ""))
            .unwrap_err()
            .to_string();
        assert!(e.contains("odometer_distance_m"), "{e}");
    }

    #[test]
    fn joint_names_must_match_the_rig() {
        let s = parse(&STATION.replace("\"expand\", \"yaw\"", "\"yaw\", \"expand\"")).unwrap();
        let e = s
            .check_against_rig(&RoverModel::yutu2_like())
            .unwrap_err()
            .to_string();
        assert!(e.contains("navcam_pair[0].joint_names"), "{e}");
    }

    #[test]
    fn a_station_without_hazcam_is_valid() {
        let text = STATION.split("[hazcam_pair]").next().unwrap();
        assert!(parse(text).unwrap().hazcam_pair.is_none());
    }
}
