"""A plate narrower than the tank under spacing refinement (docs/validation.md, "A plate narrower than the tank").

dam_break_plate_3d with the tank and the column 0.2 m wide and the plate 0.1 m wide, centred, to 0.6 s, at
each spacing l0 with dt = l0 / 20 (Courant number 0.14 at 2.8 m/s), the plate's mesh 15 x 5. Every length of
the scene (tank 0.8 x 0.2 x 0.6 m, column 0.2 x 0.2 x 0.4 m, plate 0.3 x 0.1 x 0.04 m) is a whole number of
spacings at 0.02, 0.01, 1/150 and 0.005 m (the default list). Prints, from results.h5, the window-mean normal
force (its peak, its impulse over the run, its mean over 0.2-0.45 s) and the tip deflection along x (peak, RMS
and mean over the run), the force balance (largest |F_structure - F_fluid| of a window over the peak), the
change of each quantity from one spacing to the next and, where the last two changes allow it, the order p
and the value f0 of f = f0 + C l0^p through the last three spacings.

    python benchmarks/narrow_plate_spacing.py [--spacings 0.02,0.01,0.006666666666666667,0.005] [--out DIR]
        [--reuse]     # read the results of an earlier run in DIR instead of running

The finest spacing takes about 20 minutes of one core (128000 fluid particles, 2400 steps).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import h5py
import numpy as np
from scipy.optimize import brentq

NARROW = ["tank.interior=[[0.0, 0.0, 0.0], [0.8, 0.2, 0.6]]", "fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.2, 0.2, 0.4]]",
          "structures.0.origin=[0.5, 0.05, 0.0]", "scene.t_end=0.6", "output.frames=false"]
QUANTITIES = ("peak F [N]", "impulse [N s]", "mean F 0.2-0.45 s [N]", "peak tip [mm]", "RMS tip [mm]",
              "mean tip [mm]")


def measure(folder: Path) -> dict:
    with h5py.File(folder / "results.h5") as f:
        g = f["coupling/windows"]
        t = g["t"][()]
        ff = np.stack([g[f"force_fluid_{c}"][()] for c in "xyz"], axis=1)
        fs = np.stack([g[f"force_structure_{c}"][()] for c in "xyz"], axis=1)
        tip = f["structure/plate/tip"][()][:, 0]
        status, n_fluid, wall = f.attrs["status"], int(f.attrs["n_fluid"]), float(f.attrs["wall_time"])
    fx = ff[:, 0]
    dt = np.diff(np.concatenate([[0.0], t]))
    late = (t > 0.2) & (t <= 0.45)
    vals = (fx.max(), np.sum(fx * dt), fx[late].mean(), 1e3 * np.abs(tip).max(), 1e3 * np.sqrt(np.mean(tip ** 2)),
            1e3 * tip.mean())
    return {"status": status, "n_fluid": n_fluid, "wall": wall, "t_end": t[-1],
            "balance": np.abs(fs - ff).max() / np.abs(fx).max(), **dict(zip(QUANTITIES, vals))}


def observed_order(l0, f):
    """p and f0 of f = f0 + C l0^p through the last three spacings (Richardson with unequal ratios), or None
    where the last two changes differ in sign or do not shrink as any 0 < p < 5 would make them."""
    (h1, h2, h3), (f1, f2, f3) = l0[-3:], f[-3:]
    d1, d2 = f2 - f1, f3 - f2
    if d1 * d2 <= 0.0:
        return None

    def excess(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - d1 / d2

    if excess(1e-3) * excess(5.0) > 0.0:
        return None
    p = brentq(excess, 1e-3, 5.0)
    c = d2 / (h3 ** p - h2 ** p)
    return p, f3 - c * h3 ** p


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacings", default="0.02,0.01,0.006666666666666667,0.005")
    ap.add_argument("--out", default="/tmp/narrow_plate")
    ap.add_argument("--reuse", action="store_true")
    a = ap.parse_args(argv)
    spacings = [float(s) for s in a.spacings.split(",")]
    rows = []
    for l0 in spacings:
        folder = Path(a.out) / f"narrow_{l0!r}"
        if not a.reuse:
            from mpsfem.scene import load_scene
            from coupler.runs.coupled import run_coupled

            sc = load_scene("dam_break_plate_3d", NARROW + [f"fluid.spacing={l0!r}", f"fluid.dt={l0 / 20.0!r}"])
            t0 = time.perf_counter()
            run_coupled(sc, folder, quiet=True)
            print(f"l0 = {l0:.6g} m: {time.perf_counter() - t0:.0f} s", flush=True)
        rows.append((l0, measure(folder)))
    print("| l0 [m] | dt [s] | fluid particles | status | " + " | ".join(QUANTITIES) + " | force balance | wall [s] |")
    print("|---" * (len(QUANTITIES) + 6) + "|")
    for l0, m in rows:
        print(f"| {l0:.4g} | {l0 / 20:.3g} | {m['n_fluid']} | {m['status']} | "
              + " | ".join(f"{m[q]:.3f}" for q in QUANTITIES) + f" | {m['balance']:.1e} | {m['wall']:.0f} |")
    h = np.array([l0 for l0, _ in rows])
    for q in QUANTITIES:
        f = np.array([m[q] for _, m in rows])
        steps = " -> ".join(f"{100 * (f[i + 1] - f[i]) / f[i]:+.1f} %" for i in range(len(f) - 1))
        r = observed_order(h, f) if len(f) >= 3 else None
        tail = "" if r is None else (f"; observed order over the last three p = {r[0]:.2f}, extrapolated "
                                     f"{r[1]:.3f}, the finest {100 * (f[-1] - r[1]) / r[1]:+.1f} % from it")
        print(f"{q}: changes {steps}{tail}")


if __name__ == "__main__":
    main()
