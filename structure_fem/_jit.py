"""Optional numba acceleration: ``njit`` falls back to plain Python without numba."""
from __future__ import annotations

try:  # pragma: no cover - exercised implicitly
    from numba import njit as _numba_njit

    def njit(*args, **kwargs):
        kwargs.setdefault("cache", True)
        kwargs.setdefault("fastmath", False)
        kwargs.setdefault("nogil", True)  # other threads (the wire's heartbeats) run while a kernel does
        return _numba_njit(*args, **kwargs)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]

        def deco(f):
            return f
        return deco
