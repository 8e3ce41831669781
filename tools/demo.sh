#!/usr/bin/env bash
# The end-to-end demo on the built-in defaults: fetch the EfficientNet-Lite0
# weights if absent, generate a two-season procedural scene, prepare the
# summer map's embedding field, fly 3 km over the autumn map (odometry alone vs
# with Embed Match), evaluate alignment on rendered frames against the classical
# baselines, draw the paper's figures, and print a short summary.
#
#   tools/demo.sh [OUT_DIR]        # default: cache/demo
#
# Environment: DEMO_SIZE_M (scene side, default 1000), DEMO_LENGTH_KM (3),
# DEMO_FRAMES (evaluation frames, 60), DEMO_SEED (1), PIP (python3 -m pip, for
# the weights). The baselines' OpenCV goes into cache/venv (tools/setup-baselines.sh).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:-$ROOT/cache/demo}"
SIZE_M="${DEMO_SIZE_M:-1000}"
LENGTH_KM="${DEMO_LENGTH_KM:-3}"
FRAMES="${DEMO_FRAMES:-60}"
SEED="${DEMO_SEED:-1}"
START=$(date +%s)

stage() { echo; echo "== $* ($(( $(date +%s) - START )) s)"; }

stage "building (release)"
cargo build --release --quiet --manifest-path "$ROOT/Cargo.toml" --bins
BIN="$ROOT/target/release"
export EMBEDMATCH_BIN="$BIN/embedmatch"

stage "weights"
"$ROOT/tools/fetch-weights.sh"

mkdir -p "$OUT"
SCENE="$OUT/scene"
stage "scene: ${SIZE_M} m, seed $SEED"
"$BIN/embedmatch" synth scene --out "$SCENE" --size-m "$SIZE_M" --seed "$SEED"

stage "prep: embedding field of the summer map"
rm -rf "$OUT/field"
"$BIN/embedmatch-prep" "$SCENE/summer.tif" --out "$OUT/field"

stage "fly: ${LENGTH_KM} km over the autumn map"
"$BIN/embedmatch" fly --field "$OUT/field" --drone-raster "$SCENE/autumn.tif" \
    --length-km "$LENGTH_KM" --path smooth --seed "$SEED" --out "$OUT/fly"

BASELINES=()
if EMBEDMATCH_PYTHON="$("$ROOT/tools/setup-baselines.sh")"; then
    export EMBEDMATCH_PYTHON
    BASELINES=(--baselines --map-raster "$SCENE/summer.tif")
else
    echo "demo: OpenCV unavailable (tools/setup-baselines.sh failed): evaluating without the baselines" >&2
fi
stage "eval: $FRAMES frames, paper / adam / search${BASELINES:+ and the baselines}"
"$BIN/embedmatch" eval --field "$OUT/field" --drone-raster "$SCENE/autumn.tif" \
    --frames "$FRAMES" --seed "$SEED" --refine-scale 0.05 "${BASELINES[@]}" --out "$OUT/eval"

stage "figures"
"$BIN/embedmatch" figures --field "$OUT/field" --drone-raster "$SCENE/autumn.tif" \
    --map-raster "$SCENE/summer.tif" --flight "$OUT/fly" --seed "$SEED" --out "$OUT/figures"

stage "summary"
python3 - "$OUT" <<'EOF'
import json, sys
out = sys.argv[1]
s = json.load(open(f"{out}/fly/summary.json"))
print(f"embedder {s['embedder']}, method {s['method']}")
print(f"flight: {s['frames']} frames over {s['distance_m'] / 1000:.2f} km")
print(f"  odometry alone: max error {s['vo_max_error_m']:.1f} m, final {s['vo_final_error_m']:.1f} m")
print(f"  with Embed Match: max error {s['em_max_error_m']:.2f} m, final {s['em_final_error_m']:.2f} m,"
      f" {s['accepted_fixes']} fixes accepted ({s['wrong_accepted_fixes']} wrong)")
t = s["median_timings_ms"]
print(f"  median per fix: rectify {t['rectify']:.1f} ms, embed {t['embed']:.1f} ms, align {t['align']:.1f} ms")
print()
print(open(f"{out}/eval/table.md").read())
print(f"figures in {out}/figures")
EOF
echo "demo finished in $(( $(date +%s) - START )) s"
