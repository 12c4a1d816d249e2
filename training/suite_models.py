"""Models we did not design, for `bench/compare_onnxruntime.py --suite` (issue 17).

Written the way their authors write them and exported the common way (`torch.onnx.export`,
dynamo=False, opset 17), random weights from a fixed seed (speed does not depend on training):

  bev_window_timm   a 4-camera BEV network in the timm style: per-camera conv encoders, a
                    GridSample of each camera's features on a constant precomputed grid into the
                    BEV plane, timm's SwinTransformerBlock (packed qkv Linear, reshape/permute,
                    unbind, q * scale, relative position bias, shifted-window mask, softmax, MLP
                    with GELU) at each of 2 levels, cameras fused by concat + 1x1 conv, a decoder
                    with ConvTranspose2d and additive skips, a 10-class classifier; cameras
                    10x128x256 as in unetxst_bench
  mobilenetv3_timm  timm's mobilenetv3_large_100 (depthwise convs, hard-swish, squeeze-excite) at
                    1x3x224x224
  <zoo>_224         the torchvision model zoo of tests/fixtures/onnx_zoo_models (the same
                    models and random initialisation, training/zoo_fixtures.py `build`) at the
                    input size their users run: 224x224 for the classifiers, 320x320 for the
                    two segmentation nets (the fixtures' 64 - 112 px inputs keep the tests fast
                    but measure mostly dispatch overhead)

    /work/venv/bin/python training/suite_models.py --out /tmp/bench_models/suite

Writes OUT/<name>.onnx and OUT/<name>/<input>.npy (inputs, fixed seed). timm is pinned in
training/requirements.txt.
"""

import argparse
import math
import os

import numpy as np
import timm
import torch
import torch.nn.functional as F
from timm.models.swin_transformer import SwinTransformerBlock
from torch import nn

import zoo_fixtures

CAMERAS = ("front", "rear", "left", "right")

# The zoo at its users' input sizes (`<name>_224` whatever the size: one suffix to select them).
ZOO_SIZES = {"resnet18": 224, "mobilenet_v3_small": 224, "efficientnet_b0": 224, "regnet_y_400mf": 224,
             "convnext_tiny": 224, "swin_t": 224, "deeplabv3_mobilenet_v3_large": 320,
             "lraspp_mobilenet_v3_large": 320}
ZOO_NAMES = tuple(f"{n}_224" for n in ZOO_SIZES)


def bev_grid(cam, h, w):
    """A smooth constant sampling grid [1, h, w, 2] in [-1, 1]: each camera looks at its own
    sector of the BEV plane (a stand-in for the homography a user would precompute)."""
    ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    angle = {"front": 0.0, "rear": math.pi, "left": math.pi / 2, "right": -math.pi / 2}[cam]
    c, s = math.cos(angle), math.sin(angle)
    u, v = c * xs - s * ys, s * xs + c * ys
    depth = (1.2 - v).clamp(min=0.15)
    gx = (u / depth).clamp(-1.5, 1.5)
    gy = (1.0 - 2.0 / (1.0 + depth)).clamp(-1.5, 1.5)
    return torch.stack([gx, gy], dim=-1)[None]


class ConvBlock(nn.Sequential):
    def __init__(self, cin, cout, stride=1):
        super().__init__(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class BevWindowTimm(nn.Module):
    def __init__(self, in_ch=10, classes=10, filters=(16, 32, 64), size=(128, 256), window=8, heads=(2, 4)):
        super().__init__()
        self.levels = len(filters)
        self.enc = nn.ModuleList()
        for _ in CAMERAS:
            blocks, c = nn.ModuleList(), in_ch
            for i, f in enumerate(filters):
                blocks.append(ConvBlock(c, f, 1 if i == 0 else 2))
                c = f
            self.enc.append(blocks)
        sizes = [(size[0] >> i, size[1] >> i) for i in range(self.levels)]
        for i, (h, w) in enumerate(sizes):
            for cam in CAMERAS:
                self.register_buffer(f"grid_{cam}_{i}", bev_grid(cam, h, w), persistent=True)
        # Window attention on the two coarser levels, after the cameras are fused.
        self.attn = nn.ModuleList()
        for i in range(1, self.levels):
            dim, res = filters[i], sizes[i]
            self.attn.append(nn.Sequential(
                SwinTransformerBlock(dim, res, num_heads=heads[i - 1], window_size=window, shift_size=0),
                SwinTransformerBlock(dim, res, num_heads=heads[i - 1], window_size=window, shift_size=window // 2)))
        self.fuse = nn.ModuleList(nn.Conv2d(len(CAMERAS) * f, f, 1) for f in filters)
        self.up = nn.ModuleList(nn.ConvTranspose2d(filters[i], filters[i - 1], 2, 2) for i in range(self.levels - 1, 0, -1))
        self.dec = nn.ModuleList(ConvBlock(filters[i - 1], filters[i - 1]) for i in range(self.levels - 1, 0, -1))
        self.head = nn.Conv2d(filters[0], classes, 1)

    def forward(self, front, rear, left, right):
        feats = []
        for ci, (cam, x) in enumerate(zip(CAMERAS, (front, rear, left, right))):
            per = []
            for i, block in enumerate(self.enc[ci]):
                x = block(x)
                per.append(F.grid_sample(x, getattr(self, f"grid_{cam}_{i}"), mode="bilinear",
                                         padding_mode="zeros", align_corners=False))
            feats.append(per)
        fused = []
        for i in range(self.levels):
            y = self.fuse[i](torch.cat([f[i] for f in feats], dim=1))
            if i > 0:  # timm blocks take NHWC
                y = self.attn[i - 1](y.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)
            fused.append(y)
        y = fused[-1]
        for j, (up, dec) in enumerate(zip(self.up, self.dec)):
            y = dec(up(y) + fused[self.levels - 2 - j])
        return self.head(y)


def export(model, inputs, names, path):
    model.eval()
    with torch.no_grad():
        torch.onnx.export(model, tuple(inputs), path, input_names=list(names), output_names=["output"],
                          opset_version=17, dynamo=False)


def save_inputs(d, names, inputs):
    os.makedirs(d, exist_ok=True)
    for n, x in zip(names, inputs):
        np.save(os.path.join(d, f"{n}.npy"), x.numpy())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="/tmp/bench_models/suite")
    ap.add_argument("--only", nargs="*")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    todo = {
        "bev_window_timm": lambda: (BevWindowTimm(), CAMERAS,
                                    [torch.rand(1, 10, 128, 256, generator=g) for _ in CAMERAS]),
        "mobilenetv3_timm": lambda: (timm.create_model("mobilenetv3_large_100", pretrained=False), ("input",),
                                     [torch.randn(1, 3, 224, 224, generator=g)]),
    }
    for zoo, size in ZOO_SIZES.items():
        todo[f"{zoo}_224"] = lambda zoo=zoo, size=size: (
            zoo_fixtures.build(zoo), ("input",), [torch.randn(1, 3, size, size, generator=g)])
    for name, make in todo.items():
        if a.only and name not in a.only:
            continue
        model, names, inputs = make()
        path = os.path.join(a.out, f"{name}.onnx")
        export(model, inputs, names, path)
        save_inputs(os.path.join(a.out, name), names, inputs)
        print(f"{path}: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters")


if __name__ == "__main__":
    main()
