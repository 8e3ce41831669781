#!/usr/bin/env bash
# One shard of a sharded embedmatch-prep run, as a task of a Slurm job array:
# task K of an array of N writes shard K/N of the region into the shared --out.
#
#   sbatch --array=0-$((N-1)) tools/slurm/prep.sbatch RASTER... --out DIR [PREP OPTIONS]
#
# (tools/slurm/submit.sh submits the array and the finish job after it.) Every
# task gets the same arguments; the shard comes from the array. `--resume` lets a
# task that Slurm requeues (a node lost, a preemption) continue its own tiles
# instead of refusing them. The prep binary is $EMBEDMATCH_PREP, else
# embedmatch-prep on the PATH.
#SBATCH --job-name=embedmatch-prep
#SBATCH --cpus-per-task=2
#SBATCH --requeue
#SBATCH --output=embedmatch-prep-%A_%a.out
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?submit as a job array: sbatch --array=0-N-1 prep.sbatch ...}"
count="${SLURM_ARRAY_TASK_COUNT:-$((SLURM_ARRAY_TASK_MAX + 1))}"
if [ "${SLURM_ARRAY_TASK_MIN:-0}" != 0 ] || [ "$count" != "$((SLURM_ARRAY_TASK_MAX + 1))" ]; then
    echo "prep.sbatch: the array must be 0-$((count - 1)) with no gaps (got ${SLURM_ARRAY_TASK_MIN:-?}-${SLURM_ARRAY_TASK_MAX:-?}, $count tasks)" >&2
    exit 2
fi
# Slurm's task/none plugin does not confine a task to its CPUs: size the model's
# thread pool to the allocation rather than to the whole node.
if [ -n "${SLURM_CPUS_PER_TASK:-}" ]; then
    export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-$SLURM_CPUS_PER_TASK}"
fi
exec "${EMBEDMATCH_PREP:-embedmatch-prep}" "$@" --shard "$SLURM_ARRAY_TASK_ID/$count" --resume
