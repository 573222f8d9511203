"""ZeroMQ transport of the coupler, the machinery shared by the hub and the peer link.

The coupler process owns one :class:`~coupler.wire.hub.Hub` (a ROUTER socket), bound to a
loopback endpoint (``tcp://127.0.0.1:PORT`` or ``ipc://PATH``).  Each solver process owns one
:class:`~coupler.wire.link.PeerLink` (a DEALER) that connects to it and introduces itself by
name with a "hello".  Messages are :mod:`coupler.wire.protocol` messages, one ZeroMQ frame each
(the ROUTER adds the peer's routing id in front).  This module holds what both sides share,
:class:`Endpoint`:

* they wait with timeouts only (``zmq.Poller``; no blocking receive without one),
* send a "heartbeat" whenever they have sent nothing for ``heartbeat_interval``
  seconds (default 1 s) and declare the other side lost when they have heard
  nothing from it for ``timeout`` seconds (default 5 s): the next call that
  involves it raises :class:`~coupler.wire.errors.PeerLost` with its name,
* answer malformed, wrong-version, out-of-sequence or otherwise refused
  messages with an "error" message carrying the reason, log one line (at most
  ``REFUSAL_LOG_BURST`` lines per ``REFUSAL_LOG_PERIOD`` seconds, then one line
  counting the rest, :class:`RateLimit`) and carry on,
* count bytes and messages sent and received (:class:`Counters`),
* close with linger 0, so nothing hangs at exit.

Heartbeats keep flowing while the owning thread is busy elsewhere (solving a
time step, writing output): a daemon thread services the socket whenever no
call of the owning thread is doing so.  The socket is only ever touched with
the object's lock held, so it is never used by two threads at once.  The
background thread needs the GIL to run: a compiled kernel that holds the GIL
for longer than the timeout (e.g. a numba function without ``nogil=True``)
will get its process declared lost.

The hub's admission rules (hello, token, CURVE roles, size caps, deferred decoding) are in
coupler/wire/hub.py, the CURVE keys in coupler/wire/keys.py, the errors in coupler/wire/errors.py.
"""

from __future__ import annotations

import logging
import math
import threading
import time as _time
import weakref
from dataclasses import dataclass
from typing import Callable

import zmq

from coupler.wire.errors import TransportError, TransportTimeout
from coupler.wire.protocol import valid_name

__all__ = ["DEFAULT_HEARTBEAT_INTERVAL", "DEFAULT_TIMEOUT", "HUB_NAME", "TOKEN_ENV", "Counters", "Endpoint",
           "RateLimit"]

log = logging.getLogger(__name__)

DEFAULT_HEARTBEAT_INTERVAL = 1.0
DEFAULT_TIMEOUT = 5.0
HUB_NAME = "coupler"

MAX_DRAIN = 256  # frames handled per poll before heartbeats get a look in

#: Environment variable through which ``mpsfem run`` hands its processes the run's token.
TOKEN_ENV = "MPSFEM_RUN_TOKEN"


class _Atomic(threading.local):
    """Sends that an exception raised by a signal handler must not cut in two (per thread).

    A message that has left but whose sequence number was not yet counted would be sent again
    under the same number (a goodbye after Ctrl-C refused as out of sequence). The signal
    handlers of coupler/runtime/signals.py leave their exception in :attr:`pending` while
    :attr:`depth` > 0; :func:`atomic_send` raises it once the send is complete and counted."""

    depth = 0
    pending: BaseException | None = None


ATOMIC = _Atomic()


class atomic_send:
    """``with atomic_send(): send; count`` -- a signal's exception is raised after the block."""

    def __enter__(self):
        ATOMIC.depth += 1

    def __exit__(self, *exc):
        ATOMIC.depth -= 1
        if ATOMIC.depth == 0 and ATOMIC.pending is not None:
            pending, ATOMIC.pending = ATOMIC.pending, None
            raise pending
        return False


#: Refused-message log lines: at most BURST per PERIOD seconds, then one summary line.
REFUSAL_LOG_BURST = 10
REFUSAL_LOG_PERIOD = 10.0


class RateLimit:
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


def _background_loop(ref, stop: threading.Event, lock: threading.RLock, tick: float) -> None:
    """Body of the background thread: service the socket (heartbeats, liveness, incoming messages)
    whenever the owning thread is not doing so.  It sleeps until the next heartbeat or liveness
    check falls due (``Endpoint._due_at``, at most a heartbeat interval), not in fixed ticks: one
    wake-up a heartbeat interval, so a busy or waiting process is not interrupted ten times a
    second (each wake-up takes the GIL from the owning thread and back)."""
    delay = tick
    while not stop.wait(delay):
        endpoint = ref()
        if endpoint is None or endpoint._closed:
            return
        if not lock.acquire(blocking=False):
            # the owning thread is servicing the socket itself (its wait sends what falls due)
            delay = endpoint._delay(tick)
            endpoint = None
            continue
        try:
            endpoint._service(0.0)
            delay = endpoint._delay(1e-3)
        except Exception:  # keep heartbeating whatever happens
            log.exception("transport background thread error")
            delay = tick
        finally:
            endpoint = None
            lock.release()


class Endpoint:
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
        self._due_at = 0.0  # monotonic time of the next heartbeat or liveness check (see _service)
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
        events = dict(self._poller.poll(max(0, math.ceil(timeout_s * 1000))))
        if self._sock in events:
            for _ in range(MAX_DRAIN):
                try:
                    frames = self._recv_frames()
                except zmq.Again:
                    break
                self._on_frames(frames)
        self._on_other_events(events)
        now = _time.monotonic()
        self._heartbeats(now)
        self._liveness(now)
        self._due_at = self._next_due()

    def _delay(self, least: float) -> float:
        """Seconds until the next heartbeat or liveness check is due: at least ``least``, at most a
        heartbeat interval (so that a hello reaches a hub whose owner is busy within that)."""
        return min(self.heartbeat_interval, max(least, self._due_at - _time.monotonic()))

    def _on_other_events(self, events: dict) -> None:
        pass

    def _recv_frames(self) -> list:
        """The frames of one message, each a memoryview of the received buffer (no copy into bytes;
        the decoder reads the view)."""
        return [f.buffer for f in self._sock.recv_multipart(zmq.NOBLOCK, copy=False)]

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
                # poll until a message comes or the next heartbeat / liveness check is due
                self._service(min(remaining, self._delay(0.0)))

    def _send_frames(self, frames: list, deadline: float | None) -> bool:
        """Send without blocking; retry on a full queue until ``deadline``
        (None: give up at once).  Returns False if the frames were not sent
        because the destination is unknown/unreachable or the queue is full."""
        while True:
            try:
                # copy=False: frames of 64 KiB or more (zmq.COPY_THRESHOLD) are handed to libzmq
                # without a copy (the encoded bytes are immutable), smaller ones are copied
                self._sock.send_multipart(frames, zmq.NOBLOCK, copy=False)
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

    def _next_due(self) -> float:
        """Monotonic time at which the next heartbeat is to be sent or the other side's silence
        reaches the timeout (plus 1 ms, so that the check then finds it over); inf if none."""
        raise NotImplementedError

