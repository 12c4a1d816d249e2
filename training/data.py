"""Dataset: PNG split folders -> cached uint8 class-index arrays -> one-hot batches.

Layout (make_dataset): SPLIT/{front,rear,left,right,bev+occlusion}/<name>.png, RGB8, exact
palette colours. Each split is decoded once into SPLIT_CACHE.npz (cams [N,4,h,w], label [N,h,w],
uint8 class indices; 255 = colour outside the palette, which one-hot encodes to all zeros), so an
epoch costs only the one-hot expansion.

Crop and resize (the notes' 'network-resolution homographies'): the native image (Hn x Wn) is
centre-cropped to the network aspect (hc = round(Wn*h/w) rows from row (Hn-hc)//2) and resized to
(h, w) by nearest neighbour at pixel centres: source row = row0 + floor((2i+1)*hc / (2h)), column
floor((2j+1)*Wn / (2w)) -- the runtime's CropResize (src/bev/geometry.rs), integer for integer.
The label goes through exactly the same mapping.
"""

import csv
import os

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
PALETTES = os.path.join(HERE, "..", "palettes")
CAMERAS = ("front", "rear", "left", "right")
LABEL_DIR = "bev+occlusion"
UNKNOWN = 255


def read_palette(path):
    """(class names in index order, {rgb24: index})."""
    names, lut = {}, {}
    with open(path) as f:
        for row in csv.reader(l for l in f if not l.startswith("#") and l.strip()):
            idx, name, r, g, b = int(row[0]), row[1], int(row[2]), int(row[3]), int(row[4])
            names.setdefault(idx, name)
            lut[(r << 16) | (g << 8) | b] = idx
    return [names[i] for i in range(len(names))], lut


INPUT_CLASSES, INPUT_LUT = read_palette(os.path.join(PALETTES, "cam2bev_input_10.csv"))
BEV_CLASSES, BEV_LUT = read_palette(os.path.join(PALETTES, "cam2bev_bev_9_occl.csv"))


def crop_resize_index(hn, wn, h, w):
    """Row and column source indices of the centre crop + nearest resize, integer for integer
    the same as the runtime's src/bev/geometry.rs CropResize (see module doc)."""
    if hn * w >= h * wn:
        ch, cw = min(max(round(wn * h / w), 1), hn), wn
    else:
        ch, cw = hn, min(max(round(hn * w / h), 1), wn)
    r0, c0 = (hn - ch) // 2, (wn - cw) // 2

    def idx(n_out, n_crop, off):
        i = np.arange(n_out, dtype=np.int64)
        return off + np.minimum((2 * i + 1) * n_crop // (2 * n_out), n_crop - 1)

    return idx(h, ch, r0), idx(w, cw, c0)


def encode(rgb, lut):
    """HxWx3 uint8 -> HxW uint8 class index (UNKNOWN outside the palette)."""
    key = (rgb[..., 0].astype(np.int32) << 16) | (rgb[..., 1].astype(np.int32) << 8) | rgb[..., 2]
    keys = np.array(sorted(lut), dtype=np.int32)
    vals = np.array([lut[k] for k in sorted(lut)], dtype=np.uint8)
    pos = np.clip(np.searchsorted(keys, key), 0, len(keys) - 1)
    return np.where(keys[pos] == key, vals[pos], UNKNOWN).astype(np.uint8)


def load_png_index(path, lut, h, w, native=None):
    img = np.asarray(Image.open(path).convert("RGB"))
    if native is not None and img.shape[:2] != native:
        raise ValueError(f"{path}: size {img.shape[1]}x{img.shape[0]}, expected {native[1]}x{native[0]}")
    rows, cols = crop_resize_index(img.shape[0], img.shape[1], h, w)
    return encode(img[rows][:, cols], lut)


def frame_names(split_dir):
    names = None
    for sub in CAMERAS + (LABEL_DIR,):
        d = os.path.join(split_dir, sub)
        if not os.path.isdir(d):
            raise FileNotFoundError(f"{split_dir}: missing folder {sub}/")
        n = sorted(f for f in os.listdir(d) if f.endswith(".png"))
        if names is None:
            names = n
        elif n != names:
            raise ValueError(f"{split_dir}: file names in {sub}/ differ from {CAMERAS[0]}/")
    if not names:
        raise ValueError(f"{split_dir}: no frames")
    return names


def load_split(split_dir, h, w, cache_dir=None):
    """(cams uint8 [N,4,h,w], label uint8 [N,h,w], names), cached beside the split."""
    split_dir = os.path.abspath(split_dir)
    cache_dir = cache_dir or os.path.dirname(split_dir)
    cache = os.path.join(cache_dir, f"{os.path.basename(split_dir)}_cache_{h}x{w}.npz")
    names = frame_names(split_dir)
    if os.path.exists(cache):
        z = np.load(cache)
        if list(z["names"]) == names:
            return z["cams"], z["label"], names
    cams = np.empty((len(names), 4, h, w), np.uint8)
    label = np.empty((len(names), h, w), np.uint8)
    native = None
    for i, n in enumerate(names):
        for c, cam in enumerate(CAMERAS):
            p = os.path.join(split_dir, cam, n)
            cams[i, c] = load_png_index(p, INPUT_LUT, h, w, native)
            if native is None:
                native = Image.open(p).size[::-1]
        lab = load_png_index(os.path.join(split_dir, LABEL_DIR, n), BEV_LUT, h, w, native)
        if (lab == UNKNOWN).any():
            raise ValueError(f"{split_dir}/{LABEL_DIR}/{n}: colours outside the BEV palette")
        label[i] = lab
    tmp = cache + ".tmp.npz"
    np.savez(tmp, cams=cams, label=label, names=np.array(names))
    os.replace(tmp, cache)
    return cams, label, names


def one_hot(idx, n=10):
    """uint8 torch tensor [..., h, w] -> float [..., n, h, w]; UNKNOWN -> all zeros."""
    import torch

    ar = torch.arange(n, dtype=torch.uint8).view(n, 1, 1)
    return (idx.unsqueeze(-3) == ar).float()


def class_weights(label, n=10, floor=0.1):
    """w_c = ln(1/f_c) from the training labels' class shares.

    A class absent from the training labels has f_c = 0; it never is a target, so its weight does
    not enter the loss; it is set to the largest present weight to keep the vector finite. The
    floor keeps a class that covers > 90 % of cells from getting a zero or negative weight.
    """
    counts = np.bincount(label.reshape(-1), minlength=n)[:n].astype(np.float64)
    f = counts / counts.sum()
    w = np.full(n, np.nan)
    w[f > 0] = np.log(1.0 / f[f > 0])
    w[f == 0] = np.nanmax(w)
    return np.maximum(w, floor), f
