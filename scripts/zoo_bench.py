"""The model-zoo fixtures (tests/fixtures/onnx_zoo_models, training/zoo_fixtures.py) outside the
test: regenerates each case's weights.bin and input into a temp folder, prints run_onnx --info's
summary (unsupported nodes, fusions), checks run_onnx's output against output.npy and times
`run_onnx --bench N` (median) against onnxruntime CPU (2 threads, default optimizations) on the same
input, measured alternately in one run. For docs/onnx.md's "Model zoo" section.

    cargo build --release --example run_onnx
    /work/venv/bin/python scripts/zoo_bench.py [--only SUBSTRING] [--bench 5] [--keep DIR]
"""

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnx
import onnxruntime as ort

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "training"))
from onnx_fixture_common import generated  # noqa: E402

# RUN_ONNX=PATH times another build (a before/after comparison in one run)
RUN_ONNX = os.environ.get("RUN_ONNX", os.path.join(ROOT, "target", "release", "examples", "run_onnx"))


def materialize(src, dst):
    """model.onnx + regenerated weights.bin + input.npy in dst; returns (spec, input path)."""
    with open(os.path.join(src, "weights.json")) as f:
        spec = json.load(f)
    os.makedirs(dst, exist_ok=True)
    shutil.copy(os.path.join(src, "model.onnx"), os.path.join(dst, "model.onnx"))
    blob = bytearray(spec["weights_bytes"])
    for t in spec["tensors"]:
        v = generated(t["seed"], t["count"], t["scale"], t["offset_value"])
        blob[t["offset"]:t["offset"] + 4 * t["count"]] = v.tobytes()
    with open(os.path.join(dst, spec["weights_file"]), "wb") as f:
        f.write(blob)
    i = spec["input"]
    x = generated(i["seed"], int(np.prod(i["shape"])), i["scale"], i["offset_value"]).reshape(i["shape"])
    np.save(os.path.join(dst, "input.npy"), x)
    return spec, x


def run_onnx(dst, spec, *extra):
    cmd = [RUN_ONNX, os.path.join(dst, "model.onnx"), "--input", f"{spec['input']['name']}={os.path.join(dst, 'input.npy')}",
           "--output-dir", os.path.join(dst, "out"), *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, XDG_RUNTIME_DIR=os.environ.get("XDG_RUNTIME_DIR", "/tmp")))
    return p.returncode, p.stdout + p.stderr


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fixtures", default=os.path.join(ROOT, "tests", "fixtures", "onnx_zoo_models"))
    ap.add_argument("--only", help="cases whose name contains this")
    ap.add_argument("--bench", type=int, default=5)
    ap.add_argument("--info-only", action="store_true")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bevrt_zoo_bench_")
    rows = []
    print(f"load average before: {os.getloadavg()}")
    try:
        for case in sorted(os.listdir(args.fixtures)):
            src = os.path.join(args.fixtures, case)
            if not os.path.isdir(src) or (args.only and args.only not in case):
                continue
            dst = os.path.join(tmp, case)
            spec, x = materialize(src, dst)
            graph = onnx.load(os.path.join(src, "model.onnx"), load_external_data=False).graph
            n_ops = len({n.op_type for n in graph.node})
            rc, info = run_onnx(dst, spec, "--info")
            keep = [l for l in info.splitlines() if any(k in l.lower() for k in ("fusion", "unsupported", "nodes", "error"))]
            print(f"== {case} (rc {rc})")
            print("\n".join("   " + l for l in keep[:12]))
            if rc != 0:
                print("\n".join("   " + l for l in info.splitlines()[-8:]))
                missing = sorted({l.split("(")[1].split(")")[0] for l in info.splitlines() if "op type is not supported" in l})
                rows.append(f"| {case} | {len(graph.node)} | {n_ops} | does not load: needs {', '.join(missing)} | | | |")
                continue
            got = np.load(os.path.join(dst, "out", spec["output"]["name"] + ".npy"))
            want = np.load(os.path.join(src, "output.npy"))
            rel = float(np.abs(got - want).max() / np.abs(want).max())
            print(f"   max rel diff {rel:.2e}")
            if args.info_only:
                continue
            so = ort.SessionOptions()
            so.intra_op_num_threads = 2
            so.inter_op_num_threads = 1
            sess = ort.InferenceSession(os.path.join(dst, "model.onnx"), so, providers=["CPUExecutionProvider"])
            feed = {spec["input"]["name"]: x}
            sess.run(None, feed)
            ours, theirs = [], []
            for _ in range(2):  # alternately: ours, onnxruntime, ours, onnxruntime
                rc, out = run_onnx(dst, spec, "--bench", str(args.bench))
                line = [l for l in out.splitlines() if l.startswith("{")]
                if rc != 0 or not line:
                    print("   bench failed:", out[-400:])
                    break
                ours.append(json.loads(line[-1]))
                ts = []
                for _ in range(args.bench):
                    t0 = time.perf_counter()
                    sess.run(None, feed)
                    ts.append((time.perf_counter() - t0) * 1e3)
                theirs.append(statistics.median(ts))
            if ours:
                print(f"   ours {json.dumps(ours)}")
                print(f"   onnxruntime median ms {['%.2f' % t for t in theirs]}")
                nodes = next((l for l in info.splitlines() if l.startswith("nodes:")), "")
                after = nodes.split(";")[0].split(",")[-1].strip().split(" ")[0] if nodes else "?"
                disp = nodes.split(";")[1].strip().split(" ")[0] if ";" in nodes else "?"
                fus = next((l for l in info.splitlines() if l.startswith("fusions:")), "")
                fired = ", ".join(f"{k} {v}" for k, v in re.findall(r"(\w+): (\d+)", fus) if v != "0")
                rows.append(f"| {case} | {len(graph.node)} | {n_ops} | {after} / {disp} | {fired or '-'} | {rel:.1e} | "
                            f"{' / '.join('%.0f' % o['median_ms'] for o in ours)} vs {' / '.join('%.1f' % t for t in theirs)} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {os.getloadavg()}")
    print("| case | nodes | distinct ops | after passes / dispatches | fusions | max rel diff | ours vs onnxruntime ms |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
