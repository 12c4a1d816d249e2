"""SegFormer parity fixtures for tests/segformer.rs (issue 9).

Builds SegformerForSemanticSegmentation from a SegformerConfig (offline, no download), exports it
with torch.onnx.export (the default dynamo exporter at opset 18 and dynamo=False at opset 17) and
writes, per case, tests/fixtures/segformer/<case>/:
  model.onnx     the exported graph; every float initializer with >= MIN_EXTERNAL (onnx_fixture_common) elements is moved
                 to external data in `weights.bin` (not committed)
  weights.json   how to regenerate weights.bin: per tensor its byte offset, element count, SplitMix64
                 seed, scale and offset (value = offset + scale * u, u uniform in [-1, 1), f32 math)
                 and its first two values (so a generator mismatch is told apart from a runtime
                 mismatch), plus the input's name, shape and seed
  output.npy     onnxruntime's logits for the regenerated weights and the generated input

The Rust test regenerates weights.bin with the same generator (tests/common/mod.rs `Rng`), so the
committed fixtures stay small (the B0 weights alone are ~15 MB). Each tensor keeps its own mean and
a uniform spread with its own std, so BatchNorm variances stay positive and constants stay constant.

    /work/venv/bin/python training/segformer_fixtures.py [--out tests/fixtures/segformer] [--only CASE]
    /work/venv/bin/python training/segformer_fixtures.py --shipped weights/segformer_tiny.onnx FRAME.png
    /work/venv/bin/python training/segformer_fixtures.py --shipped weights/segformer_skip_256x512.onnx FRAME.png \
        --name shipped_skip --row-step 4

The second form writes shipped_tiny/ (input.png + onnxruntime logits) for a shipped segmenter;
--name picks the folder, --row-step K keeps every K-th logits row only (the 128x256 logits of the
skip segmenter are 1.3 MB in full; the test compares the same rows).
"""

import argparse
import json
import os
import tempfile

import numpy as np
import onnxruntime as ort
import torch
from transformers import SegformerConfig, SegformerForSemanticSegmentation

from onnx_fixture_common import write_fixture

CASES = {
    # MiT-b0-shaped encoder + all-MLP decoder at 256x512.
    "b0_256x512": dict(
        size=(256, 512),
        config=dict(
            depths=[2, 2, 2, 2],
            hidden_sizes=[32, 64, 160, 256],
            num_attention_heads=[1, 2, 5, 8],
            sr_ratios=[8, 4, 2, 1],
            decoder_hidden_size=256,
            num_labels=10,
        ),
    ),
    # Small, at a size that is not a multiple of 32 (18x34 -> 9x17 -> 5x9 -> 3x5 token grids; the
    # stage-1 reduction conv (8x8, stride 8) floors 18x34 to 2x4).
    "small_72x136": dict(
        size=(72, 136),
        config=dict(
            depths=[1, 1, 1, 1],
            hidden_sizes=[16, 32, 48, 64],
            num_attention_heads=[1, 2, 3, 4],
            sr_ratios=[8, 4, 2, 1],
            decoder_hidden_size=32,
            num_labels=10,
        ),
    ),
}
EXPORTERS = {"dynamo": dict(dynamo=True, opset_version=18), "legacy": dict(dynamo=False, opset_version=17)}


class LogitsOnly(torch.nn.Module):
    """The exported graph returns the logits tensor, not transformers' output dataclass."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, pixel_values):
        return self.model(pixel_values=pixel_values).logits


def build(case):
    torch.manual_seed(0)
    model = SegformerForSemanticSegmentation(SegformerConfig(**CASES[case]["config"]))
    # Make every parameter matter: PyTorch-default-sized weights (attention logits O(1), not the
    # 0.02 init's near-uniform softmax), non-zero biases, non-trivial norms and BatchNorm stats.
    with torch.no_grad():
        for mod in model.modules():
            if isinstance(mod, (torch.nn.Linear, torch.nn.Conv2d)):
                fan_in = mod.weight[0].numel()
                mod.weight.uniform_(-(fan_in**-0.5), fan_in**-0.5)
                if mod.bias is not None:
                    mod.bias.uniform_(-0.1, 0.1)
            elif isinstance(mod, (torch.nn.LayerNorm, torch.nn.BatchNorm2d)):
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.1, 0.1)
                if isinstance(mod, torch.nn.BatchNorm2d):
                    mod.running_mean.uniform_(-0.1, 0.1)
                    mod.running_var.uniform_(0.5, 1.5)
    return LogitsOnly(model.eval())


def export(case, exporter, path):
    h, w = CASES[case]["size"]
    x = torch.zeros(1, 3, h, w)
    kw = EXPORTERS[exporter]
    with torch.no_grad():
        torch.onnx.export(
            build(case), (x,), path, input_names=["pixel_values"], output_names=["logits"], **kw
        )


def make(case, exporter, out_root):
    name = f"{case}_{exporter}"
    h, w = CASES[case]["size"]
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "raw.onnx")
        export(case, exporter, raw)
        meta = dict(case=case, exporter=exporter, opset=EXPORTERS[exporter]["opset_version"],
                    config=CASES[case]["config"], torch=torch.__version__)
        model, logits, nbytes = write_fixture(raw, os.path.join(out_root, name), "pixel_values", [1, 3, h, w], "logits", meta)
    ops = sorted({n.op_type for n in model.graph.node})
    print(f"{name}: {len(model.graph.node)} nodes, ops {ops}, weights {nbytes} B, logits {list(logits.shape)} max|ref| {np.abs(logits).max():.4g}")


def make_shipped(model_path, image_path, out_root, name="shipped_tiny", row_step=1):
    """tests/fixtures/segformer/<name>/: one real photo-like camera frame (input.png, already
    at the segmenter's input size) and onnxruntime's logits of a shipped segmenter on it (every
    row_step-th row)."""
    from PIL import Image

    sess = ort.InferenceSession(model_path, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    _, _, h, w = inp.shape
    img = Image.open(image_path).convert("RGB").resize((w, h), Image.BILINEAR)
    out = os.path.join(out_root, name)
    os.makedirs(out, exist_ok=True)
    img.save(os.path.join(out, "input.png"))
    rgb = np.asarray(img).astype(np.float32).transpose(2, 0, 1)[None]
    # Same f32 arithmetic as the Rust test: (v / 255 - mean) / std.
    mean = np.array([0.485, 0.456, 0.406], np.float32).reshape(1, 3, 1, 1)
    std = np.array([0.229, 0.224, 0.225], np.float32).reshape(1, 3, 1, 1)
    x = ((rgb / np.float32(255.0)) - mean) / std
    (logits,) = sess.run(None, {inp.name: x.astype(np.float32)})
    np.save(os.path.join(out, "output.npy"), np.ascontiguousarray(logits[:, :, ::row_step]).astype(np.float32))
    root = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    spec = dict(model=os.path.relpath(os.path.abspath(model_path), root), image=os.path.basename(image_path),
                input=dict(name=inp.name, shape=[1, 3, h, w]), output=dict(name=sess.get_outputs()[0].name, shape=list(logits.shape)),
                onnxruntime=ort.__version__)
    if row_step > 1:
        spec["row_step"] = row_step
    with open(os.path.join(out, "spec.json"), "w") as f:
        json.dump(spec, f, indent=1)
    print(f"{name}: logits {list(logits.shape)} (every {row_step} rows kept) max|ref| {np.abs(logits).max():.4g}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures", "segformer"))
    ap.add_argument("--only", help="one case directory name, e.g. small_72x136_dynamo")
    ap.add_argument("--shipped", nargs=2, metavar=("MODEL", "IMAGE"),
                    help="only the shipped-segmenter fixture: weights/segformer_tiny.onnx and one -rgb camera frame")
    ap.add_argument("--name", default="shipped_tiny", help="with --shipped: the fixture folder")
    ap.add_argument("--row-step", type=int, default=1, help="with --shipped: keep every K-th logits row")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.shipped:
        make_shipped(args.shipped[0], args.shipped[1], args.out, args.name, args.row_step)
        return
    for case in CASES:
        for exporter in EXPORTERS:
            if args.only and args.only != f"{case}_{exporter}":
                continue
            make(case, exporter, args.out)


if __name__ == "__main__":
    main()
