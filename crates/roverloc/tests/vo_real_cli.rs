//! The real-data VO checks in `../shared/data/vo` (skipped with a message when the folder is
//! absent): `roverloc bench msl-rotation` on the Curiosity drive frames, `roverloc bench
//! kitti-pnp` and `roverloc vo` (scored by `roverloc eval`) on the KITTI 06 excerpt; and
//! their errors on bad input.

use std::path::PathBuf;
use std::process::Command;

mod common;
use common::{run_json, shared_data};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

#[test]
fn image_rotations_agree_with_the_onboard_attitude() {
    let Some(dir) = shared_data("vo/msl_curiosityvo_sol0555") else {
        return;
    };
    let v = run_json(
        bin()
            .args(["bench", "msl-rotation", "--json", "--data"])
            .arg(&dir),
    );
    let s = &v["summary"];
    println!("{s}");
    assert_eq!(s["frames"], 41);
    assert_eq!(s["pairs"], 40);
    assert_eq!(s["failed"], 0);
    // Measured 0.063° median, 0.103° p90 (one near-degenerate turn in place at 3°), for
    // rotations of 1° median and up to 20°.
    let median = s["median_difference_deg"].as_f64().unwrap();
    assert!(median < 0.1, "median {median}°");
    assert!(s["p90_difference_deg"].as_f64().unwrap() < 0.2);
    let pairs = v["pairs"].as_array().unwrap();
    assert!(pairs.iter().all(|p| p["inliers"].as_u64().unwrap() >= 50));
}

#[test]
fn bad_folders_are_clear_errors() {
    let dir = std::env::temp_dir().join(format!("roverloc-msl-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = |d: &PathBuf| {
        let out = bin()
            .args(["bench", "msl-rotation", "--data"])
            .arg(d)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&dir);
    assert!(e.contains("too few"), "{e}");
    // Labels without images, and a label that is not one.
    std::fs::write(dir.join("A1.LBL"), "PDS_VERSION_ID = PDS3\nEND\n").unwrap();
    std::fs::write(dir.join("B1.LBL"), "PDS_VERSION_ID = PDS3\nEND\n").unwrap();
    let e = run(&dir);
    assert!(e.contains("A1.LBL"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pnp_methods_on_tracked_kitti_points() {
    let Some(dir) = shared_data("vo/kitti_06_f000-050") else {
        return;
    };
    let v = run_json(
        bin()
            .args(["bench", "kitti-pnp", "--json", "--max-pairs", "3", "--data"])
            .arg(&dir),
    );
    let s = &v["summary"];
    println!("{s}");
    assert_eq!(s["pairs"], 3);
    assert_eq!(s["skipped"], 0);
    let m = &s["methods"];
    let rep = |k: &str| m[k]["mean_reprojection_px"].as_f64().unwrap();
    // Measured on all 50 pairs: PLD 0.69 px, the ML-refined methods 0.695, EPnP 0.99, DLT
    // 2.1; rotation errors against KITTI's poses 0.04–0.05° (DLT 0.16°); on these first 3
    // pairs 0.68 px and 0.13–0.14°.
    for k in ["pld", "pld_ml", "epnp_ml", "sqpnp_ml", "mlpnp", "default"] {
        assert!(rep(k) < 1.0, "{k}: {} px", rep(k));
        assert_eq!(m[k]["failed"], 0, "{k}");
        let rot = m[k]["mean_rotation_error_deg"].as_f64().unwrap();
        assert!(rot < 0.3, "{k}: {rot}°");
    }
    assert!(rep("pld") <= rep("epnp"));
    assert!(rep("pld") <= rep("dlt"));
}

#[test]
fn a_bad_kitti_calibration_names_the_file_and_line() {
    let dir = std::env::temp_dir().join(format!("roverloc-kitti-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("calib.txt"),
        "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP1: 1 0 x\n",
    )
    .unwrap();
    let out = bin()
        .args(["bench", "kitti-pnp", "--data"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("calib.txt") && e.contains("line 2") && e.contains("`x`"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn vo_on_the_first_kitti_frames_scored_by_eval() {
    let Some(dir) = shared_data("vo/kitti_06_f000-050") else {
        return;
    };
    let tmp = std::env::temp_dir().join(format!("roverloc-vo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    // The ground truth of the first 8 frames, scored by `roverloc eval`.
    let gt_all = std::fs::read_to_string(dir.join("poses.txt")).unwrap();
    let gt = tmp.join("gt.txt");
    let first: Vec<&str> = gt_all.lines().take(8).collect();
    std::fs::write(&gt, first.join("\n") + "\n").unwrap();
    for mode in ["local-ba", "f2f"] {
        let est = tmp.join(format!("est-{mode}.txt"));
        let v = run_json(
            bin()
                .args(["vo", "--max-frames", "8", "--json", "--mode", mode, "--out"])
                .arg(&est)
                .arg(&dir),
        );
        assert_eq!(v["frames"], 8);
        assert_eq!(v["lost"], 0);
        assert_eq!(v["mode"], mode);
        let keyframes = v["keyframes"].as_u64().unwrap();
        assert!(
            (mode == "f2f") == (keyframes == 0),
            "{mode}: {keyframes} keyframes"
        );
        let text = std::fs::read_to_string(&est).unwrap();
        assert_eq!(text.lines().count(), 8);
        let r = run_json(
            bin()
                .args(["eval", "--json", "--gt"])
                .arg(&gt)
                .arg("--est")
                .arg(&est),
        );
        let ate = r["ate_se3"]["error_m"]["rmse"].as_f64().unwrap();
        println!("{mode}: ATE over 8 frames (~8 m): {ate} m");
        // Measured on all 51 frames: local BA 0.035 m (0.79 % drift over 10–50 m), frame to
        // frame 0.20 m (1.5 %); 8 frames a few cm.
        assert!(ate < 0.1, "{mode}: ATE {ate} m");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// `--mode svo` (seed 004's essential-matrix baseline) on the first KITTI frames: every frame
/// has a motion from both cameras, and the scales μ, λ are the metric step lengths (the
/// ground truth moves 1.19–1.21 m per frame here).
#[test]
fn svo_on_the_first_kitti_frames_has_metric_scales() {
    let Some(dir) = shared_data("vo/kitti_06_f000-050") else {
        return;
    };
    let est = std::env::temp_dir().join(format!("roverloc-svo-{}.txt", std::process::id()));
    let v = run_json(
        bin()
            .args([
                "vo",
                "--max-frames",
                "6",
                "--json",
                "--mode",
                "svo",
                "--out",
            ])
            .arg(&est)
            .arg(&dir),
    );
    assert_eq!(v["mode"], "svo");
    assert_eq!(v["frames"], 6);
    assert_eq!(v["lost"], 0);
    assert_eq!(std::fs::read_to_string(&est).unwrap().lines().count(), 6);
    let _ = std::fs::remove_file(&est);
    let frames = v["per_frame"].as_array().unwrap();
    assert!(frames[0]["mu"].is_null());
    for f in &frames[1..] {
        // Measured on frames 1–5: μ 1.05–1.17 m, |λ − μ| ≤ 0.04 m, ~450 inliers per camera.
        let (mu, lambda) = (f["mu"].as_f64().unwrap(), f["lambda"].as_f64().unwrap());
        assert!((0.9..1.4).contains(&mu), "{f}");
        assert!((lambda - mu).abs() < 0.1, "{f}");
        assert_eq!(f["svo_used"], "both", "{f}");
        assert!(f["inliers_left"].as_u64().unwrap() > 200, "{f}");
    }
}

/// The EuRoC excerpt (10 raw frames, the MAV still on the ground, ~2 mm of motion): read,
/// rectified and tracked; the body trajectory in TUM against the Vicon ground truth. A
/// loader and zero-motion check, not a drift number (the data's README says as much).
#[test]
fn vo_on_the_euroc_excerpt_stays_put() {
    let Some(dir) = shared_data("vo/euroc_v1_01_easy_10f") else {
        return;
    };
    let tmp = std::env::temp_dir().join(format!("roverloc-vo-euroc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let est = tmp.join("est.txt");
    let v = run_json(
        bin()
            .args(["vo", "--format", "euroc", "--json", "--out"])
            .arg(&est)
            .arg(&dir),
    );
    assert_eq!(v["frames"], 10);
    assert_eq!(v["lost"], 0);
    let text = std::fs::read_to_string(&est).unwrap();
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows.len(), 10);
    assert_eq!(
        rows[0].split_whitespace().count(),
        8,
        "TUM rows by default for EuRoC"
    );
    assert!(rows[0].starts_with("1403715274.31"), "{}", rows[0]);
    let r = run_json(
        bin()
            .args(["eval", "--json", "--format", "tum", "--gt"])
            .arg(dir.join("groundtruth_tum.txt"))
            .arg("--est")
            .arg(&est),
    );
    let ate = r["ate_se3"]["error_m"]["rmse"].as_f64().unwrap();
    // Measured 0.8 mm.
    assert!(ate < 0.005, "ATE {ate} m");
    // A missing calibration file is named.
    let bad = tmp.join("bad");
    std::fs::create_dir_all(bad.join("mav0/cam0")).unwrap();
    let out = bin()
        .args(["vo", "--format", "euroc", "--out"])
        .arg(tmp.join("x.txt"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("cam0/sensor.yaml"), "{e}");
    assert!(!tmp.join("x.txt").exists());
    let _ = std::fs::remove_dir_all(&tmp);
}
