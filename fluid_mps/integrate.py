"""Per-particle updates of the MPS step (the prediction and correction of eq. 2), in numba.

They replace masked numpy expressions such as ``vel[fluid] += dt * g``, each of which
gathers and scatters the whole particle array; here one compiled pass does the work,
in parallel over particles.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .operators import FLUID


@njit(cache=True, nogil=True, parallel=True)
def predict(pos, vel, lap, kind, dt, nu, g):
    """Explicit prediction of fluid particles: u* = u + dt (nu <lap u> + g), r* = r + dt u*.

    ``lap`` is the velocity Laplacian (eqs. 5, 6) or an empty array when the
    scene is inviscid. Returns new arrays (r*, u*); solid particles are copied.
    """
    n, dim = pos.shape
    p_new = np.empty_like(pos)
    v_new = np.empty_like(vel)
    viscous = lap.shape[0] == n
    for i in prange(n):
        for d in range(dim):
            v = vel[i, d]
            x = pos[i, d]
            if kind[i] == FLUID:
                if viscous:
                    v += dt * (nu * lap[i, d] + g[d])
                else:
                    v += dt * g[d]
                x += dt * v
            v_new[i, d] = v
            p_new[i, d] = x
    return p_new, v_new


@njit(cache=True, nogil=True, parallel=True)
def correct(pos, vel, grad, kind, dt, rho):
    """Pressure correction of fluid particles, in place (eq. 2 with eq. 3):

    u' = -dt/rho <grad P>, u = u* + u', r = r* + dt u'.
    """
    n, dim = pos.shape
    for i in prange(n):
        if kind[i] != FLUID:
            continue
        for d in range(dim):
            du = -dt / rho * grad[i, d]
            vel[i, d] += du
            pos[i, d] += dt * du


@njit(cache=True, nogil=True)
def state_health(pos, vel, kind):
    """(all positions and velocities finite, largest fluid speed)."""
    n, dim = pos.shape
    finite = True
    umax2 = 0.0
    for i in range(n):
        s = 0.0
        for d in range(dim):
            if not (np.isfinite(pos[i, d]) and np.isfinite(vel[i, d])):
                finite = False
            s += vel[i, d] * vel[i, d]
        if kind[i] == FLUID and s > umax2:
            umax2 = s
    return finite, np.sqrt(umax2)


@njit(cache=True, nogil=True)
def outside(pos, kind, lower, upper):
    """Mask of fluid particles outside the box [lower, upper], and their number."""
    n, dim = pos.shape
    out = np.zeros(n, dtype=np.bool_)
    k = 0
    for i in range(n):
        if kind[i] != FLUID:
            continue
        for d in range(dim):
            if not (pos[i, d] >= lower[d] and pos[i, d] <= upper[d]):
                out[i] = True
        if out[i]:
            k += 1
    return out, k
