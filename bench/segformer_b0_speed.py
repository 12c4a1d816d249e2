"""SegFormer-B0 (random weights, 19 classes) at 512x1024: frame latency of the project's runtime
(`run_onnx --bench`) next to onnxruntime CPU (2 threads), alternating in one run (issue 9).

    cargo build --release --example run_onnx
    /work/venv/bin/python bench/segformer_b0_speed.py [--rounds 2] [--runs 2]
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "training"))
import segformer_fixtures as sf  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/segformer_b0_512x1024")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--runs", type=int, default=2, help="timed runs per round and runtime")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    sf.CASES["b0_512x1024"] = dict(size=(512, 1024), config=dict(sf.CASES["b0_256x512"]["config"], num_labels=19))
    model = os.path.join(a.out, "model.onnx")
    if not os.path.exists(model):
        sf.export("b0_512x1024", "legacy", model)
    x = np.random.default_rng(0).standard_normal((1, 3, 512, 1024)).astype(np.float32)
    np.save(os.path.join(a.out, "pixel_values.npy"), x)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 2
    sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    sess.run(None, {"pixel_values": x})
    exe = os.path.join(ROOT, "target", "release", "examples", "run_onnx")
    ours, theirs = [], []
    for _ in range(a.rounds):
        for _ in range(a.runs):
            t = time.perf_counter()
            sess.run(None, {"pixel_values": x})
            theirs.append((time.perf_counter() - t) * 1e3)
        r = subprocess.run(
            [exe, model, "--input", f"pixel_values={a.out}/pixel_values.npy", "--output-dir", a.out, "--bench", str(a.runs)],
            capture_output=True, text=True, check=True,
        )
        ours.append(json.loads(r.stdout.strip().splitlines()[-1])["median_ms"])
    ref = sess.run(None, {"pixel_values": x})[0]
    got = np.load(os.path.join(a.out, "logits.npy"))
    rel = float(np.abs(got - ref).max() / np.abs(ref).max())
    o, t = float(np.median(ours)), float(np.median(theirs))
    print(f"| SegFormer-B0 512x1024 | {o:.0f} | {t:.0f} | {o / t:.1f}x | {rel:.1e} |")


if __name__ == "__main__":
    main()
