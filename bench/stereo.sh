#!/usr/bin/env bash
# Dense stereo: roverloc's semi-global matcher vs OpenCV StereoSGBM on the DEV pairs with
# ground truth, timed and scored by the shared stereo harness in the same session.
#   bash bench/stereo.sh            (VENV, PEERS, DATA may be overridden)
# Needs a venv with numpy + OpenCV: bash ../shared/bench/stereo/setup.sh "$VENV"
# (or the geometry venv, which has the same versions). Writes under target/bench/stereo/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
H="$ROOT/../shared/bench/stereo"
DATA="${DATA:-$ROOT/../shared/data/stereo}"
VENV="${VENV:-$ROOT/../venv-stereo}"
[ -x "$VENV/bin/python" ] || VENV="$ROOT/../venv-geometry"
PY="$VENV/bin/python"
PEERS="${PEERS:-SGBM_3WAY}"
OUT="$ROOT/target/bench/stereo"
mkdir -p "$OUT"
cargo build --release --manifest-path "$ROOT/Cargo.toml" -q -p roverloc
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/roverloc"
# Peers first, then roverloc (filled, the default, and sparse), one session.
"$PY" "$H/run_peers.py" --data "$DATA" --out "$OUT/peers" --methods "$PEERS" \
  --json "$OUT/peers.json" --md "$OUT/peers.md" > "$OUT/peers.log"
"$BIN" bench stereo --data "$DATA" --out "$OUT/sgm" > "$OUT/sgm.log"
"$BIN" bench stereo --data "$DATA" --out "$OUT/sgm-nofill" --no-fill > "$OUT/sgm-nofill.log"
for m in sgm sgm-nofill; do
  "$PY" "$H/score_dir.py" --data "$DATA" --results "$OUT/$m" --method "roverloc-$m" \
    --timings "$OUT/$m/times.json" --md "$OUT/$m.md" --json "$OUT/$m.json" > /dev/null
done
"$PY" "$ROOT/bench/stereo_summary.py" "$OUT" "$PEERS"
echo "per-pair rows: $OUT/sgm.md $OUT/sgm-nofill.md $OUT/peers.md; summary: $OUT/summary.md"
