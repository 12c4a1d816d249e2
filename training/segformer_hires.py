"""A segmenter with a finer output grid for the photo path (issue 20).

The shipped segmenter's logits are 32x64 (1/4 of its 128x256 input); a *perfect* segmenter on
that grid already caps the BEV network at 46 % mIoU on the held-out photo split, 57 % at 64x128
and 61 % at 128x256 (training/degrade_split.py, docs/model.md). This script warm-starts from the
shipped segmenter (its ONNX file), runs it at a larger input size and optionally adds a skip head:
a two-conv stem on the RGB input at 1/2 resolution, fused with the decoder's features upsampled
to 1/2, whose last conv starts at zero, so step 0 is the shipped segmenter's logits upsampled x2
and the output grid is 1/2 of the input (128x256 logits from a 256x512 input).

    /work/venv/bin/python training/segformer_hires.py --train DIR [DIR ...] --val DIR --test DIR \
        --init-onnx weights/segformer_tiny.onnx --size 256x512 --head skip --minutes 65 --threads 1 \
        --bev-weight 1 --work training/runs/seg_skip --out weights/segformer_skip_256x512.onnx

(The session-3 weights/segformer_skip_256x512.onnx: that command, resumed twice; its first 225
steps ran without --bev-weight and with --minutes 55; docs/model.md, "Photos, session 3".) Session 9's
file continued from it, a skip-head ONNX warm start (checked to reproduce its logits):

    /work/venv/bin/python training/segformer_hires.py --train DIR [DIR ...] --val DIR --test DIR \
        --init-onnx weights/segformer_skip_256x512.onnx --size 256x512 --head skip --minutes 52 --threads 1 \
        --bev-weight 1 --lr 3e-4 --warmup 20 --class-boost truck=2,bus=2 --oversample truck,bus \
        --oversample-frac 0.25 --oversample-min-px 200 --work training/runs/seg9 --out OUT.onnx

Data: every camera image (all four cameras) of each split's <camera>-rgb/ with the class image
in <camera>/ (make_dataset --rgb), decoded once into WORK/cache_<split>_<HxW>.npz. Loss: class-
weighted cross-entropy (1/sqrt(share), as training/segformer_train.py) on the logits resized
bilinearly to the input size; rows the BEV network never reads (outside its centre crop to the
1:2 aspect) weigh --outside-crop (0.25); --bev-weight ALPHA also weighs every pixel by the BEV area
it covers (bev_footprint_weight). A checkpoint (model, optimiser, step, best) goes to WORK
every --ckpt-every steps and the run resumes from it; the best state by val mIoU is exported.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from data import INPUT_CLASSES, UNKNOWN  # noqa: E402
from segformer_export import MEAN, STD, build_model, export_onnx  # noqa: E402
from segformer_train import (  # noqa: E402
    CONFIG, evaluate, iou_from, iou_metrics, load_split, logits_at, normalise, parse_size, write_card)

N = len(INPUT_CLASSES)


def load_onnx_state(model, path):
    """The shipped ONNX file's weights into a LogitsOnly(SegFormer) built from the same config.
    Most initializers keep their parameter names; the Linear weights were exported transposed as
    anonymous MatMul inputs, named here from the MatMul node's output path. A skip-head file
    (SkipHeadExport: the SegFormer under `seg.`, its classifier at the top level) loads its
    SegFormer part the same way; the skip head's own tensors are returned (name -> array), empty
    for a plain file."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(path)
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    skip = any(k.startswith("seg.") for k in inits)
    head_keys = ("stem.", "pre.", "skip.", "post.")
    extras = {k: v for k, v in inits.items() if skip and k.startswith(head_keys)}

    def rename(name):
        # A skip-head file's SegFormer is SkipHeadExport.seg (the transformers model itself).
        if skip and name.startswith("seg."):
            return "model." + name[len("seg."):]
        if skip and name.startswith("classifier."):
            return "model.decode_head." + name
        return name

    state = {}
    for name, arr in inits.items():
        if rename(name).startswith("model."):
            state[rename(name)] = torch.from_numpy(arr.copy())
    for node in m.graph.node:
        if node.op_type == "MatMul" and node.input[1] in inits and not node.input[1].startswith(("model.", "seg.")):
            mod = rename(node.output[0].lstrip("/").rsplit("/", 1)[0].replace("/", "."))
            state[mod + ".weight"] = torch.from_numpy(inits[node.input[1]].T.copy())
    own = model.state_dict()
    missing = [k for k in own if k not in state and "num_batches_tracked" not in k]
    # The decode head's BatchNorm was folded into its fuse conv at export: rebuild it as identity
    # statistics on the folded weights.
    bn = "model.decode_head.batch_norm"
    fuse = "model.decode_head.linear_fuse"
    if any(k.startswith(bn) for k in missing):
        conv_nodes = [n for n in m.graph.node if n.op_type == "Conv" and "linear_fuse" in n.output[0]]
        if len(conv_nodes) != 1:
            raise RuntimeError(f"{path}: expected one linear_fuse Conv, found {len(conv_nodes)}")
        wname = conv_nodes[0].input[1]
        state[fuse + ".weight"] = torch.from_numpy(inits[wname].copy())
        c = inits[wname].shape[0]
        bias = inits[conv_nodes[0].input[2]] if len(conv_nodes[0].input) > 2 else np.zeros(c, np.float32)
        state[bn + ".weight"] = torch.ones(c)
        state[bn + ".bias"] = torch.from_numpy(bias.copy())
        state[bn + ".running_mean"] = torch.zeros(c)
        state[bn + ".running_var"] = torch.ones(c) - 1e-5  # eps folded back out
        state[bn + ".num_batches_tracked"] = torch.zeros((), dtype=torch.long)
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    if missing or extra:
        raise RuntimeError(f"{path}: cannot map weights, missing {missing[:5]}, unexpected {extra[:5]}")
    model.load_state_dict(state)
    return extras


def load_skip_head(sk, extras, path):
    """SkipHeadExport's stem / pre / skip / post tensors back into SkipHead's stem and fuse (the
    export split fuse[0]'s 1x1 conv by input channels into pre (decoder part, no bias) and skip)."""
    want = {"pre.weight", "skip.weight", "skip.bias", "post.weight", "post.bias"}
    if not want <= set(extras):
        raise RuntimeError(f"{path}: skip head tensors missing: {sorted(want - set(extras))}")
    t = {k: torch.from_numpy(v.copy()) for k, v in extras.items()}
    state = {k: v for k, v in t.items() if k.startswith("stem.")}
    state["fuse.0.weight"] = torch.cat([t["pre.weight"], t["skip.weight"]], 1)
    state["fuse.0.bias"] = t["skip.bias"]
    state["fuse.2.weight"] = t["post.weight"]
    state["fuse.2.bias"] = t["post.bias"]
    own = {k: v for k, v in sk.state_dict().items() if not k.startswith("seg.") and not k.startswith("classifier.")}
    if set(own) != set(state) or any(own[k].shape != state[k].shape for k in own):
        raise RuntimeError(f"{path}: skip head does not match SkipHead's (stem / mid sizes?)")
    sk.load_state_dict(state, strict=False)


def onnx_reproduced(model, path, h, w):
    """max |PyTorch - onnxruntime| / max |onnxruntime| of the logits on two random inputs: the
    warm start must be the ONNX file's function, not just its tensor names."""
    import onnxruntime as ort

    x = torch.randn(2, 3, h, w, generator=torch.Generator().manual_seed(2))
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    iname = sess.get_inputs()[0].name
    ref = np.concatenate([sess.run(None, {iname: x[i : i + 1].numpy()})[0] for i in range(len(x))])
    model.eval()
    with torch.no_grad():
        got = model(x).numpy()
    model.train()
    if got.shape != ref.shape:
        raise RuntimeError(f"{path}: logits {got.shape} vs the file's {ref.shape} (wrong --head or --size?)")
    return float(np.abs(got - ref).max() / np.abs(ref).max())


class SkipHead(nn.Module):
    """SegFormer whose logits come at 1/2 of the input: the decoder's fused features (1/4) go
    through the original classifier, upsampled x2, plus a correction from those features
    upsampled and an RGB stem at 1/2 (zero-initialised, so it starts as the plain model)."""

    def __init__(self, seg, stem=16, mid=32):
        super().__init__()
        self.seg = seg.model
        head = self.seg.decode_head
        self.classifier = head.classifier
        head.classifier = nn.Identity()
        dec = self.classifier.in_channels
        self.stem = nn.Sequential(nn.Conv2d(3, stem, 3, 2, 1), nn.ReLU(), nn.Conv2d(stem, stem, 3, 1, 1), nn.ReLU())
        self.fuse = nn.Sequential(nn.Conv2d(dec + stem, mid, 1), nn.ReLU(), nn.Conv2d(mid, N, 3, 1, 1))
        nn.init.zeros_(self.fuse[2].weight)
        nn.init.zeros_(self.fuse[2].bias)

    def forward(self, pixel_values):
        feat = self.seg(pixel_values=pixel_values).logits  # fused decoder features, 1/4
        s = self.stem(pixel_values)
        size = s.shape[-2:]
        up = F.interpolate(feat, size=size, mode="bilinear", align_corners=False)
        base = F.interpolate(self.classifier(feat), size=size, mode="bilinear", align_corners=False)
        return base + self.fuse(torch.cat([up, s], 1))


class SkipHeadExport(nn.Module):
    """SkipHead rearranged for inference, the same function: the fuse's first 1x1 conv is linear
    and bilinear resizing commutes with it (constants included), so it runs on the decoder's
    features at 1/4 before the x2 resize. The runtime then resizes 10 + mid channels instead of
    10 + 64 (Resize is the largest share of the lavapipe time)."""

    def __init__(self, sk):
        super().__init__()
        self.seg, self.stem, self.classifier, self.post = sk.seg, sk.stem, sk.classifier, sk.fuse[2]
        first = sk.fuse[0]
        dec = self.classifier.in_channels
        mid = first.out_channels
        self.pre = nn.Conv2d(dec, mid, 1, bias=False)
        self.skip = nn.Conv2d(first.in_channels - dec, mid, 1)
        with torch.no_grad():
            self.pre.weight.copy_(first.weight[:, :dec])
            self.skip.weight.copy_(first.weight[:, dec:])
            self.skip.bias.copy_(first.bias)

    def forward(self, pixel_values):
        feat = self.seg(pixel_values=pixel_values).logits
        s = self.stem(pixel_values)
        size = s.shape[-2:]
        base = F.interpolate(self.classifier(feat), size=size, mode="bilinear", align_corners=False)
        hid = F.interpolate(self.pre(feat), size=size, mode="bilinear", align_corners=False) + self.skip(s)
        return base + self.post(F.relu(hid))


def inference_form(model, h, w):
    """The module to export and the max |difference| / max |ref| of its logits vs `model`'s."""
    if not isinstance(model, SkipHead):
        return model, 0.0
    fast = SkipHeadExport(model).eval()
    x = torch.randn(2, 3, h, w, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref, got = model.eval()(x), fast(x)
    return fast, float((got - ref).abs().max() / ref.abs().max())


def crop_row_weight(h, w, native=(604, 964), outside=0.25):
    """Per-row loss weight: 1 on the rows the BEV network's centre crop reads, `outside` elsewhere."""
    hn, wn = native
    ch = min(round(wn * 128 / 256), hn)  # the network's 1:2 crop (data.crop_resize_index)
    r0 = (hn - ch) // 2
    rows = (np.arange(h) + 0.5) * hn / h
    wt = np.where((rows >= r0) & (rows < r0 + ch), 1.0, outside)
    return torch.tensor(wt, dtype=torch.float32).view(1, h, 1)


def bev_footprint_weight(hom_json, h, w, native=(604, 964), alpha=1.0, cap=8.0, oversample=4, blur=9):
    """[4, h, w] per-camera pixel loss weight 1 + alpha * min(f / mean f, cap), f = how many
    cells of the BEV network's 64x128 grid sample that pixel through its homography (cells
    oversampled x4 per axis, box-blurred over blur x blur pixels so the objects standing on a
    far ground point count too). A far-field pixel covers ~75x the BEV area of a near one, and
    the BEV score weighs area, the pixel score does not."""
    from data import CAMERAS as CAMS

    with open(hom_json) as f:
        d = json.load(f)
    hn, wn = native
    ch = min(round(wn * 128 / 256), hn)
    r0 = (hn - ch) // 2
    bh, bw = 64 * oversample, 128 * oversample
    ys = (np.arange(bh) * 2 + 1) / bh - 1
    xs = (np.arange(bw) * 2 + 1) / bw - 1
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    pts = np.stack([gx, gy, np.ones_like(gx)], -1).reshape(-1, 3)
    out = np.zeros((len(CAMS), h, w))
    for k, cam in enumerate(CAMS):
        p = pts @ np.array(d["cameras"][cam]["bev_to_camera_normalized"], np.float64).T
        ok = p[:, 2] > 1e-6
        x, y = p[ok, 0] / p[ok, 2], p[ok, 1] / p[ok, 2]
        inside = (np.abs(x) < 1) & (np.abs(y) < 1)
        # Normalised coordinates are over the network's centre crop; the segmenter sees the whole frame.
        row = ((r0 + (y[inside] + 1) / 2 * ch) / hn * h).astype(np.int64).clip(0, h - 1)
        col = ((x[inside] + 1) / 2 * w).astype(np.int64).clip(0, w - 1)
        out[k] = np.bincount(row * w + col, minlength=h * w).reshape(h, w) / oversample**2
    f = F.avg_pool2d(torch.from_numpy(out)[:, None], blur, 1, blur // 2, count_include_pad=False)[:, 0].numpy()
    f = f / f[f > 0].mean()
    return torch.tensor(1.0 + alpha * np.minimum(f, cap), dtype=torch.float32)


def cached_split(work, split_dir, h, w):
    tag = os.path.abspath(split_dir).strip("/").replace("/", "_")
    path = os.path.join(work, f"cache_{tag}_{h}x{w}.npz")
    if os.path.exists(path):
        z = np.load(path)
        return z["rgb"], z["label"]
    rgb, label = load_split(split_dir, h, w)
    np.savez(path, rgb=rgb, label=label)
    return rgb, label


def build(head, init_onnx):
    seg = build_model(CONFIG)
    extras = load_onnx_state(seg, init_onnx) if init_onnx else {}
    if extras and head != "skip":
        raise RuntimeError(f"{init_onnx} has a skip head: use --head skip")
    model = SkipHead(seg) if head == "skip" else seg
    if extras:
        load_skip_head(model, extras, init_onnx)
    return model, bool(extras)


def parse_boost(text):
    """'truck=2,bus=2' -> {class index: factor}."""
    out = {}
    for part in filter(None, (text or "").split(",")):
        name, _, factor = part.partition("=")
        out[INPUT_CLASSES.index(name.strip())] = float(factor)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", nargs="+", required=True, help="split folders with <camera>-rgb/ and <camera>/")
    ap.add_argument("--val", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--init-onnx", help="warm start from this segmenter (same config)")
    ap.add_argument("--head", choices=("plain", "skip"), default="skip")
    ap.add_argument("--size", default="256x512")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--outside-crop", type=float, default=0.25)
    ap.add_argument("--class-boost", default="", help="e.g. truck=2,bus=2: multiply those classes' loss weights")
    ap.add_argument("--oversample", default="", help="e.g. truck,bus: draw part of each batch from images with those classes")
    ap.add_argument("--oversample-frac", type=float, default=0.25, help="share of each batch drawn from them")
    ap.add_argument("--oversample-min-px", type=int, default=200, help="pixels of those classes an image needs")
    ap.add_argument("--bev-weight", type=float, default=0.0, help="alpha of bev_footprint_weight (0: off)")
    ap.add_argument("--homographies", default=os.path.join(HERE, "..", "weights", "homographies_64x128.json"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=150)
    ap.add_argument("--ckpt-every", type=int, default=25)
    ap.add_argument("--work", required=True, help="run folder (caches, checkpoint; not committed)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--export-only", action="store_true", help="export the checkpoint's best state now")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    h, w = parse_size(args.size)
    os.makedirs(args.work, exist_ok=True)

    t0 = time.time()
    parts = [cached_split(args.work, d, h, w) for d in args.train]
    train_rgb = np.concatenate([p[0] for p in parts])
    train_lab = np.concatenate([p[1] for p in parts])
    del parts
    val_rgb, val_lab = cached_split(args.work, args.val, h, w)
    test_rgb, test_lab = cached_split(args.work, args.test, h, w)
    print(f"data: train {len(train_rgb)}, val {len(val_rgb)}, test {len(test_rgb)} camera images at {h}x{w} ({time.time() - t0:.0f} s)", flush=True)

    counts = np.bincount(train_lab[train_lab != UNKNOWN].reshape(-1), minlength=N)[:N].astype(np.float64)
    share = counts / counts.sum()
    cw = np.where(share > 0, 1.0 / np.sqrt(np.maximum(share, 1e-12)), 0.0)
    cw = cw / cw[share > 0].mean()
    for c, factor in parse_boost(args.class_boost).items():
        cw[c] *= factor
    print("class weights " + ", ".join(f"{n} {v:.2f}" for n, v in zip(INPUT_CLASSES, cw)), flush=True)
    rare = np.zeros(0, np.int64)
    if args.oversample:
        cls = [INPUT_CLASSES.index(c.strip()) for c in args.oversample.split(",")]
        px = sum((train_lab == c).reshape(len(train_lab), -1).sum(1) for c in cls)
        rare = np.flatnonzero(px >= args.oversample_min_px)
        print(f"oversampling {len(rare)} of {len(train_lab)} train images ({args.oversample} >= {args.oversample_min_px} px) at {args.oversample_frac:.2f} of each batch", flush=True)
    weight = torch.tensor(cw, dtype=torch.float32)
    row_w = crop_row_weight(h, w, outside=args.outside_crop)
    cam_w = bev_footprint_weight(args.homographies, h, w, alpha=args.bev_weight) if args.bev_weight > 0 else torch.ones(4, h, w)

    model, from_skip_file = build(args.head, args.init_onnx)
    if from_skip_file:
        rel = onnx_reproduced(model, args.init_onnx, h, w)
        print(f"warm start reproduces {args.init_onnx}: max |diff| / max |logit| {rel:.2e}", flush=True)
        if rel > 1e-4:
            raise RuntimeError(f"loaded {args.init_onnx} does not reproduce its logits ({rel:.3g})")
    params = sum(p.numel() for p in model.parameters())
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.01)
    ckpt = os.path.join(args.work, "ckpt.pt")
    step, best, history, spent = 0, None, [], 0.0
    total_steps = None
    rng_state = None
    if os.path.exists(ckpt):
        c = torch.load(ckpt, map_location="cpu", weights_only=False)
        model.load_state_dict(c["model"])
        opt.load_state_dict(c["opt"])
        step, best, history, spent, total_steps, rng_state = c["step"], c["best"], c["history"], c["spent"], c["total_steps"], c["rng"]
        print(f"resumed at step {step} ({spent:.0f} s spent)", flush=True)
    rng = np.random.default_rng(args.seed + step)
    if rng_state is not None:
        rng.bit_generator.state = rng_state
    if best is None:
        conf = evaluate(model, val_rgb, val_lab)
        _, miou = iou_from(conf)
        best = dict(miou=miou, step=0, state={k: v.clone() for k, v in model.state_dict().items()})
        history.append(dict(step=0, seconds=0, loss=None, val_miou=miou))
        print(f"step 0 (warm start) val mIoU {100 * miou:.2f} %", flush=True)

    def save():
        torch.save(dict(model=model.state_dict(), opt=opt.state_dict(), step=step, best=best, history=history,
                        spent=spent, total_steps=total_steps, rng=rng.bit_generator.state), ckpt + ".tmp")
        os.replace(ckpt + ".tmp", ckpt)

    budget = args.minutes * 60.0
    first_step, recent = step, []
    model.train()
    while not args.export_only:
        t_step = time.time()
        if spent >= budget or (total_steps and step >= total_steps):
            break
        # The step rate on the shared CPU swings with the other jobs' load: the cosine schedule's
        # length is replanned every 10 steps from the recent rate and the budget left.
        if step >= first_step + 10 and step % 10 == 0 and recent:
            rate = sum(recent) / len(recent)
            planned = step + max(int((budget - spent) / rate), 1)
            if planned != total_steps:
                print(f"~{rate:.1f} s/step -> planning {planned} steps", flush=True)
            total_steps = planned
        frac = step / total_steps if total_steps else 0.0
        lr = args.lr * min(1.0, (step + 1) / args.warmup) * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0))))
        for g in opt.param_groups:
            g["lr"] = lr
        idx = rng.integers(0, len(train_rgb), args.batch)
        if len(rare):
            k = int(round(args.oversample_frac * args.batch))
            idx[:k] = rare[rng.integers(0, len(rare), k)]
        xb = torch.from_numpy(train_rgb[idx])
        yb = torch.from_numpy(train_lab[idx]).long()
        pw = row_w * cam_w[torch.from_numpy(idx % 4)]  # load_split: 4 cameras per frame, CAMERAS order
        if rng.random() < 0.5:  # left/right mirror, as segformer_train.py
            xb, yb, pw = xb.flip(-1), yb.flip(-1), pw.flip(-1)
        x = normalise(xb)
        x = x * (1 + 0.1 * (torch.rand(len(x), 1, 1, 1) - 0.5)) + 0.1 * (torch.rand(len(x), 3, 1, 1) - 0.5)
        per_px = F.cross_entropy(logits_at(model, x), yb, weight=weight, ignore_index=UNKNOWN, reduction="none")
        wpx = weight[yb.clamp(max=N - 1)] * (yb != UNKNOWN) * pw
        loss = (per_px * pw).sum() / wpx.sum().clamp(min=1e-6)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        spent += time.time() - t_step
        recent = (recent + [time.time() - t_step])[-20:]
        if step % 10 == 0:
            print(f"step {step} loss {loss.item():.4f} lr {lr:.2e} {spent:.0f} s", flush=True)
        if step % args.eval_every == 0 or (total_steps and step == total_steps):
            t_eval = time.time()
            _, miou = iou_from(evaluate(model, val_rgb, val_lab))
            history.append(dict(step=step, seconds=round(spent), loss=float(loss.item()), val_miou=miou))
            print(f"  val mIoU {100 * miou:.2f} % ({time.time() - t_eval:.0f} s)", flush=True)
            if miou > best["miou"]:
                best = dict(miou=miou, step=step, state={k: v.clone() for k, v in model.state_dict().items()})
            save()
        elif step % args.ckpt_every == 0:
            save()
    if not args.export_only:
        _, miou = iou_from(evaluate(model, val_rgb, val_lab))
        if history[-1]["step"] != step:
            history.append(dict(step=step, seconds=round(spent), loss=None, val_miou=miou))
        if miou > best["miou"]:
            best = dict(miou=miou, step=step, state={k: v.clone() for k, v in model.state_dict().items()})
        save()
    model.load_state_dict(best["state"])
    model.eval()
    val_iou, val_miou = iou_from(evaluate(model, val_rgb, val_lab))
    test_iou, test_miou = iou_from(evaluate(model, test_rgb, test_lab))
    print(f"best step {best['step']}: val mIoU {100 * val_miou:.2f} %, test mIoU {100 * test_miou:.2f} %", flush=True)
    fast, rearranged = inference_form(model, h, w)
    if rearranged > 1e-5:
        raise RuntimeError(f"SkipHeadExport differs from SkipHead by {rearranged:.3g}")
    check = export_onnx(fast, h, w, args.out)
    check["export_form_vs_training_form_rel"] = rearranged
    oh, ow = check["shape"][2], check["shape"][3]
    meta = dict(
        model="SegformerForSemanticSegmentation (transformers)" + (" + skip head (training/segformer_hires.py SkipHead)" if args.head == "skip" else "")
        + ", trained by training/segformer_hires.py",
        input=dict(name="pixel_values", shape=[1, 3, h, w], preprocessing="RGB/255, ImageNet mean/std", mean=MEAN, std=STD),
        output=dict(name="logits", shape=[1, N, oh, ow], classes=INPUT_CLASSES, class_map="palettes/identity10.csv"),
        config=CONFIG,
        head=args.head,
        init_onnx=args.init_onnx,
        parameters=params,
        data=dict(train=[os.path.abspath(d) for d in args.train], val=os.path.abspath(args.val), test=os.path.abspath(args.test),
                  counts=dict(train=len(train_rgb), val=len(val_rgb), test=len(test_rgb)), unit="camera images (4 per frame)"),
        training=dict(steps=step, best_step=best["step"], seconds=round(spent), threads=args.threads, batch=args.batch, lr=args.lr,
                      outside_crop=args.outside_crop, bev_weight=args.bev_weight, class_boost=args.class_boost,
                      oversample=args.oversample, oversample_frac=args.oversample_frac if args.oversample else None,
                      oversample_min_px=args.oversample_min_px if args.oversample else None, oversampled_images=int(len(rare)),
                      warmup=args.warmup, seed=args.seed, history=history),
        metrics=iou_metrics(f"pixel IoU at the segmenter input size {h}x{w}, logits resized bilinearly, argmax; colours outside the palette ignored", (val_miou, val_iou), (test_miou, test_iou)),
        onnx_check=check,
        versions=dict(torch=torch.__version__),
    )
    write_card(args.out, meta, val_miou, test_miou, step)


if __name__ == "__main__":
    main()
