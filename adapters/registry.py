"""The table of participants: adapter name -> class, imported lazily.

Kept apart from :mod:`adapters.base` so that the participant interface imports none of the
adapters that implement it (no import cycle). An adapter is named by ``"module:Class"`` and its
module is imported only when :func:`create` is asked for it.

Third-party packages add adapters without touching this file: an entry point in the group
``mpsfem.adapters`` named ``<role>.<adapter>`` (role ``fluid`` or ``structure``), e.g. in their
``pyproject.toml``::

    [project.entry-points."mpsfem.adapters"]
    "structure.my_fem" = "my_package.adapter:MyStructure"

makes ``structure.adapter = "my_fem"`` work in a scene. The built-in adapters are declared the
same way in mpsfem's own ``pyproject.toml``; :data:`BUILTIN` repeats them so that a source
checkout that was never installed runs too (``tests/app/test_registry.py`` keeps the two equal).
"""
from __future__ import annotations

from importlib import import_module, metadata

from .base import AdapterError, ErrorCode, Participant

GROUP = "mpsfem.adapters"
ROLES = ("fluid", "structure")

BUILTIN = {
    "fluid": {"mps": "adapters.mps:MPSAdapter",
              "external": "coupler.runtime.external:ExternalAdapter",
              "added_mass": "adapters.toy:AddedMassFluid"},
    "structure": {"beam": "adapters.beam:BeamAdapter",
                  "skfem": "adapters.skfem:SkfemAdapter",
                  "plate": "adapters.plate:PlateAdapter",
                  "external": "coupler.runtime.external:ExternalAdapter"},
}


def _entry_points() -> dict[str, dict[str, str]]:
    found = {role: {} for role in ROLES}
    for ep in metadata.entry_points(group=GROUP):
        role, _, name = ep.name.partition(".")
        if role in found and name:
            found[role][name] = ep.value
    return found


def adapters() -> dict[str, dict[str, str]]:
    """{role: {adapter name: "module:Class"}}: the built-in adapters and those of entry points."""
    table = {role: dict(BUILTIN[role]) for role in ROLES}
    for role, extra in _entry_points().items():
        table[role].update(extra)
    return table


# the built-in table under its historical name (the scene schema lists these choices)
REGISTRY = BUILTIN


def load(target: str):
    """The class named by ``"module:Class"``."""
    module, _, attr = target.partition(":")
    try:
        return getattr(import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise AdapterError(f"cannot load adapter {target!r}: {exc}", ErrorCode.BAD_CONFIG) from None


def create(role: str, adapter: str) -> Participant:
    """A new participant of ``role`` ("fluid" | "structure") of the named adapter."""
    if role not in ROLES:
        raise AdapterError(f"unknown participant role {role!r}", ErrorCode.BAD_CONFIG)
    known = adapters()[role]
    if adapter not in known:
        raise AdapterError(f"unknown {role} adapter {adapter!r} (known: {', '.join(known)})", ErrorCode.BAD_CONFIG)
    cls = load(known[adapter])
    obj = cls() if adapter != "external" else cls(role)
    obj.role = role
    return obj
