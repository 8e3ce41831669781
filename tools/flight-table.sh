#!/usr/bin/env bash
# The held-out flight table of docs/RESULTS.md: for each scene seed, a
# procedural two-season scene and its summer map's embedding field; for each
# flight seed, a smooth and a lawnmower flight over the autumn map; then one
# table of every flight (odometry alone and with Embed Match) against the goal
# of 3 m on smooth and 5 m on lawnmower paths.
#
#   tools/flight-table.sh [OUT_DIR]        # default: cache/flight-table
#
# Environment: FLIGHT_SCENES (scene seeds, default "181 182 183", the newest
# held-out set), FLIGHT_SEEDS (flight seeds, "141 142 143"), FLIGHT_PATHS
# ("smooth lawnmower"), FLIGHT_SIZE_M (scene side, 1200), FLIGHT_LENGTH_KM (2),
# FLIGHT_SPACING_M (20), FLIGHT_ARGS (more `embedmatch fly` options, e.g.
# "--accept-rule rule.json" or "--single-frame"), BIN_DIR (prebuilt binaries to
# use instead of a release build).
#
# Scenes, fields and flights already finished under OUT_DIR are reused (a
# flight counts as finished once it has its summary.json), so an interrupted
# run picks up where it stopped; change FLIGHT_ARGS with a new OUT_DIR. Writes
# OUT_DIR/table.md and prints it; exits 1 if any flight failed (its row says
# so and its log is OUT_DIR/flights/NAME.log).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:-$ROOT/cache/flight-table}"
SCENES="${FLIGHT_SCENES:-181 182 183}"
SEEDS="${FLIGHT_SEEDS:-141 142 143}"
PATHS="${FLIGHT_PATHS:-smooth lawnmower}"
SIZE_M="${FLIGHT_SIZE_M:-1200}"
LENGTH_KM="${FLIGHT_LENGTH_KM:-2}"
SPACING_M="${FLIGHT_SPACING_M:-20}"
read -r -a EXTRA <<<"${FLIGHT_ARGS:-}"

for p in $PATHS; do
    case "$p" in
        smooth | lawnmower) ;;
        *) echo "flight-table: FLIGHT_PATHS: unknown path '$p' (smooth or lawnmower)" >&2; exit 2 ;;
    esac
done
for s in $SCENES $SEEDS; do
    [[ "$s" =~ ^[0-9]+$ ]] || { echo "flight-table: seed '$s' is not a whole number" >&2; exit 2; }
done

if [ -n "${BIN_DIR:-}" ]; then
    BIN="$BIN_DIR"
else
    cargo build --release --quiet --manifest-path "$ROOT/Cargo.toml" --bins
    BIN="$ROOT/target/release"
fi
EMBEDMATCH_BIN="$BIN/embedmatch" "$ROOT/tools/fetch-weights.sh" >/dev/null
# The field's embedder reads its weights from cache/models under the root.
cd "$ROOT"
mkdir -p "$OUT/scenes" "$OUT/fields" "$OUT/flights"

n_scenes=$(wc -w <<<"$SCENES")
n_flights=$((n_scenes * $(wc -w <<<"$SEEDS") * $(wc -w <<<"$PATHS")))
START=$(date +%s)
i=0
for s in $SCENES; do
    scene="$OUT/scenes/s$s"
    field="$OUT/fields/s$s"
    if [ ! -f "$scene/autumn.tif" ]; then
        echo "flight-table: scene $s ($SIZE_M m)" >&2
        rm -rf "$scene"
        "$BIN/embedmatch" synth scene --out "$scene" --size-m "$SIZE_M" --seed "$s" \
            >/dev/null 2>"$OUT/scenes/s$s.log" ||
            { echo "flight-table: synth scene failed (log: $OUT/scenes/s$s.log)" >&2; exit 1; }
    fi
    if [ ! -f "$field/region.json" ]; then
        echo "flight-table: field of scene $s" >&2
        rm -rf "$field"
        "$BIN/embedmatch-prep" "$scene/summer.tif" --out "$field" >/dev/null 2>"$OUT/fields/s$s.log" ||
            { echo "flight-table: embedmatch-prep failed (log: $OUT/fields/s$s.log)" >&2; exit 1; }
    fi
    for f in $SEEDS; do
        for p in $PATHS; do
            i=$((i + 1))
            name="$s-$f-$p"
            dir="$OUT/flights/$name"
            [ -f "$dir/summary.json" ] && continue
            echo "flight-table: flight $i of $n_flights: scene $s, seed $f, $p ($(($(date +%s) - START)) s)" >&2
            rm -rf "$dir"
            "$BIN/embedmatch" fly --field "$field" --drone-raster "$scene/autumn.tif" \
                --length-km "$LENGTH_KM" --spacing-m "$SPACING_M" --path "$p" --seed "$f" \
                "${EXTRA[@]}" --out "$dir" >"$OUT/flights/$name.log" 2>&1 ||
                echo "flight-table: flight $name failed (log: $OUT/flights/$name.log)" >&2
        done
    done
done

python3 - "$OUT" "$SCENES" "$SEEDS" "$PATHS" "${FLIGHT_ARGS:-}" <<'EOF'
import json, os, sys

out, scenes, seeds, paths, extra = sys.argv[1:]
goal_m = {"smooth": 3.0, "lawnmower": 5.0}
rows, failed, met, total = [], 0, {}, {}
for path in paths.split():
    for s in scenes.split():
        for f in seeds.split():
            name = f"{s}-{f}-{path}"
            try:
                with open(os.path.join(out, "flights", name, "summary.json")) as fh:
                    j = json.load(fh)
            except (OSError, ValueError):
                failed += 1
                rows.append(f"| {s} | {f} | {path} | failed | | | | | | |")
                continue
            ok = j["em_max_error_m"] <= goal_m[path]
            met[path] = met.get(path, 0) + ok
            total[path] = total.get(path, 0) + 1
            rows.append(
                f"| {s} | {f} | {path} | {j['vo_max_error_m']:.1f} m | {j['em_max_error_m']:.1f} m "
                f"| {j['em_final_error_m']:.1f} m | {j['accepted_fixes']} ({j['accepted_by_sequence']} / {j.get('accepted_by_stack', 0)}) "
                f"| {j['wrong_accepted_fixes']} | {j['odometry_lost']} | {'yes' if ok else 'no'} |"
            )
lines = [
    f"Scenes {scenes}, flight seeds {seeds}" + (f", `fly {extra}`" if extra else "") + ":",
    "",
    "| scene | flight | path | odometry alone: max | max | final | accepted (by sequence / by stack) | wrong accepted | odometry lost | within goal |",
    "|---|---|---|---|---|---|---|---|---|---|",
    *rows,
    "",
    "Within the goal (3 m smooth, 5 m lawnmower): "
    + ", ".join(f"{path} {met.get(path, 0)} of {total.get(path, 0)}" for path in paths.split())
    + (f"; {failed} flights failed" if failed else ""),
]
text = "\n".join(lines) + "\n"
tmp = os.path.join(out, "table.md.tmp")
with open(tmp, "w") as fh:
    fh.write(text)
os.replace(tmp, os.path.join(out, "table.md"))
print(text, end="")
sys.exit(1 if failed else 0)
EOF
