"""The table of built-in participants: adapter name -> class, imported lazily.

Kept apart from :mod:`adapters.base` so that the participant interface imports none of the
adapters that implement it (no import cycle): ``create(role, name)`` imports the chosen
adapter's module only when it is asked for.
"""
from __future__ import annotations

from .base import AdapterError, Participant


def _mps():
    from .mps import MPSAdapter
    return MPSAdapter


def _beam():
    from .beam import BeamAdapter
    return BeamAdapter


def _skfem():
    from .skfem import SkfemAdapter
    return SkfemAdapter


def _external():
    from .external import ExternalAdapter
    return ExternalAdapter


def _added_mass():
    from .toy import AddedMassFluid
    return AddedMassFluid


REGISTRY = {
    "fluid": {"mps": _mps, "external": _external, "added_mass": _added_mass},
    "structure": {"beam": _beam, "skfem": _skfem, "external": _external},
}


def create(role: str, adapter: str) -> Participant:
    """A new participant of ``role`` ("fluid" | "structure") of the named adapter."""
    if role not in REGISTRY:
        raise AdapterError(f"unknown participant role {role!r}", "bad_config")
    known = REGISTRY[role]
    if adapter not in known:
        raise AdapterError(f"unknown {role} adapter {adapter!r} (known: {', '.join(known)})", "bad_config")
    cls = known[adapter]()
    obj = cls() if adapter != "external" else cls(role)
    obj.role = role
    return obj
