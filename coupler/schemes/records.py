"""The record of one coupling window: a row of ``/coupling/windows`` in results.h5."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class WindowRecord:
    window: int
    t: float
    fluid_steps: int
    structure_steps: int
    iterations: int
    residual: float
    wall_fluid: float
    wall_structure: float
    bytes: int
    wall: float
    converged: int = 1  # 0: an implicit window that reached max_iterations (accepted with "warn")
    load: float = 0.0  # window load along the structures' initial normals, summed (N/m)
    # force balance of the window, summed over the structures (N/m): the pressure force the fluid's
    # particles exert on the structure particles (minus what the fluid loses, eq. 3), the resultant
    # of the nodal loads handed to the structure, and the integral of the wetted face pressures
    force_fluid_x: float = 0.0
    force_fluid_y: float = 0.0
    force_structure_x: float = 0.0
    force_structure_y: float = 0.0
    force_face_x: float = 0.0
    force_face_y: float = 0.0

    FIELDS = ("window", "t", "fluid_steps", "structure_steps", "iterations", "residual", "wall_fluid",
              "wall_structure", "bytes", "wall", "converged", "load", "force_fluid_x", "force_fluid_y",
              "force_structure_x", "force_structure_y", "force_face_x", "force_face_y")
    # the z components of a 3D scene (dim = 3), the columns FIELDS_3D adds; plain class attributes, not
    # dataclass fields, so that a 2D record (and its checkpoint) holds exactly the fields above
    FIELDS_Z = ("force_fluid_z", "force_structure_z", "force_face_z")
    force_fluid_z = 0.0
    force_structure_z = 0.0
    force_face_z = 0.0

    @classmethod
    def fields(cls, dim: int = 2) -> tuple:
        """The columns of ``/coupling/windows`` in a ``dim``-D scene (3D: each force's x, y, z together)."""
        if dim != 3:
            return cls.FIELDS
        head = cls.FIELDS[:cls.FIELDS.index("force_fluid_x")]
        return head + tuple(f"force_{q}_{c}" for q in ("fluid", "structure", "face") for c in "xyz")

    def set_forces(self, interface: dict, loads: dict, plate_axes: dict | None = None) -> None:
        """Fill the force-balance fields from the fluid's ``interface`` output and the window loads.

        2D: the loads are the beams' nodal ``(F_x, F_y, M)``; their x, y columns are global forces.
        3D (the fluid's resultants are 3-vectors): the loads of a plate named in ``plate_axes`` (its reference
        axes, rows e1, e2, n, global; or n alone) are ``(F_w, M_x, M_y)``, whose resultant force is ``sum F_w n``,
        or with the plate's membrane ``(F_w, M_x, M_y, F_1, F_2)``, whose resultant is ``sum F_w n + F_1 e1 +
        F_2 e2`` (adapters/plate_interface.py), so that all three columns are forces in the scene frame; other
        loads are taken as global ``(F_x, F_y, F_z, ...)``."""
        ff = [np.asarray(v["force_fluid"], float).reshape(-1) for v in interface.values()]
        d = 3 if plate_axes or any(v.size == 3 for v in ff) else 2
        if d == 2:
            ff = sum((v[:2] for v in ff), np.zeros(2))
            fp = sum((np.asarray(v["force_face"], float)[:2] for v in interface.values()), np.zeros(2))
            fs = sum((np.asarray(F, float)[:, :2].sum(axis=0) for F in loads.values()), np.zeros(2))
        else:
            ff = sum(ff, np.zeros(3))
            fp = sum((np.asarray(v["force_face"], float).reshape(3) for v in interface.values()), np.zeros(3))
            fs = np.zeros(3)
            for name, F in loads.items():
                F = np.asarray(F, float).reshape(len(F), -1)
                axes = (plate_axes or {}).get(name)
                if axes is None:
                    fs = fs + F[:, :3].sum(axis=0)
                    continue
                axes = np.asarray(axes, float).reshape(-1, 3)
                fs = fs + F[:, 0].sum() * axes[-1]
                if F.shape[1] == 5 and len(axes) == 3:       # the membrane's in-plane nodal forces
                    fs = fs + F[:, 3].sum() * axes[0] + F[:, 4].sum() * axes[1]
            self.force_fluid_z, self.force_structure_z, self.force_face_z = float(ff[2]), float(fs[2]), float(fp[2])
        self.force_fluid_x, self.force_fluid_y = float(ff[0]), float(ff[1])
        self.force_structure_x, self.force_structure_y = float(fs[0]), float(fs[1])
        self.force_face_x, self.force_face_y = float(fp[0]), float(fp[1])
