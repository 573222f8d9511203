"""ZeroMQ transport for the coupler: a ROUTER ``Hub`` and DEALER ``PeerLink``\\s.

The coupler process owns one :class:`Hub`, bound to a loopback endpoint
(``tcp://127.0.0.1:PORT`` or ``ipc://PATH``).  Each solver process owns one
:class:`PeerLink` that connects to it and introduces itself by name with a
"hello".  Messages are :mod:`coupler.wire.protocol` messages, one ZeroMQ frame
each (the ROUTER adds the peer's routing id in front).

Both sides

* wait with timeouts only (``zmq.Poller``; no blocking receive without one),
* send a "heartbeat" whenever they have sent nothing for ``heartbeat_interval``
  seconds (default 1 s) and declare the other side lost when they have heard
  nothing from it for ``timeout`` seconds (default 5 s): the next call that
  involves it raises :class:`PeerLost` with its name,
* answer malformed, wrong-version, out-of-sequence or otherwise refused
  messages with an "error" message carrying the reason, log one line (at most
  ``REFUSAL_LOG_BURST`` lines per ``REFUSAL_LOG_PERIOD`` seconds, then one line
  counting the rest) and carry on,
* count bytes and messages sent and received (:class:`Counters`),
* close with linger 0, so nothing hangs at exit.

Heartbeats keep flowing while the owning thread is busy elsewhere (solving a
time step, writing output): a daemon thread services the socket whenever no
call of the owning thread is doing so.  The socket is only ever touched with
the object's lock held, so it is never used by two threads at once.  The
background thread needs the GIL to run: a compiled kernel that holds the GIL
for longer than the timeout (e.g. a numba function without ``nogil=True``)
will get its process declared lost.

The hub identifies the sender of a frame by its routing id (the envelope)
before it decodes the body: a connection that has not said hello may send at
most ``PRE_HELLO_MAX_BYTES`` (64 KiB), so a stranger's message is refused
without the cost of decoding it; maps and lists are length-capped by msgpack
itself (``protocol.MAX_MAP_LEN``).  An introduced peer's message larger than
``LAZY_DECODE_BYTES`` is queued undecoded and decoded by the thread that takes
it (:meth:`Hub.recv`), outside the lock and in pieces that yield the GIL
(``protocol.STREAM_BYTES``), so the heartbeat thread is never held up by a
decode.  A hello is accepted only with the run's
token when the hub has one (``token=``; ``mpsfem run`` hands a fresh one to its
processes in ``MPSFEM_RUN_TOKEN``) and, with CURVE, only from a key authorised
for that peer name.  Every reply must name its request (same window, body key
``ref_seq`` = the request's seq); :meth:`Hub.request` and :meth:`Hub.recv_reply`
raise :class:`ReplyMismatch` on anything else.

Optional CurveZMQ encryption and authentication: :func:`generate_keypair`,
:func:`load_keypair`, :func:`load_authorized_keys`, :class:`CurveServer` for
the hub (only authorised client public keys are admitted, checked by a ZAP
handler) and :class:`CurveClient` for peers.
"""

from __future__ import annotations

import collections
import datetime
import hmac
import itertools
import logging
import os
import pathlib
import threading
import weakref
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import zmq
import zmq.auth.thread
from zmq.utils import z85
from zmq.utils.monitor import recv_monitor_message

from coupler.wire.protocol import (
    DEFAULT_MAX_BYTES,
    Message,
    ProtocolError,
    SequenceChecker,
    decode,
    encode,
    error_body,
    valid_name,
)

__all__ = [
    "DEFAULT_HEARTBEAT_INTERVAL",
    "DEFAULT_TIMEOUT",
    "HUB_NAME",
    "REPLY_KIND",
    "TransportError",
    "TransportTimeout",
    "PeerLost",
    "RemoteError",
    "HandshakeError",
    "ReplyMismatch",
    "TOKEN_ENV",
    "PRE_HELLO_MAX_BYTES",
    "Counters",
    "Hub",
    "PeerLink",
    "CurveServer",
    "CurveClient",
    "generate_keypair",
    "load_keypair",
    "load_authorized_keys",
]

log = logging.getLogger(__name__)

DEFAULT_HEARTBEAT_INTERVAL = 1.0
DEFAULT_TIMEOUT = 5.0
HUB_NAME = "coupler"

#: The kind a peer answers each request kind with (besides "error").
REPLY_KIND = {
    "hello": "hello",
    "config": "config",
    "advance": "result",
    "save": "save",
    "restore": "restore",
    "finalize": "bye",
}

_MAX_DRAIN = 256  # frames handled per poll before heartbeats get a look in

#: Largest message accepted from a connection that has not said hello (a hello is ~100 bytes).
PRE_HELLO_MAX_BYTES = 64 * 1024

#: An introduced peer's messages larger than this are decoded by the thread that takes them
#: (Hub.recv), outside the hub's lock, so heartbeats never wait for a decode.
LAZY_DECODE_BYTES = 64 * 1024

#: Environment variable through which ``mpsfem run`` hands its processes the run's token.
TOKEN_ENV = "MPSFEM_RUN_TOKEN"

#: Refused-message log lines: at most BURST per PERIOD seconds, then one summary line.
REFUSAL_LOG_BURST = 10
REFUSAL_LOG_PERIOD = 10.0


# ----------------------------------------------------------------------------
# exceptions and counters
# ----------------------------------------------------------------------------


class TransportError(Exception):
    """Base class of transport errors."""


class TransportTimeout(TransportError, TimeoutError):
    """Nothing (or not everything) expected arrived in time."""


class PeerLost(TransportError):
    """The process ``name`` stopped answering or went away."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"peer {name!r} lost: {reason}")
        self.name = name
        self.reason = reason


class RemoteError(TransportError):
    """The other side answered with an "error" message."""

    def __init__(self, name: str, code: str, reason: str, message: Message | None = None):
        super().__init__(f"{name!r} replied error {code}: {reason}")
        self.name = name
        self.code = code
        self.reason = reason
        self.message = message


class HandshakeError(TransportError):
    """The ZeroMQ handshake failed (e.g. CURVE key not authorised)."""


class ReplyMismatch(TransportError, ProtocolError):
    """A reply that does not answer the request it should (wrong kind, window or ``ref_seq``):
    a protocol error that stops the run."""

    def __init__(self, name: str, reason: str, code: str = "reply_mismatch"):
        ProtocolError.__init__(self, reason, code)
        self.args = (f"protocol error: {name!r}: {reason}",)
        self.name = name

    def __str__(self) -> str:
        return self.args[0]


class _RateLimit:
    """At most ``burst`` log lines per ``period`` seconds; the rest are counted and summarised."""

    def __init__(self, burst: int = REFUSAL_LOG_BURST, period: float = REFUSAL_LOG_PERIOD):
        self.burst, self.period = burst, period
        self.start = -float("inf")
        self.count = 0
        self.suppressed = 0

    def warning(self, fmt: str, *args) -> None:
        now = _time.monotonic()
        if now - self.start >= self.period:
            if self.suppressed:
                log.warning("%d more refused message(s) in %.0f s were not logged", self.suppressed,
                            now - self.start)
            self.start, self.count, self.suppressed = now, 0, 0
        self.count += 1
        if self.count <= self.burst:
            log.warning(fmt, *args)
        else:
            self.suppressed += 1


@dataclass
class Counters:
    """Payload bytes and messages sent/received (ZeroMQ framing not included)."""

    bytes_sent: int = 0
    bytes_received: int = 0
    messages_sent: int = 0
    messages_received: int = 0

    def copy(self) -> "Counters":
        return Counters(self.bytes_sent, self.bytes_received,
                        self.messages_sent, self.messages_received)

    def __add__(self, other: "Counters") -> "Counters":
        return Counters(
            self.bytes_sent + other.bytes_sent,
            self.bytes_received + other.bytes_received,
            self.messages_sent + other.messages_sent,
            self.messages_received + other.messages_received,
        )


# ----------------------------------------------------------------------------
# CURVE keys
# ----------------------------------------------------------------------------


def _check_z85_key(key: bytes | str, what: str) -> bytes:
    if isinstance(key, str):
        key = key.encode("ascii", "replace")
    if not isinstance(key, bytes) or len(key) != 40:
        raise ValueError(f"{what}: a CURVE key is 40 Z85 characters")
    try:
        raw = z85.decode(key)
    except Exception:
        raise ValueError(f"{what}: not valid Z85") from None
    if len(raw) != 32:
        raise ValueError(f"{what}: not a 32-byte key")
    return key


def _key_file_text(public: bytes, secret: bytes | None) -> str:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    kind = "Secret" if secret is not None else "Public"
    lines = [
        f"#   ZeroMQ CURVE {kind} Certificate (mpsfem coupler)",
        f"#   Generated {stamp}",
    ]
    if secret is not None:
        lines.append("#   Keep this file private: it contains the secret key.")
    else:
        lines.append("#   Give this file to the hub operator to authorise this key.")
    lines += ["", "metadata", "curve", f'    public-key = "{public.decode("ascii")}"']
    if secret is not None:
        lines.append(f'    secret-key = "{secret.decode("ascii")}"')
    return "\n".join(lines) + "\n"


def generate_keypair(directory: str | os.PathLike, name: str) -> tuple[pathlib.Path, pathlib.Path]:
    """Create a CURVE key pair; write ``NAME.key`` (public) and
    ``NAME.key_secret`` (public and secret, mode 0600) in ``directory``.

    Returns ``(public_file, secret_file)``.  Existing files are overwritten.
    """
    if not valid_name(name):
        raise ValueError(f"invalid key name {name!r}")
    d = pathlib.Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    public, secret = zmq.curve_keypair()
    pub_path = d / f"{name}.key"
    sec_path = d / f"{name}.key_secret"
    pub_path.write_text(_key_file_text(public, None), encoding="ascii")
    fd = os.open(sec_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(_key_file_text(public, secret))
    os.chmod(sec_path, 0o600)
    return pub_path, sec_path


def load_keypair(path: str | os.PathLike) -> tuple[bytes, bytes | None]:
    """Read a key file; return ``(public_key, secret_key or None)`` as Z85 bytes."""
    path = pathlib.Path(path)
    public = secret = None
    for lineno, line in enumerate(path.read_text(encoding="ascii").splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#") or "=" not in text:
            continue
        key, _, value = text.partition("=")
        key, value = key.strip(), value.strip()
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "\"'":
            value = value[1:-1]
        if key == "public-key":
            public = _check_z85_key(value, f"{path}:{lineno}")
        elif key == "secret-key":
            secret = _check_z85_key(value, f"{path}:{lineno}")
    if public is None:
        raise ValueError(f"{path}: no public-key line")
    if secret is not None and zmq.curve_public(secret) != public:
        raise ValueError(f"{path}: public-key does not match secret-key")
    return public, secret


def load_authorized_keys(directory: str | os.PathLike) -> frozenset[bytes]:
    """The public keys of all ``*.key`` files in ``directory`` (ValueError if it is not a
    folder or holds none: a hub that admits nobody is a misconfiguration, not a policy)."""
    return frozenset(load_authorized_roles(directory)[0])


def load_authorized_roles(directory: str | os.PathLike) -> tuple[frozenset, dict]:
    """(all keys, {peer name: keys}) of the ``*.key`` files in ``directory``: ``NAME.key`` or
    ``NAME.anything.key`` authorises its key for the peer ``NAME`` only."""
    d = pathlib.Path(directory)
    if not d.is_dir():
        raise ValueError(f"{d}: no such folder of authorised keys")
    files = sorted(d.glob("*.key"))
    if not files:
        raise ValueError(f"{d}: no *.key files (the hub would admit nobody)")
    roles: dict[str, set] = {}
    for p in files:
        roles.setdefault(p.name.split(".")[0], set()).add(load_keypair(p)[0])
    keys = frozenset(k for ks in roles.values() for k in ks)
    return keys, {n: frozenset(ks) for n, ks in roles.items()}


@dataclass(frozen=True)
class CurveServer:
    """CURVE settings of a hub: its key pair and the authorised client keys (Z85).

    ``roles`` (peer name -> keys), when given, binds each key to the peer names it may say
    hello as; a key authorised for "fluid" cannot join as "structure"."""

    public_key: bytes
    secret_key: bytes
    authorized: frozenset = field(default_factory=frozenset)
    roles: dict | None = None

    @classmethod
    def from_files(cls, secret_file, authorized_dir) -> "CurveServer":
        public, secret = load_keypair(secret_file)
        if secret is None:
            raise ValueError(f"{secret_file}: no secret-key line (a public .key file, not a .key_secret?)")
        keys, roles = load_authorized_roles(authorized_dir)
        return cls(public, secret, keys, roles)


@dataclass(frozen=True)
class CurveClient:
    """CURVE settings of a peer: its key pair and the hub's public key (Z85)."""

    public_key: bytes
    secret_key: bytes
    server_key: bytes

    @classmethod
    def from_files(cls, secret_file, server_public_file) -> "CurveClient":
        public, secret = load_keypair(secret_file)
        if secret is None:
            raise ValueError(f"{secret_file}: no secret-key line (a public .key file, not a .key_secret?)")
        return cls(public, secret, load_keypair(server_public_file)[0])


class _KeyList:
    """Credentials provider for zmq.auth: admits only the listed public keys."""

    def __init__(self, keys: Iterable[bytes]):
        self.keys = frozenset(keys)

    def callback(self, domain: str, key: bytes) -> bool:
        ok = key in self.keys
        if not ok:
            log.warning("CURVE: refused client key %s", key.decode("ascii", "replace"))
        return ok


# ----------------------------------------------------------------------------
# common machinery
# ----------------------------------------------------------------------------


def _background_loop(ref, stop: threading.Event, lock: threading.RLock, tick: float) -> None:
    """Body of the background thread: service the socket (heartbeats,
    liveness, incoming messages) whenever the owning thread is not doing so."""
    while not stop.wait(tick):
        if not lock.acquire(blocking=False):
            continue  # the owning thread is servicing the socket itself
        try:
            endpoint = ref()
            if endpoint is None or endpoint._closed:
                return
            endpoint._service(0.0)
        except Exception:  # keep heartbeating whatever happens
            log.exception("transport background thread error")
        finally:
            endpoint = None
            lock.release()


class _Endpoint:
    """Socket, lock, background heartbeat thread and the timed wait loop."""

    def __init__(self, name: str, heartbeat_interval: float, timeout: float, max_bytes: int):
        if not valid_name(name):
            raise ValueError(f"invalid name {name!r}")
        if not heartbeat_interval > 0:
            raise ValueError("heartbeat_interval must be > 0")
        if not timeout > heartbeat_interval:
            raise ValueError("timeout must be longer than heartbeat_interval")
        self.name = name
        self.heartbeat_interval = float(heartbeat_interval)
        self.timeout = float(timeout)
        self.max_bytes = int(max_bytes)
        self._tick = min(self.heartbeat_interval / 4.0, 0.1)
        self._ctx = zmq.Context()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._poller = zmq.Poller()
        self._sock: zmq.Socket | None = None

    # -- lifecycle ---------------------------------------------------------

    def _new_socket(self, kind: int) -> zmq.Socket:
        s = self._ctx.socket(kind)
        s.setsockopt(zmq.LINGER, 0)
        # Hard cap enforced by libzmq (it drops the connection); messages
        # between max_bytes and this are refused with an error reply.
        s.setsockopt(zmq.MAXMSGSIZE, min(2 * self.max_bytes, 2**62))
        return s

    def _start(self) -> None:
        # The thread holds only a weak reference, so an endpoint that is
        # dropped without close() can still be garbage-collected (and closed).
        self._thread = threading.Thread(
            target=_background_loop,
            args=(weakref.ref(self), self._stop, self._lock, self._tick),
            name=f"{self.name}-transport",
            daemon=True,
        )
        self._thread.start()

    def close(self) -> None:
        """Close the socket (linger 0) and stop the background thread."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        with self._lock:
            self._closed = True
            self._teardown()
            self._ctx.destroy(linger=0)

    def _teardown(self) -> None:
        """Subclass hook run before the context is destroyed."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # best effort; close() is the proper way
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass

    # -- servicing -----------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError(f"{self.name}: transport is closed")

    def _service(self, timeout_s: float) -> None:
        """Poll once (up to ``timeout_s``), handle what arrived, then send due
        heartbeats and check liveness.  Called with the lock held."""
        events = dict(self._poller.poll(max(0, int(timeout_s * 1000))))
        if self._sock in events:
            for _ in range(_MAX_DRAIN):
                try:
                    frames = self._recv_frames()
                except zmq.Again:
                    break
                self._on_frames(frames)
        self._on_other_events(events)
        now = _time.monotonic()
        self._heartbeats(now)
        self._liveness(now)

    def _on_other_events(self, events: dict) -> None:
        pass

    def _recv_frames(self) -> list:
        return self._sock.recv_multipart(zmq.NOBLOCK)

    def _wait(self, ready: Callable[[], object], timeout: float, what: Callable[[], str]):
        """Service the socket until ``ready()`` returns something other than
        None (and return it), or raise TransportTimeout after ``timeout`` s."""
        deadline = _time.monotonic() + timeout
        while True:
            with self._lock:
                self._check_open()
                result = ready()
                if result is not None:
                    return result
                remaining = deadline - _time.monotonic()
                if remaining <= 0:
                    raise TransportTimeout(f"{self.name}: timed out after {timeout:g} s "
                                           f"waiting for {what()}")
                self._service(min(remaining, self._tick))

    def _send_frames(self, frames: list, deadline: float | None) -> bool:
        """Send without blocking; retry on a full queue until ``deadline``
        (None: give up at once).  Returns False if the frames were not sent
        because the destination is unknown/unreachable or the queue is full."""
        while True:
            try:
                self._sock.send_multipart(frames, zmq.NOBLOCK)
                return True
            except zmq.Again:
                pass
            except zmq.ZMQError as exc:
                if exc.errno != zmq.EHOSTUNREACH:
                    raise
                # no connection to that routing id right now (it may be
                # reconnecting): retry like a full queue
            if deadline is None or _time.monotonic() >= deadline:
                return False
            self._service(0.01)

    # subclass hooks
    def _on_frames(self, frames: list) -> None:
        raise NotImplementedError

    def _heartbeats(self, now: float) -> None:
        raise NotImplementedError

    def _liveness(self, now: float) -> None:
        raise NotImplementedError


# ----------------------------------------------------------------------------
# hub
# ----------------------------------------------------------------------------


class _Raw:
    """An introduced peer's message kept undecoded until it is taken (see LAZY_DECODE_BYTES)."""

    __slots__ = ("rid", "data")

    def __init__(self, rid: bytes, data: bytes):
        self.rid, self.data = rid, data


@dataclass
class _Peer:
    name: str
    rid: bytes
    last_heard: float
    last_sent: float
    info: dict
    departed: bool = False


class Hub(_Endpoint):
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
        self._token = token.encode() if token else None
        self._roles = dict(curve.roles) if curve is not None and curve.roles is not None else None
        self._frame_user: str | None = None
        self._refusals = _RateLimit()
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
                self._auth.configure_curve_callback("*", _KeyList(curve.authorized))
                self._sock.curve_server = True
                self._sock.curve_publickey = _check_z85_key(curve.public_key, "server public key")
                self._sock.curve_secretkey = _check_z85_key(curve.secret_key, "server secret key")
            self._sock.bind(endpoint)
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

    def broadcast(self, kind: str, body: dict | None = None, names: Iterable[str] | None = None,
                  *, window: int = 0, time: float = 0.0) -> None:
        """Send the same message to several peers (default: all expected)."""
        for n in sorted(self.peer_names if names is None else names):
            self.send(n, kind, body, window=window, time=time)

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
        return _check_reply(name, self.recv(name, timeout), expect, window, seq)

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
                    got[n] = _check_reply(n, item, expect)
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
        if self._roles is None:
            return self._sock.recv_multipart(zmq.NOBLOCK)
        frames = self._sock.recv_multipart(zmq.NOBLOCK, copy=False)
        try:  # the ZAP user id of a CURVE connection: the z85 public key of the client
            self._frame_user = frames[-1].get("User-Id")
        except Exception:
            self._frame_user = None
        return [f.bytes for f in frames]

    def _handle(self, rid: bytes, name: str | None, parts: list) -> None:
        if len(parts) != 1:
            self._refuse(rid, ProtocolError(f"expected 1 frame, got {len(parts)}"), None)
            return
        # the sender is known from the envelope (routing id) before anything is decoded: a
        # connection that has not said hello gets a small cap, checked on the raw size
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
            msg = decode(parts[0], limit)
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

    def _on_hello(self, rid: bytes, msg: Message) -> None:
        name = msg.sender
        if name not in self.peer_names:
            self._refuse(rid, ProtocolError(
                f"peer name {name!r} is not expected (expected: {', '.join(sorted(self.peer_names))})",
                "unknown_peer"), msg)
            return
        if self._token is not None:
            given = msg.body.get("token")
            if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self._token):
                self._refuse(rid, ProtocolError(
                    f"hello as {name!r} without this run's token", "bad_token"), msg)
                return
        if self._roles is not None:
            user = self._frame_user.encode("ascii", "replace") if self._frame_user else None
            if user is None or user not in self._roles.get(name, ()):
                self._refuse(rid, ProtocolError(
                    f"this CURVE key is not authorised to join as {name!r}", "key_not_for_role"), msg)
                return
        other = self._rid_name.get(rid)
        if other is not None and other != name:
            self._refuse(rid, ProtocolError(
                f"this connection already said hello as {other!r}", "duplicate_peer"), msg)
            return
        current = self._peers.get(name)
        if current is not None and current.rid != rid and not current.departed:
            self._refuse(rid, ProtocolError(
                f"a peer named {name!r} is already connected", "duplicate_peer"), msg)
            return
        if current is not None and current.rid != rid:
            self._rid_name.pop(current.rid, None)
        self._raw_pending[name] = 0
        now = _time.monotonic()
        self._checker.forget(name)
        self._checker.check(name, msg.seq)
        info = {k: v for k, v in msg.body.items() if k != "token"}
        self._peers[name] = _Peer(name, rid, now, now, info)
        self._rid_name[rid] = name
        self._lost.pop(name, None)
        self.peer_info[name] = dict(info)
        log.info("hub: peer %s said hello", name)
        self._send_to(rid, "hello", {
            "accepted": True,
            "heartbeat_interval": self.heartbeat_interval,
            "peer_timeout": self.timeout,
            "max_bytes": self.max_bytes,
            "ref_seq": msg.seq,
        }, msg.window, msg.time)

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

    def _liveness(self, now: float) -> None:
        for peer in list(self._peers.values()):
            silent = now - peer.last_heard
            if not peer.departed and silent > self.timeout:
                self._declare_lost(peer.name, f"silent for {silent:.1f} s "
                                              f"(timeout {self.timeout:g} s)")


def _check_reply(name: str, reply: Message, expect: str | None, window: int | None = None,
                 seq: int | None = None) -> Message:
    """``reply`` if it answers the request (kind ``expect``, ``window``, ``seq``): an error reply
    raises RemoteError, anything else that does not match raises ReplyMismatch."""
    if reply.kind == "error":
        b = reply.body
        raise RemoteError(name, str(b.get("code", "?")), str(b.get("reason", "")), reply)
    if expect is not None and reply.kind != expect:
        raise ReplyMismatch(name, f"expected {expect!r}, got {reply.kind!r} (window {reply.window})",
                            "unexpected_kind")
    if window is not None and reply.window != window:
        raise ReplyMismatch(name, f"{reply.kind} of window {reply.window} in answer to the request "
                                  f"of window {window}")
    if seq is not None and reply.body.get("ref_seq") != seq:
        raise ReplyMismatch(name, f"{reply.kind} (window {reply.window}) names request seq "
                                  f"{reply.body.get('ref_seq')!r:.20}, expected {seq}")
    return reply


# ----------------------------------------------------------------------------
# peer
# ----------------------------------------------------------------------------


_HANDSHAKE_EVENTS = (zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                     | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)


class PeerLink(_Endpoint):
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
        self._refusals = _RateLimit()
        self.welcome: dict = {}
        try:
            self._sock = self._new_socket(zmq.DEALER)
            # A fixed routing id keeps the hub's registration valid across
            # reconnects of this link; the random part keeps links distinct.
            self._sock.setsockopt(zmq.ROUTING_ID, f"{name}-{os.urandom(6).hex()}".encode())
            if curve is not None:
                self._sock.curve_publickey = _check_z85_key(curve.public_key, "client public key")
                self._sock.curve_secretkey = _check_z85_key(curve.secret_key, "client secret key")
                self._sock.curve_serverkey = _check_z85_key(curve.server_key, "server public key")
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
        _check_reply(self.hub_name, reply, "hello")
        with self._lock:
            self._registered = True
            self._last_heard = _time.monotonic()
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
        return _check_reply(self.hub_name, self.recv(timeout), expect)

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

    def _liveness(self, now: float) -> None:
        if self._registered and self._lost is None:
            silent = now - self._last_heard
            if silent > self.timeout:
                self._lost = f"silent for {silent:.1f} s (timeout {self.timeout:g} s)"
                log.warning("%s: hub %s lost: %s", self.name, self.hub_name, self._lost)
