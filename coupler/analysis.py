"""Post-processing of results.h5: surge fronts, probe statistics, reference data."""
from __future__ import annotations

import csv
from importlib import resources
import io
import tomllib

import h5py
import numpy as np
from scipy.spatial import cKDTree

from .output import read_frames


def scene_of(path) -> dict:
    """The resolved scene stored in a results.h5."""
    with h5py.File(path, "r") as f:
        return tomllib.loads(f.attrs["scene"])


def surge_front(pos, kind, spacing, floor, wall_x, min_neighbours=2):
    """Leading edge of the fluid on the floor, measured from the back wall.

    The front is the largest x of a fluid particle within 3 spacings of the
    floor that has at least ``min_neighbours`` fluid neighbours within 1.5
    spacings (isolated splash particles do not count), plus half a spacing
    (the particle's own extent).
    """
    fl = pos[kind == 0]
    low = fl[fl[:, -1] < floor + 3 * spacing]
    if len(low) == 0:
        return float("nan")
    tree = cKDTree(fl)
    counts = np.array([len(n) - 1 for n in tree.query_ball_point(low, 1.5 * spacing)])
    ok = low[counts >= min_neighbours]
    if len(ok) == 0:
        return float("nan")
    return float(ok[:, 0].max() + 0.5 * spacing - wall_x)


def front_history(path):
    """(t, z) of the surge front of every frame of a dam-break run."""
    sc = scene_of(path)
    l0 = sc["fluid"]["spacing"]
    lo = sc["tank"]["interior"][0]
    ts, zs = [], []
    for t, fr in read_frames(path):
        ts.append(t)
        zs.append(surge_front(fr["position"], fr["kind"], l0, lo[-1], lo[0]))
    return np.array(ts), np.array(zs)


def probe_series(path, name):
    with h5py.File(path, "r") as f:
        g = f[f"probes/{name}"]
        return g["time"][()], g["pressure"][()]


def reference_csv(name):
    """Rows of a reference data file shipped in coupler/reference (comment lines skipped)."""
    text = (resources.files("coupler") / "reference" / name).read_text()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    delim = "\t" if name.endswith(".tsv") else ","
    return list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delim))


def martin_moyce():
    """{set label: (T, Z)} of Martin & Moyce (1952), n^2 = 2."""
    out = {}
    for row in reference_csv("martin_moyce_1952.csv"):
        out.setdefault(row[0], ([], []))
        out[row[0]][0].append(float(row[1]))
        out[row[0]][1].append(float(row[2]))
    return {k: (np.array(t), np.array(z)) for k, (t, z) in out.items()}


def koshizuka_oka():
    rows = reference_csv("koshizuka_oka_1996.csv")[1:]
    return np.array([[float(a), float(b)] for a, b in rows]).T
