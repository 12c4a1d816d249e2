"""Per-class logit biases for the segmenter, tuned for pixel mIoU on a calibration split (issue 20).

    /work/venv/bin/python training/calibrate_seg_bias.py --split CAL/train --probs CAL/train_prob.npz \
        [--val DATA/val --val-probs VAL_prob.npz --bev-ckpt runs/NAME/best.pt] \
        [--segmenter weights/segformer_skip_256x512.onnx --out OUT.onnx]

The segmenter's argmax over-calls some rare classes on small, far objects (session 9: about 3x as
many pixels called bus as there are bus pixels on photo_test). A constant added to a class's
logit shifts its decision boundary; because the runtime resizes the logits bilinearly (weights
summing to 1) before the argmax, a constant per class commutes with the resize, so it can be
folded into the segmenter's last bias (the `post` conv of the skip head, whose output is added
to the upsampled SegFormer logits) and the runtime needs nothing new.

The biases are tuned by coordinate ascent (grid --step over +-range, --rounds passes, the road
held at 0) for the pixel mIoU of the segment_split.py --probs float16 camera grids of a
calibration split that neither network was trained on (log p differs from the logits by a
per-pixel constant, so argmax(log p + b) is the argmax of the biased logits), on a fixed random
sample of --pixels pixels. With --val / --val-probs / --bev-ckpt the BEV network's mIoU on the
val split is computed on the one-hot of the biased and the unbiased argmax (the decision: a
pixel-mIoU gain that the BEV network does not turn into BEV mIoU is not kept). --out writes the
segmenter with the biases folded in (checked against onnxruntime on one random input).
"""

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import INPUT_CLASSES, load_split  # noqa: E402
from calibrate_bias import coordinate_ascent, load_frames_npz  # noqa: E402
from evaluate import iou_table  # noqa: E402

N = 10


def pix_miou(logp, truth, bias):
    pred = (logp + bias[:, None]).argmax(0)
    cm = np.bincount(truth * N + pred, minlength=N * N).reshape(N, N)
    tp = np.diag(cm).astype(np.float64)
    den = cm.sum(0) + cm.sum(1) - tp
    iou = np.where(den > 0, tp / np.maximum(den, 1), np.nan)
    return float(np.nanmean(iou)) * 100, iou * 100


def tune(logp, truth, rng_, step, rounds):
    """Per-class logit biases (class 0 held at 0) for the pixel mIoU: calibrate_bias.py's
    coordinate ascent."""
    return coordinate_ascent(lambda b: pix_miou(logp, truth, b)[0], N, 0, rng_, step, rounds)


def sample(probs, cams_true, n, seed):
    """log p [C, n] and the true classes [n] at n random camera pixels."""
    rng = np.random.default_rng(seed)
    f, k, _, h, w = probs.shape
    i = rng.integers(0, f, n)
    j = rng.integers(0, k, n)
    y = rng.integers(0, h, n)
    x = rng.integers(0, w, n)
    p = probs[i, j, :, y, x].astype(np.float32).T  # [C, n]
    return np.log(np.maximum(p, 1e-6)), cams_true[i, j, y, x].astype(np.int64)


def bev_miou(ckpt, split, probs, bias):
    import torch

    from model import build

    torch.set_num_threads(1)
    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    m = build(ck["config"])
    m.load_state_dict(ck["model"])
    m.eval()
    homs = torch.from_numpy(np.array(ck["homographies"], np.float32))
    lab = load_split(split, ck["config"]["h"], ck["config"]["w"])[1]
    out = {}
    for name, b in (("unbiased", np.zeros(N, np.float32)), ("biased", bias)):
        cm = np.zeros(N * N, np.int64)
        with torch.no_grad():
            for s in range(0, len(probs), 10):
                lp = np.log(np.maximum(probs[s : s + 10].astype(np.float32), 1e-6)) + b[None, None, :, None, None]
                cls = lp.argmax(2)
                x = torch.from_numpy(np.eye(N, dtype=np.float32)[cls]).permute(0, 1, 4, 2, 3).contiguous()
                pred = m.forward_batch(x, homs).argmax(1).numpy()
                cm += np.bincount((lab[s : s + 10].astype(np.int64) * N + pred).ravel(), minlength=N * N)
        out[name] = iou_table(cm.reshape(N, N))
    return out


def fold(segmenter, bias, out):
    import onnx
    import onnxruntime as ort
    from onnx import numpy_helper

    m = onnx.load(segmenter)
    last = m.graph.node[-1]
    post = [n for n in m.graph.node if n.output[0] in last.input and n.op_type == "Conv"]
    if last.op_type != "Add" or last.output[0] != m.graph.output[0].name or len(post) != 1 or len(post[0].input) < 3:
        raise ValueError(f"{segmenter}: the logits are not Add(Resize, Conv with bias); cannot fold")
    init = {t.name: t for t in m.graph.initializer}
    b = init[post[0].input[2]]
    v = numpy_helper.to_array(b).astype(np.float32) + bias
    b.CopyFrom(numpy_helper.from_array(v.astype(np.float32), b.name))
    onnx.save(m, out)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s0 = ort.InferenceSession(segmenter, so, providers=["CPUExecutionProvider"])
    s1 = ort.InferenceSession(out, so, providers=["CPUExecutionProvider"])
    inp = s0.get_inputs()[0]
    x = np.random.default_rng(0).standard_normal([d if isinstance(d, int) else 1 for d in inp.shape]).astype(np.float32)
    d = s1.run(None, {inp.name: x})[0] - s0.run(None, {inp.name: x})[0]
    err = float(np.abs(d - bias[None, :, None, None]).max())
    if err > 1e-4:
        raise ValueError(f"folded file differs by {err} from logits + bias")
    return err


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", required=True, help="calibration split (its camera class images are the truth)")
    ap.add_argument("--probs", required=True, help="segment_split.py --probs float16 npz of --split")
    ap.add_argument("--size", default="128x256", help="the npz's camera grid HxW")
    ap.add_argument("--pixels", type=int, default=3_000_000)
    ap.add_argument("--range", type=float, default=3.0)
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val")
    ap.add_argument("--val-probs")
    ap.add_argument("--bev-ckpt")
    ap.add_argument("--segmenter")
    ap.add_argument("--out")
    ap.add_argument("--report", help="JSON report path")
    a = ap.parse_args()
    if a.val and not a.val_probs:
        ap.error("--val needs --val-probs (segment_split.py --probs npz of the val split)")
    if a.bev_ckpt and not a.val:
        ap.error("--bev-ckpt scores the BEV network on --val: give --val and --val-probs")
    if a.out and not a.segmenter:
        ap.error("--out writes --segmenter with the biases folded in: give --segmenter")
    t0 = time.time()
    h, w = (int(v) for v in a.size.split("x"))
    cams_true, _, names = load_split(a.split, h, w)
    probs = load_frames_npz(a.probs, a.split, names)["probs"]
    logp, truth = sample(probs, cams_true, a.pixels, a.seed)
    bias, best = tune(logp, truth, a.range, a.step, a.rounds)
    m0, iou0 = pix_miou(logp, truth, np.zeros(N, np.float32))
    # A second, independent pixel sample of the same frames, and split halves of the frames.
    logp2, truth2 = sample(probs, cams_true, a.pixels, a.seed + 1)
    rep = {"bias": {c: float(b) for c, b in zip(INPUT_CLASSES, bias)},
           "calibration": {"frames": len(names), "pixels": a.pixels, "miou_before": round(m0, 2),
                           "miou_after": round(best, 2),
                           "iou_before": {c: round(float(v), 2) for c, v in zip(INPUT_CLASSES, iou0)},
                           "iou_after": {c: round(float(v), 2) for c, v in
                                         zip(INPUT_CLASSES, pix_miou(logp, truth, bias)[1])},
                           "second_sample": [round(pix_miou(logp2, truth2, np.zeros(N, np.float32))[0], 2),
                                             round(pix_miou(logp2, truth2, bias)[0], 2)]}}
    half = len(names) // 2
    sh = []
    for tr, te in ((slice(0, half), slice(half, None)), (slice(half, None), slice(0, half))):
        lt, tt = sample(probs[tr], cams_true[tr], a.pixels // 2, a.seed + 2)
        lv, tv = sample(probs[te], cams_true[te], a.pixels // 2, a.seed + 3)
        b, _ = tune(lt, tt, a.range, a.step, a.rounds)
        sh.append([round(pix_miou(lv, tv, np.zeros(N, np.float32))[0], 2), round(pix_miou(lv, tv, b)[0], 2)])
    rep["calibration"]["split_half"] = sh
    print(json.dumps(rep, indent=1), flush=True)
    if a.val:
        vt, _, vn = load_split(a.val, h, w)
        vp = load_frames_npz(a.val_probs, a.val, vn)["probs"]
        vl, vtr = sample(vp, vt, a.pixels, a.seed)
        rep["val_pixel_miou"] = [round(pix_miou(vl, vtr, np.zeros(N, np.float32))[0], 2),
                                 round(pix_miou(vl, vtr, bias)[0], 2)]
        if a.bev_ckpt:
            bm = bev_miou(a.bev_ckpt, a.val, vp, bias)
            rep["val_bev"] = {k: {"miou": v[1], "iou": v[0]} for k, v in bm.items()}
        print(json.dumps({k: rep[k] for k in ("val_pixel_miou", "val_bev") if k in rep}, indent=1), flush=True)
    if a.out:
        rep["fold_check_max_abs_diff"] = fold(a.segmenter, bias, a.out)
        print(f"wrote {a.out}")
    rep["seconds"] = round(time.time() - t0, 1)
    if a.report:
        with open(a.report, "w") as f:
            json.dump(rep, f, indent=1)
    print(f"{rep['seconds']} s")


if __name__ == "__main__":
    main()
