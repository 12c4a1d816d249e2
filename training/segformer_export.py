"""SegFormer model construction and ONNX export for the project's segmenter (issue 9).

build_model(config) makes a SegformerForSemanticSegmentation from a SegformerConfig (offline);
export_onnx(model, h, w, path) writes a logits-only ONNX file (dynamo=False, opset 17, weights
inside, static input [1, 3, h, w]) and checks it against PyTorch with onnxruntime.

Re-export a saved state dict (e.g. to change the input size):

    /work/venv/bin/python training/segformer_export.py --state STATE.pt --config CONFIG.json \
        --size 128x256 --out weights/segformer_tiny.onnx
"""

import argparse
import json

import numpy as np
import torch

MEAN = [0.485, 0.456, 0.406]  # ImageNet, as SegformerImageProcessor
STD = [0.229, 0.224, 0.225]


class LogitsOnly(torch.nn.Module):
    """The exported graph returns the logits tensor, not transformers' output dataclass."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, pixel_values):
        return self.model(pixel_values=pixel_values).logits


def build_model(config):
    from transformers import SegformerConfig, SegformerForSemanticSegmentation

    return LogitsOnly(SegformerForSemanticSegmentation(SegformerConfig(**config)))


def export_onnx(model, h, w, path, seed=0):
    """Exports and returns the onnxruntime-vs-PyTorch check (max |diff| / max |ref|)."""
    import onnx
    import onnxruntime as ort

    model = model.eval()
    with torch.no_grad():
        torch.onnx.export(model, (torch.zeros(1, 3, h, w),), path, input_names=["pixel_values"],
                          output_names=["logits"], dynamo=False, opset_version=17)
    onnx.checker.check_model(onnx.load(path))
    x = torch.randn(1, 3, h, w, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        ref = model(x).numpy()
    got = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(None, {"pixel_values": x.numpy()})[0]
    rel = float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-12))
    if rel > 1e-4:
        raise RuntimeError(f"{path}: onnxruntime differs from PyTorch by {rel:.3g} (relative to max |ref|)")
    return dict(onnxruntime_vs_torch_rel=rel, shape=list(got.shape))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--state", required=True, help="torch state dict of the LogitsOnly wrapper (.pt)")
    ap.add_argument("--config", required=True, help="JSON with the SegformerConfig fields (or a segformer_tiny.json with a `config` key)")
    ap.add_argument("--size", default="128x256")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    with open(args.config) as f:
        cfg = json.load(f)
    cfg = cfg.get("config", cfg)
    h, w = (int(v) for v in args.size.lower().split("x"))
    model = build_model(cfg)
    model.load_state_dict(torch.load(args.state, map_location="cpu"))
    print(json.dumps(export_onnx(model, h, w, args.out)))


if __name__ == "__main__":
    main()
