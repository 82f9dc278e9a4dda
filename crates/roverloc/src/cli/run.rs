//! `roverloc run --config mission.toml`: the mission pipeline on a data set in the documented
//! station format ([`super::stages`]: per-station block adjustment, then station-to-station
//! localization), resumable: a rerun into the same output folder skips every unit whose
//! inputs are unchanged (`--force` reruns all).
//!
//! ```text
//! roverloc run --config mission.toml
//! roverloc run --config mission.toml --out runs/again --json
//! ```
//!
//! Writes (layout: `docs/FORMATS.md`, "Mission outputs") `OUT/stations/NNN/{adjustment.json,
//! tie_points.csv, station.cbor, stage-adjust.json}`, `OUT/{localization.json,
//! trajectory_wtls.tum, trajectory_umeyama.tum, stage-localize.json, stations.json,
//! summary.json}`. Exit code: 0 every station and stage completed; 3 partial (some stations
//! failed, listed in `failed_stations`; the traverse was localized over the others); 1 no
//! traverse (bad mission file or data set, fewer than two stations adjusted); 2 usage error.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::Value;

use super::mission::Mission;
use super::output::write_atomic;
use super::report::{ReportExtras, write_report};
use super::stages::{Completion, RunOptions, run_mission};

/// Arguments of `roverloc run`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc run --config mission.toml\n  roverloc run --config mission.toml --out runs/again --force --json\n\nExit codes: 0 complete, 3 partial (some stations failed), 1 nothing (no traverse), 2 usage."
)]
pub struct RunArgs {
    /// Mission file (TOML; format: docs/FORMATS.md, example: docs/examples/mission.toml).
    #[arg(long)]
    config: PathBuf,
    /// Output folder; replaces the mission file's `out`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Rerun every stage even when its outputs are up to date.
    #[arg(long)]
    force: bool,
    /// Print the summary as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// Writes `OUT/summary.json`.
///
/// # Errors
/// The file cannot be written.
pub fn write_summary(out: &std::path::Path, summary: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(summary).context("summary")? + "\n";
    write_atomic(&out.join("summary.json"), text.as_bytes())
}

/// Runs `roverloc run`.
///
/// # Errors
/// A bad mission file (file, line, key), an unreadable data set; see the module doc for the
/// exit codes of partial runs.
pub fn run(args: &RunArgs) -> Result<ExitCode> {
    let m = Mission::read(&args.config, args.out.as_deref())?;
    let r = run_mission(
        &m,
        &RunOptions {
            force: args.force,
            progress: !args.json,
        },
    )?;
    let mut r = r;
    if m.report.enabled {
        let extras = ReportExtras {
            title: m.report.title.clone(),
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        match write_report(&m.out, &r.summary, &r, &extras) {
            Ok(p) => r.summary["report"] = serde_json::json!(p.display().to_string()),
            Err(e) => {
                let msg = format!("report: {e:#}");
                tracing::warn!("{msg}");
                if let Some(w) = r.summary["warnings"].as_array_mut() {
                    w.push(msg.into());
                }
            }
        }
        r.summary["timings_s"]["stages"]["report"] = serde_json::json!(t0.elapsed().as_secs_f64());
    }
    write_summary(&m.out, &r.summary)?;
    let s = &r.summary;
    if args.json {
        outln!("{}", serde_json::to_string(s)?);
    } else {
        outln!(
            "roverloc run — {} ({} of {} stations adjusted)",
            m.dataset.display(),
            s["stations"],
            s["stations_total"]
        );
        outln!(
            "{:<10} {:>8} {:>5} {:>8} {:>7} {:>9}",
            "stage",
            "status",
            "ran",
            "skipped",
            "failed",
            "seconds"
        );
        for (name, v) in s["stages"].as_object().into_iter().flatten() {
            outln!(
                "{:<10} {:>8} {:>5} {:>8} {:>7} {:>9.2}",
                name,
                v["status"].as_str().unwrap_or(""),
                v["ran"].as_u64().unwrap_or(0),
                v["skipped"].as_u64().unwrap_or(0),
                v["failed"].as_u64().unwrap_or(0),
                v["seconds"].as_f64().unwrap_or(f64::NAN)
            );
        }
        for f in s["failed_stations"].as_array().into_iter().flatten() {
            outln!(
                "FAILED {} ({}): {}",
                f["station"].as_str().unwrap_or("traverse"),
                f["stage"].as_str().unwrap_or(""),
                f["error"].as_str().unwrap_or("")
            );
        }
        if let Some(last) = s["traverse"]["stations"].as_array().and_then(|v| v.last()) {
            outln!(
                "last station T_world_rover: {}",
                serde_json::to_string(&last["T_world_rover"])?
            );
        }
        if let Some(e) = s["relative_localization_error_pct"]["wtls"].as_f64() {
            outln!("relative localization error (truth in the data set): wtls {e:.3} %");
        }
        for w in s["warnings"].as_array().into_iter().flatten() {
            outln!("warning: {}", w.as_str().unwrap_or_default());
        }
        outln!("wrote {}", m.out.join("summary.json").display());
        if let Some(p) = s["report"].as_str() {
            outln!("wrote {p}");
        }
    }
    if let Completion::Nothing(why) = &r.completion {
        eprintln!("error: {why}");
    }
    Ok(ExitCode::from(r.completion.exit_code()))
}
