"""Adapters: the participant interface of the coupling and the built-in participants.

``mps`` (fluid_mps), ``beam`` (structure_fem beams), ``skfem`` (structure_fem's
scikit-fem continuum plate), ``external`` (a program speaking the wire protocol),
and ``added_mass`` (a one-line linear fluid used to test coupling schemes).
See :mod:`adapters.base` (the contract: the Participant protocol,
the Adapter base class) and :mod:`adapters.registry` (the table).
"""
from .base import Adapter, AdapterError, ErrorCode, Participant
from .registry import REGISTRY, create

#: this is mpsfem's ``adapters`` (an unrelated PyPI project, AdapterHub's, has the same import name):
#: coupler/__init__.py checks for it and stops with one line when another package answers to the name
MPSFEM_ADAPTERS = True

__all__ = ["Adapter", "AdapterError", "ErrorCode", "Participant", "REGISTRY", "create"]
