"""Time integration of ``M a + C v + f_int(u) = f_ext(u, t)`` and the stepper API.

Schemes (one code path, the generalized-alpha form of Chung & Hulbert 1993)::

    M a_{n+1-am} + C v_{n+1-af} + f_int_{n+1-af} = f_ext_{n+1-af},
    x_{n+1-alpha} = (1 - alpha) x_{n+1} + alpha x_n                                  (G1)
    u_{n+1} = u_n + dt v_n + dt^2 [(1/2 - beta) a_n + beta a_{n+1}]
    v_{n+1} = v_n + dt [(1 - gamma) a_n + gamma a_{n+1}]                            (N1)

* ``"newmark"`` (default): ``am = af = 0``, ``beta = 1/4``, ``gamma = 1/2`` (Newmark 1959,
  average acceleration; Zhang, Zou & Wan 2017 eqs. 13-14, docs/method.md).  Unconditionally stable and energy
  conserving for linear undamped systems.
* ``"generalized-alpha"``: spectral radius at infinity ``rho_inf`` in [0, 1];
  ``am = (2 rho - 1)/(rho + 1)``, ``af = rho/(rho + 1)``, ``gamma = 1/2 - am + af``,
  ``beta = (1 - am + af)^2/4`` (Chung & Hulbert 1993, J. Appl. Mech. 60:371-375).
* ``"hht"``: Hilber, Hughes & Taylor (1977) with ``alpha`` in [-1/3, 0]: ``am = 0``,
  ``af = -alpha``, ``gamma = (1 - 2 alpha)/2``, ``beta = (1 - alpha)^2/4``.

For the non-linear (co-rotational) beam the internal and external forces are averaged, not
evaluated at averaged displacements (the usual non-linear extension, e.g. Erlicher, Bonaventura
& Bursi 2002).  With the Newmark relations (N1) written for ``u_{n+1}``::

    a(u) = (u - u_n - dt v_n)/(beta dt^2) - (1/(2 beta) - 1) a_n
    v(u) = v_n + dt [(1 - gamma) a_n + gamma a(u)]

the residual of (G1) is solved by Newton-Raphson with the exact Jacobian::

    J = (1 - am)/(beta dt^2) M + (1 - af) [gamma/(beta dt) C + K_t(u) + K_L(u)]       (G2)

(``K_L`` = load stiffness of follower loads).  Convergence: ``|r| <= tol * ref`` with
``ref`` the largest of the norms of the inertia, damping, internal and external force terms
(and of ``EI/L^2``, the force scale of the beam), or a displacement correction below
``1e-13 L``.  Failure to converge in ``max_iter`` iterations, or a non-finite residual,
raises :class:`~structure_fem.errors.NewtonDivergence` naming the step and the time.
The linear beam is solved with one factorised solve per step (cached per ``dt``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import assembly as asm
from .beam import Beam
from .errors import NewtonDivergence, StructureInputError
from .loads import as_load

__all__ = ["BeamSolver", "BeamState", "StepInfo", "integrator_parameters"]


@dataclass
class BeamState:
    """A snapshot of the solver (copies): time, displacement, velocity, acceleration, the
    internal and external forces at that time (needed by the alpha schemes) and the step
    count."""

    t: float
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    f_int: np.ndarray
    f_ext: np.ndarray
    step: int = 0

    def copy(self) -> "BeamState":
        return BeamState(self.t, self.u.copy(), self.v.copy(), self.a.copy(),
                         self.f_int.copy(), self.f_ext.copy(), self.step)


@dataclass
class StepInfo:
    """What :meth:`BeamSolver.advance` did: Newton iterations, final residual norm and
    reference norm, and the time reached."""

    iterations: int
    residual: float
    reference: float
    time: float


def integrator_parameters(scheme="newmark", beta=0.25, gamma=0.5, rho_inf=0.9,
                          alpha=-0.05):
    """``(beta, gamma, alpha_m, alpha_f)`` of a scheme (module docstring)."""
    if scheme == "newmark":
        beta, gamma = float(beta), float(gamma)
        if not (beta > 0.0 and math.isfinite(beta)):
            raise StructureInputError("beta", f"must be positive, got {beta}")
        if not (gamma >= 0.5 and math.isfinite(gamma)):
            raise StructureInputError("gamma", f"must be >= 1/2, got {gamma}")
        return beta, gamma, 0.0, 0.0
    if scheme == "generalized-alpha":
        r = float(rho_inf)
        if not (0.0 <= r <= 1.0):
            raise StructureInputError("rho_inf", f"must lie in [0, 1], got {r}")
        am = (2 * r - 1) / (r + 1)
        af = r / (r + 1)
        gamma = 0.5 - am + af
        return 0.25 * (1 - am + af) ** 2, gamma, am, af
    if scheme == "hht":
        a = float(alpha)
        if not (-1.0 / 3.0 <= a <= 0.0):
            raise StructureInputError("alpha", f"must lie in [-1/3, 0], got {a}")
        return (1 - a) ** 2 / 4, 0.5 - a, 0.0, -a
    raise StructureInputError("scheme", "must be 'newmark', 'generalized-alpha' or 'hht', "
                              f"got {scheme!r}")


class SolverState:
    """The state accessors of a time-stepping solver whose state is the :class:`BeamState` in
    ``self._s`` over ``self.ndof`` dofs (shared by :class:`BeamSolver` and the plate's solver)."""

    _s: BeamState

    # ------------------------------------------------------------------ state
    def state(self) -> BeamState:
        """A copy of the current state (save for a later :meth:`set_state`)."""
        return self._s.copy()

    def set_state(self, state: BeamState) -> None:
        """Restore a state from :meth:`state` (copied again, the argument stays valid)."""
        n = self.ndof
        for key in ("u", "v", "a", "f_int", "f_ext"):
            arr = getattr(state, key)
            if np.shape(arr) != (n,) or not np.all(np.isfinite(arr)):
                raise StructureInputError(f"state.{key}", f"must be finite with shape ({n},)")
        self._s = state.copy()

    @property
    def time(self) -> float:
        return self._s.t

    @property
    def step_count(self) -> int:
        return self._s.step

    @property
    def u(self) -> np.ndarray:
        return self._s.u.copy()

    @property
    def v(self) -> np.ndarray:
        return self._s.v.copy()

    @property
    def a(self) -> np.ndarray:
        return self._s.a.copy()


class BeamSolver(SolverState):
    """Time stepper for a :class:`~structure_fem.beam.Beam` (FMI-doStep-like API).

    Parameters
    ----------
    beam : the model.
    scheme, beta, gamma, rho_inf, alpha : integrator (see module docstring).
    tol : relative Newton tolerance; max_iter : Newton iteration limit.
    bisections : a nonlinear step whose Newton iteration fails is done again as two steps of
        half the size, down to dt / 2**bisections (0: the failure is raised at once; the error
        names the step asked for either way).
    t0 : initial time.  The beam starts undeformed at rest; use :meth:`set_initial`.

    Loads (argument ``load`` of :meth:`advance`): ``None``; an ndarray (ndof,) of nodal
    forces held during the step; a :class:`~structure_fem.loads.Load` (e.g.
    ``FacePressure(p_left, p_right, p_end)``: follower, with load stiffness); or a callable
    ``f(t, x, theta) -> (ndof,)`` evaluated at every Newton iterate.
    """

    def __init__(self, beam: Beam, scheme="newmark", beta=0.25, gamma=0.5, rho_inf=0.9,
                 alpha=-0.05, tol=1e-8, max_iter=30, t0=0.0, bisections=4):
        if not isinstance(beam, Beam):
            raise StructureInputError("beam", "must be a structure_fem.Beam")
        self.beam = beam
        self.scheme = scheme
        self.beta, self.gamma, self.am, self.af = integrator_parameters(
            scheme, beta, gamma, rho_inf, alpha)
        self.tol = float(tol)
        if not (self.tol > 0.0):
            raise StructureInputError("tol", f"must be positive, got {tol}")
        self.max_iter = int(max_iter)
        if self.max_iter < 1:
            raise StructureInputError("max_iter", f"must be >= 1, got {max_iter}")
        self.bisections = int(bisections)
        if self.bisections < 0:
            raise StructureInputError("bisections", f"must be >= 0, got {bisections}")
        n = beam.ndof
        z = np.zeros(n)
        self._s = BeamState(float(t0), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), 0)
        self._force_scale = beam.EI / beam.length**2
        self._lin_cache = {}
        self.last = StepInfo(0, 0.0, 0.0, float(t0))

    @property
    def ndof(self) -> int:
        return self.beam.ndof

    def set_initial(self, u=None, v=None, load=None) -> None:
        """Set initial displacement / velocity (ndof,) and compute the consistent initial
        acceleration ``M a0 = f_ext(u0, t0) - C v0 - f_int(u0)``."""
        b = self.beam
        s = self._s
        for key, val in (("u", u), ("v", v)):
            if val is not None:
                arr = np.asarray(val, dtype=float).reshape(-1)
                if arr.shape != (b.ndof,) or not np.all(np.isfinite(arr)):
                    raise StructureInputError(key, f"must be finite with shape ({b.ndof},)")
                arr = arr.copy()
                arr[b.fixed_dofs] = 0.0
                setattr(s, key, arr)
        ld = as_load(load)
        f_ext = self._external(ld, s.t, s.u)[0]
        f_int = b.internal_force(s.u)
        C = b.damping_band(s.u)
        rhs = f_ext - f_int - asm.band_matvec(C, s.v, asm.KL, asm.KU)
        Mb = b.M_band.copy()
        asm.apply_dirichlet(Mb, b.fixed_dofs, asm.KL, asm.KU)
        rhs[b.fixed_dofs] = 0.0
        s.a = asm.band_solve(Mb, rhs)
        s.f_int = f_int
        s.f_ext = f_ext

    def initialize(self, load=None) -> None:
        """Consistent initial acceleration for the current ``u, v`` and ``load``."""
        self.set_initial(load=load)

    # ------------------------------------------------------------------ stepping
    def _external(self, ld, t, u):
        b = self.beam
        if ld is None:
            return np.zeros(b.ndof), None
        x, th = b.load_geometry(u)
        F = np.asarray(ld.vector(t, b, x, th), dtype=float).reshape(-1)
        if F.shape != (b.ndof,):
            raise StructureInputError("load", f"must give {b.ndof} nodal forces, got "
                                      f"{F.shape[0]}")
        if not np.all(np.isfinite(F)):
            raise StructureInputError("load", f"non-finite nodal forces at t = {t:.6g}")
        KL = ld.stiffness(t, b, x, th) if b.nonlinear else None
        return F, KL

    def advance(self, dt: float, load=None) -> StepInfo:
        """Advance the state by one step ``dt`` under ``load`` (applied at ``t + dt``;
        the alpha schemes blend it with the load of the previous step).  Returns
        :class:`StepInfo`; raises :class:`NewtonDivergence` on failure (the state is then
        left unchanged)."""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise StructureInputError("dt", f"must be a number, got {dt!r}") from None
        if not (dt > 0.0 and math.isfinite(dt)):
            raise StructureInputError("dt", f"must be positive and finite, got {dt}")
        ld = as_load(load)
        if not self.beam.nonlinear:
            return self._advance_linear(dt, ld)
        try:
            return self._advance_split(dt, ld, self.bisections)
        except NewtonDivergence as exc:
            if not self.bisections:
                raise
            s = self._s  # unchanged: the error names the step asked for
            raise NewtonDivergence(s.step + 1, s.t + dt, exc.iterations, exc.residual,
                                   detail=f"nor in 2**{self.bisections} steps of dt/2**{self.bisections}") from None

    def _advance_split(self, dt, ld, depth):
        """One Newton step of ``dt``; where it fails (and ``depth`` > 0), two steps of dt / 2
        under the same load, each split again where it fails. On failure the state is unchanged."""
        try:
            return self._advance_newton(dt, ld)
        except NewtonDivergence:
            if depth <= 0:
                raise
        start = self._s
        try:
            first = self._advance_split(0.5 * dt, ld, depth - 1)
            second = self._advance_split(0.5 * dt, ld, depth - 1)
        except NewtonDivergence:
            self._s = start
            raise
        self.last = StepInfo(first.iterations + second.iterations, second.residual, second.reference, second.time)
        return self.last

    def _kinematics(self, u, dt):
        s, beta, gamma = self._s, self.beta, self.gamma
        a = (u - s.u - dt * s.v) / (beta * dt * dt) - (0.5 / beta - 1.0) * s.a
        v = s.v + dt * ((1.0 - gamma) * s.a + gamma * a)
        return v, a

    def _commit(self, u, v, a, f_int, f_ext, t1, it, res, ref):
        s = self._s
        for name, arr in (("displacement", u), ("velocity", v), ("acceleration", a)):
            if not np.all(np.isfinite(arr)):
                raise NewtonDivergence(s.step + 1, t1, it, float("nan"),
                                       detail=f"non-finite {name}")
        self._s = BeamState(t1, u, v, a, f_int, f_ext, s.step + 1)
        self.last = StepInfo(it, res, ref, t1)
        return self.last

    def _advance_linear(self, dt, ld):
        b, s = self.beam, self._s
        beta, gamma, am, af = self.beta, self.gamma, self.am, self.af
        t1 = s.t + dt
        key = dt
        if key not in self._lin_cache:
            C = b.damping_band(s.u)
            J = ((1 - am) / (beta * dt * dt)) * b.M_band + \
                (1 - af) * ((gamma / (beta * dt)) * C + b.K0_band)
            asm.apply_dirichlet(J, b.fixed_dofs, asm.KL, asm.KU)
            if len(self._lin_cache) > 8:
                self._lin_cache.clear()
            self._lin_cache[key] = (asm.BandLU(J), C)
        lu, C = self._lin_cache[key]
        f_ext, _ = self._external(ld, t1, s.u)
        # residual at the predictor u = u_n, then one exact linear correction
        u = s.u.copy()
        v, a = self._kinematics(u, dt)
        f_int = s.f_int
        r = (b.mass_matvec((1 - am) * a + am * s.a)
             + (1 - af) * (asm.band_matvec(C, v, asm.KL, asm.KU) + f_int - f_ext)
             + af * (asm.band_matvec(C, s.v, asm.KL, asm.KU) + s.f_int - s.f_ext))
        r[b.fixed_dofs] = 0.0
        u = u - lu.solve(r)
        v, a = self._kinematics(u, dt)
        f_int = asm.band_matvec(b.K0_band, u, asm.KL, asm.KU)
        return self._commit(u, v, a, f_int, f_ext, t1, 1, 0.0, 0.0)

    def _advance_newton(self, dt, ld):
        b, s = self.beam, self._s
        beta, gamma, am, af = self.beta, self.gamma, self.am, self.af
        t1 = s.t + dt
        C = b.damping_band(s.u)                      # K_d at the start of the step
        cM = (1 - am) / (beta * dt * dt)
        cC = gamma / (beta * dt)
        old = af * (asm.band_matvec(C, s.v, asm.KL, asm.KU) + s.f_int - s.f_ext)
        Ma_n = am * b.mass_matvec(s.a)
        JMC = cM * b.M_band + ((1 - af) * cC) * C
        free = np.ones(b.ndof, dtype=bool)
        free[b.fixed_dofs] = False
        u = s.u + dt * s.v                           # predictor: constant velocity
        u[b.fixed_dofs] = 0.0
        xtol = 1e-13 * b.length
        res = ref = float("nan")
        for it in range(self.max_iter + 1):
            v, a = self._kinematics(u, dt)
            f_int, Kt = b.internal_force_tangent(u, "tangent")
            f_ext, KL = self._external(ld, t1, u)
            inert = (1 - am) * b.mass_matvec(a) + Ma_n
            damp = asm.band_matvec(C, v, asm.KL, asm.KU)
            r = inert + (1 - af) * (damp + f_int - f_ext) + old
            r[b.fixed_dofs] = 0.0
            res = float(np.linalg.norm(r))
            ref = max(float(np.linalg.norm(inert[free])), float(np.linalg.norm(damp[free])),
                      float(np.linalg.norm(f_int[free])), float(np.linalg.norm(f_ext[free])),
                      self._force_scale)
            if not math.isfinite(res):
                raise NewtonDivergence(s.step + 1, t1, it, res, detail="non-finite residual")
            if res <= self.tol * ref:
                return self._commit(u, v, a, f_int, f_ext, t1, it, res, ref)
            if it == self.max_iter:
                break
            J = JMC + (1 - af) * Kt
            if KL is not None:
                J = J.copy()
                asm.assemble_elements((1 - af) * KL, J, asm.KU)
            asm.apply_dirichlet(J, b.fixed_dofs, asm.KL, asm.KU)
            try:
                du = asm.band_solve(J, r)
            except np.linalg.LinAlgError as exc:
                raise NewtonDivergence(s.step + 1, t1, it, res, detail=str(exc)) from None
            u = u - du
            if float(np.max(np.abs(du))) <= xtol:
                v, a = self._kinematics(u, dt)
                f_int = b.internal_force(u)
                f_ext, _ = self._external(ld, t1, u)
                return self._commit(u, v, a, f_int, f_ext, t1, it + 1, res, ref)
        raise NewtonDivergence(s.step + 1, t1, self.max_iter, res)

    # ------------------------------------------------------------------ outputs
    def node_positions(self) -> np.ndarray:
        """Current centre-line node positions (nn, 2), root first."""
        return self.beam.positions(self._s.u)

    def node_velocities(self) -> np.ndarray:
        return self._s.v.reshape(-1, 3)[:, :2].copy()

    def node_accelerations(self) -> np.ndarray:
        return self._s.a.reshape(-1, 3)[:, :2].copy()

    def node_rotations(self) -> np.ndarray:
        """Rotation increments of the nodes [rad] (absolute: ``beam.angle0 + theta``)."""
        return self._s.u.reshape(-1, 3)[:, 2].copy()

    def node_angular_velocities(self) -> np.ndarray:
        return self._s.v.reshape(-1, 3)[:, 2].copy()

    def tip_position(self) -> np.ndarray:
        return self.node_positions()[-1]

    def tip_displacement(self) -> np.ndarray:
        """Global tip displacement ``(u_x, u_y)``."""
        return self._s.u[-3:-1].copy()

    def root_to_tip(self):
        """``(R, theta)``: distance root -> tip [m] and angle of the root-to-tip line from
        +x [degrees]."""
        d = self.tip_position() - self.beam.root
        return float(np.hypot(d[0], d[1])), float(math.degrees(math.atan2(d[1], d[0])))

    def surface_points(self, face: str) -> np.ndarray:
        """Points of the ``"left"`` / ``"right"`` face at the nodes: ``x +- h/2 n(phi)``."""
        off = self._face_offset(face)
        phi = self.beam.angle0 + self.node_rotations()
        n = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        return self.node_positions() + off * n

    def surface_velocities(self, face: str) -> np.ndarray:
        """Velocities of :meth:`surface_points`: ``v - (+-h/2) phi' t(phi)``."""
        off = self._face_offset(face)
        phi = self.beam.angle0 + self.node_rotations()
        t = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        return self.node_velocities() - off * self.node_angular_velocities()[:, None] * t

    def _face_offset(self, face):
        if face not in ("left", "right"):
            raise StructureInputError("face", f"must be 'left' or 'right', got {face!r}")
        return 0.5 * self.beam.thickness * (1.0 if face == "left" else -1.0)

    def kinetic_energy(self) -> float:
        return self.beam.kinetic_energy(self._s.v)

    def strain_energy(self) -> float:
        return self.beam.strain_energy(self._s.u)

    def total_energy(self) -> float:
        return self.kinetic_energy() + self.strain_energy()
