"""Checkpoints of coupled and fluid-only runs: the state of a run in ``OUT/checkpoints/``.

**When.** A coupled run writes one after a window when ``coupling.checkpoint_interval`` seconds of
wall time have passed since the last one, or every ``coupling.checkpoint_windows`` windows; a
fluid-only run likewise after a step, by ``output.checkpoint_interval`` or every
``output.checkpoint_steps`` steps. With the wall-time interval alone the first checkpoint comes
after the first window (step), so that a run stopped before its first interval can restart too.
The newest ``checkpoint_keep`` (coupled; 2 for fluid-only runs) are kept.

**What.** A coupled checkpoint (``window_NNNNNNN.ckpt``) holds the schedule's state (window, time,
last kinematics and loads, residual history, the quasi-Newton model, the window records) and
each participant's state as the participant exported it (``Participant.export_state``; over the
wire ``save {"export": true}``); a fluid-only one (``step_NNNNNNN.ckpt``) the MPS solver, the
next frame time and numpy's generator. Both carry the scene (TOML) and, in ``extra``, the run id
that the run's results.h5 carries too (attribute ``run_id``). The fluid's state is complete (its
AMG hierarchy is plain arrays), so a restart repeats the uninterrupted run bit for bit. Only
with ``fluid.ppe_method = "pyamg"``, whose hierarchy is not plain data, is the state exported
without it, and the checkpoint then waits (up to 25 windows or steps) for one after which the
fluid would rebuild the hierarchy anyway. Files are written to a temporary name, fsynced and
renamed, so a run killed while writing leaves the previous checkpoint intact.

**Whose.** A new run (not a restart) owns ``OUT/checkpoints``: an earlier run's checkpoints there
are moved to ``OUT/checkpoints.previous/`` first (:func:`set_aside`, said in run.log and on
stderr; an older ``checkpoints.previous`` is replaced), so the newest checkpoint always belongs
to the newest run. A restart refuses a results.h5 whose run id is not the checkpoint's
(:func:`foreign_results`): it would mix two runs.

**Safety.** The file is data only: msgpack of plain values and typed arrays in the format of
adapters/statecodec.py, never a pickle; the schedule's objects (the accelerator, the window
records) are rebuilt from an allow-list of classes and each participant validates its own state
against a freshly built one (keys, types, array shapes, the fluid's parameters and particle
counts: a checkpoint of another scene is refused). A pickle or any other file is refused with a
one-line reason (:class:`CheckpointError`), so a forged checkpoint cannot run code.

``mpsfem run --restart OUT`` reads the newest checkpoint, rebuilds the participants from the
scene stored in it (``--set`` may change only the keys of :data:`RESTART_KEYS`), loads their
states, copies the results written up to the checkpoint into a new ``results.h5`` beside the
old one, and renames it over the old one only after the first window (step) from the
checkpoint has succeeded; a restart that fails before leaves the earlier results.h5 as it was.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import secrets
import shutil
import time

from adapters.statecodec import StateError, dumps, loads

VERSION = 2
SUFFIX = ".ckpt"
KEYS = ("window", "time", "kin", "last_loads", "residuals", "acc", "records", "fluid", "structure",
        "version", "scene", "extra")
#: the keys of a fluid-only checkpoint
FLUID_KEYS = ("version", "kind", "step", "time", "fluid", "scene", "extra")
#: where a new run moves an earlier run's checkpoints
PREVIOUS = "checkpoints.previous"
#: scene keys (dotted; a trailing ``.`` covers a section) that ``--restart`` may change: the end
#: time, what is written and when, and the coupler's checkpoint and time-out settings
RESTART_KEYS = ("scene.t_end", "scene.output_interval", "scene.description", "output.",
                "coupling.checkpoint_interval", "coupling.checkpoint_windows", "coupling.checkpoint_keep",
                "coupling.heartbeat_timeout", "coupling.start_timeout")
_NAME = re.compile(r"^(window|step)_(\d+)" + re.escape(SUFFIX) + "$")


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


def new_run_id() -> str:
    """A fresh id for a new run (results.h5 attribute ``run_id``, and each of its checkpoints)."""
    return secrets.token_hex(8)


class Checkpointer:
    """Writes the checkpoints of one run: :meth:`after_window` (coupled) or :meth:`after_step`
    (fluid-only) decide when, :meth:`save` writes one atomically and prunes the oldest."""

    def __init__(self, out, interval: float, every: int, keep: int, scene_toml: str, extra=None, run_id: str = ""):
        self.folder = Path(out) / "checkpoints"
        self.interval = float(interval)
        self.every = int(every)
        self.keep = int(keep)
        self.scene_toml = scene_toml
        self.extra = extra
        self.run_id = run_id
        self.last = time.perf_counter()
        self.pending_since = None
        self.written = []
        self.seconds = 0.0

    def due(self, count: int) -> bool:
        """A checkpoint is due after window (step) ``count``: every ``every``, or once ``interval``
        seconds have passed; by the interval alone, the first one after the first window."""
        if self.every > 0 and count % self.every == 0:
            return True
        if self.interval <= 0:
            return False
        return time.perf_counter() - self.last >= self.interval or (self.every == 0 and not self.written)

    def _ready(self, count: int, exact: bool) -> bool:
        """Due and exact now, or due 25 windows (steps) ago and still not exact."""
        if not self.due(count) and self.pending_since is None:
            return False
        if not exact:
            if self.pending_since is None:
                self.pending_since = count
            if count - self.pending_since < 25:
                return False
        return True

    def after_window(self, coupling, exact: bool) -> None:
        if self._ready(coupling.window, exact):
            self.write(coupling)

    def write(self, coupling) -> Path:
        """The checkpoint of a coupled run after its window ``coupling.window``."""
        st = coupling.export_state()
        st.update(version=VERSION, scene=self.scene_toml, extra=self._extra())
        return self.save(f"window_{coupling.window:07d}", st)

    def after_step(self, step: int, exact: bool, state) -> Path | None:
        """Fluid-only runs: after step ``step``, ``state()`` -> {"time", "fluid"} when one is due."""
        if not self._ready(step, exact):
            return None
        st = dict(state(), version=VERSION, kind="fluid", step=int(step), scene=self.scene_toml, extra=self._extra())
        return self.save(f"step_{step:07d}", st)

    def _extra(self) -> dict:
        extra = dict(self.extra() if self.extra else {})
        if self.run_id:
            extra["run_id"] = self.run_id
        return extra

    def save(self, name: str, st: dict) -> Path:
        t0 = time.perf_counter()
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{name}{SUFFIX}"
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
        for old in _numbered(self.folder)[:-self.keep]:
            old.unlink(missing_ok=True)
        self.last = time.perf_counter()
        self.pending_since = None
        self.seconds += self.last - t0
        return path


def _numbered(folder) -> list[Path]:
    """The checkpoint files in ``folder``, oldest (lowest window or step) first."""
    try:
        names = [(int(m.group(2)), p) for p in Path(folder).iterdir() if (m := _NAME.match(p.name))]
    except OSError:
        return []
    return [p for _, p in sorted(names)]


def latest(out) -> Path | None:
    files = _numbered(Path(out) / "checkpoints")
    return files[-1] if files else None


def latest_previous(out) -> Path | None:
    """The newest checkpoint a new run moved aside (:func:`set_aside`), or None."""
    files = _numbered(Path(out) / PREVIOUS)
    return files[-1] if files else None


def set_aside(out) -> str | None:
    """Before a new run: move an earlier run's checkpoints (``OUT/checkpoints``) to
    ``OUT/checkpoints.previous`` (replacing an older one), so that the new run's checkpoints are
    the only ones a later ``--restart`` sees. Returns what was done (None when nothing was there);
    raises OSError when the folder cannot be moved."""
    out = Path(out)
    folder = out / "checkpoints"
    files = _numbered(folder)
    if not files:
        return None
    prev = out / PREVIOUS
    replaced = prev.exists()
    if replaced:
        shutil.rmtree(prev)
    os.replace(folder, prev)
    return (f"moved {len(files)} checkpoint(s) of an earlier run from {folder} to {prev}"
            + (" (replacing the older ones there)" if replaced else "") + "; this run writes its own")


def run_id(st: dict) -> str:
    """The run id a checkpoint carries ("" for checkpoints written before run ids)."""
    extra = st.get("extra")
    rid = extra.get("run_id", "") if isinstance(extra, dict) else ""
    return rid if isinstance(rid, str) else ""


def foreign_results(out, st: dict) -> str | None:
    """Why ``OUT/results.h5`` must not be continued from checkpoint ``st`` (its run id is not the
    checkpoint's), else None. A results.h5 that cannot be read is not foreign: the restart keeps
    it aside and goes on from the checkpoint (coupler/runs/coupled.py, Recorder)."""
    import h5py

    mine = run_id(st)
    path = Path(out) / "results.h5"
    if not mine or not path.is_file():
        return None
    try:
        with h5py.File(path, "r") as f:
            theirs = f.attrs.get("run_id", "")
    except (OSError, RuntimeError, ValueError):
        return None
    theirs = theirs.decode() if isinstance(theirs, bytes) else str(theirs)
    if theirs == mine:
        return None
    whose = f"run {theirs}" if theirs else "a run without a run id (another kind of run, or an older version)"
    return (f"{path} is of {whose}, not of run {mine} of the newest checkpoint: a later run into this folder "
            f"replaced it, and continuing would mix the two; move results.h5 away to restart from the "
            f"checkpoint alone")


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
    if is_fluid(st):
        return _check_fluid(path, st)
    if set(st) != set(KEYS):
        raise CheckpointError(f"{path}: not a checkpoint of a coupled run (keys {sorted(st)[:12]})")
    if not isinstance(st["scene"], str) or not isinstance(st["window"], int) or not isinstance(st["time"], float):
        raise CheckpointError(f"{path}: scene, window or time of the wrong type")
    if not isinstance(st["extra"], dict):
        raise CheckpointError(f"{path}: extra is not a map")
    from coupler.schemes.records import WindowRecord

    if not isinstance(st["records"], list) or not all(isinstance(r, WindowRecord) for r in st["records"]):
        raise CheckpointError(f"{path}: records are not window records")
    return st


def is_fluid(st: dict) -> bool:
    """A fluid-only run's checkpoint (else a coupled run's)."""
    return st.get("kind") == "fluid"


def _check_fluid(path, st: dict) -> dict:
    if set(st) != set(FLUID_KEYS):
        raise CheckpointError(f"{path}: not a checkpoint of a fluid-only run (keys {sorted(st)[:12]})")
    ok = (isinstance(st["scene"], str) and isinstance(st["step"], int) and isinstance(st["time"], float)
          and isinstance(st["fluid"], bytes) and isinstance(st["extra"], dict))
    if not ok:
        raise CheckpointError(f"{path}: scene, step, time, fluid state or extra of the wrong type")
    return st
