"""Validation cases of ``mpsfem verify``: each returns rows of reference against computed.

A row is {"case", "quantity", "reference", "computed", "error", "tolerance", "pass"}
with ``error`` relative (or absolute where the reference is 0, then said in the
quantity). Cases run the built-in scenes at their default resolution in a
temporary folder, so ``mpsfem verify`` measures exactly what users run.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np


def row(case, quantity, reference, computed, tolerance, relative=True):
    reference = float(reference)
    computed = float(computed)
    if relative and reference != 0:
        err = abs(computed - reference) / abs(reference)
    else:
        err = abs(computed - reference)
    ok = bool(math.isfinite(err) and err <= tolerance)
    return {"case": case, "quantity": quantity, "reference": reference, "computed": computed,
            "error": err, "tolerance": float(tolerance), "pass": ok}


def _run_scene(name, overrides=()):
    from .fluid_run import run_fluid
    from .scene import load_scene

    sc = load_scene(name, overrides)
    out = Path(tempfile.mkdtemp(prefix=f"mpsfem-verify-{name}-"))
    res = run_fluid(sc, out, quiet=True)
    return sc, out / "results.h5", res


# --------------------------------------------------------------------------- fluid cases
def case_operators():
    """Gradient of a linear field, divergence of a linear velocity, Laplacian of a quadratic, on the lattice."""
    from fluid_mps import operators as ops
    from fluid_mps.geometry import lattice_in_box
    from fluid_mps.kernel import lattice_reference
    from fluid_mps.neighbors import CellGrid, neighbour_table

    l0, re = 0.01, 0.021
    pos = lattice_in_box([0, 0], [0.2, 0.2], l0)
    ref = lattice_reference(l0, re, 2)
    grid = CellGrid(pos.min(0) - l0, pos.max(0) + l0, re)
    nbr, count, _ = neighbour_table(pos, grid, re)
    kind = np.zeros(len(pos), np.int8)
    inner = np.all((pos > 0.05) & (pos < 0.15), axis=1)
    a = np.array([3.0, -2.0])
    phi = pos @ a + 1.0
    grad = ops.pressure_gradient(pos, phi, nbr, count, re, ref.n0, kind, False)
    vel = np.stack([2.0 * pos[:, 0], -0.5 * pos[:, 1]], axis=1)  # div = 1.5
    div = ops.divergence(pos, vel, nbr, count, re, ref.n0)
    quad = np.stack([pos[:, 0] ** 2 + pos[:, 1] ** 2, np.zeros(len(pos))], axis=1)  # lap = 4
    lap = ops.velocity_laplacian(pos, quad, nbr, count, re, ref.n0, ref.lam, kind)[:, 0]
    nd = ops.number_density(pos, nbr, count, re)
    rows = [
        row("operators", "gradient of 3x - 2y + 1, x-component (eq. 3)", 3.0, np.max(np.abs(grad[inner, 0] - 3)) + 3, 1e-9),
        row("operators", "gradient of 3x - 2y + 1, y-component (eq. 3)", -2.0, -2 - np.max(np.abs(grad[inner, 1] + 2)), 1e-9),
        row("operators", "divergence of (2x, -y/2) (eq. 4)", 1.5, 1.5 + np.max(np.abs(div[inner] - 1.5)), 1e-9),
        row("operators", "Laplacian of x^2 + y^2 (eqs. 5-6)", 4.0, 4 + np.max(np.abs(lap[inner] - 4)), 1e-9),
        row("operators", "interior number density / n0 (eq. 7)", 1.0, np.max(nd[inner]) / ref.n0, 1e-12),
        row("operators", "n0 at re = 2.1 l0 (FINDINGS: 4.916)", 4.916, ref.n0, 1e-3),
        row("operators", "lambda / l0^2 at re = 2.1 l0 (FINDINGS: 1.416)", 1.416, ref.lam / l0 ** 2, 1e-3),
    ]
    return rows


def case_hydrostatic():
    """Still tank: bottom pressure (mean over 0.1 s after t = 1 s) against rho g h; nothing leaves the tank."""
    sc, path, res = _run_scene("hydrostatic", ["scene.t_end=1.1", "output.frames=false"])
    from .analysis import probe_series

    t, p = probe_series(path, "bottom")
    sel = (t >= 1.0) & (t <= 1.1)
    fl = sc["fluid"]
    h = sc["fluid"]["regions"][0]["box"][1][1] - sc["tank"]["interior"][0][1]
    ref = fl["density"] * abs(fl["gravity"][1]) * h
    import h5py

    with h5py.File(path, "r") as f:
        removed = int(f.attrs["removed_particles"])
    return [
        row("hydrostatic", f"bottom pressure [Pa], mean over t in [1.0, 1.1] s (status {res.status})", ref,
            p[sel].mean() if sel.any() else float("nan"), 0.02),
        row("hydrostatic", "particles that left the tank (absolute)", 0, removed, 0, relative=False),
    ]


def _front_rows(case, scene, ref_sets, overrides=()):
    from .analysis import front_history

    sc, path, res = _run_scene(scene, overrides)
    a = sc["fluid"]["regions"][0]["box"][1][0] - sc["tank"]["interior"][0][0]
    g = abs(sc["fluid"]["gravity"][-1])
    t, z = front_history(path)
    T = t * math.sqrt(2 * g / a)
    Z = z / a
    rows = []
    for label, (tr, zr) in ref_sets.items():
        sel = (tr >= 1.5) & (tr <= 3.5)
        zs = np.interp(tr[sel], T, Z)
        err = np.abs(zs - zr[sel]) / zr[sel]
        k = int(np.argmax(err))
        rows.append(row(case, f"front Z = z/a at T = {tr[sel][k]:.2f}, worst of T in [1.5, 3.5] ({label})",
                        zr[sel][k], zs[k], 0.20))
        slope_ref = np.polyfit(tr[sel], zr[sel], 1)[0]
        slope_sim = np.polyfit(tr[sel], zs, 1)[0]
        rows.append(row(case, f"front speed dZ/dT over T in [1.5, 3.5] ({label})", slope_ref, slope_sim, 0.10))
    return rows


def case_dam_break():
    """Martin & Moyce (1952) surge front, position and speed for T in [1.5, 3.5]."""
    from .analysis import martin_moyce

    return _front_rows("dam_break", "dam_break", martin_moyce())


def case_dam_break_ko():
    """Koshizuka & Oka (1996) leading edge, position and speed for T in [1.5, 3.5]."""
    from .analysis import koshizuka_oka

    T, Z = koshizuka_oka()
    return _front_rows("dam_break_ko", "dam_break_ko", {"K&O 1996": (T, Z)})


CASES = {
    "operators": (case_operators, "MPS models on the initial lattice (exact for linear / quadratic fields)"),
    "hydrostatic": (case_hydrostatic, "still tank: bottom pressure vs rho g h, no particle lost"),
    "dam_break": (case_dam_break, "Martin & Moyce (1952) surge front"),
    "dam_break_ko": (case_dam_break_ko, "Koshizuka & Oka (1996) leading edge"),
}


def run_cases(names):
    rows = []
    for name in names:
        rows += CASES[name][0]()
    return rows


def table(rows) -> str:
    head = ("case", "quantity", "reference", "computed", "error", "tolerance", "pass")
    body = [(r["case"], r["quantity"], f"{r['reference']:.6g}", f"{r['computed']:.6g}", f"{r['error']:.3g}",
             f"{r['tolerance']:.3g}", "yes" if r["pass"] else "NO") for r in rows]
    widths = [max(len(head[i]), *(len(b[i]) for b in body)) if body else len(head[i]) for i in range(len(head))]
    fmt = "  ".join(f"{{:{'<' if i < 2 else '>'}{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*b) for b in body]
    passed = sum(r["pass"] for r in rows)
    lines.append(f"{passed} passed, {len(rows) - passed} failed")
    return "\n".join(lines)
