"""Dam-break surge front against spacing: error against Martin & Moyce and observed order.

    python benchmarks/dam_break_convergence.py                      # l0 = 0.01, 0.005, 0.0025 m
    python benchmarks/dam_break_convergence.py --spacings 0.02,0.01,0.005,0.0025 --scene dam_break

Runs the built-in dam-break scene at each spacing (everything else at its
defaults), then prints a Markdown table: fluid particles, steps, wall time,
worst relative front-position error and front-speed error against Martin &
Moyce (a = 2.25 in set) over T in [1.5, 3.5], and the front Z at T = 2 and 3.
With three or more spacings in ratio 2 it prints the observed order of the
self-convergence of Z(T) (mean over T = 1.5 .. 3.5) from the three finest:
p = log2(|Z_h1 - Z_h2| / |Z_h2 - Z_h3|).
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mpsfem.analysis import front_history, martin_moyce  # noqa: E402
from coupler.runs.fluid import run_fluid  # noqa: E402
from mpsfem.scene import load_scene  # noqa: E402

T_GRID = np.linspace(1.5, 3.5, 21)


def run(scene, spacing, out_root):
    sc = load_scene(scene, [f"fluid.spacing={spacing!r}"])
    out = Path(out_root) / f"{scene}_{spacing:g}"
    t0 = time.perf_counter()
    res = run_fluid(sc, out, quiet=True)
    wall = time.perf_counter() - t0
    a = sc["fluid"]["regions"][0]["box"][1][0] - sc["tank"]["interior"][0][0]
    g = abs(sc["fluid"]["gravity"][-1])
    t, z = front_history(out / "results.h5")
    import h5py

    with h5py.File(out / "results.h5", "r") as f:
        n_fluid = int(f.attrs["n_fluid"])
    return {"spacing": spacing, "a": a, "T": t * math.sqrt(2 * g / a), "Z": z / a, "steps": res.steps,
            "wall": wall, "n_fluid": n_fluid, "status": res.status}


def errors(r, label="a=2.25in"):
    tr, zr = martin_moyce()[label]
    sel = (tr >= 1.5) & (tr <= 3.5)
    zs = np.interp(tr[sel], r["T"], r["Z"])
    pos = float(np.max(np.abs(zs - zr[sel]) / zr[sel]))
    s_ref = np.polyfit(tr[sel], zr[sel], 1)[0]
    s_sim = np.polyfit(tr[sel], zs, 1)[0]
    return pos, abs(s_sim - s_ref) / s_ref, s_sim, s_ref


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="dam_break")
    ap.add_argument("--spacings", default="0.01,0.005,0.0025")
    ap.add_argument("--out", default=None, help="folder for the runs (default: a temporary folder)")
    args = ap.parse_args(argv)
    out_root = args.out or tempfile.mkdtemp(prefix="mpsfem-convergence-")
    spacings = sorted((float(s) for s in args.spacings.split(",")), reverse=True)
    runs = []
    for h in spacings:
        r = run(args.scene, h, out_root)
        runs.append(r)
        print(f"# l0 = {h:g} m: {r['n_fluid']} fluid particles, {r['steps']} steps, {r['wall']:.1f} s, {r['status']}",
              file=sys.stderr, flush=True)
    print(f"scene {args.scene}, Martin & Moyce (1952) a = 2.25 in set, T in [1.5, 3.5]\n")
    print("| l0 [m] | a/l0 | fluid particles | steps | wall [s] | worst position error | speed dZ/dT (ref) "
          "| speed error | Z(T=2) | Z(T=3) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        pos, spd, s_sim, s_ref = errors(r)
        z2, z3 = np.interp([2.0, 3.0], r["T"], r["Z"])
        print(f"| {r['spacing']:g} | {r['a'] / r['spacing']:.0f} | {r['n_fluid']} | {r['steps']} | {r['wall']:.1f} | "
              f"{100 * pos:.1f} % | {s_sim:.3f} ({s_ref:.3f}) | {100 * spd:.1f} % | {z2:.3f} | {z3:.3f} |")
    if len(runs) >= 3:
        z = [np.interp(T_GRID, r["T"], r["Z"]) for r in runs[-3:]]
        d1 = float(np.mean(np.abs(z[0] - z[1])))
        d2 = float(np.mean(np.abs(z[1] - z[2])))
        p = math.log(d1 / d2) / math.log(spacings[-3] / spacings[-2]) if d2 > 0 else float("inf")
        print(f"\nself-convergence of Z(T), T in [1.5, 3.5]: mean |Z_h1 - Z_h2| = {d1:.4f}, "
              f"mean |Z_h2 - Z_h3| = {d2:.4f}, observed order p = {p:.2f}")
    if len(runs) >= 2:
        zf = np.interp(T_GRID, runs[-1]["T"], runs[-1]["Z"])
        diffs = ", ".join(f"{float(np.mean(np.abs(np.interp(T_GRID, r['T'], r['Z']) - zf))):.3f} at {r['spacing']:g} m"
                          for r in runs[:-1])
        print(f"against the finest run ({runs[-1]['spacing']:g} m): mean |Z - Z_finest| over T in [1.5, 3.5] = {diffs}")
    print(f"\nruns in {out_root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
