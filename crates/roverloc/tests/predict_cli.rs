//! End-to-end tests of `roverloc predict` and `roverloc bench predict` (issue 9): analytic
//! attitudes on a tilted-plane GeoTIFF, the site search outputs, bad inputs, and a small
//! accuracy run against the simulator's settled attitude.

use std::path::PathBuf;
use std::process::Command;

use roverloc_terrain::dem::{Dem, Georef};
use roverloc_terrain::io::geotiff::{decode_band, encode_dem};
use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-predict-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn plane_dem(dir: &std::path::Path, gx: f64, gy: f64) -> PathBuf {
    let g = Georef {
        north_edge: 12.0,
        west_edge: -4.0,
        cell: 0.02,
    };
    // Centre (10, −2): a georeference away from the origin.
    let dem = Dem::from_fn(200, 200, g, |x, y| Some(3.0 + gx * x + gy * y)).unwrap();
    let p = dir.join("plane.tif");
    std::fs::write(&p, encode_dem(&dem).unwrap()).unwrap();
    p
}

#[test]
fn query_on_a_tilted_plane_gives_the_analytic_attitude() {
    let dir = scratch("query");
    let (gx, gy) = (0.07, -0.04);
    let dem = plane_dem(&dir, gx, gy);
    let yaws = [0.0, 45.0, 165.0, 270.0, -100.0];
    let mut csv = String::from("yaw_deg,x,y\n");
    for y in yaws {
        csv.push_str(&format!("{y},10.1,-1.9\n"));
    }
    csv.push_str("0,30,30\n");
    std::fs::write(dir.join("poses.csv"), csv).unwrap();
    for (model, tol) in [("four-wheel", 1e-4), ("rocker-bogie", 0.06)] {
        let out = dir.join(format!("{model}.csv"));
        let o = bin()
            .args(["predict", "--dem"])
            .arg(&dem)
            .arg("--query")
            .arg(dir.join("poses.csv"))
            .arg("--out")
            .arg(&out)
            .args(["--model", model, "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["predicted"], 5);
        assert_eq!(v["failed"], 1);
        let text = std::fs::read_to_string(&out).unwrap();
        let rows: Vec<Vec<&str>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        assert_eq!(rows.len(), 6);
        for (row, yaw_deg) in rows.iter().zip(yaws) {
            let yaw = f64::to_radians(yaw_deg);
            let want_p = (gx * yaw.cos() + gy * yaw.sin()).atan().to_degrees();
            let want_r = (-(-gx * yaw.sin() + gy * yaw.cos())).atan().to_degrees();
            let p: f64 = row[3].parse().unwrap();
            let r: f64 = row[4].parse().unwrap();
            assert!(
                (p - want_p).abs() < tol,
                "{model} yaw {yaw_deg}: pitch {p} vs {want_p}"
            );
            assert!(
                (r - want_r).abs() < tol,
                "{model} yaw {yaw_deg}: roll {r} vs {want_r}"
            );
            assert_eq!(row[12], "ok");
        }
        assert!(rows[5][12].contains("off the DEM"), "{:?}", rows[5]);
    }
    // A bad CSV names the file, line and column.
    std::fs::write(dir.join("bad.csv"), "x,y,yaw_deg\n1,2,3\n1,abc,3\n").unwrap();
    let o = bin()
        .args(["predict", "--dem"])
        .arg(&dem)
        .arg("--query")
        .arg(dir.join("bad.csv"))
        .arg("--out")
        .arg(dir.join("x.csv"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv:3") && err.contains("`y`"), "{err}");
    assert!(!dir.join("x.csv").exists());
}

#[test]
fn search_writes_sites_rasters_and_map() {
    let dir = scratch("search");
    // Gentle rolling plane with a bump; rises to the north-east.
    let g = Georef {
        north_edge: 2.0,
        west_edge: -2.0,
        cell: 0.02,
    };
    let dem = Dem::from_fn(200, 200, g, |x, y| {
        Some(0.03 * x + 0.01 * y + 0.02 * (3.0 * x).sin() * (2.0 * y).cos())
    })
    .unwrap();
    let p = dir.join("dem.tif");
    std::fs::write(&p, encode_dem(&dem).unwrap()).unwrap();
    std::fs::write(
        dir.join("limits.toml"),
        "pitch_deg = [-4, 14]\nroll_deg = [-2, 1.5]\nsun_azimuth_deg = 90\nsun_elevation_deg = 2\n",
    )
    .unwrap();
    let out = dir.join("sites");
    let o = bin()
        .args(["predict", "--dem"])
        .arg(&p)
        .arg("--limits")
        .arg(dir.join("limits.toml"))
        .args(["--from", "-0.2,0.1,10", "--top-k", "3", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["headings"], 9);
    assert!(v["cells"]["feasible"].as_u64().unwrap() > 100);
    let sites: Value =
        serde_json::from_slice(&std::fs::read(out.join("sites.json")).unwrap()).unwrap();
    let list = sites["sites"].as_array().unwrap();
    assert_eq!(list.len(), 3);
    for s in list {
        let yaw = s["yaw_deg"].as_f64().unwrap();
        assert!((161.0 - 1e-6..=169.0 + 1e-6).contains(&yaw));
        assert!(s["wing_sun_angle_deg"].as_f64().unwrap() >= 15.0);
        let rb = &s["rocker_bogie"];
        let p = rb["pitch_deg"].as_f64().unwrap();
        assert!((-4.0..=14.0).contains(&p));
    }
    for name in [
        "feasible_headings.tif",
        "best_yaw_deg.tif",
        "pitch_deg.tif",
        "roll_deg.tif",
        "clearance_m.tif",
        "slope_deg.tif",
        "roughness_m.tif",
        "path_cost_m.tif",
    ] {
        let b = decode_band(&std::fs::read(out.join(name)).unwrap()).unwrap();
        assert_eq!((b.rows, b.cols), (200, 200));
        assert_eq!(b.georef, g);
    }
    let png = std::fs::read(out.join("map.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // Limits with min > max: a clear error naming the field.
    std::fs::write(dir.join("bad.toml"), "roll_deg = [2, -1]\n").unwrap();
    let o = bin()
        .args(["predict", "--dem"])
        .arg(&p)
        .arg("--limits")
        .arg(dir.join("bad.toml"))
        .args(["--from", "0,0,0", "--out"])
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("roll_deg"), "{err}");
    std::fs::write(dir.join("typo.toml"), "pitch = [1, 2]\n").unwrap();
    let o = bin()
        .args(["predict", "--dem"])
        .arg(&p)
        .arg("--limits")
        .arg(dir.join("typo.toml"))
        .args(["--from", "0,0,0", "--out"])
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("typo.toml:1"));
}

#[test]
fn bench_predict_matches_the_simulator_settling() {
    let o = bin()
        .args([
            "bench", "predict", "--seeds", "4", "--poses", "12", "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let all = &v["all"];
    // Same model on the noise-free DEM: only the resampling differs.
    let rb = &all["rocker_bogie_noise_free"];
    assert_eq!(rb["n"], 12);
    assert!(rb["pitch_deg"]["rms"].as_f64().unwrap() < 0.1, "{rb}");
    assert!(rb["roll_deg"]["rms"].as_f64().unwrap() < 0.1, "{rb}");
    // On the noisy DEM the rocker-bogie model beats the four-corner model.
    let (a, b) = (&all["rocker_bogie"], &all["four_wheel"]);
    let rms = |x: &Value| {
        x["pitch_deg"]["rms"].as_f64().unwrap() + x["roll_deg"]["rms"].as_f64().unwrap()
    };
    assert!(rms(a) < rms(b), "{a} {b}");
}
