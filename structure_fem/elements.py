"""Element routines of the 2D beam: linear Euler-Bernoulli and co-rotational.

Degrees of freedom of a node: ``(u_x, u_y, theta)`` in the global frame (``theta``
counter-clockwise, the rotation *increment* from the undeformed configuration).  An element
joins nodes ``a`` and ``b``; its 6 degrees of freedom are ``(u_xa, u_ya, theta_a, u_xb,
u_yb, theta_b)``.

Linear element (small displacements)
------------------------------------
Axial bar plus Hermite-cubic Euler-Bernoulli bending in the local frame (x along the
element), rotated to the global frame, ``K = T^T K_l T`` with ``T = diag(R, R)`` and
``R = [[c, s, 0], [-s, c, 0], [0, 0, 1]]`` (e.g. Cook, Malkus, Plesha & Witt 2002, ch. 2;
Przemieniecki 1968)::

    K_l = EA/L [[1, -1], [-1, 1]]                      on (u_a, u_b)
        + EI/L^3 [[ 12,   6L,  -12,   6L ],
                  [ 6L,  4L^2, -6L,  2L^2],
                  [-12,  -6L,   12,  -6L ],
                  [ 6L,  2L^2, -6L,  4L^2]]            on (w_a, theta_a, w_b, theta_b)

Consistent mass (same shape functions, rotary inertia neglected)::

    M_l = m L/6 [[2, 1], [1, 2]]                        on (u_a, u_b)
        + m L/420 [[156,  22L,   54,  -13L ],
                   [22L,  4L^2,  13L, -3L^2],
                   [54,   13L,  156,  -22L ],
                   [-13L, -3L^2, -22L, 4L^2]]           on (w_a, theta_a, w_b, theta_b)

Co-rotational element (large rotations, small strains)
------------------------------------------------------
Crisfield (1991), *Non-linear Finite Element Analysis of Solids and Structures*, vol. 1,
ch. 7 (the 2D co-rotational Euler-Bernoulli beam with its consistent tangent); the same
element in Battini (2002, PhD thesis KTH, ch. 2).  Equation labels below are ours.  With the
current chord ``x_b + u_b - x_a - u_a = l_n (c, s)`` at angle ``beta``, undeformed length
``L0`` and angle ``beta0``, the local deformations are::

    u_l      = l_n - L0 = (l_n^2 - L0^2) / (l_n + L0)                 (C1)
    theta_la = theta_a - (beta - beta0),  theta_lb = theta_b - (beta - beta0)

where the chord rotation ``beta - beta0`` (known mod 2 pi) is taken on the branch nearest
the mean nodal rotation ``(theta_a + theta_b)/2``: the rigid rotation may be arbitrary (a full
circle, several turns), the local rotations must stay small, and a single node cannot slip
by 2 pi against its neighbours at no cost (as it could if each local rotation were wrapped
separately).  Local forces of a linear Euler-Bernoulli element::

    N  = EA/L0 u_l,     [M_a, M_b] = EI/L0 [[4, 2], [2, 4]] [theta_la, theta_lb]

Internal force ``f = B^T [N, M_a, M_b]`` (C2) with::

    r = [-c, -s, 0, c, s, 0],      z = [s, -c, 0, -s, c, 0]
    B = [ r ;  -z/l_n + e3 ;  -z/l_n + e6 ]

and the consistent (symmetric) tangent (C3)::

    K_t = B^T D_l B + N/l_n z z^T + (M_a + M_b)/l_n^2 (r z^T + z r^T),
    D_l = diag(EA/L0, EI/L0 [[4, 2], [2, 4]]).

``B^T D_l B`` is the *material* part used by the Rayleigh damping (see :mod:`.beam`).
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import njit

__all__ = [
    "linear_stiffness_local", "consistent_mass_local", "rotation_matrix",
    "linear_element_global", "corot_element", "corot_assemble", "corot_local_forces",
]


# --------------------------------------------------------------------------- linear
def linear_stiffness_local(EA: float, EI: float, L: float) -> np.ndarray:
    """Local 6x6 stiffness of the bar + Euler-Bernoulli element (module docstring)."""
    k = np.zeros((6, 6))
    a = EA / L
    k[np.ix_([0, 3], [0, 3])] = a * np.array([[1.0, -1.0], [-1.0, 1.0]])
    b = EI / L**3
    kb = b * np.array([[12.0, 6 * L, -12.0, 6 * L],
                       [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                       [-12.0, -6 * L, 12.0, -6 * L],
                       [6 * L, 2 * L**2, -6 * L, 4 * L**2]])
    k[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = kb
    return k


def consistent_mass_local(m: float, L: float) -> np.ndarray:
    """Local 6x6 consistent mass of the element, ``m`` = mass per unit length."""
    M = np.zeros((6, 6))
    M[np.ix_([0, 3], [0, 3])] = m * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    mb = m * L / 420.0 * np.array([[156.0, 22 * L, 54.0, -13 * L],
                                   [22 * L, 4 * L**2, 13 * L, -3 * L**2],
                                   [54.0, 13 * L, 156.0, -22 * L],
                                   [-13 * L, -3 * L**2, -22 * L, 4 * L**2]])
    M[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = mb
    return M


def rotation_matrix(beta: float) -> np.ndarray:
    """``T = diag(R, R)``, local = T @ global, for an element at angle ``beta`` from +x."""
    c, s = math.cos(beta), math.sin(beta)
    R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.zeros((6, 6))
    T[:3, :3] = R
    T[3:, 3:] = R
    return T


def linear_element_global(EA: float, EI: float, m: float, L: float, beta: float):
    """Global stiffness and consistent mass, ``K = T^T K_l T``, ``M = T^T M_l T``."""
    T = rotation_matrix(beta)
    return (T.T @ linear_stiffness_local(EA, EI, L) @ T,
            T.T @ consistent_mass_local(m, L) @ T)


# --------------------------------------------------------------------------- corotational
@njit
def _wrap(a):
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit
def corot_element(dx0, dy0, L0, beta0, ue, EA, EI, mode):
    """One co-rotational element, eqs. (C1)-(C3) (Crisfield 1991, vol. 1, ch. 7).

    Parameters
    ----------
    dx0, dy0 : undeformed chord ``x_b - x_a``; ``L0``, ``beta0`` its length and angle.
    ue : (6,) element displacements ``(u_xa, u_ya, th_a, u_xb, u_yb, th_b)``.
    EA, EI : axial and bending stiffness.
    mode : 0 -> force only; 1 -> force and consistent tangent ``K_t``;
           2 -> force and material tangent ``B^T D_l B`` only.

    Returns
    -------
    f : (6,) internal force, K : (6, 6) tangent (zeros for mode 0),
    q : (3,) local forces ``(N, M_a, M_b)``, d : (3,) local deformations.
    """
    dx = dx0 + ue[3] - ue[0]
    dy = dy0 + ue[4] - ue[1]
    ln = math.sqrt(dx * dx + dy * dy)
    c = dx / ln
    s = dy / ln
    beta = math.atan2(dy, dx)
    # rigid rotation of the chord, on the branch (mod 2 pi) nearest the mean nodal rotation
    tm = 0.5 * (ue[2] + ue[5])
    alpha = tm + _wrap(beta - beta0 - tm)
    ul = (ln * ln - L0 * L0) / (ln + L0)       # (C1), free of cancellation
    tha = ue[2] - alpha
    thb = ue[5] - alpha
    k_ax = EA / L0
    k_b = EI / L0
    N = k_ax * ul
    Ma = k_b * (4.0 * tha + 2.0 * thb)
    Mb = k_b * (2.0 * tha + 4.0 * thb)

    r = np.empty(6)
    z = np.empty(6)
    r[0] = -c; r[1] = -s; r[2] = 0.0; r[3] = c; r[4] = s; r[5] = 0.0
    z[0] = s; z[1] = -c; z[2] = 0.0; z[3] = -s; z[4] = c; z[5] = 0.0
    B = np.empty((3, 6))
    for j in range(6):
        B[0, j] = r[j]
        B[1, j] = -z[j] / ln
        B[2, j] = -z[j] / ln
    B[1, 2] += 1.0
    B[2, 5] += 1.0

    f = np.empty(6)
    for j in range(6):
        f[j] = B[0, j] * N + B[1, j] * Ma + B[2, j] * Mb

    K = np.zeros((6, 6))
    if mode != 0:
        for i in range(6):
            # D_l B, column i of B^T D_l B
            d0 = k_ax * B[0, i]
            d1 = k_b * (4.0 * B[1, i] + 2.0 * B[2, i])
            d2 = k_b * (2.0 * B[1, i] + 4.0 * B[2, i])
            for j in range(6):
                K[j, i] = B[0, j] * d0 + B[1, j] * d1 + B[2, j] * d2
        if mode == 1:
            g1 = N / ln
            g2 = (Ma + Mb) / (ln * ln)
            for i in range(6):
                for j in range(6):
                    K[i, j] += g1 * z[i] * z[j] + g2 * (r[i] * z[j] + z[i] * r[j])
    q = np.empty(3)
    q[0] = N; q[1] = Ma; q[2] = Mb
    d = np.empty(3)
    d[0] = ul; d[1] = tha; d[2] = thb
    return f, K, q, d


@njit
def corot_assemble(X0, u, L0, beta0, EA, EI, mode, fint, band, ku):
    """Assemble the co-rotational internal force (and tangent) of the whole beam.

    ``fint`` (ndof,) and ``band`` (compact band storage, ``A[i, j] = band[ku + i - j, j]``)
    are overwritten.  Element ``e`` joins nodes ``e`` and ``e + 1``.  Returns the strain
    energy ``sum 1/2 (N u_l + M_a th_a + M_b th_b)``.
    """
    ne = L0.shape[0]
    fint[:] = 0.0
    if mode != 0:
        band[:, :] = 0.0
    ue = np.empty(6)
    energy = 0.0
    for e in range(ne):
        i0 = 3 * e
        for k in range(6):
            ue[k] = u[i0 + k]
        dx0 = X0[e + 1, 0] - X0[e, 0]
        dy0 = X0[e + 1, 1] - X0[e, 1]
        f, K, q, d = corot_element(dx0, dy0, L0[e], beta0[e], ue, EA[e], EI[e], mode)
        energy += 0.5 * (q[0] * d[0] + q[1] * d[1] + q[2] * d[2])
        for k in range(6):
            fint[i0 + k] += f[k]
        if mode != 0:
            for a in range(6):
                for b in range(6):
                    band[ku + a - b, i0 + b] += K[a, b]
    return energy


@njit
def corot_local_forces(X0, u, L0, beta0, EA, EI):
    """Local forces ``(N, M_a, M_b)`` of every element, shape (ne, 3)."""
    ne = L0.shape[0]
    out = np.empty((ne, 3))
    ue = np.empty(6)
    for e in range(ne):
        for k in range(6):
            ue[k] = u[3 * e + k]
        f, K, q, d = corot_element(X0[e + 1, 0] - X0[e, 0], X0[e + 1, 1] - X0[e, 1],
                                   L0[e], beta0[e], ue, EA[e], EI[e], 0)
        out[e, 0] = q[0]; out[e, 1] = q[1]; out[e, 2] = q[2]
    return out
