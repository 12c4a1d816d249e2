"""Average the weights of several checkpoints of one run (stochastic weight averaging over the
tail of a cosine schedule) and score the average on the val split.

    python average.py --data /work/data/big_set --out runs/NAME/avg.pt runs/NAME/snap_*.pt

Checkpoints must share one config. Writes a checkpoint in train.py's format (best_val = the
average's val scores) that export.py takes; prints the val mIoU of each input and of the average.
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from data import load_split  # noqa: E402
from evaluate import iou_table  # noqa: E402
from model import build  # noqa: E402
from train import confusion  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="folder with a val/ split")
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--score-inputs", action="store_true", help="also score every input checkpoint")
    ap.add_argument("ckpts", nargs="+")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cks = [torch.load(p, map_location="cpu", weights_only=False) for p in a.ckpts]
    cfg = cks[0]["config"]
    for p, c in zip(a.ckpts, cks):
        if c["config"] != cfg:
            sys.exit(f"{p}: config differs from {a.ckpts[0]}")
    h, w, f = cfg["h"], cfg["w"], cfg.get("in_factor", 1)
    _, lab, _ = load_split(os.path.join(a.data, "val"), h, w)
    cams = load_split(os.path.join(a.data, "val"), h * f, w * f)[0]
    homs = torch.tensor(np.array(cks[0]["homographies"], np.float32))
    model = build(cfg)

    def score(state):
        model.load_state_dict(state)
        return iou_table(confusion(model, cams, lab, homs))

    if a.score_inputs:
        for p, c in zip(a.ckpts, cks):
            print(json.dumps({"ckpt": p, "step": c["step"], "val_miou": score(c["model"])[1]}), flush=True)
    avg = {k: sum(c["model"][k].double() for c in cks) / len(cks) for k in cks[0]["model"]}
    avg = {k: v.to(cks[0]["model"][k].dtype) for k, v in avg.items()}
    iou, miou = score(avg)
    steps = [c["step"] for c in cks]
    print(json.dumps({"average_of_steps": steps, "val_miou": miou, "iou": iou}), flush=True)
    out = dict(cks[-1])
    out.pop("opt", None)
    out.update(model=avg, best_val={"miou": miou, "iou": iou, "step": cks[-1]["step"], "average_of_steps": steps})
    torch.save(out, a.out)


if __name__ == "__main__":
    main()
