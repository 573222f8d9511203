"""The XDMF indexes of a run for ParaView: ``results.xdmf`` (particle frames) and ``structure.xdmf``
(structure centre lines), both pointing into results.h5 (layout in :mod:`coupler.io.output`).

Both files are written for ParaView's three readers ("XDMF Reader", the legacy one the vtk wheel
also carries as vtkXdmfReader, and "Xdmf3 Reader S/T"): every topology has explicit connectivity,
vectors have three components, no geometry or attribute is a HyperSlab (the Xdmf3 readers drop or
crash on those), and every DataItem names its Format. The writer in :mod:`coupler.io.output` keeps
what they point at under ``/xdmf`` in results.h5 (connectivity, 3-component vectors, the structure
views built here from :func:`xyz`, :func:`reference_line` and :func:`bending_moment`).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np


def particles_xdmf(h5: str, frames, dim: int) -> str:
    """results.xdmf: a temporal collection of Polyvertex grids (one vertex cell per particle)
    pointing into the file ``h5``: geometry, velocity (a 3-component vector), pressure and kind.
    ``frames``: (index, time, particle count) per frame written."""
    geo = "XY" if dim == 2 else "XYZ"
    parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
             '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">']
    for idx, t, n in frames:
        base = f"{h5}:/fluid/frames/{idx:06d}"
        vel = f"{h5}:/xdmf/fluid/{idx:06d}/velocity" if dim == 2 else f"{base}/velocity"
        parts.append(f'<Grid Name="frame{idx:06d}" GridType="Uniform"><Time Value="{t!r}"/>'
                     f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">'
                     f'{h5item(f"{h5}:/xdmf/polyvertex/{n}", (n,), "Int", 4)}</Topology>'
                     f'<Geometry GeometryType="{geo}">{h5item(base + "/position", (n, dim))}</Geometry>'
                     f'<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
                     f'{h5item(vel, (n, 3), "Float", 4 if dim == 2 else 8)}</Attribute>'
                     f'<Attribute Name="pressure" AttributeType="Scalar" Center="Node">'
                     f'{h5item(base + "/pressure", (n,))}</Attribute>'
                     f'<Attribute Name="kind" AttributeType="Scalar" Center="Node">'
                     f'{h5item(base + "/kind", (n,), "Char", 1)}</Attribute></Grid>')
    parts += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    return "\n".join(parts)


def structure_xdmf(h5: str, views) -> str:
    """structure.xdmf: per structure a temporal collection of line meshes (the centre line, root
    first, one two-node segment per element), one per listed sample, with displacement (vector),
    rotation (nodes) and bending moment (elements) where present. ``views``: name -> {"listed":
    [(sample index, time, node count, field names), ...]} as the writer keeps them."""
    parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>"]
    for name, view in views.items():
        if not view["listed"]:
            continue
        parts.append(f'<Grid Name="{name}" GridType="Collection" CollectionType="Temporal">')
        for k, t, nn, fields in view["listed"]:
            base = f"{h5}:/xdmf/structure/{name}/{k:06d}"
            conn = " ".join(f"{i} {i + 1}" for i in range(nn - 1))
            parts.append(f'<Grid Name="{name}{k:06d}" GridType="Uniform"><Time Value="{t!r}"/>'
                         f'<Topology TopologyType="Polyline" NumberOfElements="{nn - 1}" NodesPerElement="2">'
                         f'<DataItem Dimensions="{nn - 1} 2" NumberType="Int" Precision="4" Format="XML">{conn}'
                         f'</DataItem></Topology>'
                         f'<Geometry GeometryType="XYZ">{h5item(base + "/points", (nn, 3))}</Geometry>'
                         f'<Attribute Name="displacement" AttributeType="Vector" Center="Node">'
                         f'{h5item(base + "/displacement", (nn, 3))}</Attribute>')
            if "rotation" in fields:
                parts.append(f'<Attribute Name="rotation" AttributeType="Scalar" Center="Node">'
                             f'{h5item(base + "/rotation", (nn,))}</Attribute>')
            if "bending_moment" in fields:
                parts.append(f'<Attribute Name="bending_moment" AttributeType="Scalar" Center="Cell">'
                             f'{h5item(base + "/bending_moment", (nn - 1,))}</Attribute>')
            parts.append("</Grid>")
        parts.append("</Grid>")
    parts += ["</Domain>", "</Xdmf>", ""]
    return "\n".join(parts)


def h5item(path: str, shape, number: str = "Float", precision: int = 8) -> str:
    """A DataItem of the dataset ``file.h5:/path`` (Format="HDF")."""
    dims = " ".join(str(int(d)) for d in shape)
    return f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="{precision}" Format="HDF">{path}</DataItem>'


def replace_text(path: Path, text: str):
    """Write ``text`` to ``path`` through a temporary file and a rename (a reader never sees half)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as exc:  # an index only (rebuilt at the next rewrite): never stops the run
        tmp.unlink(missing_ok=True)
        logging.getLogger("mpsfem").warning("cannot write %s: %s", path.name, exc)


def xyz(a) -> np.ndarray:
    """(n, 2) or (n, 3) -> (n, 3) float64 with z = 0 for 2D."""
    a = np.asarray(a, dtype="f8")
    if a.shape[-1] == 3:
        return a.copy()
    out = np.zeros(a.shape[:-1] + (3,))
    out[..., : a.shape[-1]] = a
    return out


def reference_line(attrs, n_nodes: int):
    """The straight centre line ``root + s direction``, s = 0 .. length (None without the attrs)."""
    if not all(k in attrs for k in ("root", "direction", "length")):
        return None
    root, d = np.asarray(attrs["root"], float), np.asarray(attrs["direction"], float)
    d = d / np.linalg.norm(d)
    return root + np.linspace(0.0, float(attrs["length"]), n_nodes)[:, None] * d


def bending_moment(rotation, EI: float, length: float) -> np.ndarray:
    """Element-mean bending moment ``M_e = EI (theta_{e+1} - theta_e) / l_e`` [N m per unit width]
    of a beam of ``len(rotation) - 1`` equal elements: the mean of ``EI kappa`` over an element
    whose end rotations are theta_e, theta_{e+1} (Hermite and co-rotational beams alike, since the
    chord rotation cancels in the difference). Works on (..., nn) arrays."""
    rot = np.asarray(rotation, dtype="f8")
    le = length / (rot.shape[-1] - 1)
    return EI * np.diff(rot, axis=-1) / le
