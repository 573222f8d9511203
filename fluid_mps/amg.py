"""Smoothed-aggregation algebraic multigrid and AMG-preconditioned CG, in numba.

The PPE of eq. (8) is a weighted graph Laplacian plus a small diagonal shift
(:mod:`fluid_mps.ppe`), the textbook case for smoothed aggregation (Vanek,
Mandel & Brezina 1996):

* aggregation: the greedy three-pass scheme of Vanek et al. on the matrix
  graph, every off-diagonal connection counted as strong (the graph is the
  particle neighbourhood, so all couplings are of one kind); rows without
  off-diagonal entries (free-surface and dry-wall identity rows) are left out
  of every aggregate, since Gauss-Seidel solves them exactly;
* tentative prolongator T: column a is 1/sqrt(|a|) on the nodes of aggregate a
  (the constant near-null space of the Laplacian);
* smoothed prolongator P = (I - omega D^-1 A) T with omega = 4/3 / rho, rho
  the spectral radius of D^-1 A estimated by 12 Lanczos steps from a fixed
  start vector, so that the set-up is deterministic (no random numbers);
* Galerkin coarse operators A_c = P^T A P, down to at most ``max_coarse``
  unknowns, which are solved with a dense inverse;
* V(1,1) cycle: one forward Gauss-Seidel sweep before the coarse correction
  and one backward sweep after it, so the cycle is a symmetric positive
  definite preconditioner, as conjugate gradients needs.

Everything per node runs in numba; one call of :func:`fluid_mps.amg_cycle._pcg` performs a whole
CG solve with no Python in the loop (this module sets the hierarchy up, amg_cycle.py cycles it).
The solve is sequential: a parallel matrix-vector product gained little beside the sequential Gauss-Seidel sweeps,
and the dozen thread synchronisations per CG iteration stalled the solve
whenever another process held a core (measured: 42 ms against 1.8 ms per
solve on a 2.3k-row system beside a running simulation). A hierarchy keeps its prolongators when
the fine matrix changes (the particles move little in one step): the fine
smoother always uses the current matrix, and :meth:`Hierarchy.refresh`
recomputes the coarse operators from it.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .amg_cycle import _pcg
from .csr import csr_matmat, csr_matvec, csr_to_dense, csr_transpose, diagonal, inverse_diagonal

__all__ = ["Hierarchy", "aggregate", "spectral_radius", "smoothed_prolongator", "tentative_prolongator",
           "csr_matmat", "csr_matvec", "csr_transpose"]


# ------------------------------------------------------------------- set-up
@njit(cache=True, nogil=True)
def aggregate(indptr, indices):
    """Aggregate index of every node (-1: isolated node), and the number of aggregates.

    Pass 1 makes an aggregate of every node whose neighbours are all still
    free, together with them; pass 2 attaches each remaining node to an
    aggregate of pass 1 next to it; pass 3 groups whatever is left with its
    free neighbours.
    """
    n = indptr.size - 1
    agg = np.full(n, -1, dtype=np.int64)
    na = 0
    for i in range(n):
        if agg[i] >= 0:
            continue
        deg = 0
        free = True
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j == i:
                continue
            deg += 1
            if agg[j] >= 0:
                free = False
                break
        if deg == 0 or not free:
            continue
        agg[i] = na
        for k in range(indptr[i], indptr[i + 1]):
            agg[indices[k]] = na
        na += 1
    first = agg.copy()
    for i in range(n):
        if agg[i] >= 0:
            continue
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i and first[j] >= 0:
                agg[i] = first[j]
                break
    for i in range(n):
        if agg[i] >= 0:
            continue
        deg = 0
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] != i:
                deg += 1
        if deg == 0:
            continue
        agg[i] = na
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if agg[j] < 0:
                agg[j] = na
        na += 1
    return agg, na


@njit(cache=True, nogil=True)
def coarse_factor(A):
    """The coarsest level's solver: an (n, n + 1) array holding the LU factors of P A with partial
    pivoting (unit-diagonal L below the diagonal, U on and above it) and, in its last column, the
    row of A each row of P A came from, or (zeros, False) when a pivot is below 1e-14 of the
    largest entry. One fixed order of operations: the same bits for any number of threads, which
    LAPACK's inverse does not give from about 150 unknowns on."""
    n = A.shape[0]
    out = np.zeros((n, n + 1))
    a = A.copy()
    perm = np.arange(n)
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(a[i, j]))
    if n == 0 or scale == 0.0:
        return out, n == 0
    for c in range(n):
        p = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            v = abs(a[r, c])
            if v > big:
                p, big = r, v
        if big <= 1e-14 * scale:
            return out, False
        if p != c:
            row = a[c].copy()
            a[c] = a[p]
            a[p] = row
            perm[c], perm[p] = perm[p], perm[c]
        d = 1.0 / a[c, c]
        ac = a[c]
        for r in range(c + 1, n):
            ar = a[r]  # row views: the inner loop vectorizes (2x faster than a[r, j])
            f = ar[c] * d
            ar[c] = f
            for j in range(c + 1, n):
                ar[j] -= f * ac[j]
    out[:, :n] = a
    for i in range(n):
        out[i, n] = perm[i]
    return out, True


@njit(cache=True, nogil=True)
def _lanczos(indptr, indices, data, steps):
    """Tridiagonal (alpha, beta) of ``steps`` Lanczos steps on S = D^-1/2 A D^-1/2.

    S has the spectrum of D^-1 A. The start vector is a fixed pattern, so the
    estimate is deterministic (no random numbers).
    """
    n = indptr.size - 1
    d = diagonal(indptr, indices, data)
    dh = np.zeros(n)
    for i in range(n):
        if d[i] > 0.0:
            dh[i] = 1.0 / np.sqrt(d[i])
    v = np.empty(n)
    for i in range(n):
        v[i] = (0.6180339887498949 * i) % 1.0 - 0.5  # rough, equidistributed, reproducible
    v /= np.sqrt(np.dot(v, v))
    vold = np.zeros(n)
    w = np.empty(n)
    u = np.empty(n)
    alpha = np.zeros(steps)
    beta = np.zeros(steps)
    b = 0.0
    k_done = 0
    for s in range(steps):
        for i in range(n):
            u[i] = dh[i] * v[i]
        for i in range(n):
            acc = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                acc += data[k] * u[indices[k]]
            w[i] = dh[i] * acc - b * vold[i]
        a = np.dot(w, v)
        for i in range(n):
            w[i] -= a * v[i]
        alpha[s] = a
        k_done = s + 1
        b = np.sqrt(np.dot(w, w))
        beta[s] = b
        if b < 1e-12:
            break
        for i in range(n):
            vold[i] = v[i]
            v[i] = w[i] / b
    return alpha[:k_done], beta[:k_done]


def spectral_radius(indptr, indices, data, steps=12):
    """Largest eigenvalue of D^-1 A (A symmetric with positive diagonal), by Lanczos.

    Never above the true value, and within 2 % of it after 12 steps
    (measured on a 21k-row PPE system: 1.455 after 12 steps, 1.473 after 40,
    pyamg's estimate 1.471; on a 1600-node Poisson matrix 1.961 against 1.995).
    """
    steps = max(1, min(steps, indptr.size - 1))
    alpha, beta = _lanczos(indptr, indices, data, steps)
    T = np.diag(alpha) + np.diag(beta[:-1], 1) + np.diag(beta[:-1], -1)
    return float(np.linalg.eigvalsh(T)[-1])


@njit(cache=True, nogil=True)
def tentative_prolongator(agg, na):
    """CSR arrays of T: row i has 1/sqrt(|a|) in column a = agg[i] (no entry where agg[i] < 0)."""
    n = agg.size
    size = np.zeros(na, dtype=np.int64)
    for i in range(n):
        if agg[i] >= 0:
            size[agg[i]] += 1
    tp = np.zeros(n + 1, dtype=np.int32)
    for i in range(n):
        tp[i + 1] = tp[i] + (1 if agg[i] >= 0 else 0)
    ti = np.empty(tp[n], dtype=np.int32)
    td = np.empty(tp[n])
    for i in range(n):
        if agg[i] >= 0:
            ti[tp[i]] = agg[i]
            td[tp[i]] = 1.0 / np.sqrt(size[agg[i]])
    return tp, ti, td


@njit(cache=True, nogil=True)
def _jacobi_smooth(indptr, indices, data, tp, ti, td, pp, pi, pd, omega):
    """In place on the CSR arrays (pp, pi, pd) of A T: P = T - omega D^-1 (A T).

    Row i of A T holds column agg[i] whenever T has it (a_ii != 0), so T adds in place.
    """
    d = diagonal(indptr, indices, data)
    for i in range(indptr.size - 1):
        scale = -omega / d[i] if d[i] != 0.0 else 0.0
        for q in range(pp[i], pp[i + 1]):
            pd[q] *= scale
        for r in range(tp[i], tp[i + 1]):
            for q in range(pp[i], pp[i + 1]):
                if pi[q] == ti[r]:
                    pd[q] += td[r]
                    break


def smoothed_prolongator(indptr, indices, data, agg, na, omega):
    """CSR arrays of P = (I - omega D^-1 A) T, T the tentative prolongator of ``agg``."""
    tp, ti, td = tentative_prolongator(agg, na)
    pp, pi, pd = csr_matmat(indptr, indices, data, tp, ti, td, na)
    _jacobi_smooth(indptr, indices, data, tp, ti, td, pp, pi, pd, omega)
    return pp, pi, pd


# ---------------------------------------------------------------- hierarchy
class Hierarchy:
    """A smoothed-aggregation hierarchy for CSR matrices of one size.

    ``Hierarchy(indptr, indices, data)`` builds aggregates, prolongators and
    coarse operators; ``refresh`` recomputes the coarse operators of a new
    matrix with the same prolongators; ``solve`` runs AMG-preconditioned CG.
    Levels stop at ``max_coarse`` unknowns (or when coarsening stalls).
    """

    def __init__(self, indptr, indices, data, max_coarse=300, max_levels=12, omega_factor=4.0 / 3.0):
        self.size = indptr.size - 1
        self.P = []  # CSR arrays (pp, pi, pd) of the prolongator from level l + 1 to level l
        self.R = []  # and of its transpose, the restriction
        levels = [(indptr, indices, data)]
        self.sizes = [self.size]
        while self.sizes[-1] > max_coarse and len(self.sizes) < max_levels:
            ap, ai, ad = levels[-1]
            agg, na = aggregate(ap, ai)
            if na == 0 or na >= 0.9 * self.sizes[-1]:
                break  # coarsening stalled
            rho = spectral_radius(ap, ai, ad)
            pp, pi, pd = smoothed_prolongator(ap, ai, ad, agg, na, omega_factor / rho if rho > 0 else 0.0)
            self.P.append((pp, pi, pd))
            self.R.append(csr_transpose(pp, pi, pd, na))
            levels.append(self._galerkin(len(self.P) - 1, ap, ai, ad))
            self.sizes.append(na)
        self._P = _stack(self.P)
        self._R = _stack(self.R)
        self._sizes = np.asarray(self.sizes, np.int64)
        self._voff = np.concatenate([[0], np.cumsum(self._sizes)]).astype(np.int64)
        self._set_levels(levels)

    def _galerkin(self, lev, ap, ai, ad):
        pp, pi, pd = self.P[lev]
        rp, ri, rd = self.R[lev]
        nc = rp.size - 1
        tp, ti, td = csr_matmat(ap, ai, ad, pp, pi, pd, nc)
        return csr_matmat(rp, ri, rd, tp, ti, td, nc)

    def refresh(self, indptr, indices, data):
        """Coarse operators A_{l+1} = R_l A_l P_l of a new fine matrix of the same size."""
        if indptr.size - 1 != self.size:
            raise ValueError("matrix size differs from the hierarchy's")
        levels = [(indptr, indices, data)]
        for lev in range(len(self.P)):
            levels.append(self._galerkin(lev, *levels[-1]))
        self._set_levels(levels)

    def _set_levels(self, levels):
        dense = csr_to_dense(*levels[-1], self.sizes[-1])
        self._coarse, ok = coarse_factor(dense)
        if not ok:  # singular: its pseudo-inverse, marked by -1 in the last column
            self._coarse = np.concatenate([np.linalg.pinv(dense), -np.ones((len(dense), 1))], axis=1)
        self._A = _stack(levels[1:])
        self._dinv = np.zeros(self._voff[-1])
        for lev in range(1, len(levels)):
            inverse_diagonal(*levels[lev], self._dinv, self._voff[lev])
        self.operator_complexity = sum(m[1].size for m in levels) / max(levels[0][1].size, 1)

    @property
    def levels(self) -> int:
        return len(self.sizes)

    def solve(self, indptr, indices, data, b, x, tol, maxiter, fused_fine=False):
        """CG on the (current) fine matrix, in place on x; returns (iterations, relative residual).

        The fine Gauss-Seidel sweeps and CG use this matrix; the coarse levels
        are those of the last build or refresh. ``fused_fine`` (for a fine matrix
        symmetric bit for bit): the fine pre-smoothing sweep also gives its residual,
        one pass over the fine matrix fewer a cycle (:func:`_smooth_from_zero`).
        """
        if indptr.size - 1 != self.size:
            raise ValueError("matrix size differs from the hierarchy's")
        c = self._coarse
        if c.shape[1] == c.shape[0]:  # a hierarchy of a checkpoint from before coarse_factor: an inverse
            self._coarse = c = np.concatenate([c, -np.ones((len(c), 1))], axis=1)
        # unsigned indices spare numba the negative-index check in every gather (about 25 % faster)
        return _pcg(indptr.astype(np.uint32), indices.astype(np.uint32), data, b, x, tol, maxiter,
                    *self._A, *self._P, *self._R, self._dinv, self._coarse, self._sizes, self._voff,
                    fused_fine)


def _stack(mats):
    """Concatenated CSR arrays of several matrices, with row-pointer and entry offsets."""
    ptr_off = np.zeros(len(mats) + 1, np.int64)
    nnz_off = np.zeros(len(mats) + 1, np.int64)
    for k, (p, i, _) in enumerate(mats):
        ptr_off[k + 1] = ptr_off[k] + p.size
        nnz_off[k + 1] = nnz_off[k] + i.size
    if not mats:
        return np.zeros(0, np.uint32), np.zeros(0, np.uint32), np.zeros(0), ptr_off, nnz_off
    return (np.concatenate([m[0] for m in mats]).astype(np.uint32),
            np.concatenate([m[1] for m in mats]).astype(np.uint32),
            np.concatenate([m[2] for m in mats]).astype(np.float64), ptr_off, nnz_off)
