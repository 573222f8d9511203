"""SIGINT, SIGTERM and SIGHUP as a clean stop of a run (docs/reliability.md).

A batch scheduler's kill (SIGTERM), a closed terminal (SIGHUP) and Ctrl-C (SIGINT) all end a
run the same way: status "interrupted" with the signal's name in the message, the buffered
results flushed, the peers told. :func:`handled` installs the handlers for the duration of a
run. With ``raise_now=True`` the first signal raises :class:`Interrupted` (a
``KeyboardInterrupt``) where the main thread is; with ``raise_now=False`` it only sets
:attr:`Catcher.received`, which a step loop checks between steps (an exception raised inside
compiled kernels can surface as an unrelated ``SystemError``). Once the handling code sets
``raise_now = False``, later signals never raise: the stop that is under way (writing the status,
telling the peers) is not cut short.
"""
from __future__ import annotations

from contextlib import contextmanager
import signal
import sys
import threading

SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal."""

    def __init__(self, signame: str):
        self.signame = signame
        super().__init__(f"stopped by {signame}")


class Catcher:
    """The handler of :func:`handled`: records the first signal's name, and raises while
    :attr:`raise_now` is set.

    Every signal raises, not only the first: Python drops an exception raised inside a weakref
    callback or a ``__del__`` ("Exception ignored in ..."), so a first Ctrl-C that landed there
    would otherwise disable all the later ones (seen once in 12 coupled runs: the coupler went on
    for 150 windows). The code that handles :class:`Interrupted` sets ``raise_now = False`` before
    it stops, so that its own stop (the status, the peers' goodbye) is not cut short; loops also
    call :meth:`check` between steps or windows, which catches a first signal that was dropped.
    A signal that arrives inside one of the wire's atomic sends (coupler/wire/endpoint.py,
    :data:`~coupler.wire.endpoint.ATOMIC`; looked up only where the wire is loaded, so fluid-only runs
never import ZeroMQ) is raised when the send has completed and counted, so a
    message is never sent without its sequence number being used up.
    """

    def __init__(self, raise_now: bool):
        self.raise_now = raise_now
        self.received: str | None = None

    def __call__(self, signum, frame):
        name = signal.Signals(signum).name
        if self.received is None:
            self.received = name
        if self.raise_now:
            wire = sys.modules.get("coupler.wire.endpoint")  # not loaded: no send can be under way
            if wire is not None and wire.ATOMIC.depth > 0:  # mid-send: raised as the send completes
                wire.ATOMIC.pending = Interrupted(name)
                return
            raise Interrupted(name)

    def check(self):
        """Raise :class:`Interrupted` if a signal came (for loops with ``raise_now=False``)."""
        if self.received is not None:
            raise Interrupted(self.received)


_ACTIVE: list[Catcher] = []


def stopping() -> None:
    """The stop has begun: later signals no longer raise in this process (see :class:`Catcher`)."""
    for c in _ACTIVE:
        c.raise_now = False


@contextmanager
def handled(raise_now: bool = True):
    """Install the handlers (main thread only; elsewhere a no-op catcher) and restore them after."""
    c = Catcher(raise_now)
    if threading.current_thread() is not threading.main_thread():
        yield c
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, c)
    _ACTIVE.append(c)
    try:
        yield c
    finally:
        _ACTIVE.remove(c)
        for s, h in old.items():
            try:
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            except (TypeError, ValueError):
                pass
