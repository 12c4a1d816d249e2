"""Model-zoo parity fixtures for tests/onnx_zoo_models.rs (issue 16).

Random-initialised torchvision models (no pretrained weights: nothing is downloaded), exported the
way their authors export them, with torch.onnx.export: the dynamo exporter at opset 18 and
dynamo=False at opset 17. Per model and exporter, tests/fixtures/onnx_zoo_models/<model>_<exporter>/
holds, as the SegFormer fixtures (training/segformer_fixtures.py, helpers shared in
onnx_fixture_common.py):
  model.onnx     the graph; float initializers with >= 64 elements are external data in
                 `weights.bin` (not committed: the test regenerates it from weights.json)
  weights.json   per tensor its SplitMix64 seed / scale / offset and first values, the input's
                 name / shape / seed, the output's name / shape
  output.npy     onnxruntime's output (no graph optimizations) on the regenerated weights and the
                 generated input

Small inputs keep the tests fast on lavapipe: 64x64 for the CNN classifiers, 112x112 for swin_t
(28 -> 14 -> 7 -> 4 token grids: the last stage is padded to the 7x7 window), 96x96 for the ViT
(a 2-layer, 64-wide VisionTransformer, torchvision's vit_b_16 code with a smaller config) and the
segmentation models (8 classes instead of VOC's 21: the 96x96 logits are the largest committed
files).

    /work/venv/bin/python training/zoo_fixtures.py [--out tests/fixtures/onnx_zoo_models] [--only NAME]
"""

import argparse
import os
import tempfile

import numpy as np
import onnx
import torch
import torchvision
from torchvision import models

from onnx_fixture_common import write_fixture

EXPORTERS = {"dynamo": dict(dynamo=True, opset_version=18), "legacy": dict(dynamo=False, opset_version=17)}


def vit_small():
    # torchvision's vit_b_16 is VisionTransformer(224, 16, 12 layers, 12 heads, 768, 3072).
    return models.VisionTransformer(image_size=96, patch_size=16, num_layers=2, num_heads=4, hidden_dim=64, mlp_dim=256)


MODELS = {
    "resnet18": (lambda: models.resnet18(weights=None), 64),
    "mobilenet_v3_small": (lambda: models.mobilenet_v3_small(weights=None), 64),
    "efficientnet_b0": (lambda: models.efficientnet_b0(weights=None), 64),
    "regnet_y_400mf": (lambda: models.regnet_y_400mf(weights=None), 64),
    "convnext_tiny": (lambda: models.convnext_tiny(weights=None), 64),
    "swin_t": (lambda: models.swin_t(weights=None), 112),
    "vit_small": (vit_small, 96),
    "deeplabv3_mobilenet_v3_large": (
        lambda: models.segmentation.deeplabv3_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=8), 96),
    "lraspp_mobilenet_v3_large": (
        lambda: models.segmentation.lraspp_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=8), 96),
}


class OutOnly(torch.nn.Module):
    """The segmentation models return {"out": ...}: the exported graph returns that tensor."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, x):
        y = self.model(x)
        return y["out"] if isinstance(y, dict) else y


def build(name):
    torch.manual_seed(0)
    model = MODELS[name][0]()
    # Make every parameter matter: non-trivial norms and BatchNorm statistics, non-zero biases,
    # ConvNeXt's layer scales (1e-6 at init) and the ViT's zero-initialised head and class token.
    with torch.no_grad():
        for mod in model.modules():
            if isinstance(mod, (torch.nn.BatchNorm2d, torch.nn.LayerNorm, torch.nn.GroupNorm)):
                if mod.weight is not None:
                    mod.weight.uniform_(0.5, 1.5)
                    mod.bias.uniform_(-0.1, 0.1)
                if isinstance(mod, torch.nn.BatchNorm2d):
                    mod.running_mean.uniform_(-0.1, 0.1)
                    mod.running_var.uniform_(0.5, 1.5)
            elif isinstance(mod, (torch.nn.Linear, torch.nn.Conv2d)):
                if bool((mod.weight == 0).all()):
                    fan_in = mod.weight[0].numel()
                    mod.weight.uniform_(-(fan_in**-0.5), fan_in**-0.5)
                if mod.bias is not None:
                    mod.bias.uniform_(-0.1, 0.1)
        for pname, p in model.named_parameters():
            if p.numel() > 1 and bool((p == p.flatten()[0]).all()):
                if pname.endswith("layer_scale"):
                    p.uniform_(0.1, 1.0)
                else:
                    p.add_(torch.empty_like(p).uniform_(-0.5, 0.5))
    return OutOnly(model.eval())


def export(name, exporter, path):
    s = MODELS[name][1]
    x = torch.zeros(1, 3, s, s)
    with torch.no_grad():
        torch.onnx.export(build(name), (x,), path, input_names=["input"], output_names=["output"],
                          **EXPORTERS[exporter])


def make(name, exporter, out_root):
    case = f"{name}_{exporter}"
    s = MODELS[name][1]
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "raw.onnx")
        export(name, exporter, raw)
        meta = dict(model=name, exporter=exporter, opset=EXPORTERS[exporter]["opset_version"],
                    torch=torch.__version__, torchvision=torchvision.__version__)
        model, y, nbytes = write_fixture(raw, os.path.join(out_root, case), "input", [1, 3, s, s], "output", meta)
    ops = sorted({n.op_type for n in model.graph.node})
    print(f"{case}: {len(model.graph.node)} nodes, {len(ops)} ops {ops}, weights {nbytes} B, "
          f"output {list(y.shape)} max|ref| {np.abs(y).max():.4g}", flush=True)
    return [n.op_type for n in model.graph.node]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures", "onnx_zoo_models"))
    ap.add_argument("--only", help="a model name (both exporters) or one case, e.g. resnet18_dynamo")
    args = ap.parse_args()
    torch.set_num_threads(1)
    # nn.MultiheadAttention's inference fast path (aten::_native_multi_head_attention) has no
    # opset-17 symbolic in the dynamo=False exporter: the ViT is exported through its composite
    # (in-projection, scaled dot-product, out-projection) form, by both exporters alike.
    torch.backends.mha.set_fastpath_enabled(False)
    for name in MODELS:
        graphs = {}
        for exporter in EXPORTERS:
            if args.only and args.only not in (name, f"{name}_{exporter}"):
                continue
            graphs[exporter] = make(name, exporter, args.out)
        if len(graphs) == 2 and graphs["dynamo"] == graphs["legacy"]:
            print(f"{name}: both exporters wrote the same node sequence", flush=True)


if __name__ == "__main__":
    main()
