"""Checkpoints of coupled runs: the coupler's and both solvers' state in ``OUT/checkpoints/``.

A checkpoint is written after a window when ``coupling.checkpoint_interval`` seconds of wall
time have passed since the last one (or every ``checkpoint_windows`` windows). It holds the
schedule's state (window, time, last kinematics and loads, residual history, the quasi-Newton
model, the window records) and each participant's state as the participant exported it
(``Participant.export_state``; over the wire ``save {"export": true}``). The fluid's state is
complete (its AMG hierarchy is plain arrays), so a restart repeats the uninterrupted run bit for
bit. Only with ``fluid.ppe_method = "pyamg"``, whose hierarchy is not plain data, is the state
exported without it, and the checkpoint then waits (up to 25 windows) for a window after which the
fluid would rebuild the hierarchy anyway. Files are written to a temporary name and renamed, so
a run killed while writing leaves the previous checkpoint intact; the newest
``checkpoint_keep`` are kept.

The file (``window_NNNNNNN.ckpt``) is data only: msgpack of plain values and typed arrays in the
format of adapters/statecodec.py, never a pickle; the schedule's objects (the accelerator, the
window records) are rebuilt from an allow-list of classes and each participant validates its own
state against a freshly built one. A pickle or any other file is refused with a one-line reason
(:class:`CheckpointError`), so a forged checkpoint cannot run code.

``mpsfem run --restart OUT`` reads the newest checkpoint, rebuilds both participants from the
scene stored in it, loads their states, copies the results written up to the checkpoint into a
new ``results.h5`` and continues.
"""
from __future__ import annotations

import os
from pathlib import Path
import time

from adapters.statecodec import StateError, dumps, loads

VERSION = 2
SUFFIX = ".ckpt"
KEYS = ("window", "time", "kin", "last_loads", "residuals", "acc", "records", "fluid", "structure",
        "version", "scene", "extra")


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (not this format, or not a checkpoint)."""


#: the module a checkpointed class lived in before it moved -> where it is now: checkpoints name
#: classes by module path (adapters/statecodec.py), so files written by an earlier layout load too
#: (coupler/schedule.py until the layered layout; coupler/schemes/schedule.py until its split)
ALIASES = {
    "coupler.schedule": {"Aitken": "accelerators", "Constant": "accelerators", "IQNILS": "accelerators",
                         "WindowRecord": "records"},
    "coupler.schemes.schedule": {"Aitken": "accelerators", "Constant": "accelerators", "IQNILS": "accelerators",
                                 "WindowRecord": "records"},
}


def _classes() -> dict:
    """{"module.Class": class} of the classes a checkpoint may hold, under their current names
    and under the old names of :data:`ALIASES`."""
    from coupler.schemes import accelerators, records

    now = {"accelerators": accelerators, "records": records}
    table = {f"{c.__module__}.{c.__qualname__}": c
             for c in (accelerators.Aitken, accelerators.Constant, accelerators.IQNILS, records.WindowRecord)}
    for old, names in ALIASES.items():
        for name, module in names.items():
            table[f"{old}.{name}"] = getattr(now[module], name)
    return table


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
        path = self.folder / f"window_{coupling.window:07d}{SUFFIX}"
        tmp = path.with_suffix(".tmp")
        data = dumps(st, _classes())
        try:  # atomic or not at all: a partial file never takes a checkpoint's name
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        self.written.append(path)
        for old in sorted(self.folder.glob(f"window_*{SUFFIX}"))[:-self.keep]:
            old.unlink(missing_ok=True)
        self.last = time.perf_counter()
        self.pending_since = None
        self.seconds += self.last - t0
        return path


def latest(out) -> Path | None:
    files = sorted((Path(out) / "checkpoints").glob(f"window_*{SUFFIX}"))
    return files[-1] if files else None


def load(path) -> dict:
    """The checkpoint in ``path``, validated; raises CheckpointError naming the file and the reason."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read the checkpoint ({exc.strerror or exc})") from None
    try:
        st = loads(data, _classes(), what=str(path))
    except StateError as exc:
        raise CheckpointError(str(exc)) from None
    if not isinstance(st, dict) or st.get("version") != VERSION:
        got = st.get("version") if isinstance(st, dict) else type(st).__name__
        raise CheckpointError(f"{path}: checkpoint version {got!r:.20} (this program reads {VERSION})")
    if set(st) != set(KEYS):
        raise CheckpointError(f"{path}: not a checkpoint of a coupled run (keys {sorted(st)[:12]})")
    if not isinstance(st["scene"], str) or not isinstance(st["window"], int) or not isinstance(st["time"], float):
        raise CheckpointError(f"{path}: scene, window or time of the wrong type")
    from coupler.schemes.records import WindowRecord

    if not isinstance(st["records"], list) or not all(isinstance(r, WindowRecord) for r in st["records"]):
        raise CheckpointError(f"{path}: records are not window records")
    return st
