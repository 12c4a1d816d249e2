"""Rig geometry for the network: per-camera normalized homographies (BEV -> camera).

The single source of truth is the runtime's `examples/ipm --print-homographies`; this module
re-derives the same matrices from the rig YAML (docs: ../../shared/notes/cam2bev_conventions.md)
so training works before/without the Rust build, and `load_homographies` prefers the ipm JSON.

Coordinate convention (why align_corners=False): the notes' Si = [[w/2,0,w/2],[0,h/2,h/2]] maps
normalized [-1,1] onto [0, w] pixel units. Read with pixel i covering [i, i+1] (corners on integers),
-1 / +1 are the outer edges of the first / last pixel, which is exactly GridSample with
align_corners=False, and a stride-2 level is then a pure scale of the one above, so one matrix
serves every level. The only residue is that the rig IPM itself uses OpenCV pixel centres on
integers: half a *native* pixel (~0.04 m), 1/15 of a 128-wide network pixel.
"""

import json
import math
import os
import subprocess

import numpy as np

CAMERAS = ("front", "rear", "left", "right")


def read_flat_yaml(path):
    """The rig files are flat `key: number` YAML; no dependency needed."""
    out = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            k, v = line.split(":", 1)
            out[k.strip()] = float(v.strip())
    return out


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def camera_matrix(cam):
    """P = K [R | t], vehicle point -> image pixel (notes: 'Camera matrix')."""
    K = np.array([[cam["fx"], 0, cam["px"]], [0, cam["fy"], cam["py"]], [0, 0, 1.0]])
    Rs = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.0]])
    d = math.radians
    R = Rs @ _rz(-d(cam["yaw"])) @ _ry(-d(cam["pitch"])) @ _rx(-d(cam["roll"]))
    t = -R @ np.array([cam["XCam"], cam["YCam"], cam["ZCam"]])
    return K @ np.hstack([R, t[:, None]])


def bev_to_ground(drone):
    """M (4x3): native BEV pixel -> ground point (x, y, 0, 1) (notes: 'BEV grid')."""
    Hb, Wb = 2 * drone["py"], 2 * drone["px"]
    ext_x = Wb / drone["fx"] * drone["ZCam"]
    ext_y = Hb / drone["fy"] * drone["ZCam"]
    ppm_y, ppm_x = Hb / ext_y, Wb / ext_x
    shift0 = Hb / 2 + drone["YCam"] * ppm_y
    shift1 = Wb / 2 - drone["XCam"] * ppm_x
    return np.array(
        [
            [1 / ppm_x, 0, -shift1 / ppm_x],
            [0, -1 / ppm_y, shift0 / ppm_y],
            [0, 0, 0],
            [0, 0, 1.0],
        ]
    )


def normalized_homographies(rig_dir, h, w):
    """{camera: H_norm (3x3)}: normalized BEV (x, y, 1) -> normalized camera coordinates."""
    drone = read_flat_yaml(os.path.join(rig_dir, "drone.yaml"))
    M = bev_to_ground(drone)
    Hb, Wb = 2 * drone["py"], 2 * drone["px"]
    Si = np.array([[w / 2, 0, w / 2], [0, h / 2, h / 2], [0, 0, 1.0]])
    So = np.linalg.inv(Si)
    out = {}
    for name in CAMERAS:
        cam = read_flat_yaml(os.path.join(rig_dir, f"{name}.yaml"))
        Hc, Wc = 2 * cam["py"], 2 * cam["px"]
        ipm = np.linalg.inv(camera_matrix(cam) @ M)  # camera px -> BEV px
        s = w / Wc
        hs = s * Hc
        oy = (hs - h) / 2
        Ti = np.array([[1, 0, 0], [0, 1, oy], [0, 0, 1.0]])
        Ki = np.array([[Wc / w, 0, 0], [0, Hc / hs, 0], [0, 0, 1.0]])
        hb = (h / w) * Wb
        To = np.array([[1, 0, 0], [0, 1, -(Hb - hb) / 2], [0, 0, 1.0]])
        Ko = np.array([[w / Wb, 0, 0], [0, h / hb, 0], [0, 0, 1.0]])
        cvHr = Ko @ To @ ipm @ Ki @ Ti
        out[name] = np.linalg.inv(So @ cvHr @ Si)
    return out


def ipm_json(repo, rig_dir, h, w):
    """Run the runtime's ipm example (the source of truth); None if it is not available."""
    repo, rig_dir = os.path.abspath(repo), os.path.abspath(rig_dir)
    args = ["--rig", rig_dir, "--print-homographies", "--size", f"{h}x{w}"]
    built = os.path.join(repo, "target", "release", "examples", "ipm")
    # the built example first: `cargo run` would rebuild (and wait on) a crate others are editing
    cmds = ([[built] + args] if os.path.exists(built) else []) + [
        ["cargo", "run", "--release", "--quiet", "--example", "ipm", "--"] + args]
    for cmd in cmds:
        try:
            r = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=1800)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            break
    else:
        return None
    lines = [l for l in r.stdout.strip().splitlines() if l.strip().startswith("{")]
    if not lines:
        return None
    return json.loads(lines[-1])


def load_homographies(rig_dir, h, w, repo=None, json_path=None):
    """[4,3,3] float32 in CAMERAS order, from a JSON file, the ipm example, or Python.

    Returns (array, source) so callers can record where the matrices came from.
    """
    data, source = None, None
    if json_path and os.path.exists(json_path):
        with open(json_path) as f:
            data, source = json.load(f), json_path
    elif repo is not None:
        data = ipm_json(repo, rig_dir, h, w)
        source = "examples/ipm --print-homographies" if data else None
    if data is not None:
        mats = [np.array(data["cameras"][c]["bev_to_camera_normalized"], dtype=np.float64) for c in CAMERAS]
    else:
        hn = normalized_homographies(rig_dir, h, w)
        mats, source = [hn[c] for c in CAMERAS], "training/geometry.py"
    return np.stack(mats).astype(np.float32), source


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="print normalized homographies; compare with examples/ipm")
    ap.add_argument("--rig", default=os.path.join(os.path.dirname(__file__), "..", "rigs", "cam2bev_1_FRLR"))
    ap.add_argument("--size", default="256x512")
    ap.add_argument("--compare-ipm", action="store_true", help="also run examples/ipm and compare")
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.split("x"))
    hn = normalized_homographies(a.rig, h, w)
    f = hn["front"] * (35.3073 / hn["front"][2, 0])
    print("front scaled to [2][0]=35.3073 (notes: [[0,10.1924,0],[0,0,2.37088],[35.3073,0,-1.7]]):")
    print(np.array2string(f, precision=5, suppress_small=True))
    for c in CAMERAS:
        print(c, json.dumps(np.round(hn[c], 6).tolist()))
    if a.compare_ipm:
        repo = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
        data = ipm_json(repo, a.rig, h, w)
        if data is None:
            print("examples/ipm not available")
        else:
            for c in CAMERAS:
                r = np.array(data["cameras"][c]["bev_to_camera_normalized"])
                # homographies are defined up to scale: compare after normalising the scale
                p = hn[c] / np.linalg.norm(hn[c])
                q = r / np.linalg.norm(r) * np.sign((r * p).sum())
                print(c, "max |diff| after scale normalisation:", float(np.abs(p - q).max()))
