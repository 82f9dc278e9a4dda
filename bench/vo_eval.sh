#!/usr/bin/env bash
# `roverloc eval` against the shared reference scorer (../shared/bench/vo/score.sh: evo 1.38 for
# ATE/RPE, the KITTI devkit definition for the drift) on every GT/estimate pair of
# ../shared/data/vo/trajectories, with and without Sim(3) alignment of the relative metrics.
# Prints the largest relative difference per metric over all pairs.
#   bash bench/vo_eval.sh                 (VO_VENV, BIN, DATA may be overridden)
# Needs the venv of ../shared/bench/vo/README.md:
#   python3 -m venv ../venv-vo && ../venv-vo/bin/pip install evo numpy scipy
# Writes the JSON of both tools under target/bench/vo_eval/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export VO_VENV="${VO_VENV:-$ROOT/../venv-vo}"
DATA="${DATA:-$ROOT/../shared/data/vo/trajectories}"
if [ -z "${BIN:-}" ]; then
  cargo build --release --manifest-path "$ROOT/Cargo.toml" -q -p roverloc
  BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/roverloc"
fi
exec "$VO_VENV/bin/python" "$ROOT/bench/vo_eval.py" --bin "$BIN" --data "$DATA" \
  --score "$ROOT/../shared/bench/vo/score.sh" --out "$ROOT/target/bench/vo_eval" "$@"
