#!/usr/bin/env bash
# The appearance-domain suite of docs/CONFIDENCE.md: makes the procedural scenes
# and the fields (cached under OUT/), writes OUT/suite.json and runs
# `embedmatch eval-suite` on it.
#
#   tools/domain-suite.sh [OUT_DIR]      # default: cache/domain-suite
#
# Environment: SUITE_SEEDS (procedural scene seeds, default "21 22 23 24"),
# SUITE_FRAMES (correct-prior frames per domain, 60), SUITE_FRAME_SEED (7),
# SUITE_SIZE_M (scene side, 600), WILDNAV_DIR (the real tiles; default
# ../shared/data/wildnav-tiles beside the checkout; their domains are left out
# when absent, with a line saying so), BIN_DIR (prebuilt binaries to use instead
# of a release build), SUITE_BASELINES (1, the default: also run the baselines
# of tools/baselines.py on every domain, OpenCV in cache/venv from
# tools/setup-baselines.sh and the learned peers where tools/setup-peers.sh has
# run; 0: without them).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:-$ROOT/cache/domain-suite}"
SEEDS="${SUITE_SEEDS:-21 22 23 24}"
FRAMES="${SUITE_FRAMES:-60}"
FRAME_SEED="${SUITE_FRAME_SEED:-7}"
SIZE_M="${SUITE_SIZE_M:-600}"
WILDNAV="${WILDNAV_DIR:-$ROOT/../shared/data/wildnav-tiles}"

if [ -n "${BIN_DIR:-}" ]; then
    BIN="$BIN_DIR"
else
    cargo build --release --quiet --manifest-path "$ROOT/Cargo.toml" --bins
    BIN="$ROOT/target/release"
fi
"$ROOT/tools/fetch-weights.sh" >/dev/null
mkdir -p "$OUT/scenes" "$OUT/fields"

prep() { # raster... -- field
    local field="${!#}"
    if [ ! -f "$field/region.json" ]; then
        rm -rf "$field"
        "$BIN/embedmatch-prep" "${@:1:$#-1}" --out "$field" >/dev/null
    fi
}

DOMAINS=()
for s in $SEEDS; do
    scene="$OUT/scenes/s$s"
    [ -f "$scene/autumn.tif" ] || "$BIN/embedmatch" synth scene --out "$scene" --size-m "$SIZE_M" --seed "$s" >/dev/null
    prep "$scene/summer.tif" "$OUT/fields/s$s-summer"
    prep "$scene/autumn.tif" "$OUT/fields/s$s-autumn"
    DOMAINS+=("{\"name\": \"scene $s, summer map, autumn frames\", \"field\": \"fields/s$s-summer\", \"drone_raster\": \"scenes/s$s/autumn.tif\", \"map_raster\": [\"scenes/s$s/summer.tif\"]}")
    DOMAINS+=("{\"name\": \"scene $s, autumn map, summer frames\", \"field\": \"fields/s$s-autumn\", \"drone_raster\": \"scenes/s$s/summer.tif\", \"map_raster\": [\"scenes/s$s/autumn.tif\"]}")
done
first="${SEEDS%% *}"
DOMAINS+=("{\"name\": \"scene $first, oblique 15-30 deg\", \"field\": \"fields/s$first-summer\", \"drone_raster\": \"scenes/s$first/autumn.tif\", \"map_raster\": [\"scenes/s$first/summer.tif\"], \"tilt_deg\": 30, \"min_tilt_deg\": 15}")

if ls "$WILDNAV"/sat_map_*.png >/dev/null 2>&1; then
    tiles=("$WILDNAV"/sat_map_*.png)
    prep "${tiles[@]}" --crs EPSG:4326 "$OUT/fields/wildnav"
    list=$(printf '"%s", ' "${tiles[@]}")
    list="[${list%, }]"
    w() { DOMAINS+=("{\"name\": \"$1\", \"field\": \"fields/wildnav\", \"drone_raster\": $list, \"map_raster\": $list, \"crs\": \"EPSG:4326\", $2}"); }
    w "tiles, another camera and day" '"appearance": {"kind": "radiometric", "strength": 1.0}'
    w "tiles, another season" '"appearance": {"kind": "season", "strength": 1.0}'
    w "tiles, oblique 15-30 deg, camera change" '"tilt_deg": 30, "min_tilt_deg": 15, "appearance": {"kind": "radiometric", "strength": 0.5}'
    w "tiles, 40 m frames" '"altitude_m": 62.5, "tilt_deg": 5, "prior_max_m": 19.2, "appearance": {"kind": "radiometric", "strength": 0.5}'
    w "tiles, 200 m frames" '"altitude_m": 312.5, "tilt_deg": 5, "prior_max_m": 19.2, "appearance": {"kind": "radiometric", "strength": 0.5}'
else
    echo "domain-suite: no wildnav tiles at $WILDNAV: their five domains are left out" >&2
fi

{
    echo "{\"format\": \"embedmatch-suite\", \"version\": 1,"
    echo " \"defaults\": {\"frames\": $FRAMES, \"wrong_prior_share\": 0.25, \"seed\": $FRAME_SEED, \"refine_scale\": 0.05},"
    echo " \"domains\": ["
    for i in "${!DOMAINS[@]}"; do
        sep=","; [ "$i" -eq $(( ${#DOMAINS[@]} - 1 )) ] && sep=""
        echo "  ${DOMAINS[$i]}$sep"
    done
    echo " ]}"
} > "$OUT/suite.json"

BASELINES=()
if [ "${SUITE_BASELINES:-1}" != 0 ]; then
    if EMBEDMATCH_PYTHON="$("$ROOT/tools/setup-baselines.sh")"; then
        export EMBEDMATCH_PYTHON
        BASELINES=(--baselines)
    else
        echo "domain-suite: OpenCV unavailable (tools/setup-baselines.sh failed): running without the baselines" >&2
    fi
fi
"$BIN/embedmatch" eval-suite "$OUT/suite.json" --out "$OUT/results" "${BASELINES[@]}"
