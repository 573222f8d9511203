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

    def set_forces(self, interface: dict, loads: dict) -> None:
        """Fill the force-balance fields from the fluid's ``interface`` output and the window loads."""
        ff = sum((np.asarray(v["force_fluid"], float)[:2] for v in interface.values()), np.zeros(2))
        fp = sum((np.asarray(v["force_face"], float)[:2] for v in interface.values()), np.zeros(2))
        fs = sum((np.asarray(F, float)[:, :2].sum(axis=0) for F in loads.values()), np.zeros(2))
        self.force_fluid_x, self.force_fluid_y = float(ff[0]), float(ff[1])
        self.force_structure_x, self.force_structure_y = float(fs[0]), float(fs[1])
        self.force_face_x, self.force_face_y = float(fp[0]), float(fp[1])
