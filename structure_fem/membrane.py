"""The in-plane (membrane) part of a flat plate: plane stress on the mesh of a :class:`~structure_fem.plate.Plate`.

A flat plate in the linear theory carries two uncoupled problems: bending (``w``, ``theta_x``, ``theta_y``;
structure_fem/plate.py) and plane stress in its mid-surface (``u``, ``v`` along its x and y axes), here.
Together they are the flat shell that receives every component of a load on the plate's faces and
edges: the in-plane forces of water flowing past a free edge, which bending alone drops. Two dofs a
node, in this order::

    u  in-plane displacement along +x,   v  in-plane displacement along +y

so a point at any height moves by ``(u, v, 0)`` in addition to its bending motion. Plane stress
(e.g. Hughes 1987, *The Finite Element Method*, sec. 3.10; Zienkiewicz & Taylor, vol. 1, ch. 6)::

    eps = (u,x,  v,y,  u,y + v,x)                                               (M1)
    U = 1/2 int eps^T D_m eps dA,  D_m = E h / (1 - nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu)/2]]   (M2)

Element: the bilinear quadrilateral with the incompatible modes ``1 - r^2`` and ``1 - s^2`` of Wilson,
Taylor, Doherty & Ghaboussi (1973) in the form of Taylor, Beresford & Wilson (1976, Int. J. Numer.
Meth. Eng. 10:1211-1219; "QM6"), condensed statically element by element::

    K_e = K_cc - K_ci K_ii^-1 K_ic                                              (M3)

The plain bilinear element is too stiff in in-plane bending (parasitic shear); with the two modes
per direction it represents pure bending of a rectangle exactly, and a slender cantilever loaded at its
end in its plane within 0.4 % of Timoshenko's beam on 10 x 1 elements (``tests/structure/test_membrane.py``).
The consistent mass
``M = int rho h N^T N dA`` (compatible shape functions only), 2 x 2 Gauss points throughout, and
Rayleigh damping ``C = alpha1 M + alpha2 K`` with the plate's ``rayleigh``.

Supports: an edge that the plate clamps or simply supports is held in its plane as well (``u = v = 0``,
a hinged support); a free edge is free. :class:`~structure_fem.plate_dynamics.PlateSolver` steps a
:class:`Membrane` as it steps a plate.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import StructureInputError
from .plate import _GAUSS, LinearModel, Plate, _jacobian, shape_functions

__all__ = ["Membrane", "q4_membrane_matrices"]


def q4_membrane_matrices(X, E, nu, h, rho):
    """Stiffness (M3) and consistent mass of plane-stress quadrilaterals with incompatible modes,
    vectorised over the elements: ``X`` (ne, 4, 2) node coordinates, counter-clockwise; returns
    ``K`` (ne, 8, 8) and ``M`` (ne, 8, 8) in the dof order (u, v) per node."""
    X = np.asarray(X, dtype=float)
    ne = X.shape[0]
    Dm = E * h / (1.0 - nu * nu) * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    Kcc = np.zeros((ne, 8, 8))
    Kci = np.zeros((ne, 8, 4))
    Kii = np.zeros((ne, 4, 4))
    M = np.zeros((ne, 8, 8))
    # the incompatible modes' derivatives use the Jacobian of the element centre, scaled by
    # det J0 / det J (Taylor et al. 1976), so that the element passes the patch test
    J0 = _jacobian(X, 0.0, 0.0)
    det0 = J0[:, 0, 0] * J0[:, 1, 1] - J0[:, 0, 1] * J0[:, 1, 0]
    J0inv = np.linalg.inv(J0)
    for r, s in _GAUSS:
        N, Nr, Ns = shape_functions(r, s)
        J = _jacobian(X, r, s)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        if np.any(det <= 0.0):
            raise StructureInputError("mesh", "an element is inverted or degenerate (det J <= 0)")
        dN = np.linalg.inv(J) @ np.stack([np.broadcast_to(Nr, (ne, 4)), np.broadcast_to(Ns, (ne, 4))], axis=1)
        Nx, Ny = dN[:, 0], dN[:, 1]
        Bc = np.zeros((ne, 3, 8))                      # (M1) of the compatible field
        Bc[:, 0, 0::2] = Nx
        Bc[:, 1, 1::2] = Ny
        Bc[:, 2, 0::2] = Ny
        Bc[:, 2, 1::2] = Nx
        # modes (1 - r^2), (1 - s^2): d/dr = (-2r, 0), d/ds = (0, -2s)
        dI = (det0 / det)[:, None, None] * (J0inv @ np.array([[-2.0 * r, 0.0], [0.0, -2.0 * s]]))
        Ix, Iy = dI[:, 0], dI[:, 1]                    # (ne, 2): x- and y-derivatives of the two modes
        Bi = np.zeros((ne, 3, 4))                      # alpha = (u-modes 1, 2, v-modes 1, 2)
        Bi[:, 0, 0:2] = Ix
        Bi[:, 1, 2:4] = Iy
        Bi[:, 2, 0:2] = Iy
        Bi[:, 2, 2:4] = Ix
        w = det[:, None, None]
        Kcc += w * np.einsum("eki,kl,elj->eij", Bc, Dm, Bc, optimize=True)
        Kci += w * np.einsum("eki,kl,elj->eij", Bc, Dm, Bi, optimize=True)
        Kii += w * np.einsum("eki,kl,elj->eij", Bi, Dm, Bi, optimize=True)
        Nm = np.zeros((2, 8))
        Nm[0, 0::2] = N
        Nm[1, 1::2] = N
        M += w * (rho * h) * (Nm.T @ Nm)
    K = Kcc - Kci @ np.linalg.solve(Kii, np.transpose(Kci, (0, 2, 1)))
    return 0.5 * (K + np.transpose(K, (0, 2, 1))), M


class Membrane(LinearModel):
    """The plane-stress membrane of a :class:`~structure_fem.plate.Plate`: its mesh, material, supports
    and Rayleigh damping (module docstring); statics, modes and energies as the plate's
    (:class:`~structure_fem.plate.LinearModel`). Node ``n`` owns dofs ``2n`` (u) and ``2n + 1`` (v)."""

    what = "membrane"

    def __init__(self, plate: Plate):
        if not isinstance(plate, Plate):
            raise StructureInputError("plate", "must be a structure_fem.Plate")
        self.plate = plate
        self.nodes, self.elements, self.n_nodes = plate.nodes, plate.elements, plate.n_nodes
        self.ndof = 2 * self.n_nodes
        self.element_dofs = (2 * self.elements[:, :, None] + np.arange(2)).reshape(-1, 8)
        Ke, Me = q4_membrane_matrices(self.nodes[self.elements], plate.E, plate.nu, plate.thickness, plate.density)
        rows = np.repeat(self.element_dofs, 8, axis=1).ravel()
        cols = np.tile(self.element_dofs, (1, 8)).ravel()
        shape = (self.ndof, self.ndof)
        self.K = sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=shape).tocsr()
        self.M = sp.coo_matrix((Me.ravel(), (rows, cols)), shape=shape).tocsr()
        a1, a2 = plate.rayleigh
        self.rayleigh = plate.rayleigh
        self.C = (a1 * self.M + a2 * self.K).tocsr()
        held = [plate.edge_nodes(e) for e in (*plate.clamped, *plate.simply_supported)]
        nodes = np.unique(np.concatenate(held)) if held else np.zeros(0, dtype=int)
        self.fixed_dofs = (2 * nodes[:, None] + np.arange(2)).ravel()
        free = np.ones(self.ndof, dtype=bool)
        free[self.fixed_dofs] = False
        self.free_dofs = np.flatnonzero(free)

    def point_load(self, xy, f) -> np.ndarray:
        """Nodal forces ``N(x_p)^T f_p`` of in-plane point forces ``f`` (n, 2) at points ``xy`` (n, 2); the
        bilinear ``N`` reproduce 1, x and y, so the resultant and its moment about the normal are kept."""
        e, r, s = self.plate.locate(xy)
        f = np.asarray(f, dtype=float).reshape(-1, 2)
        if f.shape[0] != e.shape[0] or not np.all(np.isfinite(f)):
            raise StructureInputError("forces", f"must be finite with shape ({e.shape[0]}, 2)")
        N = shape_functions(r, s)[0]
        F = np.zeros(self.ndof)
        dofs = 2 * self.elements[e][:, :, None] + np.arange(2)                 # (n, 4, 2)
        np.add.at(F, dofs.ravel(), (N[:, :, None] * f[:, None, :]).ravel())
        return F

    def edge_traction(self, edge, traction) -> np.ndarray:
        """Consistent nodal forces of an in-plane traction along an edge (``"x0"``, ...): ``traction(x, y)
        -> (t_x, t_y)`` [N/m of edge], taken linear between the edge's nodes (exact for a traction linear on
        each segment)."""
        nodes = self.plate.edge_nodes(edge)
        X = self.nodes[nodes]
        T = np.array([np.asarray(traction(x, y), dtype=float).reshape(2) for x, y in X])
        if not np.all(np.isfinite(T)):
            raise StructureInputError("traction", "must be finite")
        L = np.linalg.norm(np.diff(X, axis=0), axis=1)[:, None]
        F = np.zeros(self.ndof)
        for c in range(2):
            np.add.at(F, 2 * nodes[:-1] + c, L[:, 0] * (2.0 * T[:-1, c] + T[1:, c]) / 6.0)
            np.add.at(F, 2 * nodes[1:] + c, L[:, 0] * (T[:-1, c] + 2.0 * T[1:, c]) / 6.0)
        return F

    def displacement_at(self, u, xy) -> np.ndarray:
        """``(u, v)`` (n, 2) interpolated at the points ``xy`` (n, 2)."""
        e, r, s = self.plate.locate(xy)
        N = shape_functions(r, s)[0]
        U = np.asarray(u, dtype=float).reshape(-1, 2)[self.elements[e]]         # (n, 4, 2)
        return np.einsum("na,nac->nc", N, U)
