"""Relative residuals and iteration counts the PPE solves of a real run reach.

    python benchmarks/ppe_residuals.py SCENE [--set key=value ...]

runs the scene (coupled or fluid-only, one process, no frames) with every PPESolver.solve
recorded and prints the number of solves, the largest relative residual, how many ended above
1e-8 and 1e-6, and the largest iteration count: what fluid.ppe_residual_limit has to allow.
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

import fluid_mps.ppe as ppe
from coupler.runs.coupled import run_coupled
from coupler.runs.fluid import run_fluid
from mpsfem.scene import load_scene


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    seen = []
    solve = ppe.PPESolver.solve

    def recorded(self, *args, **kw):
        x, it, res = solve(self, *args, **kw)
        seen.append((res, it))
        return x, it, res

    ppe.PPESolver.solve = recorded
    sc = load_scene(a.scene, a.set + ["output.frames=false"])
    with tempfile.TemporaryDirectory() as out:
        res = (run_coupled if sc.get("structures") else run_fluid)(sc, out, quiet=True)
    r = np.array([s[0] for s in seen])
    its = np.array([s[1] for s in seen])
    print(f"{a.scene} {' '.join(a.set)}: {res.status}, {len(r)} solves, largest residual {r.max():.3g}, "
          f"{int((r > 1e-8).sum())} above 1e-8, {int((r > 1e-6).sum())} above 1e-6, at most {its.max()} iterations")


if __name__ == "__main__":
    main()
