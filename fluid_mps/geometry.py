"""Initial particle layouts: fluid blocks, tank walls and solid boxes.

Fluid and solid particles sit on the square (cubic) lattice of spacing l0,
aligned to the corner of the box they fill (x0 + (i + 1/2) l0). Solid boxes
are filled the same way (a tank's on the interior of :func:`lattice_interior`,
so that its walls are one lattice); a solid particle whose lattice neighbourhood touches
the space the fluid may occupy is a wall particle (kind 1, solved in the PPE),
the next ``layers - 1`` layers are dummy particles (kind 2, completing the
number density), and deeper solid particles are not created.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.spatial import cKDTree

from .operators import DUMMY, FLUID, WALL


def lattice_in_box(lower, upper, spacing):
    """Lattice points x0 + (i + 1/2) l0 lying inside the box [lower, upper]."""
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    counts = np.floor((upper - lower) / spacing + 1e-9).astype(int)
    if np.any(counts <= 0):
        return np.zeros((0, lower.size))
    axes = [lower[d] + (np.arange(counts[d]) + 0.5) * spacing for d in range(lower.size)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def solid_layers(re_ratio: float) -> int:
    """Wall + dummy layers needed so that every particle within re of the wall sees a full neighbourhood."""
    return int(math.ceil(re_ratio))


def tank_boxes(interior, open_top, thickness):
    """The solid boxes (left, right, bottom, and top when closed) of a rectangular tank (2D or 3D)."""
    lo = np.asarray(interior[0], float)
    hi = np.asarray(interior[1], float)
    dim = lo.size
    boxes = []
    top = hi[-1] if open_top else hi[-1] + thickness
    for d in range(dim - 1):  # side walls normal to each horizontal axis
        for side in (0, 1):
            blo = lo.copy()
            bhi = hi.copy()
            blo[-1] = lo[-1] - thickness
            bhi[-1] = top
            # widen the box across the other horizontal axes (3D corners)
            for e in range(dim - 1):
                if e != d:
                    blo[e] = lo[e] - thickness
                    bhi[e] = hi[e] + thickness
            if side == 0:
                blo[d], bhi[d] = lo[d] - thickness, lo[d]
            else:
                blo[d], bhi[d] = hi[d], hi[d] + thickness
            boxes.append((blo, bhi))
    blo = lo.copy()
    bhi = hi.copy()
    blo[-1], bhi[-1] = lo[-1] - thickness, lo[-1]
    boxes.append((blo, bhi))
    if not open_top:
        blo = lo.copy()
        bhi = hi.copy()
        blo[-1], bhi[-1] = hi[-1], hi[-1] + thickness
        boxes.append((blo, bhi))
    return boxes


def lattice_interior(interior, spacing, open_top=True):
    """The tank interior whose sides stand on the particle lattice: the upper corner moved to the
    nearest whole number of spacings from the lower one, x1' = x0 + floor((x1 - x0) / l0 + 1/2) l0
    (the height of an open tank is kept: its walls close nothing at the top).

    Each solid box carries its own lattice, aligned to its lower corner, so the walls of a tank close
    only when their boxes' corners lie on one lattice. A tank 128.8 spacings long (3.22 m at 0.025 m)
    otherwise keeps a floor of 128 particles a row, 1.8 l0 short of the far wall's first row (the water
    leaks through the slot), and where two boxes overlap at a corner their lattices, a fraction of a
    spacing apart, put particles closer than l0. On the interior returned here the tank's wall and
    dummy particles are one lattice, l0 apart everywhere; a side moves by at most l0/2.
    """
    lo = np.asarray(interior[0], float)
    hi = np.asarray(interior[1], float)
    counts = np.floor((hi - lo) / spacing + 0.5)
    whole = np.abs(hi - lo - counts * spacing) <= 1e-9 * np.maximum(spacing, np.abs(hi))
    snapped = np.where(whole, hi, lo + counts * spacing)  # a side already whole keeps its value to the bit
    if open_top:
        snapped[-1] = hi[-1]
    return lo, snapped


def _inside_any(points, boxes, tol):
    inside = np.zeros(len(points), dtype=bool)
    for lo, hi in boxes:
        inside |= np.all((points > lo + tol) & (points < hi - tol), axis=1)
    return inside


def _in_open_space(points, space_lower, space_upper, tol):
    return np.all((points > space_lower + tol) & (points < space_upper - tol), axis=1)


def build_solids(boxes, spacing, layers, space_lower, space_upper):
    """Wall and dummy particles of a union of solid boxes.

    ``space_lower/upper`` bound the region the fluid may occupy (the tank
    interior, open upwards for an open tank). Returns (positions, kinds).
    """
    if not boxes:
        return np.zeros((0, len(space_lower))), np.zeros(0, np.int8)
    pts = np.concatenate([lattice_in_box(lo, hi, spacing) for lo, hi in boxes])
    # merge duplicates of overlapping boxes
    key = np.round(pts / (0.25 * spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    pts = pts[np.sort(first)]
    dim = pts.shape[1]
    tol = 1e-6 * spacing
    # layer = the smallest Chebyshev offset (in spacings) that reaches open space; a minimum, so the offsets
    # can go nearest first and each one tests only the particles it could still lower (7^3 offsets in 3D)
    layer = np.full(len(pts), layers + 1)
    offsets = sorted((o for o in itertools.product(range(-layers, layers + 1), repeat=dim) if any(o)),
                     key=lambda o: max(abs(c) for c in o))
    for off in offsets:
        cheb = max(abs(o) for o in off)
        idx = np.flatnonzero(cheb < layer)
        q = pts[idx] + np.asarray(off, float) * spacing
        inside = _in_open_space(q, space_lower, space_upper, tol)
        idx, q = idx[inside], q[inside]
        layer[idx[~_inside_any(q, boxes, tol)]] = cheb
    keep = layer <= layers
    kinds = np.where(layer[keep] == 1, WALL, DUMMY).astype(np.int8)
    return pts[keep], kinds


def build_fluid(regions, spacing, solid_boxes, dim=None):
    """Fluid particles filling each box of ``regions``, minus any solid box.

    ``dim`` only shapes the empty result of no regions, (0, dim); by default it is that of the
    solid boxes (2 when there are none either).
    """
    if not regions:
        if dim is None:
            dim = len(solid_boxes[0][0]) if solid_boxes else 2
        return np.zeros((0, dim))
    pts = np.concatenate([lattice_in_box(lo, hi, spacing) for lo, hi in regions])
    key = np.round(pts / (0.25 * spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    pts = pts[np.sort(first)]
    if solid_boxes:
        pts = pts[~_inside_any(pts, solid_boxes, -1e-9 * spacing)]
    return pts


def dummy_parents(pos, kind):
    """Index of the nearest wall particle of every dummy particle (-1 for others)."""
    parent = np.full(len(pos), -1, dtype=np.int64)
    walls = np.flatnonzero(kind == WALL)
    dummies = np.flatnonzero(kind == DUMMY)
    if len(walls) and len(dummies):
        _, idx = cKDTree(pos[walls]).query(pos[dummies])
        parent[dummies] = walls[idx]
    return parent


def assemble(fluid_pos, solid_pos, solid_kind):
    """Concatenate fluid and solid particles into (pos, vel, kind)."""
    pos = np.concatenate([fluid_pos, solid_pos]) if len(solid_pos) else fluid_pos.copy()
    kind = np.concatenate([np.full(len(fluid_pos), FLUID, np.int8), solid_kind.astype(np.int8)])
    vel = np.zeros_like(pos)
    return pos, vel, kind
