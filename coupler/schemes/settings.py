"""Settings of a coupled run and the errors that stop one (docs/coupling.md).

:class:`Settings` holds the ``[coupling]`` table as the schemes use it; :meth:`Settings.from_spec` builds
it from the typed ``[coupling]`` section (adapters.spec.CouplingSpec), copying every field by name, so a
coupling key is declared once, in the schema (mpsfem/schema.py) and the spec, and reaches the schemes
without a third list. The keys of ``[coupling]`` that the schemes do not use are in :data:`USED_ELSEWHERE`
with the modules that read them. tests/coupling/test_settings_from_spec.py holds every schema key to one
of the two and the defaults below equal to the schema's (they serve tests that build a Settings in code).
:data:`SCHEMES`, :data:`ACCELERATORS` and :data:`NONCONVERGENCE` are the choices
:class:`coupler.schemes.coupling.Coupling` accepts.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

SCHEMES = ("serial-explicit", "parallel-explicit", "implicit")
ACCELERATORS = ("aitken", "iqn-ils", "constant")
NONCONVERGENCE = ("stop", "warn")
FROM_RUN = ("dt_fluid", "t_end")  # Settings fields that are not [coupling] keys: the fluid's dt and scene.t_end
# The [coupling] keys that are no Settings field, each with the modules that read it (the test checks that
# each module names it): the transport, timeouts and keys of the processes, and the checkpoints' schedule.
USED_ELSEWHERE = {
    "transport": ("coupler.runs.launch",),
    "heartbeat_timeout": ("coupler.runs.coupled", "coupler.runs.launch"),
    "start_timeout": ("coupler.runs.coupled", "coupler.runs.launch"),
    "curve_keys": ("mpsfem.cli_run", "coupler.runs.launch"),
    "checkpoint_interval": ("coupler.runs.coupled",),
    "checkpoint_windows": ("coupler.runs.coupled",),
    "checkpoint_keep": ("coupler.runs.coupled",),
}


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
    accelerator: str = "iqn-ils"  # "aitken" before issue 24: the schema's default is "iqn-ils"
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

    @classmethod
    def from_spec(cls, spec, dt_fluid: float, t_end: float) -> "Settings":
        """The settings of a typed ``[coupling]`` section (any object with the fields, e.g.
        adapters.spec.CouplingSpec) and the run's fluid step and end time. Every field but those of
        :data:`FROM_RUN` is copied from ``spec`` by name; one the spec lacks is an error, not a default."""
        kw = {}
        for f in fields(cls):
            if f.name in FROM_RUN:
                continue
            if not hasattr(spec, f.name):
                raise TypeError(f"the coupling spec has no field {f.name!r} for Settings.{f.name}")
            kw[f.name] = getattr(spec, f.name)
        return cls(dt_fluid=dt_fluid, t_end=t_end, **kw)

    @property
    def dt_structure(self) -> float:
        return self.k * self.dt_fluid
