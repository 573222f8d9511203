"""Layout sensitivity of the seed case (docs/seed_benchmark.md, "Layout study").

The paper's tank layout (its Fig. 2) is not in the text; the built-in elastic_window scene is a
reconstruction. This script maps how the landmarks of the paper's narrative depend on the
reconstruction's free parameters: the water column's width and height and the window's foot
height (the wall below the window ends there; the window keeps its top at y = 4 m, so its length
is 4 - foot). Every run is the built-in scene at a coarse spacing, coupled in this process, to
``--t-end`` (the landmarks lie before 1.6 s):

    python benchmarks/seed_layout.py                         # 12 layouts at 0.075 m, to 1.6 s
    python benchmarks/seed_layout.py --layout 3.0,7.0,0.5    # one layout (width, height, foot)
    python benchmarks/seed_layout.py --out studies/layout --json

Printed per layout: the time the front reaches the dividing wall (first output frame with a fluid
particle within one spacing of its left face, x = 5.0 m), the smallest chord angle theta and its
time, and the largest tip displacement and its time. The paper: front at the wall near 0.5 s,
largest deformation and smallest theta (54.8 deg) at 1.0 s.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import tempfile
import time

import h5py
import numpy as np

# (column width, column height, foot height) [m]; the built-in layout is (3.0, 6.0, 1.0)
LAYOUTS = [
    (3.0, 6.0, 1.0),
    (2.5, 6.0, 1.0), (3.5, 6.0, 1.0), (4.0, 6.0, 1.0),
    (3.0, 5.0, 1.0), (3.0, 7.0, 1.0),
    (3.0, 6.0, 0.5), (3.0, 6.0, 1.5),
    (4.0, 7.0, 1.0), (4.0, 7.0, 0.5),
    (3.0, 7.0, 0.5), (3.5, 7.0, 0.5),
]


def overrides(width, height, foot, spacing, t_end):
    return [f"fluid.spacing={spacing}", f"scene.t_end={t_end}", f"fluid.regions.0.box=[[0.0,0.0],[{width},{height}]]",
            f"walls.0.box=[[5.0,0.0],[5.15,{foot}]]", f"structures.0.root=[5.075,{foot}]",
            f"structures.0.length={4.0 - foot}", "coupling.checkpoint_interval=0.0"]


def landmarks(path, spacing):
    with h5py.File(path, "r") as f:
        t_front = float("nan")
        for name in sorted(f["fluid/frames"]):
            g = f["fluid/frames"][name]
            pos, kind = g["position"][()], g["kind"][()]
            if np.any((kind == 0) & (pos[:, 0] > 5.0 - spacing)):
                t_front = float(g.attrs["time"])
                break
        s = f["structure/window"]
        t, tip, theta = s["time"][()], s["tip"][()], s["theta"][()]
        status = f.attrs["status"]
    mag = np.hypot(tip[:, 0], tip[:, 1])
    i, j = int(np.argmin(theta)), int(np.argmax(mag))
    return {"status": str(status), "t_front": t_front, "min_theta": float(theta[i]), "t_min_theta": float(t[i]),
            "peak_tip": float(mag[j]), "t_peak_tip": float(t[j]), "t_reached": float(t[-1])}


def main(argv=None):
    from coupler.runs.coupled import run_coupled
    from mpsfem.scene import load_scene

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.075)
    ap.add_argument("--t-end", type=float, default=1.6)
    ap.add_argument("--out", default=None, help="folder for the runs (default: a temporary one)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--layout", action="append", default=None, metavar="W,H,FOOT",
                    help="run only this layout (repeatable; default: the built-in list)")
    a = ap.parse_args(argv)
    layouts = [tuple(float(v) for v in x.split(",")) for x in a.layout] if a.layout else LAYOUTS
    root = Path(a.out or tempfile.mkdtemp(prefix="mpsfem-seed-layout-"))
    rows = []
    if not a.json:
        print("| column width [m] | column height [m] | foot [m] | front at wall [s] | smallest theta [deg] (t [s]) "
              "| largest tip [m] (t [s]) | status | wall [s] |")
        print("|---|---|---|---|---|---|---|---|")
    for k, (w, h, foot) in enumerate(layouts):
        out = root / f"run_{k:02d}"
        t0 = time.perf_counter()
        sc = load_scene("elastic_window", overrides(w, h, foot, a.spacing, a.t_end))
        run_coupled(sc, out, quiet=True)
        r = dict(landmarks(out / "results.h5", a.spacing), width=w, height=h, foot=foot,
                 wall=time.perf_counter() - t0)
        rows.append(r)
        if not a.json:
            print(f"| {w:.1f} | {h:.1f} | {foot:.1f} | {r['t_front']:.2f} "
                  f"| {r['min_theta']:.1f} ({r['t_min_theta']:.2f}) "
                  f"| {r['peak_tip']:.3f} ({r['t_peak_tip']:.2f}) | {r['status']} | {r['wall']:.0f} |", flush=True)
    if a.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
