"""The beam model: geometry, material, mesh and the discrete operators.

A plate of length ``L`` and thickness ``h`` clamped at ``root`` and pointing along the unit
vector ``direction`` is modelled per unit width as a 2D beam (``A = h``, ``I = h^3/12``,
mass per unit length ``m = rho h``), optionally in plane strain (``E' = E/(1 - nu^2)``, the
bending stiffness of a wide plate).  ``n_elements`` equal elements, nodes numbered from the
root (node 0, clamped) to the tip (node ``n_elements``).

``geometry="linear"``: small-displacement Euler-Bernoulli beam, ``f_int = K0 u``.
``geometry="corotational"``: Crisfield's co-rotational beam (large rotations, small
strains), see :mod:`structure_fem.elements`.

Mass.  The consistent (Hermite) mass matrix of the undeformed configuration is used for both
geometries and held constant.  For the co-rotational beam this is the usual constant-mass
approximation (cf. Crisfield 1997, vol. 2, on non-linear dynamics): each element's total mass and its rigid
translation inertia are exact in any orientation; only the small difference between the
axial (linear) and transverse (cubic) distribution of its mass inside the element is not
rotated with it.  A constant ``M`` keeps the kinetic energy a fixed quadratic form (no
gyroscopic terms), which is what the energy tests check.

Rayleigh damping ``C = alpha1 M + alpha2 K_d`` (Zhang, Zou & Wan 2017 eq. 12; docs/method.md).  Which ``K_d``:

* ``rayleigh_stiffness="material"`` (default): the *material* part of the tangent
  stiffness at the start of the step, ``K_d = sum_e B_e(u_n)^T D_l B_e(u_n)``.  Then
  ``alpha2 K_d v = sum_e B^T (alpha2 D_l) (B v)`` is exactly a damping proportional to the
  rate of the co-rotated local deformations: it does not damp rigid rotations of deformed
  parts of the beam (an initial stiffness ``K0`` would: a rotated element's transverse
  velocity looks like axial straining to ``K0``), and it is positive semi-definite even under
  compression.  For the linear beam, and at ``u_n = 0``, it equals ``K0``.
* ``"tangent"``: the full consistent tangent ``K_t(u_n)`` at the start of the step
  (includes the geometric, initial-stress part).
* ``"initial"``: the constant initial stiffness ``K0``.

``C`` is held fixed within a time step (so the Newton Jacobian is exact) and recomputed at
the start of every step for the co-rotational beam.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import assembly as asm
from .elements import corot_assemble, linear_element_global
from .errors import StructureInputError, finite_positive, unit_vector2, vector2

__all__ = ["Beam", "GEOMETRIES", "RAYLEIGH_STIFFNESS"]

GEOMETRIES = ("corotational", "linear")
RAYLEIGH_STIFFNESS = ("material", "tangent", "initial")


@dataclass
class Beam:
    """A clamped-free 2D beam (per unit width).

    Parameters
    ----------
    root : (2,) clamped end [m].
    direction : (2,) vector root -> tip (normalised here; must not be zero).
    length, thickness : [m].
    density : [kg/m^3].
    E : Young's modulus [Pa].  nu : Poisson's ratio (used with ``plane_strain``).
    n_elements : number of equal elements.
    rayleigh : ``(alpha1, alpha2)``, ``C = alpha1 M + alpha2 K_d`` (see module docstring).
    geometry : ``"corotational"`` (default) or ``"linear"``.
    plane_strain : use ``E/(1 - nu^2)`` (wide plate).
    rayleigh_stiffness : ``"material"`` (default), ``"tangent"`` or ``"initial"``.
    """

    # (duplicates pairs these declarations with other dataclasses' fields by shape only: no shared logic)
    root: np.ndarray = field(default_factory=lambda: np.zeros(2))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0]))
    length: float = 1.0
    thickness: float = 0.01
    density: float = 1000.0
    E: float = 1.0e9
    nu: float = 0.3
    n_elements: int = 20
    rayleigh: tuple = (0.0, 0.0)
    geometry: str = "corotational"
    plane_strain: bool = False
    rayleigh_stiffness: str = "material"

    def __post_init__(self):
        self.root = vector2("root", self.root)
        self.direction = unit_vector2("direction", self.direction)
        self.length = finite_positive("length", self.length)
        self.thickness = finite_positive("thickness", self.thickness)
        self.density = finite_positive("density", self.density)
        self.E = finite_positive("E", self.E)
        try:
            self.nu = float(self.nu)
        except (TypeError, ValueError):
            raise StructureInputError("nu", f"must be a number, got {self.nu!r}") from None
        if not (-1.0 < self.nu < 0.5):
            raise StructureInputError("nu", f"must lie in (-1, 0.5), got {self.nu}")
        ne = self.n_elements
        if isinstance(ne, bool) or not isinstance(ne, (int, np.integer)):
            if isinstance(ne, float) and ne.is_integer():
                ne = int(ne)
            else:
                raise StructureInputError("n_elements", f"must be an integer, got {ne!r}")
        if ne < 1:
            raise StructureInputError("n_elements", f"must be at least 1, got {ne}")
        self.n_elements = int(ne)
        try:
            a1, a2 = (float(x) for x in self.rayleigh)
        except (TypeError, ValueError):
            raise StructureInputError("rayleigh", f"must be a pair (alpha1, alpha2), got "
                                      f"{self.rayleigh!r}") from None
        for key, a in (("rayleigh.alpha1", a1), ("rayleigh.alpha2", a2)):
            if not math.isfinite(a) or a < 0.0:
                raise StructureInputError(key, f"must be finite and >= 0, got {a}")
        self.rayleigh = (a1, a2)
        if self.geometry not in GEOMETRIES:
            raise StructureInputError("geometry", f"must be one of {GEOMETRIES}, "
                                      f"got {self.geometry!r}")
        if self.rayleigh_stiffness not in RAYLEIGH_STIFFNESS:
            raise StructureInputError("rayleigh_stiffness", f"must be one of "
                                      f"{RAYLEIGH_STIFFNESS}, got {self.rayleigh_stiffness!r}")
        self.plane_strain = bool(self.plane_strain)
        self._build()

    # ------------------------------------------------------------------ mesh and operators
    def _build(self):
        ne = self.n_elements
        nn = ne + 1
        s = np.linspace(0.0, self.length, nn)
        self.s = s                                            # reference arc length
        self.X0 = self.root[None, :] + s[:, None] * self.direction[None, :]
        dX = np.diff(self.X0, axis=0)
        self.L0 = np.hypot(dX[:, 0], dX[:, 1])
        self.beta0 = np.arctan2(dX[:, 1], dX[:, 0])
        self.angle0 = float(math.atan2(self.direction[1], self.direction[0]))
        self.EA_e = np.full(ne, self.EA)
        self.EI_e = np.full(ne, self.EI)
        self.fixed_dofs = np.array([0, 1, 2], dtype=np.int64)
        ndof = 3 * nn
        self.M_band = asm.new_band(ndof)
        self.K0_band = asm.new_band(ndof)
        Ke = np.empty((ne, 6, 6))
        Me = np.empty((ne, 6, 6))
        for e in range(ne):
            Ke[e], Me[e] = linear_element_global(self.EA, self.EI, self.mass_per_length,
                                                 self.L0[e], self.beta0[e])
        asm.assemble_elements(Ke, self.K0_band, asm.KU)
        asm.assemble_elements(Me, self.M_band, asm.KU)
        self._work_f = np.zeros(ndof)

    @property
    def n_nodes(self) -> int:
        return self.n_elements + 1

    @property
    def ndof(self) -> int:
        return 3 * self.n_nodes

    @property
    def E_eff(self) -> float:
        """Effective modulus: ``E/(1 - nu^2)`` in plane strain, else ``E``."""
        return self.E / (1.0 - self.nu**2) if self.plane_strain else self.E

    @property
    def area(self) -> float:
        return self.thickness                       # per unit width

    @property
    def inertia(self) -> float:
        return self.thickness**3 / 12.0             # per unit width

    @property
    def EA(self) -> float:
        return self.E_eff * self.area

    @property
    def EI(self) -> float:
        return self.E_eff * self.inertia

    @property
    def mass_per_length(self) -> float:
        return self.density * self.area

    @property
    def nonlinear(self) -> bool:
        return self.geometry == "corotational"

    # ------------------------------------------------------------------ internal forces
    def internal_force(self, u: np.ndarray) -> np.ndarray:
        """``f_int(u)`` (ndof,)."""
        if not self.nonlinear:
            return asm.band_matvec(self.K0_band, u, asm.KL, asm.KU)
        f = np.empty(self.ndof)
        corot_assemble(self.X0, u, self.L0, self.beta0, self.EA_e, self.EI_e, 0, f,
                       self._dummy_band(), asm.KU)
        return f

    def _dummy_band(self):
        return np.zeros((1, 1))

    def internal_force_tangent(self, u: np.ndarray, part: str = "tangent"):
        """``(f_int(u), K(u))``, ``K`` in compact band storage.

        ``part="tangent"``: consistent tangent; ``"material"``: ``B^T D_l B`` only.
        For the linear beam both are ``K0``.
        """
        if not self.nonlinear:
            return asm.band_matvec(self.K0_band, u, asm.KL, asm.KU), self.K0_band.copy()
        f = np.empty(self.ndof)
        band = asm.new_band(self.ndof)
        corot_assemble(self.X0, u, self.L0, self.beta0, self.EA_e, self.EI_e,
                       1 if part == "tangent" else 2, f, band, asm.KU)
        return f, band

    def damping_stiffness(self, u: np.ndarray) -> np.ndarray:
        """The ``K_d`` of the Rayleigh damping at displacement ``u`` (module docstring)."""
        if not self.nonlinear or self.rayleigh_stiffness == "initial":
            return self.K0_band
        return self.internal_force_tangent(u, self.rayleigh_stiffness)[1]

    def damping_band(self, u: np.ndarray) -> np.ndarray:
        """``C = alpha1 M + alpha2 K_d(u)`` in band storage."""
        a1, a2 = self.rayleigh
        C = a1 * self.M_band
        if a2 != 0.0:
            C = C + a2 * self.damping_stiffness(u)
        return C

    def strain_energy(self, u: np.ndarray) -> float:
        if not self.nonlinear:
            return 0.5 * float(u @ asm.band_matvec(self.K0_band, u, asm.KL, asm.KU))
        f = np.empty(self.ndof)
        return float(corot_assemble(self.X0, u, self.L0, self.beta0, self.EA_e, self.EI_e,
                                    0, f, self._dummy_band(), asm.KU))

    def kinetic_energy(self, v: np.ndarray) -> float:
        return 0.5 * float(v @ asm.band_matvec(self.M_band, v, asm.KL, asm.KU))

    def mass_matvec(self, a: np.ndarray) -> np.ndarray:
        return asm.band_matvec(self.M_band, a, asm.KL, asm.KU)

    # ------------------------------------------------------------------ kinematics
    def positions(self, u: np.ndarray) -> np.ndarray:
        """Current centre-line node positions ``X0 + u`` (nn, 2), root first."""
        return self.X0 + u.reshape(-1, 3)[:, :2]

    def rotations(self, u: np.ndarray) -> np.ndarray:
        """Nodal rotation increments ``theta`` (nn,) [rad]; absolute tangent angle is
        ``angle0 + theta``."""
        return u.reshape(-1, 3)[:, 2].copy()

    def load_geometry(self, u: np.ndarray):
        """Positions and rotations on which loads act: current ones for the co-rotational
        beam, the undeformed ones for the linear (small-displacement) beam."""
        if self.nonlinear:
            return self.positions(u), self.rotations(u)
        return self.X0.copy(), np.zeros(self.n_nodes)

    def to_local(self, vec2: np.ndarray) -> np.ndarray:
        """Components ``(along, across)`` of global vector(s) in the undeformed beam frame
        (``across`` = ``direction`` turned +90 degrees, i.e. towards the left face)."""
        d = self.direction
        n = np.array([-d[1], d[0]])
        v = np.asarray(vec2, dtype=float)
        return np.stack([v @ d, v @ n], axis=-1)
