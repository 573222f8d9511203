"""Shared by the benchmark scripts: time solver steps by phase."""
from __future__ import annotations

import time

from fluid_mps import PHASES


def time_steps(solver, dt: float, steps: int):
    """Take ``steps`` steps of ``dt``; return (seconds by phase: lists, total seconds: list, PPE iterations: list)."""
    per = {k: [] for k in PHASES}
    total, iters = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        st = solver.step(dt)
        total.append(time.perf_counter() - t0)
        iters.append(st.ppe_iterations)
        for k in PHASES:
            per[k].append(st.timings.get(k, 0.0))
    return per, total, iters
