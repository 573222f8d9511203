"""The participant contract of the coupling (in the spirit of preCICE's participant and FMI's doStep).

A participant is one side of the partitioned problem (the fluid or the structure). The coupler
drives every participant through the calls of :class:`Participant`, whether it is an adapter
object in this process, the coupler's handle of it (coupler/schemes/handles.py: ``LocalHandle``
and ``RemoteHandle``, which satisfy the same protocol), or a program behind the wire protocol
(docs/protocol.md: ``config``, ``advance``/``result``, ``save``, ``restore``, ``finalize``/``bye``).

The calls, in the order a coupled run makes them (``created -> initialized -> advanced ->
finalized``; :class:`PhaseGuard` refuses a call out of this order with an :class:`AdapterError`
of code ``out_of_order`` that names the call and the phase, after MUSCLE3's APIGuard):

``initialize(config) -> interface``
    pre: phase ``created`` (once). ``config``: the participant's part of the scene
    (``config["scene"]``), ``dt`` and the coupling settings; a fluid also gets the structures'
    ``structures`` and ``kinematics`` (what the structure's initialize returned).
    post: phase ``initialized``; returns the interface description (a structure: the beams'
    reference geometry ``structures`` and their ``kinematics``; a fluid: its particle counts)
    plus its initial output (``frames``, ``output``). Bad configuration: ``bad_config``.
``advance(window, t, dt, data_in) -> data_out``
    pre: initialized (or advanced). Advances from ``t`` to ``t + dt`` (one coupling window) with
    the interface data received. post: phase ``advanced``; returns the interface data only,
    :data:`INTERFACE_KEYS`: a fluid ``{"loads": {name: (nn, 3)}}`` (the window-mean nodal loads of
    eq. 15), a structure ``{"kinematics": {name: {...}}}`` at ``t + dt``. A solver failure raises
    AdapterError (``diverged``, ``bad_load``); the phase is then ``initialized`` again (the
    window produced nothing: restore a saved state and advance again, as implicit coupling does).
``output() -> dict``
    pre: phase ``advanced``. What the last advance produced for the results, never sent to the
    other side: ``stats`` (``steps``, ``wall``, ...), a fluid's ``frames``, ``probes`` and
    ``interface`` (force balance), a structure's ``output`` (per structure: time, nodes, tip, R,
    theta, energy). On the wire it travels in the same ``result`` message as the interface data.
``save_state(tag)`` / ``restore_state(tag)``
    pre: initialized or advanced. Keep / go back to a copy of the solver state under ``tag``
    (implicit coupling rolls a window back). A tag never saved: ``no_state``. post of restore:
    phase ``initialized`` (the output of the last advance no longer describes the state).
``export_state() -> bytes`` / ``import_state(data)``
    pre: initialized or advanced. The state as data-only bytes for a checkpoint on disk
    (adapters/statecodec.py, never a pickle) / load them into a participant initialized from the
    same scene; anything else: ``bad_state`` before the solver is touched. post of import:
    phase ``initialized``.
``finalize() -> stats``
    pre: any phase but ``finalized``. Release resources; post: phase ``finalized``, every later
    call is refused.

Every value that goes in or out is plain data (dicts of numbers, strings and numpy arrays), so
the same calls travel over the wire unchanged. Interface data, per structure name::

    kinematics: {"x": (nn, 2), "theta": (nn,), "v": (nn, 2), "omega": (nn,),
                 "a": (nn, 2), "alpha": (nn,)}      node positions, rotation increments,
                                                    their rates and accelerations
    loads:      (nn, 3) nodal (F_x, F_y, M) per unit width [N/m, N]

(a 3D plate, adapters/plate.py: x, theta and their rates (nn, 3) each, loads (nn, 3) = (F_w, M_x, M_y) or,
with its membrane, (nn, 5) = (F_w, M_x, M_y, F_1, F_2); the entry's ``load_columns`` says which).

Error codes (:class:`ErrorCode`) are one enum shared by the adapters, the coupler and the wire
protocol's ``error`` messages (docs/protocol.md, section 7).
"""
from __future__ import annotations

import copy
import enum
import functools
from typing import Protocol, runtime_checkable


class SceneError(ValueError):
    """A scene key is missing, unknown, mistyped or out of range (``key`` is its dotted path)."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}" if key else reason)


class ErrorCode(enum.StrEnum):
    """The code of an ``error`` message and of an :class:`AdapterError` (docs/protocol.md, section 7).

    A StrEnum: each member is its string, so ``code == "diverged"`` holds and the wire carries
    the same words as before. A program of another vendor may send a word of its own; it is kept
    as a plain string."""

    # a message the receiver refuses (coupler/wire)
    MALFORMED = "malformed"
    TOO_LARGE = "too_large"
    BAD_VERSION = "bad_version"
    UNKNOWN_KIND = "unknown_kind"
    BAD_FIELD = "bad_field"
    BAD_ARRAY = "bad_array"
    OUT_OF_SEQUENCE = "out_of_sequence"
    NOT_INTRODUCED = "not_introduced"
    UNKNOWN_PEER = "unknown_peer"
    DUPLICATE_PEER = "duplicate_peer"
    SENDER_MISMATCH = "sender_mismatch"
    BAD_TOKEN = "bad_token"
    KEY_NOT_FOR_ROLE = "key_not_for_role"
    # raised by the hub, never sent: a reply that does not answer its request
    REPLY_MISMATCH = "reply_mismatch"
    UNEXPECTED_KIND = "unexpected_kind"
    # a participant that cannot do what it was asked
    BAD_CONFIG = "bad_config"
    NOT_CONFIGURED = "not_configured"
    OUT_OF_ORDER = "out_of_order"
    SOLVER_ERROR = "solver_error"
    DIVERGED = "diverged"
    BAD_LOAD = "bad_load"
    NO_STATE = "no_state"
    BAD_STATE = "bad_state"
    PEER_FAILED = "peer_failed"
    INTERRUPTED = "interrupted"


#: codes of a participant that mean a numerical divergence (a run stopped by one is "diverged")
DIVERGED_CODES = (ErrorCode.DIVERGED, ErrorCode.BAD_LOAD)


def error_code(code) -> ErrorCode | str:
    """``code`` as an :class:`ErrorCode` member when it is one, else the plain string."""
    try:
        return ErrorCode(code)
    except ValueError:
        return str(code)


class AdapterError(RuntimeError):
    """A participant could not do what it was asked (bad config, solver failure, a call out of order)."""

    def __init__(self, message: str, code: ErrorCode | str = ErrorCode.SOLVER_ERROR):
        super().__init__(message)
        self.code = error_code(code)


# --------------------------------------------------------------------------- the contract
#: the keys of ``advance``'s answer that are interface data (sent to the other participant)
INTERFACE_KEYS = ("loads", "kinematics")
#: the keys that are output (``output()``): statistics and what the results file records
OUTPUT_KEYS = ("stats", "frames", "probes", "interface", "predicted", "output")


def split_result(data: dict) -> tuple[dict, dict]:
    """(interface data, output) of one ``result`` body as it travels on the wire: the output is
    :data:`OUTPUT_KEYS`, every other key is interface data (a program may send more)."""
    out = {k: v for k, v in data.items() if k in OUTPUT_KEYS}
    return {k: v for k, v in data.items() if k not in OUTPUT_KEYS}, out


def merge_result(data: dict, output: dict) -> dict:
    """The ``result`` body of the wire: the interface data and the output in one map."""
    return {**data, **output}


@runtime_checkable
class Participant(Protocol):
    """The calls every participant offers: the adapters (:class:`Adapter`), the external adapter and
    both coupler handles. Pre- and post-conditions: the module docstring."""

    name: str

    def initialize(self, config: dict) -> dict:
        """pre: created. Build the solver; post: initialized; returns the interface description."""

    def advance(self, window: int, t: float, dt: float, data_in: dict) -> dict:
        """pre: initialized or advanced. One window t -> t + dt; post: advanced; returns the
        interface data only (:data:`INTERFACE_KEYS`). On failure the phase is initialized."""

    def output(self) -> dict:
        """pre: advanced. What the last advance produced for the results (:data:`OUTPUT_KEYS`)."""

    def save_state(self, tag: str = "window") -> None:
        """pre: initialized or advanced. Keep a copy of the state under ``tag``; phase unchanged."""

    def restore_state(self, tag: str = "window") -> None:
        """pre: initialized or advanced, ``tag`` saved (else no_state). post: initialized."""

    def export_state(self) -> bytes:
        """pre: initialized or advanced. The state as data-only bytes (a checkpoint); phase unchanged."""

    def import_state(self, data: bytes) -> None:
        """pre: initialized or advanced, ``data`` from export_state of the same scene (else
        bad_state). post: initialized."""

    def finalize(self) -> dict:
        """pre: not finalized. Release resources; post: finalized; returns statistics."""


CALLS = ("initialize", "advance", "output", "save_state", "restore_state", "export_state", "import_state",
         "finalize")


# --------------------------------------------------------------------------- phase guard
class PhaseGuard:
    """The order of the calls of one participant (after MUSCLE3's APIGuard).

    ``enter(call)`` before a call refuses one made out of order with an AdapterError
    ``out_of_order`` naming the call and the phase ("advance called before initialize (phase:
    created)"); ``leave(call)`` after it succeeded moves to the next phase; ``failed(call)`` after
    it raised (a failed advance leaves no output: phase ``initialized``; a failed finalize still
    ends the participant)."""

    CREATED, INITIALIZED, ADVANCED, FINALIZED = "created", "initialized", "advanced", "finalized"
    _WORKING = (INITIALIZED, ADVANCED)
    ALLOWED = {"initialize": (CREATED,), "advance": _WORKING, "output": (ADVANCED,), "save_state": _WORKING,
               "restore_state": _WORKING, "export_state": _WORKING, "import_state": _WORKING,
               "finalize": (CREATED, INITIALIZED, ADVANCED)}
    AFTER = {"initialize": INITIALIZED, "advance": ADVANCED, "restore_state": INITIALIZED,
             "import_state": INITIALIZED, "finalize": FINALIZED}
    AFTER_FAILURE = {"advance": INITIALIZED, "finalize": FINALIZED}

    def __init__(self, who: str = "participant"):
        self.who = who
        self.phase = self.CREATED

    def enter(self, call: str) -> None:
        if self.phase in self.ALLOWED[call]:
            return
        if self.phase == self.FINALIZED:
            why = "after finalize"
        elif self.phase == self.CREATED:
            why = "before initialize"
        elif call == "initialize":
            why = "twice"
        else:  # output with no advance since initialize, restore_state or import_state
            why = "before advance"
        raise AdapterError(f"{self.who}: {call} called {why} (phase: {self.phase})", ErrorCode.OUT_OF_ORDER)

    def leave(self, call: str) -> None:
        self.phase = self.AFTER.get(call, self.phase)

    def failed(self, call: str) -> None:
        self.phase = self.AFTER_FAILURE.get(call, self.phase)

    def run(self, call: str, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` as the call ``call``: checked, then the phase moved."""
        self.enter(call)
        try:
            result = fn(*args, **kwargs)
        except BaseException:
            self.failed(call)
            raise
        self.leave(call)
        return result


def _guarded(call: str, fn):
    @functools.wraps(fn)
    def wrapper(self, *args, **kwargs):
        guard = self.phase_guard()
        if guard.depth:  # a call made from inside another one (e.g. super().export_state())
            return fn(self, *args, **kwargs)
        guard.depth += 1
        try:
            return guard.run(call, fn, self, *args, **kwargs)
        finally:
            guard.depth -= 1

    wrapper.__guarded__ = True
    return wrapper


class Guarded:
    """Mixin: the :data:`CALLS` a class defines run under its :class:`PhaseGuard`."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for call in CALLS:
            fn = cls.__dict__.get(call)
            if callable(fn) and not getattr(fn, "__guarded__", False):
                setattr(cls, call, _guarded(call, fn))

    def phase_guard(self) -> PhaseGuard:
        guard = self.__dict__.get("_phase_guard")
        if guard is None:
            who = f"{getattr(self, 'role', '') or 'participant'} ({getattr(self, 'name', '') or type(self).__name__})"
            guard = self.__dict__["_phase_guard"] = PhaseGuard(who)
            guard.depth = 0
        return guard

    @property
    def phase(self) -> str:
        return self.phase_guard().phase


# --------------------------------------------------------------------------- the adapters' base
class Adapter(Guarded):
    """Base class of the built-in adapters; ``role`` is "fluid" or "structure".

    A subclass writes ``initialize`` and ``advance`` (which returns the interface data and keeps
    what :meth:`output` returns in ``self.last_output``) and ``_state`` / ``_set_state`` (the solver
    state as plain data); saving, restoring, checkpoints and the phase guard come from here."""

    role = ""
    name = ""

    def initialize(self, config: dict) -> dict:  # pragma: no cover - interface
        raise NotImplementedError

    def advance(self, window: int, t: float, dt: float, data_in: dict) -> dict:  # pragma: no cover
        raise NotImplementedError

    def output(self) -> dict:
        """What the last advance produced (``stats``, frames, probes, ...): see the module docstring."""
        return self.__dict__.get("last_output", {})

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
            raise AdapterError(f"{self.role}: no saved state named {tag!r}", ErrorCode.NO_STATE)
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
            self._check_state(state)
        except StateError as exc:
            raise AdapterError(str(exc), ErrorCode.BAD_STATE) from None
        self._set_state(state)

    def _check_state(self, state) -> None:
        """Raise StateError when an imported ``state`` of the right structure still does not fit
        this participant (array sizes, parameters of another scene); the default accepts it."""

    def checkpoint_exact(self) -> bool:
        """True when a restart from :meth:`export_state` now repeats the run bit for bit."""
        return True

    def finalize(self) -> dict:
        return {}
