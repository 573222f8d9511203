"""The MPS weight function and the reference values of the initial lattice.

Kernel of MLParticle-SJTU (Zhang & Wan), free of the singularity at r = 0 of
Koshizuka's original ``re/r - 1``::

    W(r) = re / (0.85 r + 0.15 re) - 1     for 0 <= r < re,   0 otherwise.

The reference quantities n0 (eq. 7), lambda (eq. 6) and |F|0 (eq. 10) are
computed once, on a perfect square (2D) or cubic (3D) lattice of the spacing
l0, exactly as the paper prescribes ("from the initial lattice").
"""
from __future__ import annotations

from dataclasses import dataclass
import itertools
import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def weight(r, re):
    """W(r) of the MLParticle-SJTU kernel (zero at and beyond re)."""
    if r >= re:
        return 0.0
    return re / (0.85 * r + 0.15 * re) - 1.0


# The pair helpers below take ``dim`` from the caller (its ``pos.shape[1]``, read once): reading
# pos.shape inside the inlined helper made the collision kernel 30 % slower (numba 0.68).
@njit(cache=True, nogil=True, inline="always")
def pair_r2(pos, i, j, dim):
    """|r_ij|^2 with r_ij = r_j - r_i, summed over the ``dim`` coordinates in order.

    The distance of every pair loop of :mod:`fluid_mps.operators` and :mod:`fluid_mps.ppe`;
    inlined (numba IR), so a kernel that calls it compiles to the loop it replaces.
    """
    r2 = 0.0
    for d in range(dim):
        dx = pos[j, d] - pos[i, d]
        r2 += dx * dx
    return r2


@njit(cache=True, nogil=True, inline="always")
def pair_weight(pos, i, j, dim, re):
    """(|r_ij|^2, W(|r_ij|)) of the pair i, j (r_ij = r_j - r_i; W is finite at r = 0)."""
    r2 = pair_r2(pos, i, j, dim)
    return r2, weight(np.sqrt(r2), re)


@njit(cache=True, nogil=True, inline="always")
def pair_weight_along(a, pos, i, j, dim, re):
    """(W(|r_ij|), a . r_ij) of the pair i, j for a vector ``a`` of ``dim`` components (the
    hydrostatic terms rho g.r_ij), in one pass over the coordinates (two passes cost 2-5 %)."""
    r2 = 0.0
    s = 0.0
    for d in range(dim):
        dx = pos[j, d] - pos[i, d]
        r2 += dx * dx
        s += a[d] * dx
    return weight(np.sqrt(r2), re), s


def weight_np(r, re):
    """Vectorised numpy twin of :func:`weight`, for set-up and tests."""
    r = np.asarray(r, dtype=float)
    return np.where(r < re, re / (0.85 * r + 0.15 * re) - 1.0, 0.0)


@dataclass(frozen=True)
class LatticeReference:
    """Reference values of the initial lattice.

    n0 : number density of a full-neighbourhood particle (eq. 7)
    lam : lambda of the Laplacian model (eq. 6), in m^2
    f0 : |F| of a particle on a flat free surface (eq. 9 and 10)
    neighbours : number of neighbours of a full-neighbourhood particle
    """

    n0: float
    lam: float
    f0: float
    neighbours: int


def lattice_reference(spacing: float, re: float, dim: int) -> LatticeReference:
    """Evaluate n0, lambda and |F|0 on the ideal lattice of spacing ``spacing``.

    |F|0 is taken from a particle of the top layer of a half-space filled
    with the lattice (all lattice points with last coordinate <= 0).
    """
    if spacing <= 0 or re <= 0:
        raise ValueError("spacing and re must be positive")
    m = int(math.ceil(re / spacing)) + 1
    rng = range(-m, m + 1)
    offsets = np.array([o for o in itertools.product(rng, repeat=dim) if any(o)], dtype=float) * spacing
    r = np.linalg.norm(offsets, axis=1)
    w = weight_np(r, re)
    inside = w > 0
    n0 = float(w.sum())
    lam = float((w * r * r).sum() / w.sum())
    # flat free surface: keep neighbours with last coordinate <= 0
    half = offsets[:, -1] <= 1e-12 * spacing
    # F = D/n0 * sum (r_i - r_j)/|r_ij| W  with r_i = 0, r_j = offset
    fvec = (dim / n0) * ((-offsets[half] / np.maximum(r[half], 1e-300)[:, None]) * w[half][:, None]).sum(axis=0)
    return LatticeReference(n0=n0, lam=lam, f0=float(np.linalg.norm(fvec)), neighbours=int(inside.sum()))
