//! `roverloc ba`: bundle adjustment of a BAL problem file ("Bundle Adjustment in the Large"
//! format, plain or `.bz2`) with the `roverloc-ba` engine.
//!
//! ```text
//! roverloc ba problem-49-7776-pre.txt.bz2 --out solved.txt
//! roverloc ba problem-49-7776-pre.txt.bz2 --out solved.txt.bz2 --loss huber --loss-scale 1 --json
//! roverloc ba problem-21-11315-pre.txt.bz2 --out solved.txt --threads 1 --max-iterations 50
//! ```
//!
//! Costs follow the Ceres / BAL convention `½ Σ ρ(|r|²)` over all observations (points behind a
//! camera included, as the BAL cost does). The solution is written atomically in the BAL layout
//! (17 significant digits), ready for `shared/bench/ba/score.py`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use roverloc_ba::io::bal::{encode_bal, read_bal};
use roverloc_ba::{LinearSolver, Loss, PoseParameterization, SolverOptions, solve};
use serde_json::json;

use super::output::write_atomic;

/// Robust loss on the reprojection error.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum LossArg {
    /// Plain least squares.
    Trivial,
    /// Huber.
    Huber,
    /// Cauchy.
    Cauchy,
    /// Soft-L1 (pseudo-Huber).
    SoftL1,
}

/// Linear solver of the reduced camera system.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum SolverArg {
    /// Dense for small systems, sparse otherwise.
    Auto,
    /// Dense Cholesky.
    Dense,
    /// Sparse Cholesky (symbolic factorisation reused).
    Sparse,
    /// Conjugate gradients, block-Jacobi preconditioner.
    Iterative,
}

/// Pose-block parameterization.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum ParamArg {
    /// Additive on the BAL angle-axis vector and translation (Ceres's BAL setup, same LM path).
    AngleAxis,
    /// Right perturbation `T·exp(δ)` on SE(3) (roverloc's convention).
    Se3,
}

/// Arguments of `roverloc ba`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  roverloc ba problem-49-7776-pre.txt.bz2 --out solved.txt\n  roverloc ba problem-49-7776-pre.txt.bz2 --out solved.txt.bz2 --loss huber --loss-scale 1 --json"
)]
pub struct BaArgs {
    /// BAL problem file (plain text or bzip2).
    input: PathBuf,
    /// Output BAL file with the refined cameras and points (`.bz2` to compress).
    #[arg(long)]
    out: PathBuf,
    /// Robust loss.
    #[arg(long, value_enum, default_value = "trivial")]
    loss: LossArg,
    /// Loss scale in pixels.
    #[arg(long, default_value_t = 1.0)]
    loss_scale: f64,
    /// Maximum number of LM steps tried (taken or not, as Ceres counts them).
    #[arg(long, default_value_t = 50)]
    max_iterations: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Reduced camera system solver.
    #[arg(long, value_enum, default_value = "auto")]
    linear_solver: SolverArg,
    /// Pose-block parameterization of the LM steps.
    #[arg(long, value_enum, default_value = "angle-axis")]
    parameterization: ParamArg,
    /// Print a machine-readable summary (one JSON object) on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `roverloc ba`.
///
/// # Errors
/// Unreadable or malformed input (with the line number), invalid options, unwritable output.
pub fn run(args: &BaArgs) -> Result<ExitCode> {
    let t_read = Instant::now();
    let mut problem = read_bal(&args.input).with_context(|| format!("{}", args.input.display()))?;
    let read_s = t_read.elapsed().as_secs_f64();
    let a = args.loss_scale;
    let loss = match args.loss {
        LossArg::Trivial => Loss::Trivial,
        LossArg::Huber => Loss::Huber(a),
        LossArg::Cauchy => Loss::Cauchy(a),
        LossArg::SoftL1 => Loss::SoftL1(a),
    };
    let options = SolverOptions {
        pose_parameterization: match args.parameterization {
            ParamArg::AngleAxis => PoseParameterization::AngleAxisTranslation,
            ParamArg::Se3 => PoseParameterization::RightSe3,
        },
        max_iterations: args.max_iterations,
        loss,
        num_threads: args.threads,
        linear_solver: match args.linear_solver {
            SolverArg::Auto => LinearSolver::Auto,
            SolverArg::Dense => LinearSolver::Dense,
            SolverArg::Sparse => LinearSolver::Sparse,
            SolverArg::Iterative => LinearSolver::Iterative,
        },
        ..Default::default()
    };
    let cpu0 = process_cpu_s();
    let summary = solve(&mut problem, &options).context("bundle adjustment failed")?;
    let solve_cpu_s = cpu0.zip(process_cpu_s()).map(|(a, b)| b - a);
    let compress = args
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bz2"));
    let bytes = encode_bal(&problem, compress).context("cannot encode the solution")?;
    write_atomic(&args.out, &bytes)?;
    if args.json {
        let v = json!({
            "input": args.input.display().to_string(),
            "output": args.out.display().to_string(),
            "cameras": problem.cameras.len(),
            "points": problem.points.len(),
            "observations": problem.observations.len(),
            "loss": options.loss,
            "initial_cost": summary.initial_cost,
            "final_cost": summary.final_cost,
            "iterations": summary.iterations,
            "successful_steps": summary.successful_steps,
            "termination": summary.termination,
            "linear_solver": summary.linear_solver,
            "reduced_unknowns": summary.reduced_unknowns,
            "parameterization": options.pose_parameterization,
            "threads": args.threads,
            "read_s": read_s,
            "solve_s": summary.time_s,
            "solve_cpu_s": solve_cpu_s,
        });
        outln!("{v}");
    } else {
        outln!(
            "{}: {} cameras, {} points, {} observations",
            args.input.display(),
            problem.cameras.len(),
            problem.points.len(),
            problem.observations.len()
        );
        outln!("initial cost  {:.6e}", summary.initial_cost);
        outln!("final cost    {:.6e}", summary.final_cost);
        outln!(
            "iterations    {} ({} taken), {:?}",
            summary.iterations,
            summary.successful_steps,
            summary.termination
        );
        match solve_cpu_s {
            Some(cpu) => outln!(
                "solve time    {:.3} s wall, {cpu:.3} s CPU (read {read_s:.3} s)",
                summary.time_s
            ),
            None => outln!("solve time    {:.3} s (read {read_s:.3} s)", summary.time_s),
        }
        outln!("wrote {}", args.out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// CPU time (user + system, all threads) of this process in seconds, from `/proc/self/stat`
/// (Linux; clock ticks of 1/100 s). `None` elsewhere.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}
