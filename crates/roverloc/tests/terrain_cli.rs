//! End-to-end tests of `roverloc terrain` and `roverloc bench terrain` on a tiny rendered
//! traverse (128-px images, two Navcam pairs): the products, their georeference (read back
//! by the GeoTIFF reader and, when installed, by GDAL's `gdalinfo`), the per-band errors and
//! clear errors that leave nothing written.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

mod common;
use common::run_json as run_ok;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roverloc"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "roverloc-terrain-cli-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `gdalinfo -json` of a raster, or `None` (with a message) when GDAL is not installed.
fn gdalinfo(path: &Path) -> Option<Value> {
    match Command::new("gdalinfo").arg("-json").arg(path).output() {
        Ok(o) if o.status.success() => Some(serde_json::from_slice(&o.stdout).unwrap()),
        Ok(o) => panic!("gdalinfo failed: {}", String::from_utf8_lossy(&o.stderr)),
        Err(_) => {
            eprintln!(
                "gdalinfo not installed (Debian: apt-get install gdal-bin): GDAL check skipped"
            );
            None
        }
    }
}

#[test]
fn bench_and_station_terrain_write_products_gdal_reads_and_errors_are_clean() {
    let dir = scratch("bench");
    let v = run_ok(
        bin()
            .args([
                "bench",
                "terrain",
                "--seed",
                "3",
                "--stations",
                "1",
                "--image-px",
                "128",
                "--yaw-deg=-20,20",
                "--cell-m",
                "0.04",
                "--json",
                "--out",
            ])
            .arg(&dir),
    );
    for variant in [
        "weighted-mean",
        "median",
        "kriging",
        "weighted-mean-telemetry",
    ] {
        let bands = v["pooled"][variant].as_array().unwrap();
        assert_eq!(bands.len(), 5, "{variant}");
        // 2–4 m is seen by both pairs: cells compared, errors finite and centimetre-level.
        let b = &bands[1];
        assert!(b["cells"].as_u64().unwrap() > 1000, "{variant}: {b}");
        let mae = b["mae_mm"].as_f64().unwrap();
        assert!(mae > 0.0 && mae < 100.0, "{variant}: {b}");
    }
    assert!(dir.join("results.json").is_file());
    // `roverloc terrain` on the bench's data set, block-adjusted.
    let st = dir.join("dataset/stations/000");
    let out = dir.join("t0");
    let t = run_ok(
        bin()
            .arg("terrain")
            .arg(&st)
            .args([
                "--cell-m",
                "0.04",
                "--half-size-m",
                "6",
                "--method",
                "kriging",
                "--json",
                "--out",
            ])
            .arg(&out),
    );
    assert_eq!(t["method"], "kriging");
    assert_eq!(t["poses"], "block-adjusted (proposed)");
    // 12 m at 4 cm, cell edges on multiples of the cell: 300 or 301 cells a side.
    let n = t["grid"]["rows"].as_u64().unwrap() as usize;
    assert!(n == 300 || n == 301, "{n}");
    assert_eq!(t["grid"]["cols"].as_u64().unwrap() as usize, n);
    assert!(t["points"].as_u64().unwrap() > 1000);
    assert!(t["errors"]["bands"].as_array().unwrap().len() == 5);
    for f in [
        "dem.tif",
        "dem_sigma.tif",
        "dom.tif",
        "dom.png",
        "hillshade.png",
        "points.ply",
        "terrain.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let ply = std::fs::read(out.join("points.ply")).unwrap();
    let header = String::from_utf8_lossy(&ply[..300.min(ply.len())]).to_string();
    assert!(
        header.contains(&format!("element vertex {}", t["points"])),
        "{header}"
    );
    // The GeoTIFF: its own reader, then GDAL.
    let dem = roverloc_terrain::io::geotiff::read_dem(
        &out.join("dem.tif"),
        Some(&out.join("dem_sigma.tif")),
    )
    .unwrap();
    assert_eq!((dem.rows(), dem.cols()), (n, n));
    let g = dem.georef();
    assert!((g.cell - 0.04).abs() < 1e-12);
    assert!((g.north_edge - t["grid"]["north_edge_m"].as_f64().unwrap()).abs() < 1e-9);
    assert!(dem.holes() > 0 && dem.holes() < n * n);
    if let Some(info) = gdalinfo(&out.join("dem.tif")) {
        assert_eq!(info["size"], serde_json::json!([n, n]), "{info}");
        let gt: Vec<f64> = info["geoTransform"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        // GDAL: [x0 (east of the west edge), pixel width, 0, y0 (north edge), 0, −pixel height].
        let expect = [g.west_edge, g.cell, 0.0, g.north_edge, 0.0, -g.cell];
        for (a, b) in gt.iter().zip(expect) {
            assert!((a - b).abs() < 1e-9, "geotransform {gt:?} vs {expect:?}");
        }
        let band = &info["bands"][0];
        assert_eq!(band["type"], "Float32", "{band}");
        let nd = &band["noDataValue"];
        assert!(
            nd.as_str().is_some_and(|s| s.eq_ignore_ascii_case("nan"))
                || nd.as_f64().is_some_and(f64::is_nan),
            "nodata {nd}"
        );
    }
    // Bad options and a wrong-size image: exit 1, one clear line, nothing written.
    let bad = dir.join("bad-out");
    let r = bin()
        .arg("terrain")
        .arg(&st)
        .args(["--telemetry", "--cell-m", "0", "--out"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("cell_m"));
    assert!(!bad.exists());
    let copy = dir.join("station-copy");
    std::fs::create_dir_all(&copy).unwrap();
    for e in std::fs::read_dir(&st).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), copy.join(e.file_name())).unwrap();
    }
    std::fs::copy(dir.join("dataset/rig.toml"), copy.join("rig.toml")).unwrap();
    let small = roverloc_image::image::Image::<u8>::filled(64, 64, 0).unwrap();
    roverloc_image::io::write_png_u8(copy.join("navcam_l_00.png"), &small).unwrap();
    let r = bin()
        .arg("terrain")
        .arg(&copy)
        .args(["--telemetry", "--out"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("navcam_l_00.png") && e.contains("64"), "{e}");
    assert!(!bad.exists());
    std::fs::remove_dir_all(&dir).ok();
}
