"""Python-side evaluation of the exported network on one split folder (onnxruntime CPU), next to
the IPM baseline, on the network's output grid: one confusion matrix over the split,
IoU_c = TP/(TP+FP+FN), mIoU over the classes that occur (truth or prediction).

    python evaluate.py --data DIR/test [--model ../weights/bev_unetxst.onnx] [--ipm-dir PNGDIR] [--json]

The IPM baseline is read from --ipm-dir (PNGs written by `examples/ipm --input SPLIT --out DIR
--size HxW`, the runtime's baseline, resized to the grid like a label if they are native size);
without it a Python IPM at network resolution is used (camera class images sampled by nearest
neighbour at H_norm.[x, y, 1] per BEV cell, cameras pasted front, rear, left, right, each only in
its half-space) and labelled as such. The project's `examples/evaluate` is the reference; this
script is the training side's check.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from data import BEV_CLASSES, BEV_LUT, LABEL_DIR, load_png_index, load_split  # noqa: E402
from geometry import CAMERAS  # noqa: E402

YAW = {"front": 0.0, "rear": math.pi, "left": math.pi / 2, "right": -math.pi / 2}
SKY, OBSTACLE = 9, 7


def confusion(truth, pred, n=10):
    return np.bincount(truth.astype(np.int64).ravel() * n + pred.astype(np.int64).ravel(), minlength=n * n).reshape(n, n)


def iou_table(cm):
    tp = np.diag(cm).astype(np.float64)
    den = cm.sum(0) + cm.sum(1) - tp
    iou = np.where(den > 0, tp / np.maximum(den, 1), np.nan)
    return {c: (None if np.isnan(v) else round(100 * float(v), 2)) for c, v in zip(BEV_CLASSES, iou)}, round(
        100 * float(np.nanmean(iou)), 2)


def python_ipm(cams, homs, h, w):
    """[N,h,w] baseline at network resolution from class-index cameras [N,4,h,w]."""
    ys = (np.arange(h) * 2 + 1) / h - 1
    xs = (np.arange(w) * 2 + 1) / w - 1
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    az = np.arctan2(-gy * h / w, gx)  # ground y = -y_n * (h/w) * ext_x / 2, ground x = x_n * ext_x / 2
    out = np.full((len(cams), h, w), OBSTACLE, np.uint8)  # uncovered: the baseline has no colour
    covered = np.zeros((h, w), bool)
    for c, cam in enumerate(CAMERAS):
        p = np.einsum("ij,jhw->ihw", homs[c].astype(np.float64), np.stack([gx, gy, np.ones_like(gx)]))
        z = p[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = p[0] / z, p[1] / z
        col = np.floor((u + 1) / 2 * w).astype(np.int64)
        row = np.floor((v + 1) / 2 * h).astype(np.int64)
        d = np.angle(np.exp(1j * (az - YAW[cam])))
        ok = (z > 0) & (np.abs(d) < math.pi / 2) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        r, q = row[ok], col[ok]
        vals = cams[:, c][:, r, q]
        vals = np.where(vals == SKY, OBSTACLE, vals)
        out[:, ok] = vals
        covered |= ok
    return out, covered


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="one split folder")
    ap.add_argument("--model", default=os.path.join(HERE, "..", "weights", "bev_unetxst.onnx"))
    ap.add_argument("--ipm-dir")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    import onnxruntime as ort

    meta = json.load(open(os.path.splitext(a.model)[0] + ".json"))
    h, w = meta["config"]["h"], meta["config"]["w"]
    hj = json.load(open(os.path.join(os.path.dirname(a.model), meta["homographies"])))
    homs = np.stack([np.array(hj["cameras"][c]["bev_to_camera_normalized"]) for c in CAMERAS]).astype(np.float32)
    cams, label, names = load_split(a.data, h, w)
    ih, iw = meta["inputs"]["front"][2:]  # cameras at a multiple of the grid (in_factor models)
    net_cams = cams if (ih, iw) == (h, w) else load_split(a.data, ih, iw)[0]
    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    sess = ort.InferenceSession(a.model, so, providers=["CPUExecutionProvider"])
    classes = np.arange(10, dtype=np.uint8)[None, :, None, None]
    cm_net = np.zeros((10, 10), np.int64)
    for i in range(len(cams)):
        # one-hot; an index outside the palette (255) gives all zeros, as in training
        feeds = {c: (net_cams[i, k][None, None] == classes).astype(np.float32) for k, c in enumerate(CAMERAS)}
        feeds["homographies"] = homs
        (logits,) = sess.run(["logits"], feeds)
        cm_net += confusion(label[i], logits[0].argmax(0))
    if a.ipm_dir:
        ipm = np.stack([load_png_index(os.path.join(a.ipm_dir, n), BEV_LUT, h, w) for n in names])
        ipm_src = f"examples/ipm PNGs in {a.ipm_dir}"
    else:
        ipm, _ = python_ipm(cams, homs, h, w)
        ipm_src = "training/evaluate.py python_ipm (network resolution)"
    cm_ipm = confusion(label, ipm)
    net_iou, net_miou = iou_table(cm_net)
    ipm_iou, ipm_miou = iou_table(cm_ipm)
    res = {"frames": len(cams), "grid": [h, w], "network": {"miou": net_miou, "iou": net_iou},
           "ipm": {"miou": ipm_miou, "iou": ipm_iou, "source": ipm_src},
           "ratio": round(net_miou / ipm_miou, 3) if ipm_miou else None}
    if not a.json:
        print(f"{'class':<12} {'network':>8} {'ipm':>8}")
        for c in BEV_CLASSES:
            f = lambda v: "-" if v is None else f"{v:.2f}"
            print(f"{c:<12} {f(net_iou[c]):>8} {f(ipm_iou[c]):>8}")
        print(f"{'mIoU':<12} {net_miou:>8.2f} {ipm_miou:>8.2f}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
