//! The relation-based SLAM error of Kümmerle et al. 2009 ("On measuring the accuracy of SLAM
//! algorithms", Autonomous Robots 27(4):387–407), 2D, equal to
//! `../shared/bench/laser/metric.py` (its defaults: nearest-stamp matching within 1e-4 s,
//! relation `δ = x_i⁻¹ ⊕ x_j`).
//!
//! For each relation (t_i, t_j, δ*): δ from the trajectory poses nearest to t_i and t_j,
//! `trans = ‖δ.xy − δ*.xy‖` (m), `rot = |wrap(δ.θ − δ*.θ)|` (deg); reported as mean ±
//! population std of the absolute and squared errors, maxima, coverage. Relations whose
//! stamps have no pose within the tolerance are counted and left out (compare with published
//! numbers only at 100 % coverage).
//!
//! Failure modes: a malformed relations line is an error naming file and line; an empty
//! trajectory or duplicate stamps are errors (as in `metric.py`).

use std::path::Path;

use super::{Pose2, wrap_angle};

/// One ground-truth relation: the pose at `t_j` in the frame of the pose at `t_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// First stamp, s.
    pub t_i: f64,
    /// Second stamp, s.
    pub t_j: f64,
    /// `T_i_j`.
    pub delta: Pose2,
}

/// Errors of the metric.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricError {
    /// A relations file line is malformed (file, 1-based line, what).
    #[error("{path}:{line}: {message}")]
    Parse {
        /// File.
        path: String,
        /// Line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The trajectory is empty or has duplicate stamps.
    #[error("trajectory: {0}")]
    Trajectory(String),
}

/// Parses a `.relations` file: `t_i t_j x y z roll pitch yaw` (z, roll, pitch ignored).
///
/// # Errors
/// Unreadable file, fewer than 8 columns or a non-number ([`MetricError::Parse`]).
pub fn read_relations(path: &Path) -> Result<Vec<Relation>, MetricError> {
    let label = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| MetricError::Parse {
        path: label.clone(),
        line: 0,
        message: format!("cannot read: {e}"),
    })?;
    parse_relations(&text, &label)
}

/// Parses the text of a `.relations` file (`label` names it in errors).
///
/// # Errors
/// As [`read_relations`].
pub fn parse_relations(text: &str, label: &str) -> Result<Vec<Relation>, MetricError> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let s = line.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        let err = |message: String| MetricError::Parse {
            path: label.to_string(),
            line: k + 1,
            message,
        };
        let f: Vec<&str> = s.split_whitespace().collect();
        if f.len() < 8 {
            return Err(err(format!(
                "need 8 columns t1 t2 x y z roll pitch yaw, got {}",
                f.len()
            )));
        }
        let num = |i: usize| {
            f[i].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "column {} = {:?} is not a finite number",
                        i + 1,
                        f[i]
                    ))
                })
        };
        out.push(Relation {
            t_i: num(0)?,
            t_j: num(1)?,
            delta: Pose2::new(num(2)?, num(3)?, num(7)?),
        });
    }
    Ok(out)
}

/// The summary `metric.py` prints.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RelationError {
    /// Relations in the file.
    pub relations: usize,
    /// Relations whose two stamps matched a pose.
    pub matched: usize,
    /// matched / relations.
    pub coverage: f64,
    /// Mean absolute translational error, m.
    pub trans_abs_mean: f64,
    /// Its population std, m.
    pub trans_abs_std: f64,
    /// Mean squared translational error, m².
    pub trans_sq_mean: f64,
    /// Its std, m².
    pub trans_sq_std: f64,
    /// Largest translational error, m.
    pub trans_max: f64,
    /// Mean absolute rotational error, deg.
    pub rot_abs_mean_deg: f64,
    /// Its std, deg.
    pub rot_abs_std_deg: f64,
    /// Mean squared rotational error, deg².
    pub rot_sq_mean_deg2: f64,
    /// Largest rotational error, deg.
    pub rot_max_deg: f64,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Scores a trajectory (`(timestamp, pose)` per scan, any order) against relations, matching
/// each relation stamp to the nearest trajectory stamp within `tol_s`.
///
/// # Errors
/// An empty trajectory or duplicate stamps.
pub fn evaluate(
    trajectory: &[(f64, Pose2)],
    relations: &[Relation],
    tol_s: f64,
) -> Result<RelationError, MetricError> {
    if trajectory.is_empty() {
        return Err(MetricError::Trajectory("no poses".into()));
    }
    let mut traj = trajectory.to_vec();
    traj.sort_by(|a, b| a.0.total_cmp(&b.0));
    if traj.windows(2).any(|w| w[0].0 == w[1].0) {
        return Err(MetricError::Trajectory("duplicate timestamps".into()));
    }
    let nearest = |t: f64| -> Option<&Pose2> {
        let k = traj.partition_point(|p| p.0 < t);
        let lo = k.saturating_sub(1);
        let hi = k.min(traj.len() - 1);
        let pick = if (traj[lo].0 - t).abs() <= (traj[hi].0 - t).abs() {
            lo
        } else {
            hi
        };
        ((traj[pick].0 - t).abs() <= tol_s).then_some(&traj[pick].1)
    };
    let (mut et, mut er) = (Vec::new(), Vec::new());
    for r in relations {
        let (Some(pi), Some(pj)) = (nearest(r.t_i), nearest(r.t_j)) else {
            continue;
        };
        let d = pi.between(pj);
        et.push((d.x - r.delta.x).hypot(d.y - r.delta.y));
        er.push(wrap_angle(d.theta - r.delta.theta).abs().to_degrees());
    }
    let sq = |v: &[f64]| v.iter().map(|x| x * x).collect::<Vec<_>>();
    let (tm, ts) = mean_std(&et);
    let (tsm, tss) = mean_std(&sq(&et));
    let (rm, rs) = mean_std(&er);
    let (rsm, _) = mean_std(&sq(&er));
    let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
    Ok(RelationError {
        relations: relations.len(),
        matched: et.len(),
        coverage: if relations.is_empty() {
            0.0
        } else {
            et.len() as f64 / relations.len() as f64
        },
        trans_abs_mean: tm,
        trans_abs_std: ts,
        trans_sq_mean: tsm,
        trans_sq_std: tss,
        trans_max: max(&et),
        rot_abs_mean_deg: rm,
        rot_abs_std_deg: rs,
        rot_sq_mean_deg2: rsm,
        rot_max_deg: max(&er),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_on_exact_relations_and_a_known_local_error() {
        let traj: Vec<(f64, Pose2)> = (0..50)
            .map(|k| {
                let t = k as f64 * 0.1;
                (100.0 + t, Pose2::new(t.cos() * 3.0, t.sin(), 0.3 * t))
            })
            .collect();
        let rel: Vec<Relation> = (0..40)
            .map(|k| Relation {
                t_i: traj[k].0,
                t_j: traj[k + 7].0 + 5e-5,
                delta: traj[k].1.between(&traj[k + 7].1),
            })
            .collect();
        let e = evaluate(&traj, &rel, 1e-4).unwrap();
        assert_eq!((e.matched, e.coverage), (40, 1.0));
        assert!(e.trans_abs_mean < 1e-12 && e.rot_abs_mean_deg < 1e-9);
        // Shift pose 20 by 0.2 m along its own x and turn it by 2°: that relation shows it.
        let mut bad = traj.clone();
        let p = bad[20].1;
        bad[20].1 = p.compose(&Pose2::new(0.2, 0.0, 2f64.to_radians()));
        let one = [Relation {
            t_i: traj[19].0,
            t_j: traj[20].0,
            delta: traj[19].1.between(&traj[20].1),
        }];
        let e = evaluate(&bad, &one, 1e-4).unwrap();
        assert!((e.trans_abs_mean - 0.2).abs() < 1e-9 && (e.rot_abs_mean_deg - 2.0).abs() < 1e-9);
        // Out of tolerance: unmatched.
        let far = [Relation {
            t_i: traj[0].0 + 5e-3,
            ..one[0]
        }];
        assert_eq!(evaluate(&traj, &far, 1e-4).unwrap().matched, 0);
        assert!(evaluate(&[], &one, 1e-4).is_err());
        assert!(evaluate(&[traj[0], traj[0]], &one, 1e-4).is_err());
    }

    #[test]
    fn relations_file_errors_name_the_line() {
        let r = parse_relations("# c\n1 2 0.5 0 0 0 0 0.1\n", "f").unwrap();
        assert_eq!(r[0].delta, Pose2::new(0.5, 0.0, 0.1));
        let e = parse_relations("1 2 3\n", "f").unwrap_err();
        assert!(e.to_string().starts_with("f:1: need 8 columns"), "{e}");
        let e = parse_relations("\n1 2 x 0 0 0 0 0\n", "f").unwrap_err();
        assert!(e.to_string().contains("f:2: column 3"), "{e}");
    }
}
