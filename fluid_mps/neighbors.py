"""Cell-linked-list neighbour search, compiled with numba.

The domain is cut into square (cubic) cells of edge ``re``, padded by one cell
on every side so that the 3^D neighbour cells of any particle exist.
Particles are bucketed by a counting sort; each particle then scans the 3^D
cells around its own and writes the neighbours closer than ``re`` into a
fixed-width table ``nbr[i, :count[i]]`` (one pass, no Python loop over
particles). The width grows automatically when a particle has more neighbours
than the table holds.

The same cell keys give the cache-friendly particle order used by
:func:`cell_order`.
"""
from __future__ import annotations

import itertools

import numpy as np
from numba import njit, prange


class CellGrid:
    """A fixed grid of cells of edge ``h`` over a bounding box (D generic)."""

    def __init__(self, lower, upper, h):
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        self.dim = lower.size
        self.h = float(h)
        # one padding cell on each side
        self.origin = lower - self.h
        self.shape = (np.ceil((upper - lower) / self.h).astype(np.int64) + 3).astype(np.int64)
        self.strides = np.ones(self.dim, dtype=np.int64)
        for d in range(self.dim - 2, -1, -1):
            self.strides[d] = self.strides[d + 1] * self.shape[d + 1]
        self.ncells = int(np.prod(self.shape))
        offs = np.array(list(itertools.product((-1, 0, 1), repeat=self.dim)), dtype=np.int64)
        self.offsets = (offs * self.strides).sum(axis=1).astype(np.int64)


@njit(cache=True, parallel=True)
def cell_keys(pos, origin, h, shape, strides):
    """Flat cell index of every particle; particles outside are clamped into the padding."""
    n, dim = pos.shape
    keys = np.empty(n, dtype=np.int64)
    for i in prange(n):
        k = 0
        for d in range(dim):
            c = int(np.floor((pos[i, d] - origin[d]) / h))
            if c < 1:
                c = 1
            elif c > shape[d] - 2:
                c = shape[d] - 2
            k += c * strides[d]
        keys[i] = k
    return keys


@njit(cache=True)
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


@njit(cache=True, parallel=True)
def _fill_table(pos, keys, cell_start, order, offsets, re, width, rows):
    """Rows 0..rows-1 of the table (later particles get count 0 and no row); returns (nbr, count, largest count)."""
    n, dim = pos.shape
    nbr = np.empty((rows, width), dtype=np.int32)
    count = np.zeros(n, dtype=np.int32)
    re2 = re * re
    for i in prange(rows):
        ki = keys[i]
        c = 0
        for o in range(offsets.size):
            cell = ki + offsets[o]
            for s in range(cell_start[cell], cell_start[cell + 1]):
                j = order[s]
                if j == i:
                    continue
                r2 = 0.0
                for d in range(dim):
                    dx = pos[j, d] - pos[i, d]
                    r2 += dx * dx
                if r2 < re2:
                    if c < width:
                        nbr[i, c] = j
                    c += 1
        count[i] = c
    return nbr, count, count.max() if n > 0 else 0


def neighbour_table(pos, grid: CellGrid, re: float, width: int = 32, rows: int | None = None):
    """Neighbours j != i with |r_j - r_i| < re, as ``(nbr, count)``.

    ``nbr`` has shape (rows, width) and row i is valid up to ``count[i]`` (shape N).
    Only the first ``rows`` particles get rows (default all; the MPS solver
    skips the dummy particles, which come last and whose own neighbourhoods no
    operator reads: every kernel reads ``nbr[i, :count[i]]``, and count is 0
    beyond ``rows``, so their rows need no memory: half the particles
    of a 3D tank), though any particle can appear as a neighbour. Returns the
    table and the width actually used (grown when needed).
    """
    n = len(pos)
    rows = n if rows is None else int(rows)
    keys = cell_keys(pos, grid.origin, grid.h, grid.shape, grid.strides)
    cell_start, order = _bucket(keys, grid.ncells)
    nbr, count, most = _fill_table(pos, keys, cell_start, order, grid.offsets, re, width, rows)
    if most > width:
        width = int(most * 1.25) + 4
        nbr, count, most = _fill_table(pos, keys, cell_start, order, grid.offsets, re, width, rows)
    return nbr, count, width


def cell_order(pos, grid: CellGrid, group=None):
    """A permutation that sorts particles by cell (stable), within ``group`` blocks.

    ``group`` (int array, optional) is a primary sort key: particles of a lower
    group come first whatever their cell.
    """
    keys = cell_keys(pos, grid.origin, grid.h, grid.shape, grid.strides)
    if group is not None:
        keys = keys + group.astype(np.int64) * grid.ncells
    return np.argsort(keys, kind="stable")
