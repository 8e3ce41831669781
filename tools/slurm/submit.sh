#!/usr/bin/env bash
# Submits a sharded embedmatch-prep run to Slurm: an array of N shard tasks and a
# finish job that runs once every task succeeded (afterok). Prints the two job ids.
#
#   tools/slurm/submit.sh N DIR RASTER... [PREP OPTIONS] [-- SBATCH OPTIONS]
#
# DIR must be on a file system every node sees. Extra sbatch options (partition,
# account, time limit) go after `--` and apply to both jobs. See docs/SHARDED_PREP.md.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
[ $# -ge 3 ] || { echo "usage: $0 N DIR RASTER... [PREP OPTIONS] [-- SBATCH OPTIONS]" >&2; exit 2; }
n="$1"; dir="$2"; shift 2
case "$n" in ''|*[!0-9]*) echo "submit.sh: N must be a whole number, not $n" >&2; exit 2;; esac
[ "$n" -ge 1 ] || { echo "submit.sh: N must be at least 1" >&2; exit 2; }
prep_args=(); sbatch_args=()
while [ $# -gt 0 ]; do
    if [ "$1" = "--" ]; then shift; sbatch_args=("$@"); break; fi
    prep_args+=("$1"); shift
done
# The tasks' logs go beside the region, not into it: a shard joins only a
# directory that holds nothing but the run.
logs="${dir%/}.slurm-logs"
mkdir -p "$dir" "$logs"
array=$(sbatch --parsable --array="0-$((n - 1))" --output="$logs/prep-%A_%a.out" \
    "${sbatch_args[@]}" "$HERE/prep.sbatch" "${prep_args[@]}" --out "$dir")
array="${array%%;*}"
finish=$(sbatch --parsable --dependency="afterok:$array" --kill-on-invalid-dep=yes \
    --output="$logs/finish-%j.out" "${sbatch_args[@]}" "$HERE/finish.sbatch" "$dir")
echo "$array ${finish%%;*}"
