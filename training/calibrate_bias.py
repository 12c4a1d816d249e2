"""Per-class output biases for a BEV network, tuned for mIoU on a calibration split (issue 20).

    /work/venv/bin/python training/calibrate_bias.py --ckpt runs/NAME/best.pt \
        --data CAL/train --seg CAL/train_seg_128x256.npz [--val DATA/val --val-seg VAL_seg.npz] \
        [--out runs/NAME/calibrated.pt] [--export-to runs/NAME/export_cal/bev_unetxst_rgb.onnx]

The argmax of the cross-entropy-trained logits is not the mIoU-optimal decision: a rare class's
IoU counts as much as the road's, and on segmented photos the network under- or over-calls the
small classes. A constant added to each class's logit moves the decision between classes; these
10 numbers are tuned by coordinate ascent (a grid of --step over +-`--range`, --rounds passes over
the classes, the bias of the class with the most cells held at 0) for the mIoU of the calibration
split, whose frames the network must not have been trained on (and which must not be the split
that selects, so that --val stays an honest score of the result). The biases are then folded into
the last 1x1 conv's bias (the network's logits are that conv's output), so the calibrated network
is the same graph with 10 other numbers: the runtime needs nothing new. The network's inputs are
the segment_split.py one-hot cameras (`cams`), as the shipped `--rgb` hand-off.

Writes --out (a checkpoint export.py / train.py --init-from take, with "output_bias" in its
config) and with --export-to the ONNX file + metadata via export.write_all. Prints the mIoU per
class before and after on the calibration split and on --val, and a split-half check on the
calibration split (biases tuned on the even frames scored on the odd ones and the reverse).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import BEV_CLASSES, load_split  # noqa: E402
from evaluate import iou_table  # noqa: E402
from model import build  # noqa: E402
from train import to_input  # noqa: E402

N = 10


def logits_of(model, cams, homs, batch=8):
    """float16 logits [N, 10, h, w] of the network on one-hot cameras [N, 4, h, w]."""
    out = []
    model.eval()
    with torch.no_grad():
        for i in range(0, len(cams), batch):
            out.append(model.forward_batch(to_input(cams[i : i + batch]), homs).numpy().astype(np.float16))
    return np.concatenate(out)


def confusion(logits, labels, bias):
    pred = (logits.astype(np.float32) + bias[None, :, None, None]).argmax(1)
    return np.bincount((labels.astype(np.int64) * N + pred).reshape(-1), minlength=N * N).reshape(N, N)


def miou(logits, labels, bias):
    return iou_table(confusion(logits, labels, bias))[1]


def tune(logits, labels, fixed, rng_, step, rounds):
    """Coordinate ascent on the per-class biases (class `fixed` held at 0) for the mIoU.

    Biases within +-rng_ change two classes' difference by at most 2 rng_, so a cell whose top
    logit leads the second by more than that keeps its argmax whatever the biases: those cells'
    confusion is counted once, and only the others are re-decided at each trial."""
    lg = np.moveaxis(logits.astype(np.float32), 1, -1).reshape(-1, N)  # [cells, C]
    y = labels.astype(np.int64).reshape(-1)
    top2 = np.partition(lg, N - 2, axis=1)[:, N - 2 :]
    open_ = top2[:, 1] - top2[:, 0] <= 2 * rng_
    base = np.bincount(y[~open_] * N + lg[~open_].argmax(1), minlength=N * N)
    lo, yo = lg[open_], y[open_] * N

    def score(b):
        cm = base + np.bincount(yo + (lo + b).argmax(1), minlength=N * N)
        return iou_table(cm.reshape(N, N))[1]

    return coordinate_ascent(score, N, fixed, rng_, step, rounds)


def coordinate_ascent(score, n, fixed, rng_, step, rounds):
    """The n biases (class `fixed` held at 0) that maximise `score(bias)`: each class in turn
    tries every value of the grid -rng_ .. rng_ in steps of `step` and keeps the best, for at
    most `rounds` passes or until a pass moves nothing. Returns (biases, best score)."""
    bias = np.zeros(n, np.float32)
    best = score(bias)
    grid = np.arange(-rng_, rng_ + 1e-6, step, dtype=np.float32)
    for _ in range(rounds):
        moved = False
        for c in range(n):
            if c == fixed:
                continue
            keep = bias[c]
            for v in grid:
                bias[c] = v
                m = score(bias)
                if m > best + 1e-9:
                    best, keep, moved = m, v, True
            bias[c] = keep
        if not moved:
            break
    return bias, best


def load_frames_npz(path, split, names):
    """The npz at `path` (segment_split.py's), checked to hold the frames `names` of `split`."""
    z = np.load(path)
    if list(z["names"]) != list(names):
        raise ValueError(f"{path}: its frames are not those of {split}")
    return z


def load_cams(split, seg, h, w):
    _, lab, names = load_split(split, h, w)
    return load_frames_npz(seg, split, names)["cams"], lab


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--data", required=True, help="calibration split folder (labels)")
    ap.add_argument("--seg", required=True, help="segment_split.py npz of --data")
    ap.add_argument("--val", help="a split scored before / after (not used for the tuning)")
    ap.add_argument("--val-seg")
    ap.add_argument("--range", type=float, default=2.0)
    ap.add_argument("--step", type=float, default=0.1)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out")
    ap.add_argument("--export-to")
    a = ap.parse_args()
    if a.val and not a.val_seg:
        ap.error("--val needs --val-seg (segment_split.py's npz of the val split)")
    torch.set_num_threads(a.threads)
    t0 = time.time()
    ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
    cfg = ck["config"]
    model = build(cfg)
    model.load_state_dict(ck["model"])
    homs = torch.from_numpy(np.array(ck["homographies"], np.float32))
    h, w = cfg["h"], cfg["w"]
    cams, lab = load_cams(a.data, a.seg, h, w)
    lg = logits_of(model, cams, homs)
    print(f"calibration logits: {len(lg)} frames, {time.time() - t0:.0f} s", flush=True)
    fixed = int(np.bincount(lab.reshape(-1), minlength=N).argmax())
    bias, best = tune(lg, lab, fixed, a.range, a.step, a.rounds)
    before = iou_table(confusion(lg, lab, np.zeros(N, np.float32)))
    after = iou_table(confusion(lg, lab, bias))
    report = {"bias": {c: round(float(b), 3) for c, b in zip(BEV_CLASSES, bias)},
              "calibration": {"frames": len(lg), "before": before[1], "after": after[1],
                              "iou_before": before[0], "iou_after": after[0]}}
    # Split-half: how much of the gain survives on frames the biases were not tuned on.
    halves = []
    for k in (0, 1):
        tr, te = np.arange(k, len(lg), 2), np.arange(1 - k, len(lg), 2)
        b, _ = tune(lg[tr], lab[tr], fixed, a.range, a.step, a.rounds)
        halves.append((miou(lg[te], lab[te], np.zeros(N, np.float32)), miou(lg[te], lab[te], b)))
    report["split_half"] = [{"before": x, "after": y} for x, y in halves]
    if a.val:
        vc, vl = load_cams(a.val, a.val_seg, h, w)
        vlg = logits_of(model, vc, homs)
        vb, va = iou_table(confusion(vlg, vl, np.zeros(N, np.float32))), iou_table(confusion(vlg, vl, bias))
        report["val"] = {"frames": len(vlg), "before": vb[1], "after": va[1], "iou_before": vb[0],
                         "iou_after": va[0]}
    report["seconds"] = round(time.time() - t0, 1)
    print(json.dumps(report, indent=1), flush=True)
    with torch.no_grad():
        model.cls.bias += torch.from_numpy(bias)
    cfg = dict(cfg)
    cfg["output_bias"] = {"bias": report["bias"], "calibration_split": os.path.abspath(a.data),
                          "calibration_seg": os.path.abspath(a.seg), "from_ckpt": os.path.abspath(a.ckpt),
                          "calibration_miou": [before[1], after[1]]}
    if a.out:
        ck2 = {k: v for k, v in ck.items() if k not in ("opt",)}
        ck2.update({"model": model.state_dict(), "config": cfg})
        torch.save(ck2, a.out)
        print(f"wrote {a.out}")
    if a.export_to:
        from export import write_all

        val = {"miou": report["val"]["after"], "iou": report["val"]["iou_after"]} if a.val else ck.get("best_val")
        meta = write_all(model, a.export_to, np.array(ck["homographies"], np.float32), ck["homography_source"], cfg,
                         ck["step"], val)
        # The biases were tuned on the one-hot hand-off, so that is what the file asks for, whatever
        # the network was trained on (its config's "camera_input" keeps that).
        mpath = os.path.splitext(a.export_to)[0] + ".json"
        meta["camera_input"] = "one_hot"
        if cfg.get("camera_input", "one_hot") != "one_hot":
            meta["camera_input_note"] = (f"trained on {cfg['camera_input']}; output biases tuned on the one-hot "
                                         "hand-off (training/calibrate_bias.py)")
        with open(mpath, "w") as f:
            json.dump(meta, f, indent=1)
        print(f"wrote {a.export_to} (onnxruntime vs torch {meta['onnxruntime_check']['max_abs_diff']:.2e})")


if __name__ == "__main__":
    main()
