#!/usr/bin/env bash
# Stereo VO drift on simulated 200 m lunar traverses (issue 10): simulates the scene
# bench/scenes/vo_traverse.toml for each seed (about 10-15 min and 0.6 GB per seed on 2 cores;
# an existing data set is reused), then runs `roverloc vo --format sim` with the local BA with
# and without the IMU attitude prior, and frame to frame, and prints the truth scores the
# summary carries (truth_eval: KITTI drift over 100-800 m, ATE after SE(3) alignment).
#   bash bench/vo_sim.sh [SEED ...]        (default seeds 1 2 3; OUT, BIN may be overridden)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${OUT:-$ROOT/target/bench/vo_sim}"
if [ -z "${BIN:-}" ]; then
  cargo build --release --manifest-path "$ROOT/Cargo.toml" -q -p roverloc
  BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/roverloc"
fi
SEEDS=("$@")
[ ${#SEEDS[@]} -gt 0 ] || SEEDS=(1 2 3)
mkdir -p "$OUT"
printf '%-5s %-18s %7s %9s %12s %9s %6s %8s\n' seed method frames lost "drift %" "deg/100m" "ATE m" "fps"
for s in "${SEEDS[@]}"; do
  data="$OUT/seed$s"
  [ -f "$data/dataset.toml" ] || "$BIN" sim --scene "$ROOT/bench/scenes/vo_traverse.toml" \
      --seed "$s" --out "$data" --force > /dev/null
  for cfg in "local-ba --imu" "local-ba" "f2f"; do
    set -- $cfg
    name="${cfg// /}"
    "$BIN" vo "$data" --format sim --mode "$@" --json --out "$OUT/seed$s-$name.txt" \
      > "$OUT/seed$s-$name.json" 2> "$OUT/seed$s-$name.log"
    python3 - "$OUT/seed$s-$name.json" "$s" "$cfg" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
t = d["truth_eval"]
k = t["kitti_drift"] or t["kitti_drift_short"]
print("%-5s %-18s %7d %9d %12.3f %9.3f %6.3f %8.1f" % (sys.argv[2], sys.argv[3], d["frames"],
      d["lost"], k["t_err_pct"], k["r_err_deg_per_100m"], t["ate_se3"]["error_m"]["rmse"],
      d["frames_per_second"]))
PY
  done
done
