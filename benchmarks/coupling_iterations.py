"""Implicit coupling iterations a window against the added-mass ratio, on the linear toy fluid.

The toy of tests/coupling/test_coupling_schedule.py: a linear cantilever (1 m, h = 0.05 m, rho_s = 1000
kg/m^3, so m_s = 50 kg/m; E = 1e7 Pa, 10 elements) pushed by 100 Pa and resisted by an added mass
m_a = ratio * m_s per unit length (adapters/toy.py); 30 windows of 0.01 s (k = 5, dt_f = 0.002 s).

    python benchmarks/coupling_iterations.py [--tolerance 1e-6] [--max-iterations 200] [--settings]
                                             [--one-aitken-factor]

prints, for IQN-ILS and Aitken, the mean and largest number of iterations a window and how many
windows missed the tolerance within the iteration limit; ``--settings``: the mean iterations of
IQN-ILS for a few (columns, reused windows, QR filter) choices instead.
"""
from __future__ import annotations

import argparse

import numpy as np

from adapters import create
from coupler.schemes.accelerators import IQNILS, Aitken
from coupler.schemes.coupling import Coupling
from coupler.schemes.handles import LocalHandle
from coupler.schemes.settings import Settings
from mpsfem.scene import resolve  # the schema fills in every default

BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 10, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}
RATIOS = (0.1, 1.0, 5.0, 100.0, 1000.0)
SETTINGS = [(20, 0, 1e-3), (20, 8, 1e-3), (50, 0, 1e-3), (50, 8, 0.0), (50, 8, 1e-3), (50, 8, 1e-2), (50, 16, 1e-3)]


def toy(ratio, accelerator, tolerance, max_iterations, k=5, t_end=0.3):
    s = Settings(k=k, dt_fluid=0.002, t_end=t_end, scheme="implicit", accelerator=accelerator, tolerance=tolerance,
                 max_iterations=max_iterations, on_nonconvergence="warn", newton_fallback=False)
    c = Coupling(s, LocalHandle("fluid", create("fluid", "added_mass")),
                 LocalHandle("structure", create("structure", "beam")))
    m_s = BEAM["density"] * BEAM["thickness"]
    c.initialize({"options": {"added_mass": ratio * m_s, "pressure": 100.0}},
                 {"scene": resolve({"scene": {"name": "toy", "t_end": 1.0},
                                   "structure": {"dt": k * 0.002}, "structures": [BEAM]}), "dt": k * 0.002})
    return c


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tolerance", type=float, default=1e-6)
    ap.add_argument("--max-iterations", type=int, default=200)
    ap.add_argument("--settings", action="store_true")
    ap.add_argument("--one-aitken-factor", action="store_true",
                    help="Aitken with one relaxation factor for all unknowns (the textbook method)")
    a = ap.parse_args(argv)
    if a.settings:
        print(f"IQN-ILS, tolerance {a.tolerance:g}: mean iterations a window "
              f"(windows not converged in {a.max_iterations})")
        print("| columns | reused windows | QR filter | " + " | ".join(f"m_a/m_s = {r:g}" for r in RATIOS) + " |")
        print("|---" * (3 + len(RATIOS)) + "|")
        for cols, reuse, filt in SETTINGS:
            cells = []
            for ratio in RATIOS:
                c = toy(ratio, "iqn-ils", a.tolerance, a.max_iterations)
                c.acc = IQNILS(c.s.relaxation, cols, reuse, filt)
                c.run()
                its = np.array([r.iterations for r in c.records])
                cells.append(f"{its.mean():.2f}" + (f" ({c.nonconverged})" if c.nonconverged else ""))
            print(f"| {cols} | {reuse} | {filt:g} | " + " | ".join(cells) + " |")
        return
    print(f"tolerance {a.tolerance:g}, at most {a.max_iterations} iterations a window, 30 windows")
    accs = ("iqn-ils", "aitken")
    print("| m_a/m_s | " + " | ".join(f"{acc} mean (max), not converged" for acc in accs) + " |")
    print("|---" * (1 + len(accs)) + "|")
    for ratio in RATIOS:
        cells = []
        for acc in accs:
            c = toy(ratio, acc, a.tolerance, a.max_iterations)
            if acc == "aitken" and a.one_aitken_factor:
                c.acc = Aitken(c.s.relaxation)
            c.run()
            its = np.array([r.iterations for r in c.records])
            cells.append(f"{its.mean():.2f} ({its.max()}), {c.nonconverged}")
        print(f"| {ratio:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
