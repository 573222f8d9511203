"""structure_fem: finite elements for the structure side of the MPS-FEM coupling: 2D beams and, in 3D,
Mindlin-Reissner plates.

A plain numerical library (arrays in, arrays out).  Main entry points:

* :class:`Beam` -- geometry, material and mesh of a clamped-free plate per unit width,
  ``geometry="corotational"`` (large rotations) or ``"linear"``.
* :class:`BeamSolver` -- Newmark / generalized-alpha / HHT time stepper with
  ``advance(dt, load)``, ``state()`` / ``set_state()`` and the interface outputs.
* :func:`solve_static` -- static analysis with load stepping.
* :func:`natural_frequencies` -- modal analysis.
* loads: :class:`FacePressure`, :class:`UniformPressure`, :class:`SamplePressure`,
  :class:`TipForce`, :class:`TipMoment`, :class:`Gravity`, :class:`NodalForces` and the
  plain function :func:`pressure_nodal_forces`.
* :class:`Plate` -- a rectangular Mindlin-Reissner plate (MITC4 elements; statics, modes) and
  :class:`PlateSolver`, its linear Newmark / generalized-alpha stepper; :class:`Membrane`, the plate's
  in-plane (plane-stress) part, stepped by the same solver.
* errors: :class:`StructureInputError`, :class:`NewtonDivergence`.

See ``docs/structure.md``.
"""
from .beam import Beam
from .errors import NewtonDivergence, StructureError, StructureInputError
from .loads import (FacePressure, Gravity, Load, NodalForces, SamplePressure, TipForce,
                    TipMoment, UniformPressure, pressure_load_stiffness,
                    pressure_nodal_forces, resultant, sample_pressure_nodal_forces)
from .modal import cantilever_frequencies, damping_ratio, natural_frequencies
from .newmark import BeamSolver, BeamState, StepInfo
from .membrane import Membrane
from .plate import Plate
from .plate_dynamics import PlateSolver, PlateState
from .static import StaticResult, solve_static

__all__ = [
    "Beam", "BeamSolver", "BeamState", "StepInfo", "solve_static", "StaticResult",
    "natural_frequencies", "cantilever_frequencies", "damping_ratio",
    "Load", "FacePressure", "UniformPressure", "SamplePressure", "TipForce", "TipMoment",
    "Gravity", "NodalForces", "pressure_nodal_forces", "pressure_load_stiffness",
    "sample_pressure_nodal_forces", "resultant",
    "StructureError", "StructureInputError", "NewtonDivergence",
    "Plate", "PlateSolver", "PlateState", "Membrane",
]
