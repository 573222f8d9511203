"""Assembly into banded storage and banded linear algebra.

The beam's global matrices are banded: node ``i`` owns dofs ``3i, 3i+1, 3i+2`` and an
element couples two consecutive nodes, so ``|i - j| <= 5``: lower and upper bandwidth
``KL = KU = 5``.  Matrices are stored in the *compact* band layout of LAPACK / scipy's
``solve_banded``::

    A[i, j] = band[KU + i - j, j],        band.shape == (KL + KU + 1, ndof)

Dirichlet conditions (the clamped root) are imposed by replacing the constrained rows and
columns by those of the identity (and zeroing the residual there).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from ._jit import njit

KL = 5
KU = 5
NBAND = KL + KU + 1

__all__ = ["KL", "KU", "NBAND", "new_band", "assemble_elements", "band_matvec",
           "band_to_dense", "apply_dirichlet", "BandLU", "band_solve"]


def new_band(ndof: int) -> np.ndarray:
    return np.zeros((NBAND, ndof))


@njit
def assemble_elements(Ke, band, ku):
    """Add element matrices ``Ke`` (ne, 6, 6), element ``e`` on dofs ``3e .. 3e+5``."""
    ne = Ke.shape[0]
    for e in range(ne):
        i0 = 3 * e
        for a in range(6):
            for b in range(6):
                band[ku + a - b, i0 + b] += Ke[e, a, b]


@njit
def band_matvec(band, x, kl, ku):
    """``y = A x`` for ``A`` in compact band storage."""
    n = x.shape[0]
    y = np.zeros(n)
    for j in range(n):
        xj = x[j]
        i_lo = max(0, j - ku)
        i_hi = min(n, j + kl + 1)
        for i in range(i_lo, i_hi):
            y[i] += band[ku + i - j, j] * xj
    return y


def band_to_dense(band: np.ndarray, kl: int = KL, ku: int = KU) -> np.ndarray:
    n = band.shape[1]
    A = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            A[i, j] = band[ku + i - j, j]
    return A


@njit
def apply_dirichlet(band, dofs, kl, ku):
    """Replace rows and columns ``dofs`` of the band matrix by those of the identity."""
    n = band.shape[1]
    for d in dofs:
        for j in range(max(0, d - ku), min(n, d + kl + 1)):   # row d
            band[ku + d - j, j] = 0.0
        for i in range(max(0, d - ku), min(n, d + kl + 1)):   # column d
            band[ku + i - d, d] = 0.0
        band[ku, d] = 1.0


def _lapack_layout(band: np.ndarray, kl: int) -> np.ndarray:
    ab = np.zeros((band.shape[0] + kl, band.shape[1]), order="F")
    ab[kl:] = band
    return ab


def band_solve(band: np.ndarray, b: np.ndarray, kl: int = KL, ku: int = KU) -> np.ndarray:
    """Solve ``A x = b`` (LAPACK ``dgbsv``, partial pivoting).  Raises on singular A."""
    ab = _lapack_layout(band, kl)
    _, _, x, info = lapack.dgbsv(kl, ku, ab, b.reshape(-1, 1), overwrite_ab=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"banded solve failed (dgbsv info = {info})")
    return x[:, 0]


class BandLU:
    """LU factorisation of a band matrix (``dgbtrf``), reusable for many right-hand sides."""

    def __init__(self, band: np.ndarray, kl: int = KL, ku: int = KU):
        self.kl, self.ku = kl, ku
        ab = _lapack_layout(band, kl)
        self.lu, self.piv, info = lapack.dgbtrf(ab, kl, ku, overwrite_ab=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"banded LU failed (dgbtrf info = {info})")

    def solve(self, b: np.ndarray) -> np.ndarray:
        x, info = lapack.dgbtrs(self.lu, self.kl, self.ku, b.reshape(-1, 1), self.piv)
        if info != 0:
            raise np.linalg.LinAlgError(f"banded LU solve failed (dgbtrs info = {info})")
        return x[:, 0]
