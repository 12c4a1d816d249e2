"""Shared by the parity-fixture scripts (segformer_fixtures.py, zoo_fixtures.py): the SplitMix64
weight generator the Rust tests mirror (tests/common/mod.rs `Rng`, tests/common/generated.rs),
moving large initializers to a regenerable external `weights.bin`, and writing one fixture folder
(model.onnx + weights.json + onnxruntime's output.npy).
"""

import json
import os
import shutil
import tempfile

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper

MIN_EXTERNAL = 64


def splitmix_uniform(seed, n):
    """n uniforms in [-1, 1) exactly as tests/common/mod.rs Rng::uniform (f32)."""
    # Vectorised SplitMix64 in uint64 numpy arithmetic (wraps mod 2^64 like Rust's wrapping ops).
    with np.errstate(over="ignore"):
        k = np.arange(1, n + 1, dtype=np.uint64)
        z = np.uint64(seed) + k * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    top = (z >> np.uint64(40)).astype(np.float32)
    return (top / np.float32(1 << 24)) * np.float32(2.0) - np.float32(1.0)


def generated(seed, n, scale, offset):
    return np.float32(offset) + np.float32(scale) * splitmix_uniform(seed, n)


def externalize(model, seed0, min_external=MIN_EXTERNAL):
    """Moves the float initializers with >= min_external elements to weights.bin, each replaced
    by generated values with its own mean and a uniform spread of its own std; returns
    (spec, bytes)."""
    tensors, blobs, offset = [], [], 0
    for k, init in enumerate(model.graph.initializer):
        if init.data_type != onnx.TensorProto.FLOAT:
            continue
        arr = numpy_helper.to_array(init)
        if arr.size < min_external:
            continue
        a = arr.astype(np.float64)
        scale = float(np.float32(a.std() * np.sqrt(3.0)))
        mean = float(np.float32(a.mean()))
        seed = seed0 + k
        values = generated(seed, arr.size, scale, mean)
        data = values.tobytes()
        init.ClearField("raw_data")
        init.ClearField("float_data")
        init.data_location = onnx.TensorProto.EXTERNAL
        del init.external_data[:]
        for key, val in (("location", "weights.bin"), ("offset", str(offset)), ("length", str(len(data)))):
            e = init.external_data.add()
            e.key, e.value = key, val
        tensors.append(dict(name=init.name, offset=offset, count=int(arr.size), seed=seed, scale=scale, offset_value=mean,
                            head=[float(v) for v in values[:2]]))
        blobs.append(data)
        offset += len(data)
    return tensors, b"".join(blobs)


def strip_metadata(model):
    """The dynamo exporter annotates every node with stack traces and module paths (large, and
    local file paths): not part of the graph, dropped from committed fixtures."""
    for node in model.graph.node:
        del node.metadata_props[:]
        node.doc_string = ""


def write_fixture(raw_path, out, input_name, input_shape, output_name, meta, input_seed=7, input_scale=2.0, seed0=1000):
    """raw_path: the exported .onnx. Writes out/{model.onnx, weights.json, output.npy}: the graph
    with its large initializers regenerable from weights.json, and onnxruntime's output (no graph
    optimizations) on the regenerated weights and the generated input. `meta` is merged into
    weights.json. Returns (model, output, weights bytes)."""
    os.makedirs(out, exist_ok=True)
    model = onnx.load(raw_path, load_external_data=True)
    onnx.checker.check_model(model)
    strip_metadata(model)
    tensors, blob = externalize(model, seed0=seed0)
    with tempfile.TemporaryDirectory() as tmp:
        model_path = os.path.join(tmp, "model.onnx")
        onnx.save(model, model_path)
        with open(os.path.join(tmp, "weights.bin"), "wb") as f:
            f.write(blob)
        n = int(np.prod(input_shape))
        x = generated(input_seed, n, input_scale, 0.0).reshape(input_shape)
        so = ort.SessionOptions()
        # The reference is the graph as exported: no ORT fusions changing the arithmetic order.
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        sess = ort.InferenceSession(model_path, so, providers=["CPUExecutionProvider"])
        outs = sess.run(None, {input_name: x})
        names = [o.name for o in sess.get_outputs()]
        y = outs[names.index(output_name)]
        shutil.copy(model_path, os.path.join(out, "model.onnx"))
    np.save(os.path.join(out, "output.npy"), y.astype(np.float32))
    spec = dict(meta)
    spec.update(
        input=dict(name=input_name, shape=list(input_shape), seed=input_seed, scale=input_scale, offset_value=0.0),
        output=dict(name=output_name, shape=list(y.shape)),
        weights_file="weights.bin",
        weights_bytes=len(blob),
        tensors=tensors,
        onnxruntime=ort.__version__,
    )
    with open(os.path.join(out, "weights.json"), "w") as f:
        json.dump(spec, f, indent=1)
    return model, y, len(blob)
