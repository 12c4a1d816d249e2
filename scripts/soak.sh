#!/usr/bin/env bash
# Soak (issue 18, docs/reliability.md "Soak"): FRAMES frames through one Session and through
# one run_bev run over a generated set (make_dataset), looped; RSS, the GPU context's
# buffers / pipelines created and frame times sampled during each. Writes into OUT (which must
# not exist): session.json / run_bev.json (the verdict lines), *.jsonl (the samples), load.txt.
#
#   scripts/soak.sh [OUT]                       # OUT defaults to /tmp/bevrt-soak-<pid>
#   FRAMES=500 scripts/soak.sh /tmp/soak-short  # a short run while developing
#   SESSION_MODEL=weights/bev_unetxst.onnx RUN_BEV_MODEL=weights/bev_unetxst.onnx scripts/soak.sh
#
# Exit status: 0 when both soaks pass (after warm-up RSS grew <= 1 MiB, no GPU buffer or
# pipeline created), 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-/tmp/bevrt-soak-$$}
frames=${FRAMES:-10000}
warmup=${WARMUP:-200}
set_frames=${SET_FRAMES:-20}
session_model=${SESSION_MODEL:-tests/fixtures/golden/unetxst_tiny.onnx}
run_bev_model=${RUN_BEV_MODEL:-tests/fixtures/run_bev/warp_net.onnx}
threads=${THREADS:-2}
if [ -e "$out" ]; then
    echo "soak: $out exists; give a new folder" >&2
    exit 1
fi
mkdir -p "$out"
cargo build --release --example soak --example make_dataset
bin=target/release/examples
"$bin/make_dataset" --out "$out/data" --frames "$set_frames" --seed 1818 --split 0,0,1 >/dev/null
{
    echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg) cores $(nproc)"
    echo "frames $frames warmup $warmup set_frames $set_frames threads $threads"
    echo "session_model $session_model run_bev_model $run_bev_model"
} >"$out/load.txt"
status=0
"$bin/soak" --frames "$frames" --warmup "$warmup" --samples "$out/session.jsonl" \
    session --model "$session_model" | tee "$out/session.json" || status=1
echo "session done $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)" >>"$out/load.txt"
"$bin/soak" --frames "$frames" --warmup "$warmup" --samples "$out/run_bev.jsonl" \
    run-bev --set "$out/data/test" --model "$run_bev_model" --work "$out/run_bev" \
    --threads "$threads" | tee "$out/run_bev.json" || status=1
echo "run_bev done $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)" >>"$out/load.txt"
exit $status
