"""fluid_mps: a 2D/3D moving particle semi-implicit (MPS) fluid solver.

Plain numerical library: particle arrays in, particle arrays out. The model is
that of Zhang, Zou & Wan (2017), eqs. 3-10 (see docs/method.md).
"""
from .kernel import LatticeReference, lattice_reference, weight_np
from .operators import DUMMY, FLUID, STRUCTURE, WALL
from .solver import Divergence, MPSParameters, MPSSolver, StepStats, PHASES
from .switches import StepSwitches

__all__ = [
    "LatticeReference", "lattice_reference", "weight_np", "FLUID", "WALL", "DUMMY", "STRUCTURE",
    "Divergence", "MPSParameters", "MPSSolver", "StepStats", "PHASES", "StepSwitches",
]
