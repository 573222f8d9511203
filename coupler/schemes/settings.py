"""Settings of a coupled run and the errors that stop one (docs/coupling.md).

:class:`Settings` holds the ``[coupling]`` table as the schemes use it (the scene parser fills it,
coupler/runs/coupled.py ``settings``); :data:`SCHEMES`, :data:`ACCELERATORS` and
:data:`NONCONVERGENCE` are the choices :class:`coupler.schemes.coupling.Coupling` accepts.
"""
from __future__ import annotations

from dataclasses import dataclass

SCHEMES = ("serial-explicit", "parallel-explicit", "implicit")
ACCELERATORS = ("aitken", "iqn-ils", "constant")
NONCONVERGENCE = ("stop", "warn")


class CouplingError(RuntimeError):
    """The coupled run cannot go on (a participant failed, no convergence, instability)."""

    def __init__(self, message, status="diverged"):
        super().__init__(message)
        self.status = status


class AddedMassInstability(CouplingError):
    pass


@dataclass
class Settings:
    k: int
    dt_fluid: float
    t_end: float
    scheme: str = "serial-explicit"
    accelerator: str = "aitken"
    relaxation: float = 0.5
    tolerance: float = 1e-4
    max_iterations: int = 30
    iqn_columns: int = 50
    iqn_reuse: int = 8
    iqn_filter: float = 1e-3
    predictor: str = "velocity"
    trust_region: float = 0.5
    newton_fallback: bool = True
    newton_max_unknowns: int = 400
    window_splits: int = 2
    instability_growth: float = 1.5
    instability_windows: int = 6
    instability_floor: float = 1e-3
    instability_limit: float = 0.5
    oscillation_windows: int = 12
    oscillation_threshold: float = 0.02
    acceleration_relaxation: float = 1.0
    on_nonconvergence: str = "stop"

    @property
    def dt_structure(self) -> float:
        return self.k * self.dt_fluid
