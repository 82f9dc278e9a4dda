//! `roverloc solve`: batch solvers over the JSON Lines problem files of the geometry benchmark
//! harness (`shared/bench/geometry/README.md`), writing one result line per (problem, method)
//! in the harness's results format so that its `score.py` scores roverloc beside the peers.
//!
//! `time_us` is the median wall time of the solver call alone (parsing and output excluded),
//! over `calls` repetitions (at least 5, and at least `--min-time-ms` in total).
//!
//! Bad input never stops the batch: a malformed line gets a one-line error on stderr naming
//! the file, line and field, a result line with `"R": null` and an `error` field, and the
//! exit code is 1; every other line is still answered.

pub(crate) mod pnp;
mod relpose;
mod similarity;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use nalgebra::{Matrix3, Vector2, Vector3};
use serde_json::{Value, json};

use super::output::write_atomic;

/// Arguments of `roverloc solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    #[command(subcommand)]
    problem: SolveProblem,
}

#[derive(Subcommand, Debug)]
enum SolveProblem {
    /// 3D similarity `dst ≈ s R src + t` with per-point covariances (type `similarity`).
    ///
    /// Example:
    ///   roverloc solve similarity --problems data/similarity.stripped.jsonl --out out/roverloc_similarity.jsonl --method all
    #[command(verbatim_doc_comment)]
    Similarity(similarity::SimilarityArgs),
    /// Absolute pose from 2D–3D matches (type `pnp`).
    ///
    /// Example:
    ///   roverloc solve pnp --problems data/pnp.stripped.jsonl --out out/roverloc_pnp.jsonl --method all
    #[command(verbatim_doc_comment)]
    Pnp(pnp::PnpArgs),
    /// Calibrated two-view relative pose (type `relpose`).
    ///
    /// Example:
    ///   roverloc solve relpose --problems data/relpose.stripped.jsonl --out out/roverloc_relpose.jsonl
    #[command(verbatim_doc_comment)]
    Relpose(relpose::RelposeArgs),
}

/// Runs `roverloc solve`.
pub fn run(args: &SolveArgs) -> Result<ExitCode> {
    match &args.problem {
        SolveProblem::Similarity(a) => similarity::run(a),
        SolveProblem::Pnp(a) => pnp::run(a),
        SolveProblem::Relpose(a) => relpose::run(a),
    }
}

/// Files and reporting options shared by every `solve` subcommand.
#[derive(Args, Debug)]
struct BatchIo {
    /// Problem file (JSON Lines, `.jsonl`), as written by the harness's gen.py/strip.py.
    #[arg(long)]
    problems: PathBuf,
    /// Results file to write (JSON Lines), written atomically.
    #[arg(long)]
    out: PathBuf,
    /// Prefix of the `method` field in the results (keeps names apart from the peers').
    #[arg(long, default_value = "roverloc_")]
    method_prefix: String,
    /// Minimum total time spent repeating each solver call for its median time, milliseconds.
    #[arg(long, default_value_t = 2.0)]
    min_time_ms: f64,
    /// Print a machine-readable summary (one JSON object) on stdout.
    #[arg(long)]
    json: bool,
}

/// One answered problem: `R`, `t` (and `s` for similarities) plus extra result fields.
struct Answer {
    R: Matrix3<f64>,
    t: Vector3<f64>,
    s: Option<f64>,
    extra: Vec<(&'static str, Value)>,
}

/// A problem line that could not be read: which field and why.
#[derive(Debug)]
pub(crate) struct FieldError {
    field: String,
    what: String,
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.what)
    }
}

fn field_err(field: impl Into<String>, what: impl Into<String>) -> FieldError {
    FieldError {
        field: field.into(),
        what: what.into(),
    }
}

fn number(v: &Value, field: &str) -> Result<f64, FieldError> {
    match v {
        Value::Number(n) => n
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| field_err(field, "not a finite number")),
        Value::String(s) if s == NONFINITE => Err(field_err(field, "NaN or infinite value")),
        Value::Null => Err(field_err(field, "null where a number is required")),
        _ => Err(field_err(field, "expected a number")),
    }
}

fn array<'a>(v: &'a Value, field: &str, len: Option<usize>) -> Result<&'a Vec<Value>, FieldError> {
    let a = v
        .as_array()
        .ok_or_else(|| field_err(field, "expected an array"))?;
    if let Some(n) = len.filter(|n| *n != a.len()) {
        return Err(field_err(
            field,
            format!("expected {n} entries, found {}", a.len()),
        ));
    }
    Ok(a)
}

/// A numeric vector of exactly `N` entries at `field`.
fn fixed<const N: usize>(v: &Value, field: &str) -> Result<[f64; N], FieldError> {
    let a = array(v, field, Some(N))?;
    let mut out = [0.0; N];
    for (k, x) in a.iter().enumerate() {
        out[k] = number(x, &format!("{field}[{k}]"))?;
    }
    Ok(out)
}

/// A list of `N`-vectors under `key`.
fn fixed_list<const N: usize>(obj: &Value, key: &str) -> Result<Vec<[f64; N]>, FieldError> {
    let v = obj
        .get(key)
        .ok_or_else(|| field_err(key, "missing field"))?;
    array(v, key, None)?
        .iter()
        .enumerate()
        .map(|(i, p)| fixed::<N>(p, &format!("{key}[{i}]")))
        .collect()
}

/// An n × 3 list of points.
fn vec3_list(obj: &Value, key: &str) -> Result<Vec<Vector3<f64>>, FieldError> {
    Ok(fixed_list::<3>(obj, key)?
        .into_iter()
        .map(Vector3::from)
        .collect())
}

fn mat3_list(obj: &Value, key: &str) -> Result<Vec<Matrix3<f64>>, FieldError> {
    let v = obj
        .get(key)
        .ok_or_else(|| field_err(key, "missing field"))?;
    array(v, key, None)?
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let f = format!("{key}[{i}]");
            let rows = array(m, &f, Some(3))?;
            let mut out = Matrix3::zeros();
            for (r, row) in rows.iter().enumerate() {
                let fr = format!("{f}[{r}]");
                let row = array(row, &fr, Some(3))?;
                for c in 0..3 {
                    out[(r, c)] = number(&row[c], &format!("{fr}[{c}]"))?;
                }
            }
            Ok(out)
        })
        .collect()
}

/// Sentinel that NaN/Infinity tokens (invalid JSON, but what Python writes for NaN) are
/// replaced with, so that the field holding them can be named.
const NONFINITE: &str = "\u{0}nonfinite";

/// Parses one JSON line; NaN/Infinity tokens become a sentinel string instead of failing the
/// whole line.
fn parse_line(text: &str) -> Result<Value, FieldError> {
    match serde_json::from_str::<Value>(text) {
        Ok(v) => Ok(v),
        Err(first) => {
            let patched = text
                .replace("-Infinity", "\"\\u0000nonfinite\"")
                .replace("Infinity", "\"\\u0000nonfinite\"")
                .replace("NaN", "\"\\u0000nonfinite\"");
            serde_json::from_str::<Value>(&patched).map_err(|_| {
                field_err(
                    "(line)",
                    format!("invalid JSON at column {}: {first}", first.column()),
                )
            })
        }
    }
}

/// Median wall time (µs) of `f` over at least 5 calls and at least `min_time_ms` in total.
fn median_time_us<T>(min_time_ms: f64, mut f: impl FnMut() -> T) -> (f64, usize) {
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5
        || (start.elapsed().as_secs_f64() * 1e3 < min_time_ms && times.len() < 10_000)
    {
        let t0 = Instant::now();
        std::hint::black_box(f());
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    (times[times.len() / 2], times.len())
}

fn result_line(id: &Value, method: &str, a: &Answer, time_us: f64, calls: usize) -> Value {
    let r = &a.R;
    let mut v = json!({
        "id": id,
        "method": method,
        "R": [[r[(0,0)], r[(0,1)], r[(0,2)]], [r[(1,0)], r[(1,1)], r[(1,2)]], [r[(2,0)], r[(2,1)], r[(2,2)]]],
        "t": [a.t.x, a.t.y, a.t.z],
        "time_us": time_us,
        "calls": calls,
    });
    if let Some(s) = a.s {
        v["s"] = json!(s);
    }
    for (k, x) in &a.extra {
        v[*k] = x.clone();
    }
    v
}

fn error_line(id: &Value, method: &str, error: &str) -> Value {
    json!({"id": id, "method": method, "R": null, "t": null, "s": null, "time_us": null, "error": error})
}

/// Reads every problem line, runs every method on it and writes the results file atomically.
fn run_batch<P>(
    io: &BatchIo,
    methods: &[&'static str],
    read: impl Fn(&Value) -> Result<P, FieldError>,
    solve: impl Fn(&str, &P) -> Result<Answer, String>,
) -> Result<ExitCode> {
    if !(io.min_time_ms.is_finite() && io.min_time_ms >= 0.0) {
        bail!("--min-time-ms must be a non-negative number");
    }
    let file = std::fs::File::open(&io.problems)
        .with_context(|| format!("cannot open problem file {}", io.problems.display()))?;
    let lines: Vec<String> = std::io::BufReader::new(file)
        .lines()
        .collect::<std::io::Result<_>>()
        .with_context(|| format!("cannot read {}", io.problems.display()))?;
    let bar = progress(lines.len() as u64);
    let mut out = String::new();
    let (mut problems, mut bad_lines, mut failures) = (0usize, 0usize, 0usize);
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); methods.len()];
    let name_of = |m: &str| format!("{}{}", io.method_prefix, m);
    for (lineno, text) in lines.iter().enumerate() {
        bar.inc(1);
        if text.trim().is_empty() {
            continue;
        }
        problems += 1;
        let parsed = parse_line(text);
        let id = parsed
            .as_ref()
            .ok()
            .and_then(|v| v.get("id").cloned())
            .unwrap_or(Value::Null);
        let problem = match parsed.and_then(|v| read(&v)) {
            Ok(p) => p,
            Err(e) => {
                bad_lines += 1;
                let msg = format!(
                    "{}:{}: field `{}`: {}",
                    display(&io.problems),
                    lineno + 1,
                    e.field,
                    e.what
                );
                bar.suspend(|| eprintln!("error: {msg}"));
                for m in methods {
                    out.push_str(&error_line(&id, &name_of(m), &msg).to_string());
                    out.push('\n');
                }
                continue;
            }
        };
        for (k, m) in methods.iter().enumerate() {
            match solve(m, &problem) {
                Ok(ans) => {
                    let (t, calls) = median_time_us(io.min_time_ms, || solve(m, &problem));
                    times[k].push(t);
                    out.push_str(&result_line(&id, &name_of(m), &ans, t, calls).to_string());
                }
                Err(e) => {
                    failures += 1;
                    let msg = format!("{}:{}: {m}: {e}", display(&io.problems), lineno + 1);
                    bar.suspend(|| eprintln!("error: {msg}"));
                    out.push_str(&error_line(&id, &name_of(m), &msg).to_string());
                }
            }
            out.push('\n');
        }
    }
    bar.finish_and_clear();
    write_atomic(&io.out, out.as_bytes())?;
    let medians: serde_json::Map<String, Value> = methods
        .iter()
        .zip(times.iter_mut())
        .map(|(m, t)| {
            t.sort_by(|a, b| a.total_cmp(b));
            (name_of(m), json!(t.get(t.len() / 2).copied()))
        })
        .collect();
    let summary = json!({
        "problems": problems,
        "malformed_lines": bad_lines,
        "solver_failures": failures,
        "methods": methods,
        "median_time_us": medians,
        "out": io.out,
    });
    if io.json {
        outln!("{summary}");
    } else {
        eprintln!(
            "{problems} problems, {bad_lines} malformed, {failures} solver failures -> {}",
            io.out.display()
        );
    }
    Ok(if bad_lines + failures > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

fn progress(len: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} solving {pos}/{len} [{elapsed}] {bar:30}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// A 3×3 matrix field (`K`, …).
fn mat3(obj: &Value, key: &str) -> Result<Matrix3<f64>, FieldError> {
    let v = obj
        .get(key)
        .ok_or_else(|| field_err(key, "missing field"))?;
    let rows = array(v, key, Some(3))?;
    let mut out = Matrix3::zeros();
    for (r, row) in rows.iter().enumerate() {
        let fr = format!("{key}[{r}]");
        let row = array(row, &fr, Some(3))?;
        for c in 0..3 {
            out[(r, c)] = number(&row[c], &format!("{fr}[{c}]"))?;
        }
    }
    Ok(out)
}

/// An n × 2 list of pixels.
fn vec2_list(obj: &Value, key: &str) -> Result<Vec<Vector2<f64>>, FieldError> {
    Ok(fixed_list::<2>(obj, key)?
        .into_iter()
        .map(Vector2::from)
        .collect())
}

/// A scalar number field.
fn scalar(obj: &Value, key: &str) -> Result<f64, FieldError> {
    number(
        obj.get(key)
            .ok_or_else(|| field_err(key, "missing field"))?,
        key,
    )
}

/// Checks the `type` field.
fn expect_type(v: &Value, kind: &str) -> Result<(), FieldError> {
    match v.get("type").and_then(Value::as_str) {
        Some(t) if t == kind => Ok(()),
        Some(other) => Err(field_err(
            "type",
            format!("expected \"{kind}\", found \"{other}\""),
        )),
        None => Err(field_err("type", "missing field")),
    }
}
