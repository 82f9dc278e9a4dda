//! EuRoC MAV / ASL sequence folders (Burri et al. 2016, "The EuRoC micro aerial vehicle
//! datasets", IJRR 35(10)): the calibrated stereo pair, the frame list and the IMU.
//!
//! Layout read (`DIR/mav0/…`):
//! - `cam0/sensor.yaml`, `cam1/sensor.yaml`: `T_BS` (4 × 4, row-major `data: […]`, the sensor
//!   pose in the body/IMU frame, i.e. `T_body_cam`), `resolution: [w, h]`,
//!   `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]`,
//!   `distortion_model: radial-tangential`, `distortion_coefficients: [k1, k2, p1, p2]`;
//! - `cam0/data.csv`, `cam1/data.csv`: `#timestamp [ns],filename`, images in `camN/data/`;
//! - `imu0/data.csv` (optional): `t_ns, w_x, w_y, w_z [rad/s], a_x, a_y, a_z [m/s²]`.
//!
//! The YAML files are OpenCV-style (`%YAML:1.0`); only the keys above are read, by a line
//! reader rather than a YAML crate (the list values may span lines, and the `%YAML:1.0`
//! header is not YAML 1.2). The frames are the time stamps both cameras have; a stamp only
//! one camera has is listed in [`EurocSequence::unpaired`] (the caller warns and skips).
//!
//! Conventions: time stamps in nanoseconds as in the files ([`EurocSequence::time`] gives
//! seconds); `T_cam1_cam0 = T_body_cam1⁻¹ T_body_cam0` maps cam0 points into cam1, the input
//! of stereo rectification. Errors name the file and the line or field.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use roverloc_geom::camera::{Pinhole, PinholeParams};
use roverloc_geom::lie::{Se3, So3};

use crate::error::{DataError, read_text};

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time stamp, ns.
    pub t_ns: i64,
    /// Angular rate, rad/s (IMU frame).
    pub gyro: Vector3<f64>,
    /// Specific force, m/s² (IMU frame).
    pub accel: Vector3<f64>,
}

/// One camera of the pair.
#[derive(Debug, Clone, PartialEq)]
pub struct EurocCamera {
    /// Intrinsics and distortion.
    pub camera: Pinhole,
    /// The camera's pose in the body (IMU) frame: `T_BS`.
    pub T_body_cam: Se3,
}

/// An opened EuRoC sequence.
#[derive(Debug, Clone)]
pub struct EurocSequence {
    /// The `mav0` folder.
    pub root: PathBuf,
    /// Left camera (`cam0`).
    pub cam0: EurocCamera,
    /// Right camera (`cam1`).
    pub cam1: EurocCamera,
    /// Stereo frames: `(t_ns, cam0 file name, cam1 file name)`, in time order.
    pub frames: Vec<(i64, String, String)>,
    /// Stamps present in one camera's list only.
    pub unpaired: Vec<i64>,
    /// IMU samples (empty without `imu0/data.csv`).
    pub imu: Vec<ImuSample>,
}

/// The numbers of a `key: [a, b, …]` entry (possibly over several lines), or of the `data:`
/// list under `key:` (a matrix entry).
fn yaml_list(text: &str, key: &str, path: &Path) -> Result<Vec<f64>, DataError> {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .position(|l| {
            l.trim_start().starts_with(&format!("{key}:")) && !l.trim_start().starts_with('#')
        })
        .ok_or_else(|| DataError::field(path, key, "missing"))?;
    // The list opens on this line or, for a matrix, on its `data:` line.
    let mut k = start;
    while k < lines.len() && !lines[k].contains('[') {
        k += 1;
        if k > start + 4 {
            return Err(DataError::field(path, key, "no `[…]` list"));
        }
    }
    let mut body = String::new();
    while k < lines.len() {
        let l = lines[k].split('#').next().unwrap_or("");
        body.push_str(l);
        body.push(' ');
        if l.contains(']') {
            break;
        }
        k += 1;
    }
    let open = body
        .find('[')
        .ok_or_else(|| DataError::field(path, key, "no `[`"))?;
    let close = body
        .find(']')
        .ok_or_else(|| DataError::field(path, key, "unterminated list"))?;
    let values = body[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| DataError::field(path, key, format!("`{s}` is not a finite number")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(values)
}

fn yaml_word<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let l = l.split('#').next()?.trim();
        l.strip_prefix(key)?.strip_prefix(':').map(str::trim)
    })
}

/// Reads one `sensor.yaml`.
///
/// # Errors
/// A missing key, a non-pinhole model, a distortion other than radial-tangential, a `T_BS`
/// that is not a rigid transform, an invalid camera.
pub fn read_sensor_yaml(path: &Path) -> Result<EurocCamera, DataError> {
    let text = read_text(path)?;
    if let Some(m) = yaml_word(&text, "camera_model")
        && m != "pinhole"
    {
        return Err(DataError::field(
            path,
            "camera_model",
            format!("`{m}`: only pinhole is read"),
        ));
    }
    if let Some(m) = yaml_word(&text, "distortion_model")
        && m != "radial-tangential"
        && m != "radtan"
    {
        return Err(DataError::field(
            path,
            "distortion_model",
            format!("`{m}`: only radial-tangential is read"),
        ));
    }
    let t = yaml_list(&text, "T_BS", path)?;
    if t.len() != 16 {
        return Err(DataError::field(
            path,
            "T_BS.data",
            format!("{} values, expected 16", t.len()),
        ));
    }
    let r = Matrix3::new(t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]);
    let orthonormal =
        (r.transpose() * r - Matrix3::identity()).abs().max() < 1e-6 && r.determinant() > 0.0;
    if !orthonormal || t[12..15].iter().any(|v| v.abs() > 1e-9) || (t[15] - 1.0).abs() > 1e-9 {
        return Err(DataError::field(path, "T_BS.data", "not a rigid transform"));
    }
    let rotation = So3::from_matrix(&r)
        .ok_or_else(|| DataError::field(path, "T_BS.data", "not a rotation"))?;
    let T_body_cam = Se3::new(rotation, Vector3::new(t[3], t[7], t[11]));
    let res = yaml_list(&text, "resolution", path)?;
    let k = yaml_list(&text, "intrinsics", path)?;
    let d = yaml_list(&text, "distortion_coefficients", path)?;
    let size_ok = res.len() == 2
        && res
            .iter()
            .all(|v| *v >= 1.0 && *v <= 65535.0 && v.fract() == 0.0);
    if !size_ok {
        return Err(DataError::field(
            path,
            "resolution",
            "expected [width, height] in pixels",
        ));
    }
    if k.len() != 4 {
        return Err(DataError::field(
            path,
            "intrinsics",
            "expected [fu, fv, cu, cv]",
        ));
    }
    if d.len() != 4 && d.len() != 5 {
        return Err(DataError::field(
            path,
            "distortion_coefficients",
            "expected [k1, k2, p1, p2(, k3)]",
        ));
    }
    let camera = Pinhole::new(PinholeParams {
        width: res[0] as u32,
        height: res[1] as u32,
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
        k1: d[0],
        k2: d[1],
        p1: d[2],
        p2: d[3],
        k3: d.get(4).copied().unwrap_or(0.0),
    })
    .map_err(|e| DataError::field(path, "intrinsics", e.to_string()))?;
    Ok(EurocCamera { camera, T_body_cam })
}

/// The rows of a EuRoC csv (comment lines skipped) as `(line number, fields)`.
fn csv_rows(path: &Path) -> Result<Vec<(usize, Vec<String>)>, DataError> {
    let text = read_text(path)?;
    Ok(text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(k, l)| (k + 1, l.split(',').map(|s| s.trim().to_owned()).collect()))
        .collect())
}

fn parse_error(path: &Path, line: usize, message: String) -> DataError {
    DataError::Parse {
        path: path.to_path_buf(),
        line,
        column: 0,
        message,
    }
}

/// A nanosecond time stamp field.
fn parse_ns(path: &Path, line: usize, field: &str) -> Result<i64, DataError> {
    field.parse::<i64>().map_err(|_| {
        parse_error(
            path,
            line,
            format!("timestamp `{field}` is not an integer (ns)"),
        )
    })
}

/// `camN/data.csv`: `(t_ns, file name)` per row.
fn read_frame_list(path: &Path) -> Result<Vec<(i64, String)>, DataError> {
    csv_rows(path)?
        .into_iter()
        .map(|(line, f)| {
            if f.len() != 2 || f[1].is_empty() {
                return Err(parse_error(
                    path,
                    line,
                    format!("expected `timestamp,filename`, got {} fields", f.len()),
                ));
            }
            let t = parse_ns(path, line, &f[0])?;
            Ok((t, f[1].clone()))
        })
        .collect()
}

/// `imu0/data.csv`.
fn read_imu(path: &Path) -> Result<Vec<ImuSample>, DataError> {
    csv_rows(path)?
        .into_iter()
        .map(|(line, f)| {
            if f.len() != 7 {
                return Err(parse_error(
                    path,
                    line,
                    format!("expected 7 fields, got {}", f.len()),
                ));
            }
            let t_ns = parse_ns(path, line, &f[0])?;
            let mut v = [0.0; 6];
            for (k, s) in f[1..].iter().enumerate() {
                v[k] = s
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        parse_error(
                            path,
                            line,
                            format!("field {} `{s}` is not a finite number", k + 2),
                        )
                    })?;
            }
            Ok(ImuSample {
                t_ns,
                gyro: Vector3::new(v[0], v[1], v[2]),
                accel: Vector3::new(v[3], v[4], v[5]),
            })
        })
        .collect()
}

impl EurocSequence {
    /// Opens `dir` (the sequence folder holding `mav0/`, or `mav0/` itself).
    ///
    /// # Errors
    /// A missing or malformed calibration or frame list (file and line or field named), no
    /// stereo frame at all.
    pub fn open(dir: &Path) -> Result<Self, DataError> {
        let root = if dir.join("mav0").is_dir() {
            dir.join("mav0")
        } else {
            dir.to_path_buf()
        };
        let cam0 = read_sensor_yaml(&root.join("cam0/sensor.yaml"))?;
        let cam1 = read_sensor_yaml(&root.join("cam1/sensor.yaml"))?;
        let list0 = read_frame_list(&root.join("cam0/data.csv"))?;
        let list1 = read_frame_list(&root.join("cam1/data.csv"))?;
        let mut by_time: std::collections::BTreeMap<i64, (Option<String>, Option<String>)> =
            Default::default();
        for (t, f) in list0 {
            by_time.entry(t).or_default().0 = Some(f);
        }
        for (t, f) in list1 {
            by_time.entry(t).or_default().1 = Some(f);
        }
        let mut frames = Vec::new();
        let mut unpaired = Vec::new();
        for (t, pair) in by_time {
            match pair {
                (Some(a), Some(b)) => frames.push((t, a, b)),
                _ => unpaired.push(t),
            }
        }
        if frames.is_empty() {
            return Err(DataError::field(
                &root.join("cam0/data.csv"),
                "timestamp",
                "no stamp shared with cam1/data.csv",
            ));
        }
        let imu_path = root.join("imu0/data.csv");
        let imu = if imu_path.is_file() {
            read_imu(&imu_path)?
        } else {
            Vec::new()
        };
        Ok(Self {
            root,
            cam0,
            cam1,
            frames,
            unpaired,
            imu,
        })
    }

    /// `T_cam1_cam0`: cam0 points into cam1.
    pub fn T_cam1_cam0(&self) -> Se3 {
        self.cam1.T_body_cam.inverse() * self.cam0.T_body_cam
    }

    /// The image files of frame `k`: `(cam0, cam1)`.
    pub fn image_paths(&self, k: usize) -> (PathBuf, PathBuf) {
        let (_, a, b) = &self.frames[k];
        (
            self.root.join("cam0/data").join(a),
            self.root.join("cam1/data").join(b),
        )
    }

    /// Time of frame `k`, s.
    pub fn time(&self, k: usize) -> f64 {
        self.frames[k].0 as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Option<PathBuf> {
        let d = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/vo/euroc_v1_01_easy_10f");
        if d.is_dir() {
            Some(d)
        } else {
            println!("SKIP: {} not found", d.display());
            None
        }
    }

    #[test]
    fn the_shared_excerpt_opens_with_its_calibration() {
        let Some(dir) = shared() else {
            return;
        };
        let s = EurocSequence::open(&dir).unwrap();
        assert_eq!(s.frames.len(), 10);
        assert!(s.unpaired.is_empty());
        assert!(s.frames.windows(2).all(|w| w[0].0 < w[1].0));
        let p = s.cam0.camera.params();
        assert_eq!((p.width, p.height), (752, 480));
        assert_eq!(
            (p.fx, p.fy, p.cx, p.cy),
            (458.654, 457.296, 367.215, 248.375)
        );
        assert_eq!(
            (p.k1, p.k2, p.p1, p.p2, p.k3),
            (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0)
        );
        assert!(
            (s.cam0.T_body_cam.translation
                - Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949))
            .norm()
                < 1e-12
        );
        // The VI-Sensor's baseline is about 11 cm, along cam0's x axis.
        let t = s.T_cam1_cam0();
        let c1_in_0 = -(t.rotation.inverse().rotate(&t.translation));
        assert!((c1_in_0.norm() - 0.110).abs() < 0.002, "{c1_in_0}");
        assert!(c1_in_0.x > 0.109, "{c1_in_0}");
        assert!(!s.imu.is_empty() && s.imu.windows(2).all(|w| w[0].t_ns < w[1].t_ns));
        // On the ground: the accelerometer reads about g.
        let g = s.imu[0].accel.norm();
        assert!((g - 9.81).abs() < 0.3, "{g}");
        let (a, b) = s.image_paths(0);
        assert!(a.is_file() && b.is_file());
        assert!((s.time(1) - s.time(0) - 0.05).abs() < 1e-3);
    }

    fn write_sequence(dir: &Path, yaml0: &str, csv0: &str) {
        for (cam, yaml, csv) in [
            ("cam0", yaml0, csv0),
            ("cam1", GOOD_YAML, "#t,f\n1,a.png\n2,b.png\n"),
        ] {
            std::fs::create_dir_all(dir.join("mav0").join(cam)).unwrap();
            std::fs::write(dir.join("mav0").join(cam).join("sensor.yaml"), yaml).unwrap();
            std::fs::write(dir.join("mav0").join(cam).join("data.csv"), csv).unwrap();
        }
    }

    const GOOD_YAML: &str = "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.1,\n    0.0, 1.0, 0.0, 0.0,\n    0.0, 0.0, 1.0, 0.0,\n    0.0, 0.0, 0.0, 1.0]\nresolution: [640, 480]\ncamera_model: pinhole\nintrinsics: [400.0, 400.0, 320.0, 240.0] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";

    #[test]
    fn bad_folders_name_the_file_and_field() {
        let dir = std::env::temp_dir().join(format!("roverloc-euroc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let err = |yaml: &str, csv: &str| {
            write_sequence(&dir, yaml, csv);
            EurocSequence::open(&dir).unwrap_err().to_string()
        };
        let ok_csv = "#timestamp [ns],filename\n1,a.png\n3,c.png\n";
        write_sequence(&dir, GOOD_YAML, ok_csv);
        let s = EurocSequence::open(&dir).unwrap();
        assert_eq!(s.frames.len(), 1, "only t = 1 is in both lists");
        assert_eq!(s.unpaired, vec![2, 3]);
        assert!(s.imu.is_empty());
        let e = err(
            &GOOD_YAML.replace(
                "intrinsics: [400.0, 400.0, 320.0, 240.0]",
                "intrinsics: [400.0, 320.0]",
            ),
            ok_csv,
        );
        assert!(
            e.contains("cam0/sensor.yaml") && e.contains("intrinsics"),
            "{e}"
        );
        let e = err(
            &GOOD_YAML.replace("0.0, 1.0, 0.0, 0.0,", "0.0, 2.0, 0.0, 0.0,"),
            ok_csv,
        );
        assert!(e.contains("T_BS") && e.contains("rigid"), "{e}");
        let e = err(
            &GOOD_YAML.replace("camera_model: pinhole", "camera_model: omni"),
            ok_csv,
        );
        assert!(e.contains("camera_model"), "{e}");
        let e = err(&GOOD_YAML.replace("resolution: [640, 480]\n", ""), ok_csv);
        assert!(e.contains("resolution") && e.contains("missing"), "{e}");
        let e = err(
            &GOOD_YAML.replace("[0.0, 0.0, 0.0, 0.0]", "[0.0, nan, 0.0, 0.0]"),
            ok_csv,
        );
        assert!(
            e.contains("distortion_coefficients") && e.contains("nan"),
            "{e}"
        );
        let e = err(GOOD_YAML, "#t,f\n1,a.png\nx,b.png\n");
        assert!(e.contains("cam0/data.csv") && e.contains("line 3"), "{e}");
        let e = err(GOOD_YAML, "#t,f\n7,a.png\n");
        assert!(e.contains("no stamp shared"), "{e}");
        std::fs::create_dir_all(dir.join("mav0/imu0")).unwrap();
        std::fs::write(
            dir.join("mav0/imu0/data.csv"),
            "#h\n1,0,0,0,0,0,9.8\n2,0,0,0,0\n",
        )
        .unwrap();
        let e = err(GOOD_YAML, ok_csv);
        assert!(e.contains("imu0/data.csv") && e.contains("line 3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        let e = EurocSequence::open(&dir).unwrap_err().to_string();
        assert!(e.contains("sensor.yaml"), "{e}");
    }
}
