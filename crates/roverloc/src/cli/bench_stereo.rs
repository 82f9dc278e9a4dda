//! `roverloc bench stereo`: times semi-global matching on the stereo benchmark's pairs the
//! way `../shared/bench/stereo/run_peers.py` times OpenCV, and writes the maps for
//! `score_dir.py`.
//!
//! ```text
//! roverloc bench stereo --data ../shared/data/stereo --out target/bench/stereo --json
//! python score_dir.py --data ../shared/data/stereo --results target/bench/stereo \
//!     --method roverloc-sgm --timings target/bench/stereo/times.json --md rust.md
//! ```
//!
//! Per pair (each folder with a `meta.json`; `ndisp` from it): images decoded and converted
//! to grey outside the timing; one untimed warm-up, then at least `--runs` timed runs and at
//! least `--min-total-s` seconds (at most 15 runs), with 1 and with 2 rayon threads; the
//! **median** wall time of each, and the median process CPU time of the 1-thread runs (sum of
//! the run times of all threads of the process, from `/proc/self/task/*/schedstat`; absent
//! where that is unreadable). Writes `<out>/<pair>.pfm` (the 1-thread map; the 2-thread map
//! is checked to be identical) and `<out>/times.json` in `score_dir.py`'s `--timings` format,
//! all atomically.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use roverloc_image::io::read_gray;
use roverloc_image::sgm::{DisparityMap, SgmMatcher};
use serde_json::{Map, Value, json};

use super::output::write_atomic;
use super::stereo::{DispFormat, SgmArgs, with_threads, write_disparity};

/// Arguments of `roverloc bench stereo`.
#[derive(Args, Debug)]
pub struct BenchStereoArgs {
    /// Folder of pair folders (`left.png`, `right.png`, `meta.json` with `ndisp`).
    #[arg(long)]
    data: PathBuf,
    /// Output folder for `<pair>.pfm` and `times.json`.
    #[arg(long, default_value = "target/bench/stereo")]
    out: PathBuf,
    /// Only these pairs (comma-separated folder names).
    #[arg(long, value_delimiter = ',')]
    pairs: Vec<String>,
    /// Least number of timed runs per thread count.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Least total timed seconds per thread count (at most 15 runs).
    #[arg(long, default_value_t = 1.5)]
    min_total_s: f64,
    #[command(flatten)]
    sgm: SgmArgs,
    /// Print one JSON object per pair on stdout.
    #[arg(long)]
    json: bool,
}

/// CPU time (seconds) used so far by all live threads of this process, if readable.
fn process_cpu_s() -> Option<f64> {
    let mut total = 0u64;
    for e in std::fs::read_dir("/proc/self/task").ok()? {
        let p = e.ok()?.path().join("schedstat");
        let s = std::fs::read_to_string(p).ok()?;
        total += s.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total as f64 * 1e-9)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Times one thread count: (median wall, median CPU, last map).
fn time_runs(
    threads: usize,
    runs: usize,
    min_total_s: f64,
    mut f: impl FnMut() -> Result<DisparityMap> + Send,
) -> Result<(f64, Option<f64>, DisparityMap)> {
    with_threads(threads, move || {
        let mut map = f()?; // warm-up
        let (mut walls, mut cpus) = (Vec::new(), Vec::new());
        let mut total = 0.0;
        while walls.len() < runs.max(1) || (total < min_total_s && walls.len() < 15) {
            let c0 = process_cpu_s();
            let t = Instant::now();
            map = f()?;
            let dt = t.elapsed().as_secs_f64();
            if let (Some(a), Some(b)) = (c0, process_cpu_s()) {
                cpus.push(b - a);
            }
            walls.push(dt);
            total += dt;
        }
        let cpu = (cpus.len() == walls.len()).then(|| median(&mut cpus));
        Ok((median(&mut walls), cpu, map))
    })?
}

/// Runs `roverloc bench stereo`.
///
/// # Errors
/// A missing data folder, an unreadable pair, a failed match, an unwritable output.
pub fn run(args: &BenchStereoArgs) -> Result<ExitCode> {
    let mut names: Vec<String> = std::fs::read_dir(&args.data)
        .with_context(|| format!("cannot read {}", args.data.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("meta.json").exists())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| args.pairs.is_empty() || args.pairs.contains(n))
        .collect();
    names.sort();
    if names.is_empty() {
        bail!(
            "{}: no pair folders (with meta.json){}",
            args.data.display(),
            if args.pairs.is_empty() {
                ""
            } else {
                " among --pairs"
            }
        );
    }
    let mut times = Map::new();
    let (mut sum_t1, mut sum_t2, mut sum_cpu) = (0.0, 0.0, 0.0);
    for name in &names {
        let dir = args.data.join(name);
        let meta_path = dir.join("meta.json");
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(&meta_path)
                .with_context(|| format!("cannot read {}", meta_path.display()))?,
        )
        .with_context(|| format!("{}: not JSON", meta_path.display()))?;
        let ndisp = meta["ndisp"]
            .as_u64()
            .with_context(|| format!("{}: field ndisp missing", meta_path.display()))?
            as usize;
        let (left, _) = read_gray(dir.join("left.png"))?;
        let (right, _) = read_gray(dir.join("right.png"))?;
        let opts = args.sgm.options(ndisp);
        // One matcher per thread count, reused across runs (as OpenCV's StereoSGBM object).
        let mut m1 = SgmMatcher::new(opts.clone());
        let run1 = || {
            m1.compute(&left, &right)
                .with_context(|| format!("pair {name}"))
        };
        let (t1, cpu1, map1) = time_runs(1, args.runs, args.min_total_s, run1)?;
        let mut m2 = SgmMatcher::new(opts);
        let run2 = || {
            m2.compute(&left, &right)
                .with_context(|| format!("pair {name}"))
        };
        let (t2, _, map2) = time_runs(2, args.runs, args.min_total_s, run2)?;
        let identical = map1
            .disparity
            .data()
            .iter()
            .zip(map2.disparity.data())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !identical {
            bail!("pair {name}: the 1- and 2-thread maps differ");
        }
        write_disparity(
            &args.out.join(format!("{name}.pfm")),
            &map1.disparity,
            DispFormat::Pfm,
        )?;
        let mut t = Map::new();
        t.insert("1".into(), json!(t1));
        t.insert("2".into(), json!(t2));
        if let Some(c) = cpu1 {
            t.insert("cpu1".into(), json!(c));
            sum_cpu += c;
        }
        sum_t1 += t1;
        sum_t2 += t2;
        times.insert(name.clone(), Value::Object(t));
        let (w, h) = left.size();
        let mdps = |s: f64| w as f64 * h as f64 * ndisp as f64 / s / 1e6;
        let st = map1.timing; // the last 1-thread run's stages
        if args.json {
            outln!(
                "{}",
                json!({"pair": name, "width": w, "height": h, "ndisp": ndisp, "t1_s": t1,
                       "t2_s": t2, "cpu1_s": cpu1, "mdisp_per_cpu_s": cpu1.map(mdps),
                       "density": map1.density(), "searched_fraction": map1.searched_fraction,
                       "stages_1t_s": {"coarse": st.coarse_s, "census": st.census_s,
                                       "aggregation": st.aggregation_s, "post": st.post_s}})
            );
        } else {
            outln!(
                "{name:<18} {w}x{h} ndisp {ndisp:>3}: t1 {:>7.1} ms  t2 {:>7.1} ms  cpu1 {} ms  density {:.1} %  searched {:.0} %  1T stages coarse/census/aggregation/post {:.1}/{:.1}/{:.1}/{:.1} ms",
                1e3 * t1,
                1e3 * t2,
                cpu1.map_or("-".into(), |c| format!("{:.1}", 1e3 * c)),
                100.0 * map1.density(),
                100.0 * map1.searched_fraction,
                1e3 * st.coarse_s,
                1e3 * st.census_s,
                1e3 * st.aggregation_s,
                1e3 * st.post_s,
            );
        }
    }
    let path = args.out.join("times.json");
    write_atomic(
        &path,
        serde_json::to_string_pretty(&Value::Object(times))?.as_bytes(),
    )?;
    if !args.json {
        outln!(
            "{} pairs: sum t1 {:.3} s, t2 {:.3} s, cpu1 {:.3} s → {}",
            names.len(),
            sum_t1,
            sum_t2,
            sum_cpu,
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
