//! Helpers shared by the CLI integration tests (each test file that needs them declares
//! `mod common;`, so not every helper is used by every file).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

/// Runs the command, which must succeed, and parses its JSON standard output.
pub fn run_json(cmd: &mut Command) -> Value {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `../shared/data/SUB` beside the repository, or `None` (with a SKIP message) when absent.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("SKIP: shared data folder {} not found", dir.display());
        None
    }
}
