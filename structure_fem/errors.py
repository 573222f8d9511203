"""Exceptions raised by :mod:`structure_fem`.

Two kinds of failure are reported, never a silent NaN:

* :class:`StructureInputError` -- an input (geometry, material, mesh, load, time step)
  is invalid.  It names the offending key, so that a scene file or a coupler can point
  the user at the setting to change.
* :class:`NewtonDivergence` -- the Newton-Raphson iteration of a time step or a load
  step did not converge (or produced non-finite numbers).  It names the step and the
  time (or load factor) at which it happened.
"""
from __future__ import annotations

__all__ = ["StructureError", "StructureInputError", "NewtonDivergence"]


class StructureError(Exception):
    """Base class of all errors of the structure solver."""


class StructureInputError(StructureError, ValueError):
    """An invalid input.

    Parameters
    ----------
    key : str
        Name of the offending input (e.g. ``"E"``, ``"thickness"``, ``"direction"``).
    reason : str
        What is wrong with it.
    """

    def __init__(self, key: str, reason: str):
        self.key = str(key)
        self.reason = str(reason)
        super().__init__(f"structure input '{self.key}': {self.reason}")


class NewtonDivergence(StructureError, RuntimeError):
    """Newton-Raphson did not converge.

    Attributes
    ----------
    step : int
        Index of the time step (dynamics, counted from 1 since the solver was created)
        or of the load step (statics, counted from 1).
    time : float
        Time at the end of the failed step (dynamics) or load factor (statics).
    iterations : int
        Iterations done before giving up.
    residual : float
        Last residual norm (may be ``inf`` or ``nan`` when the iteration blew up).
    """

    def __init__(self, step: int, time: float, iterations: int, residual: float,
                 what: str = "time step", detail: str = ""):
        self.step = int(step)
        self.time = float(time)
        self.iterations = int(iterations)
        self.residual = float(residual)
        label = "t" if what == "time step" else "load factor"
        msg = (f"Newton-Raphson did not converge in {what} {self.step} "
               f"({label} = {self.time:.6g}) after {self.iterations} iterations; "
               f"last residual norm {self.residual:.3e}")
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)
