#!/bin/bash
# Submits a sharded run_bev job: an array of N run_bev shards and a merge job that waits for
# all of them (afterok). Prints "ARRAY_JOB_ID MERGE_JOB_ID" on stdout.
#
#   deploy/slurm/submit.sh SET OUT N [sbatch options ...]
#
# SET and OUT must be on a file system every node sees. BEV_ARGS (further run_bev options)
# and BEVRT_BIN (the folder holding run_bev and merge_bev; default this checkout's
# target/release/examples) are passed through. Logs go to OUT/logs/.
set -euo pipefail

if [[ $# -lt 3 ]]; then
    echo "usage: $0 SET OUT N [sbatch options ...]" >&2
    exit 1
fi
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
set_dir=$(realpath "$1")
out=$(realpath -m "$2")
n=$3
shift 3
if ! [[ "$n" =~ ^[1-9][0-9]*$ ]]; then
    echo "$0: N must be a whole number >= 1, got \`$n\`" >&2
    exit 1
fi
mkdir -p "$out/logs"
export BEV_INPUT="$set_dir" BEV_OUT="$out" BEV_SHARDS="$n"
export BEVRT_BIN="${BEVRT_BIN:-$root/target/release/examples}"

array=$(sbatch --parsable --array="0-$((n - 1))" --output="$out/logs/run_bev_%A_%a.log" \
    "$@" "$here/run_bev.sbatch")
array=${array%%;*} # --parsable prints "id;cluster" on multi-cluster setups
merge=$(sbatch --parsable --dependency="afterok:$array" --output="$out/logs/merge_bev_%j.log" \
    "$@" "$here/merge_bev.sbatch")
merge=${merge%%;*}
echo "$array $merge"
