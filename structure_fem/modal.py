"""Natural frequencies and mode shapes: ``K phi = omega^2 M phi`` on the free dofs.

``natural_frequencies`` linearises about a displacement ``u`` (default: undeformed, so the
tangent is ``K0``).  The analytic reference for a clamped-free Euler-Bernoulli beam is
``f_n = (beta_n L)^2 / (2 pi L^2) sqrt(EI / (rho A))`` with ``beta_n L`` = 1.875104,
4.694091, 7.854757, ... (roots of ``cos x cosh x = -1``; e.g. Blevins 1979, table 8-1).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.optimize

from . import assembly as asm
from .beam import Beam

__all__ = ["natural_frequencies", "cantilever_beta_L", "cantilever_frequencies",
           "damping_ratio"]


def cantilever_beta_L(n: int) -> np.ndarray:
    """First ``n`` roots of ``1 + cos x cosh x = 0``."""
    out = []
    for k in range(1, n + 1):
        x0 = (k - 0.5) * math.pi
        out.append(scipy.optimize.brentq(lambda x: math.cos(x) * math.cosh(x) + 1.0,
                                         x0 - 1.0, x0 + 1.0, xtol=1e-14))
    return np.array(out)


def cantilever_frequencies(beam: Beam, n: int = 3) -> np.ndarray:
    """Analytic bending frequencies [Hz] of the clamped-free Euler-Bernoulli beam."""
    bl = cantilever_beta_L(n)
    L = beam.length
    return bl**2 / (2 * math.pi * L**2) * math.sqrt(beam.EI / beam.mass_per_length)


def natural_frequencies(beam: Beam, n_modes: int = 3, u=None, kind: str = "all"):
    """Lowest ``n_modes`` natural frequencies [Hz] and mode shapes (ndof, n_modes).

    ``kind="bending"`` keeps only modes whose kinetic energy is mostly transverse to the
    undeformed axis (drops axial modes).  Mode shapes are mass-normalised.
    """
    free = np.setdiff1d(np.arange(beam.ndof), beam.fixed_dofs)
    uu = np.zeros(beam.ndof) if u is None else np.asarray(u, dtype=float)
    _, Kb = beam.internal_force_tangent(uu, "tangent")
    K = asm.band_to_dense(Kb)[np.ix_(free, free)]
    M = asm.band_to_dense(beam.M_band)[np.ix_(free, free)]
    w2, V = scipy.linalg.eigh(0.5 * (K + K.T), M)
    phi = np.zeros((beam.ndof, len(w2)))
    phi[free] = V
    if kind == "bending":
        d = beam.direction
        keep = []
        for j in range(phi.shape[1]):
            t = phi[:, j].reshape(-1, 3)[:, :2]
            along = t @ d
            across = t @ np.array([-d[1], d[0]])
            if np.sum(across**2) > np.sum(along**2):
                keep.append(j)
            if len(keep) == n_modes:
                break
        idx = np.array(keep, dtype=int)
    else:
        idx = np.arange(min(n_modes, len(w2)))
    omega = np.sqrt(np.maximum(w2[idx], 0.0))
    return omega / (2 * math.pi), phi[:, idx]


def damping_ratio(beam: Beam, omega: float) -> float:
    """Rayleigh damping ratio ``zeta = alpha1/(2 omega) + alpha2 omega/2`` (exact for the
    linear beam, whose modes diagonalise ``C = alpha1 M + alpha2 K0``)."""
    a1, a2 = beam.rayleigh
    return a1 / (2 * omega) + a2 * omega / 2
