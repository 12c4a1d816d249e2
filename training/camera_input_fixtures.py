"""Fixtures of tests/camera_input.rs: what `--rgb` hands a BEV network that takes the segmenter's
class probabilities (weights json "camera_input": "probabilities"), computed with onnxruntime
and numpy as segment_split.py --probs does, independently of the runtime.

    /work/venv/bin/python training/camera_input_fixtures.py [--segmenter weights/segformer_skip_256x512.onnx]
        [--model weights/bev_unetxst.onnx] [--image tests/fixtures/segformer/shipped_skip/input.png]
        [--out tests/fixtures/camera_input]

The image is used as all four cameras of one frame. Writes OUT/spec.json, OUT/probs.npy (the
probabilities of one camera on the network's camera grid, every STEP-th row and column, float32
[C, h/STEP, w/STEP]), OUT/bev_probabilities.npy and OUT/bev_one_hot.npy (the BEV network's argmax
[h, w] as float32 with the probabilities / with the one-hot of the segmenter's argmax as inputs).
Regenerate when the segmenter or the model changes.
"""

import argparse
import json
import os
import sys

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
from data import CAMERAS, crop_resize_index  # noqa: E402
from segformer_export import MEAN, STD  # noqa: E402
from segment_split import bilinear_taps, resize_float  # noqa: E402

STEP = 4


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--segmenter", default="weights/segformer_skip_256x512.onnx")
    ap.add_argument("--model", default="weights/bev_unetxst.onnx")
    ap.add_argument("--image", default="tests/fixtures/segformer/shipped_skip/input.png")
    ap.add_argument("--out", default="tests/fixtures/camera_input")
    a = ap.parse_args()
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    seg = ort.InferenceSession(os.path.join(REPO, a.segmenter), so, providers=["CPUExecutionProvider"])
    _, _, h, w = seg.get_inputs()[0].shape
    img = Image.open(os.path.join(REPO, a.image)).convert("RGB")
    x = resize_float(img, w, h)
    mean = np.array(MEAN, np.float32).reshape(3, 1, 1)
    std = np.array(STD, np.float32).reshape(3, 1, 1)
    logits = seg.run(None, {seg.get_inputs()[0].name: ((x - mean) / std)[None]})[0][0]

    meta = json.load(open(os.path.splitext(os.path.join(REPO, a.model))[0] + ".json"))
    oh, ow = meta["inputs"]["front"][2:]
    rows, cols = crop_resize_index(img.height, img.width, oh, ow)
    r0, r1, wr = bilinear_taps(logits.shape[1], img.height, rows)
    c0, c1, wc = bilinear_taps(logits.shape[2], img.width, cols)
    v = logits[:, r0] * (1 - wr)[None, :, None] + logits[:, r1] * wr[None, :, None]
    v = (v[:, :, c0] * (1 - wc)[None, None, :] + v[:, :, c1] * wc[None, None, :]).astype(np.float64)
    e = np.exp(v - v.max(0, keepdims=True))
    probs = (e / e.sum(0, keepdims=True)).astype(np.float32)  # [C, oh, ow]; the class map is the identity
    one_hot = (v.argmax(0)[None] == np.arange(v.shape[0])[:, None, None]).astype(np.float32)

    hj = json.load(open(os.path.join(os.path.dirname(os.path.join(REPO, a.model)), meta["homographies"])))
    homs = np.stack([np.array(hj["cameras"][c]["bev_to_camera_normalized"]) for c in CAMERAS]).astype(np.float32)
    net = ort.InferenceSession(os.path.join(REPO, a.model), so, providers=["CPUExecutionProvider"])

    def bev(cam):
        feeds = {c: cam[None] for c in CAMERAS}
        feeds["homographies"] = homs
        out = net.run(["logits"], feeds)[0][0]
        top2 = np.sort(out, 0)[-2:]
        return out.argmax(0).astype(np.float32), float(np.quantile(top2[1] - top2[0], 0.01))

    os.makedirs(os.path.join(REPO, a.out), exist_ok=True)
    np.save(os.path.join(REPO, a.out, "probs.npy"), np.ascontiguousarray(probs[:, ::STEP, ::STEP]))
    b_soft, m_soft = bev(probs)
    b_hard, m_hard = bev(one_hot)
    np.save(os.path.join(REPO, a.out, "bev_probabilities.npy"), b_soft)
    np.save(os.path.join(REPO, a.out, "bev_one_hot.npy"), b_hard)
    spec = {"segmenter": a.segmenter, "model": a.model, "image": a.image, "step": STEP,
            "camera_grid": [oh, ow], "onnxruntime": ort.__version__,
            "cells_differing_soft_vs_one_hot": int((b_soft != b_hard).sum()),
            "top2_margin_q01": {"probabilities": m_soft, "one_hot": m_hard}}
    with open(os.path.join(REPO, a.out, "spec.json"), "w") as f:
        json.dump(spec, f, indent=1)
    print(json.dumps(spec))


if __name__ == "__main__":
    main()
