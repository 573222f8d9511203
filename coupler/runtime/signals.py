"""SIGINT, SIGTERM and SIGHUP as a clean stop of a run (docs/reliability.md).

A batch scheduler's kill (SIGTERM), a closed terminal (SIGHUP) and Ctrl-C (SIGINT) all end a
run the same way: status "interrupted" with the signal's name in the message, the buffered
results flushed, the peers told. :func:`handled` installs the handlers for the duration of a
run. With ``raise_now=True`` the first signal raises :class:`Interrupted` (a
``KeyboardInterrupt``) where the main thread is; with ``raise_now=False`` it only sets
:attr:`Catcher.received`, which a step loop checks between steps (an exception raised inside
compiled kernels can surface as an unrelated ``SystemError``). Later signals never raise: the
stop that is under way (writing the status, telling the peers) is not cut short.
"""
from __future__ import annotations

from contextlib import contextmanager
import signal
import threading

SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal."""

    def __init__(self, signame: str):
        self.signame = signame
        super().__init__(f"stopped by {signame}")


class Catcher:
    def __init__(self, raise_now: bool):
        self.raise_now = raise_now
        self.received: str | None = None

    def __call__(self, signum, frame):
        first = self.received is None
        if first:
            self.received = signal.Signals(signum).name
        if first and self.raise_now:
            raise Interrupted(self.received)

    def check(self):
        """Raise :class:`Interrupted` if a signal came (for loops with ``raise_now=False``)."""
        if self.received is not None:
            raise Interrupted(self.received)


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
    try:
        yield c
    finally:
        for s, h in old.items():
            try:
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            except (TypeError, ValueError):
                pass
