//! End-to-end tests of `roverloc features` and `roverloc match` on small generated PNGs: a
//! textured image against shifted and rotated copies (verified matches agree with the known
//! transform), a black image (no matches, exit 0, a message) and a missing file (named).

use std::path::{Path, PathBuf};
use std::process::Command;

use roverloc_image::GrayF32;
use roverloc_image::io::write_png_u8;
use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-match-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Gaussian blobs at pseudo-random places, evaluated at continuous coordinates.
fn texture(x: f64, y: f64) -> f32 {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut v = 0.5;
    for _ in 0..200 {
        let (bx, by) = (next() * 220.0 - 10.0, next() * 180.0 - 10.0);
        let sig = 1.5 + 4.0 * next() * next();
        let a = if next() < 0.5 { -0.35 } else { 0.35 };
        v += a * (-0.5 * ((x - bx).powi(2) + (y - by).powi(2)) / (sig * sig)).exp();
    }
    v.clamp(0.0, 1.0) as f32
}

fn write_image(path: &Path, inv: impl Fn(f64, f64) -> (f64, f64)) {
    let img = GrayF32::from_fn(200, 160, |x, y| {
        let (u, v) = inv(f64::from(x), f64::from(y));
        texture(u, v)
    })
    .unwrap();
    write_png_u8(path, &img.to_u8()).unwrap();
}

fn read_matches(path: &Path) -> (String, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn shifted_and_rotated_copies_give_matches_consistent_with_the_transform() {
    let dir = scratch("transform");
    let a = dir.join("a.png");
    write_image(&a, |x, y| (x, y));
    let (c, s) = (10f64.to_radians().cos(), 10f64.to_radians().sin());
    let (cx, cy) = (99.5, 79.5);
    type Fwd = Box<dyn Fn(f64, f64) -> (f64, f64)>;
    let cases: Vec<(&str, Fwd, Fwd)> = vec![
        (
            "shift",
            Box::new(|x, y| (x - 6.0, y + 3.0)),
            Box::new(|x, y| (x + 6.0, y - 3.0)),
        ),
        (
            "rotation",
            Box::new(move |x, y| {
                let (dx, dy) = (x - cx, y - cy);
                (cx + c * dx + s * dy, cy - s * dx + c * dy)
            }),
            Box::new(move |x, y| {
                let (dx, dy) = (x - cx, y - cy);
                (cx + c * dx - s * dy, cy + s * dx + c * dy)
            }),
        ),
    ];
    for (name, inv, fwd) in cases {
        let b = dir.join(format!("{name}.png"));
        write_image(&b, inv);
        let out = dir.join(format!("{name}.csv"));
        let draw = dir.join(format!("{name}-draw.png"));
        let run = bin()
            .arg("match")
            .arg(&a)
            .arg(&b)
            .arg("--out")
            .arg(&out)
            .arg("--draw")
            .arg(&draw)
            .arg("--json")
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let j: Value = serde_json::from_slice(&run.stdout).unwrap();
        let verified = j["verified"].as_u64().unwrap() as usize;
        assert!(verified >= 20, "{name}: {j}");
        assert!(j["putative"].as_u64().unwrap() as usize >= verified);
        assert!(j["features1"].as_u64().unwrap() > 0 && j["time_total_s"].is_number());
        let (header, rows) = read_matches(&out);
        assert!(header.starts_with("x1,y1,x2,y2,"), "{header}");
        assert_eq!(rows.len(), verified);
        let good = rows
            .iter()
            .filter(|r| {
                let (u, v) = fwd(r[0], r[1]);
                (u - r[2]).hypot(v - r[3]) < 2.0
            })
            .count();
        assert!(
            good as f64 >= 0.95 * rows.len() as f64,
            "{name}: {good} of {} within 2 px",
            rows.len()
        );
        let (drawn, _) = roverloc_image::io::read_gray(&draw).unwrap();
        assert_eq!(drawn.size(), (400, 160));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn orb_matches_of_a_rotated_copy_are_consistent_with_the_rotation() {
    let dir = scratch("orb");
    let a = dir.join("a.png");
    write_image(&a, |x, y| (x, y));
    let (c, s) = (12f64.to_radians().cos(), 12f64.to_radians().sin());
    let (cx, cy) = (99.5, 79.5);
    let b = dir.join("b.png");
    write_image(&b, |x, y| {
        let (dx, dy) = (x - cx, y - cy);
        (cx + c * dx + s * dy, cy - s * dx + c * dy)
    });
    let out = dir.join("orb.csv");
    let run = bin()
        .arg("match")
        .arg(&a)
        .arg(&b)
        .args([
            "--detector",
            "orb",
            "--max-features",
            "300",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let j: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(j["detector"], "orb");
    let (_, rows) = read_matches(&out);
    assert!(rows.len() >= 15, "{j}");
    let good = rows
        .iter()
        .filter(|r| {
            let (dx, dy) = (r[0] - cx, r[1] - cy);
            let (u, v) = (cx + c * dx - s * dy, cy + s * dx + c * dy);
            (u - r[2]).hypot(v - r[3]) < 2.5
        })
        .count();
    assert!(
        good as f64 >= 0.9 * rows.len() as f64,
        "{good} of {}",
        rows.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn black_images_give_no_matches_and_succeed() {
    let dir = scratch("black");
    let a = dir.join("black.png");
    write_png_u8(&a, &roverloc_image::GrayU8::filled(120, 90, 0).unwrap()).unwrap();
    let out = dir.join("m.csv");
    let run = bin()
        .arg("match")
        .arg(&a)
        .arg(&a)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(0));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("no verified matches"), "{stderr}");
    let j: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(j["verified"], 0);
    assert_eq!(j["features1"], 0);
    let (header, rows) = read_matches(&out);
    assert!(header.starts_with("x1,y1,x2,y2"));
    assert!(rows.is_empty());
    // `features` on it: header only, a message, exit 0.
    let fout = dir.join("f.csv");
    let run = bin()
        .arg("features")
        .arg(&a)
        .arg("--out")
        .arg(&fout)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(0));
    assert_eq!(
        std::fs::read_to_string(&fout).unwrap(),
        "x,y,scale,orientation_deg,response,octave\n"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn features_writes_csv_and_json() {
    let dir = scratch("features");
    let a = dir.join("a.png");
    write_image(&a, |x, y| (x, y));
    let out = dir.join("f.csv");
    let run = bin()
        .arg("features")
        .arg(&a)
        .arg("--out")
        .arg(&out)
        .args(["--max", "25", "--json"])
        .output()
        .unwrap();
    assert!(run.status.success());
    let j: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(j["features"], 25);
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 26);
    let row: Vec<f64> = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(row[0] >= 0.0 && row[0] <= 199.0 && row[2] > 0.5 && (0.0..360.0).contains(&row[3]));
    // Without --out the CSV goes to stdout.
    let run = bin().arg("features").arg(&a).output().unwrap();
    assert!(String::from_utf8_lossy(&run.stdout).starts_with("x,y,scale,"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_file_is_named() {
    let dir = scratch("missing");
    let a = dir.join("a.png");
    write_image(&a, |x, y| (x, y));
    let missing = dir.join("no-such-image.png");
    let out = dir.join("m.csv");
    let run = bin()
        .arg("match")
        .arg(&a)
        .arg(&missing)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("no-such-image.png"), "{stderr}");
    assert!(!out.exists());
    let run = bin().arg("features").arg(&missing).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&run.stderr).contains("no-such-image.png"));
    std::fs::remove_dir_all(&dir).unwrap();
}
