"""Train the BEV network on a make_dataset folder; checkpoint, evaluate, export the best model.

    python train.py --data /work/data/train_set --name main [--resume] [--budget-min 95]
    python train.py --data /work/data/train_set --name ft --init-from runs/main/best.pt --lr 4e-4

DATA holds train/ and val/ split folders. Every --ckpt-every steps runs/NAME/ckpt.pt is written
(atomically); every --eval-every steps the val mIoU is computed and, when it improves,
runs/NAME/best.pt is written and exported to runs/NAME/export/bev_unetxst.onnx (unless
--no-export; --export-to elsewhere), so a model is always there. Not to weights/: the shipped
model changes only when someone copies a better export there (a run in progress must not replace
what the tests and fixtures were made with). The learning rate follows a cosine from --lr to --lr-min over the training-time budget
(--budget-min; the elapsed training time is kept in the checkpoint, so --resume continues the
schedule), or over --steps when that comes first. Training time is the CPU time of the training
thread spent in training steps (time.thread_time; not the val passes): a process that is stopped
(SIGSTOP) or waits for a busy core keeps its schedule, where wall time would spend the budget
while it stands still. With --threads 1 it is all the step's compute; with more threads the
main thread's share (which, spinning at the barriers, is close to the step's wall time on free
cores).

--soft trains on the segmenter's class probabilities (segment_split.py --probs; the npz's
`probs`) instead of the one-hot of its argmax, and marks the export's metadata
"camera_input": "probabilities", which makes `run_bev --rgb` / `evaluate --rgb` hand the network
the softmax too (src/pipeline/network.rs CameraInput).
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from data import BEV_CLASSES, class_weights, load_split, one_hot  # noqa: E402


def to_input(cams):
    """A batch of cameras -> the network's float input [B, 4, C, h, w]: class indices [B, 4, h, w]
    one-hot, or segment_split.py probabilities [B, 4, C, h, w] (uint8 = round(255 p), or float)."""
    t = torch.from_numpy(np.ascontiguousarray(cams))
    if t.dim() == 4:
        return one_hot(t)
    return t.float() / 255.0 if t.dtype == torch.uint8 else t.float()
from evaluate import iou_table  # noqa: E402
from geometry import load_homographies  # noqa: E402
from model import build, count_params, flops_per_frame, grow_state  # noqa: E402

REPO = os.path.abspath(os.path.join(HERE, ".."))


def log(fh, **kv):
    kv["time"] = time.strftime("%H:%M:%S", time.gmtime())
    line = json.dumps(kv)
    print(line, flush=True)
    fh.write(line + "\n")
    fh.flush()


def save(path, obj):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def confusion(model, cams, label, homs, batch=16):
    """[10,10] confusion (rows = truth, cols = prediction) over a split."""
    n = 10
    cm = torch.zeros(n * n, dtype=torch.int64)
    model.eval()
    with torch.no_grad():
        for i in range(0, len(cams), batch):
            x = to_input(cams[i : i + batch])
            pred = model.forward_batch(x, homs).argmax(1)
            y = torch.from_numpy(label[i : i + batch]).long()
            cm += torch.bincount((y * n + pred).reshape(-1), minlength=n * n)
    model.train()
    return cm.reshape(n, n).numpy()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="folder with train/ and val/ split folders")
    ap.add_argument("--name", default="main")
    ap.add_argument("--size", default="64x128", help="network HxW (1:2)")
    ap.add_argument("--filters", default="16,32,64,128")
    ap.add_argument("--win", type=int, default=4)
    ap.add_argument("--in-factor", type=int, default=1, choices=(1, 2),
                    help="cameras at this multiple of --size (2: a stride-2 stem conv brings them down)")
    ap.add_argument("--stem", type=int, default=16, help="extra stem channels beside the 10 identity ones")
    ap.add_argument("--ipm-skip", action="store_true", help="warped one-hot cameras into the last decoder conv "
                    "and the classifier")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--lr-min", type=float, default=2e-5)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--wd", type=float, default=1e-6)
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--budget-min", type=float, help="training-time budget for the schedule, in CPU minutes of the "
                    "training thread's steps (a stopped process keeps its schedule; see the doc above) [95; on --resume "
                    "the checkpoint's, which this replaces when given: the cosine then ends at the new budget]")
    ap.add_argument("--ckpt-every", type=int, default=100)
    ap.add_argument("--eval-every", type=int, default=250)
    # 1 by default: on the shared 2-core box two threads were 2-4x slower per step than one
    # (measured 5-13 s vs 1.6-2.8 s with other jobs running), the barrier waits on a busy core.
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--homographies", help="JSON from examples/ipm --print-homographies (default: run it, "
                    "else training/geometry.py)")
    ap.add_argument("--train-seg", help="npz of training/segment_split.py (the segmenter's output for the train "
                    "split's photos): added to the training set beside the exact class images, same labels")
    ap.add_argument("--val-seg", help="the same for the val split: scored too, the best checkpoint is the best mean "
                    "of the exact and the segmented val mIoU (see --select)")
    ap.add_argument("--seg-only", action="store_true", help="train on the --train-seg cameras only, not beside the "
                    "exact class images (a network for the photo path alone, weights/bev_unetxst_rgb.onnx)")
    ap.add_argument("--soft", action="store_true", help="train and score on the segmenter's class probabilities "
                    "(the `probs` of the --train-seg / --val-seg npz, segment_split.py --probs) instead of the one-hot "
                    "of its argmax; needs --seg-only; the export's metadata says \"camera_input\": \"probabilities\"")
    ap.add_argument("--select", choices=("mean", "exact", "seg"), default="mean",
                    help="which val mIoU picks the best checkpoint: the mean of exact and segmented (default), "
                    "the exact one, or the segmented one (needs --val-seg)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--init-from", help="warm start: take the network weights (and its size, filters, window and "
                    "homographies) from this checkpoint, with a fresh optimizer and learning-rate schedule")
    ap.add_argument("--no-export", action="store_true")
    ap.add_argument("--export-to", help="ONNX path of the best model [default: runs/NAME/export/bev_unetxst.onnx]")
    a = ap.parse_args()
    budget_given = a.budget_min is not None
    if not budget_given:
        a.budget_min = 95.0
    if a.seg_only and not a.train_seg:
        ap.error("--seg-only needs --train-seg")
    if a.select == "seg" and not a.val_seg:
        ap.error("--select seg needs --val-seg")
    if a.soft and not a.seg_only:
        ap.error("--soft needs --seg-only (probabilities and class images do not share one training array)")

    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    h, w = (int(v) for v in a.size.split("x"))
    run = os.path.join(HERE, "runs", a.name)
    a.export_to = a.export_to or os.path.join(run, "export", "bev_unetxst.onnx")
    os.makedirs(run, exist_ok=True)
    ckpt_path, best_path = os.path.join(run, "ckpt.pt"), os.path.join(run, "best.pt")
    fh = open(os.path.join(run, "log.jsonl"), "a")

    # The checkpoints first: the grid (and the camera size) are a resumed or warm-started
    # model's own, and the data is loaded at them.
    resume = a.resume and os.path.exists(ckpt_path)
    ck = torch.load(ckpt_path, map_location="cpu", weights_only=False) if resume else None
    init = None
    if a.init_from and not ck:
        init = torch.load(a.init_from, map_location="cpu", weights_only=False)
    if ck or init:
        h, w = ((ck or init)["config"][k] for k in ("h", "w"))
    f_in = ck["config"].get("in_factor", 1) if ck else a.in_factor

    def split(name):
        cams, lab, _ = load_split(os.path.join(a.data, name), h, w)
        if f_in != 1:
            cams, _, _ = load_split(os.path.join(a.data, name), h * f_in, w * f_in)
        return cams, lab

    def seg_cams(name, cams, seg_path):
        """The segmenter's cameras for the frames of split `name` (same order, same labels)."""
        z = np.load(seg_path)
        names = list(load_split(os.path.join(a.data, name), h, w)[2])
        if list(z["names"]) != names or z["cams"].shape[1:] != cams.shape[1:]:
            raise ValueError(f"{seg_path}: frames {len(z['names'])} {z['cams'].shape[1:]} do not match "
                             f"{a.data}/{name} ({len(names)} {cams.shape[1:]})")
        if not soft:
            return z["cams"]
        if "probs" not in z.files:
            raise ValueError(f"{seg_path}: no `probs` (--soft needs segment_split.py --probs)")
        p = z["probs"]
        if p.shape[:2] != z["cams"].shape[:2] or p.shape[2] != 10 or p.shape[3:] != cams.shape[2:]:
            raise ValueError(f"{seg_path}: probs {p.shape}, expected [N, 4, 10, {cams.shape[2]}, {cams.shape[3]}]")
        return p

    # The input kind is the run's own on --resume (the checkpoint's config).
    soft = (ck["config"].get("camera_input") if ck else ("probabilities" if a.soft else "one_hot")) == "probabilities"
    t0 = time.time()
    if a.seg_only:
        # Only the labels and the frame order are needed from the split; the cameras are the
        # segmenter's (this skips decoding the exact cameras at the camera size).
        tr_lab = load_split(os.path.join(a.data, "train"), h, w)[1]
        n_tr, cam_shape = len(tr_lab), (4, h * f_in, w * f_in)
        tr_cams = seg_cams("train", np.empty((0,) + cam_shape, np.uint8), a.train_seg)
        if len(tr_cams) != n_tr:
            raise ValueError(f"{a.train_seg}: {len(tr_cams)} frames, {a.data}/train has {n_tr}")
    else:
        tr_cams, tr_lab = split("train")
    if a.train_seg and not a.seg_only:
        tr_cams = np.concatenate([tr_cams, seg_cams("train", tr_cams, a.train_seg)])
        tr_lab = np.concatenate([tr_lab, tr_lab])
    va_cams, va_lab = split("val")
    vals = {"val": (va_cams, va_lab)}
    if a.val_seg:
        vals["val_seg"] = (seg_cams("val", va_cams, a.val_seg), va_lab)
    wts, shares = class_weights(tr_lab)
    log(fh, event="data", train=len(tr_cams), val=len(va_cams), load_s=round(time.time() - t0, 1),
        shares={c: round(float(f), 6) for c, f in zip(BEV_CLASSES, shares)},
        weights={c: round(float(v), 3) for c, v in zip(BEV_CLASSES, wts)})

    if ck:
        cfg = ck["config"]
        homs_np, hsrc = np.array(ck["homographies"], np.float32), ck["homography_source"]
    else:
        cfg = {"h": h, "w": w, "filters": [int(v) for v in a.filters.split(",")], "win": a.win,
               "in_factor": a.in_factor, "stem": a.stem if a.in_factor == 2 else 0, "ipm_skip": a.ipm_skip,
               "batch": a.batch, "lr": a.lr, "lr_min": a.lr_min, "wd": a.wd, "betas": [0.9, 0.99],
               "warmup": a.warmup, "budget_min": a.budget_min, "seed": a.seed, "data": os.path.abspath(a.data)}
        # Recorded in the exported metadata: what the network was trained on and selected by.
        cfg.update({"train_seg": a.train_seg and os.path.abspath(a.train_seg), "seg_only": a.seg_only,
                    "val_seg": a.val_seg and os.path.abspath(a.val_seg), "select": a.select,
                    "camera_input": "probabilities" if soft else "one_hot", "budget_clock": "thread_cpu"})
        homs_np, hsrc = load_homographies(os.path.join(REPO, "rigs", "cam2bev_1_FRLR"), h, w, repo=REPO,
                                          json_path=a.homographies)
        if init:
            # The architecture and geometry are the warm start's (grown by the options given
            # here: in_factor / stem / ipm_skip); the schedule is new.
            for k in ("h", "w", "filters", "win"):
                cfg[k] = init["config"][k]
            cfg["init_from"] = {"path": os.path.abspath(a.init_from), "step": init["step"],
                                "best_val": init.get("best_val")}
            homs_np, hsrc = np.array(init["homographies"], np.float32), init["homography_source"]
    homs = torch.from_numpy(homs_np)
    model = build(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg["lr"], betas=tuple(cfg["betas"]), weight_decay=cfg["wd"])
    step, elapsed, best = 0, 0.0, None
    if ck:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        step, elapsed, best = ck["step"], ck["elapsed"], ck.get("best_val")
    elif init:
        grow_state(model, init["model"])
    log(fh, event="start", resume=bool(ck), step=step, params=count_params(model),
        gflop_per_frame=round(flops_per_frame(model) / 1e9, 3), homographies=hsrc, config=cfg)

    weight_t = torch.tensor(wts, dtype=torch.float32)
    rng = np.random.default_rng(cfg["seed"] + step)
    if ck and budget_given:
        cfg["budget_min"] = a.budget_min
    budget_s = cfg["budget_min"] * 60

    def lr_at(step, elapsed):
        if step < cfg["warmup"]:
            return cfg["lr"] * (step + 1) / cfg["warmup"]
        p = min(1.0, max(elapsed / budget_s, step / a.steps))
        return cfg["lr_min"] + 0.5 * (cfg["lr"] - cfg["lr_min"]) * (1 + math.cos(math.pi * p))

    def checkpoint(path):
        save(path, {"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "elapsed": elapsed,
                    "config": cfg, "homographies": homs_np.tolist(), "homography_source": hsrc,
                    "class_weights": wts.tolist(), "class_shares": shares.tolist(), "best_val": best})

    def export_best():
        from export import write_all

        meta = write_all(model, a.export_to, homs_np, hsrc, cfg, step, best)
        log(fh, event="export", step=step, path=a.export_to, max_abs_diff=meta["onnxruntime_check"]["max_abs_diff"])

    def evaluate():
        nonlocal best
        te = time.time()
        per = {k: iou_table(confusion(model, c, lab, homs)) for k, (c, lab) in vals.items()}
        # With --val-seg the mean of the exact and the segmented val mIoU by default, so the kept
        # checkpoint serves both kinds of input; --select seg keeps the best for photos alone (a
        # separate photo weights file). The per-class table logged is the selected one's (exact for mean).
        miou = {"mean": float(np.mean([m for _, m in per.values()])), "exact": per["val"][1],
                "seg": per.get("val_seg", (None, None))[1]}[a.select]
        iou = per["val_seg" if a.select == "seg" else "val"][0]
        improved = best is None or miou > best["miou"]
        log(fh, event="val", step=step, miou=miou, iou=iou, eval_s=round(time.time() - te, 1), improved=improved,
            **({"miou_exact": per["val"][1], "miou_seg": per["val_seg"][1], "iou_seg": per["val_seg"][0]}
               if "val_seg" in per else {}))
        if improved:
            best = {"miou": miou, "iou": iou, "step": step}
            checkpoint(best_path)
            if not a.no_export:
                try:
                    export_best()
                except Exception as e:  # a failed export must not stop the run; the .pt is saved
                    log(fh, event="export_failed", step=step, error=repr(e))
            model.train()

    if init:
        # The warm start's own score first: with a new kind of val data (segmented inputs) it is
        # the bar a fine-tune must beat, and what is kept if it never does.
        evaluate()
    model.train()
    n = len(tr_cams)
    order, pos = rng.permutation(n), 0
    run_loss, t_log = 0.0, time.time()
    t_start = time.time()
    while step < a.steps and elapsed < budget_s:
        ts = time.thread_time()
        if pos + cfg["batch"] > n:
            order, pos = rng.permutation(n), 0
        idx = np.sort(order[pos : pos + cfg["batch"]])
        pos += cfg["batch"]
        x = to_input(tr_cams[idx])
        y = torch.from_numpy(tr_lab[idx]).long()
        for g in opt.param_groups:
            g["lr"] = lr_at(step, elapsed)
        loss = F.cross_entropy(model.forward_batch(x, homs), y, weight=weight_t)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        elapsed += time.thread_time() - ts
        run_loss += loss.item()
        if step % 20 == 0:
            log(fh, event="train", step=step, loss=round(run_loss / 20, 4), lr=round(opt.param_groups[0]["lr"], 7),
                s_per_step=round((time.time() - t_log) / 20, 3), elapsed_min=round(elapsed / 60, 1),
                wall_min=round((time.time() - t_start) / 60, 1))
            run_loss, t_log = 0.0, time.time()
        if step % a.ckpt_every == 0:
            checkpoint(ckpt_path)
        if step % a.eval_every == 0:
            evaluate()
    checkpoint(ckpt_path)
    if best is None or best["step"] != step:
        evaluate()
    log(fh, event="done", step=step, elapsed_min=round(elapsed / 60, 1), best=best)


if __name__ == "__main__":
    main()
