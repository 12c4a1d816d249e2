"""A model whose activations are over the adapter's storage-binding limit, through the runtime
and onnxruntime (issue 18: elementwise, conv and matmul work divided over bindings).

    cargo build --release --example run_onnx
    /work/venv/bin/python bench/over_binding_limit.py [--out DIR] [--height 1536 --width 2048]

A torch model written the common way (Conv + BatchNorm + ReLU, a depthwise conv with a
residual add, a squeeze-excite Mul by [N, C, 1, 1], SiLU, a 1x1 conv, a Linear over the last
axis), exported with torch.onnx.export (dynamo=False, opset 17), fed a seeded input. At the
default 1536x2048 its 16-channel activations are 192 MiB, over lavapipe's 128 MiB binding limit
(every such tensor is named in the output). Prints the load and run times of `run_onnx` and
max |ours - ort| / max |ort| per output; exits non-zero when an output differs by more than
1e-4 of its largest value.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Net(nn.Module):
    def __init__(self, width, c=16):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU())
        self.dw = nn.Conv2d(c, c, 3, padding=1, groups=c)
        self.se = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(c, c, 1), nn.Sigmoid())
        self.act = nn.SiLU()
        self.head = nn.Conv2d(c, c, 1)
        self.fc = nn.Linear(width, 64)

    def forward(self, x):
        x = self.stem(x)
        x = x + self.dw(x)
        x = x * self.se(x)
        x = self.head(self.act(x))
        return self.fc(x)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/bevrt_over_limit")
    ap.add_argument("--height", type=int, default=1536)
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--binary", default=os.path.join(ROOT, "target/release/examples/run_onnx"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.manual_seed(0)
    net = Net(a.width).eval()
    for m in net.modules():  # non-trivial BatchNorm statistics, folded by the importer
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 1.5)
    x = torch.randn(1, 3, a.height, a.width, generator=torch.Generator().manual_seed(1))
    path = os.path.join(a.out, "model.onnx")
    torch.onnx.export(net, (x,), path, input_names=["x"], output_names=["y"], opset_version=17, dynamo=False)
    np.save(os.path.join(a.out, "x.npy"), x.numpy())

    limit = int(os.environ.get("BEVRT_MAX_BINDING_BYTES", 128 << 20))
    inferred = onnx.shape_inference.infer_shapes(onnx.load(path))
    for vi in inferred.graph.value_info:
        dims = [d.dim_value for d in vi.type.tensor_type.shape.dim]
        if 4 * int(np.prod(dims)) > limit:
            print(f"over the {limit}-byte limit: {vi.name} {dims} ({4 * int(np.prod(dims))} bytes)")

    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    want = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})[0]

    env = dict(os.environ, XDG_RUNTIME_DIR=os.environ.get("XDG_RUNTIME_DIR", "/tmp"))
    start = time.time()
    r = subprocess.run([a.binary, path, "--input", f"x={a.out}/x.npy", "--output-dir", a.out, "--bench", "2"],
                       env=env, capture_output=True, text=True)
    wall = time.time() - start
    if r.returncode != 0:
        print(r.stdout, r.stderr, sep="\n")
        sys.exit(1)
    bench = json.loads([l for l in r.stdout.splitlines() if l.startswith("{")][-1])
    got = np.load(os.path.join(a.out, "y.npy"))
    rel = float(np.abs(got - want).max() / np.abs(want).max())
    print(json.dumps({"input": [1, 3, a.height, a.width], "run_onnx_wall_s": round(wall, 1),
                      "bench": bench, "max_rel_diff": rel}))
    sys.exit(0 if rel <= 1e-4 else 1)


if __name__ == "__main__":
    main()
