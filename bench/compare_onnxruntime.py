#!/usr/bin/env python3
"""Frame latency of the project's runtime vs onnxruntime CPU on the same models and inputs.

    /work/venv/bin/python bench/compare_onnxruntime.py [--models DIR] [--rounds R] [--frames N]

Models: the shipped network (weights/bev_unetxst.onnx, fed one real examples/data frame and the
rig homographies, as written by `bench --write-inputs`), and the bench-size golden models of
training/golden.py (`--bench DIR`: conv-only 4-camera U-Net `unet_bench`, uNetXST-style
`unetxst_bench`, 4 cameras of 10x128x256, filters 16/32/64/128), generated into DIR when missing.

`--suite` (issue 17) adds the models we did not design: the torchvision model zoo of
tests/fixtures/onnx_zoo_models (both exporters; weights and inputs regenerated from their seeds,
as scripts/zoo_bench.py does), SegFormer-B0 at 256x512 (tests/fixtures/segformer, both exporters)
and training/suite_models.py's timm-style windowed-attention BEV network, timm MobileNetV3 and
the same zoo at its users' input sizes (`<model>_224`: 224x224 classifiers, 320x320 segmentation;
generated into `--models`/suite when missing). Each keeps its own committed or generated input.

Per model, R rounds alternate onnxruntime (CPU, 2 intra-op threads) and ours
(`target/release/examples/bench --model M --json --frames N --input ...`, one process per round);
a frame is inputs -> outputs on the host (ours: upload + run + read-back). The median is over
all timed frames of all rounds. GFLOP counts 2 x MACs of Conv / ConvTranspose / MatMul / Gemm
with shapes from onnx.shape_inference. Outputs are compared as max|ours - ort| / max|ort|.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper, shape_inference

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
BENCH = os.path.join(REPO, "target", "release", "examples", "bench")


def gflop(path):
    """2 x multiply-accumulates of the conv / matmul family, static shapes from inference."""
    m = shape_inference.infer_shapes(onnx.load(path))
    g = m.graph
    shapes = {}
    for vi in list(g.input) + list(g.value_info) + list(g.output):
        dims = vi.type.tensor_type.shape.dim
        if all(d.HasField("dim_value") for d in dims):
            shapes[vi.name] = [d.dim_value for d in dims]
    for t in g.initializer:
        shapes[t.name] = list(t.dims)
    numel = lambda s: int(np.prod(s)) if s is not None else 0  # noqa: E731
    macs, unknown = 0, []
    for n in g.node:
        if n.op_type not in ("Conv", "ConvTranspose", "MatMul", "Gemm"):
            continue
        ins = [shapes.get(x) for x in n.input]
        out = shapes.get(n.output[0])
        if ins[0] is None or ins[1] is None or out is None:
            unknown.append(n.name or n.op_type)
            continue
        w = ins[1]  # weights already carry the group split: Ci/g (Conv), Co/g (ConvTranspose)
        if n.op_type == "Conv":  # out [N, Co, ...], w [Co, Ci/g, k...]
            macs += numel(out) * numel(w[1:])
        elif n.op_type == "ConvTranspose":  # in [N, Ci, ...], w [Ci, Co/g, k...]
            macs += numel(ins[0]) * numel(w[1:])
        elif n.op_type == "MatMul":
            k = ins[0][-1]
            macs += numel(out) * k
        else:  # Gemm: out [M, N], K from A (transA aware)
            ta = next((a.i for a in n.attribute if a.name == "transA"), 0)
            k = ins[0][0] if ta else ins[0][1]
            macs += numel(out) * k
    return 2 * macs / 1e9, unknown


def ort_session(path, threads):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def ort_round(sess, feeds, frames):
    ms = []
    for _ in range(frames):
        t = time.perf_counter()
        sess.run(None, feeds)
        ms.append((time.perf_counter() - t) * 1e3)
    return ms


def ours_round(model, inputs, frames, warmup, out_dir, binary=None):
    cmd = [binary or BENCH, "--model", model, "--json", "--frames", str(frames), "--warmup", str(warmup),
           "--gpu-runs", "1", "--profile-runs", "0", "--output-dir", out_dir]
    for name, f in inputs.items():
        cmd += ["--input", f"{name}={f}"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"bench failed on {model} (exit {p.returncode}):\n{p.stderr[-3000:]}")
    line = [x for x in p.stdout.splitlines() if x.startswith("{")][-1]
    return json.loads(line)


def file_name(name):
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)


def shipped_inputs(model, work):
    """The real frame bench feeds the shipped network, as .npy (one warm-up, one frame)."""
    d = os.path.join(work, "shipped_inputs")
    cmd = [BENCH, "--model", model, "--json", "--frames", "1", "--warmup", "0", "--gpu-runs", "0",
           "--profile-runs", "0", "--write-inputs", d]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"bench --write-inputs failed (exit {p.returncode}):\n{p.stderr[-3000:]}")
    return d


def npy_inputs(path, d):
    g = onnx.load(path, load_external_data=False).graph
    names = [i.name for i in g.input]
    inits = {t.name for t in g.initializer}
    files = {n: os.path.join(d, file_name(n) + ".npy") for n in names if n not in inits}
    missing = [f for f in files.values() if not os.path.isfile(f)]
    if missing:
        sys.exit(f"{path}: input files missing: {missing}")
    return files


def fixture_models(root, work, prefix=""):
    """Committed fixtures (model.onnx + weights.json): weights.bin and input regenerated into work."""
    sys.path.insert(0, os.path.join(REPO, "scripts"))
    from zoo_bench import materialize  # noqa: E402  (the one regeneration of the fixtures' weights)
    out = []
    for case in sorted(os.listdir(root)):
        src = os.path.join(root, case)
        if not os.path.isfile(os.path.join(src, "weights.json")):
            continue
        dst = os.path.join(work, prefix + case)
        spec, x = materialize(src, dst)
        np.save(os.path.join(dst, file_name(spec["input"]["name"]) + ".npy"), x)
        out.append((prefix + case, os.path.join(dst, "model.onnx"), dst))
    return out


def suite_models(models_dir, work):
    """The models we did not design (issue 17): zoo, SegFormer-B0, timm-style nets."""
    d = os.path.join(models_dir, "suite")
    sys.path.insert(0, os.path.join(REPO, "training"))
    from suite_models import ZOO_NAMES  # noqa: E402
    names = ("bev_window_timm", "mobilenetv3_timm") + ZOO_NAMES
    missing = [n for n in names if not os.path.isfile(os.path.join(d, f"{n}.onnx"))]
    if missing:
        subprocess.run([sys.executable, os.path.join(REPO, "training", "suite_models.py"), "--out", d,
                        "--only", *missing], check=True)
    out = [(n, os.path.join(d, f"{n}.onnx"), os.path.join(d, n)) for n in names]
    out += fixture_models(os.path.join(REPO, "tests", "fixtures", "onnx_zoo_models"), work)
    seg = os.path.join(REPO, "tests", "fixtures", "segformer")
    out += [m for m in fixture_models(seg, work, "segformer_") if "b0_256x512" in m[0]]
    return out


def main():
    global BENCH
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="/tmp/bench_models", help="bench-size golden models (made when missing)")
    ap.add_argument("--shipped", default=os.path.join(REPO, "weights", "bev_unetxst.onnx"))
    ap.add_argument("--only", nargs="*", help="model names to run (shipped, unet_bench, unetxst_bench, "
                                                 "and with --suite the suite's names)")
    ap.add_argument("--suite", action="store_true",
                    help="also the models we did not design (zoo, SegFormer-B0, timm-style nets)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per model")
    ap.add_argument("--frames", type=int, default=5, help="our timed frames per round")
    ap.add_argument("--warmup", type=int, default=1, help="our warm-up frames per round")
    ap.add_argument("--ort-frames", type=int, default=20, help="onnxruntime timed frames per round")
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--bench-binary", default=BENCH,
                    help="our bench binary (e.g. another checkout's, to compare two commits in one run)")
    ap.add_argument("--baseline-binary",
                    help="a second bench binary (e.g. an older commit's) timed in the same rounds "
                         "(ort, ours, baseline, ...): its ratio is against the same onnxruntime frames")
    a = ap.parse_args()
    BENCH = a.bench_binary
    if not os.path.isfile(BENCH):
        sys.exit(f"{BENCH} missing: cargo build --release --example bench")
    golden = [m for m in ("unet_bench", "unetxst_bench") if not a.only or m in a.only]
    if not all(os.path.isfile(os.path.join(a.models, f"{m}.onnx")) for m in golden):
        os.makedirs(os.path.join(a.models, "tiny"), exist_ok=True)
        subprocess.run([sys.executable, os.path.join(REPO, "training", "golden.py"),
                        "--out", os.path.join(a.models, "tiny"), "--bench", a.models], check=True)
    work = tempfile.mkdtemp(prefix="bevrt_compare_")
    models = [("shipped", a.shipped, None),
              ("unet_bench", os.path.join(a.models, "unet_bench.onnx"), os.path.join(a.models, "unet_bench")),
              ("unetxst_bench", os.path.join(a.models, "unetxst_bench.onnx"), os.path.join(a.models, "unetxst_bench"))]
    if a.suite:
        models += suite_models(a.models, work)
    if a.only:
        models = [m for m in models if m[0] in a.only]
    rows, failed = [], []
    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; onnxruntime {ort.__version__}, "
          f"{a.threads} threads; {a.rounds} rounds x (ours {a.frames} frames, ort {a.ort_frames} frames)",
          flush=True)
    for name, path, d in models:
        d = d or shipped_inputs(path, work)
        files = npy_inputs(path, d)
        feeds = {n: np.load(f) for n, f in files.items()}
        sess = ort_session(path, a.threads)
        ort_round(sess, feeds, 2)  # warm-up
        ort_ms, ours_ms, gpu_ms, base_ms, last = [], [], [], [], None
        out_dir = os.path.join(work, name + "_out")
        try:
            last = ours_round(path, files, 1, 1, out_dir)  # loads (and autotunes) once, untimed
        except RuntimeError as e:
            print(f"  {name}: {str(e).splitlines()[0]}\n{str(e)[-600:]}", flush=True)
            failed.append(name)
            continue
        for r in range(a.rounds):
            ort_ms += ort_round(sess, feeds, a.ort_frames)
            last = ours_round(path, files, a.frames, a.warmup, out_dir)
            ours_ms += last["frame_ms"]
            gpu_ms += last["gpu_ms"]
            if a.baseline_binary and base_ms is not None:
                try:
                    base_ms += ours_round(path, files, a.frames, a.warmup, out_dir + "_base",
                                          a.baseline_binary)["frame_ms"]
                except RuntimeError as e:  # e.g. an older build without the model's ops
                    print(f"  {name}: baseline: {str(e).splitlines()[1] if len(str(e).splitlines()) > 1 else e}",
                          flush=True)
                    base_ms = None
            print(f"  {name} round {r + 1}: ort median {statistics.median(ort_ms[-a.ort_frames:]):.1f} ms, "
                  f"ours median {last['median_ms']:.1f} ms", flush=True)
        ref = sess.run(None, feeds)
        rel = 0.0
        for o, want in zip(sess.get_outputs(), ref):
            got = np.load(os.path.join(out_dir, file_name(o.name) + ".npy"))
            if got.shape != want.shape:
                sys.exit(f"{name}: output {o.name} shape {got.shape}, onnxruntime {want.shape}")
            rel = max(rel, float(np.abs(got - want).max() / max(1e-12, np.abs(want).max())))
        gf, unknown = gflop(path)
        om, tm = statistics.median(ours_ms), statistics.median(ort_ms)
        rows.append({"model": name, "file": path, "gflop": gf, "gflop_unknown_nodes": unknown,
                     "ours_median_ms": om, "ours_gpu_median_ms": statistics.median(gpu_ms),
                     "ort_median_ms": tm, "ratio": om / tm, "max_rel_diff": rel,
                     "ours_frames": len(ours_ms), "ort_frames": len(ort_ms),
                     "peak_gpu_bytes": last["peak_gpu_bytes"], "ops": last["ops"][:8]})
        if a.baseline_binary and not base_ms:
            rows[-1].update({"baseline_median_ms": None, "baseline_ratio": None})
        if base_ms:
            bm = statistics.median(base_ms)
            rows[-1].update({"baseline_median_ms": bm, "baseline_ratio": bm / tm})
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print()
    print("| model | GFLOP | ours median ms | ours GPU ms | onnxruntime CPU median ms | ratio | max rel diff |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['gflop']:.2f} | {r['ours_median_ms']:.1f} | {r['ours_gpu_median_ms']:.1f} | "
              f"{r['ort_median_ms']:.1f} | {r['ratio']:.1f}x | {r['max_rel_diff']:.1e} |")
    if failed:
        print(f"\nnot run (bench failed): {', '.join(failed)}")
    within = sum(r["ratio"] <= 4.0 for r in rows)
    print(f"\n{within} of {len(rows) + len(failed)} models within 4x onnxruntime CPU")
    if a.baseline_binary:
        print()
        print("| model | baseline median ms | ours median ms | onnxruntime median ms | baseline ratio | ours ratio | ours / baseline |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            if r["baseline_median_ms"] is None:
                print(f"| {r['model']} | (does not run) | {r['ours_median_ms']:.1f} | {r['ort_median_ms']:.1f} | - | "
                      f"{r['ratio']:.2f}x | - |")
                continue
            print(f"| {r['model']} | {r['baseline_median_ms']:.1f} | {r['ours_median_ms']:.1f} | {r['ort_median_ms']:.1f} | "
                  f"{r['baseline_ratio']:.2f}x | {r['ratio']:.2f}x | {r['ours_median_ms'] / r['baseline_median_ms']:.2f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_after": load, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
