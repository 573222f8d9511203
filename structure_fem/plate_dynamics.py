"""Time integration of the linear plate, ``M a + C v + K u = f(t)``, on sparse matrices.

The schemes are those of :mod:`structure_fem.newmark` (same parameters, from
:func:`~structure_fem.newmark.integrator_parameters`): the generalized-alpha form of Chung &
Hulbert (1993, J. Appl. Mech. 60:371-375)::

    M a_{n+1-am} + C v_{n+1-af} + K u_{n+1-af} = f_{n+1-af},  x_{n+1-alpha} = (1 - alpha) x_{n+1} + alpha x_n
    u_{n+1} = u_n + dt v_n + dt^2 [(1/2 - beta) a_n + beta a_{n+1}]
    v_{n+1} = v_n + dt [(1 - gamma) a_n + gamma a_{n+1}]                                       (D1)

with the default ``"newmark"``: ``am = af = 0``, ``beta = 1/4``, ``gamma = 1/2`` (Newmark 1959, average
acceleration; unconditionally stable, and for ``C = 0`` and no load the energy ``1/2 v^T M v + 1/2 u^T K u``
is conserved exactly).  Written for ``u_{n+1}`` the system is linear with the matrix::

    J = (1 - am)/(beta dt^2) M + (1 - af) [gamma/(beta dt) C + K]                               (D2)

restricted to the free dofs, factorised once per ``dt`` (:func:`~structure_fem.plate.spd_lu`) and reused.
Rayleigh damping ``C = alpha1 M + alpha2 K`` (the plate's ``rayleigh``): every undamped mode keeps its
shape and decays with ``zeta = alpha1/(2 omega) + alpha2 omega/2``.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import StructureInputError
from .newmark import BeamState, SolverState, StepInfo, integrator_parameters
from .membrane import Membrane
from .plate import Plate, spd_lu

__all__ = ["PlateSolver", "PlateState"]

#: A snapshot of the plate solver: the same fields as the beam's (t, u, v, a, f_int, f_ext, step).
PlateState = BeamState


class PlateSolver(SolverState):
    """Time stepper of a :class:`~structure_fem.plate.Plate` or of its
    :class:`~structure_fem.membrane.Membrane` (the beam solver's API, linear only).

    ``load`` of :meth:`advance` and :meth:`set_initial`: ``None``, a nodal force vector (ndof,)
    (e.g. ``plate.pressure_load(q)``) held over the step, or a callable ``f(t) -> (ndof,)``
    evaluated at the end of the step.
    """

    def __init__(self, plate: Plate, scheme="newmark", beta=0.25, gamma=0.5, rho_inf=0.9, alpha=-0.05,
                 t0=0.0):
        if not isinstance(plate, (Plate, Membrane)):
            raise StructureInputError("plate", "must be a structure_fem.Plate or Membrane")
        self.plate = plate
        self.scheme = scheme
        self.beta, self.gamma, self.am, self.af = integrator_parameters(scheme, beta, gamma, rho_inf, alpha)
        z = np.zeros(plate.ndof)
        self._s = PlateState(float(t0), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), 0)
        f = plate.free_dofs
        self._Mf = plate.reduced(plate.M).tocsc()
        self._Cf = plate.reduced(plate.C).tocsc()
        self._Kf = plate.reduced(plate.K).tocsc()
        self._free = f
        self._lu = {}
        self.last = StepInfo(0, 0.0, 0.0, float(t0))

    @property
    def ndof(self) -> int:
        return self.plate.ndof

    # the beam's set_initial on a sparse linear system (the same contract, so the same first lines)
    def set_initial(self, u=None, v=None, load=None) -> None:
        """Initial displacement / velocity (ndof,; zeroed on the fixed dofs) and the consistent initial
        acceleration ``M a0 = f(t0) - C v0 - K u0``."""
        p, s = self.plate, self._s
        for key, val in (("u", u), ("v", v)):
            if val is not None:
                arr = p._check_vector(key, val).copy()
                arr[p.fixed_dofs] = 0.0
                setattr(s, key, arr)
        f_ext = self._external(load, s.t)
        f_int = p.K @ s.u
        rhs = (f_ext - f_int - p.C @ s.v)[self._free]
        s.a = np.zeros(p.ndof)
        s.a[self._free] = spd_lu(self._Mf).solve(rhs)
        s.f_int, s.f_ext = f_int, f_ext

    def _external(self, load, t):
        p = self.plate
        if load is None:
            return np.zeros(p.ndof)
        F = load(t) if callable(load) else load
        F = np.asarray(F, dtype=float).reshape(-1)
        if F.shape != (p.ndof,):
            raise StructureInputError("load", f"must give {p.ndof} nodal forces, got {F.shape[0]}")
        if not np.all(np.isfinite(F)):
            raise StructureInputError("load", f"non-finite nodal forces at t = {t:.6g}")
        return F

    # ------------------------------------------------------------------ stepping
    def _factor(self, dt):
        if dt not in self._lu:
            beta, gamma, am, af = self.beta, self.gamma, self.am, self.af
            J = ((1 - am) / (beta * dt * dt)) * self._Mf + (1 - af) * ((gamma / (beta * dt)) * self._Cf + self._Kf)
            if len(self._lu) > 8:
                self._lu.clear()
            self._lu[dt] = spd_lu(J)
        return self._lu[dt]

    def advance(self, dt: float, load=None) -> StepInfo:
        """One step ``dt`` under ``load`` (at ``t + dt``; the alpha schemes blend it with the previous
        step's load), by one solve with (D2)."""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise StructureInputError("dt", f"must be a number, got {dt!r}") from None
        if not (dt > 0.0 and math.isfinite(dt)):
            raise StructureInputError("dt", f"must be positive and finite, got {dt}")
        p, s = self.plate, self._s
        beta, gamma, am, af = self.beta, self.gamma, self.am, self.af
        t1 = s.t + dt
        f_ext = self._external(load, t1)
        fr = self._free
        u0, v0, a0 = s.u[fr], s.v[fr], s.a[fr]
        # residual of (D1) at the predictor u = u_n, then the exact linear correction
        a = -(0.5 / beta - 1.0) * a0 - v0 / (beta * dt)
        v = v0 + dt * ((1.0 - gamma) * a0 + gamma * a)
        r = (self._Mf @ ((1 - am) * a + am * a0)
             + (1 - af) * (self._Cf @ v + s.f_int[fr] - f_ext[fr])
             + af * (self._Cf @ v0 + s.f_int[fr] - s.f_ext[fr]))
        du = self._factor(dt).solve(r)
        u = np.zeros(p.ndof)
        u[fr] = u0 - du
        uf = u[fr]
        a_new = np.zeros(p.ndof)
        v_new = np.zeros(p.ndof)
        a_new[fr] = (uf - u0 - dt * v0) / (beta * dt * dt) - (0.5 / beta - 1.0) * a0
        v_new[fr] = v0 + dt * ((1.0 - gamma) * a0 + gamma * a_new[fr])
        for name, arr in (("displacement", u), ("velocity", v_new)):
            if not np.all(np.isfinite(arr)):
                raise StructureInputError("dt", f"non-finite {name} at t = {t1:.6g}")
        self._s = PlateState(t1, u, v_new, a_new, p.K @ u, f_ext, s.step + 1)
        self.last = StepInfo(1, 0.0, 0.0, t1)
        return self.last

    # ------------------------------------------------------------------ outputs
    def deflections(self) -> np.ndarray:
        """``w`` at the nodes (n_nodes,)."""
        return self._s.u[0::3].copy()

    def rotations(self) -> np.ndarray:
        """``(theta_x, theta_y)`` at the nodes (n_nodes, 2)."""
        return self._s.u.reshape(-1, 3)[:, 1:].copy()

    def velocities(self) -> np.ndarray:
        """``dw/dt`` at the nodes."""
        return self._s.v[0::3].copy()

    def kinetic_energy(self) -> float:
        return self.plate.kinetic_energy(self._s.v)

    def strain_energy(self) -> float:
        return self.plate.strain_energy(self._s.u)

    def total_energy(self) -> float:
        return self.kinetic_energy() + self.strain_energy()
