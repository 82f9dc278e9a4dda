//! CARMEN log reader: `FLASER`, `ROBOTLASER1` and `ODOM` messages of a `.clf` text log
//! (plain or `.xz`), in **file order**.
//!
//! Problem: the classic 2D laser SLAM logs (Intel, MIT CSAIL, ACES, FR079, FR clinic) are CARMEN
//! text logs, one message per line; the Kümmerle et al. 2009 relations refer to the
//! `ipc_timestamp` of each laser message. Method: a line-by-line tokenizer, fields as the
//! CARMEN logger writes them (`../shared/bench/laser/README.md`, "CARMEN log fields used"):
//!
//! ```text
//! FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta ipc_ts host logger_ts
//! ROBOTLASER1 type start_angle fov res max_range accuracy remission_mode n r_1 … r_n
//!             m rem_1 … rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta
//!             tv rv forward_safety side_safety turn_axis ipc_ts host logger_ts
//! ODOM x y theta tv rv accel ipc_ts host logger_ts
//! ```
//!
//! FLASER stores no beam geometry: 180/181 beams are 1° apart, 360/361 beams 0.5°, otherwise
//! π/(n−1); the beams are centred on the laser x axis, counter-clockwise, beam 0 rightmost
//! (angle_k = (k − (n−1)/2)·res), as `carmen.py` does. Other message types (PARAM, SYNC,
//! RAWLASER…) and `#` comments are skipped.
//!
//! Conventions: the log's planar frame (x, y in metres, θ in radians counter-clockwise);
//! `odom_pose` is the robot's wheel-odometry pose `T_odom_robot` = (x, y, θ), `laser_pose`
//! the laser pose the logger wrote (odometry composed with the laser mount). Ranges are kept
//! as read, including NaN, ±inf and the sensor's no-return value (81.83 m in Intel):
//! [`LaserScan::points`] drops what is not a usable return.
//!
//! Order: the Intel time stamps go backwards 631 times, and its odometry is continuous only in
//! file order, so the reader never sorts.
//!
//! Failure modes: every malformed line is a [`CarmenError`] naming the file, the line and the
//! field (a truncated message, a count that does not fit the line, a number that does not
//! parse, a non-finite pose or time stamp); a truncated or corrupt `.xz` stream is an error
//! too. Nothing panics on any input (a fuzz target, `fuzz/fuzz_targets/carmen_parser.rs`,
//! exercises [`parse_carmen`]).

use std::io::BufRead;
use std::path::{Path, PathBuf};

/// A CARMEN log error: file, 1-based line (0 when not tied to a line) and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}: {message}", path.display())]
pub struct CarmenError {
    /// The log file (or a label such as `<memory>`).
    pub path: PathBuf,
    /// 1-based line number; 0 for whole-file problems (unreadable, bad compression).
    pub line: usize,
    /// What is wrong, naming the message type and field.
    pub message: String,
}

/// A planar pose (x, y in metres, θ in radians counter-clockwise) as written in the log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogPose {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// θ, rad.
    pub theta: f64,
}

/// Which message a scan came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaserMessage {
    /// The old front-laser message (no geometry stored).
    Flaser,
    /// The newer message with explicit geometry and laser mount.
    RobotLaser1,
}

/// One laser scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScan {
    /// `ipc_timestamp`, s (the relations refer to it).
    pub timestamp: f64,
    /// Ranges as logged, m (may hold NaN, inf, or the sensor's no-return value).
    pub ranges: Vec<f64>,
    /// Angle of beam 0 in the laser frame, rad (counter-clockwise from the laser x axis).
    pub start_angle: f64,
    /// Angle between consecutive beams, rad.
    pub angle_increment: f64,
    /// The sensor's maximum range when the message states it (ROBOTLASER1), m.
    pub max_range: Option<f64>,
    /// The laser pose as logged (odometry ⊕ mount).
    pub laser_pose: LogPose,
    /// The robot's wheel-odometry pose at scan time.
    pub odom_pose: LogPose,
    /// Which message type.
    pub message: LaserMessage,
    /// 1-based line of the message in the log.
    pub line: usize,
}

/// One `ODOM` message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomMessage {
    /// `ipc_timestamp`, s.
    pub timestamp: f64,
    /// Odometry pose.
    pub pose: LogPose,
    /// Translational velocity, m/s.
    pub tv: f64,
    /// Rotational velocity, rad/s.
    pub rv: f64,
    /// 1-based line of the message in the log.
    pub line: usize,
}

/// A laser or odometry message, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum CarmenMessage {
    /// A laser scan (index into [`CarmenLog::scans`]).
    Laser(usize),
    /// An odometry message (index into [`CarmenLog::odometry`]).
    Odom(usize),
}

/// A parsed log: scans and odometry messages in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CarmenLog {
    /// Laser scans in file order.
    pub scans: Vec<LaserScan>,
    /// ODOM messages in file order.
    pub odometry: Vec<OdomMessage>,
    /// The interleaving of the two, in file order.
    pub order: Vec<CarmenMessage>,
    /// Lines of other message types that were skipped.
    pub skipped_lines: usize,
}

impl CarmenLog {
    /// Span of the scan time stamps (max − min), s; 0 for fewer than two scans.
    pub fn duration_s(&self) -> f64 {
        let (lo, hi) = self
            .scans
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.timestamp), hi.max(s.timestamp))
            });
        if self.scans.len() < 2 { 0.0 } else { hi - lo }
    }

    /// Whether any ODOM message or any non-zero odometry pose in the scans exists.
    pub fn has_odometry(&self) -> bool {
        !self.odometry.is_empty()
            || self
                .scans
                .iter()
                .any(|s| s.odom_pose != self.scans[0].odom_pose)
    }
}

impl LaserScan {
    /// Angle of beam `k` in the laser frame, rad.
    pub fn angle(&self, k: usize) -> f64 {
        self.start_angle + self.angle_increment * k as f64
    }

    /// The usable returns as points `p_laser` (x forward, y left, m): finite ranges with
    /// `min_range < r < max_range` (and below the message's own maximum range, when stated).
    pub fn points(&self, min_range: f64, max_range: f64) -> Vec<[f64; 2]> {
        let limit = self.max_range.map_or(max_range, |m| m.min(max_range));
        self.ranges
            .iter()
            .enumerate()
            .filter(|&(_, &r)| r.is_finite() && r > min_range && r < limit)
            .map(|(k, &r)| {
                let a = self.angle(k);
                [r * a.cos(), r * a.sin()]
            })
            // A beam angle that overflowed (absurd ROBOTLASER1 geometry) gives no point.
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .collect()
    }
}

/// FLASER beam spacing by beam count (as `carmen.py`): 180/181 → 1°, 360/361 → 0.5°, else
/// π/(n−1) (0 for a single beam).
pub fn flaser_angle_increment(n: usize) -> f64 {
    match n {
        180 | 181 => 1f64.to_radians(),
        360 | 361 => 0.5f64.to_radians(),
        0 | 1 => 0.0,
        _ => std::f64::consts::PI / (n - 1) as f64,
    }
}

/// Reads a CARMEN log (`.xz` by extension or by its magic bytes; plain text otherwise).
///
/// # Errors
/// The file cannot be read or decompressed, or a line is malformed ([`CarmenError`]).
pub fn read_carmen(path: &Path) -> Result<CarmenLog, CarmenError> {
    let whole = |message: String| CarmenError {
        path: path.to_path_buf(),
        line: 0,
        message,
    };
    let raw = std::fs::read(path).map_err(|e| whole(format!("cannot read: {e}")))?;
    const XZ_MAGIC: &[u8] = &[0xFD, b'7', b'z', b'X', b'Z', 0x00];
    let text = if raw.starts_with(XZ_MAGIC) {
        let mut out = Vec::with_capacity(raw.len() * 8);
        lzma_rs::xz_decompress(&mut std::io::BufReader::new(raw.as_slice()), &mut out)
            .map_err(|e| whole(format!("xz stream truncated or corrupt: {e}")))?;
        out
    } else if path.extension().is_some_and(|e| e == "xz") {
        return Err(whole("not an xz stream (no xz magic bytes)".into()));
    } else {
        raw
    };
    parse_carmen(text.as_slice(), path)
}

/// Parses a CARMEN log from a reader; `path` only labels the errors.
///
/// # Errors
/// A malformed line or invalid UTF-8 ([`CarmenError`] with the line).
pub fn parse_carmen(reader: impl BufRead, path: &Path) -> Result<CarmenLog, CarmenError> {
    let mut log = CarmenLog::default();
    for (i, line) in reader.split(b'\n').enumerate() {
        let n = i + 1;
        let err = |message: String| CarmenError {
            path: path.to_path_buf(),
            line: n,
            message,
        };
        let bytes = line.map_err(|e| err(format!("cannot read: {e}")))?;
        let text = std::str::from_utf8(&bytes).map_err(|_| err("not valid UTF-8".into()))?;
        let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        let Some(&kind) = tokens.first() else {
            continue;
        };
        if kind.starts_with('#') {
            continue;
        }
        let mut f = Fields {
            kind,
            tokens: &tokens,
            next: 1,
        };
        match kind {
            "FLASER" => {
                let scan = parse_flaser(&mut f, n).map_err(err)?;
                log.order.push(CarmenMessage::Laser(log.scans.len()));
                log.scans.push(scan);
            }
            "ROBOTLASER1" => {
                let scan = parse_robotlaser1(&mut f, n).map_err(err)?;
                log.order.push(CarmenMessage::Laser(log.scans.len()));
                log.scans.push(scan);
            }
            "ODOM" => {
                let odom = parse_odom(&mut f, n).map_err(err)?;
                log.order.push(CarmenMessage::Odom(log.odometry.len()));
                log.odometry.push(odom);
            }
            _ => log.skipped_lines += 1,
        }
    }
    Ok(log)
}

/// A cursor over one line's tokens that names the field in its errors.
struct Fields<'a> {
    kind: &'a str,
    tokens: &'a [&'a str],
    next: usize,
}

impl<'a> Fields<'a> {
    fn token(&mut self, field: &str) -> Result<&'a str, String> {
        let t = self.tokens.get(self.next).ok_or_else(|| {
            format!(
                "{}: line ends before field `{field}` (field {}, the line has {})",
                self.kind,
                self.next,
                self.tokens.len() - 1
            )
        })?;
        self.next += 1;
        Ok(t)
    }

    /// Any f64, NaN and inf included (ranges).
    fn any_f64(&mut self, field: &str) -> Result<f64, String> {
        let t = self.token(field)?;
        t.parse::<f64>()
            .map_err(|_| format!("{}: field `{field}` = {t:?} is not a number", self.kind))
    }

    /// A finite f64 (poses, angles, time stamps).
    fn finite(&mut self, field: &str) -> Result<f64, String> {
        let v = self.any_f64(field)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!(
                "{}: field `{field}` = {v} is not finite",
                self.kind
            ))
        }
    }

    /// A count that must fit in the rest of the line (`per_item` tokens each, `after` more).
    fn count(&mut self, field: &str, after: usize) -> Result<usize, String> {
        let t = self.token(field)?;
        let n: usize = t.parse().map_err(|_| {
            format!(
                "{}: field `{field}` = {t:?} is not a non-negative integer",
                self.kind
            )
        })?;
        let left = self.tokens.len() - self.next;
        if n.checked_add(after).is_none_or(|need| need > left) {
            return Err(format!(
                "{}: `{field}` = {n} but only {left} fields follow (need {n} + {after}); truncated line?",
                self.kind
            ));
        }
        Ok(n)
    }

    fn pose(&mut self, prefix: &str) -> Result<LogPose, String> {
        Ok(LogPose {
            x: self.finite(&format!("{prefix}x"))?,
            y: self.finite(&format!("{prefix}y"))?,
            theta: self.finite(&format!("{prefix}theta"))?,
        })
    }

    fn ranges(&mut self, n: usize) -> Result<Vec<f64>, String> {
        (0..n)
            .map(|k| self.any_f64(&format!("range[{k}]")))
            .collect()
    }

    /// `ipc_timestamp ipc_hostname logger_timestamp`: returns the ipc stamp.
    fn tail(&mut self) -> Result<f64, String> {
        let t = self.finite("ipc_timestamp")?;
        self.token("ipc_hostname")?;
        self.finite("logger_timestamp")?;
        Ok(t)
    }
}

fn parse_flaser(f: &mut Fields, line: usize) -> Result<LaserScan, String> {
    let n = f.count("num_readings", 9)?;
    let ranges = f.ranges(n)?;
    let laser_pose = f.pose("")?;
    let odom_pose = f.pose("odom_")?;
    let timestamp = f.tail()?;
    let inc = flaser_angle_increment(n);
    Ok(LaserScan {
        timestamp,
        start_angle: -0.5 * (n.saturating_sub(1)) as f64 * inc,
        angle_increment: inc,
        ranges,
        max_range: None,
        laser_pose,
        odom_pose,
        message: LaserMessage::Flaser,
        line,
    })
}

fn parse_robotlaser1(f: &mut Fields, line: usize) -> Result<LaserScan, String> {
    f.token("laser_type")?;
    let start_angle = f.finite("start_angle")?;
    f.finite("fov")?;
    let angle_increment = f.finite("angular_resolution")?;
    let max_range = f.any_f64("maximum_range")?;
    f.any_f64("accuracy")?;
    f.token("remission_mode")?;
    let n = f.count("num_readings", 1)?;
    let ranges = f.ranges(n)?;
    let m = f.count("num_remissions", 14)?;
    for k in 0..m {
        f.any_f64(&format!("remission[{k}]"))?;
    }
    let laser_pose = f.pose("laser_")?;
    let odom_pose = f.pose("robot_")?;
    for field in ["tv", "rv", "forward_safety_dist", "side_safety_dist"] {
        f.any_f64(field)?;
    }
    f.any_f64("turn_axis")?;
    let timestamp = f.tail()?;
    Ok(LaserScan {
        timestamp,
        ranges,
        start_angle,
        angle_increment,
        max_range: (max_range.is_finite() && max_range > 0.0).then_some(max_range),
        laser_pose,
        odom_pose,
        message: LaserMessage::RobotLaser1,
        line,
    })
}

fn parse_odom(f: &mut Fields, line: usize) -> Result<OdomMessage, String> {
    let pose = f.pose("")?;
    let tv = f.finite("tv")?;
    let rv = f.finite("rv")?;
    f.any_f64("accel")?;
    let timestamp = f.tail()?;
    Ok(OdomMessage {
        timestamp,
        pose,
        tv,
        rv,
        line,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<CarmenLog, CarmenError> {
        parse_carmen(text.as_bytes(), Path::new("test.clf"))
    }

    const GOLDEN: &str = "# a comment\n\
PARAM robot_length 0.5 nohost 0.0\n\
ODOM 0.1 0.2 0.3 0.5 0.1 0.0 100.5 nohost 100.5\n\
FLASER 4 1.0 2.0 81.83 nan 0.1 0.2 0.3 0.4 0.5 0.6 100.25 nohost 100.26\n\
\n\
ROBOTLASER1 0 -1.5 3.0 1.0 50.0 0.01 0 3 1.5 inf 2.5 1 7.0 0.2 0.0 0.0 0.0 0.0 0.1 0.0 0.0 0.0 0.0 0.0 90.0 nohost 90.1\n";

    #[test]
    fn golden_lines_parse_in_file_order() {
        let log = parse(GOLDEN).unwrap();
        assert_eq!(log.scans.len(), 2);
        assert_eq!(log.odometry.len(), 1);
        assert_eq!(log.skipped_lines, 1);
        assert_eq!(
            log.order,
            vec![
                CarmenMessage::Odom(0),
                CarmenMessage::Laser(0),
                CarmenMessage::Laser(1)
            ]
        );
        let o = &log.odometry[0];
        assert_eq!((o.pose.x, o.pose.y, o.pose.theta), (0.1, 0.2, 0.3));
        assert_eq!((o.tv, o.rv, o.timestamp, o.line), (0.5, 0.1, 100.5, 3));
        let s = &log.scans[0];
        assert_eq!(s.message, LaserMessage::Flaser);
        assert_eq!(s.line, 4);
        assert_eq!(s.timestamp, 100.25);
        assert_eq!(&s.ranges[..3], &[1.0, 2.0, 81.83]);
        assert!(s.ranges[3].is_nan());
        assert_eq!(
            s.laser_pose,
            LogPose {
                x: 0.1,
                y: 0.2,
                theta: 0.3
            }
        );
        assert_eq!(
            s.odom_pose,
            LogPose {
                x: 0.4,
                y: 0.5,
                theta: 0.6
            }
        );
        // 4 beams: π/3 apart, centred on the laser x axis.
        let inc = std::f64::consts::PI / 3.0;
        assert!((s.angle_increment - inc).abs() < 1e-15);
        assert!((s.angle(0) + 1.5 * inc).abs() < 1e-15);
        assert!((s.angle(3) - 1.5 * inc).abs() < 1e-15);
        // No-return (≥ max range) and NaN dropped.
        let p = s.points(0.1, 50.0);
        assert_eq!(p.len(), 2);
        assert!((p[0][0] - (-1.5 * inc).cos()).abs() < 1e-12);
        // Time stamps go backwards: kept in file order.
        let r = &log.scans[1];
        assert_eq!(r.message, LaserMessage::RobotLaser1);
        assert_eq!(r.timestamp, 90.0);
        assert_eq!(r.max_range, Some(50.0));
        assert_eq!((r.start_angle, r.angle_increment), (-1.5, 1.0));
        assert!(r.ranges[1].is_infinite());
        assert_eq!(r.laser_pose.x, 0.2);
        assert_eq!(r.odom_pose.x, 0.0);
        assert_eq!(r.points(0.1, 80.0).len(), 2);
        assert!((log.duration_s() - 10.25).abs() < 1e-12);
    }

    #[test]
    fn flaser_geometry_matches_carmen_py() {
        assert!((flaser_angle_increment(180) - 1f64.to_radians()).abs() < 1e-15);
        assert!((flaser_angle_increment(361) - 0.5f64.to_radians()).abs() < 1e-15);
        let text = format!(
            "FLASER 180 {} 0 0 0 0 0 0 1.0 h 1.0\n",
            vec!["1.0"; 180].join(" ")
        );
        let s = &parse(&text).unwrap().scans[0];
        assert!((s.angle(0) + 89.5f64.to_radians()).abs() < 1e-12);
        assert!((s.angle(179) - 89.5f64.to_radians()).abs() < 1e-12);
    }

    fn error_of(text: &str) -> CarmenError {
        parse(text).unwrap_err()
    }

    #[test]
    fn malformed_lines_name_line_and_field() {
        let e = error_of("# c\nFLASER 4 1 2 3\n");
        assert_eq!(e.line, 2);
        assert!(
            e.message.contains("num_readings") && e.message.contains("truncated"),
            "{e}"
        );
        assert!(e.to_string().starts_with("test.clf:2: FLASER"), "{e}");
        let e = error_of("FLASER x 1 2\n");
        assert!(e.message.contains("`num_readings` = \"x\""), "{e}");
        let e = error_of("FLASER 2 1.0 abc 0 0 0 0 0 0 1 h 1\n");
        assert!(e.message.contains("range[1]"), "{e}");
        let e = error_of("FLASER 1 1.0 0 nan 0 0 0 0 1 h 1\n");
        assert!(
            e.message.contains("`y`") && e.message.contains("not finite"),
            "{e}"
        );
        let e = error_of("FLASER 1 1.0 0 0 0 0 0 0 inf h 1\n");
        assert!(e.message.contains("ipc_timestamp"), "{e}");
        let e = error_of("ODOM 1 2 3 4 5 6 7 h\n");
        assert!(e.message.contains("logger_timestamp"), "{e}");
        let e = error_of("ODOM 1 2 3\n");
        assert!(e.message.contains("`tv`"), "{e}");
        let e = error_of("FLASER 99999999999999999999999 1\n");
        assert!(e.message.contains("num_readings"), "{e}");
        let e = error_of("FLASER 18446744073709551615 1\n");
        assert!(e.message.contains("truncated"), "{e}");
        let e = error_of("ROBOTLASER1 0 0 3 1 50 0 0 2 1 1 5 1\n");
        assert!(e.message.contains("num_remissions"), "{e}");
        let e = parse_carmen(&b"FLASER \xff\n"[..], Path::new("x")).unwrap_err();
        assert!(e.message.contains("UTF-8"), "{e}");
    }

    #[test]
    fn empty_and_comment_only_logs_are_empty() {
        let log = parse("").unwrap();
        assert!(log.scans.is_empty() && log.odometry.is_empty());
        assert_eq!(parse("# x\n\n  \n").unwrap().scans.len(), 0);
        assert_eq!(log.duration_s(), 0.0);
    }

    #[test]
    fn empty_scan_and_all_max_range_give_no_points() {
        let log = parse(
            "FLASER 0 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 81.83 81.83 81.83 0 0 0 0 0 0 2.0 h 2.0\n",
        )
        .unwrap();
        assert!(log.scans[0].points(0.1, 50.0).is_empty());
        assert!(log.scans[1].points(0.1, 50.0).is_empty());
    }

    /// Seeded mutations of the golden lines (truncations, tokens replaced by NaN, inf, huge or
    /// garbage values, lines dropped or doubled): every one parses or fails with an error, and
    /// whatever parses gives finite points (the in-tree companion of `fuzz/carmen_parser`).
    #[test]
    fn mutated_logs_parse_or_fail_cleanly() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let lines: Vec<&str> = GOLDEN.lines().collect();
        let junk = [
            "nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "-1",
            "0",
            "99999999999",
            "x",
            "",
            "3.5e400",
        ];
        let (mut ok, mut err) = (0, 0);
        for _ in 0..3000 {
            let mut out = Vec::new();
            for l in &lines {
                if rng.random_bool(0.1) {
                    continue;
                }
                let mut toks: Vec<String> = l.split(' ').map(str::to_owned).collect();
                for _ in 0..rng.random_range(0..3) {
                    let k = rng.random_range(0..toks.len());
                    toks[k] = junk[rng.random_range(0..junk.len())].to_owned();
                }
                if rng.random_bool(0.2) {
                    let keep = rng.random_range(0..=toks.len());
                    toks.truncate(keep);
                }
                let line = toks.join(" ");
                if rng.random_bool(0.1) {
                    out.push(line.clone());
                }
                out.push(line);
            }
            match parse(&out.join("\n")) {
                Ok(log) => {
                    ok += 1;
                    for s in &log.scans {
                        assert!(
                            s.points(0.1, 50.0)
                                .iter()
                                .all(|p| p[0].is_finite() && p[1].is_finite())
                        );
                    }
                }
                Err(e) => {
                    err += 1;
                    assert!(e.line >= 1 && !e.message.is_empty());
                }
            }
        }
        assert!(ok > 100 && err > 100, "ok {ok}, err {err}");
    }

    #[test]
    fn truncated_xz_is_an_error_not_a_panic() {
        let dir = std::env::temp_dir().join(format!("roverloc-carmen-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.clf.xz");
        std::fs::write(&p, [0xFD, b'7', b'z', b'X', b'Z', 0x00, 0x00, 0x04, 1, 2]).unwrap();
        let e = read_carmen(&p).unwrap_err();
        assert_eq!(e.line, 0);
        assert!(e.message.contains("xz"), "{e}");
        std::fs::write(&p, b"FLASER 0 0 0 0 0 0 0 1 h 1\n").unwrap();
        let e = read_carmen(&p).unwrap_err();
        assert!(e.message.contains("magic"), "{e}");
        let e = read_carmen(&dir.join("missing.clf")).unwrap_err();
        assert!(e.message.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
