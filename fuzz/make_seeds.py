#!/usr/bin/env python3
"""Writes the seed corpus under fuzz/corpus/<target>/ from the repo's fixtures (run from the
repo root with /work/venv/bin/python or any Python with numpy and Pillow). Small on purpose:
the fuzzer grows its own working corpus outside the repo; these seeds give it the formats."""
import io, json, os, shutil, struct
import numpy as np
from PIL import Image

C = "fuzz/corpus"
def out(target, name, data):
    os.makedirs(f"{C}/{target}", exist_ok=True)
    with open(f"{C}/{target}/{name}", "wb") as f:
        f.write(data)

for m in ["unary_relu", "softmax_axis1", "reshape_zero_minus1", "gemm_transa", "slice_basic",
          "expand", "concat_axis1", "resize_nearest_scales", "maxpool_3x3_s2_pad1", "split_sizes",
          "conv_3x3_pad1", "convtranspose_s2", "batchnorm", "gather_axis0", "transpose_perm",
          "reducemean_keep", "layernorm_last", "shape_chain_reshape", "avgpool_exclude_pad_ceil",
          "gridsample_bilinear_zeros_ac0", "argmax_axis1_keep"]:
    out("onnx_import", f"{m}.onnx", open(f"tests/fixtures/onnx/{m}/model.onnx", "rb").read())

def npy(a):
    b = io.BytesIO(); np.save(b, a); return b.getvalue()
out("npy", "f32_2x3.npy", npy(np.arange(6, dtype=np.float32).reshape(2, 3)))
out("npy", "f16_4.npy", npy(np.array([0, 1, -2, 65504], dtype=np.float16)))
out("npy", "f64_scalar.npy", npy(np.float64(3.5)))
out("npy", "i64_3.npy", npy(np.array([1, -2, 3], dtype=np.int64)))
out("npy", "u8_2x2.npy", npy(np.array([[0, 255], [7, 9]], dtype=np.uint8)))
out("npy", "bool_3.npy", npy(np.array([True, False, True])))
out("npy", "empty_0x4.npy", npy(np.zeros((0, 4), dtype=np.float32)))

def st(tensors):
    header, blob = {}, b""
    for name, (dtype, shape, raw) in tensors.items():
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(blob), len(blob) + len(raw)]}
        blob += raw
    h = json.dumps(header).encode()
    return struct.pack("<Q", len(h)) + h + blob
out("safetensors", "f32_i64.safetensors", st({
    "w": ("F32", [2, 2], np.arange(4, dtype=np.float32).tobytes()),
    "idx": ("I64", [3], np.array([0, 1, 2], dtype=np.int64).tobytes())}))
out("safetensors", "f16_f64_i32.safetensors", st({
    "h": ("F16", [2], np.array([1, 2], dtype=np.float16).tobytes()),
    "d": ("F64", [1], np.array([0.5]).tobytes()),
    "i": ("I32", [2, 1], np.array([3, 4], dtype=np.int32).tobytes())}))
out("safetensors", "u8_refused.safetensors", st({"b": ("U8", [2], b"\x01\x02")}))

for f in ["drone", "front", "rear", "left", "right"]:
    out("rig_yaml", f"{f}.yaml", open(f"rigs/cam2bev_1_FRLR/{f}.yaml", "rb").read())

for f in ["cam2bev_input_10", "cam2bev_bev_9_occl", "identity10"]:
    out("palette_csv", f"{f}.csv", open(f"palettes/{f}.csv", "rb").read())

# Camera images: a 48x24 crop of a sample frame (palette colours, nearest resize), as RGB, RGBA,
# palette-indexed and grey PNG, and as baseline and progressive JPEG.
img = Image.open("examples/data/front/000000.png").convert("RGB").resize((48, 24), Image.NEAREST)
def enc(im, fmt, **kw):
    b = io.BytesIO(); im.save(b, fmt, **kw); return b.getvalue()
out("camera_png", "rgb.png", enc(img, "PNG"))
out("camera_png", "rgba.png", enc(img.convert("RGBA"), "PNG"))
out("camera_png", "indexed.png", enc(img.quantize(16), "PNG"))
out("camera_png", "grey16.png", enc(img.convert("L").convert("I;16"), "PNG"))
out("camera_jpeg", "baseline.jpg", enc(img, "JPEG", quality=80))
out("camera_jpeg", "progressive.jpg", enc(img, "JPEG", quality=60, progressive=True))
out("camera_jpeg", "grey.jpg", enc(img.convert("L"), "JPEG"))

# Frame listings (format in src/fuzzing.rs `frame_discovery`): byte 0 = cameras - 1 | 4 labels
# | 8 tolerance; then the f64 tolerance; then lines of folder byte + file name.
def listing(ncam, labels, tol, entries):
    head = (ncam - 1) | (4 if labels else 0) | (8 if tol is not None else 0)
    b = bytes([head]) + (struct.pack("<d", tol) if tol is not None else b"")
    return b + b"\n".join(bytes([k]) + n.encode() for k, n in entries)
out("frame_discovery", "exact_4cam_labels", listing(4, True, None,
    [(k, f"00000{i}.png") for i in range(3) for k in range(5)] + [(1, "000009.png"), (0, ".hidden.png")]))
out("frame_discovery", "sync_2cam", listing(2, False, 20.0,
    [(0, "1000.png"), (0, "1033.5.png"), (1, "1005.PNG"), (1, "1040.png"), (1, "2000.png")]))
out("frame_discovery", "sync_non_numeric", listing(2, True, 5.0, [(0, "a.png"), (1, "b.png"), (2, "1.png")]))
