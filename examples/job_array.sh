#!/usr/bin/env bash
# Style a whole library as a job array: task I of N styles the I-th of N deterministic slices of the
# folder and writes its own JSON report; a task run again skips the outputs it already wrote.
#
#   sbatch --array=1-100 --cpus-per-task=2 examples/job_array.sh takes/ styled/ old
#   # any other scheduler, or a plain loop: TASK=3 COUNT=100 examples/job_array.sh takes/ styled/ old
#   # when every task is done:
#   msxfer report merge styled/.reports/*.json -o styled/summary.json
#
# STYLE is a named style of the checkpoint (msxfer styles) or a .bvh clip / folder of clips.
set -euo pipefail
if [ $# -ne 3 ]; then
    echo "usage: $0 INPUT_DIR OUTPUT_DIR STYLE" >&2
    exit 2
fi
in=$1 out=$2 style=$3
if [ -n "${SLURM_ARRAY_TASK_ID:-}" ]; then  # Slurm numbers tasks from --array's first index
    task=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-1} + 1))
    count=${SLURM_ARRAY_TASK_COUNT:?}
else
    task=${TASK:?set TASK (1..COUNT) or run under a Slurm array}
    count=${COUNT:?set COUNT, the number of tasks}
fi
if [ -e "$style" ]; then style_args=("$style"); else style_args=(--style "$style"); fi
mkdir -p "$out/.reports"
# one report per run (a rerun's report lists as skipped what an earlier run wrote; merge keeps both)
report="$out/.reports/shard-$task-of-$count-$(date -u +%Y%m%dT%H%M%S)-$$.json"
# the report is written whole or not at all, even when some file fails (exit status 1)
status=0
msxfer transfer "$in" "${style_args[@]}" -o "$out" --shard "$task/$count" \
    --jobs "${SLURM_CPUS_PER_TASK:-1}" --json > "$report.part" || status=$?
mv "$report.part" "$report"
exit $status
