//! `report.html` of `roverloc run` and `roverloc demo`: fills `roverloc-report`'s plain-data
//! [`ReportInput`] from what the mission wrote (`summary.json`, `stations.json`, the last
//! station's `dem.tif`, `sites/`) and, for the demo, the truth comparisons.
//!
//! Sections: key numbers (the summary's headline keys; "–" where there is no truth), the
//! traverse (localized positions with their 2σ horizontal ellipses — the position block of
//! the pose covariance rotated into the world frame, `Σ_p = R Σ_ρρ Rᵀ` for the right-tangent
//! convention of `localization.json` — against truth, telemetry and the Umeyama baseline),
//! Table I (seed 002's form: per station and method the mean left-Navcam δ and angle, σ0),
//! Table IV (DEM error per method and range band, from `summary.terrain_errors` when the run
//! had truth), the last station's hillshade with feasible cells, ranked sites, their paths
//! and the rover, the site table, predicted against true attitude, stage timings, warnings and
//! the configuration. The report is rendered last and always rewritten (it costs well under a
//! second); it is written atomically.

use std::path::Path;

use anyhow::{Context, Result};
use roverloc_report::{
    AttitudeComparison, AttitudeRow, Column, ConfigEntry, Cov2, DataTable, DemMap, KeyNumber,
    MapPath, MapPose, PoseErrorCell, PoseErrorRow, PoseErrorTable, Raster, ReportInput, SiteMarker,
    StageTiming, TableValue, TerrainErrorRow, TerrainErrorTable, TraverseMap, TraverseStation,
    render_html,
};
use roverloc_terrain::hillshade::hillshade;
use roverloc_terrain::io::geotiff::{decode_band, read_dem};
use serde_json::Value;

use super::attitude_eval::AttitudeSample;
use super::output::write_atomic;
use roverloc_nav::block_adjustment::AdjustMethod;
use roverloc_sim::rover::ypr_from_rotation;

use super::stages::{MissionRun, mean, nums};

/// Attitude rows shown in the table and scatter (the RMS in the key numbers uses all).
const ATTITUDE_ROWS: usize = 24;

/// What the caller adds to the mission's own outputs.
#[derive(Default)]
pub struct ReportExtras<'a> {
    /// Title (default: from the data set).
    pub title: Option<String>,
    /// Subtitle line.
    pub subtitle: Option<String>,
    /// Predicted against true attitude (the demo).
    pub attitude: Option<&'a [AttitudeSample]>,
    /// True rover positions `[x north, y east]` (world, metres) of the traverse's stations
    /// (the demo), in the order of `MissionRun::stations`.
    pub truth_xy: Vec<Option<[f64; 2]>>,
}

fn f(v: &Value) -> Option<f64> {
    v.as_f64().filter(|x| x.is_finite())
}

/// The current UTC date and time, `YYYY-MM-DD HH:MM UTC`.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    utc_from_unix(secs)
}

/// `YYYY-MM-DD HH:MM UTC` of a Unix time (proleptic Gregorian; the civil-from-days algorithm
/// of H. Hinnant, "chrono-compatible low-level date algorithms").
pub fn utc_from_unix(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        rem / 3600,
        (rem % 3600) / 60
    )
}

fn key_numbers(s: &Value) -> Vec<KeyNumber> {
    let rms = &s["attitude_prediction_rms_deg"];
    let att = match (f(&rms["pitch"]), f(&rms["roll"])) {
        (Some(p), Some(r)) => Some(p.max(r)),
        _ => None,
    };
    vec![
        KeyNumber::new(
            "Relative localization error",
            f(&s["relative_localization_error_pct"]["wtls"]),
            "%",
        )
        .with_detail("final position error / path length, WTLS"),
        KeyNumber::new(
            "Navcam position error δ",
            f(&s["navcam_position_error_mm"]["proposed"]),
            "mm",
        )
        .with_detail("mean over stations, proposed"),
        KeyNumber::new(
            "Navcam angle error",
            f(&s["navcam_angle_error_deg"]["proposed"]),
            "°",
        )
        .with_detail("mean over stations, proposed"),
        KeyNumber::new("DEM MAE at 2–6 m", f(&s["dem_mae_mm_2_6m"]), "mm")
            .with_detail(s["terrain_method"].as_str().unwrap_or("per station, mean")),
        KeyNumber::new("Attitude prediction RMS", att, "°").with_detail(format!(
            "larger of pitch {} / roll {}, {} poses",
            f(&rms["pitch"]).map_or("–".into(), |v| format!("{v:.3}")),
            f(&rms["roll"]).map_or("–".into(), |v| format!("{v:.3}")),
            rms["n"].as_u64().unwrap_or(0)
        )),
        KeyNumber::new("Seconds per station", f(&s["seconds_per_station"]), "s")
            .with_detail("end to end"),
    ]
}

fn traverse(s: &Value, run: &MissionRun, truth_xy: &[Option<[f64; 2]>]) -> Option<TraverseMap> {
    let st = s["traverse"]["stations"].as_array()?;
    let stations: Vec<TraverseStation> = run
        .stations
        .iter()
        .enumerate()
        .filter_map(|(j, (station, pose))| {
            let pose = (*pose)?;
            let v = st.get(j)?;
            let rows: Option<Vec<Vec<f64>>> = serde_json::from_value(v["covariance"].clone()).ok();
            let covariance = rows.filter(|r| r.len() == 6).map(|r| {
                let c = nalgebra::Matrix3::from_fn(|i, k| r[i][k]);
                let w = pose.r() * c * pose.r().transpose();
                Cov2 {
                    xx: w[(0, 0)],
                    xy: w[(0, 1)],
                    yy: w[(1, 1)],
                }
            });
            let um = &v["T_world_rover_umeyama"]["translation"];
            Some(TraverseStation {
                name: format!("{}", station.index),
                estimate: [pose.translation.x, pose.translation.y],
                covariance,
                truth: truth_xy.get(j).copied().flatten(),
                telemetry: Some([
                    station.telemetry.T_world_rover.translation.x,
                    station.telemetry.T_world_rover.translation.y,
                ]),
                second: f(&um[0]).zip(f(&um[1])).map(|(x, y)| [x, y]),
            })
        })
        .collect();
    (!stations.is_empty()).then(|| TraverseMap {
        stations,
        estimate_label: Some("roverloc (WTLS, chained)".into()),
        second_label: Some("Umeyama baseline".into()),
        telemetry_label: Some("telemetry (dead reckoning)".into()),
        ellipse_exaggeration: None,
    })
}

fn table_one(stations: &[Value]) -> Option<PoseErrorTable> {
    let methods = AdjustMethod::ALL.map(AdjustMethod::key);
    let rows: Vec<PoseErrorRow> = stations
        .iter()
        .filter(|v| v["errors"].is_object())
        .map(|v| PoseErrorRow {
            station: v["station"].to_string(),
            cells: methods
                .iter()
                .map(|m| PoseErrorCell {
                    position_mm: mean(&nums(&v["errors"][*m]["position_error_mm"])),
                    angle_deg: mean(&nums(&v["errors"][*m]["angle_error_deg"])),
                    sigma0: f(&v["methods"][*m]["sigma0_px"]),
                })
                .collect(),
        })
        .collect();
    (!rows.is_empty()).then(|| PoseErrorTable {
        methods: methods.iter().map(|m| m.to_string()).collect(),
        rows,
        caption: Some(
            "Left-Navcam pose errors against truth per station (mean over its pairs): δ = camera \
             centre error; angle of R_est·R_trueᵀ; σ0 = a-posteriori image σ (px)."
                .into(),
        ),
    })
}

fn table_four(s: &Value) -> Option<TerrainErrorTable> {
    let rows: Vec<TerrainErrorRow> = s["terrain_errors"]
        .as_array()?
        .iter()
        .flat_map(|m| {
            let method = m["method"].as_str().unwrap_or("?").to_string();
            m["bands"]
                .as_array()
                .into_iter()
                .flatten()
                .map(move |b| TerrainErrorRow {
                    method: method.clone(),
                    band: format!(
                        "{}–{} m",
                        f(&b["from_m"]).unwrap_or(f64::NAN),
                        f(&b["to_m"]).unwrap_or(f64::NAN)
                    ),
                    mae_mm: f(&b["mae_mm"]),
                    rms_mm: f(&b["rms_mm"]),
                    cells: b["cells"].as_u64(),
                    sigma_consistency: f(&b["within_2sigma"]),
                })
        })
        .collect();
    (!rows.is_empty()).then(|| TerrainErrorTable {
        rows,
        caption: Some(
            "DEM elevation error against the true surface per plan range from the rover, pooled \
             over the stations, each station's pose error removed; σ-consistency = fraction of \
             cells with |error| < 2σ."
                .into(),
        ),
    })
}

/// The last station's DEM figure and the site table.
fn dem_and_sites(run: &MissionRun) -> Result<(Option<DemMap>, Option<DataTable>)> {
    let Some(Some(dem_path)) = run.dems.last() else {
        return Ok((None, None));
    };
    let dem = read_dem(dem_path, None)
        .with_context(|| format!("report: cannot read {}", dem_path.display()))?;
    let shade = hillshade(&dem, 135f64.to_radians(), 30f64.to_radians());
    let g = dem.georef();
    let mut map = DemMap {
        hillshade: Raster {
            rows: shade.height,
            cols: shade.width,
            channels: 3,
            pixels: shade.rgb,
        },
        origin: [g.north_edge - 0.5 * g.cell, g.west_edge + 0.5 * g.cell],
        cell_m: g.cell,
        rover: run.stations.last().and_then(|(_, p)| *p).map(|p| MapPose {
            position: [p.translation.x, p.translation.y],
            yaw_deg: ypr_from_rotation(&p.r()).0.to_degrees(),
        }),
        caption: Some(format!(
            "The last station's DEM ({} method), placed at the localized pose; black: not seen \
             by the Navcams.",
            run.terrain_method
        )),
        ..Default::default()
    };
    let mut table = None;
    if let Some(dir) = &run.sites_dir {
        if let Ok(bytes) = std::fs::read(dir.join("feasible_headings.tif"))
            && let Ok(b) = decode_band(&bytes)
            && b.rows == dem.rows()
            && b.cols == dem.cols()
        {
            map.feasible = Some(b.values.iter().map(|v| *v > 0.0).collect());
        }
        let s: Value = super::runner::read_json(&dir.join("sites.json"))?;
        let sites = s["sites"].as_array().cloned().unwrap_or_default();
        for x in &sites {
            let (Some(px), Some(py)) = (f(&x["x"]), f(&x["y"])) else {
                continue;
            };
            map.sites.push(SiteMarker {
                rank: x["rank"].as_u64().unwrap_or(0) as u32,
                position: [px, py],
                yaw_deg: f(&x["yaw_deg"]),
            });
            let pts: Vec<[f64; 2]> = serde_json::from_value(x["path"].clone()).unwrap_or_default();
            if pts.len() > 1 {
                map.paths.push(MapPath {
                    label: "planned path".into(),
                    points: pts,
                });
            }
        }
        let cols = [
            ("rank", "", 0),
            ("x", "m", 2),
            ("y", "m", 2),
            ("yaw", "°", 1),
            ("pitch", "°", 2),
            ("roll", "°", 2),
            ("clearance", "m", 3),
            ("margin", "°", 2),
            ("path cost", "m", 2),
            ("pitch (rocker-bogie)", "°", 2),
            ("roll (rocker-bogie)", "°", 2),
        ];
        let rows: Vec<Vec<TableValue>> = sites
            .iter()
            .map(|x| {
                [
                    "rank",
                    "x",
                    "y",
                    "yaw_deg",
                    "pitch_deg",
                    "roll_deg",
                    "clearance_m",
                    "margin_deg",
                    "path_cost_m",
                ]
                .iter()
                .map(|k| TableValue::from(f(&x[*k])))
                .chain([
                    TableValue::from(f(&x["rocker_bogie"]["pitch_deg"])),
                    TableValue::from(f(&x["rocker_bogie"]["roll_deg"])),
                ])
                .collect()
            })
            .collect();
        table = Some(DataTable {
            columns: cols
                .iter()
                .map(|(n, u, d)| Column::new(*n, u, *d))
                .collect(),
            rows,
            caption: Some(format!(
                "Top sites by score ({} model search over {} headings; {} feasible cells).",
                s["model"].as_str().unwrap_or("?"),
                s["headings"],
                s["cells"]["feasible"]
            )),
        });
    }
    Ok((Some(map), table))
}

fn attitude(samples: &[AttitudeSample]) -> AttitudeComparison {
    let predicted: Vec<&AttitudeSample> = samples
        .iter()
        .filter(|p| p.pitch_deg.is_finite() && p.roll_deg.is_finite())
        .collect();
    AttitudeComparison {
        rows: predicted
            .iter()
            .take(ATTITUDE_ROWS)
            .map(|p| AttitudeRow {
                label: format!("({:.2}, {:.2}) {:.0}°", p.x, p.y, p.yaw_deg),
                predicted_pitch_deg: Some(p.pitch_deg).filter(|v| v.is_finite()),
                predicted_roll_deg: Some(p.roll_deg).filter(|v| v.is_finite()),
                true_pitch_deg: Some(p.true_pitch_deg),
                true_roll_deg: Some(p.true_roll_deg),
            })
            .collect(),
        caption: Some(format!(
            "Rocker-bogie attitude predicted on the last station's DEM against the simulator's \
             settling on the true terrain, random poses 2–6 m ahead: {} of {} predicted poses \
             shown ({} fell on DEM holes); the key number is over all predicted.",
            predicted.len().min(ATTITUDE_ROWS),
            predicted.len(),
            samples.len() - predicted.len()
        )),
    }
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<ConfigEntry>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        Value::Null => {}
        Value::String(s) => out.push(ConfigEntry::new(prefix, s)),
        x => out.push(ConfigEntry::new(prefix, x)),
    }
}

/// Builds the report's input (module doc).
///
/// # Errors
/// An unreadable DEM or `sites.json`.
pub fn report_input(
    out: &Path,
    summary: &Value,
    run: &MissionRun,
    extras: &ReportExtras<'_>,
) -> Result<ReportInput> {
    let title = extras.title.clone().unwrap_or_else(|| {
        format!(
            "roverloc run — {}",
            Path::new(summary["dataset"].as_str().unwrap_or("data set"))
                .file_name()
                .map_or("data set".into(), |n| n.to_string_lossy().into_owned())
        )
    });
    let mut r = ReportInput::new(title);
    r.subtitle = extras.subtitle.clone().or_else(|| {
        Some(format!(
            "{} of {} stations localized · path {} m",
            summary["stations"],
            summary["stations_total"],
            f(&summary["path_length_m"]).map_or("–".into(), |v| format!("{v:.2}"))
        ))
    });
    r.generator = Some(format!("roverloc {}", env!("CARGO_PKG_VERSION")));
    r.date = Some(utc_now());
    r.key_numbers = key_numbers(summary);
    r.traverse = traverse(summary, run, &extras.truth_xy);
    let stations: Vec<Value> =
        super::runner::read_json(&out.join("stations.json")).unwrap_or_default();
    r.camera_pose_errors = table_one(&stations);
    r.terrain_errors = table_four(summary);
    let (dem, sites) = dem_and_sites(run)?;
    r.dem = dem;
    r.sites = sites;
    r.attitude = extras.attitude.filter(|a| !a.is_empty()).map(attitude);
    // Stages in pipeline order, then any others.
    let stages = &summary["timings_s"]["stages"];
    let order = [
        "simulate", "adjust", "localize", "terrain", "predict", "evaluate",
    ];
    let others = stages
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, _)| k.as_str())
        .filter(|k| !order.contains(k) && *k != "report");
    r.timings = order
        .into_iter()
        .chain(others)
        .filter(|k| !stages[*k].is_null())
        .map(|k| StageTiming {
            stage: k.to_string(),
            seconds: f(&stages[k]),
        })
        .collect();
    r.warnings = summary["warnings"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|w| w.as_str().map(String::from))
        .collect();
    flatten("", &summary["options"], &mut r.config);
    flatten("demo", &summary["config"], &mut r.config);
    Ok(r)
}

/// Renders and writes `OUT/report.html` atomically; returns its path.
///
/// # Errors
/// [`report_input`]'s, a rendering error, an unwritable file.
pub fn write_report(
    out: &Path,
    summary: &Value,
    run: &MissionRun,
    extras: &ReportExtras<'_>,
) -> Result<std::path::PathBuf> {
    let input = report_input(out, summary, run, extras)?;
    let html = render_html(&input).context("rendering report.html")?;
    let path = out.join("report.html");
    write_atomic(&path, html.as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_follow_the_gregorian_calendar() {
        assert_eq!(utc_from_unix(0), "1970-01-01 00:00 UTC");
        assert_eq!(utc_from_unix(1_797_111_600), "2026-12-12 21:40 UTC");
        assert_eq!(utc_from_unix(951_868_740), "2000-02-29 23:59 UTC");
        assert_eq!(utc_from_unix(-3600), "1969-12-31 23:00 UTC");
    }
}
