//! A data set as a whole: `dataset.toml` (the manifest), the rig, the station folders and the
//! optional truth; and [`load_station_dir`], which opens one station folder on its own (the
//! rig and truth found in the data set around it, or given).
//!
//! Layout (`crates/roverloc-sim/FORMAT.md`, `docs/FORMATS.md`): `DIR/dataset.toml`,
//! `DIR/rig.toml`, `DIR/stations/NNN/station.toml` + images, `DIR/truth/stations.toml`.
//! A station folder outside a data set needs a `rig.toml` beside its `station.toml` (or an
//! explicit rig); it then has no truth.

use std::path::{Path, PathBuf};

use roverloc_geom::rover::RoverModel;
use serde::Deserialize;

use crate::KittiSequence;
use crate::error::{DataError, parse_toml, read_text};
use crate::station::Station;
use crate::truth::{StationTruth, read_truth};

/// The manifest `dataset.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Manifest {
    /// Format name (`"roverloc-sim-dataset"`; any name is accepted for real data).
    pub format: String,
    /// Format version (1).
    pub format_version: u32,
    /// Scene seed of a simulated data set.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Rig file, relative to the data set.
    pub rig: String,
    /// Station folders in driving order, relative to the data set.
    pub stations: Vec<String>,
    /// Truth folder, relative to the data set (absent for mission data).
    #[serde(default)]
    pub truth: Option<String>,
    /// Image bit depth (8 or 16).
    #[serde(default)]
    pub image_bit_depth: Option<u8>,
    /// The visual-odometry image sequence (KITTI layout), relative to the data set.
    #[serde(default)]
    pub sequence: Option<String>,
    /// The telemetered trajectory (TUM: dead reckoning with the IMU's attitude), relative to
    /// the data set.
    #[serde(default)]
    pub odometry: Option<String>,
    /// The simulator's scene file, relative to the data set.
    #[serde(default)]
    pub scene: Option<String>,
}

/// An opened data set.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The data-set folder.
    pub root: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// The rig.
    pub rig: RoverModel,
    /// Truth per station (empty when the data set has none).
    pub truth: Vec<StationTruth>,
}

/// Reads `root/dataset.toml` (its path and the manifest), checking the format version.
///
/// # Errors
/// [`DataError`] naming the file and field.
fn read_manifest(root: &Path) -> Result<(PathBuf, Manifest), DataError> {
    let mpath = root.join("dataset.toml");
    let manifest: Manifest = parse_toml(&read_text(&mpath)?, &mpath)?;
    if manifest.format_version != 1 {
        return Err(DataError::field(
            &mpath,
            "format_version",
            format!("version {} is not supported", manifest.format_version),
        ));
    }
    Ok((mpath, manifest))
}

/// Reads a rig file.
///
/// # Errors
/// [`DataError::Io`] or [`DataError::Rig`] naming the field.
pub fn read_rig(path: &Path) -> Result<RoverModel, DataError> {
    let text = read_text(path)?;
    RoverModel::from_toml_str(&text, &path.display().to_string()).map_err(|e| DataError::Rig {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

impl Dataset {
    /// Opens `root/dataset.toml`, the rig and (when present) the truth.
    ///
    /// # Errors
    /// [`DataError`] naming the file and field.
    pub fn open(root: &Path) -> Result<Self, DataError> {
        let (mpath, manifest) = read_manifest(root)?;
        if manifest.stations.is_empty() {
            return Err(DataError::field(&mpath, "stations", "no station folders"));
        }
        let rig = read_rig(&root.join(&manifest.rig))?;
        let truth = match &manifest.truth {
            Some(t) => {
                let p = root.join(t).join("stations.toml");
                if p.is_file() {
                    read_truth(&p)?
                } else {
                    Vec::new()
                }
            }
            None => Vec::new(),
        };
        Ok(Self {
            root: root.to_path_buf(),
            manifest,
            rig,
            truth,
        })
    }

    /// Station folders in driving order.
    pub fn station_dirs(&self) -> Vec<PathBuf> {
        self.manifest
            .stations
            .iter()
            .map(|s| self.root.join(s))
            .collect()
    }

    /// Reads station `k` of the manifest, checked against the rig.
    ///
    /// # Errors
    /// [`DataError`]; also when `k` is out of range.
    pub fn station(&self, k: usize) -> Result<Station, DataError> {
        let dir = self.station_dirs().get(k).cloned().ok_or_else(|| {
            DataError::field(
                &self.root.join("dataset.toml"),
                "stations",
                format!("no station {k} ({} listed)", self.manifest.stations.len()),
            )
        })?;
        let s = Station::read(&dir)?;
        s.check_against_rig(&self.rig)?;
        Ok(s)
    }

    /// Truth of station number `index`, if any.
    pub fn truth_of(&self, index: usize) -> Option<&StationTruth> {
        self.truth.iter().find(|t| t.index == index)
    }
}

/// The visual-odometry image sequence of a simulated data set and its truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSequence {
    /// The frames and rectified rig (`sequence/` is in KITTI's odometry layout).
    pub sequence: KittiSequence,
    /// `truth/sequence_poses.txt` (KITTI rows of `T_navcam_l(0)_navcam_l(k)`), when present.
    pub truth_poses: Option<PathBuf>,
    /// The rig file.
    pub rig: PathBuf,
    /// The telemetered trajectory (`odometry.tum`), when the manifest names one.
    pub odometry: Option<PathBuf>,
    /// The scene file (its `capture` has the mast joints of the sequence), when named.
    pub scene: Option<PathBuf>,
}

impl SimSequence {
    /// Opens the sequence of the data set at `root` (its manifest's `sequence` folder).
    ///
    /// # Errors
    /// [`DataError`] naming `dataset.toml` when it has no `sequence` (the data set was
    /// simulated without one), or the sequence's file and line.
    pub fn open(root: &Path) -> Result<Self, DataError> {
        let (mpath, manifest) = read_manifest(root)?;
        let Some(seq) = &manifest.sequence else {
            return Err(DataError::field(
                &mpath,
                "sequence",
                "this data set has no image sequence (simulate one with `roverloc sim --sequence-stride N`)",
            ));
        };
        let sequence = KittiSequence::open(&root.join(seq))?;
        let truth_poses = manifest
            .truth
            .as_ref()
            .map(|t| root.join(t).join("sequence_poses.txt"))
            .filter(|p| p.is_file());
        Ok(Self {
            sequence,
            truth_poses,
            rig: root.join(&manifest.rig),
            odometry: manifest.odometry.as_ref().map(|p| root.join(p)),
            scene: manifest.scene.as_ref().map(|p| root.join(p)),
        })
    }
}

/// The data-set folder a station folder belongs to: the nearest ancestor with a
/// `dataset.toml`.
pub fn find_dataset_root(station_dir: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(station_dir).ok()?;
    abs.ancestors()
        .skip(1)
        .find(|p| p.join("dataset.toml").is_file())
        .map(Path::to_path_buf)
}

/// One station folder with what it needs: its rig and (in a simulated data set) its truth.
#[derive(Debug, Clone)]
pub struct StationInput {
    /// The station.
    pub station: Station,
    /// The rig.
    pub rig: RoverModel,
    /// The station's truth, when the data set has it.
    pub truth: Option<StationTruth>,
}

/// Opens a station folder: `station.toml`, the rig (`rig` if given, else `rig.toml` beside
/// the station file, else the data set's), the truth of the data set around it if any; checks
/// the joint names against the rig and that every image exists.
///
/// # Errors
/// [`DataError`] naming the file and field; a station with no rig to be found names the
/// places looked in.
pub fn load_station_dir(dir: &Path, rig: Option<&Path>) -> Result<StationInput, DataError> {
    let station = Station::read(dir)?;
    let root = find_dataset_root(dir);
    let dataset = root.as_deref().map(Dataset::open).transpose()?;
    let rig = match (rig, &dataset) {
        (Some(p), _) => read_rig(p)?,
        (None, _) if dir.join("rig.toml").is_file() => read_rig(&dir.join("rig.toml"))?,
        (None, Some(d)) => d.rig.clone(),
        (None, None) => {
            return Err(DataError::field(
                &station.file,
                "rig",
                format!(
                    "no rig: {} is not inside a data set and has no rig.toml (pass one)",
                    dir.display()
                ),
            ));
        }
    };
    station.check_against_rig(&rig)?;
    station.check_images()?;
    let truth = dataset.and_then(|d| d.truth_of(station.index).cloned());
    Ok(StationInput {
        station,
        rig,
        truth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::station::tests::STATION;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("roverloc-data-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write_dataset(root: &Path) {
        std::fs::write(
            root.join("dataset.toml"),
            "format = \"roverloc-sim-dataset\"\nformat_version = 1\nseed = 4\nrig = \"rig.toml\"\n\
             stations = [\"stations/003\"]\ntruth = \"truth\"\n",
        )
        .unwrap();
        std::fs::write(
            root.join("rig.toml"),
            RoverModel::yutu2_like().to_toml_string(),
        )
        .unwrap();
        let st = root.join("stations/003");
        std::fs::create_dir_all(&st).unwrap();
        std::fs::write(st.join("station.toml"), STATION).unwrap();
        for f in [
            "navcam_l_00.png",
            "navcam_r_00.png",
            "navcam_l_01.png",
            "navcam_r_01.png",
            "hazcam_l.png",
            "hazcam_r.png",
        ] {
            std::fs::write(st.join(f), b"").unwrap();
        }
    }

    #[test]
    fn opens_a_data_set_and_a_station_folder_inside_it() {
        let root = tmp("open");
        write_dataset(&root);
        let d = Dataset::open(&root).unwrap();
        assert_eq!(d.manifest.seed, Some(4));
        assert!(d.truth.is_empty());
        assert_eq!(d.station(0).unwrap().index, 3);
        assert!(d.station(1).is_err());
        let s = load_station_dir(&root.join("stations/003"), None).unwrap();
        assert_eq!(s.station.navcam_pairs.len(), 2);
        assert!(s.truth.is_none());
        // A missing image is named.
        std::fs::remove_file(root.join("stations/003/hazcam_r.png")).unwrap();
        let e = load_station_dir(&root.join("stations/003"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("hazcam_pair.right"), "{e}");
        // A bad rig is named.
        std::fs::write(root.join("rig.toml"), "name = 3\n").unwrap();
        let e = Dataset::open(&root).unwrap_err().to_string();
        assert!(e.contains("rig.toml"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_lone_station_folder_needs_a_rig() {
        let root = tmp("lone");
        std::fs::write(root.join("station.toml"), STATION).unwrap();
        let e = load_station_dir(&root, None).unwrap_err().to_string();
        assert!(e.contains("no rig"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn manifest_errors_name_the_field() {
        let root = tmp("manifest");
        std::fs::write(
            root.join("dataset.toml"),
            "format = \"x\"\nformat_version = 1\nrig = \"rig.toml\"\nstations = []\n",
        )
        .unwrap();
        let e = Dataset::open(&root).unwrap_err().to_string();
        assert!(e.contains("field `stations`"), "{e}");
        std::fs::write(root.join("dataset.toml"), "format = \"x\"\n").unwrap();
        let e = Dataset::open(&root).unwrap_err().to_string();
        assert!(e.contains("dataset.toml: line"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
