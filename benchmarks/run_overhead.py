"""What `mpsfem run` of a fluid-only scene costs on top of the bare solver loop.

    python benchmarks/run_overhead.py                       # dam_break at its own spacing (0.005 m), to t_end
    python benchmarks/run_overhead.py --t-end 0.2 --repeats 5
    python benchmarks/run_overhead.py --set fluid.spacing=0.01

(a) the bare loop: ``build_solver(scene)`` and ``solver.step(landing_dt(solver.stable_dt(courant),
t_end - t))`` until t_end (the step rule of ``FluidRun``, which ends without a sliver step), nothing
written;
(b) ``run_fluid(scene, out)``, what ``mpsfem run`` calls for a scene without structures: the
same loop plus logging, the progress display (off, as with --quiet), probes every step, particle
frames every ``scene.output_interval`` into results.h5 and results.xdmf (the scene's default output).

Then (c) a and b are stepped alternately in one process (b as ``FluidRun.advance``, the step
``run_fluid`` repeats), each step timed, so that machine noise falls on both alike: the ratio of
the summed times (set-up, output and closing of b included) is the figure to quote.

The runs alternate a, b, a, b, ... (``--repeats`` of each) after one short untimed warm-up run
(numba kernels loaded from the cache), each from the same seed of numpy's generator (which
pyamg's set-up draws from, with ``fluid.ppe_method = "pyamg"``), so a and b take the same steps;
each is timed by wall clock and by this process's CPU time (user + system, all threads). Prints
every run, the medians and the ratios b / a (of the medians, the median of the pair ratios, and
of the fastest runs), and then the cpu time of the extra work of b (probes and frames) timed
alone on the initial state, as a share of the bare loop: on a shared machine the a/b ratio
scatters by several per cent, this share does not. Many short runs (``--t-end 0.05 --repeats
15``) beat a few long ones, since the disturbances come in bursts of seconds.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from coupler.runs.fluid import FluidRun, build_solver, landing_dt, run_fluid  # noqa: E402
from coupler.io.output import ResultsWriter  # noqa: E402
from mpsfem.scene import load_scene, to_toml  # noqa: E402


def bare_loop(sc: dict) -> int:
    solver = build_solver(sc)
    t_end, courant = sc["scene"]["t_end"], sc["fluid"]["courant"]
    fixed = sc["fluid"]["dt"]
    eps = 1e-9 * t_end
    while solver.time < t_end - eps:
        dt = solver.stable_dt(courant) if fixed == "auto" else fixed
        solver.step(landing_dt(dt, t_end - solver.time))
    return solver.steps


def full_run(sc: dict, out: str) -> int:
    res = run_fluid(sc, out, quiet=True)
    if res.status != "completed":
        raise SystemExit(f"run_fluid {res.status}: {res.message}")
    return res.steps


def timed(fn, *args):
    np.random.seed(0)  # pyamg's set-up draws from numpy's generator: the same steps in a and b
    w0, c0 = time.perf_counter(), time.process_time()
    steps = fn(*args)
    return time.perf_counter() - w0, time.process_time() - c0, steps


def extra_work(sc: dict, folder: str, steps: int) -> tuple[float, float]:
    """CPU seconds of what run_fluid adds per run, timed on the initial state: the probes read
    after every step and the particle frames (results.h5 and the rewritten results.xdmf)."""
    solver = build_solver(sc)
    pts = np.array([p["position"] for p in sc["probes"]], float).reshape(-1, sc["scene"]["dim"])
    writer = ResultsWriter(folder, to_toml(sc), sc["scene"]["dim"], [p["name"] for p in sc["probes"]],
                           write_xdmf=sc["output"]["xdmf"])
    n = 200
    c0 = time.process_time()
    for i in range(n):
        if len(pts):
            writer.probe(float(i), solver.probe(pts))
    probe = (time.process_time() - c0) / n
    n_frames = int(sc["scene"]["t_end"] / sc["scene"]["output_interval"] + 1.5) if sc["output"]["frames"] else 0
    c0 = time.process_time()
    for i in range(n_frames):
        writer.frame(float(i), solver.pos, solver.vel, solver.pressure, solver.kind)
    frames = time.process_time() - c0
    writer.close("completed")
    return probe * steps, frames


def interleaved(sc: dict, folder: str):
    """Wall seconds of (a) the bare loop and (b) FluidRun, stepped alternately in one process.

    Each step of a is followed by the same step of b, so a burst of machine noise lands on both
    nearly alike; what differs is b's work outside the solver step (probes, frames, progress).
    Returns (a, b, b_setup_and_finish, a_setup, steps).
    """
    np.random.seed(0)
    t0 = time.perf_counter()
    a = build_solver(sc)
    a_setup = time.perf_counter() - t0
    np.random.seed(0)
    t0 = time.perf_counter()
    b = FluidRun(sc, folder, quiet=True)
    b_fixed = time.perf_counter() - t0
    t_end, courant, fixed = sc["scene"]["t_end"], sc["fluid"]["courant"], sc["fluid"]["dt"]
    eps = 1e-9 * t_end
    ta = tb = 0.0
    while a.time < t_end - eps:
        t0 = time.perf_counter()
        dt = a.stable_dt(courant) if fixed == "auto" else fixed
        a.step(landing_dt(dt, t_end - a.time))
        t1 = time.perf_counter()
        b.advance()
        t2 = time.perf_counter()
        ta += t1 - t0
        tb += t2 - t1
    t0 = time.perf_counter()
    b.finish()
    b_fixed += time.perf_counter() - t0
    if b.solver.steps != a.steps or not np.array_equal(a.pos, b.solver.pos):
        raise SystemExit("a and b took different steps")
    return ta, tb, b_fixed, a_setup, a.steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="dam_break")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--t-end", type=float, help="override scene.t_end")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each kind (default 3)")
    args = ap.parse_args(argv)
    overrides = list(args.overrides) + ([f"scene.t_end={args.t_end!r}"] if args.t_end else [])
    sc = load_scene(args.scene, overrides)
    if sc.get("structures"):
        raise SystemExit("run_overhead measures fluid-only scenes")
    fl = sc["fluid"]
    print(f"scene {sc['scene']['name']}: spacing {fl['spacing']} m, dt {fl['dt']!r} (courant {fl['courant']}), "
          f"t_end {sc['scene']['t_end']} s, frames every {sc['scene']['output_interval']} s "
          f"(frames {sc['output']['frames']}, xdmf {sc['output']['xdmf']}), probes {len(sc['probes'])}; "
          f"python {sys.version.split()[0]}, load average {os.getloadavg()[0]:.1f}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        warm = load_scene(args.scene, overrides + ["scene.t_end=0.005"])
        bare_loop(warm)
        full_run(warm, os.path.join(tmp, "warm"))
        rows = {"a": [], "b": []}
        for i in range(args.repeats):
            for kind in ("a", "b"):
                if kind == "a":
                    w, c, n = timed(bare_loop, sc)
                else:
                    w, c, n = timed(full_run, sc, os.path.join(tmp, f"run_{i}"))
                rows[kind].append((w, c))
                label = "bare loop" if kind == "a" else "run_fluid"
                print(f"  {i + 1}{kind} {label:9s}: wall {w:8.2f} s, cpu {c:8.2f} s, {n} steps, "
                      f"load average {os.getloadavg()[0]:.1f}", flush=True)
    med = {k: (statistics.median(r[0] for r in v), statistics.median(r[1] for r in v)) for k, v in rows.items()}
    print(f"median (a) bare loop: wall {med['a'][0]:.2f} s, cpu {med['a'][1]:.2f} s")
    print(f"median (b) run_fluid: wall {med['b'][0]:.2f} s, cpu {med['b'][1]:.2f} s")
    print(f"ratio b/a: wall {med['b'][0] / med['a'][0]:.4f}, cpu {med['b'][1] / med['a'][1]:.4f}")
    pairs = [rb[0] / ra[0] for ra, rb in zip(rows["a"], rows["b"])]
    print("wall ratio of each pair: " + ", ".join(f"{p:.4f}" for p in pairs))
    print(f"median of the pair ratios (wall): {statistics.median(pairs):.4f}")
    fastest = {k: min(r[0] for r in v) for k, v in rows.items()}
    print(f"fastest (b) / fastest (a), wall: {fastest['b'] / fastest['a']:.4f} "
          "(noise on a shared machine only ever adds time, so the fastest runs are the least disturbed)")
    with tempfile.TemporaryDirectory() as tmp:
        probes, frames = extra_work(sc, tmp, n)
        ratios = []
        for i in range(args.repeats):
            ta, tb, b_fixed, a_setup, steps = interleaved(sc, os.path.join(tmp, f"inter_{i}"))
            ratios.append((tb + b_fixed) / (ta + a_setup))
            print(f"  interleaved {i + 1}: {steps} steps, bare {ta:.2f} s (+ set-up {a_setup:.2f} s), "
                  f"FluidRun {tb:.2f} s (+ set-up and close {b_fixed:.2f} s): ratio {ratios[-1]:.4f}", flush=True)
        print(f"interleaved, median ratio b/a (set-up included): {statistics.median(ratios):.4f}")
    print(f"extra work of run_fluid timed alone: probes {probes:.2f} s ({n} steps), frames {frames:.2f} s; "
          f"{100 * (probes + frames) / med['a'][1]:.2f} % of the bare loop's median cpu")


if __name__ == "__main__":
    main()
