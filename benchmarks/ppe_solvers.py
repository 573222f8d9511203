"""The PPE solvers side by side on the same captured systems of the dam break.

    python benchmarks/ppe_solvers.py                          # 20k fluid particles, 25 systems
    python benchmarks/ppe_solvers.py --fluid 5000 --systems 40 --methods amg,pyamg

The dam break at about ``--fluid`` fluid particles is run to ``--t-start`` (the column is
collapsing); the next ``--systems`` PPE systems (matrix, right-hand side, warm start) are
captured, with a note of which came right after a reordering of the particles. Each method
then solves the same sequence as the solver does in a run (hierarchy reuse, the rebuilds of the
safeguard, and a fresh hierarchy after each reordering), ``--repeats`` times; the script prints per method the mean and
largest iteration count, the median time of the whole sequence per system, the set-up time
per system (hierarchy builds), and the worst relative residual |b - A x| / |b|.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


from coupler.runs.fluid import build_solver  # noqa: E402
from mpsfem.scene import load_scene  # noqa: E402
from fluid_mps import ppe  # noqa: E402


def capture(n_fluid: int, t_start: float, count: int):
    a = 0.2
    l0 = a * math.sqrt(2.0 / n_fluid)
    solver = build_solver(load_scene("dam_break", [f"fluid.spacing={l0!r}"]))
    dt = solver.stable_dt(0.2)
    systems = []
    original = solver.ppe.solve

    def grab(indptr, indices, data, b, x0):
        if solver.time >= t_start and len(systems) < count:
            # renumbered: the solver reordered its particles (and dropped its hierarchy) before this system
            renumbered = solver.ppe._ml is None
            systems.append((indptr.copy(), indices.copy(), data.copy(), b.copy(),
                            None if x0 is None else x0.copy(), renumbered))
        return original(indptr, indices, data, b, x0)

    solver.ppe.solve = grab
    while len(systems) < count:
        solver.step(dt)
    return solver, systems


def run_sequence(method, systems, tol):
    s = ppe.PPESolver(method, tol=tol)
    iters, worst = [], 0.0
    t0 = time.perf_counter()
    for indptr, indices, data, b, x0, renumbered in systems:
        if renumbered:  # as in the run: a hierarchy of the old numbering is no preconditioner
            s.invalidate()
        x, it, res = s.solve(indptr, indices, data, b, x0)
        iters.append(it)
        worst = max(worst, res)
    return time.perf_counter() - t0, s.setup_time, iters, worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fluid", type=int, default=20000)
    ap.add_argument("--systems", type=int, default=25)
    ap.add_argument("--t-start", type=float, default=0.03)
    ap.add_argument("--methods", default="amg,pyamg,ic0")
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    solver, systems = capture(args.fluid, args.t_start, args.systems)
    m = systems[0][3].size
    nnz = systems[0][1].size
    renumbered = sum(1 for sy in systems if sy[5])
    print(f"dam break, {solver.n_fluid} fluid particles, {len(systems)} PPE systems from t = {args.t_start} s "
          f"({m} unknowns, {nnz} non-zeros, {renumbered} after a reordering), tolerance {args.tol:g}; "
          f"load average {os.getloadavg()[0]:.1f}")
    methods = args.methods.split(",")
    for meth in methods:  # compile / warm up
        run_sequence(meth, systems[:2], args.tol)
    rows = {meth: [] for meth in methods}
    for _ in range(args.repeats):  # alternate the methods, so that machine noise falls on all alike
        for meth in methods:
            rows[meth].append(run_sequence(meth, systems, args.tol))
    print("method | iterations mean / max | ms per solve (median of repeats) | set-up ms per solve | worst residual")
    print("--- | --- | --- | --- | ---")
    base = None
    for meth in methods:
        total = statistics.median(r[0] for r in rows[meth]) / len(systems)
        setup = statistics.median(r[1] for r in rows[meth]) / len(systems)
        it = rows[meth][0][2]
        base = base or total
        print(f"{meth} | {statistics.mean(it):.1f} / {max(it)} | {1e3 * total:.2f} ({total / base:.2f}x) | "
              f"{1e3 * setup:.2f} | {max(r[3] for r in rows[meth]):.1e}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
