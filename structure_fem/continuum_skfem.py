"""The plate as a 2D plane-strain continuum (scikit-fem), an alternative to the beam.

Quadrilateral mesh of the plate ``nx`` x ``ny`` (root -> tip x thickness), biquadratic
``ElementQuad2`` displacements by default (bilinear ``ElementQuad1`` locks in bending),
clamped on the root edge.  Per unit width, plane strain.

``formulation="linear"``: linear elasticity, ``K u = f``.
``formulation="svk"``: total-Lagrangian St Venant-Kirchhoff (large rotations, small
strains), first Piola stress ``P = F S``, ``S = lambda tr(E) I + 2 mu E``,
``E = (F^T F - I)/2``, residual ``int P : grad(v) dX - f``, tangent
``int (grad(du) S + F dS) : grad(v) dX`` (e.g. Bonet & Wood 2008, ch. 8).  Surface loads
act on the undeformed surface (dead loads) in this module.

Time integration: Newmark (``beta = 1/4``, ``gamma = 1/2`` by default, Newmark 1959) with
Rayleigh damping ``C = alpha1 M + alpha2 K0`` (initial stiffness), consistent mass; Newton
iterations for ``"svk"``.

Interface data as for the beam: :meth:`ContinuumPlate.surface_points` /
:meth:`~ContinuumPlate.surface_velocities` of the ``"left"`` / ``"right"`` faces and the
``"end"`` face out; surface forces in, as face pressures (:meth:`~ContinuumPlate.pressure_load`)
or an end traction (:meth:`~ContinuumPlate.tip_load`).

scikit-fem is imported lazily: the rest of :mod:`structure_fem` works without it.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse.linalg as spla

from .errors import NewtonDivergence, StructureInputError, finite_positive, unit_vector2, vector2

__all__ = ["ContinuumPlate"]


def _skfem():
    try:
        import skfem  # noqa: F401
        from skfem import helpers  # noqa: F401
    except ImportError as exc:  # pragma: no cover
        raise ImportError("structure_fem.continuum_skfem needs scikit-fem "
                          "(pip install scikit-fem)") from exc
    import skfem
    return skfem


class ContinuumPlate:
    """Plane-strain continuum model of the clamped plate with its own Newmark stepper.

    Parameters as :class:`~structure_fem.beam.Beam` (root, direction, length, thickness,
    density, E, nu, rayleigh) plus ``nx``, ``ny`` (elements along / across), ``order``
    (1 or 2) and ``formulation`` (``"linear"`` or ``"svk"``).
    """

    def __init__(self, root=(0.0, 0.0), direction=(0.0, 1.0), length=1.0, thickness=0.05,
                 density=1000.0, E=1e9, nu=0.3, nx=40, ny=2, order=2, rayleigh=(0.0, 0.0),
                 formulation="linear", beta=0.25, gamma=0.5, tol=1e-8, max_iter=25):
        sk = _skfem()
        self.root = vector2("root", root)
        self.direction = unit_vector2("direction", direction)
        self.normal = np.array([-self.direction[1], self.direction[0]])   # towards "left"
        self.length = finite_positive("length", length)
        self.thickness = finite_positive("thickness", thickness)
        self.density = finite_positive("density", density)
        self.E = finite_positive("E", E)
        self.nu = float(nu)
        if not (-1.0 < self.nu < 0.5):
            raise StructureInputError("nu", f"must lie in (-1, 0.5), got {nu}")
        for key, n in (("nx", nx), ("ny", ny)):
            if isinstance(n, bool) or int(n) != n or n < 1:
                raise StructureInputError(key, f"must be a positive integer, got {n!r}")
        if order not in (1, 2):
            raise StructureInputError("order", f"must be 1 or 2, got {order!r}")
        if formulation not in ("linear", "svk"):
            raise StructureInputError("formulation", f"must be 'linear' or 'svk', got "
                                      f"{formulation!r}")
        a1, a2 = (float(x) for x in rayleigh)
        if a1 < 0 or a2 < 0:
            raise StructureInputError("rayleigh", "coefficients must be >= 0")
        self.rayleigh = (a1, a2)
        self.formulation = formulation
        self.beta, self.gamma = float(beta), float(gamma)
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.lam = self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))
        self.mu = self.E / (2 * (1 + self.nu))

        # ---- mesh in reference coordinates (s along, y across), then mapped
        L, h = self.length, self.thickness
        ref = sk.MeshQuad.init_tensor(np.linspace(0.0, L, int(nx) + 1),
                                      np.linspace(-h / 2, h / 2, int(ny) + 1))
        sy = ref.p
        self.s_ref, self.y_ref = sy[0].copy(), sy[1].copy()
        p = (self.root[:, None] + self.direction[:, None] * sy[0][None]
             + self.normal[:, None] * sy[1][None])
        self.mesh = sk.MeshQuad(p, ref.t)
        fm = ref.p[:, ref.facets].mean(axis=1)
        tolg = 1e-9 * L
        self.facets = {
            "root": np.nonzero(np.abs(fm[0]) < tolg)[0],
            "end": np.nonzero(np.abs(fm[0] - L) < tolg)[0],
            "left": np.nonzero(np.abs(fm[1] - h / 2) < 1e-9 * h)[0],
            "right": np.nonzero(np.abs(fm[1] + h / 2) < 1e-9 * h)[0],
        }
        elem = sk.ElementVector(sk.ElementQuad2() if order == 2 else sk.ElementQuad1())
        self.basis = sk.Basis(self.mesh, elem, intorder=2 * order + 1)
        self.fbasis = {k: sk.FacetBasis(self.mesh, elem, facets=f, intorder=2 * order + 1)
                       for k, f in self.facets.items() if k != "root"}
        self.ndof = self.basis.N
        self.fixed = self.basis.get_dofs(self.facets["root"]).all()
        self.free = np.setdiff1d(np.arange(self.ndof), self.fixed)

        from skfem.helpers import dot
        from skfem.models.elasticity import linear_elasticity
        rho = self.density

        @sk.BilinearForm
        def mass(u, v, w):
            return rho * dot(u, v)

        self.K0 = linear_elasticity(self.lam, self.mu).assemble(self.basis).tocsr()
        self.M = mass.assemble(self.basis).tocsr()
        self.C = (a1 * self.M + a2 * self.K0).tocsr()
        self._build_svk_forms(sk)

        # vertex dofs of the faces, ordered root -> tip
        self.face_vertices = {}
        for face, yv in (("left", h / 2), ("right", -h / 2)):
            idx = np.nonzero(np.abs(self.y_ref - yv) < 1e-9 * h)[0]
            self.face_vertices[face] = idx[np.argsort(self.s_ref[idx])]
        idx = np.nonzero(np.abs(self.s_ref - L) < 1e-9 * L)[0]
        self.face_vertices["end"] = idx[np.argsort(-self.y_ref[idx])]
        self._vdofs = self.basis.nodal_dofs          # (2, n_vertices)
        z = np.zeros(self.ndof)
        self.t, self.u, self.v, self.a = 0.0, z.copy(), z.copy(), z.copy()
        self.step = 0
        self._lu = {}

    # ------------------------------------------------------------------ forms
    def _build_svk_forms(self, sk):
        lam, mu = self.lam, self.mu
        I2 = np.eye(2)[:, :, None, None]

        def kin(G):
            F = I2 + G
            E = 0.5 * (np.einsum("ki...,kj...->ij...", F, F) - I2)
            S = lam * (E[0, 0] + E[1, 1])[None, None] * I2 + 2 * mu * E
            return F, S

        @sk.LinearForm
        def residual(v, w):
            F, S = kin(w["u"].grad)
            P = np.einsum("ik...,kj...->ij...", F, S)
            return np.einsum("ij...,ij...->...", P, v.grad)

        @sk.BilinearForm
        def tangent(du, v, w):
            F, S = kin(w["u"].grad)
            dF = du.grad
            dE = 0.5 * (np.einsum("ki...,kj...->ij...", dF, F)
                        + np.einsum("ki...,kj...->ij...", F, dF))
            dS = lam * (dE[0, 0] + dE[1, 1])[None, None] * I2 + 2 * mu * dE
            dP = (np.einsum("ik...,kj...->ij...", dF, S)
                  + np.einsum("ik...,kj...->ij...", F, dS))
            return np.einsum("ij...,ij...->...", dP, v.grad)

        self._svk_res, self._svk_tan = residual, tangent

    def internal_force(self, u):
        if self.formulation == "linear":
            return self.K0 @ u
        return self._svk_res.assemble(self.basis, u=self.basis.interpolate(u))

    def tangent(self, u):
        if self.formulation == "linear":
            return self.K0
        return self._svk_tan.assemble(self.basis, u=self.basis.interpolate(u)).tocsr()

    # ------------------------------------------------------------------ loads
    def pressure_load(self, p_left=0.0, p_right=0.0, p_end=0.0):
        """Nodal forces of face pressures (dead load on the undeformed faces).

        ``p_left`` / ``p_right``: scalar, callable ``p(s)`` of the reference arc length, or
        a pair ``(s_stations, values)`` interpolated linearly; ``p_end``: scalar.
        """
        sk = _skfem()
        f = np.zeros(self.ndof)
        for face, p, sign in (("left", p_left, 1.0), ("right", p_right, -1.0)):
            fun = self._pressure_function(face, p)
            if fun is None:
                continue
            n_out = sign * self.normal
            d = self.direction
            root = self.root

            @sk.LinearForm
            def form(v, w, fun=fun, n_out=n_out):
                s = (w.x[0] - root[0]) * d[0] + (w.x[1] - root[1]) * d[1]
                pv = fun(s)
                return -pv * (n_out[0] * v[0] + n_out[1] * v[1])

            f += form.assemble(self.fbasis[face])
        if p_end:
            f += self.tip_load(-float(p_end) * self.thickness * self.direction)
        return f

    def _pressure_function(self, key, p):
        if callable(p):
            return p
        if isinstance(p, tuple) and len(p) == 2:
            s_st, vals = (np.asarray(a, dtype=float) for a in p)
            if not (np.all(np.isfinite(s_st)) and np.all(np.isfinite(vals))):
                raise StructureInputError(f"p_{key}", "contains non-finite values")
            return lambda s: np.interp(s, s_st, vals)
        pv = float(p)
        if not math.isfinite(pv):
            raise StructureInputError(f"p_{key}", f"must be finite, got {pv}")
        if pv == 0.0:
            return None
        return lambda s: pv + 0.0 * s

    def tip_load(self, force):
        """A total force (2,) on the end face as a uniform traction ``force / h``."""
        sk = _skfem()
        F = np.asarray(force, dtype=float) / self.thickness

        @sk.LinearForm
        def form(v, w):
            return F[0] * v[0] + F[1] * v[1]

        return form.assemble(self.fbasis["end"])

    # ------------------------------------------------------------------ analyses
    def natural_frequencies(self, n_modes=3):
        """Lowest natural frequencies [Hz] (linearised about the undeformed state)."""
        fr = self.free
        K = self.K0[fr][:, fr]
        M = self.M[fr][:, fr]
        w2 = spla.eigsh(K, k=n_modes, M=M, sigma=0.0, which="LM",
                        return_eigenvectors=False)
        return np.sort(np.sqrt(np.abs(w2))) / (2 * math.pi)

    def _solve(self, A, b):
        fr = self.free
        x = np.zeros(self.ndof)
        x[fr] = spla.spsolve(A[fr][:, fr].tocsc(), b[fr])
        return x

    def solve_static(self, f, n_steps=1):
        """Static displacement under the nodal force vector ``f`` (load stepping for svk)."""
        f = np.asarray(f, dtype=float)
        if self.formulation == "linear":
            return self._solve(self.K0, f)
        u = np.zeros(self.ndof)
        fr = self.free
        for k in range(1, n_steps + 1):
            lam = k / n_steps
            for it in range(self.max_iter + 1):
                r = self.internal_force(u) - lam * f
                res = np.linalg.norm(r[fr])
                if res <= self.tol * max(np.linalg.norm(lam * f[fr]), 1e-30):
                    break
                if it == self.max_iter or not math.isfinite(res):
                    raise NewtonDivergence(k, lam, it, res, what="load step")
                u = u - self._solve(self.tangent(u), r)
        return u

    def advance(self, dt, f_ext=None):
        """One Newmark step to ``t + dt`` with nodal forces ``f_ext`` (ndof,) at ``t + dt``."""
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise StructureInputError("dt", f"must be positive and finite, got {dt}")
        f = np.zeros(self.ndof) if f_ext is None else np.asarray(f_ext, dtype=float)
        if f.shape != (self.ndof,) or not np.all(np.isfinite(f)):
            raise StructureInputError("load", f"must be finite with shape ({self.ndof},)")
        b, g = self.beta, self.gamma
        un, vn, an = self.u, self.v, self.a
        cM, cC = 1.0 / (b * dt * dt), g / (b * dt)
        fr = self.free

        def kin(u):
            a = cM * (u - un - dt * vn) - (0.5 / b - 1.0) * an
            return vn + dt * ((1 - g) * an + g * a), a

        u = un + dt * vn
        u[self.fixed] = 0.0
        for it in range(self.max_iter + 1):
            v, a = kin(u)
            r = self.M @ a + self.C @ v + self.internal_force(u) - f
            res = np.linalg.norm(r[fr])
            ref = max(np.linalg.norm((self.M @ a)[fr]), np.linalg.norm(f[fr]),
                      np.linalg.norm(self.internal_force(u)[fr]), 1e-30)
            if not math.isfinite(res):
                raise NewtonDivergence(self.step + 1, self.t + dt, it, res,
                                       detail="non-finite residual")
            if res <= self.tol * ref or (self.formulation == "linear" and it == 1):
                break
            if it == self.max_iter:
                raise NewtonDivergence(self.step + 1, self.t + dt, it, res)
            if self.formulation == "linear":
                key = dt
                if key not in self._lu:
                    A = (cM * self.M + cC * self.C + self.K0)[fr][:, fr].tocsc()
                    self._lu = {key: spla.splu(A)}
                du = np.zeros(self.ndof)
                du[fr] = self._lu[key].solve(r[fr])
            else:
                du = self._solve(cM * self.M + cC * self.C + self.tangent(u), r)
            u = u - du
        self.u, self.v, self.a = u, v, a
        self.t += dt
        self.step += 1
        return it

    def state(self):
        return {"t": self.t, "u": self.u.copy(), "v": self.v.copy(), "a": self.a.copy(),
                "step": self.step}

    def set_state(self, st):
        self.t = float(st["t"])
        self.step = int(st.get("step", 0))
        self.u, self.v, self.a = st["u"].copy(), st["v"].copy(), st["a"].copy()

    # ------------------------------------------------------------------ outputs
    def _vertex_field(self, vec, face):
        idx = self.face_vertices[face]
        return np.stack([vec[self._vdofs[0, idx]], vec[self._vdofs[1, idx]]], axis=1)

    def surface_points(self, face):
        """Current positions of the vertices of ``"left"``, ``"right"`` (root -> tip) or
        ``"end"`` (left -> right) face."""
        if face not in self.face_vertices:
            raise StructureInputError("face", f"must be 'left', 'right' or 'end', got {face!r}")
        return self.mesh.p[:, self.face_vertices[face]].T + self._vertex_field(self.u, face)

    def surface_velocities(self, face):
        if face not in self.face_vertices:
            raise StructureInputError("face", f"must be 'left', 'right' or 'end', got {face!r}")
        return self._vertex_field(self.v, face)

    def tip_displacement(self):
        """Mean displacement of the end-face vertices (global x, y)."""
        return self._vertex_field(self.u, "end").mean(axis=0)

    def tip_displacement_of(self, u):
        return self._vertex_field(u, "end").mean(axis=0)

    def root_to_tip(self):
        """``(R, theta_deg)`` from the root centre to the end-face centre."""
        d = self.surface_points("end").mean(axis=0) - self.root
        return float(np.hypot(*d)), float(math.degrees(math.atan2(d[1], d[0])))

    def kinetic_energy(self):
        return 0.5 * float(self.v @ (self.M @ self.v))
