"""Explicit-coupling limit cycle on a plate wet on one side, and the acceleration relaxation.

The dam_break_plate plate (h = 0.04 m, rho_s = 2500 kg/m^3, E = 1e7 Pa) with still water 0.2 m
deep on its left only. Runs serial-explicit with coupling.acceleration_relaxation = 1, 0.7, 0.5,
0.3 and implicit IQN-ILS (on_nonconvergence = "warn"), and prints for each the median
window-to-window change of the window load after 0.2 s, the mean load (rho g H^2 / 2 = 196.2 N/m
on the wet face), the largest tip difference from the implicit run, and the oscillation report.

    python benchmarks/one_sided_plate.py [--t-end 0.8] [--out /tmp/one_sided]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np

from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene

ONE_SIDED = ["fluid.regions.0.box=[[0.0, 0.0], [0.48, 0.2]]", "output.frames=false", "coupling.checkpoint_interval=0"]
CASES = [("serial-explicit", []), ("beta = 0.7", ["coupling.acceleration_relaxation=0.7"]),
         ("beta = 0.5", ["coupling.acceleration_relaxation=0.5"]),
         ("beta = 0.3", ["coupling.acceleration_relaxation=0.3"]),
         ("implicit", ['coupling.scheme="implicit"', 'coupling.on_nonconvergence="warn"'])]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=0.8)
    ap.add_argument("--out", default="/tmp/one_sided")
    a = ap.parse_args(argv)
    res = {}
    for name, extra in CASES:
        folder = Path(a.out) / name.replace(" ", "").replace("=", "")
        sc = load_scene("dam_break_plate", ONE_SIDED + [f"scene.t_end={a.t_end}"] + extra)
        r = run_coupled(sc, folder, quiet=True)
        with h5py.File(folder / "results.h5") as f:
            tip = f["structure/plate/tip"][()][:, 0]
            res[name] = (r.status, tip - tip[0], f["coupling/windows/load"][()], str(f.attrs["oscillation"]),
                         int(f.attrs["nonconverged_windows"]), f["coupling/windows/iterations"][()].mean())
    ref = res["implicit"][1]
    n = len(ref)
    print(f"to {a.t_end:g} s; implicit: largest deflection {np.abs(ref).max():.4g} m")
    print("| scheme | status | median swing after 0.2 s [N/m] | mean load [N/m] "
          "| largest tip difference from implicit [m] | it/window | not converged | oscillation |")
    print("|---|---|---|---|---|---|---|---|")
    for name, (st, tip, L, osc, nc, it) in res.items():
        k = len(L) // int(round(a.t_end / 0.2)) if a.t_end > 0.2 else 0
        m = min(n, len(tip))
        print(f"| {name} | {st} | {np.median(np.abs(np.diff(L[k:]))):.3g} | {np.abs(L[k:]).mean():.4g} | "
              f"{np.abs(tip[:m] - ref[:m]).max():.2g} | {it:.2f} | {nc} | {'yes' if osc else ''} |")


if __name__ == "__main__":
    main()
