//! The resumable stage runner of `roverloc run` and `roverloc demo`.
//!
//! A mission is a sequence of **stages** (`adjust`, `localize`, later `terrain`, `predict`,
//! `report`); a stage runs as one or more **units** (one per station for `adjust`, one for the
//! traverse for `localize`). A unit is described by a [`Unit`]: its stage name, a label for
//! messages, the folder its outputs go to, the names of those outputs and an input
//! [`Fingerprint`]. [`Runner::run`] then either
//! - **skips** it: a record `DIR/stage-NAME.json` holds the same fingerprint and every output
//!   exists (nothing is read or recomputed), or
//! - **runs** its closure, which returns the output files' bytes; the runner first removes the
//!   unit's record, writes each output atomically ([`write_atomic`]: temporary file, then
//!   rename) and writes the record last. An interrupted or failed unit therefore never leaves
//!   a record next to a partial set of outputs, and is run again next time;
//! - or records a **failure** (the closure's error, or an output that could not be written):
//!   the unit's stale record and outputs are removed, the rest of the mission goes on.
//!
//! The fingerprint is SHA-256 (crate `sha2`) over the tool version, the stage name and its
//! format version, the stage's options as JSON, the bytes of every input file and the
//! fingerprints of the upstream units it reads — so changing an input file, an option or an
//! upstream result reruns the unit and, through the fingerprints, everything downstream. Only
//! file contents count (copying a data set or touching a file's mtime does not rerun).
//!
//! Adding a stage: build a [`Unit`] per unit of work (name, folder, outputs, a fingerprint fed
//! with its options, input files and the upstream fingerprints it depends on), call
//! [`Runner::run`] with a closure that computes and serialises the outputs, then read the
//! outputs back from disk for the next stage (so a fresh run and a resumed one feed the next
//! stage the same bytes). `crates/roverloc/src/cli/stages.rs` does this for `adjust` and
//! `localize`. Per-stage counts and seconds come out of [`Runner::stages_json`].

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use super::output::write_atomic;

/// The version that enters every fingerprint (a new build of another version reruns all).
pub const TOOL_VERSION: &str = env!("CARGO_PKG_VERSION");

/// An input fingerprint under construction (module doc). Every item is length-prefixed and
/// labelled, so different inputs cannot collide by concatenation.
#[derive(Clone)]
pub struct Fingerprint(Sha256);

impl Fingerprint {
    /// Starts the fingerprint of a stage with its format version (bump it when the stage's
    /// outputs change meaning).
    pub fn new(stage: &str, stage_version: u32) -> Self {
        Self(Sha256::new())
            .text("tool", TOOL_VERSION)
            .text("stage", stage)
            .text("stage_version", &stage_version.to_string())
    }

    fn item(mut self, label: &str, bytes: &[u8]) -> Self {
        for part in [label.as_bytes(), bytes] {
            self.0.update((part.len() as u64).to_le_bytes());
            self.0.update(part);
        }
        self
    }

    /// Adds a text item.
    pub fn text(self, label: &str, value: &str) -> Self {
        self.item(label, value.as_bytes())
    }

    /// Adds a value as JSON (options structs: fields in declaration order).
    ///
    /// # Errors
    /// A value that does not serialise.
    pub fn json<T: Serialize>(self, label: &str, value: &T) -> Result<Self> {
        let text = serde_json::to_string(value).context("fingerprint of the options")?;
        Ok(self.text(label, &text))
    }

    /// Adds a file's name and its content hash.
    ///
    /// # Errors
    /// An unreadable file (named).
    pub fn file(self, label: &str, path: &Path) -> Result<Self> {
        let mut h = Sha256::new();
        let mut f =
            std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
        std::io::copy(&mut f, &mut h).with_context(|| format!("cannot read {}", path.display()))?;
        let digest = h.finalize();
        Ok(self.item(label, &digest))
    }

    /// The hexadecimal digest.
    pub fn finish(self) -> String {
        self.0
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// One unit of work of a stage (module doc).
#[derive(Debug, Clone)]
pub struct Unit {
    /// Stage name (`adjust`, `localize`, …): the key in the summary and the record's name.
    pub stage: &'static str,
    /// Label for messages (`station 002`, `traverse`).
    pub label: String,
    /// Folder of the outputs and the record.
    pub dir: PathBuf,
    /// File names of the outputs (inside `dir`).
    pub outputs: Vec<&'static str>,
    /// The input fingerprint ([`Fingerprint::finish`]).
    pub fingerprint: String,
}

impl Unit {
    /// The record file of the unit.
    pub fn record_path(&self) -> PathBuf {
        self.dir.join(format!("stage-{}.json", self.stage))
    }

    /// The path of one of its outputs.
    pub fn output(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// An output file of a unit.
pub struct Output {
    /// File name (one of [`Unit::outputs`]).
    pub name: &'static str,
    /// Its bytes.
    pub bytes: Vec<u8>,
}

impl Output {
    /// An output with the given bytes.
    pub fn new(name: &'static str, bytes: impl Into<Vec<u8>>) -> Self {
        Self {
            name,
            bytes: bytes.into(),
        }
    }

    /// A value as pretty JSON with a final newline.
    ///
    /// # Errors
    /// A value that does not serialise.
    pub fn json<T: Serialize>(name: &'static str, value: &T) -> Result<Self> {
        Ok(Self::new(name, serde_json::to_string_pretty(value)? + "\n"))
    }

    /// A value as CBOR.
    ///
    /// # Errors
    /// A value that does not serialise.
    pub fn cbor<T: Serialize>(name: &'static str, value: &T) -> Result<Self> {
        let mut bytes = vec![];
        ciborium::into_writer(value, &mut bytes).with_context(|| format!("encoding {name}"))?;
        Ok(Self::new(name, bytes))
    }
}

/// Reads a CBOR output back.
///
/// # Errors
/// An unreadable or undecodable file (named).
pub fn read_cbor<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let f = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    ciborium::from_reader(std::io::BufReader::new(f))
        .with_context(|| format!("cannot decode {}", path.display()))
}

/// Reads a JSON output back.
///
/// # Errors
/// An unreadable or invalid file (named).
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("cannot parse {}", path.display()))
}

/// What happened to a unit.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Computed now.
    Ran,
    /// Outputs and fingerprint matched a previous run.
    Skipped,
    /// Failed, with the error (cause chain on one line).
    Failed(String),
}

#[derive(Serialize, Deserialize)]
struct Record {
    stage: String,
    fingerprint: String,
    tool_version: String,
    outputs: Vec<String>,
    seconds: f64,
}

#[derive(Debug, Default, Clone)]
struct StageStats {
    name: &'static str,
    ran: usize,
    skipped: usize,
    failed: usize,
    seconds: f64,
}

/// Runs units, skipping the finished ones, and keeps per-stage statistics and progress bars
/// (module doc).
pub struct Runner {
    force: bool,
    progress: MultiProgress,
    bar: Option<ProgressBar>,
    stats: Vec<StageStats>,
}

impl Runner {
    /// A runner; `force` reruns every unit; `show_progress` draws one bar per stage on stderr
    /// (indicatif hides it anyway when stderr is not a terminal).
    pub fn new(force: bool, show_progress: bool) -> Self {
        let target = if show_progress {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        Self {
            force,
            progress: MultiProgress::with_draw_target(target),
            bar: None,
            stats: vec![],
        }
    }

    /// Starts a stage of `units` units: a progress bar and its statistics.
    pub fn begin_stage(&mut self, name: &'static str, units: usize) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
        let bar = self.progress.add(ProgressBar::new(units as u64));
        bar.set_style(
            ProgressStyle::with_template("{prefix:>9} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(name);
        self.bar = Some(bar);
        if !self.stats.iter().any(|s| s.name == name) {
            self.stats.push(StageStats {
                name,
                ..StageStats::default()
            });
        }
    }

    /// Ends the current stage's bar.
    pub fn end_stage(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
    }

    fn stats_of(&mut self, name: &'static str) -> &mut StageStats {
        if let Some(k) = self.stats.iter().position(|s| s.name == name) {
            &mut self.stats[k]
        } else {
            self.stats.push(StageStats {
                name,
                ..StageStats::default()
            });
            self.stats.last_mut().expect("just pushed")
        }
    }

    fn tick(&self, msg: &str) {
        if let Some(b) = &self.bar {
            b.set_message(msg.to_string());
            b.inc(1);
        }
    }

    /// Whether the unit's record matches and all its outputs exist.
    fn is_done(&self, unit: &Unit) -> bool {
        if self.force {
            return false;
        }
        let Ok(r) = read_json::<Record>(&unit.record_path()) else {
            return false;
        };
        r.fingerprint == unit.fingerprint
            && r.stage == unit.stage
            && unit.outputs.iter().all(|o| unit.output(o).is_file())
    }

    /// Removes a unit's record and outputs (before running it, or after it failed).
    fn clear(unit: &Unit) {
        let _ = std::fs::remove_file(unit.record_path());
        for o in &unit.outputs {
            let _ = std::fs::remove_file(unit.output(o));
        }
    }

    /// Runs or skips a unit (module doc).
    pub fn run(&mut self, unit: &Unit, f: impl FnOnce() -> Result<Vec<Output>>) -> Outcome {
        let t0 = Instant::now();
        let outcome = if self.is_done(unit) {
            tracing::info!("{} {}: inputs unchanged, skipped", unit.stage, unit.label);
            Outcome::Skipped
        } else {
            if let Some(b) = &self.bar {
                b.set_message(format!("{} …", unit.label));
            }
            Self::clear(unit);
            match f().and_then(|outputs| Self::write(unit, outputs, t0)) {
                Ok(()) => Outcome::Ran,
                Err(e) => {
                    Self::clear(unit);
                    Outcome::Failed(format!("{e:#}"))
                }
            }
        };
        self.account(unit, &outcome, t0.elapsed().as_secs_f64());
        outcome
    }

    /// Records a unit that failed before it could be fingerprinted (e.g. its input did not
    /// parse); removes its stale record and outputs.
    pub fn fail(&mut self, unit_stage: &'static str, dir: &Path, outputs: &[&'static str]) {
        let unit = Unit {
            stage: unit_stage,
            label: String::new(),
            dir: dir.to_path_buf(),
            outputs: outputs.to_vec(),
            fingerprint: String::new(),
        };
        Self::clear(&unit);
        self.account(&unit, &Outcome::Failed(String::new()), 0.0);
    }

    fn account(&mut self, unit: &Unit, outcome: &Outcome, seconds: f64) {
        let s = self.stats_of(unit.stage);
        s.seconds += seconds;
        let msg = match outcome {
            Outcome::Ran => {
                s.ran += 1;
                format!("{} ran", unit.label)
            }
            Outcome::Skipped => {
                s.skipped += 1;
                format!("{} skipped", unit.label)
            }
            Outcome::Failed(_) => {
                s.failed += 1;
                format!("{} failed", unit.label)
            }
        };
        self.tick(&msg);
    }

    fn write(unit: &Unit, outputs: Vec<Output>, t0: Instant) -> Result<()> {
        let names: BTreeSet<&str> = outputs.iter().map(|o| o.name).collect();
        let declared: BTreeSet<&str> = unit.outputs.iter().copied().collect();
        anyhow::ensure!(
            names == declared,
            "stage {} produced {names:?}, declared {declared:?}",
            unit.stage
        );
        for o in &outputs {
            write_atomic(&unit.output(o.name), &o.bytes)?;
        }
        let record = Record {
            stage: unit.stage.to_string(),
            fingerprint: unit.fingerprint.clone(),
            tool_version: TOOL_VERSION.to_string(),
            outputs: unit.outputs.iter().map(|s| s.to_string()).collect(),
            seconds: t0.elapsed().as_secs_f64(),
        };
        write_atomic(
            &unit.record_path(),
            (serde_json::to_string_pretty(&record)? + "\n").as_bytes(),
        )
    }

    /// Seconds spent in a stage in this run.
    pub fn seconds(&self, name: &str) -> f64 {
        self.stats
            .iter()
            .find(|s| s.name == name)
            .map_or(0.0, |s| s.seconds)
    }

    /// `{name: {status, seconds, ran, skipped, failed}}` in stage order; `status` is
    /// `failed` when every unit failed, `skipped` when none ran and none failed, `partial`
    /// when some failed and others did not, else `ran`.
    pub fn stages_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        for s in &self.stats {
            let status = if s.failed > 0 && s.ran + s.skipped == 0 {
                "failed"
            } else if s.failed > 0 {
                "partial"
            } else if s.ran == 0 {
                "skipped"
            } else {
                "ran"
            };
            m.insert(
                s.name.into(),
                json!({"status": status, "seconds": s.seconds, "ran": s.ran, "skipped": s.skipped, "failed": s.failed}),
            );
        }
        Value::Object(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("roverloc-runner-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn unit(dir: &Path, input: &Path) -> Unit {
        Unit {
            stage: "double",
            label: "test".into(),
            dir: dir.to_path_buf(),
            outputs: vec!["a.txt", "b.txt"],
            fingerprint: Fingerprint::new("double", 1)
                .file("input", input)
                .unwrap()
                .finish(),
        }
    }

    fn stage(dir: &Path, input: &Path, r: &mut Runner, runs: &mut usize) -> Outcome {
        let u = unit(dir, input);
        r.run(&u, || {
            *runs += 1;
            let x = std::fs::read_to_string(input)?;
            Ok(vec![
                Output::new("a.txt", x.clone()),
                Output::new("b.txt", x.repeat(2)),
            ])
        })
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn fingerprints_are_stable_and_separate_their_items() {
        let f = |a: &str, b: &str| Fingerprint::new("s", 1).text(a, b).finish();
        assert_eq!(f("x", "y"), f("x", "y"));
        assert_ne!(f("x", "y"), f("xy", ""));
        assert_ne!(
            f("x", "y"),
            Fingerprint::new("s", 2).text("x", "y").finish()
        );
        // Pinned framing (SHA-256 of length-prefixed label/value items, no process-random
        // keys): the digest is a function of the items alone.
        let mut h = Sha256::new();
        for (l, v) in [
            ("tool", TOOL_VERSION),
            ("stage", "adjust"),
            ("stage_version", "1"),
            ("x", "y"),
        ] {
            for p in [l, v] {
                h.update((p.len() as u64).to_le_bytes());
                h.update(p.as_bytes());
            }
        }
        let want: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(Fingerprint::new("adjust", 1).text("x", "y").finish(), want);
        if TOOL_VERSION == "0.1.0" {
            assert_eq!(
                want,
                "b4ae2668cd5b231b0b648bc8cd662ed9a590e258ba66aa65b49943d08be7bad1"
            );
        }
    }

    #[test]
    fn skips_reruns_on_change_and_never_leaves_a_partial_unit() {
        let dir = scratch("resume");
        let input = dir.join("input.txt");
        std::fs::write(&input, "1").unwrap();
        let out = dir.join("out");
        let mut runs = 0;
        let mut r = Runner::new(false, false);
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Ran);
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Skipped);
        assert_eq!(runs, 1);
        // A changed input reruns.
        std::fs::write(&input, "2").unwrap();
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Ran);
        assert_eq!(std::fs::read_to_string(out.join("b.txt")).unwrap(), "22");
        // A missing output reruns.
        std::fs::remove_file(out.join("a.txt")).unwrap();
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Ran);
        assert_eq!(runs, 3);
        // Injected failure while writing the second output (a folder in its place): the
        // unit fails, its record is gone, no temporary file is left, nothing half-written.
        std::fs::write(&input, "3").unwrap();
        std::fs::remove_file(out.join("b.txt")).unwrap();
        std::fs::create_dir(out.join("b.txt")).unwrap();
        let o = stage(&out, &input, &mut r, &mut runs);
        assert!(
            matches!(o, Outcome::Failed(ref e) if e.contains("b.txt")),
            "{o:?}"
        );
        assert!(!out.join("stage-double.json").exists());
        assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));
        // Next run: not skipped, and it completes once the obstacle is gone.
        std::fs::remove_dir(out.join("b.txt")).unwrap();
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Ran);
        assert_eq!(std::fs::read_to_string(out.join("b.txt")).unwrap(), "33");
        // A failing closure leaves nothing behind either.
        let u = unit(&out, &input);
        let o = r.run(
            &Unit {
                fingerprint: "other".into(),
                ..u
            },
            || anyhow::bail!("boom"),
        );
        assert_eq!(o, Outcome::Failed("boom".into()));
        assert!(!out.join("a.txt").exists() && !out.join("stage-double.json").exists());
        let s = r.stages_json();
        assert_eq!(s["double"]["ran"], 4);
        assert_eq!(s["double"]["skipped"], 1);
        assert_eq!(s["double"]["failed"], 2);
        assert_eq!(s["double"]["status"], "partial");
        // --force reruns a finished unit.
        assert_eq!(stage(&out, &input, &mut r, &mut runs), Outcome::Ran);
        let mut forced = Runner::new(true, false);
        assert_eq!(stage(&out, &input, &mut forced, &mut runs), Outcome::Ran);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
