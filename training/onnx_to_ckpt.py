"""Turn a shipped ONNX export back into a checkpoint that `train.py --init-from` accepts.

    python onnx_to_ckpt.py --onnx ../weights/bev_unetxst.onnx --out runs/shipped.pt

Why: runs/ is not committed, so a later session has only weights/. The legacy exporter keeps the
parameter names of convolutions and norms, but Linear weights become transposed MatMul constants
with generated names. To map those, a freshly model of the same config, every parameter drawn at random, is exported
by the same code path (the graph, and so every initializer name, is the same); each of its
initializers is matched to the parameter whose random values it holds (as is, or transposed).
The round trip is checked: the rebuilt model's outputs must match onnxruntime on the shipped file.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np
import onnx
import torch
from onnx import numpy_helper

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from export import export_onnx, verify  # noqa: E402
from model import build  # noqa: E402


def initializers(path):
    return {i.name: numpy_helper.to_array(i) for i in onnx.load(path).graph.initializer}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--onnx", default=os.path.join(HERE, "..", "weights", "bev_unetxst.onnx"))
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    meta = json.load(open(os.path.splitext(a.onnx)[0] + ".json"))
    cfg = meta["config"]
    hjson = json.load(open(os.path.join(os.path.dirname(a.onnx), meta["homographies"])))
    homs = np.array([hjson["cameras"][c]["bev_to_camera_normalized"] for c in ("front", "rear", "left", "right")]
                    if "cameras" in hjson else hjson["homographies"], np.float32)

    torch.manual_seed(0)
    model = build(cfg)
    with torch.no_grad():  # distinct values everywhere: the exporter merges equal constants (fresh norms)
        for p in model.parameters():
            p.normal_()
    with tempfile.TemporaryDirectory() as td:
        probe = os.path.join(td, "probe.onnx")
        export_onnx(model, probe)
        fresh = initializers(probe)
    shipped = initializers(a.onnx)
    if set(fresh) != set(shipped):
        sys.exit(f"{a.onnx}: initializer names differ from a fresh export of config {cfg}: "
                 f"{sorted(set(fresh) ^ set(shipped))[:8]}")

    params = dict(model.named_parameters())
    state = {}
    for name, val in fresh.items():
        for pname, p in params.items():
            pv = p.detach().numpy()
            if pv.shape == val.shape and np.array_equal(pv, val):
                state[pname] = torch.from_numpy(shipped[name].copy())
                break
            if pv.ndim == 2 and pv.T.shape == val.shape and np.array_equal(pv.T, val):
                state[pname] = torch.from_numpy(shipped[name].T.copy())
                break
    missing = sorted(set(params) - set(state))
    if missing:
        sys.exit(f"{a.onnx}: no initializer found for parameters {missing[:8]}")
    model.load_state_dict(state, strict=True)
    check = verify(model, a.onnx, homs)
    print(f"rebuilt {len(state)} parameters; torch vs onnxruntime on {a.onnx}: {check['max_abs_diff']:.2e}")
    if check["max_abs_diff"] > 1e-3:
        sys.exit("round trip does not match onnxruntime")
    ck = {"model": model.state_dict(), "step": meta["step"], "config": cfg, "homographies": homs.tolist(),
          "homography_source": f"{a.onnx} ({meta['homographies']})", "best_val": meta.get("val")}
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    torch.save(ck, a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
