//! Trajectory files: KITTI odometry poses, TUM RGB-D trajectories and EuRoC ASL ground truth.
//!
//! Problem: read and write the trajectory formats VO systems and their scorers exchange, with
//! errors that name the file, the line and the field, and without changing a single number on
//! the way (the evaluation in [`crate::trajectory_eval`] must agree with evo to 1e-6).
//!
//! Formats (the definitions evo's `file_interface` reads):
//! - **KITTI** (KITTI odometry devkit, `poses/XX.txt`): 12 numbers a line, the row-major 3×4
//!   `[R | t]` of `T_world_cam` (camera to world), one line per frame; frames are paired by line.
//! - **TUM** (Sturm et al., "A benchmark for the evaluation of RGB-D SLAM systems", IROS 2012):
//!   `t tx ty tz qx qy qz qw` a line, time in seconds, Hamilton quaternion with `w` last
//!   (`T_world_body`).
//! - **EuRoC** ASL csv (`mav0/state_groundtruth_estimate0/data.csv`): comma-separated,
//!   `timestamp_ns, px, py, pz, qw, qx, qy, qz, …` (≥ 8 fields, further columns ignored).
//!
//! Lines that are empty or start with `#` are skipped; fields may be separated by any run of
//! blanks (evo insists on single spaces; roverloc reads what evo reads and a little more).
//!
//! Conventions: poses are kept as the 4×4 matrices the file gives, **not re-orthonormalised**
//! (evo and the KITTI devkit compute on the matrices as written, and so must a scorer that is to
//! agree with them). A quaternion becomes a matrix with evo's formula (normalised by its squared
//! norm), so TUM poses are orthonormal to rounding. Metres, seconds.
//!
//! Failure modes (typed [`TrajectoryError`], never a panic): unreadable file; a line with the
//! wrong field count or a field that is not a number (line, field index); NaN or infinite
//! values; a zero quaternion; a KITTI rotation block that is not a rotation (determinant ≤ 0 or
//! `|RᵀR − I|` above [`ROTATION_ERROR_TOLERANCE`]); an empty file. A rotation block off
//! orthonormality by more than [`ROTATION_WARNING_TOLERANCE`] (the tolerance of evo's `is_so3`)
//! but within the error tolerance is kept and reported in [`Trajectory::warnings`].

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Vector3};
use roverloc_geom::lie::Se3;

/// Largest `max |RᵀR − I|` (or `|det R − 1|`) of a rotation block that is accepted silently
/// (evo's `is_so3` tolerance).
pub const ROTATION_WARNING_TOLERANCE: f64 = 1e-6;
/// Largest `max |RᵀR − I|` (or `|det R − 1|`) accepted at all; beyond it the line is an error.
pub const ROTATION_ERROR_TOLERANCE: f64 = 1e-2;

/// A trajectory file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrajectoryFormat {
    /// KITTI odometry: 3×4 row-major `[R | t]` a line, no timestamps.
    Kitti,
    /// TUM RGB-D: `t tx ty tz qx qy qz qw`.
    Tum,
    /// EuRoC ASL ground-truth csv: `t_ns, px, py, pz, qw, qx, qy, qz, …` (reading only).
    Euroc,
}

impl std::fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Kitti => "kitti",
            Self::Tum => "tum",
            Self::Euroc => "euroc",
        })
    }
}

/// Errors of reading a trajectory file.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line has the wrong number of fields.
    #[error("{}:{line}: expected {expected} fields ({format} format), found {found}", path.display())]
    FieldCount {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// The format read.
        format: TrajectoryFormat,
        /// Fields the format needs (at least, for EuRoC).
        expected: usize,
        /// Fields found.
        found: usize,
    },
    /// A field is not a number, or not a finite one.
    #[error("{}:{line}: field {field} ({name}) is {what}: {text:?}", path.display())]
    BadNumber {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// Field index (1-based).
        field: usize,
        /// Field name.
        name: &'static str,
        /// `not a number` or `not finite`.
        what: &'static str,
        /// The field's text.
        text: String,
    },
    /// A rotation (matrix block or quaternion) is not a rotation.
    #[error("{}:{line}: {what}", path.display())]
    NotRotation {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// The file holds no pose.
    #[error("{}: no pose in the file ({format} format)", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
        /// The format read.
        format: TrajectoryFormat,
    },
}

/// A trajectory as read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// `T_world_body` per pose, the 4×4 matrices as written (KITTI) or built from the
    /// quaternion (TUM, EuRoC).
    pub T_world_body: Vec<Matrix4<f64>>,
    /// Time of every pose, seconds (TUM, EuRoC); `None` for KITTI (paired by line).
    pub timestamps: Option<Vec<f64>>,
    /// The 1-based line of every pose in its file.
    pub lines: Vec<usize>,
    /// Non-fatal findings (rotation blocks slightly off orthonormality), one line each.
    pub warnings: Vec<String>,
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.T_world_body.len()
    }

    /// Whether there is no pose.
    pub fn is_empty(&self) -> bool {
        self.T_world_body.is_empty()
    }

    /// The positions (translation columns).
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.T_world_body
            .iter()
            .map(|T| T.fixed_view::<3, 1>(0, 3).into_owned())
            .collect()
    }
}

/// Reads a trajectory file.
///
/// # Errors
/// See [`TrajectoryError`].
pub fn read_trajectory(
    path: &Path,
    format: TrajectoryFormat,
) -> Result<Trajectory, TrajectoryError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_trajectory(&text, path, format)
}

/// Parses the text of a trajectory file; `path` only names the file in errors and warnings.
///
/// # Errors
/// See [`TrajectoryError`].
pub fn parse_trajectory(
    text: &str,
    path: &Path,
    format: TrajectoryFormat,
) -> Result<Trajectory, TrajectoryError> {
    // A UTF-8 byte-order mark is skipped, as evo does.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut traj = Trajectory {
        T_world_body: vec![],
        timestamps: (format != TrajectoryFormat::Kitti).then(Vec::new),
        lines: vec![],
        warnings: vec![],
    };
    let mut off_orthonormal: Vec<(usize, f64)> = vec![];
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let s = raw.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = match format {
            TrajectoryFormat::Euroc => s.split(',').map(str::trim).collect(),
            _ => s.split_whitespace().collect(),
        };
        let (expected, exact) = match format {
            TrajectoryFormat::Kitti => (12, true),
            TrajectoryFormat::Tum => (8, true),
            TrajectoryFormat::Euroc => (8, false),
        };
        if fields.len() < expected || (exact && fields.len() != expected) {
            return Err(TrajectoryError::FieldCount {
                path: path.to_path_buf(),
                line,
                format,
                expected,
                found: fields.len(),
            });
        }
        let names = field_names(format);
        let mut v = [0.0; 12];
        for (k, f) in fields.iter().take(expected).enumerate() {
            v[k] = parse_field(f, path, line, k, names[k])?;
        }
        let T = match format {
            TrajectoryFormat::Kitti => {
                let T = Matrix4::new(
                    v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11], 0.0,
                    0.0, 0.0, 1.0,
                );
                let r: Matrix3<f64> = T.fixed_view::<3, 3>(0, 0).into_owned();
                let err = orthonormality_error(&r);
                if r.determinant() <= 0.0 || err > ROTATION_ERROR_TOLERANCE {
                    return Err(TrajectoryError::NotRotation {
                        path: path.to_path_buf(),
                        line,
                        what: format!(
                            "the 3×3 block is not a rotation (det {:.6}, max |RᵀR − I| {err:.3e}, tolerance {ROTATION_ERROR_TOLERANCE:e})",
                            r.determinant()
                        ),
                    });
                }
                if err > ROTATION_WARNING_TOLERANCE {
                    off_orthonormal.push((line, err));
                }
                T
            }
            TrajectoryFormat::Tum | TrajectoryFormat::Euroc => {
                let (p, wxyz) = if format == TrajectoryFormat::Tum {
                    ([v[1], v[2], v[3]], [v[7], v[4], v[5], v[6]])
                } else {
                    ([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
                };
                let t = if format == TrajectoryFormat::Euroc {
                    v[0] / 1e9
                } else {
                    v[0]
                };
                let r = quaternion_matrix(wxyz).ok_or_else(|| TrajectoryError::NotRotation {
                    path: path.to_path_buf(),
                    line,
                    what: format!("zero quaternion {wxyz:?} (w, x, y, z)"),
                })?;
                if let Some(ts) = traj.timestamps.as_mut() {
                    ts.push(t);
                }
                let mut T = Matrix4::identity();
                T.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
                T.fixed_view_mut::<3, 1>(0, 3)
                    .copy_from(&Vector3::new(p[0], p[1], p[2]));
                T
            }
        };
        traj.T_world_body.push(T);
        traj.lines.push(line);
    }
    if traj.is_empty() {
        return Err(TrajectoryError::Empty {
            path: path.to_path_buf(),
            format,
        });
    }
    if let Some(&(first, worst)) = off_orthonormal.first() {
        let worst = off_orthonormal.iter().map(|x| x.1).fold(worst, f64::max);
        traj.warnings.push(format!(
            "{}: {} rotation blocks are off orthonormality by more than {ROTATION_WARNING_TOLERANCE:e} (first at line {first}, worst max |RᵀR − I| {worst:.3e}); used as written",
            path.display(),
            off_orthonormal.len()
        ));
    }
    Ok(traj)
}

fn field_names(format: TrajectoryFormat) -> &'static [&'static str] {
    match format {
        TrajectoryFormat::Kitti => &[
            "r11", "r12", "r13", "tx", "r21", "r22", "r23", "ty", "r31", "r32", "r33", "tz",
        ],
        TrajectoryFormat::Tum => &["t", "tx", "ty", "tz", "qx", "qy", "qz", "qw"],
        TrajectoryFormat::Euroc => &["timestamp_ns", "px", "py", "pz", "qw", "qx", "qy", "qz"],
    }
}

fn parse_field(
    text: &str,
    path: &Path,
    line: usize,
    k: usize,
    name: &'static str,
) -> Result<f64, TrajectoryError> {
    let bad = |what| TrajectoryError::BadNumber {
        path: path.to_path_buf(),
        line,
        field: k + 1,
        name,
        what,
        text: text.to_string(),
    };
    let x: f64 = text.parse().map_err(|_| bad("not a number"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(bad("not finite"))
    }
}

/// `max(max |RᵀR − I|, |det R − 1|)`.
pub fn orthonormality_error(r: &Matrix3<f64>) -> f64 {
    let g = r.transpose() * r - Matrix3::identity();
    g.amax().max((r.determinant() - 1.0).abs())
}

/// The rotation matrix of a quaternion `[w, x, y, z]` of any non-zero norm, by the formula of
/// evo's `transformations.quaternion_matrix` (`q ← q √(2/|q|²)`, then the outer-product form),
/// so that the matrices agree with evo's to the last bit. `None` for a (near-)zero quaternion.
pub fn quaternion_matrix(wxyz: [f64; 4]) -> Option<Matrix3<f64>> {
    let n: f64 = wxyz.iter().map(|x| x * x).sum();
    if n < 4.0 * f64::EPSILON {
        return None;
    }
    let s = (2.0 / n).sqrt();
    let q = wxyz.map(|x| x * s);
    let o = |i: usize, j: usize| q[i] * q[j];
    Some(Matrix3::new(
        1.0 - o(2, 2) - o(3, 3),
        o(1, 2) - o(3, 0),
        o(1, 3) + o(2, 0),
        o(1, 2) + o(3, 0),
        1.0 - o(1, 1) - o(3, 3),
        o(2, 3) - o(1, 0),
        o(1, 3) - o(2, 0),
        o(2, 3) + o(1, 0),
        1.0 - o(1, 1) - o(2, 2),
    ))
}

/// KITTI text of a trajectory: 12 numbers a line (row-major `[R | t]` of `T_world_body`),
/// shortest round-trip notation, so reading it back gives the same matrices bit for bit.
pub fn kitti_text(T_world_body: &[Se3]) -> String {
    let mut s = String::new();
    for T in T_world_body {
        let m = T.matrix();
        let row: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| format!("{:e}", m[(r, c)]))
            .collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// TUM text of a trajectory: `t tx ty tz qx qy qz qw` a line (`w ≥ 0`), shortest round-trip
/// notation. Times and poses are zipped (the shorter one sets the length).
pub fn tum_text(times: &[f64], T_world_body: &[Se3]) -> String {
    let mut s = String::from("# t tx ty tz qx qy qz qw\n");
    for (t, T) in times.iter().zip(T_world_body) {
        let [w, x, y, z] = T.rotation.to_wxyz();
        let p = T.translation;
        s.push_str(&format!(
            "{t} {:e} {:e} {:e} {x:e} {y:e} {z:e} {w:e}\n",
            p.x, p.y, p.z
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use roverloc_geom::lie::So3;

    fn p() -> &'static Path {
        Path::new("traj.txt")
    }

    fn poses() -> Vec<Se3> {
        (0..5)
            .map(|i| {
                let f = i as f64;
                Se3::new(
                    So3::exp(&Vector3::new(0.1 * f, -0.2, 0.05 * f * f)),
                    Vector3::new(f, 0.3 * f, -1e-17 * f),
                )
            })
            .collect()
    }

    #[test]
    fn kitti_round_trip_is_exact() {
        let poses = poses();
        let tr = parse_trajectory(&kitti_text(&poses), p(), TrajectoryFormat::Kitti).unwrap();
        assert_eq!(tr.len(), 5);
        assert!(tr.timestamps.is_none());
        assert!(tr.warnings.is_empty());
        for (a, b) in tr.T_world_body.iter().zip(&poses) {
            assert_eq!(*a, b.matrix());
        }
    }

    #[test]
    fn tum_round_trip() {
        let poses = poses();
        let times: Vec<f64> = (0..5).map(|i| 1311868164.363181 + 0.1 * i as f64).collect();
        let tr = parse_trajectory(&tum_text(&times, &poses), p(), TrajectoryFormat::Tum).unwrap();
        assert_eq!(tr.timestamps.as_deref(), Some(&times[..]));
        assert_eq!(tr.lines, vec![2, 3, 4, 5, 6]);
        for (a, b) in tr.T_world_body.iter().zip(&poses) {
            assert!((a - b.matrix()).amax() < 1e-15);
        }
    }

    #[test]
    fn quaternion_matrix_normalises_and_matches_so3() {
        let q = So3::exp(&Vector3::new(0.3, -0.4, 1.2));
        let [w, x, y, z] = q.to_wxyz();
        let m = quaternion_matrix([2.0 * w, 2.0 * x, 2.0 * y, 2.0 * z]).unwrap();
        assert!((m - q.matrix()).amax() < 1e-15);
        assert!(quaternion_matrix([0.0; 4]).is_none());
    }

    #[test]
    fn euroc_reads_nanoseconds_and_wxyz() {
        let text = "#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, v_x\n\
                    1403715524907143168,0.5,2.0,0.9,1.0,0.0,0.0,0.0,0.1\n";
        let tr = parse_trajectory(text, p(), TrajectoryFormat::Euroc).unwrap();
        assert_eq!(tr.timestamps.unwrap()[0], 1403715524907143168.0 / 1e9);
        assert_eq!(tr.T_world_body[0][(1, 3)], 2.0);
        assert_eq!(
            tr.T_world_body[0].fixed_view::<3, 3>(0, 0),
            Matrix3::identity()
        );
    }

    #[test]
    fn errors_name_line_and_field() {
        let ok = "1 0 0 0 0 1 0 0 0 0 1 0\n";
        let e = parse_trajectory(
            &format!("{ok}1 0 0 0 0 1 0 0 0 0 1\n"),
            p(),
            TrajectoryFormat::Kitti,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::FieldCount {
                    line: 2,
                    expected: 12,
                    found: 11,
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            "traj.txt:2: expected 12 fields (kitti format), found 11"
        );
        let e = parse_trajectory(
            &format!("{ok}# c\n1 0 0 x 0 1 0 0 0 0 1 0\n"),
            p(),
            TrajectoryFormat::Kitti,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::BadNumber {
                    line: 3,
                    field: 4,
                    name: "tx",
                    what: "not a number",
                    ..
                }
            ),
            "{e}"
        );
        let e = parse_trajectory("0 1 2 NaN 0 0 0 1\n", p(), TrajectoryFormat::Tum).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::BadNumber {
                    line: 1,
                    field: 4,
                    name: "tz",
                    what: "not finite",
                    ..
                }
            ),
            "{e}"
        );
        let e = parse_trajectory("0 1 2 3 0 0 0 0\n", p(), TrajectoryFormat::Tum).unwrap_err();
        assert!(
            matches!(e, TrajectoryError::NotRotation { line: 1, .. }),
            "{e}"
        );
        let e = parse_trajectory("1 0 0 0 0 1 0 0 0 0 -1 0\n", p(), TrajectoryFormat::Kitti)
            .unwrap_err();
        assert!(
            matches!(e, TrajectoryError::NotRotation { line: 1, .. }),
            "{e}"
        );
        let e = parse_trajectory("1 0 0 0 0 1.1 0 0 0 0 1 0\n", p(), TrajectoryFormat::Kitti)
            .unwrap_err();
        assert!(matches!(e, TrajectoryError::NotRotation { .. }), "{e}");
        let e = parse_trajectory("# nothing\n\n", p(), TrajectoryFormat::Tum).unwrap_err();
        assert!(matches!(e, TrajectoryError::Empty { .. }), "{e}");
        let e = parse_trajectory("1,2,3\n", p(), TrajectoryFormat::Euroc).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::FieldCount {
                    expected: 8,
                    found: 3,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn slightly_off_rotation_is_a_warning() {
        let text = "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 0.99999 0 0 0 0 1 0\n";
        let tr = parse_trajectory(text, p(), TrajectoryFormat::Kitti).unwrap();
        assert_eq!(tr.len(), 2);
        assert_eq!(tr.warnings.len(), 1);
        assert!(
            tr.warnings[0].contains("first at line 2"),
            "{}",
            tr.warnings[0]
        );
        // As written, not re-orthonormalised.
        assert_eq!(tr.T_world_body[1][(1, 1)], 0.99999);
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = read_trajectory(Path::new("/nonexistent/traj.txt"), TrajectoryFormat::Kitti)
            .unwrap_err();
        assert!(matches!(e, TrajectoryError::Io { .. }));
        assert!(e.to_string().starts_with("/nonexistent/traj.txt: "));
    }
}
