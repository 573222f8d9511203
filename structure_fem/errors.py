"""Exceptions raised by :mod:`structure_fem`.

Two kinds of failure are reported, never a silent NaN:

* :class:`StructureInputError` -- an input (geometry, material, mesh, load, time step)
  is invalid.  It names the offending key, so that a scene file or a coupler can point
  the user at the setting to change.
* :class:`NewtonDivergence` -- the Newton-Raphson iteration of a time step or a load
  step did not converge (or produced non-finite numbers).  It names the step and the
  time (or load factor) at which it happened.

The input checks shared by the models and loads (:func:`finite_number`, :func:`finite_positive`,
:func:`vector2`, :func:`unit_vector2`, :func:`finite_vector2`) raise the first kind.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["StructureError", "StructureInputError", "NewtonDivergence", "finite_number", "finite_positive",
           "vector2", "unit_vector2", "finite_vector2"]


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


# --------------------------------------------------------------------------- input checks
def finite_number(key, value) -> float:
    """``float(value)``; :class:`StructureInputError` naming ``key`` when it is no number or not finite."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise StructureInputError(key, f"must be a number, got {value!r}") from None
    if not math.isfinite(f):
        raise StructureInputError(key, f"must be finite, got {f}")
    return f


def finite_positive(key, value) -> float:
    """As :func:`finite_number`, and > 0."""
    v = finite_number(key, value)
    if v <= 0.0:
        raise StructureInputError(key, f"must be positive, got {v}")
    return v


def vector2(key, value) -> np.ndarray:
    """A finite 2-vector (float array of shape (2,)), each fault named in its own message."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise StructureInputError(key, f"must be a 2-vector, got {value!r}") from None
    if a.shape != (2,):
        raise StructureInputError(key, f"must be a 2-vector, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StructureInputError(key, f"must be finite, got {a.tolist()}")
    return a


def unit_vector2(key, value) -> np.ndarray:
    """:func:`vector2` normalised to length 1 (a direction; the zero vector is refused)."""
    d = vector2(key, value)
    nd = float(np.hypot(*d))
    if nd == 0.0:
        raise StructureInputError(key, "must not be the zero vector")
    return d / nd


def finite_vector2(key, value) -> np.ndarray:
    """The vector of a load: a finite 2-vector, one message for every fault."""
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise StructureInputError(key, f"must be a finite 2-vector, got {value!r}")
    return a
