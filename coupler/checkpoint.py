"""Checkpoints of coupled runs: the coupler's and both solvers' state in ``OUT/checkpoints/``.

A checkpoint is written after a window when ``coupling.checkpoint_interval`` seconds of wall
time have passed since the last one (or every ``checkpoint_windows`` windows). It holds the
schedule's state (window, time, last kinematics and loads, residual history, the quasi-Newton
model, the window records) and each participant's state as the participant exported it
(``Participant.export_state``; over the wire ``save {"export": true}``). The fluid's state is
complete (its AMG hierarchy is plain arrays), so a restart repeats the uninterrupted run bit for
bit. Only with ``fluid.ppe_method = "pyamg"``, whose hierarchy does not pickle, is the state
exported without it, and the checkpoint then waits (up to 25 windows) for a window after which the
fluid would rebuild the hierarchy anyway. Files are written to a temporary name and renamed, so
a run killed while writing leaves the previous checkpoint intact; the newest
``checkpoint_keep`` are kept.

``mpsfem run --restart OUT`` reads the newest checkpoint, rebuilds both participants from the
scene stored in it, loads their states, copies the results written up to the checkpoint into a
new ``results.h5`` and continues.
"""
from __future__ import annotations

import os
from pathlib import Path
import pickle
import time

VERSION = 1


class Checkpointer:
    def __init__(self, out, interval: float, every: int, keep: int, scene_toml: str, extra=None):
        self.folder = Path(out) / "checkpoints"
        self.interval = float(interval)
        self.every = int(every)
        self.keep = int(keep)
        self.scene_toml = scene_toml
        self.extra = extra
        self.last = time.perf_counter()
        self.pending_since = None
        self.written = []
        self.seconds = 0.0

    def after_window(self, coupling, exact: bool) -> None:
        due = (self.every > 0 and coupling.window % self.every == 0) or (
            self.interval > 0 and time.perf_counter() - self.last >= self.interval)
        if not due and self.pending_since is None:
            return
        if not exact:
            if self.pending_since is None:
                self.pending_since = coupling.window
            if coupling.window - self.pending_since < 25:
                return
        self.write(coupling)

    def write(self, coupling) -> Path:
        t0 = time.perf_counter()
        self.folder.mkdir(parents=True, exist_ok=True)
        st = coupling.export_state()
        st.update(version=VERSION, scene=self.scene_toml, extra=self.extra() if self.extra else {})
        path = self.folder / f"window_{coupling.window:07d}.pkl"
        tmp = path.with_suffix(".tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(st, fh, protocol=5)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        self.written.append(path)
        for old in sorted(self.folder.glob("window_*.pkl"))[:-self.keep]:
            old.unlink(missing_ok=True)
        self.last = time.perf_counter()
        self.pending_since = None
        self.seconds += self.last - t0
        return path


def latest(out) -> Path | None:
    files = sorted((Path(out) / "checkpoints").glob("window_*.pkl"))
    return files[-1] if files else None


def load(path) -> dict:
    with open(path, "rb") as fh:
        st = pickle.load(fh)
    if st.get("version") != VERSION:
        raise ValueError(f"{path}: checkpoint version {st.get('version')} (this program reads {VERSION})")
    return st
