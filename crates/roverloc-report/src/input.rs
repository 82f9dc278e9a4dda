//! The report's input: plain data, no roverloc types, (de)serialisable with serde.
//!
//! Everything except [`ReportInput::title`] is optional: a section whose data is absent
//! (`None` or an empty list) is left out of the page, so a run without truth or without
//! terrain still renders.
//!
//! # Conventions
//! - Plan positions are world NED metres written `[x, y]`: **x north, y east**. Maps put east
//!   to the right and north up, with equal scale on both axes.
//! - Angles are **degrees** here (this is a report); yaw / heading is positive clockwise seen
//!   from above, 0° = north, 90° = east (`docs/CONVENTIONS.md`).
//! - A measured value that may be missing is `Option<f64>`; `None`, NaN and ±∞ all render as
//!   "–". (serde_json writes a non-finite `f64` as `null`, which reads back as `None`.)
//!   Coordinates are plain `f64`; a non-finite point is simply not drawn.
//! - Text is text: every string is escaped on output, none is trusted as HTML.

use serde::{Deserialize, Serialize};

/// Everything the report shows. Build it by hand, from JSON, or start from
/// [`ReportInput::new`] and fill the sections you have.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReportInput {
    /// Page title and heading (the only required field), e.g. "roverloc demo — seed 7".
    pub title: String,
    /// A line under the title: data set, traverse, operator note.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subtitle: Option<String>,
    /// Who made the report, e.g. "roverloc 0.1.0 (git 9aaee57)"; shown in the header and footer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generator: Option<String>,
    /// When, as the caller wants it shown (e.g. an ISO-8601 UTC string). The renderer never
    /// reads a clock, so the same input always gives the same bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub date: Option<String>,
    /// Headline numbers, shown as cards in the header in this order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub key_numbers: Vec<KeyNumber>,
    /// The traverse map: estimated rover positions with error ellipses, truth, telemetry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub traverse: Option<TraverseMap>,
    /// Table I (seed 002's form): Navcam pose errors per station and method.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_pose_errors: Option<PoseErrorTable>,
    /// Table IV: terrain error by method and range band.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terrain_errors: Option<TerrainErrorTable>,
    /// The DEM hillshade with feasible cells, sites, paths and the rover.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dem: Option<DemMap>,
    /// The top-k sites as a table with caller-chosen columns (rank, x, y, yaw, pitch, roll,
    /// margins, cost …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sites: Option<DataTable>,
    /// Predicted against true rover attitude at the sites (truth optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude: Option<AttitudeComparison>,
    /// Wall time per pipeline stage, in display order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub timings: Vec<StageTiming>,
    /// Warnings of the run (corrupt images, missing telemetry, …), one line each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The run configuration as key/value text, in display order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub config: Vec<ConfigEntry>,
}

impl ReportInput {
    /// An input with a title and every section absent.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }
}

/// One headline number (a card in the header).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyNumber {
    /// What it is, e.g. "Relative localization error".
    pub label: String,
    /// The value; `None` or non-finite shows "–".
    pub value: Option<f64>,
    /// Unit shown after the value, e.g. "%", "mm", "°", "s".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// Decimals; `None` picks them from the magnitude (3 significant digits or so).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decimals: Option<usize>,
    /// A small line under the value, e.g. "proposed method, 3 stations".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

impl KeyNumber {
    /// A card with a label, a value and a unit.
    pub fn new(label: impl Into<String>, value: Option<f64>, unit: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            value,
            unit: Some(unit.into()),
            ..Self::default()
        }
    }

    /// The same card with a detail line.
    pub fn with_detail(mut self, detail: impl Into<String>) -> Self {
        self.detail = Some(detail.into());
        self
    }
}

/// A horizontal (plan) covariance in the world NED frame, metres².
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Cov2 {
    /// Var(x north).
    pub xx: f64,
    /// Cov(x north, y east).
    pub xy: f64,
    /// Var(y east).
    pub yy: f64,
}

/// The traverse map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TraverseMap {
    /// Stations in traverse order.
    pub stations: Vec<TraverseStation>,
    /// Legend name of the estimate (default "estimate").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate_label: Option<String>,
    /// Legend name of the second estimate series, when stations carry one (default
    /// "second estimate"), e.g. "Umeyama baseline".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second_label: Option<String>,
    /// Legend name of the telemetry series (default "telemetry (dead reckoning)").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub telemetry_label: Option<String>,
    /// Scale factor applied to the drawn 2σ ellipses. `None`: 1 unless the largest ellipse
    /// would be under 1 % of the map, then a 1/2/5 × 10ⁿ factor that makes it about 6 %;
    /// the legend always states the factor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ellipse_exaggeration: Option<f64>,
}

/// One station of the traverse map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TraverseStation {
    /// Label drawn next to the estimate, e.g. "3" or "LE00306".
    pub name: String,
    /// Estimated rover position `[x north, y east]`, m.
    pub estimate: [f64; 2],
    /// Horizontal covariance of the estimate (m²); draws the 2σ ellipse.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Cov2>,
    /// True position when known, `[x north, y east]`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<[f64; 2]>,
    /// Telemetry / dead-reckoning position, `[x north, y east]`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub telemetry: Option<[f64; 2]>,
    /// A second estimate (e.g. an unweighted Umeyama baseline), `[x north, y east]`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second: Option<[f64; 2]>,
}

/// Table I in seed 002's form: per station and method, the Navcam position error δ, the
/// angle error and σ0. Methods are data (e.g. `classical_tr`, `ba_geometry`, `proposed`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrorTable {
    /// Method names, in column order.
    pub methods: Vec<String>,
    /// One row per station.
    pub rows: Vec<PoseErrorRow>,
    /// Caption under the table (what δ and the angle are, against what truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caption: Option<String>,
}

/// One station of Table I.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrorRow {
    /// Station label.
    pub station: String,
    /// One cell per method, in the order of [`PoseErrorTable::methods`].
    pub cells: Vec<PoseErrorCell>,
}

/// One method at one station of Table I.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrorCell {
    /// Navcam position error δ, mm.
    pub position_mm: Option<f64>,
    /// Navcam angle error, degrees.
    pub angle_deg: Option<f64>,
    /// A-posteriori σ0 of the adjustment (pixels).
    pub sigma0: Option<f64>,
}

/// Table IV: terrain (DEM) error against truth by method and range band.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainErrorTable {
    /// Rows in display order; rows of one method should be adjacent (they are grouped).
    pub rows: Vec<TerrainErrorRow>,
    /// Caption under the table (e.g. how σ-consistency is defined).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caption: Option<String>,
}

/// One method × range band of Table IV.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainErrorRow {
    /// Gridding method, e.g. "weighted mean" or "kriging".
    pub method: String,
    /// Range band from the rover, e.g. "2–4 m".
    pub band: String,
    /// Mean absolute elevation error, mm.
    pub mae_mm: Option<f64>,
    /// RMS elevation error, mm.
    pub rms_mm: Option<f64>,
    /// Number of DEM cells compared.
    pub cells: Option<u64>,
    /// σ-consistency as the caller defines it (e.g. RMS of error/σ, ideally 1).
    pub sigma_consistency: Option<f64>,
}

/// An 8-bit raster, row-major: `pixels[(r·cols + c)·channels + k]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Raster {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// 1 (grey) or 3 (RGB).
    pub channels: u8,
    /// `rows · cols · channels` bytes.
    pub pixels: Vec<u8>,
}

/// The DEM figure: a hillshade raster with overlays, drawn north up.
///
/// Georeference (the north-up raster order of `roverloc-terrain`'s `Dem` and GeoTIFF):
/// row `r` runs **southwards** and column `c` **eastwards**; the centre of cell `(r, c)` is
/// `x = origin[0] − r·cell_m` (north), `y = origin[1] + c·cell_m` (east). `origin` is the
/// centre of cell (0, 0), the north-west corner cell.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DemMap {
    /// The hillshade (grey or RGB). Rasters larger than 800 px on a side are reduced by an
    /// integer box filter before they are embedded.
    pub hillshade: Raster,
    /// Centre of cell (0, 0) `[x north, y east]`, m.
    pub origin: [f64; 2],
    /// Cell size, m.
    pub cell_m: f64,
    /// Feasible cells (translucent green), `rows · cols` row-major on the hillshade grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feasible: Option<Vec<bool>>,
    /// Top-k sites (marker, heading arrow, rank label).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sites: Vec<SiteMarker>,
    /// Planned paths (polylines).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub paths: Vec<MapPath>,
    /// The rover's current pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rover: Option<MapPose>,
    /// Caption under the figure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caption: Option<String>,
}

/// A ranked site on the DEM map.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SiteMarker {
    /// Rank (1 = best); drawn as the label.
    pub rank: u32,
    /// Position `[x north, y east]`, m.
    pub position: [f64; 2],
    /// Rover heading at the site, degrees clockwise from north; draws an arrow.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_deg: Option<f64>,
}

/// A polyline on the DEM map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapPath {
    /// Legend name (paths with the same label share one legend entry).
    pub label: String,
    /// Vertices `[x north, y east]`, m.
    pub points: Vec<[f64; 2]>,
}

/// A plan pose: position and heading.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MapPose {
    /// Position `[x north, y east]`, m.
    pub position: [f64; 2],
    /// Heading, degrees clockwise from north.
    pub yaw_deg: f64,
}

/// A table whose columns are data.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DataTable {
    /// Columns, in order.
    pub columns: Vec<Column>,
    /// Rows; each has one value per column.
    pub rows: Vec<Vec<TableValue>>,
    /// Caption under the table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caption: Option<String>,
}

/// A column of a [`DataTable`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Column {
    /// Header text.
    pub name: String,
    /// Unit, shown in the header in parentheses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// Decimals for numbers (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decimals: Option<usize>,
}

impl Column {
    /// A column with a name, a unit (empty for none) and a number of decimals.
    pub fn new(name: impl Into<String>, unit: &str, decimals: usize) -> Self {
        Self {
            name: name.into(),
            unit: (!unit.is_empty()).then(|| unit.to_string()),
            decimals: Some(decimals),
        }
    }
}

/// A cell of a [`DataTable`]: a number, a text or nothing (JSON: a number, a string or
/// `null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TableValue {
    /// A number, formatted with the column's decimals; non-finite shows "–".
    Number(f64),
    /// Text, shown as is (escaped).
    Text(String),
    /// No value: "–".
    Empty,
}

impl From<f64> for TableValue {
    fn from(v: f64) -> Self {
        TableValue::Number(v)
    }
}

impl From<&str> for TableValue {
    fn from(v: &str) -> Self {
        TableValue::Text(v.to_string())
    }
}

impl From<Option<f64>> for TableValue {
    fn from(v: Option<f64>) -> Self {
        v.map_or(TableValue::Empty, TableValue::Number)
    }
}

/// Predicted against true attitude.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AttitudeComparison {
    /// One row per site / pose.
    pub rows: Vec<AttitudeRow>,
    /// Caption under the figure and table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caption: Option<String>,
}

/// One predicted pose, with its truth when known.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AttitudeRow {
    /// Label, e.g. "site 1".
    pub label: String,
    /// Predicted pitch, degrees.
    pub predicted_pitch_deg: Option<f64>,
    /// Predicted roll, degrees.
    pub predicted_roll_deg: Option<f64>,
    /// True pitch, degrees (absent without truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_pitch_deg: Option<f64>,
    /// True roll, degrees (absent without truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_roll_deg: Option<f64>,
}

/// Wall time of one pipeline stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    /// Stage name, e.g. "block adjustment".
    pub stage: String,
    /// Seconds.
    pub seconds: Option<f64>,
}

/// One configuration entry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfigEntry {
    /// Key, e.g. "pixel_sigma_px".
    pub key: String,
    /// Value as text.
    pub value: String,
}

impl ConfigEntry {
    /// An entry from a key and anything displayable.
    pub fn new(key: impl Into<String>, value: impl std::fmt::Display) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
        }
    }
}
