"""Join make_dataset splits (and their segment_split.py outputs) into one split of symlinks, so
train.py, which reads one DATA/train, can train on several generated sets (issue 20).

    /work/venv/bin/python training/merge_splits.py --out DATA/train \
        --split A/train --seg A/train_seg.npz --split B/train --seg B/train_seg.npz [--seg-out OUT.npz]

Frame i of split k becomes OUT/<folder>/<prefix_k>_<name> (prefix: the split's parent folder
name, so the names stay unique and sort split by split), a symlink to the original file for
every camera, label and photo folder. Only the frames present in every folder are taken (a
make_dataset run stopped early leaves some frames with a part of their files). With --seg (one per
--split, in the same order) the segmented cameras of the kept frames are written to --seg-out
(default OUT_seg.npz beside OUT) under the new names, as train.py --train-seg expects.
--no-photos links only the class images and the labels (what train.py --train-seg reads), so a set
whose photos were deleted after segment_split.py (3.7 MB a frame of the 3.9) can be joined.
"""

import argparse
import os

import numpy as np

LABELS = ("front", "rear", "left", "right", "bev+occlusion")
FOLDERS = LABELS + ("front-rgb", "rear-rgb", "left-rgb", "right-rgb")


def complete_frames(split, folders=FOLDERS):
    """Names of the frames that have a file in every folder of `folders` present in the split."""
    present = [f for f in folders if os.path.isdir(os.path.join(split, f))]
    if not present:
        raise FileNotFoundError(f"{split}: none of the folders {', '.join(FOLDERS)}")
    sets = [set(n for n in os.listdir(os.path.join(split, f)) if n.endswith(".png")) for f in present]
    return sorted(set.intersection(*sets)), present, max(len(s) for s in sets)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="new split folder (must not exist)")
    ap.add_argument("--split", action="append", required=True, help="a make_dataset split folder")
    ap.add_argument("--seg", action="append", help="segment_split.py npz of the --split at the same position")
    ap.add_argument("--seg-out", help="merged npz [default: OUT_seg.npz]")
    ap.add_argument("--no-photos", action="store_true", help="link the class images and labels only, not the "
                    "<camera>-rgb/ photos")
    a = ap.parse_args()
    if a.seg and len(a.seg) != len(a.split):
        ap.error(f"{len(a.seg)} --seg for {len(a.split)} --split")
    if os.path.exists(a.out):
        raise FileExistsError(f"{a.out}: exists")
    folders, names, cams = None, [], []
    plan = []
    for k, split in enumerate(a.split):
        split = os.path.abspath(split)
        frames, present, most = complete_frames(split, LABELS if a.no_photos else FOLDERS)
        if folders is None:
            folders = present
        elif present != folders:
            raise ValueError(f"{split}: folders {present}, the first split has {folders}")
        prefix = os.path.basename(os.path.dirname(split))
        print(f"{split}: {len(frames)} complete frames of {most}")
        if a.seg:
            z = np.load(a.seg[k])
            index = {n: i for i, n in enumerate(z["names"])}
            missing = [n for n in frames if n not in index]
            if missing:
                raise ValueError(f"{a.seg[k]}: no segmented cameras for {len(missing)} frames of {split}, "
                                 f"e.g. {missing[0]}")
            cams.append(z["cams"][[index[n] for n in frames]])
        plan += [(split, n, f"{prefix}_{n}") for n in frames]
        names += [f"{prefix}_{n}" for n in frames]
    if len(set(names)) != len(names):
        raise ValueError("two splits share a parent folder name: the merged names would collide")
    for f in folders:
        os.makedirs(os.path.join(a.out, f))
        for split, n, new in plan:
            os.symlink(os.path.join(split, f, n), os.path.join(a.out, f, new))
    if a.seg:
        out = a.seg_out or a.out.rstrip("/") + "_seg.npz"
        order = np.argsort(np.array(names), kind="stable")  # train.py pairs them in sorted order
        tmp = out + ".tmp.npz"
        np.savez(tmp, cams=np.concatenate(cams)[order], names=np.array(names)[order])
        os.replace(tmp, out)
        print(f"wrote {out}")
    print(f"wrote {a.out}: {len(names)} frames")


if __name__ == "__main__":
    main()
