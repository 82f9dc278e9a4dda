#!/usr/bin/env python3
"""roverloc ba side by side with Ceres on the BAL dev set, in one session.

Runs `roverloc ba` and the shared Ceres runner (`../shared/bench/ba/build/bal_ceres`, built by
that folder's `build.sh`; Debian's libceres-dev) on the same problems, losses, iteration cap
and thread counts, interleaving the solvers so both see the same machine load; scores every
solution with the shared scorer (`../shared/bench/ba/score.py`, the BAL cost 0.5·Σρ(|r|²));
prints a markdown table with medians over the repeats and writes the raw runs as JSON.

    python bench/peers/ba_ceres.py [--repeat 3] [--threads 1,2] [--losses trivial,huber]
                                   [--out target/bench/ba] [PROBLEM ...]

Needs numpy (the scorer) and a release build (`cargo build --release`). Problems default to
every `*.bz2` in the shared BAL folder; they are decompressed once into the output folder
(bal_ceres reads plain text). Times: the solve call only, as each solver reports it
(`solve_cpu_s`: process CPU of the solve; for 1-thread runs the comparable figure on a shared
machine).
"""
from __future__ import annotations

import argparse
import bz2
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("ROVERLOC_SHARED", ROOT.parent / "shared"))
BA = SHARED / "bench" / "ba"


def run_json(cmd: list[str]) -> dict:
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    line = [x for x in out.splitlines() if x.strip().startswith("{")][-1]
    return json.loads(line)


def score(problem: Path, solution: Path, loss: str) -> float:
    out = subprocess.run(
        [sys.executable, str(BA / "score.py"), str(problem), str(solution), "--loss", loss, "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    d = json.loads(out)
    return float(d["cost"] if loss == "trivial" else d["cost_with_loss"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--losses", default="trivial,huber")
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--out", type=Path, default=ROOT / "target" / "bench" / "ba")
    ap.add_argument("--roverloc", type=Path, default=ROOT / "target" / "release" / "roverloc")
    ap.add_argument("--ceres", type=Path, default=BA / "build" / "bal_ceres")
    a = ap.parse_args()
    problems = a.problems or sorted((SHARED / "data" / "bal").glob("*.bz2"))
    a.out.mkdir(parents=True, exist_ok=True)
    have_ceres = a.ceres.exists()
    if not have_ceres:
        print(f"note: {a.ceres} missing (run {BA}/build.sh); roverloc only", file=sys.stderr)
    rows, raw = [], []
    for prob in problems:
        plain = a.out / prob.name.removesuffix(".bz2")
        if not plain.exists():
            plain.write_bytes(bz2.decompress(prob.read_bytes()) if prob.suffix == ".bz2" else prob.read_bytes())
        name = plain.name.removesuffix(".txt")
        for loss in a.losses.split(","):
            for threads in [int(t) for t in a.threads.split(",")]:
                runs = {"roverloc": [], "ceres": []}
                for _ in range(a.repeat):
                    sol = a.out / f"{name}.roverloc.{loss}.t{threads}.txt"
                    d = run_json([str(a.roverloc), "ba", str(plain), "--out", str(sol), "--loss", loss,
                                  "--threads", str(threads), "--max-iterations", str(a.iters), "--json"])
                    runs["roverloc"].append({"sol": sol, "iters": d["iterations"], "cpu": d["solve_cpu_s"],
                                             "wall": d["solve_s"], "own_cost": d["final_cost"]})
                    if have_ceres:
                        sol = a.out / f"{name}.ceres.{loss}.t{threads}.txt"
                        d = run_json([str(a.ceres), str(plain), str(sol), "--loss", loss,
                                      "--threads", str(threads), "--iters", str(a.iters)])
                        runs["ceres"].append({"sol": sol, "iters": d["iterations"], "cpu": d["solve_cpu_s"],
                                              "wall": d["solve_wall_s"], "own_cost": d["final_cost_reported"]})
                med = {}
                for solver, rs in runs.items():
                    if not rs:
                        continue
                    cost = score(plain, rs[-1]["sol"], loss)
                    med[solver] = {
                        "cost": cost,
                        "iters": rs[-1]["iters"],
                        "cpu": statistics.median(r["cpu"] for r in rs),
                        "wall": statistics.median(r["wall"] for r in rs),
                    }
                    raw.append({"problem": name, "loss": loss, "threads": threads, "solver": solver,
                                "scored_cost": cost, "runs": [{k: (str(v) if k == "sol" else v)
                                                               for k, v in r.items()} for r in rs]})
                rows.append((name, loss, threads, med))
    print("| problem | loss | threads | roverloc cost | Ceres cost | rel. diff | iters (r/C) "
          "| CPU s r / C | CPU ratio | wall s r / C |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, loss, threads, m in rows:
        r, c = m["roverloc"], m.get("ceres")
        if c:
            print(f"| {name} | {loss} | {threads} | {r['cost']:.6e} | {c['cost']:.6e} | "
                  f"{(r['cost'] - c['cost']) / c['cost']:+.2e} | {r['iters']}/{c['iters']} | "
                  f"{r['cpu']:.3f} / {c['cpu']:.3f} | {r['cpu'] / max(c['cpu'], 1e-9):.2f} | "
                  f"{r['wall']:.3f} / {c['wall']:.3f} |")
        else:
            print(f"| {name} | {loss} | {threads} | {r['cost']:.6e} | – | – | {r['iters']} | "
                  f"{r['cpu']:.3f} | – | {r['wall']:.3f} |")
    (a.out / "ba_ceres.json").write_text(json.dumps(raw, indent=1))


if __name__ == "__main__":
    main()
