"""Where the fluid step of the seed scene (elastic_window) spends its time, by phase.

    python benchmarks/seed_profile.py                      # 0.05 m, timed from t = 0.1 s
    python benchmarks/seed_profile.py --spacing 0.075 --t-start 0.2 --steps 100

The fluid solver of the scene (structure particles held in place, as between two structure
steps) is run to --t-start, then --steps steps of the scene's dt are timed; prints the median ms
per step of each phase and the mean PPE iterations.
"""
from __future__ import annotations

import argparse
import os
import statistics

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from coupler.runs.fluid import build_solver  # noqa: E402
from mpsfem.scene import load_scene  # noqa: E402
from fluid_mps import PHASES  # noqa: E402

from _timing import time_steps  # noqa: E402  (benchmarks/_timing.py)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--t-start", type=float, default=0.1)
    ap.add_argument("--steps", type=int, default=50)
    a = ap.parse_args(argv)
    sc = load_scene("elastic_window", [f"fluid.spacing={a.spacing!r}"])
    solver = build_solver(sc)
    dt = float(sc["fluid"]["dt"])
    while solver.time < a.t_start:
        solver.step(dt)
    per, total, iters = time_steps(solver, dt, a.steps)
    print(f"elastic_window, spacing {a.spacing} m, {solver.n_fluid} fluid / {len(solver.pos)} particles, "
          f"t = {a.t_start}-{solver.time:.4f} s")
    print(" | ".join(list(PHASES) + ["total [ms]", "PPE iterations"]))
    print(" | ".join(f"{1e3 * statistics.median(per[k]):.1f}" for k in PHASES)
          + f" | {1e3 * statistics.median(total):.1f} | {statistics.mean(iters):.1f}")


if __name__ == "__main__":
    main()
