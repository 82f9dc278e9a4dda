//! `roverloc adjust STATION_DIR`: the block adjustment of one station (seed 002) — tie points
//! of all Navcam pairs and the Hazcam pair, then Classical-TR, BA+Geometry and the proposed
//! adjustment with joint-angle pseudo-observations; a Table-I-like comparison when the data
//! set has truth.
//!
//! ```text
//! roverloc sim --out sim-data
//! roverloc adjust sim-data/stations/000 --out adjust-000 --json
//! ```
//!
//! Writes `OUT/adjustment.json` (poses, covariances, σ0, residual statistics, tie-point
//! statistics, errors against truth) and `OUT/tie_points.csv` (formats: `docs/FORMATS.md`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use roverloc_data::load_station_dir;
use roverloc_nav::pipeline::process_station;

use super::output::write_atomic;
use super::station::{PipelineArgs, station_json, table_text, tie_points_csv};

/// Arguments of `roverloc adjust`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc adjust sim-data/stations/000\n  roverloc adjust sim-data/stations/001 --out adj-001 --joint-sigma-deg 0.3 --json"
)]
pub struct AdjustArgs {
    /// Station folder (with station.toml and its images; the rig is found beside it or in the data set).
    station: PathBuf,
    /// Rig file (TOML); default: rig.toml beside station.toml or in the data set around it.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Output folder for adjustment.json and tie_points.csv.
    #[arg(long, default_value = "roverloc-adjust")]
    out: PathBuf,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Print the result as one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc adjust`.
///
/// # Errors
/// Bad station or rig files (naming file and field), unreadable images, unsolvable problems.
pub fn run(args: &AdjustArgs) -> Result<ExitCode> {
    let opts = args.pipeline.options()?;
    let input = load_station_dir(&args.station, args.rig.as_deref())?;
    let r = process_station(&input.station, &input.rig, &opts)
        .with_context(|| format!("station {}", args.station.display()))?;
    let v = station_json(&r, input.truth.as_ref());
    write_atomic(
        &args.out.join("adjustment.json"),
        (serde_json::to_string_pretty(&v)? + "\n").as_bytes(),
    )?;
    write_atomic(
        &args.out.join("tie_points.csv"),
        tie_points_csv(&r).as_bytes(),
    )?;
    if args.json {
        outln!("{}", serde_json::to_string(&v)?);
    } else {
        outln!(
            "station {} ({}): {} Navcam pairs{}, {} tie points ({} linking camera pairs, {} used), {} outlier observations",
            r.index,
            args.station.display(),
            r.ties.setup.navcam_pairs,
            if r.ties.setup.has_hazcam {
                " + Hazcam"
            } else {
                ", no Hazcam"
            },
            r.ties.stats.tracks,
            r.ties.stats.cross_pair,
            r.ties.stats.selected,
            r.adjustment.rejected_observations
        );
        out!("{}", table_text(&r, input.truth.as_ref()));
        if input.truth.is_none() {
            outln!("(no truth in this data set: errors not computed)");
        }
        for w in &r.warnings {
            outln!("warning: {w}");
        }
        outln!("wrote {}", args.out.join("adjustment.json").display());
    }
    Ok(ExitCode::SUCCESS)
}
