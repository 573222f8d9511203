"""Interface mapping between a 2D beam and its structure-surface particles (kind 3).

The plate of thickness h around the beam's centre line is filled with particles on
the lattice of the fluid spacing l0: ``nL = round(L / l0)`` stations along the beam
at reference arc length ``s_i = (i + 1/2) l0`` and ``nh = round(h / l0) >= 2`` layers
across it at ``eta_j = -h/2 + (j + 1/2) h/nh`` (``eta > 0`` on the "left" face, the
side of the direction turned +90 degrees, as in :mod:`structure_fem.loads`). Two
layers are enough for the number density of the wall-like particles, so a plate
needs no dummy particles.

**Kinematics** (the shape functions of the mapping are the linear ones of each
element, for translations and rotations alike; with element length ~ l0 the chord
error ``L_e^2 kappa / 8`` is far below a spacing). A particle at (s, eta) in element
``e`` with ``xi = s / L_e - e``:

    phi(xi) = phi0 + (1 - xi) theta_e + xi theta_{e+1},   n(phi) = (-sin phi, cos phi)
    x_p = (1 - xi) x_e + xi x_{e+1} + eta n(phi)
    v_p = (1 - xi) v_e + xi v_{e+1} - eta omega(xi) t(phi),   t = (cos phi, sin phi)

so a rigid motion of the nodes (translation c, rotation by psi of positions and
psi added to every theta) moves every particle rigidly.

**Loads** (conservative, by virtual work): a particle force f at x_p does the work
``f . dx_p = sum_a N_a f . dx_a + (d x f) dphi`` with ``d = eta n`` the offset from
the centre line, so the nodal forces and moments are

    F_a += N_a f,    M_a += N_a (d_x f_y - d_y f_x).

Their resultant force is sum f and their resultant moment about any point equals
that of the particle forces (exactly, for the current geometry). The particle
force of a face particle is the pressure on the face times the tributary length,
``f = -p n_out ds`` (eq. 15 averages these over the k fluid steps of a window):
left face ``n_out = n``, right face ``n_out = -n``, free end ``n_out = t`` (the
corner particles belong to a face and to the end). Interior particles and the
clamped root carry no load.
"""
from __future__ import annotations

import math

import numpy as np


class MappingError(ValueError):
    """The plate cannot be represented by particles of this spacing."""


class BeamInterface:
    """Structure-surface particles of one straight clamped-free beam.

    Parameters
    ----------
    root, direction : 2-vectors (centre of the clamped end, root -> tip)
    length, thickness : m
    n_elements : number of equal beam elements (nodes 0..n_elements, root first)
    spacing : particle spacing l0 of the fluid
    name : label used in error messages
    """

    def __init__(self, root, direction, length, thickness, n_elements, spacing, name="structure"):
        self.name = name
        self.root = np.asarray(root, float).reshape(2)
        d = np.asarray(direction, float).reshape(2)
        self.direction = d / np.hypot(*d)
        self.normal = np.array([-self.direction[1], self.direction[0]])
        self.phi0 = math.atan2(self.direction[1], self.direction[0])
        self.length = float(length)
        self.thickness = float(thickness)
        self.n_elements = int(n_elements)
        self.spacing = float(spacing)
        nh = int(round(self.thickness / self.spacing))
        if nh < 2:
            raise MappingError(
                f"structure {name!r}: thickness {self.thickness:g} m is less than two particle layers "
                f"at spacing {self.spacing:g} m (need spacing <= {self.thickness / 2:g} m)")
        n_l = int(round(self.length / self.spacing))
        if n_l < 1:
            raise MappingError(f"structure {name!r}: length {self.length:g} m is shorter than one spacing")
        self.n_along, self.n_across = n_l, nh
        ds_along = self.length / n_l
        ds_across = self.thickness / nh
        i, j = np.meshgrid(np.arange(n_l), np.arange(nh), indexing="ij")
        self.s = ((i + 0.5) * ds_along).ravel()
        self.eta = (-0.5 * self.thickness + (j + 0.5) * ds_across).ravel()
        self.station = i.ravel()
        self.layer = j.ravel()
        le = self.length / self.n_elements
        e = np.minimum((self.s / le).astype(np.int64), self.n_elements - 1)
        self.elem = e
        self.xi = self.s / le - e
        # outward normals of loaded particles are built from three masks
        self.left = self.layer == nh - 1
        self.right = self.layer == 0
        self.end = self.station == n_l - 1
        self.ds_face = ds_along
        self.ds_end = ds_across
        self.nodes_ref = self.root[None, :] + np.outer(np.arange(self.n_elements + 1) * le, self.direction)

    # ------------------------------------------------------------------ geometry
    @property
    def n_particles(self) -> int:
        return self.s.size

    @property
    def n_nodes(self) -> int:
        return self.n_elements + 1

    def reference_positions(self) -> np.ndarray:
        """Particle positions of the undeformed plate, (n_particles, 2)."""
        return self.root + np.outer(self.s, self.direction) + np.outer(self.eta, self.normal)

    def inside(self, points, margin=0.0) -> np.ndarray:
        """Mask of points inside the undeformed plate rectangle grown by ``margin``."""
        rel = np.asarray(points, float) - self.root
        a = rel @ self.direction
        b = rel @ self.normal
        return ((a > -margin) & (a < self.length + margin) & (np.abs(b) < 0.5 * self.thickness + margin))

    def _angles(self, theta):
        th = np.asarray(theta, float)
        return self.phi0 + (1.0 - self.xi) * th[self.elem] + self.xi * th[self.elem + 1]

    def positions(self, x, theta) -> np.ndarray:
        """Particle positions from node positions x (nn, 2) and rotation increments theta (nn,)."""
        x = np.asarray(x, float)
        phi = self._angles(theta)
        n = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        w = self.xi[:, None]
        return (1.0 - w) * x[self.elem] + w * x[self.elem + 1] + self.eta[:, None] * n

    def velocities(self, theta, v, omega) -> np.ndarray:
        """Particle velocities from node rotations, velocities (nn, 2) and angular velocities (nn,)."""
        v = np.asarray(v, float)
        om = np.asarray(omega, float)
        phi = self._angles(theta)
        t = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        w = self.xi[:, None]
        omp = (1.0 - self.xi) * om[self.elem] + self.xi * om[self.elem + 1]
        return (1.0 - w) * v[self.elem] + w * v[self.elem + 1] - (self.eta * omp)[:, None] * t

    def normals(self, theta) -> np.ndarray:
        """Outward unit normals of the face particles (n_particles, 2); zero inside the plate.

        Left face n, right face -n, free end t; a corner particle gets the normalised sum
        of its two faces' normals. The fluid solver wets a face particle only from this
        outer side, so fluid seen through a thin plate does not wet its dry face.
        """
        phi = self._angles(theta)
        n = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        t = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        out = self.left[:, None] * n - self.right[:, None] * n + self.end[:, None] * t
        norm = np.linalg.norm(out, axis=1)
        return np.divide(out, norm[:, None], out=np.zeros_like(out), where=norm[:, None] > 0)

    # --------------------------------------------------------------------- loads
    def particle_forces(self, theta, pressure) -> np.ndarray:
        """Pressure forces -p n_out ds of the face and end particles, (n_particles, 2) [N/m]."""
        p = np.asarray(pressure, float)
        phi = self._angles(theta)
        n = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        t = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        f = np.zeros((self.n_particles, 2))
        f -= (self.left * p * self.ds_face)[:, None] * n
        f += (self.right * p * self.ds_face)[:, None] * n
        f -= (self.end * p * self.ds_end)[:, None] * t
        return f

    def nodal_loads(self, x, theta, forces) -> np.ndarray:
        """Work-consistent nodal loads (nn, 3) = (F_x, F_y, M) of particle forces (n_particles, 2)."""
        f = np.asarray(forces, float)
        phi = self._angles(theta)
        n = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        d = self.eta[:, None] * n
        m = d[:, 0] * f[:, 1] - d[:, 1] * f[:, 0]
        out = np.zeros((self.n_nodes, 3))
        a = 1.0 - self.xi
        b = self.xi
        for c in range(2):
            out[:, c] += np.bincount(self.elem, a * f[:, c], self.n_nodes)
            out[:, c] += np.bincount(self.elem + 1, b * f[:, c], self.n_nodes)
        out[:, 2] += np.bincount(self.elem, a * m, self.n_nodes)
        out[:, 2] += np.bincount(self.elem + 1, b * m, self.n_nodes)
        return out

    def pressure_loads(self, x, theta, pressure) -> np.ndarray:
        """Nodal loads (nn, 3) of the particle pressures (n_particles,)."""
        return self.nodal_loads(x, theta, self.particle_forces(theta, pressure))

    def description(self) -> dict:
        return {"name": self.name, "n_particles": self.n_particles, "layers": self.n_across,
                "stations": self.n_along}


def resultant(points, forces, moments=None, about=(0.0, 0.0)):
    """Total force (2,) and moment about ``about`` of forces at points (plus nodal moments)."""
    p = np.asarray(points, float) - np.asarray(about, float)
    f = np.asarray(forces, float)
    m = float(np.sum(p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]))
    if moments is not None:
        m += float(np.sum(moments))
    return f.sum(axis=0), m


def extrapolate(kin, dt):
    """One fluid sub-step of the boundary motion between structure solves (eq. 16).

    ``kin`` holds node positions ``x``, rotations ``theta``, velocities ``v``,
    ``omega`` and accelerations ``a``, ``alpha`` (the last structure solution);
    velocities grow with the constant acceleration, y'_{n+i} = y'_{n+i-1} + y''_n dt_f,
    and positions follow with the new velocity (semi-implicit Euler). Returns a new dict.
    """
    out = dict(kin)
    out["v"] = np.asarray(kin["v"], float) + dt * np.asarray(kin["a"], float)
    out["omega"] = np.asarray(kin["omega"], float) + dt * np.asarray(kin["alpha"], float)
    out["x"] = np.asarray(kin["x"], float) + dt * out["v"]
    out["theta"] = np.asarray(kin["theta"], float) + dt * out["omega"]
    return out


def interpolate(start, end, tau, window):
    """Boundary motion of an implicit iteration at time tau in [0, window] of the window.

    Quadratic in time through the start position and velocity and the end
    position of the current iterate: x(tau) = x0 + v0 tau + (x1 - x0 - v0 T) tau^2/T^2,
    with its rate and its (constant) second rate, so that the result has every key of the
    kinematics (x, theta, v, omega, a, alpha).
    """
    r = tau / window
    out = {}
    for xk, vk, ak in (("x", "v", "a"), ("theta", "omega", "alpha")):
        x0 = np.asarray(start[xk], float)
        v0 = np.asarray(start[vk], float)
        x1 = np.asarray(end[xk], float)
        c = x1 - x0 - v0 * window
        out[xk] = x0 + v0 * tau + c * r * r
        out[vk] = v0 + 2.0 * c * r / window
        out[ak] = 2.0 * c / (window * window)
    return out
