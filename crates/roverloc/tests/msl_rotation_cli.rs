//! `roverloc bench msl-rotation` on the Curiosity drive frames in `../shared/data/vo`
//! (skipped with a message when the folder is absent), and its errors on bad input.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn shared(sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("SKIP: shared data folder {} not found", dir.display());
        None
    }
}

#[test]
fn image_rotations_agree_with_the_onboard_attitude() {
    let Some(dir) = shared("vo/msl_curiosityvo_sol0555") else {
        return;
    };
    let out = bin()
        .args(["bench", "msl-rotation", "--json", "--data"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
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
