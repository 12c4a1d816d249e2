"""Export a checkpoint to ONNX (opset 17, static shapes, weights inside) and verify it.

    python export.py --ckpt runs/NAME/ckpt.pt [--out ../weights/bev_unetxst.onnx]

Writes the model, the homographies it was trained with (weights/homographies_<h>x<w>.json, in the
ipm example's JSON shape) and weights/bev_unetxst.json (metadata: size, classes, metrics), then
runs onnxruntime on random one-hot inputs and on the rig homographies and checks it against torch.
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from data import BEV_CLASSES, INPUT_CLASSES  # noqa: E402
from geometry import CAMERAS  # noqa: E402
from model import build, count_params, flops_per_frame  # noqa: E402

INPUT_NAMES = list(CAMERAS) + ["homographies"]


def export_onnx(model, path, opset=17):
    """Trace with the legacy exporter (dynamo=False): one static graph, no Shape chains."""
    model.eval()
    h, w = model.in_h, model.in_w
    cams = tuple(torch.zeros(1, 10, h, w) for _ in CAMERAS)
    homs = torch.eye(3).expand(4, 3, 3).contiguous()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    torch.onnx.export(
        model,
        cams + (homs,),
        tmp,
        input_names=INPUT_NAMES,
        output_names=["logits"],
        opset_version=opset,
        do_constant_folding=True,
        dynamo=False,
        external_data=False,
    )
    os.replace(tmp, path)


def random_inputs(h, w, homographies, seed=0):
    rng = np.random.default_rng(seed)
    feeds = {}
    for c in CAMERAS:
        idx = rng.integers(0, 10, (h, w))
        feeds[c] = np.eye(10, dtype=np.float32)[idx].transpose(2, 0, 1)[None].copy()
    feeds["homographies"] = homographies.astype(np.float32)
    return feeds


def verify(model, path, homographies, tol=1e-4):
    """Max |onnxruntime - torch| on random one-hot cameras; raises above tol (relative to max|y|)."""
    import onnx
    import onnxruntime as ort

    m = onnx.load(path)
    onnx.checker.check_model(m)
    ops = sorted({n.op_type for n in m.graph.node})
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    feeds = random_inputs(model.in_h, model.in_w, homographies)
    (got,) = sess.run(["logits"], feeds)
    with torch.no_grad():
        want = model(*[torch.from_numpy(feeds[c]) for c in INPUT_NAMES]).numpy()
    err = float(np.abs(got - want).max())
    rel = err / max(1e-6, float(np.abs(want).max()))
    if rel > tol:
        raise RuntimeError(f"{path}: onnxruntime differs from torch by {err} (relative {rel})")
    return {"max_abs_diff": err, "max_rel_diff": rel, "ops": ops, "nodes": len(m.graph.node)}


def homographies_json(homographies, source):
    return {
        "source": source,
        "convention": "bev_to_camera_normalized: normalized BEV (x, y, 1) -> normalized camera; "
        "GridSample align_corners=False; camera order front, rear, left, right",
        "cameras": {c: {"bev_to_camera_normalized": homographies[i].astype(float).tolist()} for i, c in enumerate(CAMERAS)},
    }


def write_all(model, out, homs, hsrc, cfg, step, val):
    """Export + verify the model, write the homographies and the metadata JSON beside it."""
    out = os.path.abspath(out)
    export_onnx(model, out)
    check = verify(model, out, homs)
    wdir = os.path.dirname(out)
    hpath = os.path.join(wdir, f"homographies_{cfg['h']}x{cfg['w']}.json")
    with open(hpath, "w") as f:
        json.dump(homographies_json(homs, hsrc), f, indent=1)
    meta = {
        "model": os.path.basename(out),
        "inputs": {c: [1, 10, model.in_h, model.in_w] for c in CAMERAS} | {"homographies": [4, 3, 3]},
        "outputs": {"logits": [1, 10, cfg["h"], cfg["w"]]},
        "input_classes": INPUT_CLASSES,
        # What the camera inputs hold: "one_hot" class images, or "probabilities" (the
        # segmenter's softmax, train.py --soft); the runtime picks its hand-off from this.
        "camera_input": cfg.get("camera_input", "one_hot"),
        "output_classes": BEV_CLASSES,
        "homographies": os.path.basename(hpath),
        "config": cfg,
        "params": count_params(model),
        "flops_per_frame": flops_per_frame(model),
        "step": step,
        "val": val,
        "onnxruntime_check": check,
    }
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(meta, f, indent=1)
    return meta


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "weights", "bev_unetxst.onnx"))
    a = ap.parse_args()
    ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
    cfg = ck["config"]
    model = build(cfg)
    model.load_state_dict(ck["model"])
    homs = np.array(ck["homographies"], dtype=np.float32)
    meta = write_all(model, a.out, homs, ck.get("homography_source", ""), cfg, ck["step"], ck.get("best_val"))
    print(json.dumps({k: meta[k] for k in ("model", "step", "params", "flops_per_frame", "onnxruntime_check")}))


if __name__ == "__main__":
    main()
