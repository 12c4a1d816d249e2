"""onnxruntime's argmax of the shipped network on the committed sample frames (examples/data).

tests/shipped_argmax.rs runs the same frames through the project's runtime and checks that the
two argmax maps agree on >= 99.9 % of cells (issue 6). Re-run after re-exporting the model:

    /work/venv/bin/python training/make_argmax_fixture.py
"""
import json
import os

import numpy as np
import onnxruntime as ort

import data

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(ROOT, "weights", "bev_unetxst.onnx")
SET = os.path.join(ROOT, "examples", "data")
OUT = os.path.join(ROOT, "tests", "fixtures", "shipped_argmax")


def main():
    sess = ort.InferenceSession(MODEL, providers=["CPUExecutionProvider"])
    h, w = sess.get_inputs()[0].shape[2:]  # camera input size
    oh_, ow_ = sess.get_outputs()[0].shape[2:]  # the BEV grid (h / f, w / f)
    with open(os.path.join(ROOT, "weights", f"homographies_{oh_}x{ow_}.json")) as f:
        hom = json.load(f)["cameras"]
    H = np.array([hom[c]["bev_to_camera_normalized"] for c in data.CAMERAS], np.float32)
    os.makedirs(OUT, exist_ok=True)
    names = sorted(os.listdir(os.path.join(SET, "front")))
    for n in names:
        feeds = {"homographies": H}
        for cam in data.CAMERAS:
            idx = data.load_png_index(os.path.join(SET, cam, n), data.INPUT_LUT, h, w)
            oh = (idx[None] == np.arange(10, dtype=np.uint8)[:, None, None]).astype(np.float32)
            feeds[cam] = oh[None]
        logits = sess.run(["logits"], feeds)[0]
        np.save(os.path.join(OUT, n.replace(".png", ".npy")), logits[0].argmax(0).astype(np.uint8))
    print(f"{len(names)} frames, cameras {h}x{w}, grid {oh_}x{ow_} -> {OUT}")


if __name__ == "__main__":
    main()
