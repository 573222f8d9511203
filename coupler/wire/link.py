"""A solver's side of the transport: a ZeroMQ DEALER that talks to the coupler's hub.

``PeerLink(endpoint, "fluid")`` connects (the hub need not be up yet); :meth:`PeerLink.hello`
introduces the peer and waits for the welcome. Given the run's token (``token=``, from
``MPSFEM_RUN_TOKEN``) the hello carries a fresh nonce and HMAC(token, nonce), never the token,
and a welcome that does not prove the hub knows the token (``proof``) raises
:class:`~coupler.wire.errors.HubNotProven`: a program that bound the endpoint first learns
nothing it can use and gets nothing done. A failed CURVE handshake is read from the socket monitor
and raised as :class:`~coupler.wire.errors.HandshakeError`. A message larger than
``LAZY_DECODE_BYTES`` is queued undecoded and decoded by the thread that takes it (:meth:`recv`),
outside the lock and in pieces, so heartbeats go on while a big ``restore`` state is decoded.
Heartbeats, liveness and the
background thread: coupler/wire/endpoint.py.
"""

from __future__ import annotations

import collections
import logging
import os
import time as _time

import zmq
from zmq.utils.monitor import recv_monitor_message

from coupler.wire.endpoint import DEFAULT_HEARTBEAT_INTERVAL, DEFAULT_TIMEOUT, HUB_NAME, Counters, Endpoint, \
    RateLimit, atomic_send
from coupler.wire.errors import HandshakeError, HubNotProven, PeerLost, TransportTimeout, check_reply
from coupler.wire.keys import CurveClient, check_z85_key
from coupler.wire.protocol import DEFAULT_MAX_BYTES, Message, ProtocolError, SequenceChecker, decode, encode, \
    error_body
from coupler.wire.token import hello_auth, new_nonce, same_mac, welcome_proof

__all__ = ["PeerLink"]

log = logging.getLogger(__name__)

#: Messages larger than this are decoded by the thread that takes them (PeerLink.recv), outside
#: the lock, so that the heartbeat thread keeps sending while a big message is decoded.
LAZY_DECODE_BYTES = 64 * 1024


class _Raw:
    """A message kept undecoded until it is taken (see LAZY_DECODE_BYTES)."""

    __slots__ = ("data",)

    def __init__(self, data):
        self.data = data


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
        self._raw_pending = 0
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

    def hello(self, body: dict | None = None, timeout: float = 30.0, token: str | None = None) -> dict:
        """Introduce this peer to the hub and wait for its welcome.

        Returns the welcome body.  Raises RemoteError if the hub refuses the
        hello (e.g. unknown or duplicate name), HandshakeError if the
        connection is refused (e.g. CURVE key not authorised),
        TransportTimeout if the hub does not answer, HubNotProven if ``token``
        is given and the welcome does not prove that the hub knows it.
        """
        info = {"pid": os.getpid()}
        info.update(body or {})
        nonce = None
        if token:  # prove the token without sending it; the welcome must prove it back
            nonce = new_nonce()
            info.pop("token", None)
            info.update(nonce=nonce, auth=hello_auth(token, self.name, nonce))
        with self._lock:
            self._check_open()
            self._checker.forget(self.hub_name)
            self._send("hello", info, 0, 0.0)

        def ready():
            if self._handshake_failure is not None:
                raise HandshakeError(self._handshake_failure)
            for i, m in enumerate(self._inbox):
                if isinstance(m, Message) and m.kind in ("hello", "error"):
                    del self._inbox[i]
                    return m
            return None

        reply = self._wait(ready, timeout, lambda: f"the welcome of {self.hub_name}")
        check_reply(self.hub_name, reply, "hello")
        if nonce is not None and not same_mac(reply.body.get("proof"), welcome_proof(token, self.name, nonce)):
            with self._lock:
                self._inbox.clear()  # nothing from an impostor is ever used
            raise HubNotProven(f"the hub at {self.endpoint} did not prove that it knows this run's token "
                               "(another program holds the endpoint?)")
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

        deadline = _time.monotonic() + timeout
        while True:
            item = self._wait(ready, max(0.0, deadline - _time.monotonic()),
                              lambda: f"a message from {self.hub_name}")
            if not isinstance(item, _Raw):
                return item
            msg = self._take_raw(item)  # decoded here, without the lock
            if msg is not None:
                return msg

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
        with atomic_send():  # a signal right after the send is raised once seq is counted
            sent = self._send_frames([data], deadline)
            if sent:
                self._seq = seq + 1
        if not sent:
            if deadline is not None:
                raise TransportTimeout(f"{self.name}: send queue to {self.hub_name} stayed full")
            return None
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
        if len(frames[0]) > LAZY_DECODE_BYTES or self._raw_pending:
            # large (or behind a large one, to keep the seq order): decoded by the taker
            self._raw_pending += 1
            self._inbox.append(_Raw(frames[0]))
            return
        try:
            msg = decode(frames[0], self.max_bytes)
        except ProtocolError as err:
            self._refuse(err, None)
            return
        if self._accept(msg):
            self._inbox.append(msg)

    def _take_raw(self, item: _Raw) -> Message | None:
        """Decode a deferred message (outside the lock, in pieces that yield the GIL), then check
        it in order; the message, or None if it was refused or a heartbeat."""
        try:
            msg, err = decode(item.data, self.max_bytes), None
        except ProtocolError as exc:
            msg, err = None, exc
        with self._lock:
            self._raw_pending = max(0, self._raw_pending - 1)
            if err is not None:
                self._refuse(err, None)
                return None
            return msg if self._accept(msg) else None

    def _accept(self, msg: Message) -> bool:
        """Sender and seq checks of a decoded message; True if it is to be delivered (not a
        heartbeat, not refused)."""
        if msg.sender != self.hub_name:
            self._refuse(ProtocolError(f"sender {msg.sender!r} is not the hub "
                                       f"{self.hub_name!r}", "sender_mismatch"), msg)
            return False
        try:
            self._checker.check(msg.sender, msg.seq)
        except ProtocolError as err:
            self._refuse(err, msg)
            return False
        return msg.kind != "heartbeat"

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
