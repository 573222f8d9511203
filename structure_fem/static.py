"""Static analysis with load stepping: ``f_int(u) = lambda f_ext(u)``, ``lambda = k/n``.

Each load step is solved by Newton-Raphson with the consistent tangent plus the load
stiffness of follower loads, ``(K_t + lambda K_L) du = lambda f_ext - f_int`` (Crisfield 1991,
vol. 1, ch. 3 and 7), starting from the previous step's solution.  Converged when ``|r| <= tol * ref`` (``ref``: the
largest of ``|f_ext|``, ``|f_int|`` and ``EI/L^2``) or when the correction falls below
``1e-13 L`` (round-off floor).  Loads are evaluated at
``t = inf`` (ramps complete).  A step that does not converge raises
:class:`~structure_fem.errors.NewtonDivergence` with the step number and load factor; with
``bisect=True`` (default) a failed step is first retried as two half steps (up to
``max_bisections`` times).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import assembly as asm
from .beam import Beam
from .errors import NewtonDivergence, StructureInputError
from .loads import as_load

__all__ = ["StaticResult", "solve_static"]


@dataclass
class StaticResult:
    """Result of :func:`solve_static`: final displacement ``u`` (ndof,), the load factors
    and displacements of the converged steps, and the Newton iterations of each step."""

    u: np.ndarray
    factors: list = field(default_factory=list)
    path: list = field(default_factory=list)
    iterations: list = field(default_factory=list)

    def positions(self, beam: Beam) -> np.ndarray:
        return beam.positions(self.u)

    def tip_displacement(self) -> np.ndarray:
        return self.u[-3:-1].copy()


def _newton(beam, ld, lam, u, tol, max_iter, step):
    free = np.ones(beam.ndof, dtype=bool)
    free[beam.fixed_dofs] = False
    fscale = beam.EI / beam.length**2
    res = float("nan")
    for it in range(max_iter + 1):
        f_int, K = beam.internal_force_tangent(u, "tangent")
        x, th = beam.load_geometry(u)
        f_ext = lam * np.asarray(ld.vector(math.inf, beam, x, th), dtype=float)
        if not np.all(np.isfinite(f_ext)):
            raise StructureInputError("load", "non-finite nodal forces")
        r = f_int - f_ext
        r[beam.fixed_dofs] = 0.0
        res = float(np.linalg.norm(r))
        ref = max(float(np.linalg.norm(f_ext[free])), float(np.linalg.norm(f_int[free])),
                  fscale)
        if not math.isfinite(res):
            raise NewtonDivergence(step, lam, it, res, what="load step",
                                   detail="non-finite residual")
        if res <= tol * ref:
            return u, it
        if it == max_iter:
            break
        J = K
        if beam.nonlinear:
            KL = ld.stiffness(math.inf, beam, x, th)
            if KL is not None:
                asm.assemble_elements(lam * KL, J, asm.KU)
        asm.apply_dirichlet(J, beam.fixed_dofs, asm.KL, asm.KU)
        try:
            du = asm.band_solve(J, r)
        except np.linalg.LinAlgError as exc:
            raise NewtonDivergence(step, lam, it, res, what="load step",
                                   detail=str(exc)) from None
        u = u - du
        if not beam.nonlinear or float(np.max(np.abs(du))) <= 1e-13 * beam.length:
            return u, it + 1
    raise NewtonDivergence(step, lam, max_iter, res, what="load step")


def solve_static(beam: Beam, load, n_steps: int = 10, tol: float = 1e-9,
                 max_iter: int = 30, u0=None, bisect: bool = True,
                 max_bisections: int = 6) -> StaticResult:
    """Static equilibrium under ``load`` (a :class:`~structure_fem.loads.Load`, a nodal
    force vector or a callable), applied in ``n_steps`` equal load increments.

    The linear beam is solved in one step (``K0 u = f``).
    """
    ld = as_load(load)
    if ld is None:
        raise StructureInputError("load", "a static analysis needs a load")
    if isinstance(n_steps, bool) or int(n_steps) != n_steps or n_steps < 1:
        raise StructureInputError("n_steps", f"must be a positive integer, got {n_steps!r}")
    n_steps = 1 if not beam.nonlinear else int(n_steps)
    u = np.zeros(beam.ndof) if u0 is None else np.asarray(u0, dtype=float).copy()
    out = StaticResult(u)
    lam_prev = 0.0
    k = 0
    targets = [i / n_steps for i in range(1, n_steps + 1)]
    while targets:
        lam = targets[0]
        k += 1
        try:
            u_new, it = _newton(beam, ld, lam, u, tol, max_iter, k)
        except NewtonDivergence:
            depth = round(math.log2(1.0 / n_steps / max(lam - lam_prev, 1e-300)))
            if not bisect or depth >= max_bisections:
                raise
            targets.insert(0, 0.5 * (lam_prev + lam))
            k -= 1
            continue
        targets.pop(0)
        u, lam_prev = u_new, lam
        out.factors.append(lam)
        out.path.append(u.copy())
        out.iterations.append(it)
    out.u = u
    return out
