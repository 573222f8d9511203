"""Progress display of long runs: simulated time, steps per second, ETA."""
from __future__ import annotations

import sys
import time


class Progress:
    """One status line on stderr, redrawn in place on a terminal, or a line every ``every`` s otherwise."""

    def __init__(self, t_end: float, label: str = "", quiet: bool = False, every: float = 5.0, stream=None):
        self.t_end = t_end
        self.label = label
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = 0.5 if self.tty else every
        self.start = time.perf_counter()
        self.last = -1e9
        self.last_steps = 0
        self.last_time = self.start

    def update(self, t: float, steps: int, extra: str = "", force: bool = False):
        now = time.perf_counter()
        if self.quiet or (not force and now - self.last < self.every):
            return
        rate = (steps - self.last_steps) / max(now - self.last_time, 1e-9)
        elapsed = now - self.start
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        line = (f"{self.label} t = {t:8.4f} / {self.t_end:g} s  {100 * frac:5.1f} %  "
                f"{rate:7.1f} steps/s  elapsed {_hms(elapsed)}  ETA {_hms(eta)}  {extra}")
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.last, self.last_steps, self.last_time = now, steps, now

    def done(self):
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    if s != s or s == float("inf"):
        return "--:--"
    s = int(s)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"
