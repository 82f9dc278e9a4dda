//! roverloc's run report: one self-contained `report.html` from plain data.
//!
//! Problem: a ground team wants one page per drive to decide from (where the rover is and how
//! sure, how good the camera poses and the terrain are, where it can park), and a newcomer wants
//! the same for the simulated demo. The page must open anywhere, offline, years later.
//!
//! Method: [`ReportInput`] holds only plain numbers and strings (no roverloc types, so this
//! crate depends on none of the others); [`render_html`] turns it into one HTML document with
//! inline CSS, inline SVG figures drawn with `plotters` (SVG backend, no system fonts) and the
//! DEM hillshade as a base64 PNG. There is no script, and a Content-Security-Policy forbids
//! scripts and any network fetch. Sections whose data is absent are left out.
//!
//! Conventions: world NED plan coordinates `[x north, y east]` in metres, maps north up with
//! east to the right at equal scale; angles in degrees, yaw clockwise from north; see
//! [`input`]. Every caller string is escaped; missing or non-finite numbers show "–".
//! The renderer reads no clock and no environment: the same input gives the same bytes.
//!
//! Failure modes: inconsistent tables and bad rasters are typed [`ReportError`]s, never
//! panics.
//!
//! ```
//! use roverloc_report::{KeyNumber, ReportInput, render_html};
//!
//! // A minimal report: a title and one number.
//! let mut input = ReportInput::new("roverloc demo");
//! input.key_numbers.push(KeyNumber::new("Seconds per station", Some(11.3), "s"));
//! let html = render_html(&input)?;
//! assert!(html.starts_with("<!DOCTYPE html>"));
//!
//! // The synthetic example has every section.
//! let full = render_html(&ReportInput::example())?;
//! assert!(full.contains("id=\"traverse\"") && full.contains("data:image/png;base64,"));
//! # Ok::<(), roverloc_report::ReportError>(())
//! ```

mod attitude;
mod dem_map;
mod example;
mod figure;
mod html;
pub mod input;
mod png;
mod tables;
pub mod text;
mod traverse;

pub use input::{
    AttitudeComparison, AttitudeRow, Column, ConfigEntry, Cov2, DataTable, DemMap, KeyNumber,
    MapPath, MapPose, PoseErrorCell, PoseErrorRow, PoseErrorTable, Raster, ReportInput, SiteMarker,
    StageTiming, TableValue, TerrainErrorRow, TerrainErrorTable, TraverseMap, TraverseStation,
};

/// Errors of [`render_html`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReportError {
    /// A table row with the wrong number of cells.
    #[error("{table} row {row} has {got} cells, {expected} expected")]
    Table {
        /// Which table (`camera_pose_errors`, `sites`).
        table: &'static str,
        /// Row index (0-based).
        row: usize,
        /// Cells expected (methods or columns).
        expected: usize,
        /// Cells given.
        got: usize,
    },
    /// A raster or its georeference is unusable.
    #[error("DEM figure: {0}")]
    BadRaster(String),
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Png(String),
    /// A figure could not be drawn.
    #[error("plotting: {0}")]
    Plot(String),
}

/// Renders the report as one self-contained HTML document.
pub fn render_html(input: &ReportInput) -> Result<String, ReportError> {
    let mut sections: Vec<(&str, &str, String)> = Vec::new();
    let mut push = |id: &'static str, title: &'static str, lead: &str, body: String| {
        sections.push((id, title, html::section(id, title, lead, &body)));
    };
    if !input.warnings.is_empty() {
        push(
            "warnings",
            "Warnings",
            "What the run could not use or had to work around.",
            tables::warnings(&input.warnings),
        );
    }
    if let Some(t) = input.traverse.as_ref().filter(|t| !t.stations.is_empty()) {
        push(
            "traverse",
            "Traverse",
            "Station-to-station localization: each estimate with its 2σ horizontal error ellipse, against truth and telemetry where known.",
            traverse::section(t)?,
        );
    }
    if let Some(t) = &input.camera_pose_errors {
        push(
            "camera-poses",
            "Camera pose errors (Table I)",
            "Left Navcam pose per station and method: position error δ, angle error and the adjustment's σ0. The smallest δ of each row is highlighted.",
            tables::pose_errors(t)?,
        );
    }
    if input.dem.is_some() || input.sites.is_some() {
        let mut body = String::new();
        if let Some(d) = &input.dem {
            body.push_str(&dem_map::figure(d)?);
        }
        if let Some(s) = &input.sites {
            body.push_str("<h3>Top-ranked sites</h3>");
            body.push_str(&tables::data_table(s, "sites")?);
        }
        push(
            "terrain",
            "Terrain and sleep sites",
            "The DEM around the rover, the cells where the rover can settle within its limits, and the best-ranked sites with the paths to them.",
            body,
        );
    }
    if let Some(t) = &input.terrain_errors {
        push(
            "terrain-accuracy",
            "Terrain accuracy (Table IV)",
            "DEM elevation error against truth by gridding method and range from the rover.",
            tables::terrain_errors(t),
        );
    }
    if let Some(a) = input.attitude.as_ref().filter(|a| !a.rows.is_empty()) {
        push(
            "attitude",
            "Attitude prediction",
            "Rover pitch and roll predicted from the DEM at the sites, against truth where known.",
            attitude::section(a)?,
        );
    }
    if !input.timings.is_empty() {
        push(
            "timings",
            "Timings",
            "Wall time per pipeline stage.",
            tables::timings(&input.timings),
        );
    }
    if !input.config.is_empty() {
        push("config", "Configuration", "", tables::config(&input.config));
    }
    Ok(html::page(input, &sections))
}
