#!/usr/bin/env bash
# `roverloc laser` on the CARMEN logs of ../shared/data/laser (Intel, MIT CSAIL), scored by the
# shared relation metric (../shared/bench/laser/metric.py, Kümmerle et al. 2009), in four
# configurations: with the odometry prior, without (--no-odometry), and both with
# --loop-closure. Prints one Markdown row per log and configuration (the README table) and
# the split by relation duration.
#   bash bench/laser.sh            (LASER_VENV, BIN, DATA may be overridden)
# Needs a Python with numpy for metric.py:
#   python3 -m venv ../venv-laser && ../venv-laser/bin/pip install numpy
# Writes trajectories, maps and JSON under target/bench/laser/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${LASER_VENV:-$ROOT/../venv-laser}"
DATA="${DATA:-$ROOT/../shared/data/laser}"
METRIC="$ROOT/../shared/bench/laser/metric.py"
OUT="$ROOT/target/bench/laser"
mkdir -p "$OUT"
if [ -z "${BIN:-}" ]; then
  cargo build --release --manifest-path "$ROOT/Cargo.toml" -q -p roverloc
  BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/roverloc"
fi
echo "| log | configuration | abs trans [m] | abs rot [deg] | max trans [m] | RTF (CPU, 1 thread) | metric.py abs trans [m] |"
echo "|---|---|---|---|---|---|---|"
for log in intel mit-csail; do
  for cfg in "odometry prior:" "no odometry:--no-odometry" "odometry prior + loop closure:--loop-closure" \
             "no odometry + loop closure:--no-odometry --loop-closure"; do
    name="${cfg%%:*}"; flags="${cfg#*:}"; tag="$log-$(echo "$name" | tr -c 'a-z' '_')"
    # shellcheck disable=SC2086
    "$BIN" laser "$DATA/$log.clf.xz" --out "$OUT/$tag.txt" --relations "$DATA/$log.relations" \
      $flags --json > "$OUT/$tag.json"
    ref=$("$VENV/bin/python" "$METRIC" "$OUT/$tag.txt" "$DATA/$log.relations" --split 2,60 \
      | tee "$OUT/$tag.metric.txt" | awk '/^translational abs/ {print $4}')
    "$VENV/bin/python" - "$OUT/$tag.json" "$log" "$name" "$ref" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); m = d["metric"]
print(f"| {sys.argv[2]} | {sys.argv[3]} | {m['trans_abs_mean']:.4f} ± {m['trans_abs_std']:.4f} | "
      f"{m['rot_abs_mean_deg']:.3f} ± {m['rot_abs_std_deg']:.3f} | {m['trans_max']:.3f} | "
      f"{d['real_time_factor']:.0f} | {sys.argv[4]} |")
PY
  done
done
echo
for f in "$OUT"/*.metric.txt; do echo "$(basename "$f" .metric.txt):"; grep "t_j-t_i" "$f"; done
