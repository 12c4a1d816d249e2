#!/usr/bin/env bash
# End to end: dataset -> train -> export -> test-split evaluation (see README.md).
#   training/run_all.sh [DATA_DIR]          env: FRAMES SEED TEST_SEED NAME BUDGET_MIN SIZE PY TRAIN_ARGS
# TRAIN_ARGS is passed to train.py, e.g. "--in-factor 2 --ipm-skip" for the shipped architecture.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
DATA="${1:-/work/data/train_set}"
FRAMES="${FRAMES:-1200}"; SEED="${SEED:-1001}"; TEST_SEED="${TEST_SEED:-4242}"
NAME="${NAME:-main}"; BUDGET_MIN="${BUDGET_MIN:-95}"; SIZE="${SIZE:-64x128}"
PY="${PY:-/work/venv/bin/python}"
cd "$REPO"
[ -d "$DATA/train" ] || cargo run --release --example make_dataset -- --out "$DATA" --frames "$FRAMES" --seed "$SEED"
[ -d "$DATA-test/test" ] || cargo run --release --example make_dataset -- --out "$DATA-test" --frames 80 --seed "$TEST_SEED" --split 0,0,1
RESUME=""; [ -f "training/runs/$NAME/ckpt.pt" ] && RESUME="--resume"
"$PY" training/train.py --data "$DATA" --name "$NAME" --size "$SIZE" --budget-min "$BUDGET_MIN" $RESUME ${TRAIN_ARGS:-}
"$PY" training/export.py --ckpt "training/runs/$NAME/best.pt" --out weights/bev_unetxst.onnx
cargo run --release --example ipm -- --rig rigs/cam2bev_1_FRLR --input "$DATA-test/test" --out "$DATA-test/ipm_$SIZE" --size "$SIZE" --force
"$PY" training/evaluate.py --data "$DATA-test/test" --model weights/bev_unetxst.onnx --ipm-dir "$DATA-test/ipm_$SIZE"
