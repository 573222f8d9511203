"""Reading a run's results.h5 back (layout in :mod:`coupler.io.output`), for ``mpsfem plot`` and
``mpsfem export``: the file is opened read-only without HDF5 file locking, so a run still in
progress can be read; frames whose datasets are not all there yet are skipped, and the time
series of one group are cut to their common length (a writer may be extending them).
"""
from __future__ import annotations

from pathlib import Path
import tomllib

from coupler.io.xdmf import reference_line

FRAME_FIELDS = ("position", "pressure", "kind")


class ResultsError(Exception):
    """No results.h5 where one was given, or one that cannot be read (one line, exit code 2)."""


def results_path(target) -> Path:
    """``DIR/results.h5`` (or the file itself when ``target`` is a .h5 file)."""
    p = Path(target)
    if p.is_file() and p.suffix == ".h5":
        return p
    h5 = p / "results.h5"
    if not h5.is_file():
        raise ResultsError(f"no results.h5 in {str(p)!r} (give the output folder of `mpsfem run`)")
    return h5


def open_results(path):
    """Open a results.h5 read-only without file locking (a running writer holds the lock)."""
    import h5py

    try:
        return h5py.File(path, "r", locking=False)
    except (OSError, TypeError) as exc:
        raise ResultsError(f"cannot read {path}: {exc}") from None


def scene_from(f) -> dict:
    text = f.attrs.get("scene", "")
    if isinstance(text, bytes):
        text = text.decode()
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {}


def frame_index(f):
    """[(time, group name)] of the complete particle frames, in time order."""
    frames = f.get("fluid/frames")
    out = []
    if frames is None:
        return out
    for name in sorted(frames):
        g = frames[name]
        try:
            if "time" not in g.attrs or not all(k in g for k in FRAME_FIELDS):
                continue
            n = g["pressure"].shape[0]
            if g["position"].shape[0] != n or g["kind"].shape[0] != n:
                continue
            out.append((float(g.attrs["time"]), name))
        except (KeyError, OSError, RuntimeError):
            continue  # a frame being written
    out.sort()
    return out


def read_frame(f, name) -> dict:
    g = f["fluid/frames"][name]
    return {k: g[k][()] for k in FRAME_FIELDS}


def series(g, keys):
    """Datasets of one group cut to their common length (a writer may be extending them)."""
    data = {}
    for k in keys:
        if k in g:
            data[k] = g[k][()]
    if not data:
        return data
    n = min(len(v) for v in data.values())
    return {k: v[:n] for k, v in data.items()}


def _groups(f, top: str, keys):
    """(name, group, :func:`series` of ``keys``) of every group under ``top`` that has a time series."""
    grp = f.get(top)
    for name in grp if grp is not None else ():
        d = series(grp[name], keys)
        if "time" in d:
            yield name, grp[name], d


def structure_series(f) -> dict:
    """{name: {time, nodes, tip, R, theta[, load_factor], reference}} of every structure with samples."""
    out = {}
    for name, g, d in _groups(f, "structure", ("time", "nodes", "tip", "R", "theta", "load_factor")):
        if len(d["time"]):
            ref = _reference_line(g.attrs, d["nodes"].shape[1]) if "nodes" in d else None
            d["reference"] = d["nodes"][0] if ref is None and "nodes" in d else ref
            out[name] = d
    return out


def _reference_line(attrs, n_nodes):
    try:
        return reference_line(attrs, n_nodes)
    except (KeyError, TypeError, ValueError):
        return None


def probe_data(f) -> dict:
    """{name: (time, pressure)} of every probe."""
    return {name: (d["time"], d["pressure"]) for name, _, d in _groups(f, "probes", ("time", "pressure"))}
