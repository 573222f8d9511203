"""Results on disk: ``results.h5`` (h5py) and ``results.xdmf`` for ParaView.

Layout of results.h5::

    /                      attrs: scene (resolved TOML), version, status, wall_time, ...
    /fluid/frames/000000/  position (N x D), velocity (N x D), pressure (N), kind (N); attr time
    /probes/<name>/time, /probes/<name>/pressure       (one sample per fluid step)
    /structure/<name>/time (nt), nodes (nt x nn x D: current centre-line node positions,
        root first), tip (nt x D: displacement of the free-end centre), R (nt: root-to-tip
        distance), theta (nt: angle of the root-to-tip line from +x, degrees, continuous in
        time); static runs add load_factor (nt); rotation (nt x nn: nodal rotation from the
        straight beam [rad]) where the model has rotational degrees of freedom (beams);
        attrs describe the structure (EI for beams, from which the element bending moment
        M_e = EI (theta_{e+1} - theta_e) / l_e follows)
    /xdmf/...              what the XDMF files point at and results.h5 does not already hold in
        that form: polyvertex connectivity per particle count, 3-component velocities of 2D
        frames (float32: a view for ParaView; the frame's own velocity stays float64), and per
        listed structure sample the centre line as XYZ points with displacement, rotation and
        bending moment (see :meth:`ResultsWriter._structure_view` and :mod:`coupler.io.xdmf`)

Every frame is flushed when written, so a run that stops early (divergence,
Ctrl-C, a crash) leaves a readable results.h5 with every frame written so far.
The XDMF index is rewritten after the first frame, then at most every
``xdmf_interval`` seconds of wall time (10 s), and at the close: replacing a
file on every frame cost the run up to a third of its speed on our test
machine's disk (docs/performance.md), and ParaView reads the frames from
results.h5 anyway. Only a killed run can leave an index a few frames short.
structure.xdmf is rewritten on the same schedule, from the structure samples flushed so far.

The XDMF text itself, written for ParaView's three readers, is built in :mod:`coupler.io.xdmf`.
"""
from __future__ import annotations

import errno
import fcntl
import math
import os
from pathlib import Path
import shutil
import time

import h5py
import numpy as np

from coupler import __version__
from coupler.io.xdmf import bending_moment, particles_xdmf, reference_line, replace_text, structure_xdmf, xyz


class OutputError(Exception):
    """The output folder cannot take the results (one line naming ``--out``, exit 2)."""

    def __init__(self, reason: str, key: str = "--out"):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


class WriteError(OSError):
    """Writing the results failed (the run stops with status "failed" and this reason)."""


class DiskFull(WriteError):
    """Too little free space for the next write (checked before writing)."""


#: writers whose file broke on a failed write: HDF5 would crash flushing them at exit, so the
#: command line leaves with os._exit (mpsfem/cli.py) when this is not empty
BROKEN: list = []

RESERVE_BYTES = 128 * 1024  # kept free for the final status and the XDMF index
MARGIN_BYTES = 64 * 1024  # HDF5 metadata beside the data of one write


def is_locked(path) -> bool:
    """Whether another process holds ``path`` open through HDF5 (which flock()s the files it opens)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        return exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def check_out_folder(folder, key: str = "--out") -> None:
    """Refuse (:class:`OutputError`) an output folder that cannot be created or written, or whose
    results.h5 is open in another program: checked before anything in it is touched."""
    d = Path(folder)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder {str(d)!r}: {exc.strerror or exc}", key) from None
    if not d.is_dir():
        raise OutputError(f"{str(d)!r} is not a folder", key)
    probe = d / f".mpsfem-write-test-{os.getpid()}"
    try:
        with open(probe, "wb") as fh:
            fh.write(b"x")
    except OSError as exc:
        raise OutputError(f"the output folder {str(d)!r} is not writable ({exc.strerror or exc})", key) from None
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    res = d / "results.h5"
    if res.exists() and is_locked(res):
        raise OutputError(f"{res} is open in another program (it holds HDF5's lock); close it there "
                          "or choose another output folder (it is left untouched)", key)


def _remove_stale_parts(folder: Path) -> None:
    """Delete the temporary results of writers that were killed (their process is gone)."""
    for part in folder.glob(".results.h5.*.part"):
        try:
            pid = int(part.name.split(".")[3])
            os.kill(pid, 0)
        except ProcessLookupError:
            part.unlink(missing_ok=True)
        except (ValueError, IndexError, PermissionError, OSError):
            pass


def free_bytes(folder) -> int:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return 1 << 62


class ResultsWriter:
    """Append-only writer of one run's results.

    ``defer_swap``: the file stays under its temporary name (an earlier results.h5 is left
    alone) until :meth:`commit`; a writer closed before that removes its file."""

    def __init__(self, folder, scene_toml: str, dim: int, probe_names=(), write_xdmf=True, extra_attrs=None,
                 fluid=True, defer_swap: bool = False):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / "results.h5"
        self.xdmf_path = self.folder / "results.xdmf"
        self.dim = dim
        self.write_xdmf = write_xdmf
        self.xdmf_interval = 10.0  # s of wall time between rewrites of results.xdmf (and one at close)
        self._xdmf_at = -math.inf
        self.t0 = time.perf_counter()
        self.broken = None  # the reason once a write failed: the file is not touched again
        self._chunk_bytes = 0  # one new chunk of every resizable dataset (what a flush may allocate)
        self._reserve = self.folder / ".results.reserve"
        try:
            n = min(RESERVE_BYTES, max(0, free_bytes(self.folder) // 8))
            with open(self._reserve, "wb") as fh:
                fh.write(b"\0" * n)
        except OSError:
            self._reserve.unlink(missing_ok=True)
        _remove_stale_parts(self.folder)
        self.tmp_path = self.folder / f".results.h5.{os.getpid()}.part"
        self.committed = False
        try:
            self._need(MARGIN_BYTES)
            self.f = h5py.File(self.tmp_path, "w")
        except (OSError, RuntimeError) as exc:
            self._reserve.unlink(missing_ok=True)
            self.tmp_path.unlink(missing_ok=True)
            if isinstance(exc, WriteError):
                raise
            raise WriteError(getattr(exc, "errno", None) or errno.EIO, f"cannot create {self.path}: {exc}") from None
        self.f.attrs["scene"] = scene_toml
        self.f.attrs["version"] = __version__
        self.f.attrs["status"] = "running"
        self.f.attrs["wall_time"] = 0.0
        for k, v in (extra_attrs or {}).items():
            self.f.attrs[k] = v
        self.frames = self.f.create_group("fluid/frames") if fluid else None
        if not fluid:
            self.write_xdmf = False  # the XDMF index lists particle frames only
        self._frame_meta = []  # (index, time, n)
        self._struct = {}  # name -> (datasets, buffers)
        self._struct_view = {}  # name -> what structure.xdmf lists (see _list_structure_samples)
        self.structure_xdmf = True  # write structure.xdmf (centre lines as line meshes), as the run goes
        self.structure_xdmf_interval = 0.0  # simulated time between the samples it lists (0: all)
        self._struct_xdmf_at = -math.inf
        self._struct_xdmf_listed = 0  # samples listed in structure.xdmf as last written
        self._polyvertex = set()  # particle counts whose connectivity is in /xdmf/polyvertex
        self._probe_buf = {name: ([], []) for name in probe_names}
        self._probe_ds = {}
        for name in probe_names:
            g = self.f.create_group(f"probes/{name}")
            self._probe_ds[name] = (
                g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,)),
                g.create_dataset("pressure", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,)),
            )
            self._chunk_bytes += 2 * 4096 * 8
        self.f.flush()
        if not defer_swap:
            self.commit()

    # ------------------------------------------------------------- integrity
    def commit(self):
        """Give the file its name: rename it over results.h5 (a reader of an earlier file keeps
        its own copy; nothing is truncated)."""
        if not self.committed:
            os.replace(self.tmp_path, self.path)
            self.committed = True

    def _need(self, nbytes: int):
        """Raise :class:`DiskFull` unless ``nbytes`` plus the margin fit on the disk (outside the reserve)."""
        free = free_bytes(self.folder)
        need = int(nbytes) + MARGIN_BYTES
        if free < need:
            raise DiskFull(errno.ENOSPC, f"no space left for the results in {self.folder}: {free} bytes free, "
                                         f"{need} needed for the next write; stopped before writing it")

    def _guard(self, what: str, fn, *args):
        """Run one HDF5 write; any failure marks the file broken (never touched again)."""
        if self.broken:
            raise WriteError(errno.EIO, self.broken)
        try:
            return fn(*args)
        except DiskFull:
            raise
        except (OSError, RuntimeError, ValueError) as exc:
            self.broken = f"writing {what} to {self.path} failed: {exc}"
            BROKEN.append(self)
            raise WriteError(getattr(exc, "errno", None) or errno.EIO, self.broken) from None

    # ------------------------------------------------------------------ frames
    def frame(self, t: float, pos, vel, pressure, kind):
        """Write one particle frame and flush."""
        # the frame, and its XDMF companions (3-component velocity, connectivity) once more
        nbytes = 2 * (sum(np.asarray(a).size * 8 for a in (pos, vel, pressure)) + np.asarray(kind).size)
        self._need(nbytes + self._pending_bytes())
        self._guard("a frame", self._frame, t, pos, vel, pressure, kind)
        self.flush()
        if self.write_xdmf and time.perf_counter() - self._xdmf_at >= self.xdmf_interval:
            try:
                self._write_xdmf()
            except OSError:
                pass  # only the index: it is written again at the close

    def _frame(self, t, pos, vel, pressure, kind):
        idx = len(self._frame_meta)
        g = self.frames.create_group(f"{idx:06d}")
        g.attrs["time"] = float(t)
        g.create_dataset("position", data=np.asarray(pos, dtype="f8"))
        g.create_dataset("velocity", data=np.asarray(vel, dtype="f8"))
        g.create_dataset("pressure", data=np.asarray(pressure, dtype="f8"))
        g.create_dataset("kind", data=np.asarray(kind, dtype="i1"))
        n = len(pressure)
        if self.write_xdmf:
            self._xdmf_frame_data(idx, n, vel)
        self._frame_meta.append((idx, float(t), n))
        self.flush()
        if self.write_xdmf and time.perf_counter() - self._xdmf_at >= self.xdmf_interval:
            self._write_xdmf()

    def probe(self, t: float, values):
        """Buffer one probe sample per probe (written at the next flush)."""
        for (name, (ts, ps)), v in zip(self._probe_buf.items(), values):
            ts.append(t)
            ps.append(float(v))

    # -------------------------------------------------------------- structures
    STRUCTURE_FIELDS = ("time", "nodes", "tip", "R", "theta")

    def add_structure(self, name: str, n_nodes: int, attrs=None, static: bool = False, rotation: bool = False):
        """Create the resizable datasets of ``/structure/<name>`` (see the module docstring);
        ``rotation``: the model has nodal rotations (pass them to :meth:`structure`)."""
        g = self.f.create_group(f"structure/{name}")
        for k, v in (attrs or {}).items():
            g.attrs[k] = v
        shapes = {"time": (), "nodes": (n_nodes, self.dim), "tip": (self.dim,), "R": (), "theta": ()}
        if static:
            shapes["load_factor"] = ()
        if rotation:
            shapes["rotation"] = (n_nodes,)
        ds = {k: g.create_dataset(k, shape=(0, *shp), maxshape=(None, *shp), dtype="f8",
                                  chunks=(max(1, min(1024, 65536 // max(1, int(np.prod(shp, dtype=int))))), *shp))
              for k, shp in shapes.items()}
        self._struct[name] = (ds, {k: [] for k in shapes})
        self._struct_view[name] = {"listed": [], "next": -math.inf, "reference": reference_line(g.attrs, n_nodes),
                                   "EI": float(g.attrs["EI"]) if "EI" in g.attrs else None,
                                   "length": float(g.attrs["length"]) if "length" in g.attrs else None}

    def structure(self, name: str, t: float, nodes, tip, R: float, theta: float, load_factor=None, rotation=None):
        """Buffer one structure sample (written at the next flush; :meth:`flush` every so often)."""
        _, buf = self._struct[name]
        buf["time"].append(float(t))
        buf["nodes"].append(np.asarray(nodes, dtype="f8"))
        buf["tip"].append(np.asarray(tip, dtype="f8"))
        buf["R"].append(float(R))
        buf["theta"].append(float(theta))
        if "load_factor" in buf:
            buf["load_factor"].append(float(load_factor))
        if "rotation" in buf:
            buf["rotation"].append(np.asarray(rotation, dtype="f8"))

    def _flush_structures(self):
        for name, (ds, buf) in self._struct.items():
            n = len(buf["time"])
            if not n:
                continue
            n0 = ds["time"].shape[0]
            for k, d in ds.items():
                d.resize((n0 + n, *d.shape[1:]))
                d[n0:] = np.asarray(buf[k], dtype="f8")
            if self.structure_xdmf:
                self._list_structure_samples(name, n0, buf)
            for k in ds:
                buf[k].clear()

    def _list_structure_samples(self, name, n0, buf, last=False):
        """Write the XDMF view of the buffered samples ``n0, n0 + 1, ...`` that structure.xdmf
        lists: one per ``structure_xdmf_interval`` of simulated time (all when it is 0)."""
        view, step = self._struct_view[name], self.structure_xdmf_interval
        for j, t in enumerate(buf["time"]):
            if not (step <= 0 or t >= view["next"] - 1e-9 * step):
                continue
            sample = {k: buf[k][j] for k in buf}
            self._structure_view(name, n0 + j, sample)
            if step > 0:
                view["next"] = (math.floor(t / step + 1e-9) + 1) * step

    def _structure_view(self, name, k, sample):
        """``/xdmf/structure/<name>/<k>``: XYZ points, displacement from the straight beam (from the
    first sample where the attrs do not give the beam),
        rotation (nodes) and element-mean bending moment ``EI (theta_{e+1} - theta_e) / l_e``."""
        view = self._struct_view[name]
        g = self.f.require_group(f"xdmf/structure/{name}").create_group(f"{k:06d}")
        pts = xyz(sample["nodes"])
        if view["reference"] is None:  # no root/direction/length attrs: displacement from the first sample
            view["reference"] = np.asarray(sample["nodes"], dtype="f8")
        g.create_dataset("points", data=pts)
        g.create_dataset("displacement", data=pts - xyz(view["reference"]))
        if "rotation" in sample:
            rot = np.asarray(sample["rotation"], dtype="f8")
            g.create_dataset("rotation", data=rot)
            if view["EI"] is not None and view["length"] is not None:
                g.create_dataset("bending_moment", data=bending_moment(rot, view["EI"], view["length"]))
        view["listed"].append((k, float(sample["time"]), len(pts), sorted(g)))

    def _pending_bytes(self) -> int:
        """Bytes a flush may write now: the buffered samples (three times, for their XDMF views)
        plus one new chunk per resizable dataset."""
        n = sum(16 * len(ts) for ts, _ in self._probe_buf.values())
        for ds, buf in self._struct.values():
            n += 3 * sum(len(buf["time"]) * 8 * int(np.prod(d.shape[1:], dtype=int)) for d in ds.values())
        return n + self._chunk_bytes

    def flush(self):
        self._need(self._pending_bytes())
        self._guard("the buffered samples", self._flush)

    def reserve_chunks(self, nbytes: int):
        """Count ``nbytes`` more as what one flush may allocate (datasets created outside this class)."""
        self._chunk_bytes += int(nbytes)

    def _flush(self):
        self._flush_structures()
        for name, (ts, ps) in self._probe_buf.items():
            if not ts:
                continue
            dt_, dp = self._probe_ds[name]
            n0 = dt_.shape[0]
            dt_.resize((n0 + len(ts),))
            dp.resize((n0 + len(ts),))
            dt_[n0:] = ts
            dp[n0:] = ps
            ts.clear()
            ps.clear()
        self.f.attrs["wall_time"] = time.perf_counter() - self.t0
        self.f.flush()
        self._maybe_write_structure_xdmf()

    def set_attr(self, key, value):
        if self.broken is None and self.f.id.valid:
            self._guard(f"attribute {key}", self.f.attrs.__setitem__, key, value)

    def close(self, status: str, **attrs):
        """Record the final status ("completed", "diverged", "interrupted", "failed") and close.

        Never raises for a write failure: returns the reason (None when all went well); when
        the file itself could not be written, its status stays what was last flushed. A writer
        closed before :meth:`commit` removes its file (an earlier results.h5 stays)."""
        self._reserve.unlink(missing_ok=True)  # room for the final status
        if self.broken is not None or not self.f.id.valid:
            if self.broken is not None and not self.committed:
                self.tmp_path.unlink(missing_ok=True)  # our own temporary: the earlier results stay
            return self.broken
        problem = None
        try:
            self.flush()
        except WriteError as exc:  # the buffered samples are dropped; the status is still recorded
            problem = f"the last buffered samples were not written: {exc.strerror or exc}"
            if self.broken is not None:
                return problem
            self._drop_buffers()
        try:
            self._write_final_attrs(status, attrs, problem)
            self.f.flush()
            self.f.close()
        except (OSError, RuntimeError, ValueError) as exc:
            self.broken = f"writing the final status to {self.path} failed: {exc}"
            BROKEN.append(self)
            if not self.committed:
                self.tmp_path.unlink(missing_ok=True)
            return self.broken
        if not self.committed:
            self.tmp_path.unlink(missing_ok=True)
            return problem
        try:
            self._write_final_xdmf()
        except OSError as exc:
            problem = problem or f"cannot write the XDMF index: {exc}"
        return problem

    def _drop_buffers(self):
        """Forget the structure and probe samples not yet written (after a failed last flush)."""
        for _, buf in self._struct.values():
            for v in buf.values():
                v.clear()
        for ts, ps in self._probe_buf.values():
            ts.clear()
            ps.clear()

    def _write_final_attrs(self, status: str, attrs: dict, problem):
        """The final status and attributes; ``problem`` (a failed last flush) joins the message; the
        structure view lists the last sample when all samples were written."""
        self.f.attrs["status"] = status
        for k, v in attrs.items():
            self.f.attrs[k] = v
        if problem and status != "failed":  # a failed run's message already says why
            self.f.attrs["message"] = f"{attrs['message']}; {problem}" if attrs.get("message") else problem
        if self.structure_xdmf and problem is None:  # the last sample is always listed
            for name, (ds, _) in self._struct.items():
                nt, listed = ds["time"].shape[0], self._struct_view[name]["listed"]
                if nt and (not listed or listed[-1][0] != nt - 1):
                    self._structure_view(name, nt - 1, {k: d[nt - 1] for k, d in ds.items()})

    def _write_final_xdmf(self):
        """The XDMF indexes of the committed file (raises OSError)."""
        if self.write_xdmf:
            self._write_xdmf()
        if self.structure_xdmf and any(v["listed"] for v in self._struct_view.values()):
            self._write_structure_xdmf()

    # ------------------------------------------------------------------- xdmf
    def _maybe_write_structure_xdmf(self):
        """Rewrite structure.xdmf when it would list more samples: at once for its first ones,
        then at most every ``xdmf_interval`` seconds of wall time."""
        listed = sum(len(v["listed"]) for v in self._struct_view.values())
        due = self._struct_xdmf_listed == 0 or time.perf_counter() - self._struct_xdmf_at >= self.xdmf_interval
        if self.structure_xdmf and listed > self._struct_xdmf_listed and self.f.id.valid and due:
            self._write_structure_xdmf()
            self._struct_xdmf_listed = listed

    def _write_structure_xdmf(self):
        """Rewrite ``structure.xdmf`` from the samples listed so far (:func:`structure_xdmf`)."""
        replace_text(self.folder / "structure.xdmf", structure_xdmf(self.path.name, self._struct_view))
        self._struct_xdmf_at = time.perf_counter()

    def _xdmf_frame_data(self, idx: int, n: int, vel):
        """What results.xdmf needs beyond the frame itself: the connectivity of ``n`` particles
        (one dataset per particle count) and, in 2D, the velocity with a zero z component, as
        float32: the Xdmf3 readers take neither a HyperSlab nor a Function of the frame's own
        (n, 2) velocity, so this copy is what a 3-component vector costs, halved."""
        if n not in self._polyvertex:
            self.f.create_dataset(f"xdmf/polyvertex/{n}", data=np.arange(n, dtype="i4"))
            self._polyvertex.add(n)
        if self.dim == 2:
            self.f.create_dataset(f"xdmf/fluid/{idx:06d}/velocity", data=xyz(vel).astype("f4"))

    def _write_xdmf(self):
        """Rewrite ``results.xdmf`` from the frames written so far (:func:`particles_xdmf`)."""
        replace_text(self.xdmf_path, particles_xdmf(self.path.name, self._frame_meta, self.dim))
        self._xdmf_at = time.perf_counter()


def read_frames(path):
    """Yield (time, {dataset: array}) for every fluid frame of a results.h5."""
    with h5py.File(path, "r") as f:
        frames = f.get("fluid/frames")
        if frames is None:
            return
        for name in sorted(frames):
            g = frames[name]
            yield float(g.attrs["time"]), {k: g[k][()] for k in g}
