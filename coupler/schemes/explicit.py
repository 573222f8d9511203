"""The explicit coupling schemes: one pass of each participant per window (docs/coupling.md).

* :class:`SerialExplicit` (``serial-explicit``, the paper's weak coupling, default): the fluid runs
  its k steps with the structure-surface particles moved by eq. (16) from the last structure
  kinematics and returns the mean of the k interface loads (eq. 15); the structure advances dt_s
  with that load; its new kinematics go to the fluid.
* :class:`ParallelExplicit` (``parallel-explicit``): both advance the same window at once, the fluid
  on the last kinematics (eq. 16), the structure on the load of the previous window (Jacobi); over
  sockets on two machines the two run concurrently.

Both measure the explicit residual (how far the structure's solution lands from where eq. (16)
moved the boundary particles, in thicknesses), stop an added-mass instability
(:class:`~coupler.schemes.safeguards.InstabilityCheck`, :class:`AddedMassInstability`, which names the
cause and suggests implicit coupling), report an oscillation once
(:class:`~coupler.schemes.safeguards.OscillationCheck`) and hand eq. (16) the accelerations
under-relaxed by ``acceleration_relaxation`` beta < 1: beta a_{n+1} + (1 - beta) a*_n.
"""
from __future__ import annotations

import math

import numpy as np

from adapters.base import merge_result

from .safeguards import InstabilityCheck, WindowResult
from .scheme import Scheme
from .settings import AddedMassInstability


class Explicit(Scheme):
    """What the explicit schemes share: the residual, the relaxed accelerations and the checks."""

    def _result(self, fo: dict, so: dict, dt: float) -> WindowResult:
        """The window's result: one iteration, the explicit residual, each side's wall time."""
        res = self.residual(self.c.kin, dt, so)
        return WindowResult(fo, so, 1, res, fo["stats"].get("wall", 0.0), so["stats"].get("wall", 0.0))

    def residual(self, start: dict, dt: float, so: dict) -> float:
        """max |x_structure - x_eq16| / thickness at the window end (eq. 16 applied k times)."""
        from adapters.mapping import extrapolate

        lay = self.c.layout
        n = max(1, int(round(dt / self.c.s.dt_fluid)))
        h = dt / n
        r = 0.0
        for name in lay.names:
            p = start[name]
            for _ in range(n):
                p = extrapolate(p, h)
            dx = np.asarray(so["kinematics"][name]["x"], float) - p["x"]
            r = max(r, float(np.abs(dx).max()) / lay.thickness)
        return r

    def next_kinematics(self, kinematics: dict) -> dict:
        """Kinematics for eq. (16) with the accelerations under-relaxed: a* = beta a_{n+1} + (1 - beta)
        a*_n, likewise alpha; positions and velocities unchanged. beta = coupling.acceleration_relaxation
        (1 = the structure's own acceleration)."""
        b = self.c.s.acceleration_relaxation
        if b >= 1.0:
            return kinematics
        out = {}
        for name, k in kinematics.items():
            prev = self.c.kin.get(name, k)
            k = dict(k)
            for q in ("a", "alpha"):
                k[q] = b * np.asarray(k[q], float) + (1.0 - b) * np.asarray(prev[q], float)
            out[name] = k
        return out

    def check(self, record) -> None:
        """The added-mass instability (stops the run) and the oscillation (reported once)."""
        c = self.c
        r = record.residual
        why = InstabilityCheck.of(c.s).reason(c.residuals, r, record.window)
        if math.isfinite(r):
            c.residuals.append(r)
        if why is not None:
            raise self.added_mass(why)
        c._check_oscillation()

    def added_mass(self, what: str) -> AddedMassInstability:
        """The error that stops the run for the instability ``what``, with the advice."""
        c = self.c
        return AddedMassInstability(
            f"added-mass instability of the {c.s.scheme} coupling at t = {c.time:.6g} s (window "
            f"{c.window - 1}): {what}. The structure is too light for the fluid mass it moves "
            f"(structure/fluid density ratio too small for explicit coupling); use "
            f"[coupling] scheme = \"implicit\" (with accelerator = \"iqn-ils\" or \"aitken\"), "
            f"or a heavier or stiffer structure.", status="unstable")


class SerialExplicit(Explicit):
    """The fluid on the last kinematics, then the structure on the fluid's new load."""

    name = "serial-explicit"

    def window(self, w, t, dt):
        c = self.c
        fo = c._result(c.fluid, w, t, dt, {"kinematics": c.kin})
        so = c._result(c.structure, w, t, dt, {"loads": fo["loads"]})
        return self._result(fo, so, dt)


class ParallelExplicit(Explicit):
    """Both at once: the fluid on the last kinematics, the structure on the last window's load."""

    name = "parallel-explicit"

    def window(self, w, t, dt):
        c = self.c
        c.fluid.start(w, t, dt, {"kinematics": c.kin})
        c.structure.start(w, t, dt, {"loads": c.last_loads})
        fo = merge_result(c.fluid.finish(), c.fluid.output())
        so = merge_result(c.structure.finish(), c.structure.output())
        return self._result(fo, so, dt)
