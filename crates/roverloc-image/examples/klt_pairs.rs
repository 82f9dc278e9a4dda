//! Tracks points through image pairs with the pyramidal KLT and times it (the roverloc side of
//! `bench/peers/klt.py`).
//!
//! ```text
//! cargo run --release -p roverloc-image --example klt_pairs -- [options] LIST
//!   LIST        lines "prev.png next.png points.csv out.csv" (blank lines and # comments skipped)
//!   --fb PX     forward–backward check at PX pixels (default: off, forward pass only)
//!   --gain      estimate a gain and bias per window
//!   --levels N  coarsest pyramid level (default 3)
//!   --window N  window side (default 21)
//!   --epsilon E stop when the step is below E pixels (default 0.01)
//!   --iterations K  at most K iterations per level (default 30)
//!   --repeat K  time K runs per pair and report the median (default 1)
//!   --serial    one thread for everything (pyramids included): a one-thread rayon pool
//! ```
//! Points files hold `x,y` per line (a non-numeric first line is a header). Output files get
//! `x,y,tracked,reason,residual,fb_error` per input point, in order; `residual` is × 255
//! (8-bit grey levels, like OpenCV's `err`). Standard output gets one line per pair:
//! `pair I points N tracked M pyramid_ms P track_ms T total_ms S mean_iterations K` (times are
//! medians over the repeats; the pyramid time covers both images, the track time includes the
//! gradients; K is Gauss–Newton iterations per point over all levels).

use std::error::Error;
use std::fmt::Write as _;
use std::time::Instant;

use roverloc_image::io::read_gray;
use roverloc_image::klt::{KltOptions, LostReason, TrackStatus, track};
use roverloc_image::pyramid::Pyramid;

fn read_points(path: &str) -> Result<Vec<[f64; 2]>, Box<dyn Error + Send + Sync>> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let mut pts = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed = (f.len() >= 2)
            .then(|| Some([f[0].parse::<f64>().ok()?, f[1].parse::<f64>().ok()?]))
            .flatten();
        match parsed {
            Some(p) => pts.push(p),
            None if i == 0 => {} // header
            None => return Err(format!("{path}:{}: expected x,y", i + 1).into()),
        }
    }
    Ok(pts)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn Error + Send + Sync>> {
    let mut opts = KltOptions {
        max_fb_error: None,
        ..KltOptions::default()
    };
    let mut repeat = 1usize;
    let mut list = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--fb" => opts.max_fb_error = Some(value("--fb")?.parse()?),
            "--gain" => opts.gain_bias = true,
            "--levels" => opts.max_level = value("--levels")?.parse()?,
            "--window" => opts.window = value("--window")?.parse()?,
            "--epsilon" => opts.epsilon = value("--epsilon")?.parse()?,
            "--iterations" => opts.max_iterations = value("--iterations")?.parse()?,
            "--repeat" => repeat = value("--repeat")?.parse::<usize>()?.max(1),
            "--serial" => opts.parallel = false,
            _ if a.starts_with("--") => {
                eprintln!("unknown option {a}");
                std::process::exit(2);
            }
            _ => list = Some(a),
        }
    }
    let Some(list) = list else {
        eprintln!(
            "usage: klt_pairs [--fb PX] [--gain] [--levels N] [--window N] [--epsilon E] \
             [--iterations K] [--repeat K] [--serial] LIST"
        );
        std::process::exit(2);
    };
    if !opts.parallel {
        // Pyramids and tracking alike on this one thread (OpenCV's `setNumThreads(1)`).
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        return pool.install(|| run(&list, &opts, repeat));
    }
    run(&list, &opts, repeat)
}

fn run(list: &str, opts: &KltOptions, repeat: usize) -> Result<(), Box<dyn Error + Send + Sync>> {
    let opts = opts.clone();
    let text = std::fs::read_to_string(list).map_err(|e| format!("{list}: {e}"))?;
    let (mut all_total, mut all_track) = (Vec::new(), Vec::new());
    for (i, line) in text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .enumerate()
    {
        let f: Vec<&str> = line.split_whitespace().collect();
        let [prev, next, points, out] = f[..] else {
            return Err(format!("{list}: line {}: expected 4 paths", i + 1).into());
        };
        let (i0, _) = read_gray(prev)?;
        let (i1, _) = read_gray(next)?;
        let pts = read_points(points)?;
        let (mut t_pyr, mut t_track) = (Vec::new(), Vec::new());
        let mut res = Vec::new();
        for _ in 0..repeat {
            let t0 = Instant::now();
            let p0 = Pyramid::new(&i0, opts.max_level + 1, 8);
            let p1 = Pyramid::new(&i1, opts.max_level + 1, 8);
            let t1 = Instant::now();
            res = track(&p0, &p1, &pts, &opts)?;
            let t2 = Instant::now();
            t_pyr.push((t1 - t0).as_secs_f64() * 1e3);
            t_track.push((t2 - t1).as_secs_f64() * 1e3);
        }
        let mut csv = String::from("x,y,tracked,reason,residual,fb_error\n");
        for r in &res {
            let reason = match r.status {
                TrackStatus::Tracked => "",
                TrackStatus::Lost(LostReason::NonFinite) => "non_finite",
                TrackStatus::Lost(LostReason::OutOfImage) => "out_of_image",
                TrackStatus::Lost(LostReason::IllConditioned) => "ill_conditioned",
                TrackStatus::Lost(LostReason::ForwardBackward { .. }) => "forward_backward",
            };
            let fb = r.fb_error.map_or(String::new(), |e| format!("{e:.6}"));
            writeln!(
                csv,
                "{:.6},{:.6},{},{reason},{:.4},{fb}",
                r.point[0],
                r.point[1],
                u8::from(r.is_tracked()),
                r.residual * 255.0
            )?;
        }
        let tmp = format!("{out}.tmp");
        std::fs::write(&tmp, csv).map_err(|e| format!("{tmp}: {e}"))?;
        std::fs::rename(&tmp, out).map_err(|e| format!("{out}: {e}"))?;
        let totals: Vec<f64> = t_pyr.iter().zip(&t_track).map(|(a, b)| a + b).collect();
        let (mp, mt, ms) = (
            median(&mut t_pyr),
            median(&mut t_track),
            median(&mut totals.clone()),
        );
        all_total.push(ms);
        all_track.push(mt);
        println!(
            "pair {i} points {} tracked {} pyramid_ms {mp:.3} track_ms {mt:.3} total_ms {ms:.3} \
             mean_iterations {:.2}",
            pts.len(),
            res.iter().filter(|r| r.is_tracked()).count(),
            res.iter().map(|r| f64::from(r.iterations)).sum::<f64>() / res.len().max(1) as f64
        );
    }
    if !all_total.is_empty() {
        println!(
            "summary pairs {} median_track_ms {:.3} median_total_ms {:.3}",
            all_total.len(),
            median(&mut all_track),
            median(&mut all_total)
        );
    }
    Ok(())
}
