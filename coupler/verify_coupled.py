"""Coupled validation case of ``mpsfem verify``: Walhorn et al. (2005) elastic obstacle.

The built-in scene ``walhorn_obstacle`` runs coupled (serial-explicit, one process) and the
horizontal displacement of the obstacle's top-left corner (the point the references report)
is compared with the band of the two reference solutions (Meduri et al. 2017, Ryzhakov et al.
2010), which differ by about 20 % at the first peak: the first peak passes when it lies inside
the band (the band is the tolerance), its time when it is within 5 % of the references' common
peak time.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path
import tempfile

import numpy as np


def walhorn_reference():
    path = resources.files("coupler") / "reference" / "walhorn2005_meduri_ryzhakov.tsv"
    data = np.loadtxt(str(path), comments="#", skiprows=4)
    return data[:, 0], data[:, 1], data[:, 2]


def top_left_corner(nodes, thickness):
    """Horizontal displacement history of the free end's left corner (nt,) from the nodes (nt, nn, 2).

    The corner lies half a thickness from the last node along the end section's normal, taken
    from the chord of the last element (direction turned +90 degrees: the left face).
    """
    X = np.asarray(nodes, float)
    d = X[:, -1] - X[:, -2]
    phi = np.arctan2(d[:, 1], d[:, 0])
    corner = X[:, -1] + 0.5 * thickness * np.stack([-np.sin(phi), np.cos(phi)], axis=1)
    return corner[:, 0] - corner[0, 0]


def case_walhorn_obstacle(overrides=()):
    """Walhorn et al. (2005) dam break on an elastic obstacle, coupled: first displacement peak vs the Meduri/Ryzhakov band."""
    import h5py

    from .coupled_run import run_coupled
    from .scene import load_scene
    from .verify import row

    sc = load_scene("walhorn_obstacle", overrides)
    out = Path(tempfile.mkdtemp(prefix="mpsfem-verify-walhorn-"))
    res = run_coupled(sc, out, quiet=True)
    case = "walhorn_obstacle"
    if res.status != "completed":
        return [row(case, f"run status ({res.message})", 1.0, 0.0, 0.0)]
    with h5py.File(out / "results.h5") as f:
        t = f["structure/obstacle/time"][()]
        dx = top_left_corner(f["structure/obstacle/nodes"][()], sc["structures"][0]["thickness"])
    tr, med, ryz = walhorn_reference()
    sel = tr <= t[-1] + 1e-9
    p_med, p_ryz = med[sel].max(), ryz[sel].max()
    lo, hi = min(p_med, p_ryz), max(p_med, p_ryz)
    # the first peak: the largest displacement of the run (t_end = 0.4 s ends before the second)
    peak = float(dx.max())
    mid = 0.5 * (lo + hi)
    t_ref = 0.5 * (tr[sel][med[sel].argmax()] + tr[sel][ryz[sel].argmax()])
    rows = [row(case, f"first peak of the top-left corner's dx [m] (inside the band {lo:.4f}-{hi:.4f})", mid, peak,
                0.5 * (hi - lo), relative=False),
            row(case, "time of the first peak [s]", t_ref, float(t[dx.argmax()]), 0.05)]
    # mean distance from the band over the reference's time range up to t_end
    band_lo = np.minimum(np.interp(t, tr, med), np.interp(t, tr, ryz))
    band_hi = np.maximum(np.interp(t, tr, med), np.interp(t, tr, ryz))
    outside = np.maximum(band_lo - dx, 0.0) + np.maximum(dx - band_hi, 0.0)
    rows.append(row(case, "mean distance outside the band / peak of the band (absolute)", 0.0,
                    float(outside.mean() / hi), 0.3, relative=False))
    return rows


COUPLED_CASES = {
    "walhorn_obstacle": (case_walhorn_obstacle, "Walhorn et al. (2005) elastic obstacle, coupled: displacement vs Meduri/Ryzhakov band"),
}
