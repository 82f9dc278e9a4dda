//! Golden tests of [`evaluate`] on hand-made trajectories, error paths, and the ORB-SLAM2
//! KITTI 00 numbers on the shared trajectory files (skipped with a message when absent).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use roverloc_geom::lie::{Se3, So3};

use super::*;
use crate::trajectory_io::{
    TrajectoryFormat, kitti_text, parse_trajectory, read_trajectory, tum_text,
};

/// A planar S-curve with a little climb, 1 m between poses, heading along the tangent.
fn s_curve(n: usize) -> Vec<Se3> {
    let mut p = Vector3::zeros();
    let mut yaw: f64 = 0.0;
    (0..n)
        .map(|i| {
            let T = Se3::new(So3::exp(&Vector3::new(0.0, 0.0, yaw)), p);
            yaw += 0.03 * (i as f64 * 0.02).sin();
            p += Vector3::new(yaw.cos(), yaw.sin(), 0.01);
            T
        })
        .collect()
}

fn traj(poses: &[Se3], timed: bool) -> Trajectory {
    let format = if timed {
        TrajectoryFormat::Tum
    } else {
        TrajectoryFormat::Kitti
    };
    let text = if timed {
        let times: Vec<f64> = (0..poses.len()).map(|i| 100.0 + 0.1 * i as f64).collect();
        tum_text(&times, poses)
    } else {
        kitti_text(poses)
    };
    parse_trajectory(&text, Path::new("mem"), format).unwrap()
}

#[test]
fn identity_gives_zeros() {
    let gt = traj(&s_curve(300), false);
    let r = evaluate(&gt, &gt, &EvalOptions::default()).unwrap();
    assert_eq!(r.poses, 300);
    assert!(r.ate_se3.error_m.rmse < 1e-12 && r.ate_sim3.error_m.rmse < 1e-12);
    assert!((r.ate_sim3.scale - 1.0).abs() < 1e-12);
    for e in &r.rpe {
        let s = e.stats.unwrap();
        assert!(s.trans_m.rmse < 1e-12 && s.rot_deg.rmse < 1e-6, "{e:?}");
    }
    let k = r.kitti_drift.as_ref().unwrap();
    assert!(k.comparable_to_leaderboard && k.segments > 0);
    assert!(k.t_err_pct < 1e-12 && k.r_err_deg_per_100m < 1e-6);
    assert!(r.kitti_drift_short.is_none());
    assert!((r.start_end.est_m - r.start_end.gt_m).abs() < 1e-12);
}

#[test]
fn rigid_offset_is_removed_by_the_alignment() {
    let poses = s_curve(300);
    let off = Se3::new(
        So3::exp(&Vector3::new(0.1, -0.2, 1.3)),
        Vector3::new(50.0, -20.0, 3.0),
    );
    let moved: Vec<Se3> = poses.iter().map(|T| off * *T).collect();
    let r = evaluate(
        &traj(&poses, true),
        &traj(&moved, true),
        &EvalOptions::default(),
    )
    .unwrap();
    assert!(r.ate_se3.error_m.rmse < 1e-9, "{:?}", r.ate_se3);
    for e in &r.rpe {
        let s = e.stats.unwrap();
        assert!(s.trans_m.rmse < 1e-9 && s.rot_deg.rmse < 1e-6, "{e:?}");
    }
    let k = r.kitti_drift.unwrap();
    assert!(k.t_err_pct < 1e-9 && k.r_err_deg_per_100m < 1e-5, "{k:?}");
}

#[test]
fn known_scale_drift_and_sim3_alignment() {
    // A 2 % long estimate: t_err of every segment is 2 % of its chord over L; the rotations
    // are exact. Sim(3) alignment removes it all (ATE 0, scale 1/1.02), and with scale_align
    // the drift vanishes too.
    let poses = s_curve(300);
    let long: Vec<Se3> = poses
        .iter()
        .map(|T| Se3::new(T.rotation, T.translation * 1.02))
        .collect();
    let (gt, est) = (traj(&poses, false), traj(&long, false));
    let r = evaluate(&gt, &est, &EvalOptions::default()).unwrap();
    let pg: Vec<Vector3<f64>> = poses.iter().map(|T| T.translation).collect();
    let d = rpe::accumulated_distances(&pg);
    let mut expect = vec![];
    for first in (0..300).step_by(10) {
        for len in KITTI_LENGTHS_M {
            if let Some(last) = (first..300).find(|&j| d[j] > d[first] + len) {
                expect.push(0.02 * (pg[last] - pg[first]).norm() / len);
            }
        }
    }
    let k = r.kitti_drift.as_ref().unwrap();
    assert_eq!(k.segments, expect.len());
    let mean = 100.0 * expect.iter().sum::<f64>() / expect.len() as f64;
    assert!(
        (k.t_err_pct - mean).abs() < 1e-9 * mean,
        "{} {mean}",
        k.t_err_pct
    );
    assert!(k.r_err_deg_per_100m < 1e-5);
    assert!(r.ate_sim3.error_m.rmse < 1e-9);
    assert!((r.ate_sim3.scale - 1.0 / 1.02).abs() < 1e-12);
    assert!(r.ate_se3.error_m.rmse > 0.5);
    let opts = EvalOptions {
        scale_align: true,
        ..EvalOptions::default()
    };
    let r = evaluate(&gt, &est, &opts).unwrap();
    assert!(r.kitti_drift.unwrap().t_err_pct < 1e-9);
    assert!(r.relative_metrics_on.starts_with("Sim(3)"));
}

#[test]
fn short_sequences_get_the_short_variant_and_skipped_deltas() {
    let poses = s_curve(60); // 59 m
    let gt = traj(&poses, false);
    let r = evaluate(&gt, &gt, &EvalOptions::default()).unwrap();
    assert!(r.kitti_drift.is_none());
    let s = r.kitti_drift_short.unwrap();
    assert!(!s.comparable_to_leaderboard && s.segments > 0);
    assert!(r.rpe[0].stats.is_some() && r.rpe[1].stats.is_some());
    assert_eq!(
        r.rpe[2].skipped.as_deref(),
        Some("GT path shorter than 1.1 x delta")
    );
    // 1 m apart poses, δ = 0.5 m: no pair within ±10 %.
    let opts = EvalOptions {
        rpe_deltas_m: vec![0.5],
        ..EvalOptions::default()
    };
    let r = evaluate(&gt, &gt, &opts).unwrap();
    assert!(
        r.rpe[0]
            .skipped
            .as_deref()
            .unwrap()
            .starts_with("no pose pairs")
    );
}

#[test]
fn closed_loop_start_end_distance() {
    // A circle of 100 poses; the estimate's last pose is 0.5 m off.
    let poses: Vec<Se3> = (0..=100)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 100.0;
            Se3::new(
                So3::exp(&Vector3::new(0.0, 0.0, a)),
                Vector3::new(20.0 * a.sin(), 20.0 * (1.0 - a.cos()), 0.0),
            )
        })
        .collect();
    let mut est = poses.clone();
    est[100].translation += Vector3::new(0.3, 0.4, 0.0);
    let r = evaluate(
        &traj(&poses, false),
        &traj(&est, false),
        &EvalOptions::default(),
    )
    .unwrap();
    assert!(r.start_end.closed_loop);
    assert!(r.start_end.gt_m < 1e-9);
    assert!((r.start_end.est_m - 0.5).abs() < 1e-9);
}

#[test]
fn errors_never_panic() {
    let poses = s_curve(50);
    let kitti = traj(&poses, false);
    let tum = traj(&poses, true);
    assert!(matches!(
        evaluate(&kitti, &tum, &EvalOptions::default()),
        Err(EvalError::MixedTiming)
    ));
    assert!(matches!(
        evaluate(&kitti, &traj(&poses[..49], false), &EvalOptions::default()),
        Err(EvalError::CountMismatch { gt: 50, est: 49 })
    ));
    let shifted: Vec<f64> = (0..50).map(|i| 500.0 + i as f64).collect();
    let late = parse_trajectory(
        &tum_text(&shifted, &poses),
        Path::new("mem"),
        TrajectoryFormat::Tum,
    )
    .unwrap();
    let e = evaluate(&tum, &late, &EvalOptions::default()).unwrap_err();
    assert!(matches!(e, EvalError::NoMatches { .. }), "{e}");
    let two = traj(&poses[..2], false);
    assert!(matches!(
        evaluate(&two, &two, &EvalOptions::default()),
        Err(EvalError::TooFew {
            needed: 3,
            got: 2,
            ..
        })
    ));
    let line: Vec<Se3> = (0..20)
        .map(|i| Se3::new(So3::identity(), Vector3::new(i as f64, 0.0, 0.0)))
        .collect();
    let line = traj(&line, false);
    assert!(matches!(
        evaluate(&line, &line, &EvalOptions::default()),
        Err(EvalError::Alignment(_))
    ));
    let bad = EvalOptions {
        max_diff_s: f64::NAN,
        ..EvalOptions::default()
    };
    assert!(matches!(
        evaluate(&tum, &tum, &bad),
        Err(EvalError::Options(_))
    ));
    // A partial match is evaluated, with a warning.
    let mut times: Vec<f64> = (0..50).map(|i| 100.0 + 0.1 * i as f64).collect();
    for t in times.iter_mut().skip(40) {
        *t += 0.05;
    }
    let part = parse_trajectory(
        &tum_text(&times, &poses),
        Path::new("mem"),
        TrajectoryFormat::Tum,
    )
    .unwrap();
    let r = evaluate(&tum, &part, &EvalOptions::default()).unwrap();
    assert_eq!(r.poses, 40);
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("40 pose pairs within 0.01 s, of at most 50")),
        "{:?}",
        r.warnings
    );
}

fn trajectories_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/vo/trajectories/evo_testdata");
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("SKIP: shared trajectories {} not found", dir.display());
        None
    }
}

#[test]
fn orb_slam2_kitti_00_matches_the_published_row_and_evo() {
    let Some(dir) = trajectories_dir() else {
        return;
    };
    let gt = read_trajectory(&dir.join("KITTI_00_gt.txt"), TrajectoryFormat::Kitti).unwrap();
    let est = read_trajectory(&dir.join("KITTI_00_ORB.txt"), TrajectoryFormat::Kitti).unwrap();
    let r = evaluate(&gt, &est, &EvalOptions::default()).unwrap();
    let k = r.kitti_drift.as_ref().unwrap();
    // The printed precision of the ORB-SLAM2 paper / bench/vo/README.md …
    assert_eq!(format!("{:.3}", k.t_err_pct), "0.700");
    assert_eq!(format!("{:.3}", k.r_err_deg_per_100m), "0.253");
    assert_eq!(format!("{:.3}", r.ate_se3.error_m.rmse), "1.303");
    // … and evo / score.py's full numbers (bench/vo/score.sh, evo 1.38.1, 2026-12-13).
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
    assert!(close(k.t_err_pct, 0.69972866259531), "{}", k.t_err_pct);
    assert!(
        close(k.r_err_deg_per_100m, 0.2533157026588242),
        "{}",
        k.r_err_deg_per_100m
    );
    assert_eq!(k.segments, 3283);
    assert!(close(r.ate_se3.error_m.rmse, 1.303449714565045));
    assert!(close(r.ate_sim3.error_m.rmse, 0.937709073611404));
    assert!(close(r.ate_sim3.scale, 1.0046980764526638));
    let rpe10 = r.rpe[1].stats.unwrap();
    assert_eq!(rpe10.pairs, 4533);
    assert!(close(rpe10.trans_m.rmse, 0.23076404868596026));
    assert!(
        close(rpe10.rot_deg.rmse, 0.6953184959588955),
        "{}",
        rpe10.rot_deg.rmse
    );
    assert_eq!(r.rpe[0].stats.unwrap().pairs, 1838);
}

#[test]
fn kitti_gt_file_against_itself_via_matrix_io() {
    // The shared KITTI GT of sequence 04 (271 poses) read back equals itself: zeros.
    let Some(dir) = trajectories_dir() else {
        return;
    };
    let f = dir.join("../kitti_gt_poses/04.txt");
    let gt = read_trajectory(&f, TrajectoryFormat::Kitti).unwrap();
    let r = evaluate(&gt, &gt, &EvalOptions::default()).unwrap();
    // A nearly straight drive: the rotation about the road is the ill-conditioned part
    // (evo: 6.5e-14 m; nalgebra's SVD-based Umeyama: 1.1e-6 m).
    println!("KITTI 04 onto itself: ATE {:e} m", r.ate_se3.error_m.rmse);
    assert!(r.ate_se3.error_m.rmse < 1e-12, "{:?}", r.ate_se3);
    assert!(r.kitti_drift.unwrap().t_err_pct < 1e-9);
}
