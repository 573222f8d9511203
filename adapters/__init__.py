"""Adapters: the participant interface of the coupling and the built-in participants.

``mps`` (fluid_mps), ``beam`` (structure_fem beams), ``skfem`` (structure_fem's
scikit-fem continuum plate), ``external`` (a program speaking the wire protocol),
and ``added_mass`` (a one-line linear fluid used to test coupling schemes).
See :mod:`adapters.base` (the contract: the Participant protocol,
the Adapter base class) and :mod:`adapters.registry` (the table).
"""
from .base import Adapter, AdapterError, ErrorCode, Participant
from .registry import REGISTRY, create

__all__ = ["Adapter", "AdapterError", "ErrorCode", "Participant", "REGISTRY", "create"]
