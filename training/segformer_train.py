"""Trains the project's segmenter (issue 9): a SegFormer smaller than B0 that turns the photo-like
camera renders of `make_dataset --rgb` (<split>/<camera>-rgb/) into the 10 input classes of
palettes/cam2bev_input_10.csv (the class images in <split>/<camera>/), on CPU within a time budget.

    /work/venv/bin/python training/segformer_train.py --data DIR [--minutes 25] [--threads 1]
        [--size 128x256] [--out weights/segformer_tiny.onnx]

Every camera image (all four cameras) is one sample: the RGB frame is resized (PIL bilinear,
antialiased) to the segmenter's input size and normalised with the ImageNet mean/std, the class
image is nearest-resized to the same size (colours outside the palette are ignored). The loss is
cross-entropy on the logits resized bilinearly to the input size, weighted per class
(1/sqrt(share), so the rare person / two-wheeler classes count). The best checkpoint by val mIoU
is exported to ONNX (training/segformer_export.py) and scored on the held-out test split.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import CAMERAS, INPUT_CLASSES, INPUT_LUT, UNKNOWN, encode  # noqa: E402
from segformer_export import MEAN, STD, build_model, export_onnx  # noqa: E402

RGB_SUFFIX = "-rgb"

CONFIG = dict(
    depths=[1, 2, 2, 1],
    hidden_sizes=[16, 32, 64, 128],
    num_attention_heads=[1, 1, 2, 4],
    sr_ratios=[8, 4, 2, 1],
    decoder_hidden_size=64,
    num_labels=len(INPUT_CLASSES),
    hidden_dropout_prob=0.0,
    attention_probs_dropout_prob=0.0,
    classifier_dropout_prob=0.0,
    drop_path_rate=0.0,
)


def parse_size(s):
    h, w = (int(v) for v in s.lower().split("x"))
    return h, w


def load_split(split_dir, h, w):
    """(rgb uint8 [N,3,h,w], label uint8 [N,h,w]) over every frame and camera of the split."""
    names = sorted(f for f in os.listdir(os.path.join(split_dir, CAMERAS[0] + RGB_SUFFIX)) if f.endswith(".png"))
    if not names:
        raise ValueError(f"{split_dir}: no frames in {CAMERAS[0]}{RGB_SUFFIX}/")
    n = len(names) * len(CAMERAS)
    rgb = np.empty((n, 3, h, w), np.uint8)
    label = np.empty((n, h, w), np.uint8)
    k = 0
    for name in names:
        for cam in CAMERAS:
            img = Image.open(os.path.join(split_dir, cam + RGB_SUFFIX, name)).convert("RGB")
            cls = Image.open(os.path.join(split_dir, cam, name)).convert("RGB")
            if img.size != cls.size:
                raise ValueError(f"{split_dir}/{cam}{RGB_SUFFIX}/{name}: size {img.size}, class image {cls.size}")
            rgb[k] = np.asarray(img.resize((w, h), Image.BILINEAR)).transpose(2, 0, 1)
            label[k] = encode(np.asarray(cls.resize((w, h), Image.NEAREST)), INPUT_LUT)
            k += 1
    return rgb, label


def normalise(rgb_u8):
    x = rgb_u8.float() / 255.0
    return (x - torch.tensor(MEAN).view(1, 3, 1, 1)) / torch.tensor(STD).view(1, 3, 1, 1)


def logits_at(model, x):
    out = model(x)
    return F.interpolate(out, size=x.shape[-2:], mode="bilinear", align_corners=False)


def confusion(pred, label, n):
    keep = label != UNKNOWN
    return np.bincount(n * label[keep].astype(np.int64) + pred[keep], minlength=n * n).reshape(n, n)


def iou_from(conf):
    tp = np.diag(conf).astype(np.float64)
    denom = conf.sum(0) + conf.sum(1) - tp
    iou = np.where(denom > 0, tp / np.maximum(denom, 1), np.nan)
    return iou, float(np.nanmean(iou))


@torch.no_grad()
def evaluate(model, rgb, label, batch=16):
    model.eval()
    n = len(INPUT_CLASSES)
    conf = np.zeros((n, n), np.int64)
    for i in range(0, len(rgb), batch):
        x = normalise(torch.from_numpy(rgb[i : i + batch]))
        pred = logits_at(model, x).argmax(1).numpy()
        conf += confusion(pred.reshape(-1), label[i : i + batch].reshape(-1), n)
    model.train()
    return conf


def iou_metrics(note, val, test):
    """The card's metrics: the note, and (mIoU, per-class IoU) of the val and test splits."""
    per_class = lambda iou: {c: (None if np.isnan(v) else float(v)) for c, v in zip(INPUT_CLASSES, iou)}  # noqa: E731
    return dict(note=note, val_miou=val[0], test_miou=test[0], test_iou=per_class(test[1]), val_iou=per_class(val[1]))


def write_card(out, meta, val_miou, test_miou, steps):
    """Writes the model card next to the ONNX file and prints the one-line summary."""
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(meta, f, indent=1)
    print(json.dumps(dict(val_miou=val_miou, test_miou=test_miou, steps=steps, out=out)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="make_dataset --rgb output (train/ val/ test/)")
    ap.add_argument("--size", default="128x256", help="segmenter input HxW")
    ap.add_argument("--minutes", type=float, default=25.0, help="training time budget (CPU)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=200)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "weights", "segformer_tiny.onnx"))
    ap.add_argument("--save-state", help="also save the best state dict here (for segformer_export.py)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    h, w = parse_size(args.size)

    t0 = time.time()
    train_rgb, train_lab = load_split(os.path.join(args.data, "train"), h, w)
    val_rgb, val_lab = load_split(os.path.join(args.data, "val"), h, w)
    test_rgb, test_lab = load_split(os.path.join(args.data, "test"), h, w)
    print(f"data: train {len(train_rgb)}, val {len(val_rgb)}, test {len(test_rgb)} camera images at {h}x{w} ({time.time() - t0:.0f} s)", flush=True)

    n = len(INPUT_CLASSES)
    counts = np.bincount(train_lab[train_lab != UNKNOWN].reshape(-1), minlength=n)[:n].astype(np.float64)
    share = counts / counts.sum()
    cw = np.where(share > 0, 1.0 / np.sqrt(np.maximum(share, 1e-12)), 0.0)
    cw = cw / cw[share > 0].mean()
    weight = torch.tensor(cw, dtype=torch.float32)
    print("train class shares:", {c: round(float(s), 4) for c, s in zip(INPUT_CLASSES, share)}, flush=True)

    model = build_model(CONFIG)
    params = sum(p.numel() for p in model.parameters())
    print(f"model: {params} parameters, config {CONFIG}", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.01)

    budget = args.minutes * 60.0
    start = time.time()
    step, best = 0, (-1.0, None, 0)
    total_steps = None  # fixed after timing the first steps, for the cosine schedule
    warmup = 50
    history = []
    model.train()
    while True:
        elapsed = time.time() - start
        if elapsed >= budget:
            break
        if total_steps is None and step == 20:
            total_steps = max(int(budget / (elapsed / 20) * 0.92), 100)
            print(f"~{elapsed / 20 * 1e3:.0f} ms/step -> planning {total_steps} steps", flush=True)
        frac = step / total_steps if total_steps else 0.0
        lr = args.lr * min(1.0, (step + 1) / warmup) * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))
        for g in opt.param_groups:
            g["lr"] = lr
        idx = rng.integers(0, len(train_rgb), args.batch)
        xb = torch.from_numpy(train_rgb[idx])
        yb = torch.from_numpy(train_lab[idx]).long()
        if rng.random() < 0.5:  # left/right mirror: the scenes have no handedness the classes care about
            xb, yb = xb.flip(-1), yb.flip(-1)
        x = normalise(xb)
        # Mild photometric jitter on top of the renderer's own per-frame lighting.
        x = x * (1 + 0.1 * (torch.rand(len(x), 1, 1, 1) - 0.5)) + 0.1 * (torch.rand(len(x), 3, 1, 1) - 0.5)
        loss = F.cross_entropy(logits_at(model, x), yb, weight=weight, ignore_index=UNKNOWN)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % 50 == 0:
            print(f"step {step} loss {loss.item():.4f} lr {lr:.2e} {time.time() - start:.0f} s", flush=True)
        if step % args.eval_every == 0 or (total_steps and step == total_steps):
            _, miou = iou_from(evaluate(model, val_rgb, val_lab))
            history.append(dict(step=step, seconds=round(time.time() - start), loss=float(loss.item()), val_miou=miou))
            print(f"  val mIoU {100 * miou:.2f} %", flush=True)
            if miou > best[0]:
                best = (miou, {k: v.clone() for k, v in model.state_dict().items()}, step)
        if total_steps and step >= total_steps:
            break
    _, miou = iou_from(evaluate(model, val_rgb, val_lab))
    if miou > best[0]:
        best = (miou, {k: v.clone() for k, v in model.state_dict().items()}, step)
    train_seconds = time.time() - start
    model.load_state_dict(best[1])
    model.eval()

    test_iou, test_miou = iou_from(evaluate(model, test_rgb, test_lab))
    val_iou, val_miou = iou_from(evaluate(model, val_rgb, val_lab))
    print(f"best step {best[2]}: val mIoU {100 * val_miou:.2f} %, test mIoU {100 * test_miou:.2f} %", flush=True)

    if args.save_state:
        torch.save(best[1], args.save_state)
    check = export_onnx(model, h, w, args.out)
    meta = dict(
        model="SegformerForSemanticSegmentation (transformers), trained by training/segformer_train.py",
        input=dict(name="pixel_values", shape=[1, 3, h, w], preprocessing="RGB/255, ImageNet mean/std", mean=MEAN, std=STD),
        output=dict(name="logits", shape=[1, n, h // 4, w // 4], classes=INPUT_CLASSES, class_map="palettes/identity10.csv"),
        config=CONFIG,
        parameters=params,
        data=dict(path=os.path.abspath(args.data), train=len(train_rgb), val=len(val_rgb), test=len(test_rgb), unit="camera images (4 per frame)"),
        training=dict(steps=step, best_step=best[2], seconds=round(train_seconds), threads=args.threads, batch=args.batch, lr=args.lr, history=history),
        metrics=iou_metrics("pixel IoU at the segmenter input size, logits resized bilinearly, argmax; colours outside the palette ignored", (val_miou, val_iou), (test_miou, test_iou)),
        onnx_check=check,
        versions=dict(torch=torch.__version__),
    )
    write_card(args.out, meta, val_miou, test_miou, step)


if __name__ == "__main__":
    main()
