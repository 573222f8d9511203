"""Throughput of the MPS fluid solver on the dam break, by phase.

    python benchmarks/fluid_throughput.py                    # 5k, 20k, 80k fluid particles
    python benchmarks/fluid_throughput.py --sizes 20000 --ppe amg,ic0,jacobi --steps 60
    python benchmarks/fluid_throughput.py --warm-start both
    python benchmarks/fluid_throughput.py --sizes 20000 --threads 1,2

For each size the built-in dam_break scene (column a x 2a, a = 0.2 m) is run at
the spacing that gives about that many fluid particles. After ``--warmup``
steps (numba compilation, AMG set-up), ``--steps`` steps are timed; the script
prints the median ms per step of each phase, the mean PPE iterations, and
particle-steps per second (all particles and fluid only, from the median total).
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from coupler.runs.fluid import build_solver  # noqa: E402
from mpsfem.scene import load_scene  # noqa: E402
from fluid_mps import PHASES  # noqa: E402

from _timing import time_steps  # noqa: E402  (benchmarks/_timing.py)


def measure(n_fluid, ppe, warm_start, steps, warmup, t_start, threads=1):
    a = 0.2
    l0 = a * math.sqrt(2.0 / n_fluid)
    sc = load_scene("dam_break", [f"fluid.spacing={l0!r}", f"fluid.ppe_method=\"{ppe}\"",
                                  f"fluid.warm_start={'true' if warm_start else 'false'}", f"fluid.threads={threads}"])
    solver = build_solver(sc)
    dt = solver.stable_dt(sc["fluid"]["courant"])
    while solver.time < t_start:
        solver.step(dt)
    for _ in range(warmup):
        solver.step(dt)
    per, total, iters = time_steps(solver, dt, steps)
    med = statistics.median(total)
    return {
        "n_fluid": solver.n_fluid, "n_all": len(solver.pos), "spacing": l0, "ppe": ppe, "warm": warm_start,
        "ms": {k: 1e3 * statistics.median(v) for k, v in per.items()}, "ms_total": 1e3 * med,
        "iters": statistics.mean(iters), "pps_all": len(solver.pos) / med, "pps_fluid": solver.n_fluid / med,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="5000,20000,80000")
    ap.add_argument("--ppe", default="amg")
    ap.add_argument("--warm-start", default="on", choices=("on", "off", "both"))
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--t-start", type=float, default=0.0, help="simulated time to run before timing")
    ap.add_argument("--threads", default="1",
                    help="comma-separated thread counts of the particle kernels (fluid.threads)")
    args = ap.parse_args(argv)
    warms = {"on": [True], "off": [False], "both": [True, False]}[args.warm_start]
    cols = (["n_fluid", "n_all", "threads", "ppe", "warm"] + list(PHASES)
            + ["total", "PPE it", "p-steps/s all", "p-steps/s fluid"])
    print(" | ".join(cols))
    print(" | ".join("---" for _ in cols))
    for n in (int(s) for s in args.sizes.split(",")):
        for ppe, warm, threads in ((p, w, int(t)) for p in args.ppe.split(",") for w in warms
                                   for t in args.threads.split(",")):
            r = measure(n, ppe, warm, args.steps, args.warmup, args.t_start, threads)
            cells = [str(r["n_fluid"]), str(r["n_all"]), str(threads), ppe, "on" if warm else "off"]
            cells += [f"{r['ms'][k]:.2f}" for k in PHASES]
            cells += [f"{r['ms_total']:.1f}", f"{r['iters']:.1f}", f"{r['pps_all']:.3g}", f"{r['pps_fluid']:.3g}"]
            print(" | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
