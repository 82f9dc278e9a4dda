//! End-to-end tests of `roverloc run --config mission.toml` and the demo on the same stage
//! runner: per-stage summary, resume (every stage skipped, identical results), invalidation
//! of one station and of an option, a data set with a corrupt image and a station without
//! telemetry (partial run, exit 3), and mission-file errors. Data sets are tiny (4 stations,
//! 256-px images, 2 Navcam pairs).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `roverloc run --config CONFIG --json`: the exit code and the printed summary, which must
/// equal summary.json.
fn run(config: &Path) -> (Option<i32>, Value) {
    let o = bin()
        .args(["run", "--json", "--config"])
        .arg(config)
        .output()
        .unwrap();
    let printed: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: {}\n{}",
            String::from_utf8_lossy(&o.stdout),
            stderr(&o)
        )
    });
    let out = config.parent().unwrap().join("out");
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(printed, written);
    (o.status.code(), printed)
}

fn counts(s: &Value, stage: &str) -> (u64, u64, u64) {
    let v = &s["stages"][stage];
    let n = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{stage}.{k}: {v}"));
    (n("ran"), n("skipped"), n("failed"))
}

/// The parts of a summary that are results: without stage bookkeeping and measured times
/// (`timings_s`, `seconds_per_station`, `time_*_s` of the legs).
fn results(s: &Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(o) => {
                o.retain(|k, _| {
                    !["stages", "timings_s", "seconds_per_station"].contains(&k.as_str())
                        && !k.starts_with("time_")
                });
                o.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut r = s.clone();
    strip(&mut r);
    r
}

fn write_mission(dir: &Path, extra: &str) -> PathBuf {
    let p = dir.join("mission.toml");
    std::fs::write(
        &p,
        format!("format_version = 1\ndataset = \"data\"\nout = \"out\"\n{extra}"),
    )
    .unwrap();
    p
}

fn demo(dir: &Path, resume: bool) -> Value {
    let mut c = bin();
    c.args([
        "demo",
        "--stations",
        "4",
        "--image-px",
        "256",
        "--yaw-deg",
        "-20,20",
        "--json",
        "--out",
    ])
    .arg(dir);
    if resume {
        c.arg("--resume");
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Simulates the tiny data set through the demo (checking the demo's per-stage summary and
/// its `--resume`).
fn demo_dataset(dir: &Path) -> PathBuf {
    let s = demo(dir, false);
    assert_eq!(counts(&s, "adjust"), (4, 0, 0));
    assert_eq!(counts(&s, "localize"), (1, 0, 0));
    assert_eq!(counts(&s, "terrain"), (4, 0, 0));
    assert_eq!(counts(&s, "predict"), (1, 0, 0));
    for k in ["adjust", "localize", "terrain", "predict", "simulate"] {
        assert!(s["timings_s"]["stages"][k].as_f64().unwrap() > 0.0, "{k}");
    }
    for k in [
        "relative_localization_error_pct",
        "navcam_position_error_mm",
        "navcam_angle_error_deg",
        "sigma0_px",
        "seconds_per_station",
        "legs",
        "traverse",
        "warnings",
        "dem_mae_mm_2_6m",
        "attitude_prediction_rms_deg",
        "terrain_errors",
        "sites",
    ] {
        assert!(!s[k].is_null(), "{k} missing");
    }
    // The terrain is scored against the truth; a tiny 256-px run still lands within cm.
    let mae = s["dem_mae_mm_2_6m"].as_f64().unwrap();
    assert!(mae > 0.0 && mae < 50.0, "{mae}");
    assert!(s["attitude_prediction_rms_deg"]["pitch"].as_f64().unwrap() < 2.0);
    for f in [
        "report.html",
        "sites/sites.json",
        "stations/003/dem.tif",
        "stations/003/hillshade.png",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        html.contains("Table IV") && html.contains("<svg"),
        "report sections"
    );
    assert!(s["relative_localization_error_pct"]["wtls"].is_number());
    assert_eq!(s["legs"].as_array().unwrap().len(), 3);
    assert!(dir.join("stations/003/station.cbor").is_file());
    // The data set is rendered again, bit for bit: with --resume every stage is skipped.
    let again = demo(dir, true);
    assert_eq!(counts(&again, "adjust"), (0, 4, 0));
    assert_eq!(counts(&again, "localize"), (0, 1, 0));
    assert_eq!(counts(&again, "terrain"), (0, 4, 0));
    assert_eq!(counts(&again, "predict"), (0, 1, 0));
    assert_eq!(results(&again), results(&s));
    dir.join("dataset")
}

#[test]
fn run_resumes_reruns_what_changed_and_survives_bad_stations() {
    let base = scratch("resume");
    let dataset = demo_dataset(&base.join("demo"));

    // A clean copy: complete, then a rerun skips every stage with identical results.
    let clean = base.join("clean");
    copy_dir(&dataset, &clean.join("data"));
    let config = write_mission(&clean, "");
    let (code, first) = run(&config);
    assert_eq!(code, Some(0), "{first}");
    assert_eq!(first["completion"], "complete");
    assert_eq!(counts(&first, "adjust"), (4, 0, 0));
    assert_eq!(counts(&first, "localize"), (1, 0, 0));
    assert_eq!(counts(&first, "terrain"), (4, 0, 0));
    assert_eq!(counts(&first, "predict"), (1, 0, 0));
    assert!(clean.join("out/report.html").is_file());
    let loc = std::fs::read(clean.join("out/localization.json")).unwrap();
    let (code, second) = run(&config);
    assert_eq!(code, Some(0));
    assert_eq!(counts(&second, "adjust"), (0, 4, 0));
    assert_eq!(counts(&second, "localize"), (0, 1, 0));
    assert_eq!(counts(&second, "terrain"), (0, 4, 0));
    assert_eq!(counts(&second, "predict"), (0, 1, 0));
    assert_eq!(second["stages"]["adjust"]["status"], "skipped");
    assert_eq!(results(&second), results(&first));
    assert_eq!(
        std::fs::read(clean.join("out/localization.json")).unwrap(),
        loc
    );

    // One station's image changes (bytes appended after the PNG's end: same pixels): only
    // that station and the traverse rerun, with the same results.
    let img = clean.join("data/stations/001/navcam_l_00.png");
    let mut bytes = std::fs::read(&img).unwrap();
    bytes.push(0);
    std::fs::write(&img, bytes).unwrap();
    let (code, third) = run(&config);
    assert_eq!(code, Some(0), "{third}");
    assert_eq!(counts(&third, "adjust"), (1, 3, 0));
    assert_eq!(counts(&third, "localize"), (1, 0, 0));
    // Its terrain reruns; the others' poses are unchanged, and so is the last DEM.
    assert_eq!(counts(&third, "terrain"), (1, 3, 0));
    assert_eq!(counts(&third, "predict"), (0, 1, 0));
    assert_eq!(results(&third), results(&first));

    // A localization option changes: only the traverse reruns.
    let config = write_mission(&clean, "[pipeline]\nno_telemetry_guidance = true\n");
    let (code, guided) = run(&config);
    assert_eq!(code, Some(0));
    assert_eq!(counts(&guided, "adjust"), (0, 4, 0));
    assert_eq!(counts(&guided, "localize"), (1, 0, 0));

    // An adjustment option changes: everything reruns.
    let config = write_mission(&clean, "[pipeline]\npixel_sigma_px = 0.25\n");
    let (code, fourth) = run(&config);
    assert_eq!(code, Some(0));
    assert_eq!(counts(&fourth, "adjust"), (4, 0, 0));
    assert_eq!(counts(&fourth, "localize"), (1, 0, 0));

    // A corrupt image (truncated PNG) at station 1 and no telemetry at station 3: both are
    // named with file and field, the traverse bridges 0 → 2, exit code 3.
    let bad = base.join("bad");
    copy_dir(&dataset, &bad.join("data"));
    let img = bad.join("data/stations/001/navcam_l_00.png");
    let bytes = std::fs::read(&img).unwrap();
    std::fs::write(&img, &bytes[..bytes.len() / 2]).unwrap();
    let st = bad.join("data/stations/003/station.toml");
    let text = std::fs::read_to_string(&st).unwrap();
    let mut keep = true;
    let stripped: String = text
        .lines()
        .filter(|l| {
            if l.starts_with('[') {
                keep = !l.starts_with("[telemetry");
            }
            keep
        })
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(!stripped.contains("imu_yaw_rad"));
    std::fs::write(&st, stripped).unwrap();
    let config = write_mission(&bad, "");
    let (code, s) = run(&config);
    assert_eq!(code, Some(3), "{s}");
    assert_eq!(s["completion"], "partial");
    assert_eq!(counts(&s, "adjust"), (2, 0, 2));
    assert_eq!(s["stages"]["adjust"]["status"], "partial");
    let failed = s["failed_stations"].as_array().unwrap();
    assert_eq!(failed.len(), 2, "{failed:?}");
    assert_eq!(failed[0]["station"], "stations/001");
    assert_eq!(failed[0]["stage"], "adjust");
    let e = failed[0]["error"].as_str().unwrap();
    assert!(e.contains("navcam_l_00.png"), "{e}");
    assert_eq!(failed[1]["station"], "stations/003");
    let e = failed[1]["error"].as_str().unwrap();
    assert!(
        e.contains("station.toml") && e.contains("missing field `telemetry`"),
        "{e}"
    );
    let legs = s["traverse"]["legs"].as_array().unwrap();
    assert_eq!(legs.len(), 1);
    assert_eq!(legs[0]["stations"], serde_json::json!([0, 2]));
    assert!(
        s["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("stations/003: adjust failed"))
    );
    assert!(!bad.join("out/stations/001/stage-adjust.json").exists());
    // The console names them too; a rerun recomputes nothing that finished.
    let o = bin()
        .arg("run")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("FAILED stations/001 (adjust)") && text.contains("FAILED stations/003"),
        "{text}"
    );
    let (_, again) = run(&config);
    assert_eq!(counts(&again, "adjust"), (0, 2, 2));
    assert_eq!(counts(&again, "localize"), (0, 1, 0));
    assert_eq!(results(&again), results(&s));

    // Fewer than two good stations: no traverse, exit 1, the summary says why.
    for k in ["000", "002"] {
        std::fs::remove_file(bad.join(format!("data/stations/{k}/station.toml"))).unwrap();
    }
    let (code, s) = run(&config);
    assert_eq!(code, Some(1));
    assert_eq!(s["completion"], "nothing");
    assert_eq!(s["failed_stations"].as_array().unwrap().len(), 4);
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn run_rejects_bad_mission_files() {
    let dir = scratch("bad-config");
    let config = write_mission(&dir, "[pipeline]\njoint_sigma = 0.3\n");
    let o = bin()
        .arg("run")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("mission.toml: line 5, column 1") && e.contains("unknown field `joint_sigma`"),
        "{e}"
    );
    // A data set that is not there is named.
    let config = write_mission(&dir, "");
    let o = bin()
        .arg("run")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("dataset.toml"), "{}", stderr(&o));
    let o = bin().args(["run", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("Exit codes"));
    let _ = std::fs::remove_dir_all(&dir);
}
