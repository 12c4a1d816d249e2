#!/usr/bin/env python3
"""The onnx package's node conformance cases, run as a user runs them: through the run_onnx
binary, every input given as the case's .npy file (float and integer inputs alike).

    /work/venv/bin/python scripts/onnx_conformance.py [--only PREFIX ...] [--json FILE]

A case counts when every op of its graph is one the importer maps (`info --ops`) and its
inputs and outputs are tensors. It passes when run_onnx exits 0 and every output matches the
case's reference: integers exactly, floats within 1e-4 of max |reference| (1e-6 floor), NaN
for NaN. Cases in EXCLUDED are listed with their reason (the same list is in docs/onnx.md).
Exit status 0 only when at least 98 % of the counted, non-excluded cases pass. Needs
`cargo build --release --example run_onnx --example info` first.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import onnx
from onnx import numpy_helper

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
BIN = os.path.join(REPO, "target", "release", "examples")

# Case -> why it cannot pass here (kept in sync with docs/onnx.md "Conformance").
EXCLUDED = {
    "test_batchnorm_epsilon_training_mode": "training_mode=1 (batch statistics); an inference runtime",
    "test_batchnorm_example_training_mode": "training_mode=1 (batch statistics); an inference runtime",
    "test_convtranspose_3d": "3-D transposed convolution; the kernels are 2-D (1-D runs as 2-D)",
    "test_gridsample_volumetric_bilinear_align_corners_0": "5-D GridSample; the warp kernel samples 2-D maps",
    "test_gridsample_volumetric_bilinear_align_corners_1": "5-D GridSample; the warp kernel samples 2-D maps",
    "test_gridsample_volumetric_nearest_align_corners_0": "5-D GridSample; the warp kernel samples 2-D maps",
    "test_gridsample_volumetric_nearest_align_corners_1": "5-D GridSample; the warp kernel samples 2-D maps",
    "test_maxpool_with_argmax_2d_precomputed_pads": "the int64 Indices output of MaxPool",
    "test_maxpool_with_argmax_2d_precomputed_strides": "the int64 Indices output of MaxPool (storage_order=1)",
    "test_reduce_max_empty_set_bool": "bool tensors are held as int64, whose maximum over an empty set is the int64 minimum, not false",
    "test_resize_downsample_scales_cubic_antialias": "antialias=1",
    "test_resize_downsample_scales_linear_antialias": "antialias=1",
    "test_resize_downsample_sizes_cubic_antialias": "antialias=1",
    "test_resize_downsample_sizes_linear_antialias": "antialias=1",
    "test_pow_types_int32_float32": "an integer result computed at run time from a float input (GPU tensors are float32)",
    "test_pow_types_int64_float32": "an integer result computed at run time from a float input (GPU tensors are float32)",
    "test_averagepool_2d_ceil_last_window_starts_on_pad": "the stored reference is rounded to 4 decimals (0.2841); ours and onnxruntime give 0.2840444",
}
# And / Or / Xor / Not cases exist only at opsets 7 and 1 (the ops are unchanged since;
# tests/ops_logic.rs runs them at opset 13).
OLD_OPSET = "opset {} model; the runtime takes opset 11 and later"
EXCLUDED.update({
    "test_and2d": OLD_OPSET.format(7),
    "test_and3d": OLD_OPSET.format(7),
    "test_and4d": OLD_OPSET.format(7),
    "test_and_bcast3v1d": OLD_OPSET.format(7),
    "test_and_bcast3v2d": OLD_OPSET.format(7),
    "test_and_bcast4v2d": OLD_OPSET.format(7),
    "test_and_bcast4v3d": OLD_OPSET.format(7),
    "test_and_bcast4v4d": OLD_OPSET.format(7),
    "test_or2d": OLD_OPSET.format(7),
    "test_or3d": OLD_OPSET.format(7),
    "test_or4d": OLD_OPSET.format(7),
    "test_or_bcast3v1d": OLD_OPSET.format(7),
    "test_or_bcast3v2d": OLD_OPSET.format(7),
    "test_or_bcast4v2d": OLD_OPSET.format(7),
    "test_or_bcast4v3d": OLD_OPSET.format(7),
    "test_or_bcast4v4d": OLD_OPSET.format(7),
    "test_xor2d": OLD_OPSET.format(7),
    "test_xor3d": OLD_OPSET.format(7),
    "test_xor4d": OLD_OPSET.format(7),
    "test_xor_bcast3v1d": OLD_OPSET.format(7),
    "test_xor_bcast3v2d": OLD_OPSET.format(7),
    "test_xor_bcast4v2d": OLD_OPSET.format(7),
    "test_xor_bcast4v3d": OLD_OPSET.format(7),
    "test_xor_bcast4v4d": OLD_OPSET.format(7),
    "test_not_2d": OLD_OPSET.format(1),
    "test_not_3d": OLD_OPSET.format(1),
    "test_not_4d": OLD_OPSET.format(1),
})


# ONNX element types the runtime does not compute in (it computes in float32 and int64).
EXOTIC = {8: "string", 14: "complex64", 15: "complex128", 16: "bfloat16", 17: "float8e4m3fn",
          18: "float8e4m3fnuz", 19: "float8e5m2", 20: "float8e5m2fnuz", 21: "uint4", 22: "int4",
          23: "float4e2m1", 24: "float8e8m0", 25: "uint2", 26: "int2"}


def exotic_type(model):
    """The first exotic element type the case's graph uses (inputs, outputs, Cast targets)."""
    g = model.graph
    for vi in list(g.input) + list(g.output) + list(g.value_info):
        t = vi.type.tensor_type.elem_type
        if t in EXOTIC:
            return EXOTIC[t]
    for n in g.node:
        for a in n.attribute:
            if a.name == "to" and a.i in EXOTIC:
                return EXOTIC[a.i]
    return None


def supported_ops():
    out = subprocess.run([os.path.join(BIN, "info"), "--ops"], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def close(got, want):
    if got.shape != want.shape:
        return f"shape {got.shape}, expected {want.shape}"
    if want.dtype.kind == "f" and want.dtype != got.dtype:
        # Compare at the reference's precision (float16 results are computed in float32).
        got = got.astype(want.dtype)
    if want.dtype.kind in "iub":
        bad = np.flatnonzero(got.astype(np.int64).ravel() != want.astype(np.int64).ravel())
        return f"{bad.size} integer values differ (first at {bad[0]})" if bad.size else None
    got, want = got.astype(np.float64).ravel(), want.astype(np.float64).ravel()
    finite = want[np.isfinite(want)]
    tol = max(1e-4 * (np.abs(finite).max() if finite.size else 0.0), 1e-6)
    same = (np.isnan(got) & np.isnan(want)) | (np.isinf(want) & (got == want))
    err = np.where(same, 0.0, np.abs(got - want))
    err = np.where(np.isnan(err), np.inf, err)
    worst = int(err.argmax()) if err.size else 0
    if err.size and err[worst] > tol:
        return f"max error {err[worst]:.3g} at {worst} (got {got[worst]}, want {want[worst]}), tolerance {tol:.3g}"
    return None


def run_case(c, work):
    d = os.path.join(work, c.name)
    os.makedirs(d)
    model = os.path.join(d, "model.onnx")
    with open(model, "wb") as f:
        f.write(c.model.SerializeToString())
    inputs, outputs = c.data_sets[0]
    cmd = [os.path.join(BIN, "run_onnx"), model, "--output-dir", os.path.join(d, "out"), "--no-autotune"]
    for vi, v in zip(c.model.graph.input, inputs):
        a = numpy_helper.to_array(v) if isinstance(v, onnx.TensorProto) else np.asarray(v)
        p = os.path.join(d, f"in_{len(cmd)}.npy")
        np.save(p, a)
        cmd += ["--input", f"{vi.name}={p}"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        lines = [l for l in (r.stderr + r.stdout).splitlines() if l.strip()]
        return lines[-1] if lines else f"exit {r.returncode}"
    for vi, v in zip(c.model.graph.output, outputs):
        want = numpy_helper.to_array(v) if isinstance(v, onnx.TensorProto) else np.asarray(v)
        name = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in vi.name)
        got = np.load(os.path.join(d, "out", f"{name}.npy"))
        msg = close(got, want)
        if msg:
            return f"output `{vi.name}`: {msg}"
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", help="case-name prefixes to run (e.g. test_clip)")
    ap.add_argument("--json", help="write per-case results here")
    a = ap.parse_args()
    from onnx.backend.test.case import node

    warnings.simplefilter("ignore")
    ops = supported_ops()
    results = {}
    with tempfile.TemporaryDirectory(prefix="bevrt_conformance_") as work:
        for c in node.collect_testcases(None):
            if a.only and not c.name.startswith(tuple(a.only)):
                continue
            kinds = {n.op_type for n in c.model.graph.node}
            tensors = all(vi.type.HasField("tensor_type") for vi in list(c.model.graph.input) + list(c.model.graph.output))
            if not kinds <= ops or not tensors or any(n.domain not in ("", "ai.onnx") for n in c.model.graph.node):
                continue
            if c.name in EXCLUDED:
                results[c.name] = ("excluded", EXCLUDED[c.name])
                continue
            exotic = exotic_type(c.model)
            if exotic:
                results[c.name] = ("excluded", f"{exotic} tensors (the runtime computes in float32 and int64)")
                continue
            try:
                msg = run_case(c, work)
            except subprocess.TimeoutExpired:
                msg = "timed out"
            results[c.name] = ("fail", msg) if msg else ("pass", "")
            print(f"{'ok  ' if not msg else 'FAIL'} {c.name}{'' if not msg else ': ' + msg}", flush=True)
    counted = [k for k, v in results.items() if v[0] != "excluded"]
    passed = [k for k in counted if results[k][0] == "pass"]
    rate = 100.0 * len(passed) / max(1, len(counted))
    print(f"\n{len(passed)} of {len(counted)} cases pass ({rate:.1f} %); "
          f"{len(results) - len(counted)} excluded (reasons in docs/onnx.md)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({k: {"result": v[0], "detail": v[1]} for k, v in sorted(results.items())}, f, indent=1)
    sys.exit(0 if rate >= 98.0 else 1)


if __name__ == "__main__":
    main()
