//! Scene files: every parameter of a simulated data set, in one TOML document with defaults.
//!
//! Problem: a data set must be reproducible from a short text (seed + parameters), and a bad
//! parameter must be reported by name before any work starts.
//!
//! Method: [`SceneConfig`] and its sections are serde structs with `#[serde(default)]` (every
//! field may be left out and takes the value of [`Default`]) and `deny_unknown_fields` (a
//! misspelt key is an error naming it). [`SceneConfig::from_toml_str`] parses, then
//! [`SceneConfig::validate`] checks ranges and names the dotted field (`terrain.resolution_m`).
//! [`SceneConfig::to_toml_string`] writes the complete scene, so a data set carries the exact
//! scene that made it.
//!
//! Conventions: lengths in metres (`_m`), angles in degrees (`_deg`, this is a user-facing
//! configuration file; everything inside the code is radians), sun azimuth from north towards
//! east (clockwise seen from above, like rover yaw), elevation above the horizon. Densities are
//! cumulative: "number per m² with diameter ≥ D".
//!
//! Failure modes: [`SceneError::Parse`] (with line and column, from the TOML parser, including
//! unknown keys and wrong types) and [`SceneError::InvalidField`] (a value out of range).

use serde::{Deserialize, Serialize};

/// Errors of a scene file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// Not valid TOML, a wrong type or an unknown key, at a line and column; `field` is the
    /// dotted key at that place when it can be told (`sun.elevation_deg`).
    #[error("{source_name}: line {line}, column {column}: {}{message}", field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
    Parse {
        /// File name or other source description.
        source_name: String,
        /// Line (1-based; 0 when unknown).
        line: usize,
        /// Column (1-based; 0 when unknown).
        column: usize,
        /// Dotted key at the error, if any.
        field: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A field has a value out of range.
    #[error("{source_name}: field `{field}`: {what}")]
    InvalidField {
        /// File name or other source description.
        source_name: String,
        /// Dotted path of the field (`terrain.resolution_m`).
        field: String,
        /// What is wrong.
        what: String,
    },
}

/// A complete scene: terrain, sun, traverse, image capture, telemetry errors, renderer and
/// check points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Master seed; every random draw of the data set derives from it.
    pub seed: u64,
    /// Procedural terrain.
    pub terrain: TerrainConfig,
    /// Sun direction.
    pub sun: SunConfig,
    /// Rover traverse.
    pub traverse: TraverseConfig,
    /// Images taken at each station.
    pub capture: CaptureConfig,
    /// Telemetry errors.
    pub telemetry: TelemetryConfig,
    /// Renderer and sensor.
    pub render: RenderConfig,
    /// Check points (markers with known 3D positions).
    pub check_points: CheckPointConfig,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            terrain: TerrainConfig::default(),
            sun: SunConfig::default(),
            traverse: TraverseConfig::default(),
            capture: CaptureConfig::default(),
            telemetry: TelemetryConfig::default(),
            render: RenderConfig::default(),
            check_points: CheckPointConfig::default(),
        }
    }
}

/// Terrain extent, resolution and the surface populations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainConfig {
    /// Side of the square DEM, metres, centred on the world origin.
    pub size_m: f64,
    /// DEM post spacing, metres.
    pub resolution_m: f64,
    /// Fractal roughness.
    pub roughness: RoughnessConfig,
    /// Crater population.
    pub craters: CraterConfig,
    /// Rock population.
    pub rocks: RockConfig,
    /// Albedo (reflectance) texture.
    pub albedo: AlbedoConfig,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        Self {
            size_m: 40.96,
            resolution_m: 0.01,
            roughness: RoughnessConfig::default(),
            craters: CraterConfig::default(),
            rocks: RockConfig::default(),
            albedo: AlbedoConfig::default(),
        }
    }
}

/// Fractal (fBm) roughness of the inter-crater plain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoughnessConfig {
    /// Amplitude of a 1 m-wavelength octave, metres (the RMS height difference at 1 m lag is
    /// about 1.5× this).
    pub amplitude_1m_m: f64,
    /// Hurst exponent H (0 < H < 1); lunar maria measure about 0.7–0.95 at metre scales.
    pub hurst: f64,
    /// Longest wavelength, metres.
    pub max_wavelength_m: f64,
}

impl Default for RoughnessConfig {
    fn default() -> Self {
        Self {
            amplitude_1m_m: 0.012,
            hurst: 0.8,
            max_wavelength_m: 20.0,
        }
    }
}

/// Crater size–frequency distribution and shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CraterConfig {
    /// Cumulative density of craters with diameter ≥ 1 m, per m² (the small-crater equilibrium
    /// of Trask 1966 is about 0.08).
    pub density_ge_1m_per_m2: f64,
    /// Exponent b of the cumulative distribution `N(≥D) ∝ D^−b`.
    pub slope: f64,
    /// Smallest diameter, metres.
    pub min_diameter_m: f64,
    /// Largest diameter, metres.
    pub max_diameter_m: f64,
    /// Depth/diameter of the most degraded craters.
    pub depth_ratio_min: f64,
    /// Depth/diameter of the freshest craters (Pike 1977: about 0.2 for small fresh craters).
    pub depth_ratio_max: f64,
}

impl Default for CraterConfig {
    fn default() -> Self {
        Self {
            density_ge_1m_per_m2: 0.03,
            slope: 2.0,
            min_diameter_m: 0.3,
            max_diameter_m: 10.0,
            depth_ratio_min: 0.1,
            depth_ratio_max: 0.2,
        }
    }
}

/// Rock size–frequency distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RockConfig {
    /// Cumulative density of rocks with diameter ≥ 0.1 m, per m².
    pub density_ge_10cm_per_m2: f64,
    /// Exponent of the cumulative distribution `N(≥D) ∝ D^−slope` (Surveyor counts: about 2.1–2.5).
    pub slope: f64,
    /// Smallest diameter, metres.
    pub min_diameter_m: f64,
    /// Largest diameter, metres.
    pub max_diameter_m: f64,
}

impl Default for RockConfig {
    fn default() -> Self {
        Self {
            density_ge_10cm_per_m2: 0.25,
            slope: 2.3,
            min_diameter_m: 0.04,
            max_diameter_m: 0.8,
        }
    }
}

/// Albedo (normal reflectance) texture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlbedoConfig {
    /// Mean albedo of the regolith (mare soils: about 0.07–0.12).
    pub mean: f64,
    /// Relative amplitude of the metre- to decametre-scale patches.
    pub patch_contrast: f64,
    /// Relative amplitude of each octave of the fine texture (2 mm to 0.5 m).
    pub detail_contrast: f64,
    /// Shortest wavelength of the fine texture, metres.
    pub min_wavelength_m: f64,
    /// Albedo factor of rocks.
    pub rock_factor: f64,
    /// Albedo factor of the ejecta of the freshest craters.
    pub fresh_crater_factor: f64,
}

impl Default for AlbedoConfig {
    fn default() -> Self {
        Self {
            mean: 0.12,
            patch_contrast: 0.12,
            detail_contrast: 0.16,
            min_wavelength_m: 0.002,
            rock_factor: 1.5,
            fresh_crater_factor: 1.3,
        }
    }
}

/// Sun direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SunConfig {
    /// Azimuth from north towards east, degrees.
    pub azimuth_deg: f64,
    /// Elevation above the horizon, degrees (> 0).
    pub elevation_deg: f64,
}

impl Default for SunConfig {
    fn default() -> Self {
        Self {
            azimuth_deg: 135.0,
            elevation_deg: 25.0,
        }
    }
}

/// The rover traverse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TraverseConfig {
    /// Number of stations (≥ 1).
    pub stations: usize,
    /// Distance between stations, metres.
    pub spacing_m: f64,
    /// Standard deviation of the heading change between stations, degrees.
    pub heading_sigma_deg: f64,
    /// Sampling step of the drive between stations (odometry, trajectory), metres.
    pub step_m: f64,
    /// A station whose true pitch or roll exceeds this is re-drawn, degrees.
    pub max_tilt_deg: f64,
    /// Keep every station this far from the DEM edge, metres.
    pub edge_margin_m: f64,
    /// Driving speed (for time stamps), metres per second.
    pub speed_m_per_s: f64,
    /// Time spent at each station (for time stamps), seconds.
    pub dwell_s: f64,
    /// Largest heading change between two drive samples of a turn in place, degrees; 0 turns
    /// at once (one sample at the old heading, the next at the new). A visual-odometry
    /// sequence needs a few degrees here: its tracker cannot follow a 20° jump.
    pub turn_step_deg: f64,
    /// Turning rate in place (for time stamps), degrees per second.
    pub turn_rate_deg_per_s: f64,
}

impl Default for TraverseConfig {
    fn default() -> Self {
        Self {
            stations: 3,
            spacing_m: 4.0,
            heading_sigma_deg: 20.0,
            step_m: 0.1,
            max_tilt_deg: 12.0,
            edge_margin_m: 14.0,
            speed_m_per_s: 0.05,
            dwell_s: 600.0,
            turn_step_deg: 0.0,
            turn_rate_deg_per_s: 1.0,
        }
    }
}

/// Images taken at each station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CaptureConfig {
    /// Mast yaw of each Navcam pair, degrees (positive to the right).
    pub navcam_yaw_deg: Vec<f64>,
    /// Mast pitch of every Navcam pair, degrees (negative looks down).
    pub navcam_pitch_deg: f64,
    /// Mast expand angle, degrees.
    pub mast_expand_deg: f64,
    /// Whether to take the Hazcam pair.
    pub hazcam: bool,
    /// Image sequence for visual odometry: a forward Navcam pair at every n-th drive sample
    /// (`traverse.step_m` apart); 0 for none.
    pub sequence_stride: usize,
    /// Mast pitch of the sequence, degrees (mast yaw 0).
    pub sequence_pitch_deg: f64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            navcam_yaw_deg: vec![-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0],
            navcam_pitch_deg: -30.0,
            mast_expand_deg: 0.0,
            hazcam: true,
            sequence_stride: 0,
            sequence_pitch_deg: -25.0,
        }
    }
}

/// Telemetry errors (standard deviations of zero-mean Gaussian noise unless stated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Mast joint angles, degrees (seed 002: 0.3°).
    pub joint_sigma_deg: f64,
    /// IMU pitch and roll, degrees.
    pub imu_tilt_sigma_deg: f64,
    /// Heading (sun sensor / gyro), degrees (seed 002: 1.0° at 3σ).
    pub heading_sigma_deg: f64,
    /// Mean wheel slip ratio s (odometer distance = true distance / (1 − s)).
    pub slip_mean: f64,
    /// Standard deviation of the slip ratio between drive segments.
    pub slip_sigma: f64,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            joint_sigma_deg: 0.3,
            imu_tilt_sigma_deg: 0.1,
            heading_sigma_deg: 0.33,
            slip_mean: 0.05,
            slip_sigma: 0.03,
        }
    }
}

/// Renderer and sensor model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Supersampling: n × n rays per pixel (box filter).
    pub samples_per_axis: u32,
    /// PNG bit depth, 8 or 16.
    pub bit_depth: u8,
    /// Image value (0–1 of full scale) of flat ground of mean albedo in full sun seen at 60°
    /// emission (the reference of `roverloc_sim::render`).
    pub exposure_target: f64,
    /// Diffuse fill light (terrain-scattered light) as a fraction of the direct sun on flat ground.
    pub ambient: f64,
    /// Gaussian blur (optics PSF), standard deviation in pixels; 0 for none.
    pub blur_sigma_px: f64,
    /// Whether to add sensor noise (shot and read noise).
    pub noise: bool,
    /// Full-well capacity, electrons (sets the shot noise).
    pub full_well_e: f64,
    /// Read noise, electrons RMS.
    pub read_noise_e: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            samples_per_axis: 1,
            bit_depth: 8,
            exposure_target: 0.35,
            ambient: 0.02,
            blur_sigma_px: 0.0,
            noise: true,
            full_well_e: 20_000.0,
            read_noise_e: 12.0,
        }
    }
}

/// Check points: small bright spheres at known 3D positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckPointConfig {
    /// Check points in the Navcam panorama of each station (2–10 m away).
    pub navcam_per_station: usize,
    /// Check points in front of the rover for the Hazcam (0.9–2.5 m away).
    pub hazcam_per_station: usize,
    /// Marker sphere radius, metres.
    pub radius_m: f64,
    /// Whether the markers are rendered into the images.
    pub render_markers: bool,
}

impl Default for CheckPointConfig {
    fn default() -> Self {
        Self {
            navcam_per_station: 10,
            hazcam_per_station: 4,
            radius_m: 0.03,
            render_markers: true,
        }
    }
}

/// Largest DEM side in posts (memory: posts² × about 5.5 bytes).
pub const MAX_DEM_POSTS: usize = 8193;

impl SceneConfig {
    /// Parses and validates a scene file; `source_name` (usually the path) starts every error.
    ///
    /// # Errors
    /// [`SceneError::Parse`] or [`SceneError::InvalidField`].
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, SceneError> {
        let scene: SceneConfig =
            toml::from_str(text).map_err(|e| parse_error(text, source_name, &e))?;
        scene.validate(source_name)?;
        Ok(scene)
    }

    /// The complete scene as TOML (every field, defaults included).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Number of DEM posts along each side.
    pub fn dem_posts(&self) -> usize {
        (self.terrain.size_m / self.terrain.resolution_m).round() as usize + 1
    }

    /// Checks every range; the error names the first bad field.
    ///
    /// # Errors
    /// [`SceneError::InvalidField`].
    pub fn validate(&self, source_name: &str) -> Result<(), SceneError> {
        let bad = |field: &str, what: String| SceneError::InvalidField {
            source_name: source_name.into(),
            field: field.into(),
            what,
        };
        // (field, value, low, high, inclusive low)
        let t = &self.terrain;
        let ranges: [(&str, f64, f64, f64, bool); 35] = [
            ("terrain.size_m", t.size_m, 0.0, 1000.0, false),
            ("terrain.resolution_m", t.resolution_m, 0.0, 1.0, false),
            (
                "terrain.roughness.amplitude_1m_m",
                t.roughness.amplitude_1m_m,
                0.0,
                1.0,
                true,
            ),
            (
                "terrain.roughness.hurst",
                t.roughness.hurst,
                0.0,
                1.0,
                false,
            ),
            (
                "terrain.roughness.max_wavelength_m",
                t.roughness.max_wavelength_m,
                0.0,
                1e4,
                false,
            ),
            (
                "terrain.craters.density_ge_1m_per_m2",
                t.craters.density_ge_1m_per_m2,
                0.0,
                10.0,
                true,
            ),
            ("terrain.craters.slope", t.craters.slope, 0.0, 5.0, false),
            (
                "terrain.craters.min_diameter_m",
                t.craters.min_diameter_m,
                0.0,
                1e3,
                false,
            ),
            (
                "terrain.craters.max_diameter_m",
                t.craters.max_diameter_m,
                0.0,
                1e3,
                false,
            ),
            (
                "terrain.craters.depth_ratio_min",
                t.craters.depth_ratio_min,
                0.0,
                0.5,
                true,
            ),
            (
                "terrain.craters.depth_ratio_max",
                t.craters.depth_ratio_max,
                0.0,
                0.5,
                true,
            ),
            (
                "terrain.rocks.density_ge_10cm_per_m2",
                t.rocks.density_ge_10cm_per_m2,
                0.0,
                100.0,
                true,
            ),
            ("terrain.rocks.slope", t.rocks.slope, 0.0, 6.0, false),
            (
                "terrain.rocks.min_diameter_m",
                t.rocks.min_diameter_m,
                0.0,
                10.0,
                false,
            ),
            (
                "terrain.rocks.max_diameter_m",
                t.rocks.max_diameter_m,
                0.0,
                10.0,
                false,
            ),
            ("terrain.albedo.mean", t.albedo.mean, 0.0, 0.3, false),
            (
                "terrain.albedo.patch_contrast",
                t.albedo.patch_contrast,
                0.0,
                0.5,
                true,
            ),
            (
                "terrain.albedo.detail_contrast",
                t.albedo.detail_contrast,
                0.0,
                0.5,
                true,
            ),
            (
                "terrain.albedo.min_wavelength_m",
                t.albedo.min_wavelength_m,
                0.0,
                1.0,
                false,
            ),
            (
                "terrain.albedo.rock_factor",
                t.albedo.rock_factor,
                0.0,
                2.0,
                false,
            ),
            (
                "terrain.albedo.fresh_crater_factor",
                t.albedo.fresh_crater_factor,
                0.0,
                2.0,
                false,
            ),
            ("sun.azimuth_deg", self.sun.azimuth_deg, -360.0, 360.0, true),
            (
                "sun.elevation_deg",
                self.sun.elevation_deg,
                0.0,
                90.0,
                false,
            ),
            (
                "traverse.spacing_m",
                self.traverse.spacing_m,
                0.0,
                100.0,
                false,
            ),
            (
                "traverse.heading_sigma_deg",
                self.traverse.heading_sigma_deg,
                0.0,
                180.0,
                true,
            ),
            ("traverse.step_m", self.traverse.step_m, 0.0, 10.0, false),
            (
                "traverse.turn_step_deg",
                self.traverse.turn_step_deg,
                0.0,
                180.0,
                true,
            ),
            (
                "traverse.turn_rate_deg_per_s",
                self.traverse.turn_rate_deg_per_s,
                0.0,
                360.0,
                false,
            ),
            (
                "traverse.max_tilt_deg",
                self.traverse.max_tilt_deg,
                0.0,
                45.0,
                false,
            ),
            (
                "traverse.edge_margin_m",
                self.traverse.edge_margin_m,
                0.0,
                500.0,
                true,
            ),
            (
                "traverse.speed_m_per_s",
                self.traverse.speed_m_per_s,
                0.0,
                10.0,
                false,
            ),
            (
                "render.exposure_target",
                self.render.exposure_target,
                0.0,
                1.0,
                false,
            ),
            ("render.ambient", self.render.ambient, 0.0, 1.0, true),
            (
                "render.blur_sigma_px",
                self.render.blur_sigma_px,
                0.0,
                10.0,
                true,
            ),
            (
                "check_points.radius_m",
                self.check_points.radius_m,
                0.0,
                1.0,
                false,
            ),
        ];
        for (field, v, lo, hi, incl) in ranges {
            let ok = v.is_finite() && (if incl { v >= lo } else { v > lo }) && v <= hi;
            if !ok {
                let open = if incl { '[' } else { '(' };
                return Err(bad(field, format!("{v} is outside {open}{lo}, {hi}]")));
            }
        }
        let tel = &self.telemetry;
        for (field, v) in [
            ("telemetry.joint_sigma_deg", tel.joint_sigma_deg),
            ("telemetry.imu_tilt_sigma_deg", tel.imu_tilt_sigma_deg),
            ("telemetry.heading_sigma_deg", tel.heading_sigma_deg),
            ("telemetry.slip_sigma", tel.slip_sigma),
            ("traverse.dwell_s", self.traverse.dwell_s),
            ("render.full_well_e", self.render.full_well_e),
            ("render.read_noise_e", self.render.read_noise_e),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("{v} must be a finite number ≥ 0")));
            }
        }
        if !(tel.slip_mean.is_finite() && (0.0..0.9).contains(&tel.slip_mean)) {
            return Err(bad(
                "telemetry.slip_mean",
                format!("{} is outside [0, 0.9)", tel.slip_mean),
            ));
        }
        if self.render.noise && self.render.full_well_e < 1.0 {
            return Err(bad(
                "render.full_well_e",
                "must be ≥ 1 electron when noise is on".into(),
            ));
        }
        if t.craters.min_diameter_m > t.craters.max_diameter_m {
            return Err(bad(
                "terrain.craters.min_diameter_m",
                "larger than max_diameter_m".into(),
            ));
        }
        if t.craters.depth_ratio_min > t.craters.depth_ratio_max {
            return Err(bad(
                "terrain.craters.depth_ratio_min",
                "larger than depth_ratio_max".into(),
            ));
        }
        if t.rocks.min_diameter_m > t.rocks.max_diameter_m {
            return Err(bad(
                "terrain.rocks.min_diameter_m",
                "larger than max_diameter_m".into(),
            ));
        }
        let posts = self.dem_posts();
        if !(3..=MAX_DEM_POSTS).contains(&posts) {
            return Err(bad(
                "terrain.resolution_m",
                format!(
                    "size_m / resolution_m gives {posts} posts per side; allowed 3 to {MAX_DEM_POSTS}"
                ),
            ));
        }
        if self.traverse.stations == 0 || self.traverse.stations > 1000 {
            return Err(bad(
                "traverse.stations",
                format!("{} is outside [1, 1000]", self.traverse.stations),
            ));
        }
        let path_extent =
            self.traverse.spacing_m * (self.traverse.stations.saturating_sub(1)) as f64;
        if 2.0 * self.traverse.edge_margin_m >= t.size_m {
            return Err(bad(
                "traverse.edge_margin_m",
                format!(
                    "2 × {} leaves no room on a {} m DEM",
                    self.traverse.edge_margin_m, t.size_m
                ),
            ));
        }
        if path_extent > 0.0 && t.size_m - 2.0 * self.traverse.edge_margin_m < 0.25 * path_extent {
            return Err(bad(
                "traverse.spacing_m",
                "the traverse cannot fit inside the DEM minus its edge margin".into(),
            ));
        }
        let c = &self.capture;
        if c.navcam_yaw_deg.len() > 64 {
            return Err(bad(
                "capture.navcam_yaw_deg",
                "at most 64 Navcam pairs per station".into(),
            ));
        }
        if let Some(i) = c
            .navcam_yaw_deg
            .iter()
            .position(|y| !(y.is_finite() && y.abs() <= 360.0))
        {
            return Err(bad(
                "capture.navcam_yaw_deg",
                format!(
                    "entry {i} ({}) is not an angle in [−360, 360]",
                    c.navcam_yaw_deg[i]
                ),
            ));
        }
        for (field, v) in [
            ("capture.navcam_pitch_deg", c.navcam_pitch_deg),
            ("capture.mast_expand_deg", c.mast_expand_deg),
            ("capture.sequence_pitch_deg", c.sequence_pitch_deg),
        ] {
            if !(v.is_finite() && v.abs() <= 90.0) {
                return Err(bad(field, format!("{v} is outside [−90, 90]")));
            }
        }
        if c.sequence_stride > 100_000 {
            return Err(bad(
                "capture.sequence_stride",
                format!("{} is above 100000", c.sequence_stride),
            ));
        }
        if !(1..=8).contains(&self.render.samples_per_axis) {
            return Err(bad(
                "render.samples_per_axis",
                format!("{} is outside [1, 8]", self.render.samples_per_axis),
            ));
        }
        if !matches!(self.render.bit_depth, 8 | 16) {
            return Err(bad(
                "render.bit_depth",
                format!("{} is not 8 or 16", self.render.bit_depth),
            ));
        }
        let cp = &self.check_points;
        if cp.navcam_per_station > 1000 || cp.hazcam_per_station > 1000 {
            return Err(bad(
                "check_points.navcam_per_station",
                "at most 1000 check points per station".into(),
            ));
        }
        Ok(())
    }
}

/// A parse error with its line, column and (when the span points at a `key = value` line)
/// the dotted field name: the innermost `[table]` header above plus the key.
fn parse_error(text: &str, source_name: &str, e: &toml::de::Error) -> SceneError {
    let message = e.message().trim().replace('\n', " ");
    let (mut line, mut column, mut field) = (0, 0, None);
    if let Some(span) = e.span() {
        let start = span.start.min(text.len());
        let before = &text[..start];
        line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |k| k + 1);
        column = before[line_start..].chars().count() + 1;
        let line_text = text[line_start..].lines().next().unwrap_or("");
        let table = before[..line_start]
            .lines()
            .rev()
            .map(str::trim)
            .find(|l| l.starts_with('['))
            .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
        if let Some((key, _)) = line_text.split_once('=') {
            let key = key.trim().trim_matches('"');
            if !key.is_empty() && !key.starts_with('#') {
                field = Some(match table {
                    Some(t) if !t.is_empty() => format!("{t}.{key}"),
                    _ => key.to_string(),
                });
            }
        }
    }
    SceneError::Parse {
        source_name: source_name.into(),
        line,
        column,
        field,
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_and_validates() {
        let s = SceneConfig::default();
        s.validate("default").unwrap();
        let text = s.to_toml_string();
        let back = SceneConfig::from_toml_str(&text, "scene.toml").unwrap();
        assert_eq!(back, s);
        assert_eq!(s.dem_posts(), 4097);
        // An empty file is the default scene.
        assert_eq!(SceneConfig::from_toml_str("", "empty.toml").unwrap(), s);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let e =
            SceneConfig::from_toml_str("[terrain]\nresolution_m = -0.01\n", "my.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "my.toml: field `terrain.resolution_m`: -0.01 is outside (0, 1]"
        );
        let e = SceneConfig::from_toml_str("[terrain.craters]\nslop = 2\n", "my.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("my.toml:") && msg.contains("slop") && msg.contains("line 2"),
            "{msg}"
        );
        let e =
            SceneConfig::from_toml_str("[sun]\nelevation_deg = \"high\"\n", "s.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("elevation_deg") && msg.contains("line 2"),
            "{msg}"
        );
        let e = SceneConfig::from_toml_str("[render]\nbit_depth = 12\n", "s.toml").unwrap_err();
        assert!(e.to_string().contains("`render.bit_depth`"), "{e}");
        let e =
            SceneConfig::from_toml_str("[terrain]\nresolution_m = 0.001\n", "s.toml").unwrap_err();
        assert!(
            e.to_string().contains("`terrain.resolution_m`") && e.to_string().contains("posts"),
            "{e}"
        );
        let e = SceneConfig::from_toml_str("[capture]\nnavcam_yaw_deg = [0, nan]\n", "s.toml")
            .unwrap_err();
        assert!(
            e.to_string().contains("`capture.navcam_yaw_deg`: entry 1"),
            "{e}"
        );
    }
}
