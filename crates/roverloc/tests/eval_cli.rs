//! End-to-end tests of `roverloc eval` (issue 10 item 4): a hand-made KITTI pair with a known
//! drift through `--json`, the table, a TUM pair with timestamps, and bad inputs naming the
//! file and line with exit code 1.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

mod common;
use common::run_json;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A planar curve, 1 m a pose; `scale` stretches the translations. KITTI rows.
fn kitti(n: usize, scale: f64) -> String {
    let mut s = String::new();
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        let (c, si) = (yaw.cos(), yaw.sin());
        s.push_str(&format!(
            "{c:e} {:e} 0 {:e} {si:e} {c:e} 0 {:e} 0 0 1 {:e}\n",
            -si,
            scale * x,
            scale * y,
            scale * 0.01 * i as f64
        ));
        yaw += 0.02 * (i as f64 * 0.05).sin();
        x += yaw.cos();
        y += yaw.sin();
    }
    s
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn json_and_table_on_a_known_scale_drift() {
    let dir = scratch("kitti");
    let gt = write(&dir, "gt.txt", &kitti(250, 1.0));
    let est = write(&dir, "est.txt", &kitti(250, 1.01));
    let v = run_json(
        bin()
            .args(["eval", "--gt"])
            .arg(&gt)
            .arg("--est")
            .arg(&est)
            .args(["--json", "--rpe-deltas", "1,10,300", "--out"])
            .arg(dir.join("report.json")),
    );
    assert_eq!(v["poses"], 250);
    // 1 % long: Sim(3) removes it (scale 1/1.01), and t_err ≈ 1 % (chord / L ≲ 1).
    assert!(v["ate_sim3"]["error_m"]["rmse"].as_f64().unwrap() < 1e-9);
    assert!((v["ate_sim3"]["scale"].as_f64().unwrap() - 1.0 / 1.01).abs() < 1e-12);
    let t = v["kitti_drift"]["t_err_pct"].as_f64().unwrap();
    assert!(t > 0.95 && t < 1.02, "{t}");
    assert!(v["kitti_drift"]["r_err_deg_per_100m"].as_f64().unwrap() < 1e-5);
    assert_eq!(v["rpe"][2]["delta_m"], 300.0);
    assert_eq!(v["rpe"][2]["skipped"], "GT path shorter than 1.1 x delta");
    assert!(v["rpe"][1]["stats"]["pairs"].as_u64().unwrap() > 200);
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(file["ate_se3"], v["ate_se3"]);

    let out = bin()
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--est")
        .arg(&est)
        .args(["--align", "sim3"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("KITTI drift (100..800 m): t_err 0.000 %"),
        "{text}"
    );
    assert!(
        text.contains("relative metrics on: Sim(3)-aligned estimate"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tum_pair_is_associated_by_time() {
    let dir = scratch("tum");
    let mut g = String::from("# t tx ty tz qx qy qz qw\n");
    let mut e = String::new();
    for i in 0..40 {
        let t = 10.0 + 0.1 * i as f64;
        let (x, y) = ((0.1 * i as f64).cos(), (0.1 * i as f64).sin());
        g.push_str(&format!("{t} {x} {y} {} 0 0 0 1\n", 0.01 * i as f64));
        // 4 ms late, and every other pose only.
        if i % 2 == 0 {
            e.push_str(&format!(
                "{} {x} {y} {} 0 0 0 1\n",
                t + 0.004,
                0.01 * i as f64
            ));
        }
    }
    let v = run_json(
        bin()
            .args(["eval", "--format", "tum", "--json", "--gt"])
            .arg(write(&dir, "gt.tum", &g))
            .arg("--est")
            .arg(write(&dir, "est.tum", &e)),
    );
    assert_eq!(v["poses"], 20);
    assert!(v["ate_se3"]["error_m"]["rmse"].as_f64().unwrap() < 1e-12);
    assert!(v["kitti_drift_short"].is_null() && v["kitti_drift"].is_null());
    // Beyond --max-diff: no match, a clear error.
    let out = bin()
        .args(["eval", "--format", "tum", "--max-diff", "0.001", "--gt"])
        .arg(dir.join("gt.tum"))
        .arg("--est")
        .arg(dir.join("est.tum"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no matching timestamps within 0.001 s"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_files_name_file_and_line() {
    let dir = scratch("bad");
    let gt = write(&dir, "gt.txt", &kitti(20, 1.0));
    let mut rows = kitti(20, 1.0);
    rows = rows.replacen('\n', "\n1 0 0 nan 0 1 0 0 0 0 1 0\n", 3);
    let bad = write(&dir, "bad.txt", &rows);
    let out = bin()
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--est")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.txt:2: field 4 (tx) is not finite"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    let short = write(&dir, "short.txt", &kitti(19, 1.0));
    let out = bin()
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--est")
        .arg(&short)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("counts differ (gt 20, est 19)"));
    let out = bin()
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--est")
        .arg(&gt)
        .args(["--align", "sim4"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}
