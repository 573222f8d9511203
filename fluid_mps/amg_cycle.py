"""The solve phase of the smoothed-aggregation AMG of :mod:`fluid_mps.amg`, in numba: the
Gauss-Seidel smoothers, the coarse direct solve, the V(1,1) cycle over the stacked level arrays and
the AMG-preconditioned CG (:func:`_pcg`, one call a whole solve with no Python in the loop).
:class:`fluid_mps.amg.Hierarchy` builds the levels and calls :func:`_pcg`.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .csr import csr_matvec, inverse_diagonal, spmv


# ------------------------------------------------------------------ cycling
@njit(cache=True, nogil=True)
def _coarse_solve(coarse, b, x, o, n):
    """x[o:o+n] = A^-1 b[o:o+n] with :func:`coarse_factor`'s array, or with an explicit (pseudo)
    inverse in its first n columns when the last column is -1."""
    if n > 0 and coarse[0, n] < 0.0:
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += coarse[i, j] * b[o + j]
            x[o + i] = s
        return
    for i in range(n):  # L y = P b
        s = b[o + int(coarse[i, n])]
        for j in range(i):
            s -= coarse[i, j] * x[o + j]
        x[o + i] = s
    for i in range(n - 1, -1, -1):  # U x = y
        s = x[o + i]
        for j in range(i + 1, n):
            s -= coarse[i, j] * x[o + j]
        x[o + i] = s / coarse[i, i]


@njit(cache=True, nogil=True)
def _gauss_seidel(indptr, indices, data, dinv, b, x, off, forward):
    """One Gauss-Seidel sweep on A x = b (x, b at offset ``off`` of their arrays).

    x_i += (b_i - sum_j a_ij x_j) / a_ii over the whole row, diagonal
    included, which needs no branch in the inner loop.
    """
    n = indptr.size - 1
    for s in range(n):
        i = s if forward else n - 1 - s
        acc = b[off + i]
        for k in range(indptr[i], indptr[i + 1]):
            acc -= data[k] * x[off + indices[k]]
        x[off + i] += acc * dinv[i]


@njit(cache=True, nogil=True)
def _smooth_from_zero(indptr, indices, data, dinv, b, x, res, off):
    """A forward Gauss-Seidel sweep from x = 0 and the residual res = b - A x after it, in one pass.

    For a symmetric A (the fine PPE matrix is: w_ij = w_ji bit for bit): after the sweep row i's
    residual is the part the sweep had not seen, -sum_{j > i} a_ij x_j, which row j adds as
    -a_ji x_j once it has its x_j (a_ji = a_ij), while the row is still in cache. The same sweep
    as :func:`_gauss_seidel` (x zero on entry; later entries multiply zeros); the residual equal to
    the one computed afterwards but for its rounding.
    """
    n = indptr.size - 1
    for i in range(n):
        res[off + i] = 0.0
    for i in range(n):
        acc = b[off + i]
        for k in range(indptr[i], indptr[i + 1]):
            acc -= data[k] * x[off + indices[k]]
        xi = x[off + i] + acc * dinv[i]
        x[off + i] = xi
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j < i:
                res[off + j] -= data[k] * xi


@njit(cache=True, nogil=True, inline="always")
def _level(lev, fp, fi, fd, a_p, a_i, a_d, ap_off, an_off, dinv, v_off):
    """Views of level lev's CSR arrays and inverse diagonal: the fine matrix, or a stacked coarse one."""
    dv = dinv[v_off[lev]:v_off[lev + 1]]
    if lev == 0:
        return fp[0:fp.size], fi[0:fi.size], fd[0:fd.size], dv
    k = lev - 1
    return a_p[ap_off[k]:ap_off[k + 1]], a_i[an_off[k]:an_off[k + 1]], a_d[an_off[k]:an_off[k + 1]], dv


@njit(cache=True, nogil=True)
def _vcycle(fp, fi, fd, a_p, a_i, a_d, ap_off, an_off, p_p, p_i, p_d, pp_off, pn_off,
            r_p, r_i, r_d, rp_off, rn_off, dinv, coarse, sizes, v_off, b, x, res, fused_fine):
    """x = V(b): the V(1,1) cycle over the stacked level arrays (see :class:`Hierarchy`).

    ``fused_fine``: the fine pre-smoothing and its residual in one pass (:func:`_smooth_from_zero`,
    for a fine matrix symmetric bit for bit; the same cycle but for rounding).

    (fp, fi, fd) is the fine matrix; coarse matrix k (level k + 1) is
    a_p[ap_off[k]:ap_off[k+1]] etc., and prolongator/restriction k maps level
    k + 1 to level k and back. b, x and res are stacked level vectors with
    level l at v_off[l]; b[0:n_0] holds the fine right-hand side on entry.
    """
    nlev = sizes.size
    for lev in range(nlev - 1):
        n = sizes[lev]
        o = v_off[lev]
        A_p, A_i, A_d, D = _level(lev, fp, fi, fd, a_p, a_i, a_d, ap_off, an_off, dinv, v_off)
        for i in range(n):
            x[o + i] = 0.0
        if lev == 0 and fused_fine:
            _smooth_from_zero(A_p, A_i, A_d, D, b, x, res, o)
        else:
            _gauss_seidel(A_p, A_i, A_d, D, b, x, o, True)
            # residual and restriction b_{l+1} = R (b - A x)
            for i in range(n):
                s = b[o + i]
                for k in range(A_p[i], A_p[i + 1]):
                    s -= A_d[k] * x[o + A_i[k]]
                res[o + i] = s
        oc = v_off[lev + 1]
        spmv(r_p[rp_off[lev]:rp_off[lev + 1]], r_i[rn_off[lev]:rn_off[lev + 1]],
              r_d[rn_off[lev]:rn_off[lev + 1]], res, o, b, oc, False)
    # coarse solve
    lev = nlev - 1
    _coarse_solve(coarse, b, x, v_off[lev], sizes[lev])
    for lev in range(nlev - 2, -1, -1):
        n = sizes[lev]
        o = v_off[lev]
        oc = v_off[lev + 1]
        spmv(p_p[pp_off[lev]:pp_off[lev + 1]], p_i[pn_off[lev]:pn_off[lev + 1]],
              p_d[pn_off[lev]:pn_off[lev + 1]], x, oc, x, o, True)
        A_p, A_i, A_d, D = _level(lev, fp, fi, fd, a_p, a_i, a_d, ap_off, an_off, dinv, v_off)
        _gauss_seidel(A_p, A_i, A_d, D, b, x, o, False)


@njit(cache=True, nogil=True)
def _dot(a, b):
    """Sequential inner product (the same rounding whatever the thread count or BLAS)."""
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


@njit(cache=True, nogil=True)
def _pcg(indptr, indices, data, b, x, tol, maxiter,
         a_p, a_i, a_d, ap_off, an_off, p_p, p_i, p_d, pp_off, pn_off,
         r_p, r_i, r_d, rp_off, rn_off, dinv, coarse, sizes, v_off, fused_fine):
    """Conjugate gradients on A x = b preconditioned by one V-cycle per iteration.

    Stops when |r| <= tol |b| (the recursively updated residual, as scipy's
    cg). Returns (iterations, relative residual). Not :func:`fluid_mps.ppe._pcg`: this one tests
    convergence before the first V-cycle, takes the stacked level arrays and uses the sequential
    :func:`_dot`, whose rounding sharing the loop would impose on the Jacobi and IC(0) solves.
    """
    m = b.size
    inverse_diagonal(indptr, indices, data, dinv, 0)
    total = v_off[-1]
    vb = np.zeros(total)
    vx = np.zeros(total)
    vr = np.zeros(total)
    # the residual r is the V-cycle's fine right-hand side and z its fine solution (views: no copies; the
    # cycle reads the fine level of vb and writes that of vx); the dot products p.q and r.r are summed in
    # the loops that make q and r, in the order of _dot (the same bits)
    r = vb[:m]
    z = vx[:m]
    csr_matvec(indptr, indices, data, x, r)
    for i in range(m):
        r[i] = b[i] - r[i]
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        x[:] = 0.0
        return 0, 0.0
    res = np.sqrt(_dot(r, r)) / bnorm
    if res <= tol:
        return 0, res
    q = np.empty(m)
    p = np.empty(m)
    _vcycle(indptr, indices, data, a_p, a_i, a_d, ap_off, an_off, p_p, p_i, p_d, pp_off, pn_off,
            r_p, r_i, r_d, rp_off, rn_off, dinv, coarse, sizes, v_off, vb, vx, vr, fused_fine)
    p[:] = z
    rz = _dot(r, z)
    it = 0
    while it < maxiter:
        pq = 0.0
        for i in range(m):  # q = A p and p.q
            s = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                s += data[k] * p[indices[k]]
            q[i] = s
            pq += p[i] * s
        if pq <= 0.0:
            break
        alpha = rz / pq
        rr = 0.0
        for i in range(m):
            x[i] += alpha * p[i]
            r[i] -= alpha * q[i]
            rr += r[i] * r[i]
        it += 1
        res = np.sqrt(rr) / bnorm
        if res <= tol:
            break
        _vcycle(indptr, indices, data, a_p, a_i, a_d, ap_off, an_off, p_p, p_i, p_d, pp_off, pn_off,
                r_p, r_i, r_d, rp_off, rn_off, dinv, coarse, sizes, v_off, vb, vx, vr, fused_fine)
        rz_new = _dot(r, z)
        beta = rz_new / rz
        rz = rz_new
        for i in range(m):
            p[i] = z[i] + beta * p[i]
    return it, res
