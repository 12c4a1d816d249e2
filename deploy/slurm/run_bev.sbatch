#!/bin/bash
# One run_bev shard per Slurm array task: task K of an array 0..N-1 runs `--shard K/N` into
# $BEV_OUT/K (docs/scale_out.md "Slurm"). Usually submitted by deploy/slurm/submit.sh:
#
#   BEV_INPUT=SET BEV_OUT=OUT BEV_SHARDS=4 sbatch --array=0-3 deploy/slurm/run_bev.sbatch
#
# Environment (sbatch exports the submitter's environment):
#   BEV_INPUT     the set (a Cam2BEV split folder: front/ rear/ left/ right/ [bev+occlusion/])
#   BEV_OUT       output root: task K writes BEV_OUT/K
#   BEV_SHARDS    N; defaults to the array's size, which is only right for a whole array 0..N-1
#                 (a re-submitted single task, `--array=2`, must keep the original N)
#   BEVRT_BIN     folder holding run_bev                      [$SLURM_SUBMIT_DIR/target/release/examples]
#   BEV_ARGS      further run_bev options, the same for every shard (`--no-panels --model F`)
#
# Every task runs with --resume, so a task that was killed, preempted or requeued keeps the
# frames it had completed and redoes only the rest (--requeue lets Slurm restart it).
#SBATCH --job-name=run_bev
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --cpus-per-task=1
set -euo pipefail

: "${SLURM_ARRAY_TASK_ID:?run_bev.sbatch is a job array script: submit it with sbatch --array=0-(N-1)}"
: "${BEV_INPUT:?set BEV_INPUT to the input set}"
: "${BEV_OUT:?set BEV_OUT to the output root}"

K=$SLURM_ARRAY_TASK_ID
if [[ -n "${BEV_SHARDS:-}" ]]; then
    N=$BEV_SHARDS
elif [[ "${SLURM_ARRAY_TASK_MIN:-}" == 0 && $((SLURM_ARRAY_TASK_MAX + 1)) == "${SLURM_ARRAY_TASK_COUNT:-}" ]]; then
    N=$SLURM_ARRAY_TASK_COUNT
else
    # A partial array (a re-run of some tasks) cannot tell N: guessing would reshuffle frames.
    echo "run_bev.sbatch: array ${SLURM_ARRAY_TASK_MIN:-?}-${SLURM_ARRAY_TASK_MAX:-?} is not 0..N-1: set BEV_SHARDS=N" >&2
    exit 1
fi
BIN=${BEVRT_BIN:-${SLURM_SUBMIT_DIR:-.}/target/release/examples}

echo "run_bev.sbatch: job ${SLURM_ARRAY_JOB_ID:-?}_$K (restart ${SLURM_RESTART_COUNT:-0}) on $(hostname): shard $K/$N -> $BEV_OUT/$K"
# BEV_ARGS is split into words on purpose (several options).
# shellcheck disable=SC2086
exec "$BIN/run_bev" --input "$BEV_INPUT" --out "$BEV_OUT/$K" --shard "$K/$N" --resume -q ${BEV_ARGS:-}
