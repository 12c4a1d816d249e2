"""Upper bound of a segmenter by its output resolution (issue 20): copies a split with every
camera class image replaced by what a *perfect* segmenter with an HxW output grid would hand the
BEV network through the runtime, so `evaluate` on the copy scores the BEV network on it.

    /work/venv/bin/python training/degrade_split.py --split DIR --out DIR --grid 32x64 [--mode bilinear]

A perfect segmenter's output cell is the class image's nearest pixel at the cell centre (one-hot
logits); `--mode bilinear` then resizes the one-hot logits back to the camera size bilinearly
with half-pixel centres and argmaxes (what `run_bev --rgb` does with logits), `--mode nearest`
resizes the cells back by nearest neighbour. Pixels outside the palette stay outside it (they
are ignored by training and map to no class). The photos and the BEV labels are linked, not copied.
"""

import argparse
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import CAMERAS, INPUT_LUT, UNKNOWN, encode  # noqa: E402

N = 10


def palette_colours():
    """One RGB colour per input class (the first palette row of each index)."""
    colours = {}
    for key, idx in sorted(INPUT_LUT.items(), key=lambda kv: kv[0]):
        colours.setdefault(idx, ((key >> 16) & 255, (key >> 8) & 255, key & 255))
    # Prefer the class's canonical colour (the first row of the CSV), not the smallest key.
    with open(os.path.join(HERE, "..", "palettes", "cam2bev_input_10.csv")) as f:
        seen = set()
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            row = line.strip().split(",")
            idx = int(row[0])
            if idx not in seen:
                colours[idx] = (int(row[2]), int(row[3]), int(row[4]))
                seen.add(idx)
    return np.array([colours[i] for i in range(N)], np.uint8)


def degrade(label, gh, gw, mode):
    """label uint8 [H,W] -> the class image a perfect segmenter with a gh x gw grid yields."""
    hn, wn = label.shape
    rows = np.minimum(((2 * np.arange(gh) + 1) * hn) // (2 * gh), hn - 1)
    cols = np.minimum(((2 * np.arange(gw) + 1) * wn) // (2 * gw), wn - 1)
    cells = label[rows][:, cols]
    if mode == "nearest":
        r = np.minimum((np.arange(hn) * gh) // hn, gh - 1)
        c = np.minimum((np.arange(wn) * gw) // wn, gw - 1)
        return cells[r][:, c]
    known = cells != UNKNOWN
    onehot = np.zeros((N, gh, gw), np.float32)
    onehot[cells[known], np.nonzero(known)[0], np.nonzero(known)[1]] = 1.0
    up = F.interpolate(torch.from_numpy(onehot)[None], size=(hn, wn), mode="bilinear", align_corners=False)[0]
    out = up.argmax(0).numpy().astype(np.uint8)
    out[up.max(0).values.numpy() <= 0] = UNKNOWN  # only unknown cells nearby
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--grid", default="32x64", help="segmenter output HxW")
    ap.add_argument("--mode", choices=("bilinear", "nearest"), default="bilinear")
    args = ap.parse_args()
    torch.set_num_threads(1)
    gh, gw = (int(v) for v in args.grid.lower().split("x"))
    colours = palette_colours()
    os.makedirs(args.out, exist_ok=True)
    for sub in sorted(os.listdir(args.split)):
        src = os.path.join(os.path.abspath(args.split), sub)
        dst = os.path.join(args.out, sub)
        if sub in CAMERAS or os.path.lexists(dst):
            continue
        os.symlink(src, dst)
    same = total = 0
    for cam in CAMERAS:
        os.makedirs(os.path.join(args.out, cam), exist_ok=True)
        for name in sorted(os.listdir(os.path.join(args.split, cam))):
            label = encode(np.asarray(Image.open(os.path.join(args.split, cam, name)).convert("RGB")), INPUT_LUT)
            out = degrade(label, gh, gw, args.mode)
            same += int((out == label).sum())
            total += label.size
            rgb = np.zeros(out.shape + (3,), np.uint8)
            known = out != UNKNOWN
            rgb[known] = colours[out[known]]
            Image.fromarray(rgb).save(os.path.join(args.out, cam, name))
    print(f"{args.out}: grid {gh}x{gw} ({args.mode}), {100 * same / total:.2f} % of camera pixels unchanged")


if __name__ == "__main__":
    main()
