"""The pressure Poisson equation (eq. 8): assembly straight into CSR, and solvers.

Discretised with the Laplacian model (eq. 5), the mixed-source PPE of Tanaka &
Masunaga (2010) reads, for every particle i that is neither a dummy nor on the
free surface,

    2D/(n0 lambda) sum_j W_ij (P_j - P_i) - alpha rho/dt^2 P_i
        = (1 - gamma) rho/dt <div u*>_i - gamma rho/dt^2 (<n*>_i - n0)/n0,

where the optional diagonal term with compressibility ``alpha`` [1/Pa] is the
quasi-compressibility of Ikeda et al. (2001) (alpha = 0 turns it off).
Multiplying by -n0 lambda/(2D) gives a symmetric positive definite system

    sum_j W_ij (P_i - P_j) + c P_i = -n0 lambda/(2D) * rhs_i,

with c = alpha rho n0 lambda / (2D dt^2). Surface particles (P = 0), dry wall
particles and particles with no neighbour in the system are kept as identity
rows, so the system always has one row per non-dummy particle: its size and
numbering only change when particles are added, removed or reordered, which
lets the AMG hierarchy of an earlier step serve as the preconditioner.
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import ClassVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from .amg import Hierarchy
from .csr import csr_matvec
from .kernel import pair_weight, pair_weight_along
from .operators import FLUID


@njit(cache=True, nogil=True, parallel=True)
def _row_active(kind, surface, dry, nbr, count, m):
    """Rows solved in the PPE: non-surface, non-dry particles with a fluid neighbour (or fluid)."""
    act = np.zeros(m, dtype=np.bool_)
    for i in prange(m):
        if surface[i] or dry[i]:
            continue
        if kind[i] == FLUID:
            act[i] = True
            continue
        for c in range(count[i]):
            j = nbr[i, c]
            if kind[j] == FLUID:
                act[i] = True
                break
    return act


@njit(cache=True, nogil=True, parallel=True)
def assemble_csr(pos, nbr, count, re, m, active, diag_shift, dry):
    """CSR arrays of sum_j W_ij (P_i - P_j) + c P_i over the first m particles.

    Particles 0..m-1 are the non-dummy ones; inactive rows become identity
    rows and inactive columns are dropped (their P is known to be 0), which
    keeps the matrix symmetric. Dry structure particles (``dry``) are left out of
    their neighbours' sums as dummies are (no P = 0 condition through a plate).
    """
    dim = pos.shape[1]
    length = np.empty(m, dtype=np.int32)
    for i in prange(m):
        k = 1
        if active[i]:
            for c in range(count[i]):
                j = nbr[i, c]
                if j < m and active[j]:
                    k += 1
        length[i] = k
    indptr = np.zeros(m + 1, dtype=np.int32)
    for i in range(m):
        indptr[i + 1] = indptr[i] + length[i]
    nnz = indptr[m]
    indices = np.empty(nnz, dtype=np.int32)
    data = np.empty(nnz)
    for i in prange(m):
        s = indptr[i]
        indices[s] = i
        if not active[i]:
            data[s] = 1.0
            continue
        diag = diag_shift
        k = s + 1
        for c in range(count[i]):
            j = nbr[i, c]
            if j >= m or dry[j]:
                continue
            w = pair_weight(pos, i, j, dim, re)[1]
            diag += w
            if active[j]:
                indices[k] = j
                data[k] = -w
                k += 1
        data[s] = diag
    return indptr, indices, data


@njit(cache=True, nogil=True, parallel=True)
def mixed_source(div, nd, active, n0, rho, dt, gamma, scale):
    """Right-hand side: -scale * [(1-gamma) rho/dt div - gamma rho/dt^2 (n - n0)/n0]  (eq. 8)."""
    m = active.size
    b = np.zeros(m)
    for i in prange(m):
        if active[i]:
            b[i] = -scale * ((1.0 - gamma) * rho / dt * div[i] - gamma * rho / (dt * dt) * (nd[i] - n0) / n0)
    return b


@njit(cache=True, nogil=True)
def _ic0(indptr, indices, data):
    """Incomplete Cholesky IC(0) of a CSR matrix with sorted column indices.

    Returns the lower factor L (same pattern as the lower triangle of A) in
    CSR form; a non-positive pivot is replaced by the original diagonal.
    """
    m = indptr.size - 1
    # lower triangle pattern
    lp = np.zeros(m + 1, dtype=np.int32)
    for i in range(m):
        c = 0
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] <= i:
                c += 1
        lp[i + 1] = lp[i] + c
    li = np.empty(lp[m], dtype=np.int32)
    lv = np.empty(lp[m])
    for i in range(m):
        q = lp[i]
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] <= i:
                li[q] = indices[k]
                lv[q] = data[k]
                q += 1
    # row-wise IC(0): L_ij = (A_ij - sum_k L_ik L_jk) / L_jj ; L_ii = sqrt(A_ii - sum L_ik^2)
    pos = np.full(m, -1, dtype=np.int64)
    for i in range(m):
        for q in range(lp[i], lp[i + 1]):
            pos[li[q]] = q
        for q in range(lp[i], lp[i + 1] - 1):
            j = li[q]
            s = lv[q]
            # dot of row i and row j over k < j
            for t in range(lp[j], lp[j + 1] - 1):
                k = li[t]
                pk = pos[k]
                if pk >= 0 and pk < q:
                    s -= lv[pk] * lv[t]
            lv[q] = s / lv[lp[j + 1] - 1]
        d = lv[lp[i + 1] - 1]
        for q in range(lp[i], lp[i + 1] - 1):
            d -= lv[q] * lv[q]
        if d <= 0.0:
            d = lv[lp[i + 1] - 1]
        lv[lp[i + 1] - 1] = np.sqrt(d)
        for q in range(lp[i], lp[i + 1]):
            pos[li[q]] = -1
    return lp, li, lv


@njit(cache=True, nogil=True)
def _diagonal_inverse(indptr, data):
    """1 / a_ii of every row of the PPE matrix (:func:`assemble_csr` stores the diagonal first in each row)."""
    m = indptr.size - 1
    dinv = np.empty(m)
    for i in range(m):
        dinv[i] = 1.0 / data[indptr[i]]
    return dinv


@njit(cache=True, nogil=True)
def _precondition(r, z, y, dinv, lp, li, lv):
    """z = M^-1 r: IC(0), z = (L L^T)^-1 r, when the factor (lp, li, lv) of :func:`_ic0` has rows
    (y is work space); else Jacobi, z = D^-1 r with ``dinv`` = 1 / a_ii."""
    m = r.size
    if lp.size == 0:
        for i in range(m):
            z[i] = r[i] * dinv[i]
        return
    for i in range(m):  # L y = r
        s = r[i]
        for q in range(lp[i], lp[i + 1] - 1):
            s -= lv[q] * y[li[q]]
        y[i] = s / lv[lp[i + 1] - 1]
    for i in range(m):
        z[i] = y[i]
    for i in range(m - 1, -1, -1):  # L^T z = y
        z[i] /= lv[lp[i + 1] - 1]
        zi = z[i]
        for q in range(lp[i], lp[i + 1] - 1):
            z[li[q]] -= lv[q] * zi


@njit(cache=True, nogil=True)
def _pcg(indptr, indices, data, b, x, tol, maxiter, dinv, lp, li, lv):
    """Preconditioned conjugate gradients on A x = b, in place on x, in numba.

    The preconditioner is that of :func:`_precondition`: IC(0) with the factor (lp, li, lv),
    or Jacobi with ``dinv`` when the factor is empty. Stops when |r| <= tol |b|; returns
    (iterations, relative residual). (The AMG method has its own CG, :func:`fluid_mps.amg_cycle._pcg`,
    with a sequential dot product and the V-cycle's stacked level arrays.)
    """
    m = b.size
    r = np.empty(m)
    csr_matvec(indptr, indices, data, x, r)
    for i in range(m):
        r[i] = b[i] - r[i]
    bnorm = np.sqrt(np.dot(b, b))
    if bnorm == 0.0:
        x[:] = 0.0
        return 0, 0.0
    z = np.empty(m)
    y = np.empty(m)
    _precondition(r, z, y, dinv, lp, li, lv)
    p = z.copy()
    rz = np.dot(r, z)
    q = np.empty(m)
    it = 0
    res = np.sqrt(np.dot(r, r)) / bnorm
    while it < maxiter and res > tol:
        csr_matvec(indptr, indices, data, p, q)
        alpha = rz / np.dot(p, q)
        x += alpha * p
        r -= alpha * q
        res = np.sqrt(np.dot(r, r)) / bnorm
        _precondition(r, z, y, dinv, lp, li, lv)
        rz_new = np.dot(r, z)
        p = z + (rz_new / rz) * p
        rz = rz_new
        it += 1
    return it, res


_NO_FACTOR = (np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))  # (lp, li, lv) of Jacobi


@dataclass(eq=False)
class PPESolver:
    """Solves the PPE system, keeping what can be reused between steps.

    method:
      ``"amg"``    CG preconditioned by the smoothed-aggregation AMG of
                   :mod:`fluid_mps.amg` (numba; the whole solve is one
                   compiled call). The hierarchy is rebuilt every
                   ``rebuild_interval`` steps, when the system size changes,
                   or when the iteration count has grown past
                   ``rebuild_growth`` times the count right after the last
                   rebuild; in between its coarse levels precondition the new
                   matrix while the fine smoother uses the new matrix itself.
      ``"pyamg"``  the same scheme with pyamg's hierarchy and scipy's CG
                   (optional; kept for comparison, docs/performance.md).
      ``"ic0"``    CG preconditioned by IC(0), factorised every step (numba).
      ``"jacobi"`` CG with the diagonal preconditioner (numba).
      ``"direct"`` sparse LU (scipy; small systems and tests only).
    ``warm_start`` starts CG from the previous pressure.
    """

    METHODS: ClassVar[tuple] = ("amg", "pyamg", "ic0", "jacobi", "direct")

    method: str = "amg"
    tol: float = 1e-8
    maxiter: int = 2000
    warm_start: bool = True
    rebuild_interval: int = 20
    rebuild_growth: float = 3.0
    fused_fine: bool = False  # amg: fine pre-smoothing and residual in one pass (Hierarchy.solve)

    def __post_init__(self):
        if self.method not in self.METHODS:
            raise ValueError(f"unknown PPE method {self.method!r}")
        self._ml = None  # the AMG hierarchy, its age in solves, its size and its first CG count
        self._ml_age = 0
        self._ml_size = -1
        self._ml_iters = None
        self.rebuilds = 0
        self.setup_time = 0.0

    def invalidate(self):
        """Forget the AMG hierarchy (call after the particle numbering changed)."""
        self._ml = None

    def solve(self, indptr, indices, data, b, x0):
        """Return (x, iterations, relative residual)."""
        m = b.size
        x = x0.copy() if (self.warm_start and x0 is not None and x0.size == m) else np.zeros(m)
        if m == 0:
            return x, 0, 0.0
        if self.method == "jacobi":
            it, res = _pcg(indptr, indices, data, b, x, self.tol, self.maxiter, _diagonal_inverse(indptr, data),
                           *_NO_FACTOR)
            return x, it, res
        if self.method == "amg":
            return self._solve_amg(indptr, indices, data, b, x)
        A = sp.csr_matrix((data, indices, indptr), shape=(m, m))
        if self.method == "direct":
            x = spla.spsolve(A.tocsc(), b)
            res = np.linalg.norm(b - A @ x) / max(np.linalg.norm(b), 1e-300)
            return x, 1, res
        if self.method == "ic0":
            A.sort_indices()
            lp, li, lv = _ic0(A.indptr, A.indices, A.data)
            it, res = _pcg(A.indptr, A.indices, A.data, b, x, self.tol, self.maxiter, np.zeros(0), lp, li, lv)
            return x, it, res
        return self._solve_pyamg(A, b, x)

    def _rebuild(self, build, size):
        """Take ``build()`` as the hierarchy of systems of ``size`` rows; count it and its set-up time."""
        t0 = time.perf_counter()
        self._ml = build()
        self._ml_size = size
        self._ml_age = 0
        self._ml_iters = None
        self.rebuilds += 1
        self.setup_time += time.perf_counter() - t0

    def _reuse(self, m, build, cg, empty=False):
        """Run ``cg(maxiter) -> (iterations, stopped at maxiter unconverged)`` on a reused hierarchy.

        The one staleness rule of both AMG methods. The hierarchy is rebuilt (``build()``) when
        there is none, the size changed or it is ``rebuild_interval`` solves old. A hierarchy built
        for an earlier matrix stays a good preconditioner while the particle arrangement changes
        little, but when rows switch between free-surface (identity) and interior it can degrade
        abruptly (measured with pyamg: 10 -> 150 iterations from one step to the next). So CG on a
        stale hierarchy is given at most ``rebuild_growth`` times the iterations it needed right
        after its last rebuild (plus 5); past that the hierarchy is rebuilt for the current matrix
        and CG goes on from where it stopped. ``empty`` (b = 0): only the age advances. Returns
        the iterations of both CG runs together.
        """
        if self._ml is None or self._ml_size != m or self._ml_age >= self.rebuild_interval:
            self._rebuild(build, m)
        self._ml_age += 1
        if empty:
            return 0
        fresh = self._ml_iters is None
        limit = self.maxiter if fresh else min(self.maxiter, int(self.rebuild_growth * self._ml_iters) + 5)
        it, stalled = cg(limit)
        if stalled and not fresh:
            self._rebuild(build, m)
            self._ml_age = 1
            it2, _ = cg(self.maxiter)
            it += it2
            self._ml_iters = max(it2, 1)
        elif fresh:
            self._ml_iters = max(it, 1)
        return it

    def _solve_amg(self, indptr, indices, data, b, x):
        """CG preconditioned by the numba hierarchy of :mod:`fluid_mps.amg`, reused as :meth:`_reuse` says."""

        def cg(limit):
            it, res = self._ml.solve(indptr, indices, data, b, x, self.tol, limit, self.fused_fine)
            return it, res > self.tol and it >= limit

        it = self._reuse(b.size, lambda: Hierarchy(indptr, indices, data), cg)
        return x, it, _relative_residual(indptr, indices, data, b, x)

    # symmetric pair of Gauss-Seidel sweeps: the V-cycle stays a symmetric preconditioner for CG
    # at half the smoothing cost of pyamg's default symmetric sweeps (docs/performance.md)
    AMG_OPTIONS: ClassVar[dict] = dict(symmetry="symmetric", max_coarse=300,
                       presmoother=("gauss_seidel", {"sweep": "forward"}),
                       postsmoother=("gauss_seidel", {"sweep": "backward"}))

    def _cg(self, A, b, x, maxiter):
        count = [0]

        def cb(_):
            count[0] += 1

        x, info = spla.cg(A, b, x0=x, rtol=self.tol, atol=0.0, maxiter=maxiter, M=self._M, callback=cb)
        return x, count[0], info

    def _solve_pyamg(self, A, b, x):
        """As :meth:`_solve_amg`, with pyamg's hierarchy (fine level included, stale) and scipy's CG."""
        import pyamg

        def build():
            A.sort_indices()
            ml = pyamg.smoothed_aggregation_solver(A, **self.AMG_OPTIONS)
            self._M = ml.aspreconditioner(cycle="V")
            return ml

        def cg(limit):
            state[0], it, info = self._cg(A, b, state[0], limit)
            return it, info > 0

        state = [x]
        bnorm = np.linalg.norm(b)
        it = self._reuse(b.size, build, cg, empty=bnorm == 0.0)
        if bnorm == 0.0:
            return np.zeros(b.size), 0, 0.0
        x = state[0]
        return x, it, np.linalg.norm(b - A @ x) / bnorm


@njit(cache=True, nogil=True)
def _relative_residual(indptr, indices, data, b, x):
    """|b - A x| / |b| (0 when b = 0)."""
    rr = 0.0
    bb = 0.0
    for i in range(b.size):
        s = b[i]
        for k in range(indptr[i], indptr[i + 1]):
            s -= data[k] * x[indices[k]]
        rr += s * s
        bb += b[i] * b[i]
    return np.sqrt(rr / bb) if bb > 0.0 else 0.0


@njit(cache=True, nogil=True, parallel=True)
def dummy_neumann(pos, nbr, count, re, m, active, g, rho, dry):
    """Contribution of dummy neighbours to the right-hand side.

    A dummy particle j seen by row i is given the hydrostatic extrapolation
    P_j = P_i + rho g.(r_j - r_i) (a Neumann condition dP/dn = rho g.n on
    the wall), so its term W_ij (P_i - P_j) = -rho W_ij g.r_ij is known and
    moves to the right-hand side; the matrix stays symmetric. Without it the
    wall rows lack their lower half-neighbourhood and the wall pressure is
    biased (about +4 % at the bottom of a still tank of 60 layers).
    """
    dim = pos.shape[1]
    out = np.zeros(m)
    for i in prange(m):
        if not active[i]:
            continue
        s = 0.0
        for c in range(count[i]):
            j = nbr[i, c]
            if j < m and not dry[j]:
                continue
            w, gr = pair_weight_along(g, pos, i, j, dim, re)
            s += w * gr
        out[i] = rho * s
    return out


def build_system(pos, kind, surface, nbr, count, re, m, div, nd, n0, lam, rho, dt, gamma, alpha, g=None,
                 dry=None):
    """Assemble the PPE of eq. (8) for the first m (non-dummy) particles.

    ``dry`` (mask over the particles, default none) marks structure particles that
    no fluid wets: they get identity rows and drop out of their neighbours' rows
    like dummies. Returns (indptr, indices, data, b, active).
    """
    dim = pos.shape[1]
    scale = n0 * lam / (2.0 * dim)
    if dry is None:
        dry = np.zeros(pos.shape[0], dtype=np.bool_)
    active = _row_active(kind, surface, dry, nbr, count, m)
    shift = alpha * rho * scale / (dt * dt)
    indptr, indices, data = assemble_csr(pos, nbr, count, re, m, active, shift, dry)
    b = mixed_source(div, nd, active, n0, rho, dt, gamma, scale)
    if g is not None:
        b += dummy_neumann(pos, nbr, count, re, m, active, np.asarray(g, dtype=np.float64), rho, dry)
    return indptr, indices, data, b, active
