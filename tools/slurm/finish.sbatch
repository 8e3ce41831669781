#!/usr/bin/env bash
# The last step of a sharded embedmatch-prep run: checks every shard and writes
# region.json. Submitted after the array with --dependency=afterok:ARRAY_JOB_ID.
#
#   sbatch --dependency=afterok:JOBID tools/slurm/finish.sbatch DIR
#SBATCH --job-name=embedmatch-prep-finish
#SBATCH --cpus-per-task=1
#SBATCH --output=embedmatch-prep-finish-%j.out
set -euo pipefail
: "${1:?usage: finish.sbatch DIR}"
exec "${EMBEDMATCH_PREP:-embedmatch-prep}" --finish "$1"
