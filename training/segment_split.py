"""Segments a `make_dataset --rgb` split's photos with an ONNX segmenter (onnxruntime), so the
BEV network can be trained on what `run_bev --rgb` feeds it (issue 20).

    /work/venv/bin/python training/segment_split.py --split DATA/train --out DATA/train_seg_128x256.npz \
        [--segmenter weights/segformer_tiny.onnx] [--size 128x256] [--probs uint8|float16]

Writes OUT (npz): `cams` uint8 [N, 4, h, w], the segmenter's input classes for every frame of
SPLIT/<camera>-rgb/ (cameras front, rear, left, right) at the BEV network's camera size, and
`names`; training/train.py --train-seg / --val-seg pairs them with the split's exact labels.
With --probs also `probs` [N, 4, C, h, w]: the softmax over the segmenter's logits at the same
camera pixels (what `run_bev --rgb` hands a network whose weights json says
"input": "probabilities"), uint8 = round(255 p) (2,643 frames: 3.5 GB) or float16 (exact to
~5e-4, for val splits, where the Python score is checked against the runtime's). The
processing is the runtime's (src/pipeline/segmenter.rs): RGB resized to the segmenter input with
PIL's antialiased bilinear in float (no 8-bit rounding, as the runtime), ImageNet mean/std, logits
resized back to the photo's size bilinearly with half-pixel centres (= torch interpolate
align_corners=False), argmax (first on ties); the class map is the identity (the shipped
segmenters' classes are the input classes); then the camera centre crop + nearest resize of
training/data.py (the runtime's CropResize). The default --segmenter is the old
weights/segformer_tiny.onnx (what the session-1 commands used); `run_bev --rgb` defaults to
weights/segformer_skip_256x512.onnx, so pass that for data that matches today's photo path. Only the pixels that
crop/resize keeps are computed: the bilinear upsample is evaluated at those rows and columns, which
gives the same values as upsampling the whole frame and then picking them, for 1/18 of the work.
"""

import argparse
import os
import sys
import time

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import CAMERAS, crop_resize_index, frame_names  # noqa: E402
from segformer_export import MEAN, STD  # noqa: E402


def bilinear_taps(n_in, n_out, idx):
    """Half-pixel bilinear upsample taps (n_in -> n_out, edge-clamped) at output positions idx:
    (i0, i1, weight of i1)."""
    src = np.maximum((idx + 0.5) * n_in / n_out - 0.5, 0.0)
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, (src - i0).astype(np.float32)


def resize_float(img, w, h):
    """RGB PIL image -> float32 [3, h, w] in 0..1, PIL's antialiased bilinear per channel in float
    ('F' mode): the runtime resizes the 8-bit frame in f32 without rounding back to 8 bits (a
    uint8 resize changes ~0.06 % of the segmenter's argmax cells)."""
    arr = np.asarray(img, np.float32)
    chans = [Image.fromarray(np.ascontiguousarray(arr[..., c]), "F").resize((w, h), Image.BILINEAR)
             for c in range(3)]
    return np.stack([np.asarray(c) for c in chans]) / 255.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", required=True, help="split folder with <camera>-rgb/ photos")
    ap.add_argument("--out", required=True, help="output .npz (cams [N,4,h,w] uint8, names)")
    ap.add_argument("--segmenter", default=os.path.join(HERE, "..", "weights", "segformer_tiny.onnx"))
    ap.add_argument("--size", default="128x256", help="BEV network camera size HxW")
    ap.add_argument("--probs", choices=("uint8", "float16"), help="also write `probs`, the segmenter's class "
                    "probabilities at the camera pixels (uint8: round(255 p))")
    a = ap.parse_args()
    import onnxruntime as ort

    oh, ow = (int(v) for v in a.size.split("x"))
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(a.segmenter, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    _, _, h, w = inp.shape
    mean = np.array(MEAN, np.float32).reshape(3, 1, 1)
    std = np.array(STD, np.float32).reshape(3, 1, 1)
    names = frame_names(a.split)
    for c in CAMERAS:
        missing = [n for n in names if not os.path.exists(os.path.join(a.split, c + "-rgb", n))]
        if missing:
            raise FileNotFoundError(f"{a.split}/{c}-rgb/: no photo for {len(missing)} frames, e.g. {missing[0]}")
    cams = np.empty((len(names), len(CAMERAS), oh, ow), np.uint8)
    n_cls = sess.get_outputs()[0].shape[1]
    probs = np.empty((len(names), len(CAMERAS), n_cls, oh, ow), a.probs) if a.probs else None
    taps = {}
    t0 = time.time()
    for i, n in enumerate(names):
        for k, c in enumerate(CAMERAS):
            img = Image.open(os.path.join(a.split, c + "-rgb", n)).convert("RGB")
            x = resize_float(img, w, h)
            logits = sess.run(None, {inp.name: ((x - mean) / std)[None]})[0][0]  # [C, lh, lw]
            key = (img.height, img.width) + logits.shape[1:]
            if key not in taps:
                rows, cols = crop_resize_index(img.height, img.width, oh, ow)
                taps[key] = (bilinear_taps(logits.shape[1], img.height, rows),
                             bilinear_taps(logits.shape[2], img.width, cols))
            (r0, r1, wr), (c0, c1, wc) = taps[key]
            v = logits[:, r0] * (1 - wr)[None, :, None] + logits[:, r1] * wr[None, :, None]
            v = v[:, :, c0] * (1 - wc)[None, None, :] + v[:, :, c1] * wc[None, None, :]
            cams[i, k] = v.argmax(0)
            if probs is not None:
                e = np.exp(v - v.max(0, keepdims=True))
                p = e / e.sum(0, keepdims=True)
                probs[i, k] = np.rint(p * 255) if a.probs == "uint8" else p
        if (i + 1) % 50 == 0:
            print(f"{time.strftime('%H:%M:%S')} {i + 1}/{len(names)} frames ({time.time() - t0:.0f} s)", flush=True)
    tmp = a.out + ".tmp.npz"
    extra = {"probs": probs} if probs is not None else {}
    np.savez(tmp, cams=cams, names=np.array(names), **extra)
    os.replace(tmp, a.out)
    print(f"wrote {a.out}: {len(names)} frames, {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
