//! BAL ("Bundle Adjustment in the Large", Agarwal et al. 2010) problem files: read and write,
//! plain text or bzip2-compressed.
//!
//! Format (`shared/bench/ba/README.md`): whitespace-separated tokens — header
//! `num_cameras num_points num_observations`; `num_observations` lines `camera point x y`;
//! `num_cameras` blocks of 9 numbers `r(3) t(3) f k1 k2` (angle-axis rotation and translation,
//! world to camera); `num_points` blocks of 3 numbers. The camera model is [`BalCamera`].
//!
//! Mapping: camera `i` becomes pose block `i` with `T_cam_world = (exp(r), t)` (the BAL
//! rotation vector is exactly roverloc's SO(3) tangent), intrinsics block `i` = `[f, k1, k2]`
//! (free), camera `i` = (pose `i`, intrinsics `i`, no rig), unit observation covariance.
//!
//! Compression: [`bzip2`] 0.6 with its default backend `libbz2-rs-sys`, a pure-Rust port of
//! libbzip2 maintained by the Trifecta Tech Foundation (no C toolchain or system library,
//! reads and writes, multi-stream). `bzip2-rs` 0.1 (pure Rust too) only decompresses and has
//! had no release since 2021, so it was not taken. Input is detected by the `BZh` magic, so a
//! compressed file needs no particular name; output is compressed when the path ends in
//! `.bz2`.
//!
//! Failure modes: every malformed input — truncated file, counts that are negative, not
//! integers or inconsistent with the data, tokens that are not numbers, NaN/infinite values,
//! indices out of range, trailing data — gives a [`BalError`] with the 1-based line number,
//! never a panic. Claimed counts do not pre-allocate more than the file can hold.

use std::io::{Read, Write};
use std::path::Path;

use nalgebra::{Vector2, Vector3};
use roverloc_geom::lie::{Se3, So3};

use crate::problem::{Camera, Intrinsics, Observation, Point, PoseBlock, Problem};
use crate::residual::BalCamera;

/// What went wrong in a BAL file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BalErrorKind {
    /// The file ended early.
    #[error("file ends before {expected}")]
    Truncated {
        /// What was expected next.
        expected: String,
    },
    /// A token is not a number of the required kind.
    #[error("{field}: `{token}` is not {kind}")]
    NotANumber {
        /// The field being read.
        field: String,
        /// The token.
        token: String,
        /// "an integer" or "a number".
        kind: &'static str,
    },
    /// A number is NaN or infinite.
    #[error("{field}: non-finite value `{token}`")]
    NonFinite {
        /// The field being read.
        field: String,
        /// The token.
        token: String,
    },
    /// A camera's rotation vector does not give a finite rotation (absurdly large entries).
    #[error("camera {camera}: the rotation vector does not give a finite rotation")]
    InvalidRotation {
        /// The camera.
        camera: usize,
    },
    /// An index is out of range.
    #[error("{field} {value} out of range (have {len})")]
    IndexOutOfRange {
        /// The index field.
        field: &'static str,
        /// The value.
        value: u64,
        /// The count it must be below.
        len: u64,
    },
    /// A header count is zero where it may not be, or too large.
    #[error("bad count: {0}")]
    BadCount(String),
    /// Tokens after the last point.
    #[error("unexpected data after the last point: `{token}`")]
    TrailingData {
        /// The first extra token.
        token: String,
    },
    /// Not valid UTF-8 / ASCII text.
    #[error("not a text file")]
    NotText,
}

/// An error in a BAL file, with its 1-based line number (0 when the file could not be read at
/// all).
#[derive(Debug, thiserror::Error)]
pub enum BalError {
    /// Reading or decompressing failed.
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    /// Malformed content.
    #[error("line {line}: {kind}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        kind: BalErrorKind,
    },
}

impl BalError {
    /// The line number of a parse error.
    pub fn line(&self) -> Option<usize> {
        match self {
            BalError::Parse { line, .. } => Some(*line),
            BalError::Io(_) => None,
        }
    }
}

struct Tokens<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    current: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            lines: text.lines().enumerate(),
            current: "".split_ascii_whitespace(),
            line: 0,
            last_line: text.lines().count().max(1),
        }
    }

    fn next_token(&mut self) -> Option<(usize, &'a str)> {
        loop {
            if let Some(t) = self.current.next() {
                return Some((self.line, t));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.current = l.split_ascii_whitespace();
        }
    }

    fn expect(&mut self, what: &dyn Fn() -> String) -> Result<(usize, &'a str), BalError> {
        self.next_token().ok_or_else(|| BalError::Parse {
            line: self.last_line,
            kind: BalErrorKind::Truncated { expected: what() },
        })
    }

    fn int(&mut self, what: &dyn Fn() -> String) -> Result<(usize, u64), BalError> {
        let (line, t) = self.expect(what)?;
        t.parse::<u64>()
            .map(|v| (line, v))
            .map_err(|_| BalError::Parse {
                line,
                kind: BalErrorKind::NotANumber {
                    field: what(),
                    token: t.to_string(),
                    kind: "a non-negative integer",
                },
            })
    }

    fn float(&mut self, what: &dyn Fn() -> String) -> Result<f64, BalError> {
        let (line, t) = self.expect(what)?;
        let v = t.parse::<f64>().map_err(|_| BalError::Parse {
            line,
            kind: BalErrorKind::NotANumber {
                field: what(),
                token: t.to_string(),
                kind: "a number",
            },
        })?;
        if !v.is_finite() {
            return Err(BalError::Parse {
                line,
                kind: BalErrorKind::NonFinite {
                    field: what(),
                    token: t.to_string(),
                },
            });
        }
        Ok(v)
    }
}

/// Parses BAL text.
///
/// # Errors
/// [`BalError::Parse`] with the line number for malformed input.
pub fn parse_bal(text: &str) -> Result<Problem<BalCamera>, BalError> {
    let mut tk = Tokens::new(text);
    let (_, nc) = tk.int(&|| "header: number of cameras".into())?;
    let (_, np) = tk.int(&|| "header: number of points".into())?;
    let (hline, no) = tk.int(&|| "header: number of observations".into())?;
    // Upper bounds from the file size keep absurd counts from allocating.
    let max_tokens = text.len() as u64 / 2 + 1;
    if nc.saturating_mul(9) > max_tokens
        || np.saturating_mul(3) > max_tokens
        || no.saturating_mul(4) > max_tokens
    {
        return Err(BalError::Parse {
            line: hline,
            kind: BalErrorKind::BadCount(format!(
                "{nc} cameras, {np} points, {no} observations cannot fit in {} bytes",
                text.len()
            )),
        });
    }
    let (nc, np, no) = (nc as usize, np as usize, no as usize);
    let mut observations = Vec::with_capacity(no);
    for i in 0..no {
        let (line, c) = tk.int(&|| format!("observation {i}: camera index"))?;
        if c >= nc as u64 {
            return Err(BalError::Parse {
                line,
                kind: BalErrorKind::IndexOutOfRange {
                    field: "camera index",
                    value: c,
                    len: nc as u64,
                },
            });
        }
        let (line, p) = tk.int(&|| format!("observation {i}: point index"))?;
        if p >= np as u64 {
            return Err(BalError::Parse {
                line,
                kind: BalErrorKind::IndexOutOfRange {
                    field: "point index",
                    value: p,
                    len: np as u64,
                },
            });
        }
        let x = tk.float(&|| format!("observation {i}: x"))?;
        let y = tk.float(&|| format!("observation {i}: y"))?;
        observations.push(Observation::new(c as usize, p as usize, Vector2::new(x, y)));
    }
    let mut problem = Problem::<BalCamera> {
        observations,
        ..Default::default()
    };
    const NAMES: [&str; 9] = ["r0", "r1", "r2", "t0", "t1", "t2", "f", "k1", "k2"];
    for i in 0..nc {
        let mut v = [0.0; 9];
        for (k, name) in NAMES.iter().enumerate() {
            v[k] = tk.float(&|| format!("camera {i}: {name}"))?;
            if k == 2 {
                // A finite but huge rotation vector (|r|² overflowing, or sin/cos of 1e300)
                // gives no rotation: refuse it here rather than carry NaN into the solve.
                let rotation = So3::exp(&Vector3::new(v[0], v[1], v[2]));
                if !rotation.to_wxyz().iter().all(|q| q.is_finite()) {
                    return Err(BalError::Parse {
                        line: tk.line,
                        kind: BalErrorKind::InvalidRotation { camera: i },
                    });
                }
            }
        }
        let T_cam_world = Se3::new(
            So3::exp(&Vector3::new(v[0], v[1], v[2])),
            Vector3::new(v[3], v[4], v[5]),
        );
        problem.poses.push(PoseBlock {
            T_ref_world: T_cam_world,
            constant: false,
        });
        problem.intrinsics.push(Intrinsics {
            model: BalCamera,
            params: vec![v[6], v[7], v[8]],
            constant: false,
        });
        problem.cameras.push(Camera {
            pose: i,
            intrinsics: i,
            T_cam_ref: None,
        });
    }
    for i in 0..np {
        let mut v = [0.0; 3];
        for (k, name) in ["X", "Y", "Z"].iter().enumerate() {
            v[k] = tk.float(&|| format!("point {i}: {name}"))?;
        }
        problem.points.push(Point {
            p_world: Vector3::new(v[0], v[1], v[2]),
            constant: false,
        });
    }
    if let Some((line, t)) = tk.next_token() {
        return Err(BalError::Parse {
            line,
            kind: BalErrorKind::TrailingData {
                token: t.to_string(),
            },
        });
    }
    Ok(problem)
}

/// Decodes BAL bytes, bzip2-compressed (detected by the `BZh` magic) or plain.
///
/// # Errors
/// Decompression failures as [`BalError::Io`], non-text as line 0, then as [`parse_bal`].
pub fn decode_bal(bytes: &[u8]) -> Result<Problem<BalCamera>, BalError> {
    let decompressed;
    let raw = if bytes.starts_with(b"BZh") {
        let mut out = Vec::new();
        bzip2::read::MultiBzDecoder::new(bytes).read_to_end(&mut out)?;
        decompressed = out;
        &decompressed[..]
    } else {
        bytes
    };
    let text = std::str::from_utf8(raw).map_err(|_| BalError::Parse {
        line: 0,
        kind: BalErrorKind::NotText,
    })?;
    parse_bal(text)
}

/// Reads a BAL file (plain or `.bz2`).
///
/// # Errors
/// As [`decode_bal`], plus I/O errors.
pub fn read_bal(path: &Path) -> Result<Problem<BalCamera>, BalError> {
    decode_bal(&std::fs::read(path)?)
}

/// Formats a problem with BAL's layout (camera `i` = pose block `i` + intrinsics `i`), with
/// 17 significant digits so that values read back bit-exactly.
///
/// # Panics
/// If the problem is not BAL-shaped (cameras, pose blocks and intrinsics not one-to-one in
/// order, or a rig mounting): that is a programming error, problems from [`parse_bal`] are.
pub fn format_bal(problem: &Problem<BalCamera>) -> String {
    use std::fmt::Write as _;
    assert_eq!(problem.cameras.len(), problem.poses.len());
    assert_eq!(problem.cameras.len(), problem.intrinsics.len());
    let mut s = String::with_capacity(64 * (problem.observations.len() + problem.points.len()));
    let _ = writeln!(
        s,
        "{} {} {}",
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len()
    );
    for o in &problem.observations {
        let _ = writeln!(
            s,
            "{} {} {:.16e} {:.16e}",
            o.camera, o.point, o.pixel.x, o.pixel.y
        );
    }
    for (i, c) in problem.cameras.iter().enumerate() {
        assert!(c.pose == i && c.intrinsics == i && c.T_cam_ref.is_none());
        let T = problem.poses[i].T_ref_world;
        let r = T.rotation.log();
        for v in r
            .iter()
            .chain(T.translation.iter())
            .chain(problem.intrinsics[i].params.iter())
        {
            let _ = writeln!(s, "{v:.16e}");
        }
    }
    for p in &problem.points {
        for v in p.p_world.iter() {
            let _ = writeln!(s, "{v:.16e}");
        }
    }
    s
}

/// Encodes a problem as BAL bytes, bzip2-compressed when `compress`.
///
/// # Errors
/// Compression I/O errors (none in practice).
///
/// # Panics
/// As [`format_bal`].
pub fn encode_bal(problem: &Problem<BalCamera>, compress: bool) -> std::io::Result<Vec<u8>> {
    let text = format_bal(problem);
    if !compress {
        return Ok(text.into_bytes());
    }
    let mut enc = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::best());
    enc.write_all(text.as_bytes())?;
    enc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "2 2 3\n0 0 1.5 -2.5\n1 0 3.0 4.0\n1 1 -1e1 2e-1\n\
        0.1\n0.2\n0.3\n1\n2\n3\n500\n-0.1\n0.01\n\
        0\n0\n0\n0\n0\n-5\n400\n0\n0\n\
        1\n2\n-3\n0.5\n0.25\n-4\n";

    fn err_line(text: &str) -> (usize, BalErrorKind) {
        match parse_bal(text) {
            Err(BalError::Parse { line, kind }) => (line, kind),
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn parses_and_round_trips_bit_exactly() {
        let p = parse_bal(GOOD).unwrap();
        assert_eq!(
            (p.cameras.len(), p.points.len(), p.observations.len()),
            (2, 2, 3)
        );
        assert_eq!(p.observations[2].pixel, Vector2::new(-10.0, 0.2));
        assert_eq!(p.intrinsics[0].params, vec![500.0, -0.1, 0.01]);
        assert_eq!(p.points[1].p_world, Vector3::new(0.5, 0.25, -4.0));
        let back = parse_bal(&format_bal(&p)).unwrap();
        assert_eq!(back.points, p.points);
        assert_eq!(back.intrinsics, p.intrinsics);
        for (a, b) in back.poses.iter().zip(&p.poses) {
            assert!(a.T_ref_world.minus(&b.T_ref_world).norm() < 1e-15);
        }
        // bzip2 round trip, detected by magic.
        let bytes = encode_bal(&p, true).unwrap();
        assert!(bytes.starts_with(b"BZh"));
        assert_eq!(decode_bal(&bytes).unwrap().points, p.points);
    }

    #[test]
    fn malformed_input_names_the_line() {
        // Truncated inside the points.
        let cut = &GOOD[..GOOD.len() - 3];
        let (line, kind) = err_line(cut);
        assert!(matches!(kind, BalErrorKind::Truncated { .. }), "{kind:?}");
        assert_eq!(line, cut.lines().count());
        // Not a number (observation x on line 3).
        let (line, kind) = err_line(&GOOD.replace("3.0 4.0", "3.O 4.0"));
        assert_eq!(line, 3);
        assert!(matches!(kind, BalErrorKind::NotANumber { .. }));
        // NaN (line 4).
        let (line, kind) = err_line(&GOOD.replace("-1e1", "nan"));
        assert_eq!(line, 4);
        assert!(matches!(kind, BalErrorKind::NonFinite { .. }));
        // Index out of range (line 4: point 7 of 2).
        let (line, kind) = err_line(&GOOD.replace("1 1 -1e1", "1 7 -1e1"));
        assert_eq!(line, 4);
        assert!(matches!(
            kind,
            BalErrorKind::IndexOutOfRange {
                value: 7,
                len: 2,
                ..
            }
        ));
        // Wrong counts: one observation too many claimed → the data runs out.
        let (_, kind) = err_line(&GOOD.replacen("2 2 3", "2 2 4", 1));
        assert!(matches!(
            kind,
            BalErrorKind::NotANumber { .. } | BalErrorKind::Truncated { .. }
        ));
        // Too few claimed → trailing data.
        let (line, kind) = err_line(&GOOD.replacen("2 2 3", "2 1 3", 1));
        assert!(
            matches!(
                kind,
                BalErrorKind::IndexOutOfRange { .. } | BalErrorKind::TrailingData { .. }
            ),
            "{kind:?} at {line}"
        );
        // Absurd counts do not allocate.
        let (line, kind) = err_line("99999999999 1 1\n");
        assert_eq!(line, 1);
        assert!(matches!(kind, BalErrorKind::BadCount(_)));
        // Negative count.
        let (line, _) = err_line("-2 1 1\n");
        assert_eq!(line, 1);
        assert!(parse_bal("").is_err());
        assert!(decode_bal(b"BZh9garbage").is_err());
        assert!(decode_bal(&[0xff, 0xfe, 0x00]).is_err());
    }

    #[test]
    fn a_huge_rotation_vector_is_refused_with_its_line() {
        // Found by the fuzz target: finite tokens whose rotation is NaN formatted as "NaN".
        let text = "1 1 1\n0 0 1 2\n1e300\n0\n0\n0 0 0\n500 0 0\n0 0 -5\n";
        match parse_bal(text) {
            Err(BalError::Parse {
                line: 5,
                kind: BalErrorKind::InvalidRotation { camera: 0 },
            }) => {}
            other => panic!("expected an invalid-rotation error on line 5, got {other:?}"),
        }
    }

    #[test]
    fn never_panics_on_mutated_input() {
        // A small deterministic fuzz: every truncation and many single-byte mutations.
        for n in 0..GOOD.len() {
            let _ = parse_bal(&GOOD[..n]);
        }
        let bytes = GOOD.as_bytes();
        let subs = [b'x', b'-', b'9', b' ', b'\n', b'.', b'e', b'0'];
        for i in 0..bytes.len() {
            for &c in &subs {
                let mut m = bytes.to_vec();
                m[i] = c;
                let _ = decode_bal(&m);
            }
        }
    }

    #[test]
    fn reads_the_shared_dubrovnik_problem_when_present() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/bal/dubrovnik-3-7-pre.txt.bz2");
        if !path.exists() {
            return;
        }
        let p = read_bal(&path).unwrap();
        assert_eq!(
            (p.cameras.len(), p.points.len(), p.observations.len()),
            (3, 7, 19)
        );
    }
}
