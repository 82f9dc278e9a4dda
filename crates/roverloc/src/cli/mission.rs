//! `mission.toml`: what `roverloc run` does on one drive's data (format: `docs/FORMATS.md`,
//! "Mission file"; example: `docs/examples/mission.toml`).
//!
//! ```toml
//! format_version = 1
//! dataset = "drive-42"          # data-set folder (dataset.toml), relative to this file
//! out = "runs/drive-42"         # output folder, relative to this file
//!
//! [pipeline]                    # the flags of `roverloc adjust` / `localize`
//! joint_sigma_deg = 0.3
//! pixel_sigma_px = 0.2
//! max_features = 2000
//! ties_per_link = 100
//! no_telemetry_guidance = false
//!
//! [localize]
//! anchor = "telemetry"          # first station's pose: "telemetry" or "truth"
//!
//! [terrain]                     # DEM + σ, orthoimage per station
//! enabled = true
//! method = "kriging"            # "kriging", "weighted-mean" or "median"
//! cell_m = 0.02
//! half_size_m = 10.0
//! hazcam = false                # also match the Hazcam pair
//! ply = false                   # also write points.ply (large: ~40 MB per station)
//!
//! [predict]                     # site search on the last station's DEM
//! enabled = true
//! limits = "limits.toml"        # optional, relative to this file (default: seed 002's)
//! model = "four-wheel"          # or "rocker-bogie"
//! top_k = 5
//! verify_rocker_bogie = true
//!
//! [report]
//! enabled = true
//! title = "Drive 42"            # optional
//! ```
//!
//! Every key is checked: an unknown or mistyped key is an error naming the file, line, column
//! and key (serde `deny_unknown_fields`, spans from the `toml` parser); values are checked
//! (positive precisions, at least one feature, a positive cell size).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::predict::ModelArg;
use super::station::PipelineArgs;
use super::terrain::MethodArg;

/// Errors reading a mission file; each names the file (and line, column, key or field).
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML, a wrong type, a missing or unknown key.
    #[error("{}: line {line}, column {column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line (1-based; 0 when unknown).
        line: usize,
        /// Column (1-based; 0 when unknown).
        column: usize,
        /// The parser's message (names the key).
        message: String,
    },
    /// A value is invalid.
    #[error("{}: field `{field}`: {what}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// Dotted field.
        field: String,
        /// What is wrong.
        what: String,
    },
}

/// Where the first station of the traverse is anchored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// Its telemetered `T_world_rover` (mission data).
    #[default]
    Telemetry,
    /// Its true pose (simulated data sets with truth; the demo).
    Truth,
}

/// `[localize]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizeSection {
    /// Pose of the first localized station.
    pub anchor: Anchor,
}

/// `[terrain]`: the per-station DEM, σ and orthoimage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainSection {
    /// Run the stage.
    pub enabled: bool,
    /// Gridding method.
    pub method: MethodArg,
    /// DEM cell, metres.
    pub cell_m: f64,
    /// Half-width of the DEM square around the rover, metres.
    pub half_size_m: f64,
    /// Match the Hazcam pair too.
    pub hazcam: bool,
    /// Also write `points.ply`.
    pub ply: bool,
}

impl Default for TerrainSection {
    fn default() -> Self {
        Self {
            enabled: true,
            method: MethodArg::Kriging,
            cell_m: 0.02,
            half_size_m: 10.0,
            hazcam: false,
            ply: false,
        }
    }
}

/// `[predict]`: the sleep-site search on the last station's DEM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictSection {
    /// Run the stage.
    pub enabled: bool,
    /// Limits file (TOML of `roverloc predict --limits`), resolved against the mission file;
    /// `None`: seed 002's limits.
    pub limits: Option<PathBuf>,
    /// Model of the full search.
    pub model: ModelArg,
    /// Ranked sites.
    pub top_k: usize,
    /// Re-check the ranked sites with the rocker-bogie model.
    pub verify_rocker_bogie: bool,
}

impl Default for PredictSection {
    fn default() -> Self {
        Self {
            enabled: true,
            limits: None,
            model: ModelArg::FourWheel,
            top_k: 5,
            verify_rocker_bogie: true,
        }
    }
}

/// `[report]`: `report.html`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReportSection {
    /// Write the report.
    pub enabled: bool,
    /// Title (default: the data set's name).
    pub title: Option<String>,
}

impl Default for ReportSection {
    fn default() -> Self {
        Self {
            enabled: true,
            title: None,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MissionFile {
    #[serde(default = "one")]
    format_version: u32,
    dataset: String,
    #[serde(default)]
    out: Option<String>,
    #[serde(default)]
    pipeline: PipelineArgs,
    #[serde(default)]
    localize: LocalizeSection,
    #[serde(default)]
    terrain: TerrainSection,
    #[serde(default)]
    predict: PredictSection,
    #[serde(default)]
    report: ReportSection,
}

fn one() -> u32 {
    1
}

/// A checked mission.
#[derive(Debug, Clone)]
pub struct Mission {
    /// The mission file (for messages).
    pub file: Option<PathBuf>,
    /// The data-set folder.
    pub dataset: PathBuf,
    /// The output folder.
    pub out: PathBuf,
    /// Station-pipeline options.
    pub pipeline: PipelineArgs,
    /// Localization options.
    pub localize: LocalizeSection,
    /// `[terrain]`.
    pub terrain: TerrainSection,
    /// `[predict]` (the limits path resolved).
    pub predict: PredictSection,
    /// `[report]`.
    pub report: ReportSection,
}

/// The mission-file version read here.
pub const MISSION_VERSION: u32 = 1;

/// 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..text.floor_char_boundary(offset.min(text.len()))];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Checks the pipeline options, naming the field.
pub fn check_pipeline(p: &PipelineArgs) -> Result<(), (&'static str, String)> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(p.joint_sigma_deg) {
        return Err((
            "pipeline.joint_sigma_deg",
            format!("must be positive (got {})", p.joint_sigma_deg),
        ));
    }
    if !positive(p.pixel_sigma_px) {
        return Err((
            "pipeline.pixel_sigma_px",
            format!("must be positive (got {})", p.pixel_sigma_px),
        ));
    }
    if p.max_features == 0 {
        return Err(("pipeline.max_features", "must be at least 1".into()));
    }
    if p.ties_per_link == 0 {
        return Err(("pipeline.ties_per_link", "must be at least 1".into()));
    }
    Ok(())
}

impl Mission {
    /// Reads and checks a mission file; paths in it are relative to its folder; `out`
    /// (from the command line) replaces the file's `out`.
    ///
    /// # Errors
    /// [`MissionError`] naming the file, line and key.
    pub fn read(path: &Path, out: Option<&Path>) -> Result<Self, MissionError> {
        let text = std::fs::read_to_string(path).map_err(|source| MissionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path, out)
    }

    /// Parses mission-file text; `path` is the file (for messages and relative paths).
    ///
    /// # Errors
    /// As [`Self::read`].
    pub fn from_toml_str(
        text: &str,
        path: &Path,
        out: Option<&Path>,
    ) -> Result<Self, MissionError> {
        let f: MissionFile = toml::from_str(text).map_err(|e: toml::de::Error| {
            let (line, column) = e
                .span()
                .map(|s| line_column(text, s.start))
                .unwrap_or((0, 0));
            MissionError::Parse {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim_end().replace('\n', " "),
            }
        })?;
        let bad = |field: &str, what: String| MissionError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            what,
        };
        if f.format_version != MISSION_VERSION {
            return Err(bad(
                "format_version",
                format!(
                    "version {} is not supported (this reader knows {MISSION_VERSION})",
                    f.format_version
                ),
            ));
        }
        if f.dataset.trim().is_empty() {
            return Err(bad("dataset", "empty path".into()));
        }
        check_pipeline(&f.pipeline).map_err(|(field, what)| bad(field, what))?;
        let t = &f.terrain;
        if !(t.cell_m.is_finite() && t.cell_m > 0.0 && t.cell_m <= 1.0) {
            return Err(bad(
                "terrain.cell_m",
                format!("must be in (0, 1] m (got {})", t.cell_m),
            ));
        }
        if !(t.half_size_m.is_finite()
            && t.half_size_m >= 10.0 * t.cell_m
            && t.half_size_m <= 100.0)
        {
            return Err(bad(
                "terrain.half_size_m",
                format!("must be in [10·cell_m, 100] m (got {})", t.half_size_m),
            ));
        }
        if f.predict.top_k == 0 {
            return Err(bad("predict.top_k", "must be at least 1".into()));
        }
        let base = path.parent().unwrap_or(Path::new(""));
        let out = match (out, &f.out) {
            (Some(o), _) => o.to_path_buf(),
            (None, Some(o)) if !o.trim().is_empty() => base.join(o),
            (None, _) => {
                return Err(bad(
                    "out",
                    "no output folder (set `out` or pass --out)".into(),
                ));
            }
        };
        Ok(Self {
            file: Some(path.to_path_buf()),
            dataset: base.join(&f.dataset),
            out,
            pipeline: f.pipeline,
            localize: f.localize,
            terrain: f.terrain,
            predict: PredictSection {
                limits: f.predict.limits.map(|l| base.join(l)),
                ..f.predict
            },
            report: f.report,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../../../docs/examples/mission.toml");

    fn parse(text: &str) -> Result<Mission, MissionError> {
        Mission::from_toml_str(text, Path::new("m/mission.toml"), None)
    }

    #[test]
    fn the_documented_example_parses_with_relative_paths() {
        let m = parse(EXAMPLE).unwrap();
        assert_eq!(m.dataset, Path::new("m/drive-42"));
        assert_eq!(m.out, Path::new("m/runs/drive-42"));
        assert_eq!(m.pipeline.joint_sigma_deg, 0.3);
        assert_eq!(m.localize.anchor, Anchor::Telemetry);
        let m = Mission::from_toml_str(
            "dataset = \"/abs/d\"\n",
            Path::new("mission.toml"),
            Some(Path::new("o")),
        )
        .unwrap();
        assert_eq!(m.dataset, Path::new("/abs/d"));
        assert_eq!(m.out, Path::new("o"));
        // Defaults are the command-line defaults.
        assert_eq!(m.pipeline, PipelineArgs::default());
    }

    #[test]
    fn errors_name_file_line_and_key() {
        let e = parse("dataset = \"d\"\nout = \"o\"\n[pipeline]\njoint_sigma = 0.3\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("m/mission.toml: line 4, column 1:") && e.contains("`joint_sigma`"),
            "{e}"
        );
        let e = parse("dataset = \"d\"\nout = \"o\"\nstations = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("`stations`"), "{e}");
        let e = parse("out = \"o\"\n").unwrap_err().to_string();
        assert!(e.contains("missing field `dataset`"), "{e}");
        let e = parse("dataset = \"d\"\n").unwrap_err().to_string();
        assert!(e.contains("field `out`"), "{e}");
        let e = parse("dataset = \"d\"\nout = \"o\"\n[pipeline]\npixel_sigma_px = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("field `pipeline.pixel_sigma_px`"), "{e}");
        let e = parse("dataset = \"d\"\nout = \"o\"\n[localize]\nanchor = \"gps\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 4") && e.contains("gps"), "{e}");
        let e = parse("format_version = 2\ndataset = \"d\"\nout = \"o\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("field `format_version`"), "{e}");
        let e = parse("dataset = \"d\"\nout = \"o\"\n[pipeline]\nmax_features = \"many\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 4"), "{e}");
        let e = Mission::read(Path::new("/nonexistent/mission.toml"), None)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/mission.toml"), "{e}");
    }

    #[test]
    fn stage_sections_are_typed_and_checked() {
        let m = parse("dataset = \"d\"\nout = \"o\"\n[terrain]\ncell_m = 0.05\n[predict]\nlimits = \"l.toml\"\n[report]\n")
            .unwrap();
        assert_eq!(m.terrain.cell_m, 0.05);
        assert_eq!(m.terrain.method, MethodArg::Kriging);
        assert_eq!(m.predict.limits.as_deref(), Some(Path::new("m/l.toml")));
        assert_eq!(m.report, ReportSection::default());
        let e = parse("dataset = \"d\"\nout = \"o\"\n[terrain]\nresolution_m = 0.02\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("resolution_m") && e.contains("line 4"), "{e}");
        let e = parse("dataset = \"d\"\nout = \"o\"\n[terrain]\ncell_m = -1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("terrain.cell_m"), "{e}");
    }
}
