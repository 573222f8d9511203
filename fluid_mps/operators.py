"""MPS particle interaction models (Zhang, Zou & Wan 2017, eqs. 3-10), in numba.

All functions take particle positions ``pos`` (N x D) and the neighbour table
``(nbr, count)`` of :mod:`fluid_mps.neighbors`; sums run over j != i with
r_ij = r_j - r_i and W = W(|r_ij|) of :mod:`fluid_mps.kernel`, whose inlined
``pair_r2`` / ``pair_weight`` give every pair loop its distance and weight.
Each returns arrays; none allocates Python objects per particle.

Particle kinds: 0 fluid, 1 wall, 2 dummy, 3 structure surface.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .kernel import pair_r2, pair_weight, pair_weight_along, weight

FLUID, WALL, DUMMY, STRUCTURE = 0, 1, 2, 3


@njit(cache=True, nogil=True, parallel=True)
def number_density(pos, nbr, count, re):
    """<n>_i = sum_j W(|r_ij|)   (eq. 7)."""
    n, dim = pos.shape
    out = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for c in range(count[i]):
            s += pair_weight(pos, i, nbr[i, c], dim, re)[1]
        out[i] = s
    return out


@njit(cache=True, nogil=True, parallel=True)
def density_and_asymmetry(pos, nbr, count, re, n0):
    """Number density (eq. 7) and |F| of the asymmetry vector (eq. 9) in one pass.

    F_i = D/n0 * sum_j (r_i - r_j)/|r_i - r_j| W(r_ij).
    """
    n, dim = pos.shape
    nd = np.zeros(n)
    fmag = np.zeros(n)
    for i in prange(n):
        s = 0.0
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        for c in range(count[i]):
            j = nbr[i, c]
            r2, w = pair_weight(pos, i, j, dim, re)
            r = np.sqrt(r2)
            s += w
            if r > 0.0:
                f0 -= (pos[j, 0] - pos[i, 0]) / r * w
                f1 -= (pos[j, 1] - pos[i, 1]) / r * w
                if dim == 3:
                    f2 -= (pos[j, 2] - pos[i, 2]) / r * w
        nd[i] = s
        fmag[i] = dim / n0 * np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    return nd, fmag


# density_and_asymmetry's loop with the divergence fused in: one pass over the pairs a step (measured
# faster than two), so the two loops look alike on purpose
@njit(cache=True, nogil=True, parallel=True)
def density_asymmetry_divergence(pos, vel, nbr, count, re, n0):
    """:func:`density_and_asymmetry` and :func:`divergence` in one pass over the pairs.

    Each pair's distance and weight are computed once for the three sums, each sum the same
    expression in the same order as in its own kernel (the same bits in 2D). In 3D the unit
    vector's components take one division for the three, (r_ij)_d (W/r), where
    :func:`density_and_asymmetry` divides each by r (the 3D |F| differs by rounding).
    """
    n, dim = pos.shape
    nd = np.zeros(n)
    fmag = np.zeros(n)
    div = np.zeros(n)
    for i in prange(n):
        s = 0.0
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        sd = 0.0
        for c in range(count[i]):
            j = nbr[i, c]
            r2 = 0.0
            dot = 0.0
            for d in range(dim):
                dx = pos[j, d] - pos[i, d]
                r2 += dx * dx
                dot += (vel[j, d] - vel[i, d]) * dx
            r = np.sqrt(r2)
            w = weight(r, re)
            s += w
            if r > 0.0:
                if dim == 3:
                    q = w / r
                    f0 -= (pos[j, 0] - pos[i, 0]) * q
                    f1 -= (pos[j, 1] - pos[i, 1]) * q
                    f2 -= (pos[j, 2] - pos[i, 2]) * q
                else:
                    f0 -= (pos[j, 0] - pos[i, 0]) / r * w
                    f1 -= (pos[j, 1] - pos[i, 1]) / r * w
            if r2 > 0.0:
                sd += dot / r2 * w
        nd[i] = s
        fmag[i] = dim / n0 * np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        div[i] = dim / n0 * sd
    return nd, fmag, div


@njit(cache=True, nogil=True)
def free_surface(kind, nd, fmag, n0, f0, threshold, beta, beta_low):
    """Free-surface flags (eq. 10 combined with a number-density test).

    A fluid particle is on the surface when n < beta_low n0, or when
    n < beta n0 and |F| > threshold |F|0 (the asymmetry test of Zhang & Wan,
    eq. 10, guarded by the density test of MLParticle-SJTU so that an interior
    particle of a disordered but full neighbourhood is never taken for a
    surface one). A wall or structure particle is on the surface (gets
    P = 0) when n < beta n0, which happens where the wall meets the free
    surface or is dry.
    """
    n = kind.size
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        k = kind[i]
        if k == DUMMY:
            continue
        if nd[i] < beta_low * n0:
            out[i] = True
        elif nd[i] < beta * n0:
            if k == FLUID:
                out[i] = fmag[i] > threshold * f0
            else:
                out[i] = True
    return out


@njit(cache=True, nogil=True, parallel=True)
def velocity_laplacian(pos, vel, nbr, count, re, n0, lam, kind):
    """<lap u>_i = 2D/(n0 lambda) sum_j (u_j - u_i) W   (eqs. 5, 6), for fluid i.

    Solid neighbours carry their own (wall: zero) velocity, which gives the
    no-slip condition.
    """
    n, dim = pos.shape
    out = np.zeros((n, dim))
    coef = 2.0 * dim / (n0 * lam)
    for i in prange(n):
        if kind[i] != FLUID:
            continue
        for c in range(count[i]):
            j = nbr[i, c]
            w = pair_weight(pos, i, j, dim, re)[1]
            for d in range(dim):
                out[i, d] += (vel[j, d] - vel[i, d]) * w
        for d in range(dim):
            out[i, d] *= coef
    return out


@njit(cache=True, nogil=True, parallel=True)
def divergence(pos, vel, nbr, count, re, n0):
    """<div u>_i = D/n0 sum_j (u_j - u_i).r_ij / |r_ij|^2 W   (eq. 4)."""
    n, dim = pos.shape
    out = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for c in range(count[i]):
            j = nbr[i, c]
            r2 = 0.0  # not pair_r2: one pass over d for r2 and the dot is 30 % faster than two
            dot = 0.0
            for d in range(dim):
                dx = pos[j, d] - pos[i, d]
                r2 += dx * dx
                dot += (vel[j, d] - vel[i, d]) * dx
            if r2 > 0.0:
                s += dot / r2 * weight(np.sqrt(r2), re)
        out[i] = dim / n0 * s
    return out


@njit(cache=True, nogil=True, parallel=True)
def pressure_gradient(pos, p, nbr, count, re, n0, kind, use_min):
    """Pressure gradient at fluid particles.

    use_min = False: <grad P>_i = D/n0 sum_j (P_j + P_i) r_ij/|r_ij|^2 W (eq. 3,
    the paper's model, which conserves momentum pairwise).
    use_min = True: Koshizuka's (1998) form with (P_j - P_min,i), P_min,i the
    smallest pressure of i and its neighbours: purely repulsive, more robust
    but not conservative.
    """
    n, dim = pos.shape
    out = np.zeros((n, dim))
    for i in prange(n):
        if kind[i] != FLUID:
            continue
        base = p[i]
        if use_min:
            for c in range(count[i]):
                j = nbr[i, c]
                if p[j] < base:
                    base = p[j]
        for c in range(count[i]):
            j = nbr[i, c]
            r2 = pair_r2(pos, i, j, dim)
            if r2 <= 0.0:
                continue
            w = weight(np.sqrt(r2), re)
            if use_min:
                a = (p[j] - base) / r2 * w
            else:
                a = (p[j] + p[i]) / r2 * w
            for d in range(dim):
                out[i, d] += a * (pos[j, d] - pos[i, d])
        for d in range(dim):
            out[i, d] *= dim / n0
    return out


@njit(cache=True, nogil=True)
def collision(pos, vel, nbr, count, kind, distance, restitution, dt, near):
    """Collision model of Lee et al. (2011), applied to fluid particles.

    Pairs closer than ``distance`` that approach each other lose part of their
    normal relative velocity: with n the unit vector i->j and
    v_n = (u_i - u_j).n > 0 (approaching), fluid i gets
    du_i = -(1 + e) m_j/(m_i + m_j) v_n n, where a solid neighbour has
    infinite mass (m_j/(m_i+m_j) = 1) and equal fluid masses give 1/2.
    The position follows, dr_i = dt du_i. Velocities are updated from the
    old values (Jacobi-style), so the result does not depend on the order.
    ``near`` (boolean, N): only the rows marked there can hold a pair closer than ``distance``
    (:func:`fluid_mps.neighbors.neighbour_table` marks them as it searches); an empty array: any.
    Returns the number of collisions corrected.
    """
    none = np.zeros(0, np.int64)
    return _collide(pos, vel, nbr, count, kind, distance, restitution, dt, near, none, none, 0)


@njit(cache=True, nogil=True)
def collision_of_pairs(pos, vel, nbr, count, kind, restitution, dt, ids, pairs, stride):
    """:func:`collision` on a given set of pairs instead of those closer than the distance:
    ``pairs`` sorted keys ids[i] * stride + ids[j] (from :func:`close_pairs` of an earlier
    evaluation of the same step), so that the correction is a smooth function of the positions
    and velocities (fluid_mps/switches.py). The approach test v_n > 0 is still applied."""
    return _collide(pos, vel, nbr, count, kind, 0.0, restitution, dt, np.zeros(0, np.bool_), ids, pairs, stride)


@njit(cache=True, nogil=True)
def close_pairs(pos, nbr, count, kind, distance, near, ids, stride):
    """Sorted keys ids[i] * stride + ids[j] of the pairs (fluid i, any j) closer than ``distance``:
    the pairs :func:`collision` can act on (``near`` as there)."""
    n, dim = pos.shape
    d2 = distance * distance
    every = near.size == 0
    found = 0
    for i in range(n):
        if kind[i] == FLUID and (every or near[i]):
            for c in range(count[i]):
                r2 = pair_r2(pos, i, nbr[i, c], dim)
                if r2 < d2 and r2 > 0.0:
                    found += 1
    out = np.empty(found, np.int64)
    found = 0
    for i in range(n):
        if kind[i] == FLUID and (every or near[i]):
            for c in range(count[i]):
                j = nbr[i, c]
                r2 = pair_r2(pos, i, j, dim)
                if r2 < d2 and r2 > 0.0:
                    out[found] = ids[i] * stride + ids[j]
                    found += 1
    return np.sort(out)


@njit(cache=True, nogil=True, parallel=True)
def _collide(pos, vel, nbr, count, kind, distance, restitution, dt, near, ids, pairs, stride):
    """The correction of :func:`collision`; with ``stride`` > 0 the pairs are those listed in
    ``pairs`` (:func:`collision_of_pairs`), else those closer than ``distance``."""
    n, dim = pos.shape
    dv = np.zeros((n, dim))
    d2 = distance * distance
    hits = 0
    every = near.size == 0
    listed = stride > 0
    for i in prange(n):
        if kind[i] != FLUID or not (every or near[i]):
            continue
        for c in range(count[i]):
            j = nbr[i, c]
            r2 = pair_r2(pos, i, j, dim)
            if listed:
                key = ids[i] * stride + ids[j]
                q = np.searchsorted(pairs, key)
                if q >= pairs.size or pairs[q] != key or r2 <= 0.0:
                    continue
            elif r2 >= d2 or r2 <= 0.0:
                continue
            r = np.sqrt(r2)
            vn = 0.0
            for d in range(dim):
                vn += (vel[i, d] - vel[j, d]) * (pos[j, d] - pos[i, d]) / r
            if vn <= 0.0:
                continue
            share = 0.5 if kind[j] == FLUID else 1.0
            a = (1.0 + restitution) * share * vn
            for d in range(dim):
                dv[i, d] -= a * (pos[j, d] - pos[i, d]) / r
            hits += 1
    for i in prange(n):
        for d in range(dim):
            vel[i, d] += dv[i, d]
            pos[i, d] += dt * dv[i, d]
    return hits


@njit(cache=True, nogil=True, parallel=True)
def solid_reaction(pos, p, nbr, count, re, n0, kind, use_min, volume, rows):
    """Force on each solid particle of ``rows`` from the pressure of its fluid neighbours.

    The reaction of the pair terms of eq. (3): fluid particle i of volume V = l0^D
    feels -V <grad P>_i, of which its solid neighbour j contributes
    -V D/n0 (P_i + P_j) r_ij/|r_ij|^2 W (r_ij = r_j - r_i; with use_min the term
    (P_j - P_min,i) of Koshizuka's form). Solid particle j receives minus that, summed
    over its fluid neighbours, so the fluid and the solid exchange equal and opposite
    forces (action = reaction, pair by pair). Returns (len(rows), D) forces [N/m in 2D, N in 3D].
    """
    n, dim = pos.shape
    base = np.zeros(n)
    if use_min:
        for i in prange(n):
            if kind[i] != FLUID:
                continue
            b = p[i]
            for c in range(count[i]):
                j = nbr[i, c]
                if p[j] < b:
                    b = p[j]
            base[i] = b
    out = np.zeros((rows.size, dim))
    coef = volume * dim / n0
    for q in prange(rows.size):
        j = rows[q]
        for c in range(count[j]):
            i = nbr[j, c]
            if kind[i] != FLUID:
                continue
            r2 = pair_r2(pos, i, j, dim)
            if r2 <= 0.0:
                continue
            w = weight(np.sqrt(r2), re)
            a = ((p[j] - base[i]) if use_min else (p[j] + p[i])) / r2 * w * coef
            for d in range(dim):
                out[q, d] += a * (pos[j, d] - pos[i, d])
    return out


@njit(cache=True, nogil=True)
def structure_dry(pos, nbr, count, kind, rows, normal):
    """Mask of the structure particles that are not wetted (they act as dummies).

    A structure particle of ``rows`` is wetted when a fluid neighbour lies on the
    outer side of its face, (r_j - r_i).n_i > 0, with n_i the outward face normal
    given by the interface mapping (``normal`` row q for particle rows[q]); interior
    particles (n_i = 0) are never wetted. Without normals (``normal`` has no rows)
    any fluid neighbour wets a structure particle. Returns a mask over all
    particles, True for the dry structure particles.
    """
    n, dim = pos.shape
    dry = np.zeros(n, dtype=np.bool_)
    given = normal.shape[0] > 0
    for q in range(rows.size):
        i = rows[q]
        wet = False
        for c in range(count[i]):
            j = nbr[i, c]
            if kind[j] != FLUID:
                continue
            s = 1.0
            if given:
                s = 0.0
                for d in range(dim):
                    s += (pos[j, d] - pos[i, d]) * normal[q, d]
            if s > 0.0:
                wet = True
                break
        dry[i] = not wet
    return dry


@njit(cache=True, nogil=True)
def extrapolate_dry(pos, p, nbr, count, kind, dry, re, g, rho, rows):
    """Pressure of dry structure particles from their wetted structure neighbours.

    P_i = sum_k W_ik (P_k + rho g.(r_i - r_k)) / sum_k W_ik over wetted structure
    neighbours k (the hydrostatic extrapolation that dummies get from their wall
    particle), clamped at 0; 0 where no neighbour is wetted. Only the fluid's pressure
    gradient next to a thin plate sees these values; loads use wetted particles only.
    Only the structure particles ``rows`` can be dry, so only they are visited.
    """
    dim = pos.shape[1]
    for q in range(rows.size):
        i = rows[q]
        if not dry[i]:
            continue
        sw = 0.0
        sp = 0.0
        for c in range(count[i]):
            k = nbr[i, c]
            if kind[k] != STRUCTURE or dry[k]:
                continue
            w, gr = pair_weight_along(g, pos, k, i, dim, re)  # gr = g.(r_i - r_k)
            sw += w
            sp += w * (p[k] + rho * gr)
        p[i] = max(sp / sw, 0.0) if sw > 0.0 else 0.0
