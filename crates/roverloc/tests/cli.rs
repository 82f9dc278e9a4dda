//! End-to-end tests of the `roverloc` binary: batch solving with bad input, the demo's
//! determinism and headline result, and help output.

use std::path::PathBuf;
use std::process::Command;

use serde_json::{Value, json};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A similarity problem line with exact data: dst = s R src + t, R = rotation about z by 0.3.
fn problem_line(id: &str) -> String {
    let (c, s_) = (0.3f64.cos(), 0.3f64.sin());
    let scale = 1.2;
    let t = [0.5, -1.0, 2.0];
    let src: Vec<[f64; 3]> = (0..10)
        .map(|i| {
            let f = i as f64;
            [(f * 0.9).sin() * 3.0, (f * 1.7).cos() * 2.0, 5.0 + f * 0.4]
        })
        .collect();
    let dst: Vec<[f64; 3]> = src
        .iter()
        .map(|p| {
            [
                scale * (c * p[0] - s_ * p[1]) + t[0],
                scale * (s_ * p[0] + c * p[1]) + t[1],
                scale * p[2] + t[2],
            ]
        })
        .collect();
    let eye = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]];
    json!({
        "id": id, "type": "similarity", "config": "test", "level": "n10", "format_version": 1,
        "points_src": src, "points_dst": dst,
        "cov_src": vec![eye; 10], "cov_dst": vec![eye; 10], "noise_model": "isotropic",
    })
    .to_string()
}

#[test]
fn solve_similarity_answers_good_lines_and_names_bad_ones() {
    let dir = scratch("solve");
    let problems = dir.join("problems.jsonl");
    let nan_line = problem_line("c").replacen("5.0]", "NaN]", 1);
    let text = format!(
        "{}\n{{\"id\": \"b\", \"type\": \n{}\n",
        problem_line("a"),
        nan_line
    );
    std::fs::write(&problems, text).unwrap();
    let out = dir.join("results.jsonl");
    let run = bin()
        .args(["solve", "similarity", "--problems"])
        .arg(&problems)
        .arg("--out")
        .arg(&out)
        .args(["--method", "wtls", "--json", "--min-time-ms", "0"])
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("problems.jsonl:2: field `(line)`: invalid JSON"),
        "{stderr}"
    );
    assert!(
        stderr.contains("problems.jsonl:3: field `points_src[0][2]`: NaN or infinite value"),
        "{stderr}"
    );
    let lines: Vec<Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["id"], "a");
    assert!((lines[0]["s"].as_f64().unwrap() - 1.2).abs() < 1e-9);
    assert!((lines[0]["R"][0][1].as_f64().unwrap() + 0.3f64.sin()).abs() < 1e-9);
    assert!(lines[1]["R"].is_null() && lines[1]["error"].is_string());
    assert_eq!(lines[2]["id"], "c");
    assert!(lines[2]["R"].is_null());
    let summary: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(summary["problems"], 3);
    assert_eq!(summary["malformed_lines"], 2);
}

#[test]
fn solve_similarity_missing_file_is_a_clear_error() {
    let dir = scratch("missing");
    let run = bin()
        .args(["solve", "similarity", "--problems"])
        .arg(dir.join("nope.jsonl"))
        .arg("--out")
        .arg(dir.join("r.jsonl"))
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.starts_with("error: cannot open problem file") && stderr.contains("nope.jsonl"),
        "{stderr}"
    );
    assert!(!dir.join("r.jsonl").exists());
}

fn demo(dir: &std::path::Path, seed: &str) -> Value {
    // Two stations (the default three are sized for CI's release run).
    let run = bin()
        .args(["demo", "--stations", "2", "--seed", seed, "--json", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let printed: Value = serde_json::from_slice(&run.stdout).unwrap();
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        printed["relative_localization_error_pct"],
        written["relative_localization_error_pct"]
    );
    written
}

#[test]
fn demo_on_rendered_stations_is_deterministic_and_adjust_localize_read_its_data_set() {
    let (da, db) = (scratch("demo-a"), scratch("demo-b"));
    let a = demo(&da, "3");
    let b = demo(&db, "3");
    for key in [
        "seed",
        "stations",
        "path_length_m",
        "relative_localization_error_pct",
        "navcam_position_error_mm",
        "navcam_angle_error_deg",
        "legs",
    ] {
        assert_eq!(a[key], b[key], "{key} differs between identical runs");
    }
    for m in ["wtls", "umeyama"] {
        let v = a["relative_localization_error_pct"][m].as_f64().unwrap();
        assert!(v.is_finite() && v >= 0.0, "{m}: {v}");
    }
    let pos = &a["navcam_position_error_mm"];
    let ang = &a["navcam_angle_error_deg"];
    for m in ["classical_tr", "proposed"] {
        assert!(
            pos[m].as_f64().is_some() && ang[m].as_f64().is_some(),
            "{m}"
        );
    }
    // BA+Geometry needs the Hazcam link; the key is there (null when no station had it).
    assert!(pos.get("ba_geometry").is_some() && ang.get("ba_geometry").is_some());
    // The joint-angle pseudo-observations improve on the joint chain alone.
    assert!(
        ang["proposed"].as_f64().unwrap() < ang["classical_tr"].as_f64().unwrap(),
        "{ang}"
    );
    // `adjust` and `localize` on the demo's data set.
    let st = |k: &str| da.join("dataset/stations").join(k);
    let run = bin()
        .arg("adjust")
        .arg(st("000"))
        .arg("--out")
        .arg(da.join("adj"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(
        v["methods"]["proposed"]["pairs"].as_array().unwrap().len(),
        5
    );
    assert!(
        v["errors"]["proposed"]["mean_position_error_mm"]
            .as_f64()
            .is_some()
    );
    assert!(da.join("adj/tie_points.csv").is_file());
    let run = bin()
        .arg("localize")
        .arg(st("000"))
        .arg(st("001"))
        .arg("--out")
        .arg(da.join("loc"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(v["legs"].as_array().unwrap().len(), 1);
    assert!(v["evaluation"]["relative_localization_error_pct"]["wtls"].is_number());
    assert!(da.join("loc/trajectory_wtls.tum").is_file());
    // Telemetry out of range: the error names the file and the field.
    let bad = scratch("bad-station");
    for e in std::fs::read_dir(st("000")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), bad.join(e.file_name())).unwrap();
    }
    std::fs::copy(da.join("dataset/rig.toml"), bad.join("rig.toml")).unwrap();
    let text = std::fs::read_to_string(bad.join("station.toml")).unwrap();
    let text = text.replacen("joint_angles_rad = [", "joint_angles_rad = [7.0, ", 1);
    std::fs::write(bad.join("station.toml"), text).unwrap();
    let run = bin()
        .arg("adjust")
        .arg(&bad)
        .arg("--out")
        .arg(bad.join("o"))
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("station.toml") && stderr.contains("navcam_pair[0].joint_angles_rad"),
        "{stderr}"
    );
}

#[test]
fn demo_rejects_bad_arguments() {
    let run = bin().args(["demo", "--stations", "1"]).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&run.stderr).contains("--stations must be at least 2"));
}

#[test]
fn help_lists_the_subcommands() {
    let run = bin().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&run.stdout);
    for sub in ["demo", "solve"] {
        assert!(text.contains(sub), "{text}");
    }
}

#[test]
fn rig_show_round_trips_through_camera_project() {
    let dir = scratch("rig");
    let run = bin().args(["rig", "show"]).output().unwrap();
    assert!(run.status.success());
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, &run.stdout).unwrap();
    let pts = dir.join("pts.csv");
    std::fs::write(&pts, "x,y,z\n0,0,5\n1,0.5,10\n0,0,-1\n").unwrap();
    let out = dir.join("px.csv");
    let run = bin()
        .args(["camera", "project", "--camera", "navcam_l", "--model"])
        .arg(&rig)
        .arg("--points")
        .arg(&pts)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows[0], "u,v");
    assert_eq!(rows[1], "511.5,511.5");
    let f = 512.0 / 23.45f64.to_radians().tan();
    let uv: Vec<f64> = rows[2].split(',').map(|x| x.parse().unwrap()).collect();
    assert!((uv[0] - (511.5 + f * 0.1)).abs() < 1e-9 && (uv[1] - (511.5 + f * 0.05)).abs() < 1e-9);
    assert_eq!(
        rows[3], "nan,nan",
        "a point behind the camera is not projectable"
    );
    // An unknown camera name is a clear error naming the rig file.
    let run = bin()
        .args(["camera", "project", "--camera", "pancam", "--model"])
        .arg(&rig)
        .arg("--points")
        .arg(&pts)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&run.stderr).contains("no camera `pancam`"));
}

#[test]
fn sim_rejects_a_bad_scene_and_writes_nothing() {
    let dir = scratch("sim-bad");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, "[sun]\nelevation_deg = \"high\"\n").unwrap();
    let out = dir.join("out");
    let run = bin()
        .args(["sim", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("scene.toml") && stderr.contains("sun.elevation_deg"),
        "{stderr}"
    );
    assert!(!out.exists(), "a failed run must not leave output behind");
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
}

#[test]
fn solve_pnp_and_relpose_parse_and_solve() {
    let dir = scratch("pnp");
    // A pnp problem: camera at 6 m, 12 exact points, f = 800.
    let (c, s_) = (0.2f64.cos(), 0.2f64.sin());
    let pts: Vec<[f64; 3]> = (0..12)
        .map(|i| {
            let f = i as f64;
            [
                (f * 0.9).sin() * 1.5,
                (f * 1.7).cos() * 1.2,
                (f * 0.5).sin() * 0.8,
            ]
        })
        .collect();
    let px: Vec<[f64; 2]> = pts
        .iter()
        .map(|p| {
            let q = [c * p[0] - s_ * p[2], p[1], s_ * p[0] + c * p[2] + 6.0];
            [800.0 * q[0] / q[2] + 320.0, 800.0 * q[1] / q[2] + 240.0]
        })
        .collect();
    let line = json!({"id": "p", "type": "pnp", "K": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]],
        "image_size": [640, 480], "points_world": pts, "points_image": px, "sigma_px": 1.0, "outlier_ratio": 0.0});
    let problems = dir.join("pnp.jsonl");
    std::fs::write(&problems, format!("{line}\n")).unwrap();
    let out = dir.join("r.jsonl");
    let run = bin()
        .args([
            "solve",
            "pnp",
            "--method",
            "all",
            "--min-time-ms",
            "0",
            "--problems",
        ])
        .arg(&problems)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 10);
    for l in text.lines() {
        let v: Value = serde_json::from_str(l).unwrap();
        let t = v["t"].as_array().unwrap();
        assert!((t[2].as_f64().unwrap() - 6.0).abs() < 1e-6, "{l}");
        assert!((v["R"][0][2].as_f64().unwrap() + s_).abs() < 1e-6, "{l}");
    }
}

/// A small BAL problem: 3 cameras (rotated about y by r1, translated by t, f = 500, no
/// distortion) looking down −Z at 8 points, exact observations; the points are then moved a
/// little so that there is something to solve.
fn small_bal() -> String {
    let cams: [[f64; 4]; 3] = [
        [0.0, 0.0, 0.0, -10.0],
        [0.1, 1.0, 0.0, -10.0],
        [-0.1, -1.0, 0.5, -10.0],
    ];
    let pts: Vec<[f64; 3]> = (0..8)
        .map(|i| {
            let f = i as f64;
            [(f * 1.3).sin(), (f * 0.7).cos(), (f * 0.9).sin() * 0.5]
        })
        .collect();
    let mut obs = String::new();
    for (j, p) in pts.iter().enumerate() {
        for (i, c) in cams.iter().enumerate() {
            let (ca, sa) = (c[0].cos(), c[0].sin());
            let pc = [
                ca * p[0] + sa * p[2] + c[1],
                p[1] + c[2],
                -sa * p[0] + ca * p[2] + c[3],
            ];
            let (u, v) = (-500.0 * pc[0] / pc[2], -500.0 * pc[1] / pc[2]);
            obs.push_str(&format!("{i} {j} {u:.12e} {v:.12e}\n"));
        }
    }
    let mut s = format!("3 8 24\n{obs}");
    for c in &cams {
        s.push_str(&format!(
            "0\n{}\n0\n{}\n{}\n{}\n500\n0\n0\n",
            c[0], c[1], c[2], c[3]
        ));
    }
    for p in &pts {
        s.push_str(&format!(
            "{}\n{}\n{}\n",
            p[0] + 0.01,
            p[1] - 0.02,
            p[2] + 0.015
        ));
    }
    s
}

#[test]
fn ba_solves_a_bal_file_and_writes_the_solution() {
    let dir = scratch("ba");
    let input = dir.join("small.bal");
    std::fs::write(&input, small_bal()).unwrap();
    let out = dir.join("solved.bal.bz2");
    let o = bin()
        .args([
            "ba",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--loss",
            "huber",
            "--loss-scale",
            "1",
            "--threads",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["observations"], 24);
    let (c0, c1) = (
        v["initial_cost"].as_f64().unwrap(),
        v["final_cost"].as_f64().unwrap(),
    );
    assert!(c0 > 1.0 && c1 < 1e-6 * c0, "{c0} -> {c1}");
    let bytes = std::fs::read(&out).unwrap();
    assert!(bytes.starts_with(b"BZh"));
    // The solution reads back and solves to the same cost in zero steps' worth of change.
    let out2 = dir.join("again.txt");
    let o = bin()
        .args([
            "ba",
            out.to_str().unwrap(),
            "--out",
            out2.to_str().unwrap(),
            "--json",
            "--loss",
            "huber",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v2: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v2["initial_cost"].as_f64().unwrap() <= c1 * 1.000001 + 1e-12);
}

#[test]
fn ba_reports_malformed_bal_with_line_number() {
    let dir = scratch("ba-bad");
    let input = dir.join("bad.bal");
    let text = small_bal().replacen("\n1 0 ", "\n1 0 abc ", 1);
    std::fs::write(&input, text).unwrap();
    let out = dir.join("never.bal");
    let o = bin()
        .args([
            "ba",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("line 3"), "{err}");
    assert!(!out.exists());
}

/// A short simulated drive with a turn in place: `roverloc vo --format sim` scores itself
/// against the truth (with and without the IMU prior), skips an unreadable frame with a
/// warning (or stops at it with `--strict`), and names a data set without a sequence.
#[test]
fn vo_on_a_simulated_sequence_scores_itself_and_skips_bad_frames() {
    let dir = scratch("vo-sim");
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        "[terrain]\nsize_m = 10.24\nresolution_m = 0.02\n\
         [traverse]\nstations = 2\nspacing_m = 1.2\nedge_margin_m = 3.0\nturn_step_deg = 2.5\n\
         [capture]\nnavcam_yaw_deg = []\nhazcam = false\nsequence_stride = 2\n\
         [check_points]\nnavcam_per_station = 0\nhazcam_per_station = 0\n",
    )
    .unwrap();
    let data = dir.join("data");
    let sim = bin()
        .args(["sim", "--seed", "4", "--json", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let frames = std::fs::read_dir(data.join("sequence/image_0"))
        .unwrap()
        .count();
    assert!(frames >= 6, "{frames} frames");
    let vo = |extra: &[&str], out: &str| {
        bin()
            .args(["vo", "--format", "sim", "--json", "--out"])
            .arg(dir.join(out))
            .args(extra)
            .arg(&data)
            .output()
            .unwrap()
    };
    for extra in [&[][..], &["--imu"][..]] {
        let run = vo(extra, "t.txt");
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let v: Value = serde_json::from_slice(&run.stdout).unwrap();
        assert_eq!(v["lost"], 0, "{extra:?}");
        assert_eq!(v["imu"], !extra.is_empty());
        let ate = v["truth_eval"]["ate_se3"]["error_m"]["rmse"]
            .as_f64()
            .unwrap();
        let path = v["truth_eval"]["gt_path_length_m"].as_f64().unwrap();
        assert!(path > 1.0, "{path} m");
        assert!(ate < 0.01 * path, "{extra:?}: ATE {ate} m over {path} m");
    }
    // A corrupt right image: the frame is skipped, the others go on.
    std::fs::write(data.join("sequence/image_1/000002.png"), b"not a png").unwrap();
    let run = vo(&[], "skip.txt");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(v["skipped"], json!([2]));
    assert!(String::from_utf8_lossy(&run.stderr).contains("frame 2 skipped"));
    let rows = std::fs::read_to_string(dir.join("skip.txt")).unwrap();
    assert_eq!(rows.lines().count(), frames - 1);
    assert_eq!(
        v["truth_eval"]["poses"].as_u64(),
        Some(frames as u64 - 1),
        "scored against the truth of the frames kept"
    );
    // --strict stops there, naming the file, and writes nothing.
    let run = vo(&["--strict"], "strict.txt");
    assert!(!run.status.success());
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(e.contains("image_1/000002.png"), "{e}");
    assert!(!dir.join("strict.txt").exists());
    // A data set without a sequence names dataset.toml's field.
    let manifest = std::fs::read_to_string(data.join("dataset.toml")).unwrap();
    let without: String = manifest
        .lines()
        .filter(|l| !l.starts_with("sequence"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(data.join("dataset.toml"), without).unwrap();
    let run = vo(&[], "none.txt");
    assert!(!run.status.success());
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(e.contains("dataset.toml") && e.contains("sequence"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
