"""Handles: the participants as the coupling schemes see them.

:class:`LocalHandle` wraps a participant object in this process (``--single-process``),
:class:`RemoteHandle` one behind the ZeroMQ hub (another process, maybe another machine; the
requests of docs/protocol.md). Both satisfy :class:`adapters.base.Participant` with the adapters'
own names, so a scheme does not know which it has; ``start`` / ``finish`` split ``advance`` in two
(the parallel-explicit scheme starts both sides before it waits for either).

On the wire one ``result`` message carries a window's interface data and its output together;
:class:`RemoteHandle` splits it (adapters.base.split_result): ``advance`` returns the interface
data, ``output()`` the rest, as an adapter does.
"""
from __future__ import annotations

import time

from adapters.base import AdapterError, ErrorCode, PhaseGuard, split_result


class LocalHandle:
    """A participant object in this process (``--single-process``), its calls under a
    :class:`~adapters.base.PhaseGuard` (for adapters that do not derive from ``Adapter``)."""

    def __init__(self, name, participant):
        self.name = name
        self.p = participant
        self.guard = PhaseGuard(name)
        self._pending = None
        self._wall = 0.0

    def initialize(self, config):
        return self.guard.run("initialize", self.p.initialize, config)

    def start(self, window, t, dt, data):
        """The first half of :meth:`advance` (in one process it does the whole window)."""
        t0 = time.perf_counter()
        self._pending = self.guard.run("advance", self.p.advance, window, t, dt, data)
        self._wall = time.perf_counter() - t0

    def finish(self):
        """The interface data of the window :meth:`start` began."""
        if self._pending is None:
            raise AdapterError(f"{self.name}: finish called before start", ErrorCode.OUT_OF_ORDER)
        out, self._pending = self._pending, None
        return out

    def advance(self, window, t, dt, data):
        self.start(window, t, dt, data)
        return self.finish()

    def output(self):
        """The participant's output of the last advance; ``stats["wall"]`` measured here if it has none."""
        out = self.guard.run("output", self.p.output)
        out.setdefault("stats", {}).setdefault("wall", self._wall)
        return out

    def save_state(self, tag="window"):
        self.guard.run("save_state", self.p.save_state, tag)

    def restore_state(self, tag="window"):
        self.guard.run("restore_state", self.p.restore_state, tag)

    def export_state(self):
        return self.guard.run("export_state", self.p.export_state)

    def import_state(self, data):
        self._output = None
        self.guard.run("import_state", self.p.import_state, data)

    def finalize(self):
        return self.guard.run("finalize", self.p.finalize) or {}


class RemoteHandle:
    """A participant behind the hub (another process, maybe another machine).

    Every reply must name its request (window and ``ref_seq``; errors.ReplyMismatch
    otherwise). A peer that stays alive (heartbeats) but does not answer is reported by name
    (PeerLost) once a request has waited ``factor`` times the slowest answer so far, at least
    ``floor`` seconds (``first`` before anything was measured). The order of the calls is
    guarded by the peer's adapter: a call out of order comes back as a RemoteError of code
    ``out_of_order``."""

    #: seconds the first answer (the config: building the solver, compiling a first run's kernels) may take
    FIRST_ANSWER = 600.0

    def __init__(self, name, hub, floor=60.0, factor=20.0, first=FIRST_ANSWER):
        self.name = name
        self.hub = hub
        self.floor, self.factor, self.first = float(floor), float(factor), float(first)
        self.slowest = None
        self._window = (0, 0.0)
        self._pending = None
        self._output = None

    def bound(self) -> float:
        """Seconds a request may wait for its answer."""
        return self.first if self.slowest is None else max(self.floor, self.factor * self.slowest)

    def _wait(self, kind, window, seq, t0):
        from coupler.wire.errors import PeerLost, TransportTimeout

        limit = self.bound()
        try:
            msg = self.hub.recv_reply(self.name, kind, window, seq, max(0.0, t0 + limit - time.perf_counter()))
        except TransportTimeout:
            ref = (f"{self.factor:g} x the slowest answer so far, {self.slowest:.3g} s, at least {self.floor:g} s"
                   if self.slowest is not None else "nothing measured yet")
            raise PeerLost(self.name, f"alive but no {kind} for window {window} after {limit:.3g} s "
                                      f"(limit: {ref})") from None
        took = time.perf_counter() - t0
        self.slowest = took if self.slowest is None else max(self.slowest, took)
        return msg

    def _request(self, kind, body, window=0, t=0.0):
        from coupler.wire.errors import REPLY_KIND

        t0 = time.perf_counter()
        seq = self.hub.send(self.name, kind, body, window=window, time=float(t))
        return self._wait(REPLY_KIND[kind], window, seq, t0)

    def initialize(self, config):
        seq = self.hub.send(self.name, "config", {"config": config})
        from coupler.wire.errors import PeerLost, TransportTimeout

        try:  # building the solver is not a step: it only gets the first-answer bound
            return self.hub.recv_reply(self.name, "config", 0, seq, self.first).body.get("interface", {})
        except TransportTimeout:
            raise PeerLost(self.name, f"alive but no config answer after {self.first:g} s") from None

    def start(self, window, t, dt, data):
        self._window = (window, t)
        t0 = time.perf_counter()
        seq = self.hub.send(self.name, "advance", {"dt": float(dt), "data": data}, window=window, time=float(t))
        self._pending = (window, seq, t0)

    def finish(self):
        if self._pending is None:
            raise AdapterError(f"{self.name}: finish called before start", ErrorCode.OUT_OF_ORDER)
        window, seq, t0 = self._pending
        self._pending = None
        self._output = None
        data, self._output = split_result(self._wait("result", window, seq, t0).body.get("data", {}))
        return data

    def advance(self, window, t, dt, data):
        self.start(window, t, dt, data)
        return self.finish()

    def output(self):
        """The output part of the last ``result`` (its ``stats``, frames, probes, ...)."""
        if self._output is None:
            raise AdapterError(f"{self.name}: output called before advance", ErrorCode.OUT_OF_ORDER)
        return self._output

    def save_state(self, tag="window"):
        self._request("save", {"tag": tag}, *self._window)

    def restore_state(self, tag="window"):
        self._output = None  # the last result no longer describes the peer's state
        self._request("restore", {"tag": tag}, *self._window)

    def finalize(self, timeout=60.0):
        """Stop the peer. The answer of a request still in flight (a run interrupted during a
        window) may come before the peer's "bye": it is skipped, not taken for a protocol error."""
        from coupler.wire.errors import TransportTimeout, check_reply

        end = time.perf_counter() + timeout
        seq = self.hub.send(self.name, "finalize", {})
        while True:
            left = end - time.perf_counter()
            if left <= 0:
                raise TransportTimeout(f"no bye from {self.name!r} after {timeout:g} s")
            msg = self.hub.recv(self.name, left)
            if msg.kind != "error" and msg.body.get("ref_seq") != seq:
                continue  # the reply to an earlier request
            return check_reply(self.name, msg, "bye", 0, seq).body.get("stats", {})

    def export_state(self):
        return self._request("save", {"tag": "checkpoint", "export": True}, *self._window).body.get("state")

    def import_state(self, data):
        self._output = None
        self._request("restore", {"tag": "checkpoint", "state": data}, *self._window)


def _is_participant_failure(exc) -> bool:
    """A participant answered a request with a failure (not a lost process or a bug here)."""
    if isinstance(exc, AdapterError):
        return exc.code == ErrorCode.DIVERGED
    try:
        from coupler.wire.errors import RemoteError
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, RemoteError) and exc.code == ErrorCode.DIVERGED
