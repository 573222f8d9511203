"""Loads on the beam: consistent nodal forces, follower pressure, prescribed loads.

All nodal force vectors have the layout of the displacement vector, ``(F_x, F_y, M)`` per
node, root first (length ``3 n_nodes``).  Forces are per unit width.

Pressure on the faces (follower load)
-------------------------------------
Faces are named relative to the direction root -> tip: the *left* face is on the side of
``n_left = direction`` turned +90 degrees.  A pressure ``p`` acts against the outward normal
of its face, so the net transverse load per unit length, along the element's current left
normal, is ``q = p_right - p_left``.  Pressure normal to a face passes through the centre
line, so it has no distributed moment; face lengths are taken equal to the centre-line
(chord) length (thin-plate approximation, error O(h kappa)).

With nodal values ``q_a, q_b`` interpolated linearly on an element whose current chord is
``d = x_b - x_a`` (``P d`` = ``d`` turned +90 degrees, ``|P d| = |d|``), the work-consistent
nodal forces of the Hermite element are (e.g. Cook, Malkus, Plesha & Witt 2002)::

    F_a = (7 q_a + 3 q_b)/20 P d,    M_a =  (3 q_a + 2 q_b)/60 |d|^2
    F_b = (3 q_a + 7 q_b)/20 P d,    M_b = -(2 q_a + 3 q_b)/60 |d|^2            (L1)

They reproduce exactly the resultant force ``int q P d/|d| ds`` and its moment about any
point, on the current (chord) geometry.  Evaluated on the current positions they *follow*
the deformation; their derivative gives the (unsymmetric) load stiffness ``K_L = -dF/du``
used in the Newton Jacobian (cf. Hibbitt 1979, "Some follower forces and load stiffness")::

    dF_a/dx_b = -dF_a/dx_a = (7 q_a + 3 q_b)/20 P,   dM_a/dx_b = -dM_a/dx_a = 2 k_a d^T  (L2)

The free end (face of height ``h`` normal to the tip tangent ``t = (cos phi, sin phi)``,
``phi`` = absolute tip rotation) carries ``F_tip = -p_end h t``.

Point samples (e.g. boundary particles of the fluid) at reference arc length ``s`` with
tributary length ``ds``: the point force ``f n`` at ``xi`` in its element goes to the nodes
with the Hermite functions ``N1 = 1 - 3 xi^2 + 2 xi^3``, ``N3 = 3 xi^2 - 2 xi^3`` for the
forces and ``l xi (1 - xi)^2``, ``-l xi^2 (1 - xi)`` for the moments, which again conserves
force and moment exactly.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import StructureInputError, finite_number, finite_vector2

__all__ = [
    "pressure_nodal_forces", "pressure_load_stiffness", "sample_pressure_nodal_forces",
    "distributed_load_nodal_forces", "resultant", "ramp",
    "Load", "TipForce", "TipMoment", "UniformPressure", "FacePressure", "SamplePressure",
    "Gravity", "NodalForces", "LoadSum", "as_load",
]

_P = np.array([[0.0, -1.0], [1.0, 0.0]])      # turn by +90 degrees


def ramp(t: float, ramp_time: float) -> float:
    """Linear ramp ``min(t / ramp_time, 1)`` (1 for ``ramp_time <= 0`` or ``t = inf``)."""
    if ramp_time <= 0.0 or not math.isfinite(t):
        return 1.0
    return min(max(t / ramp_time, 0.0), 1.0)


def _nodal_values(key, p, nn):
    a = np.asarray(p, dtype=float)
    if a.ndim == 0:
        a = np.full(nn, float(a))
    if a.shape != (nn,):
        raise StructureInputError(key, f"expected a scalar or {nn} nodal values, got shape "
                                  f"{a.shape}")
    if not np.all(np.isfinite(a)):
        raise StructureInputError(key, "contains non-finite values")
    return a


# --------------------------------------------------------------------------- plain functions
def pressure_nodal_forces(x, p_left=0.0, p_right=0.0, p_end=0.0, thickness=0.0,
                          tip_angle=None):
    """Consistent nodal forces (L1) of face pressures on a beam with nodes ``x`` (nn, 2).

    ``p_left``, ``p_right``: nodal pressures (scalar or (nn,)) on the left / right face,
    linear between nodes.  ``p_end``: uniform pressure on the free end face of height
    ``thickness`` whose normal is at absolute angle ``tip_angle`` [rad] (default: direction
    of the last element).  Returns (3 nn,).
    """
    x = np.asarray(x, dtype=float)
    nn = x.shape[0]
    q = _nodal_values("p_right", p_right, nn) - _nodal_values("p_left", p_left, nn)
    d = x[1:] - x[:-1]
    Pd = np.stack([-d[:, 1], d[:, 0]], axis=1)
    l2 = np.einsum("ij,ij->i", d, d)
    qa, qb = q[:-1], q[1:]
    F = np.zeros((nn, 3))
    F[:-1, :2] += ((7 * qa + 3 * qb) / 20)[:, None] * Pd
    F[1:, :2] += ((3 * qa + 7 * qb) / 20)[:, None] * Pd
    F[:-1, 2] += (3 * qa + 2 * qb) / 60 * l2
    F[1:, 2] -= (2 * qa + 3 * qb) / 60 * l2
    p_end = finite_number("p_end", p_end)
    if p_end != 0.0:
        phi = math.atan2(d[-1, 1], d[-1, 0]) if tip_angle is None else float(tip_angle)
        F[-1, :2] -= p_end * thickness * np.array([math.cos(phi), math.sin(phi)])
    return F.reshape(-1)


def pressure_load_stiffness(x, p_left=0.0, p_right=0.0, p_end=0.0, thickness=0.0,
                            tip_angle=None):
    """Element load stiffness ``K_L = -dF/du`` (ne, 6, 6) of :func:`pressure_nodal_forces`
    with respect to the element dofs (eq. L2).  With ``tip_angle=None`` the end force
    is taken as not depending on the tip rotation."""
    x = np.asarray(x, dtype=float)
    nn = x.shape[0]
    q = _nodal_values("p_right", p_right, nn) - _nodal_values("p_left", p_left, nn)
    d = x[1:] - x[:-1]
    qa, qb = q[:-1], q[1:]
    ca = (7 * qa + 3 * qb) / 20
    cb = (3 * qa + 7 * qb) / 20
    ka = (3 * qa + 2 * qb) / 60
    kb = -(2 * qa + 3 * qb) / 60
    ne = nn - 1
    dF = np.zeros((ne, 6, 6))        # dF/du
    for row, c in ((0, ca), (3, cb)):
        blk = c[:, None, None] * _P[None]
        dF[:, row:row + 2, 3:5] += blk
        dF[:, row:row + 2, 0:2] -= blk
    for row, k in ((2, ka), (5, kb)):
        g = 2.0 * k[:, None] * d
        dF[:, row, 3:5] += g
        dF[:, row, 0:2] -= g
    p_end = finite_number("p_end", p_end)
    if p_end != 0.0 and tip_angle is not None:
        phi = float(tip_angle)
        dF[-1, 3:5, 5] += -p_end * thickness * np.array([-math.sin(phi), math.cos(phi)])
    return -dF


def sample_pressure_nodal_forces(x, s_nodes, face, s, p, ds):
    """Consistent nodal forces of pressure samples on one face.

    ``x``: current nodes (nn, 2); ``s_nodes``: their reference arc length (nn,);
    ``face``: ``"left"`` or ``"right"``; ``s``, ``p``, ``ds``: sample reference arc length,
    pressure and tributary (current) length, each (ns,).  Returns (3 nn,).
    """
    if face not in ("left", "right"):
        raise StructureInputError("face", f"must be 'left' or 'right', got {face!r}")
    x = np.asarray(x, dtype=float)
    s_nodes = np.asarray(s_nodes, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    p = np.broadcast_to(np.asarray(p, dtype=float), s.shape)
    ds = np.broadcast_to(np.asarray(ds, dtype=float), s.shape)
    for key, a in (("s", s), ("p", p), ("ds", ds)):
        if not np.all(np.isfinite(a)):
            raise StructureInputError(key, "contains non-finite values")
    nn = x.shape[0]
    ne = nn - 1
    e = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, ne - 1)
    xi = np.clip((s - s_nodes[e]) / (s_nodes[e + 1] - s_nodes[e]), 0.0, 1.0)
    d = x[e + 1] - x[e]
    ln = np.hypot(d[:, 0], d[:, 1])
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / ln[:, None]
    f = (1.0 if face == "right" else -1.0) * p * ds     # along n_left
    N1 = 1 - 3 * xi**2 + 2 * xi**3
    N3 = 3 * xi**2 - 2 * xi**3
    F = np.zeros((nn, 3))
    np.add.at(F[:, 0], e, N1 * f * n[:, 0])
    np.add.at(F[:, 1], e, N1 * f * n[:, 1])
    np.add.at(F[:, 0], e + 1, N3 * f * n[:, 0])
    np.add.at(F[:, 1], e + 1, N3 * f * n[:, 1])
    np.add.at(F[:, 2], e, ln * xi * (1 - xi) ** 2 * f)
    np.add.at(F[:, 2], e + 1, -ln * xi**2 * (1 - xi) * f)
    return F.reshape(-1)


def distributed_load_nodal_forces(x, L0, w):
    """Consistent nodal forces of a fixed-direction load ``w`` (2,) per unit *reference*
    length (e.g. gravity ``rho A g``) on the current chords: ``F_a = F_b = w L0/2``,
    ``M_a = -M_b = (P d . w) L0/12``.  Also returns the load stiffness (ne, 6, 6)."""
    x = np.asarray(x, dtype=float)
    w = np.asarray(w, dtype=float)
    d = x[1:] - x[:-1]
    nn = x.shape[0]
    F = np.zeros((nn, 3))
    F[:-1, :2] += 0.5 * L0[:, None] * w[None]
    F[1:, :2] += 0.5 * L0[:, None] * w[None]
    m = (-d[:, 1] * w[0] + d[:, 0] * w[1]) * L0 / 12.0
    F[:-1, 2] += m
    F[1:, 2] -= m
    g = (L0 / 12.0)[:, None] * np.array([w[1], -w[0]])[None]     # dm/dd
    dF = np.zeros((nn - 1, 6, 6))
    dF[:, 2, 3:5] += g
    dF[:, 2, 0:2] -= g
    dF[:, 5, 3:5] -= g
    dF[:, 5, 0:2] += g
    return F.reshape(-1), -dF


def resultant(x, F, about=(0.0, 0.0)):
    """Total force (2,) and moment about ``about`` of nodal forces ``F`` at nodes ``x``."""
    x = np.asarray(x, dtype=float)
    F = np.asarray(F, dtype=float).reshape(-1, 3)
    r = x - np.asarray(about, dtype=float)[None]
    return F[:, :2].sum(axis=0), float(np.sum(r[:, 0] * F[:, 1] - r[:, 1] * F[:, 0])
                                       + F[:, 2].sum())


# --------------------------------------------------------------------------- load objects
class Load:
    """A load on a :class:`~structure_fem.beam.Beam`.

    Subclasses implement ``vector(t, beam, x, theta)`` -> (ndof,) nodal forces at time
    ``t`` for the load geometry ``x`` (nn, 2), ``theta`` (nn,) (current configuration for
    the co-rotational beam, undeformed for the linear one) and optionally
    ``stiffness(t, beam, x, theta)`` -> (ne, 6, 6) element load stiffness ``-dF/du`` or
    ``None`` (a load that does not depend on the deformation).  Loads add with ``+``.
    """

    def vector(self, t, beam, x, theta):  # pragma: no cover - interface
        raise NotImplementedError

    def stiffness(self, t, beam, x, theta):
        return None

    def __add__(self, other):
        return LoadSum([self, as_load(other)])

    __radd__ = __add__


class LoadSum(Load):
    def __init__(self, loads):
        self.loads = []
        for ld in loads:
            self.loads.extend(ld.loads if isinstance(ld, LoadSum) else [ld])

    def vector(self, t, beam, x, theta):
        return sum(ld.vector(t, beam, x, theta) for ld in self.loads)

    def stiffness(self, t, beam, x, theta):
        ks = [k for k in (ld.stiffness(t, beam, x, theta) for ld in self.loads)
              if k is not None]
        return sum(ks) if ks else None


class NodalForces(Load):
    """A given nodal force vector (ndof,), optionally scaled by a ramp."""

    def __init__(self, F, ramp_time=0.0):
        self.F = np.asarray(F, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.F)):
            raise StructureInputError("load", "nodal force vector contains non-finite values")
        self.ramp_time = float(ramp_time)

    def vector(self, t, beam, x, theta):
        if self.F.shape != (beam.ndof,):
            raise StructureInputError("load", f"nodal force vector must have {beam.ndof} "
                                      f"entries, got {self.F.shape[0]}")
        return ramp(t, self.ramp_time) * self.F


class _TipLoad(Load):
    """A load of fixed direction on the tip node's degrees of freedom ``_DOFS``, ramped:
    ``F(t) = value * min(t/ramp_time, 1)``."""

    _DOFS: slice | int  # set by each subclass

    def _set(self, value, ramp_time):
        self._value = value
        self.ramp_time = float(ramp_time)

    def vector(self, t, beam, x, theta):
        F = np.zeros(beam.ndof)
        F[self._DOFS] = ramp(t, self.ramp_time) * self._value
        return F


class TipForce(_TipLoad):
    """Force of fixed direction at the tip node, ``F(t) = force * min(t/ramp_time, 1)``."""

    _DOFS = slice(-3, -1)

    def __init__(self, force, ramp_time=0.0):
        self.force = finite_vector2("tip_force", force)
        self._set(self.force, ramp_time)


class TipMoment(_TipLoad):
    """Moment (counter-clockwise positive) at the tip node."""

    _DOFS = -1

    def __init__(self, moment, ramp_time=0.0):
        self.moment = finite_number("tip_moment", moment)
        self._set(self.moment, ramp_time)


class FacePressure(Load):
    """Nodal pressures on the left / right faces and a pressure on the free end (follower).

    ``p_left``, ``p_right``: scalar or (nn,) per-node values; ``p_end``: scalar.  With
    ``follower=False`` the load acts on the undeformed geometry.
    """

    def __init__(self, p_left=0.0, p_right=0.0, p_end=0.0, follower=True, ramp_time=0.0):
        self.p_left = np.asarray(p_left, dtype=float)
        self.p_right = np.asarray(p_right, dtype=float)
        self.p_end = finite_number("p_end", p_end)
        for key, a in (("p_left", self.p_left), ("p_right", self.p_right)):
            if not np.all(np.isfinite(a)):
                raise StructureInputError(key, "contains non-finite values")
        self.follower = bool(follower)
        self.ramp_time = float(ramp_time)

    def _geom(self, beam, x, theta):
        if self.follower:
            return x, beam.angle0 + theta[-1]
        return beam.X0, beam.angle0

    def vector(self, t, beam, x, theta):
        xg, phi = self._geom(beam, x, theta)
        return ramp(t, self.ramp_time) * pressure_nodal_forces(
            xg, self.p_left, self.p_right, self.p_end, beam.thickness, phi)

    def stiffness(self, t, beam, x, theta):
        if not self.follower:
            return None
        xg, phi = self._geom(beam, x, theta)
        return ramp(t, self.ramp_time) * pressure_load_stiffness(
            xg, self.p_left, self.p_right, self.p_end, beam.thickness, phi)


class UniformPressure(FacePressure):
    """Uniform pressure ``p`` on the ``"left"`` or ``"right"`` face (follower)."""

    def __init__(self, p, face="left", follower=True, ramp_time=0.0):
        p = finite_number("pressure", p)
        if face not in ("left", "right"):
            raise StructureInputError("face", f"must be 'left' or 'right', got {face!r}")
        self.face = face
        super().__init__(p_left=p if face == "left" else 0.0,
                         p_right=p if face == "right" else 0.0,
                         follower=follower, ramp_time=ramp_time)


class SamplePressure(Load):
    """Pressure samples on a face (see :func:`sample_pressure_nodal_forces`); follower,
    without load stiffness (Newton then converges linearly in the load's share)."""

    def __init__(self, face, s, p, ds, follower=True):
        if face not in ("left", "right"):
            raise StructureInputError("face", f"must be 'left' or 'right', got {face!r}")
        self.face, self.s, self.p, self.ds = face, s, p, ds
        self.follower = bool(follower)

    def vector(self, t, beam, x, theta):
        xg = x if self.follower else beam.X0
        return sample_pressure_nodal_forces(xg, beam.s, self.face, self.s, self.p, self.ds)


class Gravity(Load):
    """Self weight ``rho A g`` per unit reference length, fixed direction."""

    def __init__(self, g=(0.0, -9.81), ramp_time=0.0):
        self.g = finite_vector2("gravity", g)
        self.ramp_time = float(ramp_time)

    def vector(self, t, beam, x, theta):
        F, _ = distributed_load_nodal_forces(x, beam.L0, beam.mass_per_length * self.g)
        return ramp(t, self.ramp_time) * F

    def stiffness(self, t, beam, x, theta):
        _, K = distributed_load_nodal_forces(x, beam.L0, beam.mass_per_length * self.g)
        return ramp(t, self.ramp_time) * K


class _CallableLoad(Load):
    """Wraps ``f(t, x, theta) -> (ndof,)`` (evaluated at every Newton iterate)."""

    def __init__(self, fn):
        self.fn = fn

    def vector(self, t, beam, x, theta):
        return np.asarray(self.fn(t, x, theta), dtype=float).reshape(-1)


def as_load(load):
    """``None`` | ndarray (ndof,) | :class:`Load` | callable ``f(t, x, theta)`` -> Load."""
    if load is None:
        return None
    if isinstance(load, Load):
        return load
    if callable(load):
        return _CallableLoad(load)
    return NodalForces(load)
