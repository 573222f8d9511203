"""The coupler's side of the transport: a ZeroMQ ROUTER serving a fixed set of named peers.

A peer's frame is identified by its routing id (the envelope) before its body is decoded: a
connection that has not said hello may send at most ``PRE_HELLO_MAX_BYTES`` (4 KiB, a hello),
larger ones are refused unread, and a stranger's message is decoded under a small element budget
(``protocol.decode_hello``: 16 entries a map or list), so it costs microseconds whatever it holds;
an introduced peer's maps and lists are length-capped by msgpack itself (``protocol.MAX_MAP_LEN``).
An introduced peer's message larger than ``LAZY_DECODE_BYTES`` is queued undecoded and decoded by
the thread that takes it (:meth:`Hub.recv`), outside the lock and in pieces that yield the GIL
(``protocol.STREAM_BYTES``), so the heartbeat thread is never held up by a decode.

A hello is accepted only with the run's token when the hub has one (``token=``; ``mpsfem run``
hands a fresh one to its processes in ``MPSFEM_RUN_TOKEN``): the hello carries HMAC(token, nonce)
(``token.hello_auth``; the token itself in clear is still accepted from older programs), each
nonce is admitted once, and the welcome proves that the hub knows the token
(``token.welcome_proof`` of the nonce;
coupler/wire/hub_hello.py). With CURVE (coupler/wire/keys.py) a hello is accepted
only from a key authorised for that peer name. Every reply must name its request (same window,
body key ``ref_seq`` = the request's seq); :meth:`Hub.request` and :meth:`Hub.recv_reply` raise
:class:`~coupler.wire.errors.ReplyMismatch` on anything else. A bind that fails raises
:class:`~coupler.wire.errors.BindError` naming the endpoint. Heartbeats, liveness and the
background thread: coupler/wire/endpoint.py.
"""

from __future__ import annotations

import collections
import itertools
import logging
import time as _time
from typing import Iterable

import zmq
import zmq.auth.thread

from coupler.wire.endpoint import DEFAULT_HEARTBEAT_INTERVAL, DEFAULT_TIMEOUT, HUB_NAME, Counters, Endpoint, RateLimit
from coupler.wire.errors import REPLY_KIND, BindError, PeerLost, TransportError, check_reply
from coupler.wire.keys import CurveServer, KeyList, check_z85_key
from coupler.wire.hub_hello import HelloAdmission, _Peer
from coupler.wire.protocol import DEFAULT_MAX_BYTES, HELLO_MAX_BYTES, Message, ProtocolError, SequenceChecker, \
    decode, decode_hello, encode, error_body, valid_name

__all__ = ["Hub", "PRE_HELLO_MAX_BYTES", "LAZY_DECODE_BYTES"]

log = logging.getLogger(__name__)

#: Largest message accepted from a connection that has not said hello (a hello is ~200 bytes).
PRE_HELLO_MAX_BYTES = HELLO_MAX_BYTES

#: An introduced peer's messages larger than this are decoded by the thread that takes them
#: (Hub.recv), outside the hub's lock, so heartbeats never wait for a decode.
LAZY_DECODE_BYTES = 64 * 1024


class _Raw:
    """An introduced peer's message kept undecoded until it is taken (see LAZY_DECODE_BYTES)."""

    __slots__ = ("rid", "data")

    def __init__(self, rid: bytes, data: bytes):
        self.rid, self.data = rid, data


class Hub(HelloAdmission, Endpoint):
    """Coupler-side ROUTER socket serving a fixed set of named peers.

    ``Hub(endpoint, peer_names)`` binds ``endpoint`` (``"tcp://127.0.0.1:*"``
    picks a free port; the actual address is :attr:`endpoint`).  Peers may
    connect before or after the bind, in any order; :meth:`wait_for_peers`
    waits until all of ``peer_names`` have said hello.

    ``peer_timeout`` is how long a peer may be silent before it is declared
    lost; the first call that involves it then raises :class:`PeerLost`.
    """

    def __init__(
        self,
        endpoint: str,
        peer_names: Iterable[str],
        *,
        heartbeat_interval: float = DEFAULT_HEARTBEAT_INTERVAL,
        peer_timeout: float = DEFAULT_TIMEOUT,
        max_bytes: int = DEFAULT_MAX_BYTES,
        curve: CurveServer | None = None,
        name: str = HUB_NAME,
        token: str | None = None,
    ):
        super().__init__(name, heartbeat_interval, peer_timeout, max_bytes)
        self.peer_names = frozenset(peer_names)
        self._token = token or None
        self._nonces: set[str] = set()  # of the hellos admitted: a replayed hello is refused
        self._roles = dict(curve.roles) if curve is not None and curve.roles is not None else None
        self._frame_user: str | None = None
        self._refusals = RateLimit()
        self._raw_pending: dict[str, int] = {}
        for n in self.peer_names:
            if not valid_name(n) or n == name:
                raise ValueError(f"invalid peer name {n!r}")
        self._peers: dict[str, _Peer] = {}
        self._rid_name: dict[bytes, str] = {}
        self._out_seq: dict[bytes, int] = {}
        self._checker = SequenceChecker()
        self._inbox: dict[str, collections.deque] = {n: collections.deque() for n in self.peer_names}
        self._arrival = itertools.count()
        self._lost: dict[str, str] = {}
        self._counters: dict[str | None, Counters] = {}
        self.peer_info: dict[str, dict] = {}
        self._auth = None
        try:
            self._sock = self._new_socket(zmq.ROUTER)
            self._sock.setsockopt(zmq.ROUTER_MANDATORY, 1)
            if curve is not None:
                self._auth = zmq.auth.thread.ThreadAuthenticator(self._ctx, log=log)
                self._auth.start()
                self._auth.configure_curve_callback("*", KeyList(curve.authorized))
                self._sock.curve_server = True
                self._sock.curve_publickey = check_z85_key(curve.public_key, "server public key")
                self._sock.curve_secretkey = check_z85_key(curve.secret_key, "server secret key")
            try:
                self._sock.bind(endpoint)
            except zmq.ZMQError as exc:  # e.g. another program holds the port: one line, not a traceback
                raise BindError(f"cannot bind {endpoint}: {zmq.strerror(exc.errno)}") from None
            self.endpoint: str = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
        except BaseException:
            self._closed = True
            self._teardown()
            self._ctx.destroy(linger=0)
            raise
        self._poller.register(self._sock, zmq.POLLIN)
        log.info("hub %s listening on %s for %s", name, self.endpoint, sorted(self.peer_names))
        self._start()

    def _teardown(self) -> None:
        if self._auth is not None:
            try:
                self._auth.stop()
            except Exception:
                pass
            self._auth = None

    # -- public API --------------------------------------------------------

    @property
    def connected(self) -> frozenset[str]:
        """Names of the peers currently registered (said hello, not lost)."""
        with self._lock:
            return frozenset(self._peers)

    @property
    def lost(self) -> dict[str, str]:
        """Peers declared lost, with the reason."""
        with self._lock:
            return dict(self._lost)

    def wait_for_peers(self, timeout: float = 30.0) -> dict[str, dict]:
        """Wait until every expected peer has said hello; return their hello
        bodies by name.  Raises TransportTimeout naming the missing ones."""

        def ready():
            for n in sorted(self.peer_names):
                self._raise_if_lost(n)
            if self.peer_names <= set(self._peers):
                return {n: self.peer_info.get(n, {}) for n in self.peer_names}
            return None

        def missing():
            return "peers " + ", ".join(sorted(self.peer_names - set(self._peers)))

        return self._wait(ready, timeout, missing)

    def send(self, name: str, kind: str, body: dict | None = None, *,
             window: int = 0, time: float = 0.0) -> int:
        """Send one message to peer ``name``; return its seq."""
        with self._lock:
            self._check_open()
            self._raise_if_lost(name)
            peer = self._peers.get(name)
            if peer is None:
                raise TransportError(f"peer {name!r} is not connected")
            seq = self._send_to(peer.rid, kind, body or {}, window, time,
                                deadline=_time.monotonic() + self.timeout)
            if seq is None:
                if name not in self._lost:
                    self._declare_lost(name, f"unreachable for {self.timeout:g} s "
                                             "(connection closed or send queue full)")
                self._raise_if_lost(name)
            return seq

    def recv(self, name: str | None = None, timeout: float = 10.0) -> Message:
        """The next message from peer ``name`` (or from any peer, oldest first).
        Raises TransportTimeout, or PeerLost if the peer (any peer) is lost."""
        names = sorted(self.peer_names) if name is None else [name]
        if name is not None and name not in self.peer_names:
            raise ValueError(f"unknown peer {name!r}")

        def ready():
            best = None
            for n in names:
                self._raise_if_lost(n)
                q = self._inbox[n]
                if q and (best is None or q[0][0] < best[0][0]):
                    best, best_name = q, n
            return (best_name, best.popleft()[1]) if best is not None else None

        deadline = _time.monotonic() + timeout
        while True:
            n, item = self._wait(ready, max(0.0, deadline - _time.monotonic()),
                                 lambda: f"a message from {name or 'any peer'}")
            if not isinstance(item, _Raw):
                return item
            msg = self._take_raw(n, item)  # decoded here, without the lock
            if msg is not None:
                return msg

    def request(self, name: str, kind: str, body: dict | None = None, *, window: int = 0,
                time: float = 0.0, timeout: float = 10.0, expect: str | None = None) -> Message:
        """Send a request and wait for the reply of peer ``name``.

        An "error" reply raises RemoteError; a reply of another kind than
        ``expect`` (default ``REPLY_KIND[kind]``), or one that does not name
        this request (window, ``ref_seq``), raises :class:`ReplyMismatch`.
        """
        seq = self.send(name, kind, body, window=window, time=time)
        return self.recv_reply(name, expect or REPLY_KIND.get(kind), window, seq, timeout)

    def recv_reply(self, name: str, expect: str | None, window: int, seq: int,
                   timeout: float = 10.0) -> Message:
        """The reply of ``name`` to the request sent with ``window`` and ``seq`` (see request)."""
        return check_reply(name, self.recv(name, timeout), expect, window, seq)

    def gather(self, names: Iterable[str] | None = None, timeout: float = 10.0,
               expect: str | None = None) -> dict[str, Message]:
        """One message from each of ``names`` (default: all expected peers)."""
        pending = set(self.peer_names if names is None else names)
        got: dict[str, Message] = {}

        def ready():
            for n in sorted(pending):
                self._raise_if_lost(n)
                while self._inbox[n] and n in pending:
                    item = self._inbox[n].popleft()[1]
                    if isinstance(item, _Raw):
                        item = self._take_raw(n, item)  # (decoded under the lock here)
                        if item is None:
                            continue
                    got[n] = check_reply(n, item, expect)
                    pending.discard(n)
            return got if not pending else None

        return self._wait(ready, timeout, lambda: "messages from " + ", ".join(sorted(pending)))

    def request_all(self, kind: str, bodies: dict[str, dict], *, window: int = 0,
                    time: float = 0.0, timeout: float = 10.0,
                    expect: str | None = None) -> dict[str, Message]:
        """Send ``bodies[name]`` to each named peer, then gather the replies."""
        for n in sorted(bodies):
            self.send(n, kind, bodies[n], window=window, time=time)
        return self.gather(bodies.keys(), timeout, expect or REPLY_KIND.get(kind))

    def counters(self) -> dict[str, Counters]:
        """Traffic per peer name (key None: connections that never said hello)."""
        with self._lock:
            return {k: c.copy() for k, c in self._counters.items()}

    def take_counters(self) -> dict[str, Counters]:
        """Like :meth:`counters`, and reset them (e.g. once per window)."""
        with self._lock:
            out = self._counters
            self._counters = {}
            return out

    # -- internals -----------------------------------------------------------

    def _count(self, name: str | None, sent: int = 0, received: int = 0) -> None:
        c = self._counters.get(name)
        if c is None:
            c = self._counters[name] = Counters()
        if sent:
            c.bytes_sent += sent
            c.messages_sent += 1
        if received:
            c.bytes_received += received
            c.messages_received += 1

    def _raise_if_lost(self, name: str) -> None:
        reason = self._lost.get(name)
        if reason is not None:
            raise PeerLost(name, reason)

    def _send_to(self, rid: bytes, kind: str, body: dict, window: int, time: float,
                 deadline: float | None = None) -> int | None:
        """Encode and send to a routing id; return the seq, or None if not sent."""
        seq = self._out_seq.get(rid, 0)
        data = encode(Message(self.name, kind, window, time, seq, body), self.max_bytes)
        # the seq is taken before the frames leave: a signal that interrupts this call after the
        # send (Ctrl-C between two bytecodes) must not let the next message reuse it, which the
        # peer refuses as out of sequence (it then waited for the heartbeat timeout to stop)
        self._out_seq[rid] = seq + 1
        if not self._send_frames([rid, data], deadline):
            return None
        name = self._rid_name.get(rid)
        self._count(name, sent=len(data))
        if name is not None:
            self._peers[name].last_sent = _time.monotonic()
        return seq

    def _refuse(self, rid: bytes, err: ProtocolError, msg: Message | None) -> None:
        """Log one line and answer the sender with an "error" message."""
        who = self._rid_name.get(rid) or f"unidentified connection {rid.hex()[:16]}"
        self._refusals.warning("hub: refused message from %s: %s: %s", who, err.code, err.reason)
        if msg is not None and msg.kind == "error":
            return  # never answer an error with an error
        try:
            self._send_to(rid, "error", error_body(err.code, err.reason, msg),
                          msg.window if msg else 0, msg.time if msg else 0.0)
        except Exception as exc:  # the reply is best effort
            log.debug("hub: could not send error reply: %s", exc)
        if len(self._out_seq) > 4096:  # forget counters of strangers
            known = {p.rid for p in self._peers.values()}
            self._out_seq = {r: s for r, s in self._out_seq.items() if r in known}

    def _on_frames(self, frames: list) -> None:
        if len(frames) < 2:
            return  # cannot happen on a ROUTER; nothing to answer to
        rid, parts = frames[0], frames[1:]
        name = self._rid_name.get(rid)
        if name is not None:
            self._peers[name].last_heard = _time.monotonic()
        try:
            self._handle(rid, name, parts)
        finally:  # a hello's bytes count for the name it introduced
            self._count(self._rid_name.get(rid, name), received=sum(len(p) for p in parts))

    def _recv_frames(self) -> list:
        """[routing id (bytes), then a memoryview of each received frame (not copied)]."""
        frames = self._sock.recv_multipart(zmq.NOBLOCK, copy=False)
        if self._roles is not None:
            try:  # the ZAP user id of a CURVE connection: the z85 public key of the client
                self._frame_user = frames[-1].get("User-Id")
            except Exception:
                self._frame_user = None
        return [frames[0].bytes] + [f.buffer for f in frames[1:]]

    def _handle(self, rid: bytes, name: str | None, parts: list) -> None:
        if len(parts) != 1:
            self._refuse(rid, ProtocolError(f"expected 1 frame, got {len(parts)}"), None)
            return
        # the sender is known from the envelope (routing id) before anything is decoded: a
        # connection that has not said hello gets a small cap, checked on the raw size, and a
        # small element budget (decode_hello), so that a stranger's frame costs no decoding time
        limit = self.max_bytes if name is not None else min(self.max_bytes, PRE_HELLO_MAX_BYTES)
        if len(parts[0]) > limit:
            self._refuse(rid, ProtocolError(
                f"message of {len(parts[0])} bytes from a connection that has not said hello "
                f"(limit {limit})" if name is None else
                f"message is {len(parts[0])} bytes (limit {limit})", "too_large"), None)
            return
        if name is not None and (len(parts[0]) > LAZY_DECODE_BYTES or self._raw_pending.get(name)):
            # large (or queued behind a large one, to keep the seq order): decoded by the taker
            self._raw_pending[name] = self._raw_pending.get(name, 0) + 1
            self._inbox[name].append((next(self._arrival), _Raw(rid, parts[0])))
            return
        try:
            msg = decode(parts[0], limit) if name is not None else decode_hello(parts[0])
        except ProtocolError as err:
            self._refuse(rid, err, None)
            return
        if msg.kind == "hello":
            self._on_hello(rid, msg)
            return
        if name is None:
            if msg.kind != "error":
                self._refuse(rid, ProtocolError("send hello first", "not_introduced"), msg)
            else:
                log.warning("hub: error from unidentified connection: %s", msg.body)
            return
        if self._accept(rid, name, msg):
            self._inbox[name].append((next(self._arrival), msg))

    def _accept(self, rid: bytes, name: str, msg: Message) -> bool:
        """Sender and seq checks of a decoded message of peer ``name``; True if it is to be
        delivered (not a heartbeat, not refused)."""
        if msg.sender != name:
            self._refuse(rid, ProtocolError(
                f"sender {msg.sender!r} on the connection of {name!r}", "sender_mismatch"), msg)
            return False
        try:
            self._checker.check(name, msg.seq)
        except ProtocolError as err:
            self._refuse(rid, err, msg)
            return False
        if msg.kind == "heartbeat":
            return False
        if msg.kind == "bye":
            if name in self._peers:
                self._peers[name].departed = True
        elif msg.kind == "error":
            log.warning("hub: %s reported error: %s: %s", name,
                        msg.body.get("code"), msg.body.get("reason"))
        return True

    def _take_raw(self, name: str, item: "_Raw") -> Message | None:
        """Decode a deferred message (without the lock unless the caller holds it), then check
        it in order; the message, or None if it was refused or a heartbeat."""
        try:
            msg, err = decode(item.data, self.max_bytes), None
        except ProtocolError as exc:
            msg, err = None, exc
        with self._lock:
            self._raw_pending[name] = max(0, self._raw_pending.get(name, 0) - 1)
            if err is not None:
                self._refuse(item.rid, err, None)
                return None
            if self._rid_name.get(item.rid) != name:
                return None  # from a connection that has since been replaced
            if msg.kind == "hello":
                self._on_hello(item.rid, msg)
                return None
            return msg if self._accept(item.rid, name, msg) else None

    def _declare_lost(self, name: str, reason: str) -> None:
        peer = self._peers.pop(name, None)
        if peer is not None:
            self._rid_name.pop(peer.rid, None)
        self._lost[name] = reason
        log.warning("hub: peer %s lost: %s", name, reason)

    def _heartbeats(self, now: float) -> None:
        for peer in list(self._peers.values()):
            if not peer.departed and now - peer.last_sent >= self.heartbeat_interval:
                try:
                    if self._send_to(peer.rid, "heartbeat", {}, 0, 0.0) is None:
                        pass  # queue full or gone: liveness will tell
                except Exception as exc:
                    log.debug("hub: heartbeat to %s failed: %s", peer.name, exc)

    def _next_due(self) -> float:
        due = float("inf")
        for peer in self._peers.values():
            if not peer.departed:
                due = min(due, peer.last_sent + self.heartbeat_interval, peer.last_heard + self.timeout + 1e-3)
        return due

    def _liveness(self, now: float) -> None:
        for peer in list(self._peers.values()):
            silent = now - peer.last_heard
            if not peer.departed and silent > self.timeout:
                self._declare_lost(peer.name, f"silent for {silent:.1f} s "
                                              f"(timeout {self.timeout:g} s)")
