//! `roverloc laser` end to end: on a part of the MIT CSAIL log in `../shared/data/laser`
//! (skipped with a message when absent), scored by the relation metric, with and without the
//! odometry and with loop closure; on a simulated two-lap log with known truth; and its errors
//! on bad logs (file and line named, no output left behind).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use roverloc_nav::laser::Pose2;
use roverloc_nav::laser::simulate::{Room, ray_cast_ranges};

mod common;
use common::{run_json, shared_data};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roverloc-laser-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The `timestamp x y theta` lines of a trajectory file.
fn read_trajectory(path: &Path) -> Vec<[f64; 4]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            assert_eq!(v.len(), 4, "{l}");
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

#[test]
fn csail_part_is_tracked_with_and_without_odometry_and_with_loop_closure() {
    let Some(dir) = shared_data("laser") else {
        return;
    };
    let out = temp_dir("csail");
    let traj = out.join("t.txt");
    for extra in [&[][..], &["--no-odometry"][..], &["--loop-closure"][..]] {
        let v = run_json(
            bin()
                .arg("laser")
                .arg(dir.join("mit-csail.clf.xz"))
                .arg("--out")
                .arg(&traj)
                .arg("--relations")
                .arg(dir.join("mit-csail.relations"))
                .args(["--max-scans", "700", "--json"])
                .args(extra),
        );
        println!("{extra:?}: {}", v["metric"]);
        assert_eq!(v["scans"], 700);
        let m = &v["metric"];
        // Relations among the first 700 scans only (379); measured 0.023 m, 0.33° (the
        // whole log: 0.028 m; small_gicp 0.659 m).
        assert!(m["matched"].as_u64().unwrap() > 300, "{m}");
        assert!(
            m["trans_abs_mean"].as_f64().unwrap() < 0.05,
            "{extra:?}: {m}"
        );
        assert!(
            m["rot_abs_mean_deg"].as_f64().unwrap() < 0.6,
            "{extra:?}: {m}"
        );
        assert!(v["real_time_factor"].as_f64().unwrap() > 0.0);
        assert_eq!(v["loop_closure"].is_null(), extra != ["--loop-closure"]);
        let rows = read_trajectory(&traj);
        assert_eq!(rows.len(), 700);
        assert!(out.join("t.map.png").is_file());
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// A CARMEN log of two laps around the simulated room, with odometry whose heading drifts.
fn simulated_log(truth: &[Pose2]) -> String {
    let room = Room::l_shaped_with_pillars();
    let mut text = String::from("# simulated: two laps\n");
    let mut odo = truth[0];
    for (k, p) in truth.iter().enumerate() {
        if k > 0 {
            let d = truth[k - 1].between(p);
            odo = odo.compose(&Pose2::new(1.02 * d.x, d.y, d.theta + 0.003));
        }
        let ranges: Vec<String> = ray_cast_ranges(&room, p, 361, 30.0)
            .into_iter()
            .map(|r| format!("{:.3}", r.unwrap_or(81.83)))
            .collect();
        let t = 100.0 + 0.2 * k as f64;
        let _ = writeln!(
            text,
            "FLASER 361 {} {o} {o} {t:.3} sim {t:.3}",
            ranges.join(" "),
            o = format_args!("{:.6} {:.6} {:.6}", odo.x, odo.y, odo.theta),
        );
    }
    text
}

#[test]
fn simulated_laps_follow_the_truth() {
    let lap: Vec<Pose2> = (0..80)
        .map(|k| {
            let a = k as f64 / 80.0 * std::f64::consts::TAU;
            Pose2::new(
                2.0 + 1.6 * a.cos(),
                0.6 + 0.9 * a.sin(),
                a + std::f64::consts::FRAC_PI_2,
            )
        })
        .collect();
    let truth: Vec<Pose2> = lap.iter().chain(&lap).copied().collect();
    let dir = temp_dir("sim");
    let log = dir.join("sim.clf");
    std::fs::write(&log, simulated_log(&truth)).unwrap();
    for extra in [&[][..], &["--no-odometry"][..], &["--loop-closure"][..]] {
        let traj = dir.join("t.txt");
        let v = run_json(
            bin()
                .arg("laser")
                .arg(&log)
                .arg("--out")
                .arg(&traj)
                .arg("--json")
                .args(extra),
        );
        let rows = read_trajectory(&traj);
        assert_eq!(rows.len(), truth.len());
        // The map frame is the first logged pose, which is the true one here.
        let worst = rows
            .iter()
            .zip(&truth)
            .map(|(r, p)| (r[1] - p.x).hypot(r[2] - p.y))
            .fold(0.0, f64::max);
        println!("{extra:?}: worst {worst} m; {}", v["loop_closure"]);
        assert!(worst < 0.05, "{extra:?}: worst {worst} m");
        assert!((rows[5][0] - 101.0).abs() < 1e-9);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_logs_are_clear_errors_and_leave_no_output() {
    let dir = temp_dir("bad");
    let traj = dir.join("t.txt");
    let run = |log: &Path| {
        let out = bin()
            .arg("laser")
            .arg(log)
            .arg("--out")
            .arg(&traj)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(!traj.exists(), "no trajectory after a failure");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let log = dir.join("bad.clf");
    std::fs::write(&log, "# ok\nFLASER 3 1.0 2.0\n").unwrap();
    let e = run(&log);
    assert!(e.contains("bad.clf:2") && e.contains("FLASER"), "{e}");
    std::fs::write(&log, "# only comments\nPARAM x 1 h 1\n").unwrap();
    let e = run(&log);
    assert!(e.contains("no laser scans"), "{e}");
    let e = run(&dir.join("missing.clf"));
    assert!(e.contains("missing.clf"), "{e}");
    // Scans of NaN, inf and max-range readings only: run, nothing matched, no panic.
    std::fs::write(
        &log,
        "FLASER 3 nan inf 81.83 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 nan inf 81.83 0.1 0 0 0.1 0 0 2.0 h 2.0\n",
    )
    .unwrap();
    let v = run_json(
        bin()
            .arg("laser")
            .arg(&log)
            .arg("--out")
            .arg(&traj)
            .arg("--json"),
    );
    assert_eq!(v["scans"], 2);
    assert_eq!(v["stats"]["matched"], 0);
    assert_eq!(read_trajectory(&traj).len(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}
