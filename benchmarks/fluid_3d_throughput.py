"""Throughput and memory of the 3D MPS fluid at the numerics layer (fluid_mps only), by phase.

    python benchmarks/fluid_3d_throughput.py                         # 50k and 100k fluid particles
    python benchmarks/fluid_3d_throughput.py --sizes 10000 --steps 20

A 3D dam break with the 2D built-in scene's proportions: a water column a x w x 2a (a = 0.2 m,
width w = a by default) in an open-top tank 6a x w x 3a, laid out with fluid_mps.geometry as the
scene set-up does (solid_layers(2.1) wall + dummy layers, dummy parents) and stepped directly with
MPSSolver at the spacing that gives about the asked number of fluid particles, on one thread
(fluid.threads = 1 and NUMBA_NUM_THREADS = 1). After ``--warmup`` steps (numba loading, AMG set-up)
``--steps`` steps of the dam break's dt (Courant 0.2) are timed: the median ms a step of each phase
(MPSSolver.step's timings), the mean PPE iterations, fluid particle-steps per second (from the median
total; "(CPU)" from the CPU time a step, which a machine shared with other jobs inflates less) and,
with ``--t-start``, after that much simulated time. ``--clock cpu`` times the phases in CPU time of the
process (fluid_mps.solver.clock = time.process_time), which other jobs on the machine inflate less than
the wall time of the default ``--clock wall``. Each size runs in its own process,
so that its resident memory, less the process's memory before the particles were built (every kernel
loaded on a small tank first), gives the memory per particle (of all particles, solids included): at
its peak (ru_maxrss: set-up and AMG build included) and held after the timed steps (/proc/self/statm).

Measured (one thread, a 2-core machine shared with a coupled run; CPU ms a step, median of 20 steps,
three runs each; the phases in CPU ms with ``--clock cpu``):

    fluid    all      CPU ms   fluid p-steps/s (CPU)  neighbours  explicit  assembly  PPE solve  correction  B/part.
    48,778   177,403  106-110  4.4-4.6e5              17          20        7         43-45      11          607
    94,608   298,131  205-208  4.6e5                  33-34       37-38     13        84-86      21          657-669
    194,672  514,196  488-489  4.0e5                  92-94       80        45-46     192-195    41          721

(bytes a particle, all particles, at the peak).

A particle-step at 200k costs 1.15x one at 50k (the neighbour search's share grows from 16 to 19 %).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

os.environ["NUMBA_NUM_THREADS"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fluid_mps import PHASES, MPSParameters, MPSSolver, geometry  # noqa: E402
from fluid_mps import solver as fluid_solver  # noqa: E402

from _timing import time_steps  # noqa: E402  (benchmarks/_timing.py)


def dam_break_3d(n_fluid, a=0.2, width=0.2, ppe="amg"):
    """MPSSolver of the 3D dam break with about ``n_fluid`` fluid particles."""
    l0 = (2.0 * a * a * width / n_fluid) ** (1.0 / 3.0)
    layers = geometry.solid_layers(2.1)
    tlo, thi = geometry.lattice_interior((np.zeros(3), np.array([6 * a, width, 3 * a])), l0)  # walls on one lattice
    boxes = geometry.tank_boxes((tlo, thi), True, layers * l0)
    space_hi = thi.copy()
    space_hi[-1] = np.inf
    spos, skind = geometry.build_solids(boxes, l0, layers, tlo, space_hi)
    fpos = geometry.build_fluid([(tlo, np.array([a, width, 2 * a]))], l0, boxes)
    pos, vel, kind = geometry.assemble(fpos, spos, skind)
    dlo, dhi = tlo - layers * l0, thi + layers * l0
    dhi[-1] = thi[-1] + 0.5 * (thi[-1] - tlo[-1])  # as the scene checks derive the open tank's domain
    params = MPSParameters(spacing=l0, dim=3, gravity=(0.0, 0.0, -9.81), ppe_method=ppe, threads=1)
    return MPSSolver(pos, vel, kind, params, (dlo, dhi), geometry.dummy_parents(pos, kind))


def _rss_bytes():
    """Peak resident memory of this process so far."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux


def _rss_now():
    """Resident memory of this process now (Linux /proc; the peak where there is none)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return _rss_bytes()


def measure(n_fluid, steps, warmup, t_start, width, ppe, clock="wall"):
    if clock == "cpu":
        fluid_solver.clock = time.process_time
    small = dam_break_3d(300, width=width, ppe=ppe)  # load every kernel first: its memory is not per particle
    for _ in range(3):
        small.step(small.stable_dt(0.2))
    del small
    base, base_now = _rss_bytes(), _rss_now()
    solver = dam_break_3d(n_fluid, width=width, ppe=ppe)
    dt = solver.stable_dt(0.2)
    while solver.time < t_start:
        solver.step(dt)
    for _ in range(warmup):
        solver.step(dt)
    cpu = time.process_time()
    per, total, iters = time_steps(solver, dt, steps)
    cpu = (time.process_time() - cpu) / steps  # CPU seconds a step: wall time less waiting on a busy machine
    med = statistics.median(total)
    peak, now = _rss_bytes(), _rss_now()
    n_all = len(solver.pos)
    return {
        "n_fluid": solver.n_fluid, "n_all": n_all, "n_ppe": solver.m, "spacing": solver.p.spacing,
        "neighbour_width": solver._width, "ms": {k: 1e3 * statistics.median(v) for k, v in per.items()},
        "ms_total": 1e3 * med, "ms_mean": 1e3 * statistics.mean(total), "ms_cpu": 1e3 * cpu,
        "iters": statistics.mean(iters), "pps_fluid": solver.n_fluid / med, "pps_all": n_all / med,
        "pps_fluid_cpu": solver.n_fluid / cpu, "rss_base": base, "rss_peak": peak,
        "bytes_per_particle": (peak - base) / n_all, "bytes_held": (now - base_now) / n_all,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="50000,100000")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--t-start", type=float, default=0.0, help="simulated time to run before timing")
    ap.add_argument("--width", type=float, default=0.2, help="tank and column width w [m]")
    ap.add_argument("--ppe", default="amg")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="the clock of the phase times")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # a child process: one size, JSON out
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.one, args.steps, args.warmup, args.t_start, args.width, args.ppe, args.clock)))
        return 0
    cols = (["n_fluid", "n_all", "l0 [mm]"] + [f"{k} ({args.clock})" for k in PHASES]
            + ["total ms", "CPU ms", "PPE it", "fluid p-steps/s", "(CPU)", "all p-steps/s", "peak RSS MB",
               "B/particle peak", "B/particle held"])
    print(" | ".join(cols))
    print(" | ".join("---" for _ in cols))
    for n in (int(s) for s in args.sizes.split(",")):
        cmd = [sys.executable, os.path.abspath(__file__), "--one", str(n), "--steps", str(args.steps),
               "--warmup", str(args.warmup), "--t-start", str(args.t_start), "--width", str(args.width),
               "--ppe", args.ppe, "--clock", args.clock]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
        cells = [str(r["n_fluid"]), str(r["n_all"]), f"{1e3 * r['spacing']:.2f}"]
        cells += [f"{r['ms'][k]:.1f}" for k in PHASES]
        cells += [f"{r['ms_total']:.1f}", f"{r['ms_cpu']:.1f}", f"{r['iters']:.1f}", f"{r['pps_fluid']:.3g}",
                  f"{r['pps_fluid_cpu']:.3g}", f"{r['pps_all']:.3g}",
                  f"{r['rss_peak'] / 2**20:.0f}", f"{r['bytes_per_particle']:.0f}", f"{r['bytes_held']:.0f}"]
        print(" | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
