"""A rectangular Mindlin-Reissner plate: MITC4 elements, stiffness, mass, loads, statics, modes.

The plate's mid-surface is the rectangle ``0 <= x <= a``, ``0 <= y <= b`` of its own frame
(placing it in a 3D scene is the caller's business), thickness ``h``, isotropic material
``E, nu, rho``.  Linear, small deflection.  Three dofs a node, in this order::

    w        transverse displacement (along +z)
    theta_x  rotation of the normal about +x  (right-handed; Kirchhoff limit:  w_y)
    theta_y  rotation of the normal about +y  (right-handed; Kirchhoff limit: -w_x)

so a point at height ``z`` moves by ``theta x (z e_z) = (z theta_y, -z theta_x, w)``.  With the
slopes of the normal ``beta_x = -theta_y``, ``beta_y = theta_x`` the Mindlin-Reissner strains
are (e.g. Hughes 1987, *The Finite Element Method*, sec. 5.5; Bathe 1996, sec. 5.4)::

    kappa = (beta_x,x,  beta_y,y,  beta_x,y + beta_y,x)                     (P1)
    gamma = (w,x - beta_x,  w,y - beta_y)                                    (P2)
    U = 1/2 int kappa^T D_b kappa + gamma^T D_s gamma dA,
    D_b = D [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu)/2]],  D = E h^3 / (12 (1 - nu^2)),
    D_s = k G h I,  G = E / (2 (1 + nu)),  k = 5/6                           (P3)

Element: the 4-node bilinear MITC4 quadrilateral of Bathe & Dvorkin (1985, Int. J. Numer.
Meth. Eng. 21:367-383), free of shear locking: the covariant transverse shear strains
``g_r = gamma . x_,r`` and ``g_s = gamma . x_,s`` are sampled at the edge midpoints and
interpolated as::

    g_r(r, s) = (1 + s)/2 g_r(0, 1) + (1 - s)/2 g_r(0, -1)
    g_s(r, s) = (1 + r)/2 g_s(1, 0) + (1 - r)/2 g_s(-1, 0)                   (P4)

then ``gamma = J^-1 (g_r, g_s)`` with ``J = d(x, y)/d(r, s)`` (rows ``x_,r``, ``x_,s``).  Bending
and shear are integrated with 2 x 2 Gauss points.  The consistent mass carries the
translational and the rotary inertia::

    M = int rho N^T diag(h, h^3/12, h^3/12) N dA                              (P5)

(exact with 2 x 2 Gauss points on parallelograms).  Rayleigh damping ``C = alpha1 M + alpha2 K``.

All element matrices are computed at once, vectorised over the elements (numpy ``einsum``),
and assembled into ``scipy.sparse`` CSR matrices.  Supports: each edge ``"x0"`` (x = 0), ``"x1"``
(x = a), ``"y0"`` (y = 0), ``"y1"`` (y = b) may be clamped (all three dofs fixed) or simply
supported (``w`` fixed only, the "soft" support); the others are free.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import StructureInputError, finite_number, finite_positive

__all__ = ["Plate", "LinearModel", "EDGES", "mitc4_element_matrices", "shape_functions", "spd_lu"]

EDGES = ("x0", "x1", "y0", "y1")
SHEAR_CORRECTION = 5.0 / 6.0

# natural coordinates of the nodes, counter-clockwise
_RN = np.array([-1.0, 1.0, 1.0, -1.0])
_SN = np.array([-1.0, -1.0, 1.0, 1.0])
_G = 1.0 / math.sqrt(3.0)
_GAUSS = [(-_G, -_G), (_G, -_G), (_G, _G), (-_G, _G)]       # 2 x 2 points, unit weights


def shape_functions(r, s):
    """Bilinear shape functions ``N_i = (1 + r_i r)(1 + s_i s)/4`` and their derivatives with
    respect to ``r`` and ``s``; each array has the shape ``(..., 4)`` for ``r, s`` of shape ``(...)``."""
    r = np.asarray(r, dtype=float)[..., None]
    s = np.asarray(s, dtype=float)[..., None]
    N = 0.25 * (1 + _RN * r) * (1 + _SN * s)
    Nr = 0.25 * _RN * (1 + _SN * s)
    Ns = 0.25 * _SN * (1 + _RN * r)
    return N, Nr, Ns


def _jacobian(X, r, s):
    """``J`` (ne, 2, 2) with rows ``x_,r`` and ``x_,s`` at ``(r, s)``; ``X`` (ne, 4, 2)."""
    _, Nr, Ns = shape_functions(r, s)
    return np.stack([Nr @ X, Ns @ X], axis=1)


def _covariant_shear_rows(X, r, s):
    """Rows (ne, 2, 12) mapping element dofs to ``(g_r, g_s)`` evaluated directly at ``(r, s)``:
    ``g_r = w_,r - beta . x_,r`` with ``beta = (-theta_y, theta_x)`` (P2)."""
    N, Nr, Ns = shape_functions(r, s)
    J = _jacobian(X, r, s)
    ne = X.shape[0]
    B = np.zeros((ne, 2, 12))
    for row, dN in ((0, Nr), (1, Ns)):
        B[:, row, 0::3] = dN
        B[:, row, 1::3] = -N * J[:, row, 1:2]         # - beta_y x_,? = - theta_x J[row, 1]
        B[:, row, 2::3] = N * J[:, row, 0:1]          # - beta_x x_,? = + theta_y J[row, 0]
    return B


def mitc4_element_matrices(X, E, nu, h, rho):
    """Stiffness, mass and unit-pressure load of MITC4 elements, vectorised over the elements.

    ``X`` (ne, 4, 2): node coordinates, counter-clockwise.  Returns ``K`` (ne, 12, 12),
    ``M`` (ne, 12, 12) and ``f`` (ne, 12) with ``f = int N_w^T dA`` (equations P1-P5).
    """
    X = np.asarray(X, dtype=float)
    ne = X.shape[0]
    D = E * h**3 / (12.0 * (1.0 - nu * nu))
    Db = D * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    ks = SHEAR_CORRECTION * E / (2.0 * (1.0 + nu)) * h
    inertia = rho * np.array([h, h**3 / 12.0, h**3 / 12.0])
    # tying points (P4): g_r at (0, +-1), g_s at (+-1, 0)
    gr_top = _covariant_shear_rows(X, 0.0, 1.0)[:, 0]
    gr_bot = _covariant_shear_rows(X, 0.0, -1.0)[:, 0]
    gs_right = _covariant_shear_rows(X, 1.0, 0.0)[:, 1]
    gs_left = _covariant_shear_rows(X, -1.0, 0.0)[:, 1]
    K = np.zeros((ne, 12, 12))
    M = np.zeros((ne, 12, 12))
    f = np.zeros((ne, 12))
    for r, s in _GAUSS:
        N, Nr, Ns = shape_functions(r, s)
        J = _jacobian(X, r, s)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        if np.any(det <= 0.0):
            raise StructureInputError("mesh", "an element is inverted or degenerate (det J <= 0)")
        Jinv = np.linalg.inv(J)
        dN = Jinv @ np.stack([np.broadcast_to(Nr, (ne, 4)), np.broadcast_to(Ns, (ne, 4))], axis=1)
        Nx, Ny = dN[:, 0], dN[:, 1]
        Bb = np.zeros((ne, 3, 12))                     # (P1): beta_x = -theta_y, beta_y = theta_x
        Bb[:, 0, 2::3] = -Nx
        Bb[:, 1, 1::3] = Ny
        Bb[:, 2, 2::3] = -Ny
        Bb[:, 2, 1::3] = Nx
        Bcov = np.stack([0.5 * (1 + s) * gr_top + 0.5 * (1 - s) * gr_bot,
                         0.5 * (1 + r) * gs_right + 0.5 * (1 - r) * gs_left], axis=1)
        Bs = Jinv @ Bcov                               # Cartesian shear strains
        K += det[:, None, None] * (np.einsum("eki,kl,elj->eij", Bb, Db, Bb, optimize=True)
                                   + ks * np.einsum("eki,ekj->eij", Bs, Bs, optimize=True))
        Nm = np.zeros((3, 12))
        for c in range(3):
            Nm[c, c::3] = N
        M += det[:, None, None] * (Nm.T * inertia) @ Nm
        f[:, 0::3] += det[:, None] * N
    return K, M, f


def spd_lu(A):
    """SuperLU factors of a symmetric positive definite sparse matrix: symmetric minimum-degree
    ordering of ``A + A^T`` and diagonal pivots (none needed for SPD), about half the fill and the
    solve time of the default column ordering on plate meshes."""
    return spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


class LinearModel:
    """What a linear finite-element model on free and fixed dofs shares (:class:`Plate`, its
    :class:`~structure_fem.membrane.Membrane`): the attributes ``K``, ``M`` (sparse), ``ndof``,
    ``free_dofs``, ``fixed_dofs`` and ``rayleigh``; statics, modes and energies on them."""

    what = "model"  # the model's name in error messages

    def reduced(self, A):
        """``A`` restricted to the free dofs (rows and columns)."""
        f = self.free_dofs
        return A[f][:, f]

    def solve_static(self, F) -> np.ndarray:
        """``u`` (ndof,) with ``K u = F`` on the free dofs (zero on the fixed ones)."""
        F = self._check_vector("load", F)
        if self.fixed_dofs.size == 0:
            raise StructureInputError("clamped", f"a static analysis needs a support (the {self.what} is free)")
        u = np.zeros(self.ndof)
        u[self.free_dofs] = spd_lu(self.reduced(self.K)).solve(F[self.free_dofs])
        return u

    def natural_frequencies(self, n_modes=6, method="auto"):
        """Lowest ``n_modes`` natural frequencies [Hz] and mass-normalised mode shapes (ndof, n)
        of ``K phi = omega^2 M phi`` on the free dofs.

        ``method="dense"``: ``scipy.linalg.eigh`` of the reduced matrices; ``"sparse"``: ARPACK in
        shift-invert mode about 0 (``scipy.sparse.linalg.eigsh``, for large meshes); ``"auto"``: dense
        up to 1500 free dofs.  A sparse analysis needs a supported plate (``K`` regular)."""
        nf = self.free_dofs.size
        n = int(n_modes)
        if not (1 <= n <= nf):
            raise StructureInputError("n_modes", f"must lie in [1, {nf}], got {n_modes!r}")
        if method not in ("auto", "dense", "sparse"):
            raise StructureInputError("method", f"must be 'auto', 'dense' or 'sparse', got {method!r}")
        sparse = method == "sparse" or (method == "auto" and nf > 1500 and n < nf // 2
                                        and self.fixed_dofs.size > 0)
        if sparse:
            Kf = self.reduced(self.K)
            lu = spd_lu(Kf)
            op = spla.LinearOperator(Kf.shape, matvec=lu.solve, dtype=float)
            w2, V = spla.eigsh(Kf.tocsc(), k=n, M=self.reduced(self.M).tocsc(), sigma=0.0, OPinv=op)
            order = np.argsort(w2)
            w2, V = w2[order], V[:, order]
            V = V / np.sqrt(np.einsum("ij,ij->j", V, self.reduced(self.M) @ V))   # mass-normalise
        else:
            K = self.reduced(self.K).toarray()
            M = self.reduced(self.M).toarray()
            w2, V = scipy.linalg.eigh(0.5 * (K + K.T), 0.5 * (M + M.T), subset_by_index=[0, n - 1])
        phi = np.zeros((self.ndof, n))
        phi[self.free_dofs] = V
        return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi), phi

    def damping_ratio(self, omega: float) -> float:
        """Modal damping ratio of the Rayleigh damping, ``alpha1/(2 omega) + alpha2 omega/2``."""
        a1, a2 = self.rayleigh
        return a1 / (2.0 * omega) + a2 * omega / 2.0

    def strain_energy(self, u) -> float:
        u = np.asarray(u, dtype=float)
        return 0.5 * float(u @ (self.K @ u))

    def kinetic_energy(self, v) -> float:
        v = np.asarray(v, dtype=float)
        return 0.5 * float(v @ (self.M @ v))

    def _check_vector(self, key, F):
        F = np.asarray(F, dtype=float).reshape(-1)
        if F.shape != (self.ndof,) or not np.all(np.isfinite(F)):
            raise StructureInputError(key, f"must be finite with shape ({self.ndof},)")
        return F


class Plate(LinearModel):
    """A rectangular Mindlin-Reissner plate meshed with ``nx`` x ``ny`` MITC4 elements.

    Parameters
    ----------
    a, b : side lengths along x and y [m].  thickness : h [m].
    E : Young's modulus [Pa].  nu : Poisson's ratio.  density : rho [kg/m^3].
    nx, ny : elements along x and y.
    clamped : edges with all three dofs fixed (names from ``EDGES``).
    simply_supported : edges with ``w`` fixed only.
    rayleigh : ``(alpha1, alpha2)``, ``C = alpha1 M + alpha2 K``.

    Nodes are numbered ``n = j (nx + 1) + i`` at ``(i a/nx, j b/ny)``; node ``n`` owns dofs
    ``3n`` (w), ``3n + 1`` (theta_x), ``3n + 2`` (theta_y).
    """

    what = "plate"

    def __init__(self, a=1.0, b=1.0, thickness=0.01, E=1.0e9, nu=0.3, density=1000.0, nx=10, ny=10,
                 clamped=("x0",), simply_supported=(), rayleigh=(0.0, 0.0)):
        self.a = finite_positive("a", a)
        self.b = finite_positive("b", b)
        self.thickness = finite_positive("thickness", thickness)
        self.E = finite_positive("E", E)
        self.nu = finite_number("nu", nu)
        if not (-1.0 < self.nu < 0.5):
            raise StructureInputError("nu", f"must lie in (-1, 0.5), got {self.nu}")
        self.density = finite_positive("density", density)
        self.nx = _count("nx", nx)
        self.ny = _count("ny", ny)
        self.clamped = _edges("clamped", clamped)
        self.simply_supported = _edges("simply_supported", simply_supported)
        both = set(self.clamped) & set(self.simply_supported)
        if both:
            raise StructureInputError("simply_supported", f"edge {sorted(both)[0]!r} is also clamped")
        try:
            a1, a2 = (float(x) for x in rayleigh)
        except (TypeError, ValueError):
            raise StructureInputError("rayleigh", f"must be a pair (alpha1, alpha2), got {rayleigh!r}") from None
        for key, val in (("rayleigh.alpha1", a1), ("rayleigh.alpha2", a2)):
            if not math.isfinite(val) or val < 0.0:
                raise StructureInputError(key, f"must be finite and >= 0, got {val}")
        self.rayleigh = (a1, a2)
        self._build()

    # ------------------------------------------------------------------ mesh and matrices
    def _build(self):
        nx, ny = self.nx, self.ny
        xs = np.linspace(0.0, self.a, nx + 1)
        ys = np.linspace(0.0, self.b, ny + 1)
        X, Y = np.meshgrid(xs, ys)                     # (ny+1, nx+1): node j*(nx+1)+i
        self.nodes = np.column_stack([X.ravel(), Y.ravel()])
        i, j = np.meshgrid(np.arange(nx), np.arange(ny))
        n0 = (j * (nx + 1) + i).ravel()
        self.elements = np.column_stack([n0, n0 + 1, n0 + nx + 2, n0 + nx + 1])
        self.n_nodes = self.nodes.shape[0]
        self.ndof = 3 * self.n_nodes
        self.element_dofs = (3 * self.elements[:, :, None] + np.arange(3)).reshape(-1, 12)
        Ke, Me, fe = mitc4_element_matrices(self.nodes[self.elements], self.E, self.nu,
                                            self.thickness, self.density)
        self.K = self._assemble(Ke)
        self.M = self._assemble(Me)
        self._unit_pressure_e = fe
        a1, a2 = self.rayleigh
        self.C = (a1 * self.M + a2 * self.K).tocsr()
        fixed = []
        for edge in self.clamped:
            fixed.append((3 * self.edge_nodes(edge)[:, None] + np.arange(3)).ravel())
        for edge in self.simply_supported:
            fixed.append(3 * self.edge_nodes(edge))
        self.fixed_dofs = np.unique(np.concatenate(fixed)) if fixed else np.zeros(0, dtype=int)
        free = np.ones(self.ndof, dtype=bool)
        free[self.fixed_dofs] = False
        self.free_dofs = np.flatnonzero(free)

    def _assemble(self, Ae):
        rows = np.repeat(self.element_dofs, 12, axis=1).ravel()
        cols = np.tile(self.element_dofs, (1, 12)).ravel()
        return sp.coo_matrix((Ae.ravel(), (rows, cols)), shape=(self.ndof, self.ndof)).tocsr()

    def edge_nodes(self, edge: str) -> np.ndarray:
        """Node numbers on an edge (``"x0"``, ``"x1"``, ``"y0"``, ``"y1"``), in increasing order."""
        nx, ny = self.nx, self.ny
        grid = np.arange(self.n_nodes).reshape(ny + 1, nx + 1)
        table = {"x0": grid[:, 0], "x1": grid[:, -1], "y0": grid[0, :], "y1": grid[-1, :]}
        if edge not in table:
            raise StructureInputError("edge", f"must be one of {EDGES}, got {edge!r}")
        return table[edge].copy()

    @property
    def D(self) -> float:
        """Flexural rigidity ``E h^3 / (12 (1 - nu^2))``."""
        return self.E * self.thickness**3 / (12.0 * (1.0 - self.nu**2))

    @property
    def mass(self) -> float:
        return self.density * self.thickness * self.a * self.b

    # ------------------------------------------------------------------ loads
    def pressure_load(self, q) -> np.ndarray:
        """Consistent nodal forces ``int N_w^T q dA`` of a pressure along +z: ``q`` a number (uniform)
        or one value per element (ne,), constant over each element."""
        ne = self.elements.shape[0]
        qa = np.asarray(q, dtype=float)
        if qa.ndim == 0:
            qa = np.full(ne, float(qa))
        if qa.shape != (ne,) or not np.all(np.isfinite(qa)):
            raise StructureInputError("pressure", f"must be a finite number or {ne} element values")
        F = np.zeros(self.ndof)
        np.add.at(F, self.element_dofs.ravel(), (qa[:, None] * self._unit_pressure_e).ravel())
        return F

    def nodal_forces(self, nodes, fz=0.0, mx=0.0, my=0.0) -> np.ndarray:
        """A load vector of forces ``fz`` (along +z) and moments ``mx``, ``my`` (about +x, +y)
        at the given node numbers (scalars broadcast; repeated nodes add up)."""
        nodes = np.atleast_1d(np.asarray(nodes))
        if nodes.dtype.kind not in "iu" or np.any(nodes < 0) or np.any(nodes >= self.n_nodes):
            raise StructureInputError("nodes", f"must be node numbers in [0, {self.n_nodes})")
        F = np.zeros(self.ndof)
        for c, (key, val) in enumerate((("fz", fz), ("mx", mx), ("my", my))):
            v = np.broadcast_to(np.asarray(val, dtype=float), nodes.shape)
            if not np.all(np.isfinite(v)):
                raise StructureInputError(key, "must be finite")
            np.add.at(F, 3 * nodes + c, v)
        return F

    def locate(self, xy):
        """Element numbers and natural coordinates ``(r, s)`` of points ``xy`` (n, 2) of the plate."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        if xy.shape[1] != 2 or not np.all(np.isfinite(xy)):
            raise StructureInputError("points", "must be finite (n, 2) coordinates")
        tol = 1e-9 * max(self.a, self.b)
        if np.any(xy < -tol) or np.any(xy[:, 0] > self.a + tol) or np.any(xy[:, 1] > self.b + tol):
            raise StructureInputError("points", "lie outside the plate")
        hx, hy = self.a / self.nx, self.b / self.ny
        i = np.clip(np.floor(xy[:, 0] / hx).astype(int), 0, self.nx - 1)
        j = np.clip(np.floor(xy[:, 1] / hy).astype(int), 0, self.ny - 1)
        r = 2.0 * (xy[:, 0] - i * hx) / hx - 1.0
        s = 2.0 * (xy[:, 1] - j * hy) / hy - 1.0
        return j * self.nx + i, r, s

    def point_load(self, xy, fz) -> np.ndarray:
        """Nodal forces ``N_w(x_p)^T F_p`` of point forces ``fz`` (along +z) at points ``xy``; the total
        force and its moments about the x and y axes are those of the point forces (the bilinear
        ``N`` reproduce 1, x and y)."""
        e, r, s = self.locate(xy)
        fz = np.broadcast_to(np.asarray(fz, dtype=float), e.shape)
        if not np.all(np.isfinite(fz)):
            raise StructureInputError("fz", "must be finite")
        N = shape_functions(r, s)[0]
        F = np.zeros(self.ndof)
        np.add.at(F, 3 * self.elements[e].ravel(), (N * fz[:, None]).ravel())
        return F

    def deflection_at(self, u, xy) -> np.ndarray:
        """``w`` interpolated with the element shape functions at points ``xy`` (n, 2)."""
        e, r, s = self.locate(xy)
        N = shape_functions(r, s)[0]
        w = np.asarray(u, dtype=float)[0::3]
        return np.sum(N * w[self.elements[e]], axis=1)

    def _face_z(self, face):
        if face not in ("top", "bottom"):
            raise StructureInputError("face", f"must be 'top' (z = +h/2) or 'bottom' (z = -h/2), got {face!r}")
        return 0.5 * self.thickness * (1.0 if face == "top" else -1.0)

    def face_motion(self, u, xy, face) -> np.ndarray:
        """Displacements (n, 3) of the points ``(x, y, +-h/2)`` of a face (``"top"``/``"bottom"``) under
        the dof vector ``u`` (or velocities under a velocity vector): ``(z theta_y, -z theta_x, w)`` with
        ``w, theta`` interpolated by the element shape functions."""
        z = self._face_z(face)
        e, r, s = self.locate(xy)
        N = shape_functions(r, s)[0]
        U = np.asarray(u, dtype=float).reshape(-1, 3)[self.elements[e]]     # (n, 4, 3)
        w, tx, ty = (np.sum(N * U[:, :, c], axis=1) for c in range(3))
        return np.column_stack([z * ty, -z * tx, w])

    def face_load(self, xy, forces, face) -> np.ndarray:
        """Nodal forces and moments of point forces ``forces`` (n, 3) on a face: the transpose of
        :meth:`face_motion`, so ``F . face_motion(u) = face_load(F) . u`` for every ``u`` (the work of the
        point forces is that of the nodal loads).  The total ``F_z`` and the moments about the x and y axes
        through the mid-surface are kept exactly; the in-plane resultant is not carried (no membrane dofs)."""
        z = self._face_z(face)
        e, r, s = self.locate(xy)
        Fp = np.asarray(forces, dtype=float).reshape(-1, 3)
        if Fp.shape[0] != e.shape[0] or not np.all(np.isfinite(Fp)):
            raise StructureInputError("forces", f"must be finite with shape ({e.shape[0]}, 3)")
        N = shape_functions(r, s)[0]
        comp = np.column_stack([Fp[:, 2], -z * Fp[:, 1], z * Fp[:, 0]])       # (w, theta_x, theta_y)
        F = np.zeros(self.ndof)
        dofs = 3 * self.elements[e][:, :, None] + np.arange(3)                 # (n, 4, 3)
        np.add.at(F, dofs.ravel(), (N[:, :, None] * comp[:, None, :]).ravel())
        return F


def _count(key, n):
    if isinstance(n, float) and n.is_integer():
        n = int(n)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise StructureInputError(key, f"must be a positive integer, got {n!r}")
    return int(n)


def _edges(key, edges):
    if isinstance(edges, str):
        edges = (edges,)
    out = tuple(edges)
    for e in out:
        if e not in EDGES:
            raise StructureInputError(key, f"edges must be among {EDGES}, got {e!r}")
    if len(set(out)) != len(out):
        raise StructureInputError(key, f"names an edge twice: {list(out)}")
    return out
