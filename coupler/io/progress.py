"""Progress display of long runs: simulated time, steps per second, ETA.

On a terminal one status line is redrawn in place, never longer than the terminal is wide
(the width is read at every redraw, so a resized window is followed; the least important
fields are dropped first, then the line is cut). Anywhere else (a pipe, a log file, a
notebook) a plain line is written every ``every`` seconds. The ETA comes from measured
steps only: the first update, which follows the first step and so any one-time numba
compilation, starts the clock; until a later update has measured some progress the ETA
reads ``--:--``.

(Whether the kernels are in numba's on-disk cache, so that a first run can say that it compiles
them: coupler/runtime/kernels.py.)
"""
from __future__ import annotations

import os
import shutil
import sys
import time


class Progress:
    """One status line on stderr, redrawn in place on a terminal, or a line every ``every`` s otherwise.

    ``width``: columns to fit (default: the terminal's, read at every redraw)."""

    def __init__(self, t_end: float, label: str = "", quiet: bool = False, every: float = 5.0, stream=None,
                 width: int | None = None):
        self.t_end = t_end
        self.label = label
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = 0.5 if self.tty else every
        self.width = width
        self.start = time.perf_counter()
        self.last = -1e9
        self.last_steps = 0
        self.last_time = self.start
        self.ref = None  # (wall, simulated time) of the first update: the ETA's origin
        self.drawn = 0  # characters of the line now on the terminal

    def columns(self) -> int:
        if self.width is not None:
            return max(10, int(self.width))
        try:
            return max(10, os.get_terminal_size(self.stream.fileno()).columns)
        except (AttributeError, ValueError, OSError):
            return max(10, shutil.get_terminal_size((80, 24)).columns)

    def eta(self, t: float, now: float) -> float:
        """Seconds left at the simulated-time rate measured since the first update (nan before)."""
        if self.ref is None:
            return float("nan")
        w0, t0 = self.ref
        if t <= t0 or now <= w0:
            return float("nan")
        return (self.t_end - t) * (now - w0) / (t - t0)

    def fields(self, t: float, steps: int, now: float, extra: str = "") -> list:
        """The parts of the line, most important first."""
        rate = (steps - self.last_steps) / max(now - self.last_time, 1e-9)
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        head = f"{self.label} " if self.label else ""
        return [f"{head}t {t:.4f}/{self.t_end:g} s {100 * frac:5.1f} %", f"ETA {_hms(self.eta(t, now))}",
                f"{rate:.1f} steps/s", f"elapsed {_hms(now - self.start)}", extra.strip()]

    def update(self, t: float, steps: int, extra: str = "", force: bool = False):
        now = time.perf_counter()
        if self.quiet or (not force and now - self.last < self.every):
            return
        parts = [p for p in self.fields(t, steps, now, extra) if p]
        if self.ref is None:
            self.ref = (now, t)
        if self.tty:
            width = self.columns() - 1  # the last column would wrap on some terminals
            line = fit(parts, width)
            self.stream.write("\r" + line + " " * max(0, min(self.drawn, width) - len(line)))
            self.drawn = len(line)
        else:
            self.stream.write("  ".join(parts) + "\n")
        self.stream.flush()
        self.last, self.last_steps, self.last_time = now, steps, now

    def done(self):
        if self.tty and not self.quiet and self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = 0


def fit(parts, width: int) -> str:
    """Join ``parts`` with two spaces, dropping the last ones until the line fits ``width``;
    the first part alone is cut to ``width``."""
    parts = list(parts)
    while len(parts) > 1 and len("  ".join(parts)) > width:
        parts.pop()
    return "  ".join(parts)[:width]


def _hms(s: float) -> str:
    if s != s or s == float("inf") or s < 0:
        return "--:--"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"
