"""Compressed sparse row (CSR) algebra in numba, for :mod:`fluid_mps.amg` and :mod:`fluid_mps.ppe`.

A matrix is the triple (indptr, indices, data) of scipy's CSR format; rows need not have
sorted column indices unless a function says so. The products are sequential loops, so their
rounding does not depend on threads or BLAS.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def spmv(indptr, indices, data, x, xo, y, yo, add):
    """y[yo:] (+)= A x[xo:] (offsets into stacked level vectors; add=False overwrites)."""
    for i in range(indptr.size - 1):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[xo + indices[k]]
        if add:
            y[yo + i] += s
        else:
            y[yo + i] = s


@njit(cache=True, nogil=True)
def csr_matvec(indptr, indices, data, x, y):
    """y = A x."""
    spmv(indptr, indices, data, x, 0, y, 0, False)


@njit(cache=True, nogil=True)
def diagonal(indptr, indices, data):
    """a_ii of every row (0 where the row stores no diagonal entry)."""
    n = indptr.size - 1
    d = np.zeros(n)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] == i:
                d[i] += data[k]
    return d


@njit(cache=True, nogil=True)
def csr_transpose(indptr, indices, data, ncol):
    """CSR arrays of A^T for an (n x ncol) CSR matrix A (column indices come out sorted)."""
    n = indptr.size - 1
    tp = np.zeros(ncol + 1, dtype=np.int32)
    for k in range(indptr[n]):
        tp[indices[k] + 1] += 1
    for j in range(ncol):
        tp[j + 1] += tp[j]
    fill = tp[:-1].copy()
    ti = np.empty(indptr[n], dtype=np.int32)
    td = np.empty(indptr[n])
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            q = fill[j]
            ti[q] = i
            td[q] = data[k]
            fill[j] = q + 1
    return tp, ti, td


@njit(cache=True, nogil=True)
def csr_matmat(ap, ai, ad, bp, bi, bd, ncol):
    """CSR arrays of C = A B (Gustavson's row-by-row product, two passes)."""
    n = ap.size - 1
    mark = np.full(ncol, -1, dtype=np.int64)
    cp = np.zeros(n + 1, dtype=np.int32)
    for i in range(n):
        c = 0
        for k in range(ap[i], ap[i + 1]):
            j = ai[k]
            for q in range(bp[j], bp[j + 1]):
                col = bi[q]
                if mark[col] != i:
                    mark[col] = i
                    c += 1
        cp[i + 1] = cp[i] + c
    ci = np.empty(cp[n], dtype=np.int32)
    cd = np.zeros(cp[n])
    slot = np.full(ncol, -1, dtype=np.int64)
    for i in range(n):
        s = cp[i]
        for k in range(ap[i], ap[i + 1]):
            j = ai[k]
            a = ad[k]
            for q in range(bp[j], bp[j + 1]):
                col = bi[q]
                t = slot[col]
                if t < cp[i]:
                    slot[col] = s
                    ci[s] = col
                    cd[s] = a * bd[q]
                    s += 1
                else:
                    cd[t] += a * bd[q]
    return cp, ci, cd


@njit(cache=True, nogil=True)
def inverse_diagonal(indptr, indices, data, out, off):
    """out[off + i] = 1 / a_ii (0 where the diagonal is missing or zero)."""
    d = diagonal(indptr, indices, data)
    for i in range(d.size):
        out[off + i] = 1.0 / d[i] if d[i] != 0.0 else 0.0


@njit(cache=True, nogil=True)
def csr_to_dense(indptr, indices, data, n):
    """The (n x n) dense array of a CSR matrix (duplicate entries summed)."""
    out = np.zeros((n, n))
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            out[i, indices[k]] += data[k]
    return out
