"""Results on disk: ``results.h5`` (h5py) and ``results.xdmf`` for ParaView.

Layout of results.h5::

    /                      attrs: scene (resolved TOML), version, status, wall_time, ...
    /fluid/frames/000000/  position (N x D), velocity (N x D), pressure (N), kind (N); attr time
    /probes/<name>/time, /probes/<name>/pressure       (one sample per fluid step)
    /structure/<name>/time (nt), nodes (nt x nn x D: current centre-line node positions,
        root first), tip (nt x D: displacement of the free-end centre), R (nt: root-to-tip
        distance), theta (nt: angle of the root-to-tip line from +x, degrees, continuous in
        time); static runs add load_factor (nt); attrs describe the structure

Every frame is flushed when written, so a run that stops early (divergence,
Ctrl-C, a crash) leaves a readable results.h5 with every frame written so far.
The XDMF index is rewritten after the first frame, then at most every
``xdmf_interval`` seconds of wall time (10 s), and at the close: replacing a
file on every frame cost the run up to a third of its speed on our test
machine's disk (docs/performance.md), and ParaView reads the frames from
results.h5 anyway. Only a killed run can leave an index a few frames short.
"""
from __future__ import annotations

import math
from pathlib import Path
import time

import h5py
import numpy as np

from . import __version__


class ResultsWriter:
    """Append-only writer of one run's results."""

    def __init__(self, folder, scene_toml: str, dim: int, probe_names=(), write_xdmf=True, extra_attrs=None,
                 fluid=True):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / "results.h5"
        self.xdmf_path = self.folder / "results.xdmf"
        self.dim = dim
        self.write_xdmf = write_xdmf
        self.xdmf_interval = 10.0  # s of wall time between rewrites of results.xdmf (and one at close)
        self._xdmf_at = -math.inf
        self.t0 = time.perf_counter()
        self.f = h5py.File(self.path, "w")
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
        self.structure_xdmf = True  # write structure.xdmf (centre lines as polylines) at close
        self.structure_xdmf_interval = 0.0  # simulated time between the samples it lists (0: all)
        self._probe_buf = {name: ([], []) for name in probe_names}
        self._probe_ds = {}
        for name in probe_names:
            g = self.f.create_group(f"probes/{name}")
            self._probe_ds[name] = (
                g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,)),
                g.create_dataset("pressure", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,)),
            )

    # ------------------------------------------------------------------ frames
    def frame(self, t: float, pos, vel, pressure, kind):
        """Write one particle frame and flush."""
        idx = len(self._frame_meta)
        g = self.frames.create_group(f"{idx:06d}")
        g.attrs["time"] = float(t)
        g.create_dataset("position", data=np.asarray(pos, dtype="f8"))
        g.create_dataset("velocity", data=np.asarray(vel, dtype="f8"))
        g.create_dataset("pressure", data=np.asarray(pressure, dtype="f8"))
        g.create_dataset("kind", data=np.asarray(kind, dtype="i1"))
        self._frame_meta.append((idx, float(t), len(pressure)))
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

    def add_structure(self, name: str, n_nodes: int, attrs=None, static: bool = False):
        """Create the resizable datasets of ``/structure/<name>`` (see the module docstring)."""
        g = self.f.create_group(f"structure/{name}")
        for k, v in (attrs or {}).items():
            g.attrs[k] = v
        shapes = {"time": (), "nodes": (n_nodes, self.dim), "tip": (self.dim,), "R": (), "theta": ()}
        if static:
            shapes["load_factor"] = ()
        ds = {k: g.create_dataset(k, shape=(0, *shp), maxshape=(None, *shp), dtype="f8",
                                  chunks=(max(1, min(1024, 65536 // max(1, int(np.prod(shp, dtype=int))))), *shp))
              for k, shp in shapes.items()}
        self._struct[name] = (ds, {k: [] for k in shapes})

    def structure(self, name: str, t: float, nodes, tip, R: float, theta: float, load_factor=None):
        """Buffer one structure sample (written at the next flush; :meth:`flush` every so often)."""
        _, buf = self._struct[name]
        buf["time"].append(float(t))
        buf["nodes"].append(np.asarray(nodes, dtype="f8"))
        buf["tip"].append(np.asarray(tip, dtype="f8"))
        buf["R"].append(float(R))
        buf["theta"].append(float(theta))
        if "load_factor" in buf:
            buf["load_factor"].append(float(load_factor))

    def _flush_structures(self):
        for ds, buf in self._struct.values():
            n = len(buf["time"])
            if not n:
                continue
            for k, d in ds.items():
                n0 = d.shape[0]
                d.resize((n0 + n, *d.shape[1:]))
                d[n0:] = np.asarray(buf[k], dtype="f8")
                buf[k].clear()

    def flush(self):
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

    def set_attr(self, key, value):
        self.f.attrs[key] = value

    def close(self, status: str, **attrs):
        """Record the final status ("completed", "diverged", "interrupted") and close."""
        if not self.f.id.valid:
            return
        self.flush()
        self.f.attrs["status"] = status
        for k, v in attrs.items():
            self.f.attrs[k] = v
        self.f.flush()
        struct_meta = {name: (ds["time"][()], ds["nodes"].shape) for name, (ds, _) in self._struct.items()}
        self.f.close()
        if self.write_xdmf:
            self._write_xdmf()
        if struct_meta and self.structure_xdmf:
            self._write_structure_xdmf(struct_meta)

    def _write_structure_xdmf(self, meta):
        """``structure.xdmf``: per structure a temporal collection of one polyline (the centre
        line, root first) per listed sample (one per ``structure_xdmf_interval`` of simulated
        time, and the last), pointing into ``/structure/<name>/nodes``."""
        h5 = self.path.name
        step = self.structure_xdmf_interval
        parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>"]
        for name, (times, (nt, nn, dim)) in meta.items():
            parts.append(f'<Grid Name="{name}" GridType="Collection" CollectionType="Temporal">')
            conn = " ".join(str(i) for i in range(nn))
            keep, nxt = [], -np.inf
            for k in range(nt):
                if step <= 0 or times[k] >= nxt - 1e-9 * step or k == nt - 1:
                    keep.append(k)
                    nxt = (math.floor(times[k] / step + 1e-9) + 1) * step if step > 0 else nxt
            for k in keep:
                parts.append(f'<Grid Name="{name}{k:06d}" GridType="Uniform"><Time Value="{float(times[k])!r}"/>'
                             f'<Topology TopologyType="Polyline" NumberOfElements="1" NodesPerElement="{nn}">'
                             f'<DataItem Dimensions="1 {nn}" NumberType="Int" Format="XML">{conn}</DataItem></Topology>'
                             f'<Geometry GeometryType="{"XY" if dim == 2 else "XYZ"}">'
                             f'<DataItem ItemType="HyperSlab" Dimensions="{nn} {dim}" Type="HyperSlab">'
                             f'<DataItem Dimensions="3 3" Format="XML">{k} 0 0 1 1 1 1 {nn} {dim}</DataItem>'
                             f'<DataItem Dimensions="{nt} {nn} {dim}" NumberType="Float" Precision="8" Format="HDF">'
                             f"{h5}:/structure/{name}/nodes</DataItem></DataItem></Geometry></Grid>")
            parts.append("</Grid>")
        parts += ["</Domain>", "</Xdmf>", ""]
        (self.folder / "structure.xdmf").write_text("\n".join(parts))

    # ------------------------------------------------------------------- xdmf
    def _write_xdmf(self):
        """A temporal collection of Polyvertex grids pointing into results.h5."""
        h5 = self.path.name
        geo = "XY" if self.dim == 2 else "XYZ"
        parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
                 '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">']
        for idx, t, n in self._frame_meta:
            base = f"{h5}:/fluid/frames/{idx:06d}"
            parts.append(f'<Grid Name="frame{idx:06d}" GridType="Uniform">')
            parts.append(f'<Time Value="{t!r}"/>')
            parts.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>')
            parts.append(f'<Geometry GeometryType="{geo}"><DataItem Dimensions="{n} {self.dim}" '
                         f'NumberType="Float" Precision="8" Format="HDF">{base}/position</DataItem></Geometry>')
            for name, typ, prec in (("pressure", "Float", 8), ("kind", "Int", 1)):
                parts.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                             f'<DataItem Dimensions="{n}" NumberType="{typ}" Precision="{prec}" Format="HDF">'
                             f"{base}/{name}</DataItem></Attribute>")
            for d, comp in enumerate("xyz"[: self.dim]):
                parts.append(
                    f'<Attribute Name="velocity_{comp}" AttributeType="Scalar" Center="Node">'
                    f'<DataItem ItemType="HyperSlab" Dimensions="{n} 1" Type="HyperSlab">'
                    f'<DataItem Dimensions="3 2" Format="XML">0 {d} 1 1 {n} 1</DataItem>'
                    f'<DataItem Dimensions="{n} {self.dim}" NumberType="Float" Precision="8" Format="HDF">'
                    f"{base}/velocity</DataItem></DataItem></Attribute>")
            parts.append("</Grid>")
        parts += ["</Grid>", "</Domain>", "</Xdmf>", ""]
        tmp = self.xdmf_path.with_suffix(".xdmf.tmp")
        tmp.write_text("\n".join(parts))
        tmp.replace(self.xdmf_path)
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
