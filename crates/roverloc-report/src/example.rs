//! A realistic synthetic report input (no real data, no randomness): four stations of a
//! 22 m traverse, Table I and Table IV in the seed's ranges, a 10 m × 10 m DEM (200 × 200
//! cells of 5 cm: rolling terrain, two craters, rocks) around the last station with its
//! hillshade, feasible cells, five ranked sites, paths and attitude. Used by the tests, the
//! doc example and the user guide's screenshot.

use crate::input::*;

/// Terrain height (m, up) of the example at a local plan offset `(dn, de)` from the DEM
/// centre.
fn height(dn: f64, de: f64) -> f64 {
    let mut h = 0.16 * (0.55 * dn + 0.3).sin() * (0.42 * de).cos()
        + 0.05 * (1.7 * dn + 0.9 * de).sin()
        + 0.03 * de;
    for (cn, ce, r, depth) in [(2.6, -2.4, 1.3, 0.22), (-3.1, 2.9, 0.8, 0.14)] {
        let d = ((dn - cn).powi(2) + (de - ce).powi(2)).sqrt() / r;
        // Bowl with a raised rim.
        h += depth * (-(1.0 - d * d).max(0.0) + 0.35 * (-(d - 1.0).powi(2) / 0.05).exp());
    }
    for (k, (rn, re)) in ROCKS.iter().enumerate() {
        let s = 0.07 + 0.03 * (k % 3) as f64;
        h += (0.06 + 0.04 * (k % 2) as f64)
            * (-((dn - rn).powi(2) + (de - re).powi(2)) / (2.0 * s * s)).exp();
    }
    h
}

const ROCKS: [(f64, f64); 9] = [
    (1.1, 1.6),
    (-1.8, -0.9),
    (3.4, 3.1),
    (-0.6, 3.7),
    (0.4, -3.3),
    (-3.8, -3.5),
    (2.0, 0.2),
    (-2.4, 1.2),
    (4.1, -0.8),
];

fn gradient(dn: f64, de: f64) -> (f64, f64) {
    let e = 1e-3;
    (
        (height(dn + e, de) - height(dn - e, de)) / (2.0 * e),
        (height(dn, de + e) - height(dn, de - e)) / (2.0 * e),
    )
}

/// Pitch and roll (degrees) of a rover with heading `yaw_deg` on the local slope.
fn attitude(g: (f64, f64), yaw_deg: f64) -> (f64, f64) {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    let forward = g.0 * c + g.1 * s; // dh per m along the heading
    let right = -g.0 * s + g.1 * c; // dh per m to the right
    (forward.atan().to_degrees(), (-right).atan().to_degrees())
}

impl ReportInput {
    /// The synthetic example (every section filled).
    pub fn example() -> ReportInput {
        let truth = [[0.0, 0.0], [6.2, 3.1], [11.8, 8.4], [18.5, 11.0]];
        let err = [[0.0, 0.0], [0.021, -0.034], [0.048, -0.015], [0.062, 0.041]];
        let cov = [
            [2.0e-6, 0.0, 2.0e-6],
            [4.0e-4, 1.0e-4, 2.5e-4],
            [9.0e-4, 3.0e-4, 6.0e-4],
            [1.6e-3, 5.0e-4, 1.1e-3],
        ];
        let tele = [[0.0, 0.0], [6.35, 3.0], [12.2, 8.1], [19.1, 10.4]];
        let second_err = [[0.0, 0.0], [0.09, -0.11], [0.17, -0.05], [0.24, 0.13]];
        let stations = (0..4)
            .map(|i| TraverseStation {
                name: format!("{}", i + 1),
                estimate: [truth[i][0] + err[i][0], truth[i][1] + err[i][1]],
                covariance: Some(Cov2 {
                    xx: cov[i][0],
                    xy: cov[i][1],
                    yy: cov[i][2],
                }),
                truth: Some(truth[i]),
                telemetry: Some(tele[i]),
                second: Some([
                    truth[i][0] + second_err[i][0],
                    truth[i][1] + second_err[i][1],
                ]),
            })
            .collect();

        let methods = ["classical_tr", "ba_geometry", "proposed"];
        let d = [
            [6.7, 4.2, 3.9],
            [6.9, 4.5, 4.4],
            [6.6, 3.5, 3.2],
            [7.1, 3.1, 3.4],
        ];
        let a = [
            [0.61, 0.27, 0.24],
            [0.58, 0.31, 0.29],
            [0.66, 0.22, 0.21],
            [0.71, 0.26, 0.2],
        ];
        let s0 = [
            [0.74, 0.55, 0.51],
            [0.79, 0.52, 0.5],
            [0.83, 0.7, 0.68],
            [0.9, 0.78, 0.77],
        ];
        let rows = (0..4)
            .map(|i| PoseErrorRow {
                station: format!("{}", i + 1),
                cells: (0..3)
                    .map(|m| PoseErrorCell {
                        position_mm: Some(d[i][m]),
                        angle_deg: Some(a[i][m]),
                        sigma0: Some(s0[i][m]),
                    })
                    .collect(),
            })
            .collect();

        let bands = ["1–2 m", "2–4 m", "4–6 m", "6–10 m"];
        let mut terrain = Vec::new();
        for (method, mae, rms, cons) in [
            (
                "weighted mean",
                [3.4, 6.1, 11.9, 26.3],
                [4.6, 8.3, 16.2, 37.9],
                [1.18, 1.21, 1.25, 1.4],
            ),
            (
                "kriging",
                [3.1, 5.6, 10.8, 23.7],
                [4.1, 7.5, 14.6, 33.2],
                [0.97, 1.02, 1.05, 1.11],
            ),
        ] {
            for (k, band) in bands.iter().enumerate() {
                terrain.push(TerrainErrorRow {
                    method: method.into(),
                    band: (*band).into(),
                    mae_mm: Some(mae[k]),
                    rms_mm: Some(rms[k]),
                    cells: Some([4_812, 15_077, 21_950, 33_406][k]),
                    sigma_consistency: Some(cons[k]),
                });
            }
        }

        // DEM: 200 × 200 cells of 5 cm centred on the last station.
        let (n, cell) = (200usize, 0.05);
        let centre = [truth[3][0] + err[3][0], truth[3][1] + err[3][1]];
        let half = 0.5 * (n as f64 - 1.0) * cell;
        let origin = [centre[0] + half, centre[1] - half];
        let sun = {
            let (az, alt) = (315f64.to_radians(), 40f64.to_radians());
            (az.sin() * alt.cos(), az.cos() * alt.cos(), alt.sin())
        };
        let mut pixels = vec![0u8; n * n];
        let mut slope = vec![0f64; n * n];
        for r in 0..n {
            for c in 0..n {
                let (dn, de) = (half - r as f64 * cell, c as f64 * cell - half);
                let (gn, ge) = gradient(dn, de);
                let norm = (gn * gn + ge * ge + 1.0).sqrt();
                let shade = ((-ge * sun.0 - gn * sun.1 + sun.2) / norm).max(0.0);
                pixels[r * n + c] = (35.0 + 210.0 * shade).round().clamp(0.0, 255.0) as u8;
                slope[r * n + c] = (gn * gn + ge * ge).sqrt().atan().to_degrees();
            }
        }
        let near_rock =
            |dn: f64, de: f64| ROCKS.iter().any(|(rn, re)| (dn - rn).hypot(de - re) < 0.45);
        let feasible: Vec<bool> = (0..n * n)
            .map(|i| {
                let (dn, de) = (half - (i / n) as f64 * cell, (i % n) as f64 * cell - half);
                slope[i] < 7.5
                    && !near_rock(dn, de)
                    && dn.hypot(de) > 0.8
                    && dn.abs() < 4.6
                    && de.abs() < 4.6
            })
            .collect();
        // Five sites: feasible cells at least 1.5 m apart whose slope is nearest 4° (a tilt
        // towards the sun helps the solar wings).
        let mut order: Vec<usize> = (0..n * n).filter(|i| feasible[*i]).collect();
        let cost = |i: usize| (slope[i] - 4.0).abs();
        order.sort_by(|i, j| cost(*i).total_cmp(&cost(*j)).then(i.cmp(j)));
        let mut picked: Vec<usize> = Vec::new();
        for i in order {
            let p = |k: usize| ((k / n) as f64, (k % n) as f64);
            if picked.iter().all(|j| {
                let (a, b) = (p(i), p(*j));
                (a.0 - b.0).hypot(a.1 - b.1) * cell >= 1.5
            }) {
                picked.push(i);
                if picked.len() == 5 {
                    break;
                }
            }
        }
        let rover_yaw = (truth[3][1] - truth[2][1])
            .atan2(truth[3][0] - truth[2][0])
            .to_degrees();
        let mut sites = Vec::new();
        let mut site_rows = Vec::new();
        let mut att_rows = Vec::new();
        let mut paths = Vec::new();
        for (k, i) in picked.iter().enumerate() {
            let (dn, de) = (half - (i / n) as f64 * cell, (i % n) as f64 * cell - half);
            let pos = [centre[0] + dn, centre[1] + de];
            let yaw = (rover_yaw + 35.0 * k as f64 - 40.0).rem_euclid(360.0);
            let (pitch, roll) = attitude(gradient(dn, de), yaw);
            let wobble = [0.21, -0.34, 0.12, 0.28, -0.17];
            sites.push(SiteMarker {
                rank: k as u32 + 1,
                position: pos,
                yaw_deg: Some(yaw),
            });
            let dist = dn.hypot(de);
            site_rows.push(vec![
                TableValue::Number((k + 1) as f64),
                TableValue::Number(pos[0]),
                TableValue::Number(pos[1]),
                TableValue::Number(yaw),
                TableValue::Number(pitch),
                TableValue::Number(roll),
                TableValue::Number(31.0 - 2.5 * k as f64 - slope[*i]),
                TableValue::Number(dist * (1.0 + 0.08 * k as f64)),
            ]);
            att_rows.push(AttitudeRow {
                label: format!("site {}", k + 1),
                predicted_pitch_deg: Some(pitch),
                predicted_roll_deg: Some(roll),
                true_pitch_deg: Some(pitch - wobble[k]),
                true_roll_deg: Some(roll + 0.6 * wobble[(k + 2) % 5]),
            });
            if k < 3 {
                let mid = [
                    centre[0] + 0.5 * dn + 0.18 * de,
                    centre[1] + 0.5 * de - 0.18 * dn,
                ];
                paths.push(MapPath {
                    label: "planned path".into(),
                    points: vec![centre, mid, pos],
                });
            }
        }
        let att_rms = crate::attitude::rms(att_rows.iter().flat_map(|r| {
            [
                r.predicted_pitch_deg
                    .zip(r.true_pitch_deg)
                    .map(|(p, t)| p - t),
                r.predicted_roll_deg
                    .zip(r.true_roll_deg)
                    .map(|(p, t)| p - t),
            ]
        }));

        ReportInput {
            title: "roverloc demo — simulated traverse, seed 7".into(),
            subtitle: Some("4 stations · 22.4 m path · 8 Navcam pairs + 1 Hazcam pair per station at 1024 × 1024".into()),
            generator: Some("roverloc 0.1.0".into()),
            date: Some("2026-12-12 21:00 UTC".into()),
            key_numbers: vec![
                KeyNumber::new("Relative localization error", Some(0.41), "%").with_detail("of path length, proposed"),
                KeyNumber::new("Navcam position error δ", Some(3.73), "mm").with_detail("mean over stations, proposed"),
                KeyNumber::new("Navcam angle error", Some(0.235), "°").with_detail("mean over stations, proposed"),
                KeyNumber::new("DEM MAE at 2–6 m", Some(8.68), "mm").with_detail("kriging, cell-weighted"),
                KeyNumber::new("Attitude prediction RMS", att_rms, "°").with_detail("pitch and roll, 5 sites"),
                KeyNumber::new("Seconds per station", Some(11.3), "s").with_detail("end to end, 2 cores"),
            ],
            traverse: Some(TraverseMap {
                stations,
                estimate_label: Some("roverloc (WTLS, chained)".into()),
                second_label: Some("Umeyama baseline".into()),
                telemetry_label: None,
                ellipse_exaggeration: None,
            }),
            camera_pose_errors: Some(PoseErrorTable {
                methods: methods.iter().map(|m| m.to_string()).collect(),
                rows,
                caption: Some("δ: distance between the estimated and the true left Navcam centre; angle: rotation angle of R_true⁻¹·R_est; σ0: a-posteriori reprojection RMS.".into()),
            }),
            terrain_errors: Some(TerrainErrorTable {
                rows: terrain,
                caption: Some("Error = DEM − true surface at cell centres; σ-consistency = RMS(error / σ), 1 when σ is right.".into()),
            }),
            dem: Some(DemMap {
                hillshade: Raster { rows: n, cols: n, channels: 1, pixels },
                origin,
                cell_m: cell,
                feasible: Some(feasible),
                sites,
                paths,
                rover: Some(MapPose { position: centre, yaw_deg: rover_yaw }),
                caption: Some("Sun from the north-west at 40°.".into()),
            }),
            sites: Some(DataTable {
                columns: vec![
                    Column::new("Rank", "", 0),
                    Column::new("North x", "m", 2),
                    Column::new("East y", "m", 2),
                    Column::new("Yaw", "°", 1),
                    Column::new("Pitch", "°", 2),
                    Column::new("Roll", "°", 2),
                    Column::new("Belly margin", "mm", 0),
                    Column::new("Path cost", "m", 2),
                ],
                rows: site_rows,
                caption: Some("Ranked by the settled attitude against the limits, then by path cost.".into()),
            }),
            attitude: Some(AttitudeComparison {
                rows: att_rows,
                caption: Some("Error = predicted − true.".into()),
            }),
            timings: vec![
                StageTiming { stage: "simulate".into(), seconds: Some(4.1) },
                StageTiming { stage: "tie points".into(), seconds: Some(9.8) },
                StageTiming { stage: "block adjustment".into(), seconds: Some(6.2) },
                StageTiming { stage: "localization".into(), seconds: Some(0.4) },
                StageTiming { stage: "stereo + DEM".into(), seconds: Some(14.7) },
                StageTiming { stage: "site search".into(), seconds: Some(3.9) },
                StageTiming { stage: "report".into(), seconds: Some(0.2) },
            ],
            warnings: vec![
                "station 3: hazcam_r_003.png could not be decoded (corrupt PNG); the station used its Navcam pairs only".into(),
                "station 2: telemetry has no mast yaw for pair 6; the nominal 45° was used with σ 2°".into(),
            ],
            config: vec![
                ConfigEntry::new("seed", 7),
                ConfigEntry::new("stations", 4),
                ConfigEntry::new("image_px", 1024),
                ConfigEntry::new("spacing_m", 7.0),
                ConfigEntry::new("pixel_sigma_px", 0.5),
                ConfigEntry::new("joint_sigma_deg", 0.2),
                ConfigEntry::new("dem_cell_m", 0.05),
                ConfigEntry::new("top_k_sites", 5),
            ],
        }
    }
}
