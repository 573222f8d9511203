"""The participant interface of the coupling (in the spirit of preCICE's participant and FMI's doStep).

A participant is one side of the partitioned problem (the fluid or the
structure). The coupler drives it through five calls:

* ``initialize(config) -> interface``: build the solver from its part of the
  scene (``config["scene"]``) and the coupling settings; return a description
  of its interface (for a structure: the beams' reference geometry, which the
  fluid needs to place its structure-surface particles).
* ``advance(window, t, dt, data_in) -> data_out``: advance from ``t`` to
  ``t + dt`` (one coupling window) with the interface data received; return
  the interface data to send (fluid: the window-mean nodal loads of eq. 15;
  structure: the nodal kinematics at ``t + dt``) and a ``stats`` entry.
* ``save_state(tag)`` / ``restore_state(tag)``: keep and go back to a copy of
  the solver state (implicit coupling rolls a window back with these).
* ``finalize() -> stats``: release resources.

Every value that goes in or out is plain data (dicts of numbers, strings and
numpy arrays), so that the same calls travel over the wire protocol unchanged
(docs/protocol.md: ``config``, ``advance``/``result``, ``save``, ``restore``,
``finalize``/``bye``). Interface data, per structure name::

    kinematics: {"x": (nn, 2), "theta": (nn,), "v": (nn, 2), "omega": (nn,),
                 "a": (nn, 2), "alpha": (nn,)}      node positions, rotation increments,
                                                    their rates and accelerations
    loads:      (nn, 3) nodal (F_x, F_y, M) per unit width [N/m, N]
"""
from __future__ import annotations

import copy


class SceneError(ValueError):
    """A scene key is missing, unknown, mistyped or out of range (``key`` is its dotted path)."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}" if key else reason)


class AdapterError(RuntimeError):
    """A participant could not do what it was asked (bad config, solver failure)."""

    def __init__(self, message: str, code: str = "solver_error"):
        super().__init__(message)
        self.code = code


class Participant:
    """Base class of the built-in adapters; ``role`` is "fluid" or "structure"."""

    role = ""
    name = ""

    def initialize(self, config: dict) -> dict:  # pragma: no cover - interface
        raise NotImplementedError

    def advance(self, window: int, t: float, dt: float, data_in: dict) -> dict:  # pragma: no cover
        raise NotImplementedError

    # default save/restore: a deep copy of what ``_state()`` returns
    def _state(self):
        raise NotImplementedError

    def _set_state(self, state) -> None:
        raise NotImplementedError

    def save_state(self, tag: str = "window") -> None:
        if not hasattr(self, "_saved"):
            self._saved = {}
        self._saved[tag] = copy.deepcopy(self._state())

    def restore_state(self, tag: str = "window") -> None:
        saved = getattr(self, "_saved", {})
        if tag not in saved:
            raise AdapterError(f"{self.role}: no saved state named {tag!r}", "no_state")
        self._set_state(copy.deepcopy(saved[tag]))

    #: classes (besides dicts, lists, tuples, numbers, strings and numpy arrays) that
    #: :meth:`_state` may contain; see adapters/statecodec.py
    STATE_CLASSES: tuple = ()

    def state_classes(self) -> tuple:
        return self.STATE_CLASSES

    def export_state(self) -> bytes:
        """The state as bytes, for a checkpoint on disk (restored into a freshly initialized
        participant): data-only msgpack of adapters/statecodec.py, never a pickle."""
        from .statecodec import dumps

        return dumps(self._state(), self.state_classes())

    def import_state(self, data: bytes) -> None:
        """Load :meth:`export_state` bytes; anything else (a pickle, a state of another shape)
        raises AdapterError("bad_state") before the solver is touched."""
        from .statecodec import StateError, check_like, loads

        try:
            state = loads(data, self.state_classes(), what=f"{self.role or 'participant'} state")
            check_like(self._state(), state, f"{self.role or 'participant'} state")
        except StateError as exc:
            raise AdapterError(str(exc), "bad_state") from None
        self._set_state(state)

    def checkpoint_exact(self) -> bool:
        """True when a restart from :meth:`export_state` now repeats the run bit for bit."""
        return True

    def finalize(self) -> dict:
        return {}


def structure_settings(config: dict):
    """(the scene's [structure] table, the structure dt, its [[structures]]) of an initialize config.

    The dt the coupler sends (k fluid steps) wins over ``structure.dt``; a scene without
    structures is a configuration error.
    """
    sc = config["scene"]
    settings = dict(sc.get("structure", {}))
    dt = float(config.get("dt") or settings.get("dt", 0.002))
    entries = sc.get("structures", [])
    if not entries:
        raise AdapterError("the scene has no [[structures]]", "bad_config")
    return settings, dt, entries
