"""A solver's side of the transport: a ZeroMQ DEALER that talks to the coupler's hub.

``PeerLink(endpoint, "fluid")`` connects (the hub need not be up yet); :meth:`PeerLink.hello`
introduces the peer (with the run's token from ``MPSFEM_RUN_TOKEN`` when the caller puts it in
the body) and waits for the welcome.  A failed CURVE handshake is read from the socket monitor
and raised as :class:`~coupler.wire.errors.HandshakeError`.  Heartbeats, liveness and the
background thread: coupler/wire/endpoint.py.
"""

from __future__ import annotations

import collections
import logging
import os
import time as _time

import zmq
from zmq.utils.monitor import recv_monitor_message

from coupler.wire.endpoint import DEFAULT_HEARTBEAT_INTERVAL, DEFAULT_TIMEOUT, HUB_NAME, Counters, Endpoint, RateLimit
from coupler.wire.errors import HandshakeError, PeerLost, TransportTimeout, check_reply
from coupler.wire.keys import CurveClient, check_z85_key
from coupler.wire.protocol import DEFAULT_MAX_BYTES, Message, ProtocolError, SequenceChecker, decode, encode, \
    error_body

__all__ = ["PeerLink"]

log = logging.getLogger(__name__)

_HANDSHAKE_EVENTS = (zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                     | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)


class PeerLink(Endpoint):
    """Solver-side DEALER socket talking to the hub.

    ``PeerLink(endpoint, "fluid")`` connects (the hub need not be up yet);
    :meth:`hello` introduces the peer and waits for the hub's welcome.  After
    that heartbeats flow both ways; if the hub is silent for ``hub_timeout``
    seconds, calls raise ``PeerLost("coupler", reason)``.
    """

    def __init__(
        self,
        endpoint: str,
        name: str,
        *,
        heartbeat_interval: float = DEFAULT_HEARTBEAT_INTERVAL,
        hub_timeout: float = DEFAULT_TIMEOUT,
        max_bytes: int = DEFAULT_MAX_BYTES,
        curve: CurveClient | None = None,
        hub_name: str = HUB_NAME,
    ):
        super().__init__(name, heartbeat_interval, hub_timeout, max_bytes)
        self.endpoint = endpoint
        self.hub_name = hub_name
        self._seq = 0
        self._checker = SequenceChecker()
        self._inbox: collections.deque = collections.deque()
        self._registered = False
        self._last_heard = self._last_sent = _time.monotonic()
        self._lost: str | None = None
        self._handshake_failure: str | None = None
        self._counters = Counters()
        self._refusals = RateLimit()
        self.welcome: dict = {}
        try:
            self._sock = self._new_socket(zmq.DEALER)
            # A fixed routing id keeps the hub's registration valid across
            # reconnects of this link; the random part keeps links distinct.
            self._sock.setsockopt(zmq.ROUTING_ID, f"{name}-{os.urandom(6).hex()}".encode())
            if curve is not None:
                self._sock.curve_publickey = check_z85_key(curve.public_key, "client public key")
                self._sock.curve_secretkey = check_z85_key(curve.secret_key, "client secret key")
                self._sock.curve_serverkey = check_z85_key(curve.server_key, "server public key")
            self._monitor = self._sock.get_monitor_socket(_HANDSHAKE_EVENTS)
            self._sock.connect(endpoint)
        except BaseException:
            self._closed = True
            self._ctx.destroy(linger=0)
            raise
        self._poller.register(self._sock, zmq.POLLIN)
        self._poller.register(self._monitor, zmq.POLLIN)
        self._start()

    def _teardown(self) -> None:
        try:
            self._sock.disable_monitor()
        except Exception:
            pass

    # -- public API --------------------------------------------------------

    def hello(self, body: dict | None = None, timeout: float = 30.0) -> dict:
        """Introduce this peer to the hub and wait for its welcome.

        Returns the welcome body.  Raises RemoteError if the hub refuses the
        hello (e.g. unknown or duplicate name), HandshakeError if the
        connection is refused (e.g. CURVE key not authorised),
        TransportTimeout if the hub does not answer.
        """
        info = {"pid": os.getpid()}
        info.update(body or {})
        with self._lock:
            self._check_open()
            self._checker.forget(self.hub_name)
            self._send("hello", info, 0, 0.0)

        def ready():
            if self._handshake_failure is not None:
                raise HandshakeError(self._handshake_failure)
            for i, m in enumerate(self._inbox):
                if m.kind in ("hello", "error"):
                    del self._inbox[i]
                    return m
            return None

        reply = self._wait(ready, timeout, lambda: f"the welcome of {self.hub_name}")
        check_reply(self.hub_name, reply, "hello")
        with self._lock:
            self._registered = True
            self._last_heard = _time.monotonic()
            self._due_at = self._next_due()
            self.welcome = dict(reply.body)
        return self.welcome

    def send(self, kind: str, body: dict | None = None, *, window: int = 0,
             time: float = 0.0) -> int:
        """Send one message to the hub; return its seq."""
        with self._lock:
            self._check_open()
            self._raise_if_lost()
            return self._send(kind, body or {}, window, time,
                              deadline=_time.monotonic() + self.timeout)

    def reply(self, to: Message, kind: str, body: dict | None = None) -> int:
        """Answer ``to`` with the same window and time, naming it by ``ref_seq`` in the body."""
        body = dict(body or {})
        body["ref_seq"] = to.seq
        return self.send(kind, body, window=to.window, time=to.time)

    def recv(self, timeout: float = 10.0) -> Message:
        """The next message from the hub (heartbeats are not returned).
        Raises TransportTimeout, or PeerLost if the hub is lost."""

        def ready():
            self._raise_if_lost()
            return self._inbox.popleft() if self._inbox else None

        return self._wait(ready, timeout, lambda: f"a message from {self.hub_name}")

    def request(self, kind: str, body: dict | None = None, *, window: int = 0,
                time: float = 0.0, timeout: float = 10.0, expect: str | None = None) -> Message:
        """Send a message and wait for the hub's answer (error -> RemoteError)."""
        self.send(kind, body, window=window, time=time)
        return check_reply(self.hub_name, self.recv(timeout), expect)

    def counters(self) -> Counters:
        """Traffic with the hub so far."""
        with self._lock:
            return self._counters.copy()

    def take_counters(self) -> Counters:
        """Like :meth:`counters`, and reset them."""
        with self._lock:
            out, self._counters = self._counters, Counters()
            return out

    @property
    def lost(self) -> str | None:
        """Why the hub was declared lost, or None."""
        return self._lost

    # -- internals -----------------------------------------------------------

    def _raise_if_lost(self) -> None:
        if self._lost is not None:
            raise PeerLost(self.hub_name, self._lost)

    def _send(self, kind: str, body: dict, window: int, time: float,
              deadline: float | None = None) -> int | None:
        seq = self._seq
        data = encode(Message(self.name, kind, window, time, seq, body), self.max_bytes)
        if not self._send_frames([data], deadline):
            if deadline is not None:
                raise TransportTimeout(f"{self.name}: send queue to {self.hub_name} stayed full")
            return None
        self._seq = seq + 1
        self._last_sent = _time.monotonic()
        self._counters.bytes_sent += len(data)
        self._counters.messages_sent += 1
        return seq

    def _refuse(self, err: ProtocolError, msg: Message | None) -> None:
        self._refusals.warning("%s: refused message from %s: %s: %s", self.name, self.hub_name,
                               err.code, err.reason)
        if msg is not None and msg.kind == "error":
            return
        try:
            self._send("error", error_body(err.code, err.reason, msg),
                       msg.window if msg else 0, msg.time if msg else 0.0)
        except Exception as exc:
            log.debug("%s: could not send error reply: %s", self.name, exc)

    def _on_frames(self, frames: list) -> None:
        self._counters.bytes_received += sum(len(f) for f in frames)
        self._counters.messages_received += 1
        self._last_heard = _time.monotonic()
        if len(frames) != 1:
            self._refuse(ProtocolError(f"expected 1 frame, got {len(frames)}"), None)
            return
        try:
            msg = decode(frames[0], self.max_bytes)
        except ProtocolError as err:
            self._refuse(err, None)
            return
        if msg.sender != self.hub_name:
            self._refuse(ProtocolError(f"sender {msg.sender!r} is not the hub "
                                       f"{self.hub_name!r}", "sender_mismatch"), msg)
            return
        try:
            self._checker.check(msg.sender, msg.seq)
        except ProtocolError as err:
            self._refuse(err, msg)
            return
        if msg.kind != "heartbeat":
            self._inbox.append(msg)

    def _on_other_events(self, events: dict) -> None:
        if self._monitor not in events:
            return
        while True:
            try:
                ev = recv_monitor_message(self._monitor, zmq.NOBLOCK)
            except zmq.Again:
                return
            if self._registered:
                continue
            if ev["event"] == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
                self._handshake_failure = (f"connection to {self.endpoint} refused by the hub "
                                           f"(authentication failed, status {ev['value']})")
            else:
                self._handshake_failure = (
                    f"handshake with {self.endpoint} failed: protocol error "
                    f"{ev['value']:#x} (event {ev['event']:#x}; e.g. CURVE enabled "
                    f"on one side only, or a wrong server key)")
            log.warning("%s: %s", self.name, self._handshake_failure)

    def _heartbeats(self, now: float) -> None:
        if self._registered and self._lost is None and \
                now - self._last_sent >= self.heartbeat_interval:
            try:
                self._send("heartbeat", {}, 0, 0.0)
            except Exception as exc:
                log.debug("%s: heartbeat failed: %s", self.name, exc)

    def _next_due(self) -> float:
        if not self._registered or self._lost is not None:
            return float("inf")
        return min(self._last_sent + self.heartbeat_interval, self._last_heard + self.timeout + 1e-3)

    def _liveness(self, now: float) -> None:
        if self._registered and self._lost is None:
            silent = now - self._last_heard
            if silent > self.timeout:
                self._lost = f"silent for {silent:.1f} s (timeout {self.timeout:g} s)"
                log.warning("%s: hub %s lost: %s", self.name, self.hub_name, self._lost)
