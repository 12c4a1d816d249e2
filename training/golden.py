"""Golden models for the runtime's ONNX conformance tests (issue 3) and the benchmark (issue 8).

    python golden.py                      # tiny fixtures -> tests/fixtures/golden/
    python golden.py --bench DIR          # bench-size models (4 x 10x128x256, 16/32/64/128) -> DIR

Three PyTorch models with random weights (fixed seed), exported with opset 17 (dynamo=False):
  unetxst_*  the shipped architecture (model.UNetXST): shared per-camera conv encoder, per level a
             GridSample warp whose grid is computed in the graph from the `homographies` input,
             windowed multi-head attention block, concat fusion conv, ConvTranspose decoder with
             additive skips; every LayerNorm / bias is randomised so none is folded away.
  unetxst2x_* the same with the cameras at twice the grid (stride-2 stem conv, in_factor 2) and
             the IPM skip (the one-hot cameras warped onto the output grid, concatenated into the
             last decoder conv and the classifier): a fifth GridSample, input larger than its grid.
  unet_*     a plain conv-only 4-camera U-Net: separate encoder weights per camera, per-level
             concat fusion, decoder with ConvTranspose (k2 s2) and Resize (nearest x2)
             upsampling and concat skips.
For each: <name>.onnx, <name>/<input>.npy (float32) and <name>/expected/<output>.npy (onnxruntime
CPU, the reference the runtime must match within 1e-4 relative), and manifest.json.
"""

import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from geometry import CAMERAS, normalized_homographies  # noqa: E402
from model import UNetXST, count_params, flops_per_frame  # noqa: E402

REPO = os.path.abspath(os.path.join(HERE, ".."))
SEED = 20260613


class PlainUNet(nn.Module):
    """Conv-only 4-camera U-Net (no geometry): the conv/upsample baseline of the benchmark."""

    def __init__(self, filters=(4, 8, 16, 32), n_in=10, n_out=10):
        super().__init__()
        self.filters = tuple(filters)
        levels = len(filters)

        def enc():
            layers, cin = [], n_in
            for l, c in enumerate(filters):
                layers.append(nn.Sequential(
                    nn.Conv2d(cin, c, 3, 1 if l == 0 else 2, 1), nn.ReLU(),
                    nn.Conv2d(c, c, 3, 1, 1), nn.ReLU()))
                cin = c
            return nn.ModuleList(layers)

        self.enc = nn.ModuleList(enc() for _ in CAMERAS)
        self.fuse = nn.ModuleList(nn.Sequential(nn.Conv2d(4 * c, c, 3, 1, 1), nn.ReLU()) for c in filters)
        # deepest upsample by ConvTranspose(k2, s2), the others alternate Resize / ConvTranspose
        self.up = nn.ModuleList()
        for l in range(levels - 1):
            if l % 2 == 0:
                self.up.append(nn.Sequential(nn.Upsample(scale_factor=2, mode="nearest"),
                                             nn.Conv2d(filters[l + 1], filters[l], 1)))
            else:
                self.up.append(nn.ConvTranspose2d(filters[l + 1], filters[l], 2, 2))
        self.dec = nn.ModuleList(nn.Sequential(nn.Conv2d(2 * filters[l], filters[l], 3, 1, 1), nn.ReLU())
                                 for l in range(levels - 1))
        self.cls = nn.Conv2d(filters[0], n_out, 1)

    def forward(self, front, rear, left, right):
        xs = [front, rear, left, right]
        fused = []
        for l in range(len(self.filters)):
            xs = [self.enc[c][l](x) for c, x in enumerate(xs)]
            fused.append(self.fuse[l](torch.cat(xs, 1)))
        d = fused[-1]
        for l in range(len(self.filters) - 2, -1, -1):
            d = self.dec[l](torch.cat([F.relu(self.up[l](d)), fused[l]], 1))
        return self.cls(d)


def randomise(model, seed):
    """Random weights, fixed seed; LayerNorm gains/biases too (their defaults 1/0 would be
    deduplicated into Identity nodes by the exporter and would not test the affine part)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if p.dim() == 1:
                base = 1.0 if "norm" in name and name.endswith("weight") else 0.0
                p.copy_(base + 0.2 * torch.randn(p.shape, generator=g))
            else:
                fan_in = p[0].numel() if not name.startswith("up") else p.shape[0]
                p.copy_(torch.randn(p.shape, generator=g) * (2.0 / fan_in) ** 0.5)
    return model.eval()


def camera_inputs(h, w, seed, one_hot):
    rng = np.random.default_rng(seed)
    out = {}
    for c in CAMERAS:
        if one_hot:
            idx = rng.integers(0, 10, (h, w))
            out[c] = np.eye(10, dtype=np.float32)[idx].transpose(2, 0, 1)[None].copy()
        else:
            out[c] = rng.random((1, 10, h, w), dtype=np.float32)
    return out


def export(model, feeds, out_dir, name, write_inputs=True):
    import onnx
    import onnxruntime as ort

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{name}.onnx")
    names = list(feeds)
    args = tuple(torch.from_numpy(feeds[k]) for k in names)
    torch.onnx.export(model, args, path, input_names=names, output_names=["logits"], opset_version=17,
                      do_constant_folding=True, dynamo=False, external_data=False)
    onnx.checker.check_model(onnx.load(path))
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    (ref,) = sess.run(["logits"], feeds)
    with torch.no_grad():
        want = model(*args).numpy()
    rel = float(np.abs(ref - want).max() / max(1e-6, np.abs(want).max()))
    assert rel < 1e-4, f"{name}: onnxruntime vs torch relative diff {rel}"
    if write_inputs:
        d = os.path.join(out_dir, name)
        os.makedirs(os.path.join(d, "expected"), exist_ok=True)
        for k, v in feeds.items():
            np.save(os.path.join(d, f"{k}.npy"), v)
        np.save(os.path.join(d, "expected", "logits.npy"), ref)
    m = onnx.load(path)
    return {
        "model": f"{name}.onnx",
        "inputs": {k: list(v.shape) for k, v in feeds.items()},
        "outputs": {"logits": list(ref.shape)},
        "ops": sorted({n.op_type for n in m.graph.node}),
        "params": count_params(model),
        "gflop": round(flops_of(model, feeds) / 1e9, 3),
        "torch_vs_onnxruntime_rel": rel,
        "tolerance_rel": 1e-4,
        "bytes": os.path.getsize(path),
    }


def flops_of(model, feeds):
    if isinstance(model, UNetXST):
        return flops_per_frame(model)
    total = 0

    def hook(mod, inp, out):
        nonlocal total
        if isinstance(mod, nn.Conv2d):
            total += 2 * out.numel() * mod.weight[0].numel()
        else:
            total += 2 * inp[0].numel() * mod.weight.shape[1] * mod.weight[0, 0].numel()

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    with torch.no_grad():
        model(*[torch.from_numpy(feeds[c]) for c in CAMERAS])
    for x in hs:
        x.remove()
    return total


def build(h, w, filters, head_dim, out_dir, suffix, write_inputs=True):
    torch.manual_seed(SEED)
    homs = normalized_homographies(os.path.join(REPO, "rigs", "cam2bev_1_FRLR"), h, w)
    homs = np.stack([homs[c] for c in CAMERAS]).astype(np.float32)
    manifest = {}
    xst = randomise(UNetXST(h, w, filters, win=4, head_dim=head_dim), SEED)
    feeds = camera_inputs(h, w, SEED, one_hot=True) | {"homographies": homs}
    manifest[f"unetxst_{suffix}"] = export(xst, feeds, out_dir, f"unetxst_{suffix}", write_inputs)
    # the camera-at-2x variant (stride-2 stem, IPM skip into the decoder): cameras at 2h x 2w
    xst2 = randomise(UNetXST(h, w, filters, win=4, head_dim=head_dim, in_factor=2, stem=4, ipm_skip=True), SEED + 2)
    feeds = camera_inputs(2 * h, 2 * w, SEED + 2, one_hot=True) | {"homographies": homs}
    manifest[f"unetxst2x_{suffix}"] = export(xst2, feeds, out_dir, f"unetxst2x_{suffix}", write_inputs)
    unet = randomise(PlainUNet(filters), SEED + 1)
    feeds = camera_inputs(h, w, SEED + 1, one_hot=False)
    manifest[f"unet_{suffix}"] = export(unet, feeds, out_dir, f"unet_{suffix}", write_inputs)
    return manifest


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "fixtures", "golden"))
    ap.add_argument("--bench", metavar="DIR", help="also write the bench-size models (not committed) to DIR")
    a = ap.parse_args()
    torch.set_num_threads(2)
    man = build(32, 64, (4, 8, 16, 32), 4, a.out, "tiny")
    man["_about"] = ("Written by training/golden.py (seed %d): random-weight golden models; expected/ holds "
                     "onnxruntime %s CPU outputs for the inputs beside it." % (SEED, __import__("onnxruntime").__version__))
    with open(os.path.join(a.out, "manifest.json"), "w") as f:
        json.dump(man, f, indent=1)
    print(json.dumps(man, indent=1))
    if a.bench:
        bman = build(128, 256, (16, 32, 64, 128), 16, a.bench, "bench")
        with open(os.path.join(a.bench, "manifest.json"), "w") as f:
            json.dump(bman, f, indent=1)
        print(json.dumps(bman, indent=1))


if __name__ == "__main__":
    main()
