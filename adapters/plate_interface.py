"""Interface mapping between a 3D Mindlin-Reissner plate and its structure-surface particles (kind 3).

The 3D counterpart of :mod:`adapters.mapping` (the 2D beam). The plate of :class:`structure_fem.Plate`
lives in its own frame ``0 <= x <= a, 0 <= y <= b, -h/2 <= z <= h/2``; :class:`PlateFrame` places it
in the scene: ``X = o + x e1 + y e2 + z n`` with ``o`` the corner ``(0, 0)`` of the mid-surface, ``e1``
along the side ``a``, ``e2`` along ``b`` and ``n = e1 x e2`` (the plate's ``+z``, pointing out of its
"top" face).

**Particles.** The plate is filled on the lattice of the fluid spacing l0: ``na = round(a / l0)``
stations along ``e1`` at ``x_i = (i + 1/2) a/na``, ``nb = round(b / l0)`` along ``e2`` at
``y_j = (j + 1/2) b/nb`` and ``nh = round(h / l0) >= 2`` layers at ``z_k = -h/2 + (k + 1/2) h/nh`` (two
layers are enough for the number density of wall-like particles, as for the beam).  The top layer is
wetted through the face ``z = +h/2`` (outward normal ``n``), the bottom one through ``z = -h/2``
(``-n``), the outer stations of a free edge through that edge (in-plane normal); a corner particle
belongs to each of its faces. Edges that are clamped or simply supported are closed (attached to a
support) and get no pressure force, nor do interior particles (the fluid's eq. 3 reaction, the
default load, goes to whichever structure particle the fluid pushes, and is mapped the same way).

**Kinematics** (linear, small rotations, the plate theory of structure_fem/plate.py): a particle at
``(x, y, z)`` in element ``e`` with natural coordinates ``(r, s)`` moves by::

    d_loc = (z theta_y, -z theta_x, w),   (w, theta_x, theta_y) = sum_a N_a(r, s) (w, theta_x, theta_y)_a

(``Plate.face_motion`` at ``z = +-h/2``; here each particle at its own height ``z``), ``X_p = X_p^0 +
R^T d_loc`` with ``R`` the rows ``e1, e2, n``; velocities likewise from the nodal rates. As one matrix
this is ``d_loc = P u`` (``P``: 3 n_p x ndof); the code applies it as the interpolation ``S`` (n_p x nn,
the shape functions) and the factors ``z``. A face normal ``n0`` turns with the interpolated
rotation vector ``theta = (theta_x, theta_y, 0)`` (Rodrigues' rotation by ``|theta|`` about ``theta``;
to first order ``n0 + theta x n0``), so the normals stay unit and a corner's faces stay orthogonal.

**Loads** (conservative, by virtual work): the nodal loads of particle forces ``f_p`` are
``F = P^T f_loc`` (``Plate.face_load``), so ``F . u = sum_p f_p . d_p`` for every ``u``::

    F_w,a += N_a f_n,   M_x,a += -z N_a f_2,   M_y,a += z N_a f_1          (f_loc = (f_1, f_2, f_n))

The bilinear ``N_a`` reproduce 1, x and y, so the total normal force and the moments about the
in-plane axes ``e1``, ``e2`` through any point of the mid-plane are those of the particle forces,
exactly for the reference geometry of the linear theory.

**Membrane** (``membrane = true``, the default of a plate entry; structure_fem/membrane.py): the
plate's plane-stress part adds the in-plane nodal displacements ``(u_1, u_2)`` (the in-plane part of
the nodal positions ``x``), which move every particle by ``S (u_1, u_2)`` along ``e1, e2``, and by the
same virtual work the in-plane nodal forces::

    F_1,a += N_a f_1,   F_2,a += N_a f_2

so all three components of the resultant and the moment about ``n`` are kept too: the structure receives
every component of the particle forces. Loads then travel as ``(nn, 5) = (F_w, M_x, M_y, F_1, F_2)``.
Without the membrane the in-plane resultant ``(sum f_1, sum f_2)`` and the moment about ``n`` are not
carried (they go straight to the supports; :meth:`PlateInterface.dropped` reports them): a pressure on
a free edge is in-plane, and only its moment ``z f`` about the mid-surface is kept; loads travel as
``(nn, 3) = (F_w, M_x, M_y)``, the bending dof order.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from structure_fem.plate import EDGES, shape_functions

from .mapping import MappingError

__all__ = ["PlateFrame", "PlateInterface", "plate_frame", "resultant3"]

#: outward normals (local frame) of the faces and edges a particle can be wetted through
_FACE_NORMALS = {"top": (0.0, 0.0, 1.0), "bottom": (0.0, 0.0, -1.0), "x0": (-1.0, 0.0, 0.0),
                 "x1": (1.0, 0.0, 0.0), "y0": (0.0, -1.0, 0.0), "y1": (0.0, 1.0, 0.0)}


def plate_frame(axis_a, axis_b=None, normal=None) -> np.ndarray:
    """The rows ``e1, e2, n`` (3, 3) of a plate's frame from its in-plane axes (``axis_b`` is made
    orthogonal to ``axis_a``) or from ``axis_a`` and the normal (``e2 = n x e1``)."""
    e1 = np.asarray(axis_a, float).reshape(3)
    if not np.all(np.isfinite(e1)) or np.linalg.norm(e1) == 0.0:
        raise MappingError("plate axis_a must be a finite non-zero 3-vector")
    e1 = e1 / np.linalg.norm(e1)
    if (axis_b is None) == (normal is None):
        raise MappingError("a plate's frame needs exactly one of axis_b and normal")
    if axis_b is not None:
        e2 = np.asarray(axis_b, float).reshape(3)
        e2 = e2 - (e2 @ e1) * e1
    else:
        nv = np.asarray(normal, float).reshape(3)
        e2 = np.cross(nv - (nv @ e1) * e1, e1)
    norm = np.linalg.norm(e2)
    if not np.isfinite(norm) or norm < 1e-9:
        raise MappingError("the plate's second axis (axis_b or normal) is parallel to axis_a or zero")
    e2 = e2 / norm
    return np.array([e1, e2, np.cross(e1, e2)])


class PlateFrame:
    """A plate's placement in the scene: the node grid of ``Plate(a, b, nx, ny)`` and the map between
    its dof vector ``u`` (ndof,) = (w, theta_x, theta_y) per node and the global nodal kinematics the
    participants exchange (per node, global frame)::

        x (nn, 3) node positions X^0 + w n,   theta (nn, 3) rotation vector theta_x e1 + theta_y e2,
        v, omega (nn, 3) their rates,          a, alpha (nn, 3) their second rates

    so that eq. 16 (:func:`adapters.mapping.extrapolate`) and the implicit motion
    (:func:`~adapters.mapping.interpolate`) apply unchanged."""

    def __init__(self, origin, axes, length, width, nx, ny):
        self.origin = np.asarray(origin, float).reshape(3)
        self.R = np.asarray(axes, float).reshape(3, 3)
        self.e1, self.e2, self.n = self.R
        self.length, self.width = float(length), float(width)
        self.nx, self.ny = int(nx), int(ny)
        xs = np.linspace(0.0, self.length, self.nx + 1)
        ys = np.linspace(0.0, self.width, self.ny + 1)
        X, Y = np.meshgrid(xs, ys)                        # node j (nx + 1) + i, as structure_fem.Plate
        self.nodes_local = np.column_stack([X.ravel(), Y.ravel()])
        self.nodes_ref = self.to_global(np.column_stack([self.nodes_local, np.zeros(len(self.nodes_local))]))
        i, j = np.meshgrid(np.arange(self.nx), np.arange(self.ny))
        n0 = (j * (self.nx + 1) + i).ravel()
        self.elements = np.column_stack([n0, n0 + 1, n0 + self.nx + 2, n0 + self.nx + 1])

    @property
    def n_nodes(self) -> int:
        return self.nodes_local.shape[0]

    def to_global(self, local) -> np.ndarray:
        """Points (n, 3) of the plate's frame in the scene."""
        return self.origin + np.asarray(local, float) @ self.R

    def to_local(self, points) -> np.ndarray:
        return (np.asarray(points, float) - self.origin) @ self.R.T

    def kinematics(self, u, v, a, membrane=None) -> dict:
        """The global nodal kinematics (class docstring) of dof vectors ``u``, ``v``, ``a`` (ndof,), plus the
        in-plane motion ``u_1 e1 + u_2 e2`` of the membrane's vectors ``membrane = (u, v, a)`` (2 nn, each)
        when the plate has one."""
        out = {}
        for (lin, rot), vec in ((("x", "theta"), u), (("v", "omega"), v), (("a", "alpha"), a)):
            q = np.asarray(vec, float).reshape(-1, 3)
            out[lin] = np.outer(q[:, 0], self.n)
            out[rot] = np.outer(q[:, 1], self.e1) + np.outer(q[:, 2], self.e2)
        if membrane is not None:
            for lin, vec in zip(("x", "v", "a"), membrane):
                q = np.asarray(vec, float).reshape(-1, 2)
                out[lin] = out[lin] + np.outer(q[:, 0], self.e1) + np.outer(q[:, 1], self.e2)
        out["x"] = out["x"] + self.nodes_ref
        return out

    def in_plane(self, x=None, v=None) -> np.ndarray:
        """The membrane's dof vector (2 nn,) = (u_1, u_2) per node: the in-plane parts ``(x - X^0) . e1``,
        ``. e2`` of global node positions ``x``, or of nodal velocities ``v`` for its rates."""
        d = (np.asarray(x, float).reshape(-1, 3) - self.nodes_ref if x is not None
             else np.asarray(v, float).reshape(-1, 3))
        return np.column_stack([d @ self.e1, d @ self.e2]).ravel()

    def dofs(self, x=None, theta=None) -> np.ndarray:
        """The dof vector (ndof,) of global nodal positions ``x`` (or rates, with ``x=None`` meaning zero
        displacement) and rotation vectors ``theta``: ``w = (x - X^0) . n``, ``theta_x = theta . e1``,
        ``theta_y = theta . e2`` (in-plane and drilling parts, which the plate cannot have, are ignored)."""
        u = np.zeros((self.n_nodes, 3))
        if x is not None:
            u[:, 0] = (np.asarray(x, float).reshape(-1, 3) - self.nodes_ref) @ self.n
        if theta is not None:
            th = np.asarray(theta, float).reshape(-1, 3)
            u[:, 1] = th @ self.e1
            u[:, 2] = th @ self.e2
        return u.ravel()

    def rates(self, v, omega) -> np.ndarray:
        """The dof-rate vector (ndof,) of nodal velocities and angular velocities (global)."""
        q = np.zeros((self.n_nodes, 3))
        q[:, 0] = np.asarray(v, float).reshape(-1, 3) @ self.n
        om = np.asarray(omega, float).reshape(-1, 3)
        q[:, 1] = om @ self.e1
        q[:, 2] = om @ self.e2
        return q.ravel()

    def locate(self, xy):
        """Element numbers and natural coordinates ``(r, s)`` of in-plane points (n, 2) (as
        ``structure_fem.Plate.locate``)."""
        xy = np.atleast_2d(np.asarray(xy, float))
        hx, hy = self.length / self.nx, self.width / self.ny
        i = np.clip(np.floor(xy[:, 0] / hx).astype(int), 0, self.nx - 1)
        j = np.clip(np.floor(xy[:, 1] / hy).astype(int), 0, self.ny - 1)
        return j * self.nx + i, 2.0 * (xy[:, 0] - i * hx) / hx - 1.0, 2.0 * (xy[:, 1] - j * hy) / hy - 1.0

    def nodal_resultant(self, loads, about=(0.0, 0.0, 0.0)):
        """Total force (3,) and moment (3,) about ``about`` of nodal loads (nn, 3) = (F_w, M_x, M_y), or
        (nn, 5) = (F_w, M_x, M_y, F_1, F_2) with the membrane's, at the reference nodes."""
        L = np.asarray(loads, float).reshape(self.n_nodes, -1)
        f = np.outer(L[:, 0], self.n)
        if L.shape[1] == 5:
            f = f + np.outer(L[:, 3], self.e1) + np.outer(L[:, 4], self.e2)
        m = np.outer(L[:, 1], self.e1) + np.outer(L[:, 2], self.e2)
        F, M = resultant3(self.nodes_ref, f, about)
        return F, M + m.sum(axis=0)


class PlateInterface:
    """Structure-surface particles of one rectangular plate (module docstring).

    Parameters
    ----------
    origin : corner (x = 0, y = 0) of the mid-surface, 3-vector
    axes : rows e1, e2, n (:func:`plate_frame`)
    length, width, thickness : a, b, h [m]
    elements : (nx, ny) MITC4 elements of the plate
    spacing : particle spacing l0 of the fluid
    closed : edges (``"x0"``, ``"x1"``, ``"y0"``, ``"y1"``) attached to a support, never wetted
    faces : which of ``"top"``, ``"bottom"`` are wetted
    name : label used in error messages
    membrane : the plate has its membrane (structure_fem/membrane.py): the particles move in-plane with
        it, and the nodal loads carry the in-plane forces (``(nn, 5)``, module docstring)
    """

    def __init__(self, origin, axes, length, width, thickness, elements, spacing, closed=("x0",),
                 faces=("top", "bottom"), name="plate", membrane=False):
        self.name = name
        self.membrane = bool(membrane)
        nx, ny = (int(v) for v in elements)
        self.frame = PlateFrame(origin, axes, length, width, nx, ny)
        self.length, self.width, self.thickness = float(length), float(width), float(thickness)
        self.spacing = float(spacing)
        for e in closed:
            if e not in EDGES:
                raise MappingError(f"structure {name!r}: unknown edge {e!r} (edges: {', '.join(EDGES)})")
        for f in faces:
            if f not in ("top", "bottom"):
                raise MappingError(f"structure {name!r}: unknown face {f!r} (faces: top, bottom)")
        nh = int(round(self.thickness / self.spacing))
        if nh < 2:
            raise MappingError(
                f"structure {name!r}: thickness {self.thickness:g} m is less than two particle layers "
                f"at spacing {self.spacing:g} m (need spacing <= {self.thickness / 2:g} m)")
        na, nb = int(round(self.length / self.spacing)), int(round(self.width / self.spacing))
        if na < 1 or nb < 1:
            raise MappingError(f"structure {name!r}: length or width is shorter than one spacing")
        self.n_stations = (na, nb)
        self.n_across = nh
        self.ds = (self.length / na, self.width / nb, self.thickness / nh)
        i, j, k = (g.ravel() for g in np.meshgrid(np.arange(na), np.arange(nb), np.arange(nh), indexing="ij"))
        self.local = np.column_stack([(i + 0.5) * self.ds[0], (j + 0.5) * self.ds[1],
                                      -0.5 * self.thickness + (k + 0.5) * self.ds[2]])
        self.elem, r, s = self.frame.locate(self.local[:, :2])
        self.N = shape_functions(r, s)[0]                                    # (n_p, 4)
        # which faces each particle is wetted through, with the area it stands for on each
        free = [e for e in EDGES if e not in closed]
        on = {"top": k == nh - 1, "bottom": k == 0, "x0": i == 0, "x1": i == na - 1, "y0": j == 0,
              "y1": j == nb - 1}
        area = {"top": self.ds[0] * self.ds[1], "bottom": self.ds[0] * self.ds[1],
                "x0": self.ds[1] * self.ds[2], "x1": self.ds[1] * self.ds[2],
                "y0": self.ds[0] * self.ds[2], "y1": self.ds[0] * self.ds[2]}
        self.wetted = {f: on[f] for f in (*faces, *free)}
        self.area = {f: area[f] for f in self.wetted}
        # the interpolation S (n_p, nn): row p holds N_a(r_p, s_p) at the element's nodes
        nodes = self.frame.elements[self.elem]
        self.S = sp.csr_matrix((self.N.ravel(), (np.repeat(np.arange(self.n_particles), 4), nodes.ravel())),
                               shape=(self.n_particles, self.frame.n_nodes))
        self._ST = self.S.T.tocsr()
        self._z = self.local[:, 2].copy()
        self._x_ref = self.frame.to_global(self.local)
        # the wetted particles, the sum of their faces' reference normals (normalised: normals) and the
        # sum of area times normal (particle_forces), local frame; a rotation carries both
        n0 = np.zeros((self.n_particles, 3))
        a0 = np.zeros((self.n_particles, 3))
        for f, m in self.wetted.items():
            n0[m] += _FACE_NORMALS[f]
            a0[m] += self.area[f] * np.asarray(_FACE_NORMALS[f])
        self._wet = np.flatnonzero(np.linalg.norm(n0, axis=1) > 0)
        self._n0 = n0[self._wet] / np.linalg.norm(n0[self._wet], axis=1)[:, None]
        self._a0 = a0[self._wet]

    # ------------------------------------------------------------------ geometry
    @property
    def n_particles(self) -> int:
        return self.local.shape[0]

    @property
    def n_nodes(self) -> int:
        return self.frame.n_nodes

    @property
    def load_columns(self) -> int:
        """Values per node of :meth:`nodal_loads`: 5 with the membrane, 3 without."""
        return 5 if self.membrane else 3

    @property
    def nodes_ref(self) -> np.ndarray:
        return self.frame.nodes_ref

    @property
    def P(self):
        """The motion matrix (3 n_p, ndof): ``d_loc = P u`` (module docstring), rows ``3p + (0, 1, 2)``;
        built on demand (the mapping itself works with the interpolation ``S``)."""
        n_p = self.n_particles
        nodes = self.frame.elements[self.elem]                               # (n_p, 4)
        z = self.local[:, 2:3]
        rows = np.concatenate([np.repeat(3 * np.arange(n_p) + c, 4) for c in range(3)])
        cols = np.concatenate([(3 * nodes + 2).ravel(), (3 * nodes + 1).ravel(), (3 * nodes).ravel()])
        vals = np.concatenate([(z * self.N).ravel(), (-z * self.N).ravel(), self.N.ravel()])
        return sp.csr_matrix((vals, (rows, cols)), shape=(3 * n_p, 3 * self.n_nodes))

    def reference_positions(self) -> np.ndarray:
        """Particle positions of the undeformed plate, (n_particles, 3)."""
        return self._x_ref.copy()

    def inside(self, points, margin=0.0) -> np.ndarray:
        """Mask of points inside the undeformed plate box grown by ``margin``."""
        q = self.frame.to_local(points)
        return ((q[:, 0] > -margin) & (q[:, 0] < self.length + margin) & (q[:, 1] > -margin)
                & (q[:, 1] < self.width + margin) & (np.abs(q[:, 2]) < 0.5 * self.thickness + margin))

    def _local_motion(self, u) -> np.ndarray:
        """``d_loc = (z theta_y, -z theta_x, w)`` (n_p, 3) of a dof vector: ``P u`` through ``S``."""
        q = self.S @ np.asarray(u, float).reshape(-1, 3)                     # (w, theta_x, theta_y) at p
        return np.column_stack([self._z * q[:, 2], -self._z * q[:, 1], q[:, 0]])

    def displacements(self, u, m=None) -> np.ndarray:
        """Particle displacements (n_p, 3), global, of a dof vector ``u`` (or velocities of a rate vector),
        with the in-plane ``S m`` of a membrane dof vector ``m`` (2 nn,) when given."""
        d = self._local_motion(u)
        if m is not None:
            d[:, :2] += self.S @ np.asarray(m, float).reshape(-1, 2)
        return d @ self.frame.R

    def positions(self, x, theta) -> np.ndarray:
        """Particle positions from global node positions x (nn, 3) and rotation vectors theta (nn, 3)."""
        m = self.frame.in_plane(x) if self.membrane else None
        return self._x_ref + self.displacements(self.frame.dofs(x, theta), m)

    def velocities(self, theta, v, omega) -> np.ndarray:
        """Particle velocities from nodal velocities v (nn, 3) and angular velocities omega (nn, 3)
        (``theta`` is not needed by the linear theory; kept for the beam's signature)."""
        m = self.frame.in_plane(v=v) if self.membrane else None
        return self.displacements(self.frame.rates(v, omega), m)

    def _rotations(self, theta, rows=None) -> np.ndarray:
        """Interpolated local rotation vectors (theta_x, theta_y, 0) at the particles (n_p, 3) (or at
        the particles ``rows``)."""
        u = self.frame.dofs(None, theta).reshape(-1, 3)
        S = self.S if rows is None else self.S[rows]
        out = np.zeros((S.shape[0], 3))
        out[:, :2] = S @ u[:, 1:]
        return out

    def _turn(self, rot, vec) -> np.ndarray:
        """``vec`` (n, 3) turned by the rotation vectors ``rot`` (n, 3) (Rodrigues, local frame), global:
        ``v cos phi + (sin phi / phi) rot x v + ((1 - cos phi) / phi^2) rot (rot . v)``."""
        phi = np.linalg.norm(rot, axis=1)
        s1 = np.sinc(phi / np.pi)[:, None]                                   # sin(phi) / phi
        c1 = 0.5 * np.sinc(phi / (2.0 * np.pi))[:, None] ** 2                # (1 - cos phi) / phi^2
        out = vec * np.cos(phi)[:, None] + s1 * np.cross(rot, vec) + c1 * rot * np.sum(rot * vec, axis=1)[:, None]
        return out @ self.frame.R

    def face_normals(self, theta) -> dict:
        """{face: global outward normals (n_p, 3) of that face, turned with the plate}; each face's
        array is meaningful where the particle is wetted through it (``self.wetted[face]``)."""
        rot = self._rotations(theta)
        return {f: self._turn(rot, np.broadcast_to(np.asarray(_FACE_NORMALS[f]), rot.shape)) for f in self.wetted}

    def normals(self, theta) -> np.ndarray:
        """Outward unit normals of the wetted particles (n_particles, 3); zero inside the plate and on
        closed edges. A particle on several faces gets the normalised sum of their normals."""
        out = np.zeros((self.n_particles, 3))
        out[self._wet] = self._turn(self._rotations(theta, self._wet), self._n0)
        return out

    # --------------------------------------------------------------------- loads
    def particle_forces(self, theta, pressure) -> np.ndarray:
        """Pressure forces ``-p n_out dA`` of the wetted particles (n_particles, 3) [N], summed over a
        particle's faces (dA: ds_1 ds_2 on the top and bottom faces, ds ds_h on an edge)."""
        p = np.asarray(pressure, float).reshape(-1)
        f = np.zeros((self.n_particles, 3))
        f[self._wet] = -p[self._wet, None] * self._turn(self._rotations(theta, self._wet), self._a0)
        return f

    def nodal_loads(self, x, theta, forces) -> np.ndarray:
        """Work-consistent nodal loads (nn, 3) = (F_w, M_x, M_y) of global particle forces (n_p, 3):
        ``P^T f_loc`` (module docstring; ``x`` and ``theta`` unused by the linear theory); with the
        membrane (nn, 5), the in-plane ``F_1, F_2 = S^T (f_1, f_2)`` appended."""
        f_loc = np.asarray(forces, float).reshape(-1, 3) @ self.frame.R.T
        cols = [f_loc[:, 2], -self._z * f_loc[:, 1], self._z * f_loc[:, 0]]
        if self.membrane:
            cols += [f_loc[:, 0], f_loc[:, 1]]
        return self._ST @ np.column_stack(cols)

    def pressure_loads(self, x, theta, pressure) -> np.ndarray:
        """Nodal loads (nn, 3) of the particle pressures (n_particles,)."""
        return self.nodal_loads(x, theta, self.particle_forces(theta, pressure))

    def dropped(self, forces) -> dict:
        """What the plate does not carry of particle forces (n_p, 3): the in-plane resultant ``force``
        (3,), global, and the ``moment`` about the normal through the origin (the plate's drilling
        moment), each beside the magnitude ``total`` of the summed forces for a relative share. A plate with its
        membrane drops nothing (zeros): its in-plane nodal forces keep the resultant and, the bilinear shape
        functions reproducing x and y, the moment about n."""
        f = np.asarray(forces, float).reshape(-1, 3)
        f_loc = f @ self.frame.R.T
        if self.membrane:
            return {"force": np.zeros(3), "moment": 0.0, "total": float(np.linalg.norm(f.sum(axis=0)))}
        F_in = f_loc[:, :2].sum(axis=0)
        m_n = float(np.sum(self.local[:, 0] * f_loc[:, 1] - self.local[:, 1] * f_loc[:, 0]))
        return {"force": F_in[0] * self.frame.e1 + F_in[1] * self.frame.e2, "moment": m_n,
                "total": float(np.linalg.norm(f.sum(axis=0)))}

    def description(self) -> dict:
        return {"name": self.name, "n_particles": self.n_particles, "layers": self.n_across,
                "stations": list(self.n_stations), "membrane": self.membrane}


def resultant3(points, forces, about=(0.0, 0.0, 0.0)):
    """Total force (3,) and moment (3,) about ``about`` of forces (n, 3) at points (n, 3)."""
    f = np.asarray(forces, float).reshape(-1, 3)
    r = np.asarray(points, float).reshape(-1, 3) - np.asarray(about, float)
    return f.sum(axis=0), np.cross(r, f).sum(axis=0)
