"""The Python API of ``import mpsfem``: load a scene, override keys, run it, read the results.

    import mpsfem

    scene = mpsfem.load("dam_break", ["fluid.spacing=0.02", "scene.t_end=0.05"])
    result = mpsfem.run(scene, "runs/db")          # RunResult: status, message, steps, time, ...
    res = mpsfem.read_results("runs/db")           # numpy arrays of results.h5
    res.frames[-1]["pressure"], res.probes["right_wall"]["pressure"]

:func:`run` chooses the driver as ``mpsfem run`` does: a scene with a fluid and structures runs
coupled (in this process, or as three processes with ``processes=3``), one with a fluid only is
a fluid-only run, one with structures only a structure-only run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from adapters.spec import Scene
from mpsfem.scene import load as _load
from mpsfem.scene import apply_override, resolve


def load(scene, overrides=()) -> Scene:
    """A scene file, a built-in scene name or a scene dict, with ``--set``-style overrides, checked
    and defaulted (raises ``mpsfem.SceneError`` naming the key)."""
    if isinstance(scene, dict):
        raw = {k: v for k, v in scene.items()}
        for kv in overrides:
            apply_override(raw, kv)
        return Scene.coerce(resolve(raw))
    return _load(str(scene), list(overrides))


def run(scene, out, quiet: bool = True, processes: int = 1):
    """Run ``scene`` (a :class:`Scene`, a resolved dict, a file or built-in name) into folder ``out``;
    returns the RunResult. ``processes=3`` runs a coupled scene as coupler, fluid and structure
    processes (as ``mpsfem run``), 1 in this process (as ``--single-process``)."""
    sc = scene if isinstance(scene, Scene) else load(scene)
    out = Path(out)
    if sc.fluid is not None and sc.structures:
        from coupler.runs import coupled

        if processes == 3:
            return coupled.launch(None, [], sc, out, quiet=quiet)
        return coupled.run_coupled(sc, out, quiet=quiet)
    if sc.structures:
        from coupler.runs.structure import run_structure

        return run_structure(sc, out, quiet=quiet)
    from coupler.runs.fluid import run_fluid

    return run_fluid(sc, out, quiet=quiet)


@dataclass
class Results:
    """A run's results.h5 as numpy arrays (read whole; for a large run read frames one at a time
    with :func:`coupler.io.output.read_frames`)."""

    attrs: dict
    frames: list = field(default_factory=list)      # [{"time", "position", "velocity", "pressure", "kind"}]
    probes: dict = field(default_factory=dict)      # {name: {"time", "pressure"}}
    structures: dict = field(default_factory=dict)  # {name: {"time", "tip", "R", "theta", ...}}
    windows: dict = field(default_factory=dict)     # coupled runs: {column: array} of /coupling/windows

    @property
    def status(self) -> str:
        return str(self.attrs.get("status", ""))


def read_results(out) -> Results:
    """The results.h5 of folder ``out`` (or the file itself) as :class:`Results`."""
    from mpsfem.results import open_results, results_path

    with open_results(results_path(out)) as f:
        attrs = {k: (v.item() if hasattr(v, "item") and getattr(v, "size", 2) == 1 else v) for k, v in f.attrs.items()}
        frames = []
        for name in sorted(f.get("fluid/frames", {})):
            g = f["fluid/frames"][name]
            fr = {k: g[k][()] for k in g}
            fr["time"] = float(g.attrs["time"])
            frames.append(fr)
        probes = {n: {k: g[k][()] for k in g} for n, g in f.get("probes", {}).items()}
        structures = {n: {k: g[k][()] for k in g} for n, g in f.get("structure", {}).items()}
        windows = {k: v[()] for k, v in f["coupling/windows"].items()} if "coupling/windows" in f else {}
    return Results(attrs, frames, probes, structures, windows)
