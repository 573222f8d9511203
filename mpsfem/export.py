"""``mpsfem export DIR --vtk --csv``: one run's results.h5 as VTK files and CSV tables.

``--vtk`` writes into ``DIR/export/vtk/`` (or ``--out``):

* ``particles/frame_NNNNNN.vtp``: one VTK XML PolyData file per particle frame, a vertex cell per
  particle, point data ``velocity`` (3 components, z = 0 in 2D), ``pressure`` and ``kind``
  (0 fluid, 1 wall, 2 dummy, 3 structure surface), and ``particles.pvd``, the time index
  ParaView opens as one time series;
* ``structures/<name>_NNNNNN.vtp``: each structure's centre line (root first, one line cell per
  element) per sample, with point data ``displacement`` (from the straight beam; 3 components)
  and, where the model has them, ``rotation`` [rad] and the element-mean ``bending_moment``
  [N m per unit width] as cell data; ``<name>.pvd`` indexes them. As in structure.xdmf, one
  sample per ``scene.output_interval`` of simulated time and the last are written (every
  sample of a static run).

``--csv`` writes into ``DIR/export/csv/``:

* ``probes.csv``: time and one column per probe (pressure [Pa]);
* ``tip_<name>.csv``: time, tip displacement, root-to-tip distance R and angle theta
  (and load_factor for static runs), every saved sample;
* ``coupling_windows.csv``: one row per coupling window (coupled runs).

The data arrays are base64 "binary" (inline) in little-endian float64 / int32 / int8, which
every VTK XML reader reads; the file is read without HDF5 locking, so a run still in progress
can be exported (what has been flushed so far).
"""
from __future__ import annotations

import base64
import csv
import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from mpsfem.results import (ResultsError, frame_index, open_results, probe_data, results_path, scene_from,
                                 structure_series)
from coupler.io.xdmf import bending_moment, reference_line, xyz


class ExportError(Exception):
    """Bad input of ``mpsfem export`` (printed in one line, exit code 2)."""


# --------------------------------------------------------------------------- VTK XML
_VTK_TYPES = {np.dtype("<f8"): "Float64", np.dtype("<i4"): "Int32", np.dtype("<i8"): "Int64",
              np.dtype("<i1"): "Int8", np.dtype("<u1"): "UInt8"}


def _data_array(name: str, values, ncomp: int = 1) -> str:
    a = np.ascontiguousarray(values)
    a = a.astype(a.dtype.newbyteorder("<"), copy=False)
    raw = a.tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return (f'<DataArray type="{_VTK_TYPES[a.dtype]}" Name={quoteattr(name)} NumberOfComponents="{ncomp}" '
            f'format="binary">{payload}</DataArray>')


def write_vtp(path, points, cells: str, connectivity, offsets, point_data=None, cell_data=None):
    """A VTK XML PolyData file: ``points`` (n x 3), cells of kind ``cells`` ("Verts" or "Lines")
    given by ``connectivity`` and ``offsets`` (VTK's end offsets), point and cell data as
    ``{name: array}`` (2D arrays are vectors)."""
    n, nc = len(points), len(offsets)
    counts = {c: 0 for c in ("Verts", "Lines")}
    counts[cells] = nc

    def block(tag, data):
        if not data:
            return f"<{tag}/>"
        items = [_data_array(k, v, 1 if np.ndim(v) == 1 else np.shape(v)[1]) for k, v in data.items()]
        return f"<{tag}>" + "".join(items) + f"</{tag}>"

    parts = ['<?xml version="1.0"?>',
             '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
             f'<PolyData><Piece NumberOfPoints="{n}" NumberOfVerts="{counts["Verts"]}" '
             f'NumberOfLines="{counts["Lines"]}" NumberOfStrips="0" NumberOfPolys="0">',
             block("PointData", point_data), block("CellData", cell_data),
             "<Points>" + _data_array("Points", np.asarray(points, dtype="<f8"), 3) + "</Points>"]
    for c in ("Verts", "Lines"):
        if c == cells:
            parts.append(f"<{c}>" + _data_array("connectivity", np.asarray(connectivity, dtype="<i4"))
                         + _data_array("offsets", np.asarray(offsets, dtype="<i4")) + f"</{c}>")
    parts += ["</Piece></PolyData>", "</VTKFile>", ""]
    Path(path).write_text("\n".join(parts))


def write_pvd(path, entries):
    """A ParaView collection: ``entries`` of (time, file relative to the .pvd)."""
    rows = "\n".join(f'<DataSet timestep="{t!r}" part="0" file={quoteattr(str(f))}/>' for t, f in entries)
    Path(path).write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0">\n<Collection>\n'
                          f"{rows}\n</Collection>\n</VTKFile>\n")


# --------------------------------------------------------------------------- reading
def _open(target):
    try:
        h5 = results_path(target)
        return h5, open_results(h5)
    except ResultsError as exc:
        raise ExportError(str(exc)) from None


def _listed(times, step: float):
    """Indices of the samples one per ``step`` of simulated time, and the last (all if step <= 0)."""
    keep, nxt = [], -math.inf
    for k, t in enumerate(times):
        if step <= 0 or t >= nxt - 1e-9 * step:
            keep.append(k)
            if step > 0:
                nxt = (math.floor(t / step + 1e-9) + 1) * step
    if len(times) and (not keep or keep[-1] != len(times) - 1):
        keep.append(len(times) - 1)
    return keep


# --------------------------------------------------------------------------- exports
def export_vtk(f, sc: dict, out: Path) -> list:
    files = []
    index = frame_index(f)
    if index:
        pdir = out / "particles"
        pdir.mkdir(parents=True, exist_ok=True)
        entries = []
        for k, (t, name) in enumerate(index):
            g = f["fluid/frames"][name]
            pos, vel = g["position"][()], g["velocity"][()]
            n = len(pos)
            path = pdir / f"frame_{k:06d}.vtp"
            write_vtp(path, xyz(pos), "Verts", np.arange(n), np.arange(1, n + 1),
                      {"velocity": xyz(vel), "pressure": g["pressure"][()].astype("<f8"),
                       "kind": g["kind"][()].astype("<i1")})
            entries.append((t, f"particles/{path.name}"))
        write_pvd(out / "particles.pvd", entries)
        files += [out / "particles.pvd", pdir]
    structs = structure_series(f)
    step = 0.0 if sc.get("structure", {}).get("static") else float(sc.get("scene", {}).get("output_interval", 0.0))
    for name, d in structs.items():
        g = f[f"structure/{name}"]
        attrs = dict(g.attrs)
        nt, nn = d["nodes"].shape[:2]
        rot = g["rotation"][:nt] if "rotation" in g else None
        ref = reference_line(attrs, nn)
        ref = d["nodes"][0] if ref is None else ref
        sdir = out / "structures"
        sdir.mkdir(parents=True, exist_ok=True)
        entries = []
        seg = np.column_stack([np.arange(nn - 1), np.arange(1, nn)]).ravel()
        for k in _listed(d["time"], step):
            pts = xyz(d["nodes"][k])
            pdata = {"displacement": pts - xyz(ref)}
            cdata = {}
            if rot is not None:
                pdata["rotation"] = rot[k]
                if "EI" in attrs and "length" in attrs:
                    cdata["bending_moment"] = bending_moment(rot[k], float(attrs["EI"]), float(attrs["length"]))
            path = sdir / f"{name}_{k:06d}.vtp"
            write_vtp(path, pts, "Lines", seg, 2 * np.arange(1, nn), pdata, cdata)
            entries.append((float(d["time"][k]), f"structures/{path.name}"))
        write_pvd(out / f"{name}.pvd", entries)
        files.append(out / f"{name}.pvd")
    return files


def _write_csv(path, header, columns):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in zip(*columns):
            w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else int(v) for v in row])
    return path


def export_csv(f, out: Path) -> list:
    from coupler.schemes.records import WindowRecord

    out.mkdir(parents=True, exist_ok=True)
    files = []
    probes = probe_data(f)
    if probes:
        names = list(probes)
        n = min(len(probes[k][0]) for k in names)
        t0 = probes[names[0]][0][:n]
        if all(np.array_equal(probes[k][0][:n], t0) for k in names):
            files.append(_write_csv(out / "probes.csv", ["time [s]"] + [f"{k} pressure [Pa]" for k in names],
                                    [t0] + [probes[k][1][:n] for k in names]))
        else:  # probes sampled at different times: one file each
            for k in names:
                t, p = probes[k]
                files.append(_write_csv(out / f"probe_{k}.csv", ["time [s]", f"{k} pressure [Pa]"], [t, p]))
    for name, d in structure_series(f).items():
        dim = d["tip"].shape[1]
        header = ["time [s]"] + [f"tip {c} displacement [m]" for c in "xyz"[:dim]] + ["R [m]", "theta [deg]"]
        cols = [d["time"]] + [d["tip"][:, i] for i in range(dim)] + [d["R"], d["theta"]]
        if "load_factor" in d:
            header.append("load_factor")
            cols.append(d["load_factor"])
        files.append(_write_csv(out / f"tip_{name}.csv", header, cols))
    g = f.get("coupling/windows")
    if g is not None and "window" in g:
        names = [k for k in WindowRecord.fields(3 if "force_fluid_z" in g else 2) if k in g]
        n = min(g[k].shape[0] for k in names)
        files.append(_write_csv(out / "coupling_windows.csv", names, [g[k][:n] for k in names]))
    return files


def export_run(target, vtk: bool = True, csv_: bool = True, out=None):
    """Export one run (see the module docstring); returns (files written, notes)."""
    h5, f = _open(target)
    root = Path(out) if out else h5.parent / "export"
    files, notes = [], []
    try:
        if f.attrs.get("status", "") == "running":
            notes.append("the run is still in progress: exported what has been written so far")
        sc = scene_from(f)
        if vtk:
            got = export_vtk(f, sc, root / "vtk")
            if not got:
                notes.append("no particle frames or structure samples to write as VTK")
            files += got
        if csv_:
            got = export_csv(f, root / "csv")
            if not got:
                notes.append("no probes, structures or coupling windows to write as CSV")
            files += got
    finally:
        f.close()
    return files, notes
