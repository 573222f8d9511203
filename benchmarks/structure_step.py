"""Time per structure step: the seed plate (L = 3 m, h = 0.15 m, E = 1e9 Pa, rho = 2700,
alpha2 = 0.025), 60 elements, dt = 0.002 s, under a follower face pressure ramped to
40 kPa in 0.5 s (the tip line turns by about 25 degrees), linear and co-rotational.

    python benchmarks/structure_step.py [n_steps]

Prints the median wall time per ``BeamSolver.advance`` call and the Newton iterations.
"""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

import structure_fem as sf  # noqa: E402


def run(geometry, n_steps, scheme="newmark", **kw):
    beam = sf.Beam(root=(0.0, 0.0), direction=(0.0, 1.0), length=3.0, thickness=0.15,
                   density=2700.0, E=1e9, n_elements=60, rayleigh=(0.0, 0.025),
                   geometry=geometry)
    solver = sf.BeamSolver(beam, scheme=scheme, **kw)
    nn = beam.n_nodes
    p = np.linspace(1.2, 0.8, nn) * 40e3          # a non-uniform pressure on the left face
    times, iters = [], []
    for k in range(n_steps):
        ramp = min(1.0, (k + 1) * 0.002 / 0.5)
        load = sf.FacePressure(p_left=ramp * p)
        t0 = time.perf_counter()
        info = solver.advance(0.002, load)
        times.append(time.perf_counter() - t0)
        iters.append(info.iterations)
    R, theta = solver.root_to_tip()
    return np.median(times), np.mean(iters), max(iters), R, theta


def main():
    n_steps = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    run("corotational", 5)            # compile / warm up
    print(f"seed plate, 60 elements, dt = 0.002 s, {n_steps} steps, follower pressure")
    print(f"{'geometry':<14s} {'scheme':<18s} {'median ms/step':>15s} {'mean it':>8s} "
          f"{'max it':>7s} {'R [m]':>8s} {'theta [deg]':>12s}")
    for geometry, scheme, kw in (("linear", "newmark", {}),
                                 ("corotational", "newmark", {}),
                                 ("corotational", "generalized-alpha", {"rho_inf": 0.9})):
        med, mit, xit, R, th = run(geometry, n_steps, scheme, **kw)
        print(f"{geometry:<14s} {scheme:<18s} {1e3 * med:15.3f} {mit:8.2f} {xit:7d} "
              f"{R:8.4f} {th:12.2f}")


if __name__ == "__main__":
    main()
