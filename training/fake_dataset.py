"""A tiny stand-in dataset in make_dataset's layout, for developing the pipeline without the
generator (random palette-coloured rectangles; not learnable, not for metrics)."""

import argparse
import os

import numpy as np
from PIL import Image

from data import BEV_LUT, CAMERAS, INPUT_LUT, LABEL_DIR


def colours(lut):
    by_class = {}
    for k, v in sorted(lut.items()):
        by_class.setdefault(v, k)
    return [((k >> 16) & 255, (k >> 8) & 255, k & 255) for _, k in sorted(by_class.items())]


def rect_image(rng, cols, h, w, n=12):
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = cols[0]
    for _ in range(n):
        c = cols[rng.integers(len(cols))]
        y, x = rng.integers(h), rng.integers(w)
        img[y : y + rng.integers(10, h // 2), x : x + rng.integers(10, w // 2)] = c
    return img


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", default="604x964")
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.split("x"))
    rng = np.random.default_rng(a.seed)
    cin, cbev = colours(INPUT_LUT), colours(BEV_LUT)
    splits = {"train": a.frames, "val": max(2, a.frames // 4), "test": max(2, a.frames // 4)}
    for split, n in splits.items():
        for sub in CAMERAS + (LABEL_DIR,):
            os.makedirs(os.path.join(a.out, split, sub), exist_ok=True)
        for i in range(n):
            name = f"{i:06d}.png"
            for cam in CAMERAS:
                Image.fromarray(rect_image(rng, cin, h, w)).save(os.path.join(a.out, split, cam, name))
            Image.fromarray(rect_image(rng, cbev, h, w)).save(os.path.join(a.out, split, LABEL_DIR, name))


if __name__ == "__main__":
    main()
