"""The compiled kernels release the GIL (issue 23, item 5).

A peer process answers the coupler's heartbeats from a background thread (coupler/wire/endpoint.py)
while its main thread runs the solver. A numba kernel compiled without ``nogil=True`` holds the GIL
for its whole call, and a long call (a PCG solve, an AMG set-up on a large case, a busy machine)
silences the heartbeats until the coupler declares the peer lost.
"""
import importlib
import pkgutil
import threading
import time

import numpy as np
import pytest

from numba.core.registry import CPUDispatcher


def _dispatchers(package):
    pkg = importlib.import_module(package)
    for info in pkgutil.iter_modules(pkg.__path__):
        mod = importlib.import_module(f"{package}.{info.name}")
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                yield f"{mod.__name__}.{name}", obj


@pytest.mark.parametrize("package", ["fluid_mps", "structure_fem"])
def test_every_kernel_is_compiled_without_the_gil(package):
    found = dict(_dispatchers(package))
    if package == "fluid_mps":
        assert len(found) > 40  # the search found the kernels
    holding = sorted(name for name, d in found.items() if not d.targetoptions.get("nogil"))
    assert holding == []


def test_another_thread_runs_while_a_solve_does():
    """A Python thread ticking every 2 ms keeps ticking during one long PCG call (with the GIL held
    it could not tick at all until the call returned)."""
    from fluid_mps.ppe import _NO_FACTOR, _pcg

    m = 1_000_000  # the 1D Laplacian: CG needs ~m iterations, so maxiter bounds the call's length
    indptr = np.arange(0, 3 * m + 1, 3, dtype=np.int32)
    indices = np.clip(np.repeat(np.arange(m, dtype=np.int32), 3) + np.tile(np.array([-1, 0, 1], np.int32), m),
                      0, m - 1).astype(np.int32)
    data = np.tile(np.array([-1.0, 2.0, -1.0]), m)
    b = np.random.default_rng(0).standard_normal(m)
    dinv = np.full(m, 0.5)
    _pcg(indptr, indices, data, b, np.zeros(m), 1e-30, 2, dinv, *_NO_FACTOR)  # compiled before the clock
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.002)

    th = threading.Thread(target=tick, daemon=True)
    th.start()
    time.sleep(0.05)
    t0 = time.perf_counter()
    _pcg(indptr, indices, data, b, np.zeros(m), 1e-30, 150, dinv, *_NO_FACTOR)
    t1 = time.perf_counter()
    stop.set()
    th.join()
    inside = [t for t in ticks if t0 < t < t1]
    assert t1 - t0 > 0.1, "the solve was too short to tell"
    assert len(inside) >= 10, f"{len(inside)} ticks during a {t1 - t0:.2f} s solve"
