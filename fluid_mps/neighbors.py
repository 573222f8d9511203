"""Cell-linked-list neighbour search, compiled with numba.

The domain is cut into square (cubic) cells of edge ``re / reach``, padded by
``reach`` cells on every side so that the (2 reach + 1)^D cells around any
particle exist (reach 1: the 3^D cells of edge re; the MPS solver takes reach 2
in 3D, 5^3 cells of edge re/2, which hold 42 % fewer candidates than 27 cells
of edge re). Particles are bucketed by a counting sort; each particle then
scans the cells around its own, as runs of consecutive cells along the last
axis read from positions stored in bucket order, and writes the neighbours
closer than ``re`` into a fixed-width table ``nbr[i, :count[i]]`` (one pass,
no Python loop over particles). The width grows automatically when a particle
has more neighbours than the table holds.

The same cell keys give the cache-friendly particle order used by
:func:`cell_order`.
"""
from __future__ import annotations

import itertools

import numpy as np
from numba import njit, prange


class CellGrid:
    """A fixed grid of cells of edge ``h`` over a bounding box (D generic).

    ``reach`` cells on each side of a particle's own cell cover the search radius
    (``h = re / reach``); the grid is padded by ``reach`` cells on every side so that
    the (2 reach + 1)^D cells around any particle exist.
    """

    def __init__(self, lower, upper, h, reach=1):
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        self.dim = lower.size
        self.h = float(h)
        self.reach = int(reach)
        # ``reach`` padding cells on each side
        self.origin = lower - self.reach * self.h
        self.shape = (np.ceil((upper - lower) / self.h).astype(np.int64) + 1 + 2 * self.reach).astype(np.int64)
        self.strides = np.ones(self.dim, dtype=np.int64)
        for d in range(self.dim - 2, -1, -1):
            self.strides[d] = self.strides[d + 1] * self.shape[d + 1]
        self.ncells = int(np.prod(self.shape))
        span = range(-self.reach, self.reach + 1)
        offs = np.array(list(itertools.product(span, repeat=self.dim)), dtype=np.int64)
        self.offsets = (offs * self.strides).sum(axis=1).astype(np.int64)
        # the cells along the last axis (stride 1) are consecutive in the bucket order, so the
        # 2 reach + 1 of them around a particle are one contiguous run: the first cell of each run
        lines = np.array(list(itertools.product(span, repeat=self.dim - 1)), dtype=np.int64).reshape(-1, self.dim - 1)
        self.runs = ((lines * self.strides[:-1]).sum(axis=1) - self.reach).astype(np.int64)


@njit(cache=True, nogil=True, parallel=True)
def cell_keys(pos, origin, h, shape, strides, reach=1):
    """Flat cell index of every particle; particles outside are clamped into the padding."""
    n, dim = pos.shape
    keys = np.empty(n, dtype=np.int64)
    for i in prange(n):
        k = 0
        for d in range(dim):
            c = int(np.floor((pos[i, d] - origin[d]) / h))
            if c < reach:
                c = reach
            elif c > shape[d] - 1 - reach:
                c = shape[d] - 1 - reach
            k += c * strides[d]
        keys[i] = k
    return keys


@njit(cache=True, nogil=True)
def _bucket(keys, ncells):
    """Counting sort: cell_start[c]..cell_start[c+1] index into ``order``."""
    n = keys.size
    cell_start = np.zeros(ncells + 1, dtype=np.int64)
    for i in range(n):
        cell_start[keys[i] + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = keys[i]
        order[fill[c]] = i
        fill[c] += 1
    return cell_start, order


@njit(cache=True, nogil=True, inline="always")
def _fill_row(i, pos, spos, keys, cell_start, order, runs, span, re2, nbr, width, close2, near):
    """Neighbours of particle i into nbr[i] (up to ``width``); returns how many there are.

    The candidates are read run by run (cells consecutive along the last axis), from the
    positions ``spos`` stored in bucket order, so the scan streams through memory. With
    ``close2`` > 0, near[i] is set when a neighbour lies at 0 < r^2 < close2.
    """
    dim = pos.shape[1]
    ki = keys[i]
    c = 0
    for o in range(runs.size):
        first = ki + runs[o]
        for s in range(cell_start[first], cell_start[first + span]):
            r2 = 0.0
            for d in range(dim):
                dx = spos[s, d] - pos[i, d]
                r2 += dx * dx
            if r2 < re2:
                j = order[s]
                if j == i:
                    continue
                if c < width:
                    nbr[i, c] = j
                c += 1
                if r2 < close2 and r2 > 0.0:
                    near[i] = True
    return c


@njit(cache=True, nogil=True, parallel=True)
def _fill_table(pos, keys, cell_start, order, runs, span, re, width, rows, kind, dry_walls, close2, near):
    """Rows 0..rows-1 of the table (later particles get count 0 and no row); returns (nbr, count, largest count).

    With ``dry_walls`` false every row is filled. With it true, the rows of the wall particles
    (``kind`` 1) that no other particle's row names are left empty (count 0): a wall particle
    with no fluid within re. The other rows are filled first, then the walls they name:
    the neighbour relation is symmetric, so a wall row is filled whenever fluid lies within re,
    and filled rows are the same as with ``dry_walls`` false. ``close2``, ``near``: see :func:`_fill_row`.
    """
    n, dim = pos.shape
    nbr = np.empty((rows, width), dtype=np.int32)
    count = np.zeros(n, dtype=np.int32)
    re2 = re * re
    spos = np.empty((n, dim))
    for s in prange(n):
        for d in range(dim):
            spos[s, d] = pos[order[s], d]
    if not dry_walls:
        for i in prange(rows):
            count[i] = _fill_row(i, pos, spos, keys, cell_start, order, runs, span, re2, nbr, width, close2, near)
        return nbr, count, count.max() if n > 0 else 0
    wet = np.zeros(rows, dtype=np.bool_)
    for i in prange(rows):
        if kind[i] == 1:
            continue
        c = _fill_row(i, pos, spos, keys, cell_start, order, runs, span, re2, nbr, width, close2, near)
        count[i] = c
        for q in range(min(c, width)):
            j = nbr[i, q]
            if j < rows and kind[j] == 1:
                wet[j] = True  # the same value from any thread
    for i in prange(rows):
        if wet[i]:
            count[i] = _fill_row(i, pos, spos, keys, cell_start, order, runs, span, re2, nbr, width, close2, near)
    return nbr, count, count.max() if n > 0 else 0


def neighbour_table(pos, grid: CellGrid, re: float, width: int = 32, rows: int | None = None, kind=None,
                    near=None, close=0.0):
    """Neighbours j != i with |r_j - r_i| < re, as ``(nbr, count)``.

    ``nbr`` has shape (rows, width) and row i is valid up to ``count[i]`` (shape N).
    Only the first ``rows`` particles get rows (default all; the MPS solver
    skips the dummy particles, which come last and whose own neighbourhoods no
    operator reads: every kernel reads ``nbr[i, :count[i]]``, and count is 0
    beyond ``rows``, so their rows need no memory: half the particles
    of a 3D tank), though any particle can appear as a neighbour. With ``kind``
    (particle kinds), wall particles with no non-wall particle within re get
    count 0 too (see :func:`_fill_table`). ``near`` (a boolean array of N, optional)
    is set True for the rows with a neighbour at 0 < r < ``close`` (the pairs the
    collision model can act on, found by the distances the search computes).
    Returns the table and the width actually used (grown when needed).
    """
    n = len(pos)
    rows = n if rows is None else int(rows)
    keys = cell_keys(pos, grid.origin, grid.h, grid.shape, grid.strides, grid.reach)
    cell_start, order = _bucket(keys, grid.ncells)
    dry_walls = kind is not None
    kind = np.zeros(0, np.int8) if kind is None else kind
    span = 2 * grid.reach + 1
    close2 = float(close) * float(close) if near is not None else 0.0
    near = np.zeros(0, np.bool_) if near is None else near
    args = (pos, keys, cell_start, order, grid.runs, span, re)
    nbr, count, most = _fill_table(*args, width, rows, kind, dry_walls, close2, near)
    if most > width:
        width = int(most * 1.25) + 4
        nbr, count, most = _fill_table(*args, width, rows, kind, dry_walls, close2, near)
    return nbr, count, width


def cell_order(pos, grid: CellGrid, group=None):
    """A permutation that sorts particles by cell (stable), within ``group`` blocks.

    ``group`` (int array, optional) is a primary sort key: particles of a lower
    group come first whatever their cell.
    """
    keys = cell_keys(pos, grid.origin, grid.h, grid.shape, grid.strides, grid.reach)
    if group is not None:
        keys = keys + group.astype(np.int64) * grid.ncells
    return np.argsort(keys, kind="stable")
