#!/bin/bash
# Merges the N shard folders of a run_bev.sbatch array into $BEV_OUT/merged (metrics.json and
# summary.json; the PNGs stay in the shard folders). Submitted with a dependency on the array:
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID deploy/slurm/merge_bev.sbatch
#
# Environment: BEV_INPUT, BEV_OUT, BEV_SHARDS (required here: the merge has no array to ask),
# BEVRT_BIN, as for run_bev.sbatch. With --input, merge_bev names every frame of the set that
# no shard holds and exits 2.
#
# afterok: a shard that failed (or was cancelled) makes the dependency unsatisfiable; the merge
# is then cancelled rather than left pending forever. Re-run that shard (it resumes) and
# submit the merge again.
#SBATCH --job-name=merge_bev
#SBATCH --kill-on-invalid-dep=yes
#SBATCH --cpus-per-task=1
set -euo pipefail

: "${BEV_INPUT:?set BEV_INPUT to the input set}"
: "${BEV_OUT:?set BEV_OUT to the output root}"
: "${BEV_SHARDS:?set BEV_SHARDS to the number of shards N}"
BIN=${BEVRT_BIN:-${SLURM_SUBMIT_DIR:-.}/target/release/examples}

shards=()
for ((k = 0; k < BEV_SHARDS; k++)); do
    shards+=("$BEV_OUT/$k")
done
echo "merge_bev.sbatch: job ${SLURM_JOB_ID:-?}: ${#shards[@]} shards -> $BEV_OUT/merged"
# --force: a re-submitted merge overwrites the previous merged files.
exec "$BIN/merge_bev" "${shards[@]}" --out "$BEV_OUT/merged" --input "$BEV_INPUT" --force
