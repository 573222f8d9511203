"""The interface layout: how the structures' interface data are shaped, packed and read.

The participants exchange plain dicts: kinematics ``{name: {"x", "theta", "v", "omega", "a", "alpha"}}``
and loads ``{name: (nn, columns)}``, whose shapes depend on the structure: a 2D beam has ``x`` (nn, 2),
``theta`` (nn,) and loads ``(F_x, F_y, M)``; a 3D plate (adapters/plate.py) has ``x`` and ``theta``
(nn, 3) and loads ``(F_w, M_x, M_y[, F_1, F_2])`` in its own axes. :class:`InterfaceLayout` is the one
place in the schemes that knows this: it is built once from the structure's interface description
and packs the interface displacement into the vector d of the implicit iterations and back, gives the
zero loads, the load along the structures' normals and the accelerator's fields, so that no scheme
knows beam from plate or 2D from 3D.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def pack(kin: dict, names, scale) -> np.ndarray:
    """Interface displacement vector d of all structures: x (m) and theta times a length."""
    return np.concatenate([np.concatenate([np.asarray(kin[n]["x"], float).ravel(),
                                           scale[n] * np.asarray(kin[n]["theta"], float).ravel()]) for n in names])


def unpack(d: np.ndarray, names, sizes, scale, shapes=None) -> dict:
    """The inverse of :func:`pack`: per structure x (nn, 2) and theta (nn,) of a 2D beam, or the shapes
    ``shapes[name] = (x shape, theta shape)`` (a 3D plate: (nn, 3) each, adapters/plate.py)."""
    out, i = {}, 0
    for n in names:
        nn = sizes[n]
        sx, sth = shapes[n] if shapes and n in shapes else ((nn, 2), (nn,))
        nx, nth = int(np.prod(sx)), int(np.prod(sth))
        x = d[i:i + nx].reshape(sx)
        th = d[i + nx:i + nx + nth].reshape(sth) / scale[n]
        out[n] = {"x": x.copy(), "theta": th.copy()}
        i += nx + nth
    return out


def predict(start: dict, dt: float, predictor: str = "velocity") -> dict:
    """The first iterate of an implicit window: each structure's x and theta after ``dt`` at
    constant velocity (``"velocity"``) or with the eq. (16) extrapolation of the acceleration too
    (``"acceleration"``: x + dt v + dt^2 a / 2)."""
    c2 = 0.5 * dt * dt if predictor == "acceleration" else 0.0
    return {n: {"x": np.asarray(k["x"]) + dt * np.asarray(k["v"]) + c2 * np.asarray(k["a"]),
                "theta": np.asarray(k["theta"]) + dt * np.asarray(k["omega"]) + c2 * np.asarray(k["alpha"])}
            for n, k in start.items()}


def _unit(direction) -> np.ndarray:
    """A beam's direction as a unit vector (the description's ``direction``, default +y)."""
    t = np.asarray(direction, float)
    return t / max(float(np.hypot(*t)), 1e-300)


@dataclass
class InterfaceLayout:
    """The shapes of the interface data of a coupled scene's structures, in their order.

    ``names`` the structures; ``sizes`` their node counts; ``scale`` the length that makes a rotation
    a displacement in d (the element length); ``shapes`` the (x, theta) shapes of the initial
    kinematics; ``thickness`` the thinnest structure (the unit of the explicit residual);
    ``load_columns`` the columns of each load; ``normals`` the direction in the first two load columns
    that :meth:`normal_load` sums along (a beam's initial normal, a plate's F_w); ``axes`` a 3D plate's
    reference axes (rows e1, e2, n; global); ``directions`` a beam's unit direction (None for a plate).
    """

    names: list = field(default_factory=list)
    sizes: dict = field(default_factory=dict)
    scale: dict = field(default_factory=dict)
    shapes: dict = field(default_factory=dict)
    thickness: float = 1.0
    load_columns: dict = field(default_factory=dict)
    normals: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)
    directions: dict = field(default_factory=dict)

    @classmethod
    def from_description(cls, structures: list, kinematics: dict) -> "InterfaceLayout":
        """The layout of the structure participant's interface description (``initialize``'s
        ``structures``: name, nodes, length, n_elements, thickness, kind, direction or axes) and
        its kinematics at t = 0 (which give the x and theta shapes)."""
        lay = cls()
        lay.names = [st["name"] for st in structures]
        lay.sizes = {st["name"]: len(st["nodes"]) for st in structures}
        lay.scale = {st["name"]: float(st["length"]) / max(int(st["n_elements"]), 1) for st in structures}
        lay.thickness = min([float(st["thickness"]) for st in structures] or [1.0])
        lay.load_columns = {st["name"]: int(st.get("load_columns", 3)) for st in structures}
        lay.shapes = {n: (np.shape(kinematics[n]["x"]), np.shape(kinematics[n]["theta"])) for n in lay.names
                      if "x" in kinematics.get(n, {}) and "theta" in kinematics.get(n, {})}
        for st in structures:
            name = st["name"]
            if st.get("kind") == "plate":  # loads (F_w, M_x, M_y): the normal load is the first column
                lay.normals[name] = np.array([1.0, 0.0])
                lay.directions[name] = None
                if "axes" in st:
                    lay.axes[name] = np.asarray(st["axes"], float).reshape(3, 3)
                continue
            t = _unit(st.get("direction", (0.0, 1.0)))
            lay.directions[name] = t
            lay.normals[name] = np.array([-t[1], t[0]])
        return lay

    def pack(self, kin: dict) -> np.ndarray:
        """The interface displacement vector d of the kinematics ``kin`` (:func:`pack`)."""
        return pack(kin, self.names, self.scale)

    def unpack(self, d: np.ndarray) -> dict:
        """``{name: {"x", "theta"}}`` of the vector d, in the shapes of the initial kinematics."""
        return unpack(d, self.names, self.sizes, self.scale, self.shapes)

    def farthest(self, d: np.ndarray, reference: dict) -> float:
        """The largest distance of an interface node of d from its place in ``reference`` (m)."""
        x = self.unpack(d)
        return max(float(np.linalg.norm(np.asarray(x[n]["x"]) - np.asarray(reference[n]["x"]), axis=-1).max())
                   for n in self.names)

    def zero_loads(self) -> dict:
        """A load of zero on every node of every structure (the first window's parallel-explicit load)."""
        return {n: np.zeros((self.sizes[n], self.load_columns.get(n, 3))) for n in self.names}

    def normal_load(self, loads: dict) -> float:
        """Resultant of the window load along each structure's initial normal, summed (N/m)."""
        out = 0.0
        for name, nrm in self.normals.items():
            F = np.asarray(loads.get(name, np.zeros((1, 2))), float)
            out += float(F[:, :2].sum(axis=0) @ nrm)
        return out

    def field_groups(self):
        """Orthonormal bases of the normal displacement, tangential displacement and rotation of
        each beam in the packed vector d: the fields of :class:`~coupler.schemes.accelerators.Aitken`;
        None (one factor) where a structure is a 3D plate or there is none."""
        if any(t is None for t in self.directions.values()):
            return None
        n = sum(3 * self.sizes[nm] for nm in self.names)
        groups, i = [], 0
        for name in self.names:
            nn, t = self.sizes[name], self.directions[name]
            for axis in (np.array([-t[1], t[0]]), t):
                P = np.zeros((n, nn))
                for j in range(nn):
                    P[i + 2 * j:i + 2 * j + 2, j] = axis
                groups.append(P)
            P = np.zeros((n, nn))
            P[i + 2 * nn:i + 3 * nn, :] = np.eye(nn)
            groups.append(P)
            i += 3 * nn
        return groups or None
