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

from mpsfem.analysis import crossing_frequency, front_history, martin_moyce, probe_series
from mpsfem.verify_row import row




def _run_scene(name, overrides=()):
    from coupler.runs.fluid import run_fluid
    from mpsfem.scene import load_scene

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
        row("operators", "gradient of 3x - 2y + 1, x-component (eq. 3)", 3.0,
            np.max(np.abs(grad[inner, 0] - 3)) + 3, 1e-9),
        row("operators", "gradient of 3x - 2y + 1, y-component (eq. 3)", -2.0,
            -2 - np.max(np.abs(grad[inner, 1] + 2)), 1e-9),
        row("operators", "divergence of (2x, -y/2) (eq. 4)", 1.5, 1.5 + np.max(np.abs(div[inner] - 1.5)), 1e-9),
        row("operators", "Laplacian of x^2 + y^2 (eqs. 5-6)", 4.0, 4 + np.max(np.abs(lap[inner] - 4)), 1e-9),
        row("operators", "interior number density / n0 (eq. 7)", 1.0, np.max(nd[inner]) / ref.n0, 1e-12),
        row("operators", "n0 at re = 2.1 l0 (docs/method.md: 4.916)", 4.916, ref.n0, 1e-3),
        row("operators", "lambda / l0^2 at re = 2.1 l0 (docs/method.md: 1.416)", 1.416, ref.lam / l0 ** 2, 1e-3),
    ]
    return rows


def case_hydrostatic():
    """Still tank: bottom pressure (mean over 0.1 s after t = 1 s) against rho g h; nothing leaves the tank."""
    return _hydrostatic_rows("hydrostatic", "hydrostatic")


def case_hydrostatic_3d():
    """3D still tank (0.3 m deep, 0.3 m x 0.3 m, l0 = 0.02 m): bottom pressure against rho g h; nothing lost."""
    return _hydrostatic_rows("hydrostatic_3d", "hydrostatic_3d")


def _hydrostatic_rows(case, scene):
    sc, path, res = _run_scene(scene, ["scene.t_end=1.1", "output.frames=false"])
    t, p = probe_series(path, "bottom")
    sel = (t >= 1.0) & (t <= 1.1)
    fl = sc["fluid"]
    h = sc["fluid"]["regions"][0]["box"][1][-1] - sc["tank"]["interior"][0][-1]  # the last axis is vertical
    ref = fl["density"] * abs(fl["gravity"][-1]) * h
    import h5py

    with h5py.File(path, "r") as f:
        removed = int(f.attrs["removed_particles"])
    return [
        row(case, f"bottom pressure [Pa], mean over t in [1.0, 1.1] s (status {res.status})", ref,
            p[sel].mean() if sel.any() else float("nan"), 0.02),
        row(case, "particles that left the tank (absolute)", 0, removed, 0, relative=False),
    ]


def _front(scene, overrides=()):
    """(scene, T, Z, T at which the front reaches the far wall) of a dam-break run."""
    sc, path, res = _run_scene(scene, overrides)
    a = sc["fluid"]["regions"][0]["box"][1][0] - sc["tank"]["interior"][0][0]
    g = abs(sc["fluid"]["gravity"][-1])
    t, z = front_history(path)
    T = t * math.sqrt(2 * g / a)
    Z = z / a
    # once the front reaches the opposite wall it no longer measures the surge: stop comparing there
    z_wall = (sc["tank"]["interior"][1][0] - sc["tank"]["interior"][0][0]) / a
    hit = np.flatnonzero(Z >= z_wall - 1.5 * sc["fluid"]["spacing"] / a)
    return sc, T, Z, (T[hit[0]] if len(hit) else np.inf)


def _front_rows(case, scene, ref_sets, overrides=(), front=None):
    _, T, Z, t_hit = front or _front(scene, overrides)
    rows = []
    for label, (tr, zr) in ref_sets.items():
        sel = (tr >= 1.5) & (tr <= min(3.5, t_hit))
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
    return _front_rows("dam_break", "dam_break", martin_moyce())


def case_dam_break_ko():
    """Koshizuka & Oka (1996) geometry (0.146 m column, 0.584 m tank): front against Martin & Moyce.

    Z(T) is scale-free, so the K&O column is held to the same measured data as
    ``dam_break``. The K&O curve shipped in coupler/reference (of unstated
    provenance) has a front speed of 0.94 over T in [1.5, 2.7], 30 % below both
    Martin & Moyce sets (1.37), so it cannot serve as a pass/fail reference
    together with them; docs/validation.md lists the comparison with it.
    """
    return _front_rows("dam_break_ko", "dam_break_ko", martin_moyce())


DAM_BREAK_3D_SPACING = 0.02  # the fast case (CI); `mpsfem verify dam_break_3d_fine` runs the scene's 0.01 m


def case_dam_break_3d(spacing=DAM_BREAK_3D_SPACING, case="dam_break_3d"):
    """The column of dam_break across the full width (0.1 m) of a narrow tank, frictionless walls
    (fluid.viscosity = 0: the walls act on the fluid through the pressure only), against the 2D
    scene at the same spacing and viscosity (front Z(T) within 3 % for T in [1.5, 3.5]) and, as
    ``dam_break``, against Martin & Moyce (1952)."""
    over = [f"fluid.spacing={spacing}", "fluid.viscosity=0.0"]
    sc3, T3, Z3, hit3 = front3 = _front("dam_break_3d", over)
    _, T2, Z2, hit2 = _front("dam_break", over)
    sel = (T2 >= 1.5) & (T2 <= min(3.5, hit2, hit3))
    z3 = np.interp(T2[sel], T3, Z3)
    err = np.abs(z3 - Z2[sel]) / Z2[sel]
    k = int(np.argmax(err))
    rows = [row(case, f"front Z = z/a at T = {T2[sel][k]:.2f}, worst of T in [1.5, 3.5], 3D across the width "
                f"vs 2D, both at l0 = {spacing:g} m", Z2[sel][k], z3[k], 0.03)]
    mm3 = _front_rows(case, "dam_break_3d", martin_moyce(), front=front3)
    mm2 = _front_rows(case, "dam_break", martin_moyce(), front=(None, T2, Z2, hit2))
    worst3, worst2 = (max(r["error"] for r in mm[::2]) for mm in (mm3, mm2))
    as_2d = row(case, "worst front error vs Martin & Moyce: 3D (computed) at most 0.03 above 2D (reference), same l0",
                worst2, worst3, 0.03, relative=False)
    as_2d["error"] = max(0.0, worst3 - worst2)
    as_2d["pass"] = bool(as_2d["error"] <= 0.03)
    return rows + mm3 + [as_2d]


def case_dam_break_3d_fine():
    """dam_break_3d at the scene's own spacing, 0.01 m (about 8000 fluid, 63000 particles; minutes)."""
    return case_dam_break_3d(0.01, "dam_break_3d_fine")


def case_operators_3d():
    """Gradient, divergence and Laplacian of linear / quadratic fields on the cubic lattice (3D), exact to
    round-off as in 2D; the interior number density equals n0."""
    from fluid_mps import operators as ops
    from fluid_mps.geometry import lattice_in_box
    from fluid_mps.kernel import lattice_reference
    from fluid_mps.neighbors import CellGrid, neighbour_table

    l0, re = 0.02, 0.042
    pos = lattice_in_box([0, 0, 0], [0.2, 0.2, 0.2], l0)
    ref = lattice_reference(l0, re, 3)
    grid = CellGrid(pos.min(0) - l0, pos.max(0) + l0, re)
    nbr, count, _ = neighbour_table(pos, grid, re)
    kind = np.zeros(len(pos), np.int8)
    inner = np.all((pos > 0.05) & (pos < 0.15), axis=1)
    a = np.array([3.0, -2.0, 0.5])
    grad = ops.pressure_gradient(pos, pos @ a + 1.0, nbr, count, re, ref.n0, kind, False)
    vel = pos * np.array([2.0, -0.5, 1.0])  # div = 2.5
    div = ops.divergence(pos, vel, nbr, count, re, ref.n0)
    quad = np.zeros_like(pos)
    quad[:, 0] = (pos ** 2).sum(1)  # lap = 6
    lap = ops.velocity_laplacian(pos, quad, nbr, count, re, ref.n0, ref.lam, kind)[:, 0]
    nd = ops.number_density(pos, nbr, count, re)
    rows = [row("operators_3d", f"gradient of 3x - 2y + z/2 + 1, {c}-component (eq. 3)", a[d],
                a[d] + np.max(np.abs(grad[inner, d] - a[d])), 1e-9) for d, c in enumerate("xyz")]
    return rows + [
        row("operators_3d", "divergence of (2x, -y/2, z) (eq. 4)", 2.5, 2.5 + np.max(np.abs(div[inner] - 2.5)), 1e-9),
        row("operators_3d", "Laplacian of x^2 + y^2 + z^2 (eqs. 5-6)", 6.0, 6 + np.max(np.abs(lap[inner] - 6)), 1e-9),
        row("operators_3d", "interior number density / n0 (eq. 7)", 1.0, np.max(nd[inner]) / ref.n0, 1e-12),
    ]


# --------------------------------------------------------------------------- Kleefsman et al. (2005)
# Measured MARIN series (mpsfem/reference/kleefsman2005_marin.csv). Arrival levels: a front counts as
# arrived at a height gauge when it reads KLEEFSMAN_FRONT_LEVEL (one particle at the coarse 0.05 m spacing,
# two at 0.025 m), at P1 when it reads KLEEFSMAN_IMPACT_LEVEL (the record's noise is about 20 Pa rms).
KLEEFSMAN_FRONT_LEVEL = 0.05   # m
KLEEFSMAN_IMPACT_LEVEL = 1000.0  # Pa
KLEEFSMAN_DEPTH = 0.55  # m, the initial water depth: the scale of the height errors


def kleefsman_rows(case, path, t_end, plateau, tol):
    """Rows of a kleefsman_box_3d run (results.h5 at ``path``, run to ``t_end``) against the MARIN record.

    Heights are read from the particle frames (mpsfem.analysis.gauge_height: the top of the water
    column standing on the floor within one spacing of the gauge line). Compared, each with its own
    tolerance in ``tol``:

    - "H4", "H2": the mean absolute height difference over t in [0, t_end] at H4 (x = 2.638 m, in the
      reservoir) and H2 (x = 0.992 m, between the gate and the box), over the initial depth 0.55 m
      (absolute);
    - "H3 arrival", "H2 arrival": the arrival of the front at H3 (x = 1.488 m) and H2, the first time the
      height reaches 0.05 m (linear interpolation between frames; absolute, in s);
    - "P1 arrival": the arrival of the impact at P1 (box face, z = 0.021 m), the first time it reads
      1000 Pa (absolute, in s);
    - "P1", "P2": the mean pressure of P1 and P2 over the window ``plateau`` after the impact (relative),
      not the peak, which depends on the sensor's size and the sampling.

    The record's time zero is the start of the record, about the gate release; the gate's opening
    time is not modelled (the column is released at once).
    """
    from mpsfem import analysis as A

    ref = A.kleefsman_reference()
    t, h = A.height_history(path)
    rows = []
    for g in ("H4", "H2"):
        x = A.KLEEFSMAN_GAUGES[g][0]
        err = A.mean_abs_difference(t, h[g], ref["t"], ref[g], (0.0, t_end)) / KLEEFSMAN_DEPTH
        rows.append(row(case, f"{g} (x = {x} m): mean |h - h_exp| over t in [0, {t_end:g}] s / 0.55 m (absolute)",
                        0.0, err, tol[g], relative=False))
    for g in ("H3", "H2"):
        x = A.KLEEFSMAN_GAUGES[g][0]
        rows.append(row(case, f"front arrival at {g} (x = {x} m), h first >= {KLEEFSMAN_FRONT_LEVEL:g} m "
                        "[s] (absolute)", A.first_crossing(ref["t"], ref[g], KLEEFSMAN_FRONT_LEVEL),
                        A.first_crossing(t, h[g], KLEEFSMAN_FRONT_LEVEL), tol[f"{g} arrival"], relative=False))
    tp, p1 = A.probe_series(path, "P1")
    rows.append(row(case, f"impact arrival at P1 (box face, z = 0.021 m), p first >= {KLEEFSMAN_IMPACT_LEVEL:g} Pa "
                    "[s] (absolute)", A.first_crossing(ref["t"], ref["P1"], KLEEFSMAN_IMPACT_LEVEL),
                    A.first_crossing(tp, p1, KLEEFSMAN_IMPACT_LEVEL), tol["P1 arrival"], relative=False))
    for name in ("P1", "P2"):
        tp, p = A.probe_series(path, name)
        rows.append(row(case, f"{name} mean pressure over t in [{plateau[0]:g}, {plateau[1]:g}] s [Pa]",
                        A.window_mean(ref["t"], ref[name], plateau), A.window_mean(tp, p, plateau),
                        tol[name]))
    return rows


KLEEFSMAN_COARSE = ["fluid.spacing=0.05", "tank.interior=[[-0.03, 0.0, 0.0], [3.22, 1.0, 1.0]]",
                    "scene.t_end=1.0", "output.xdmf=false"]
KLEEFSMAN_FINE = ["scene.t_end=2.0", "output.xdmf=false"]  # the scene's own spacing, 0.025 m
# measured at 0.025 m (docs/validation.md): 0.0092, 0.034; 0.002, 0.004 s; P1 0.047 s late; P1 +3.9 %, P2 +8.9 %
KLEEFSMAN_FINE_TOLERANCES = {"H4": 0.02, "H2": 0.05, "H3 arrival": 0.02, "H2 arrival": 0.02, "P1 arrival": 0.06,
                             "P1": 0.10, "P2": 0.15}


def case_kleefsman_box_3d():
    """kleefsman_box_3d coarsened for CI: l0 = 0.05 m (5280 fluid, 21810 particles; the tank's end wall at
    x = -0.03 m so that its 3.25 m are 65 spacings), 0-1 s, against the MARIN record (see
    :func:`kleefsman_rows`; P1 and P2 over t in [0.6, 1.0] s). The tolerances are what this resolution
    achieves (measured: docs/validation.md), not the experiment's accuracy. The box is 3 particles high and
    P2 (z = 0.061 m) reads 37 % low. The measured front's leading edge, a few cm thick, runs ahead of
    the water behind it (P1 at 1000 Pa at 0.39 s, before H2 0.17 m upstream reaches 0.05 m); at 0.05 m
    spacing the front's tip is slower (at x = 0.985 m at 0.42 s) and its first particles at the box are
    free-surface particles at zero pressure, so the impact on P1 comes 0.08 s late. The water heights
    and the front's arrival at H3 and H2 (at 0.05 m height) are close."""
    _, path, _ = _run_scene("kleefsman_box_3d", KLEEFSMAN_COARSE)
    return kleefsman_rows("kleefsman_box_3d", path, 1.0, (0.6, 1.0),
                          {"H4": 0.02, "H2": 0.04, "H3 arrival": 0.02, "H2 arrival": 0.02, "P1 arrival": 0.10,
                           "P1": 0.25, "P2": 0.45})


def case_kleefsman_box_3d_fine():
    """kleefsman_box_3d at its own spacing, 0.025 m (43120 fluid, 104326 particles), 0-2 s, against the MARIN
    record (see :func:`kleefsman_rows`; P1 and P2 over t in [0.6, 1.9] s); about 23 minutes. The impact on P1
    still comes 0.05 s late (the front's thin leading edge, as in the coarse case, at half the delay); the
    heights, the front's arrival at H3 and H2 and the pressures after the impact are close."""
    _, path, _ = _run_scene("kleefsman_box_3d", KLEEFSMAN_FINE)
    return kleefsman_rows("kleefsman_box_3d_fine", path, 2.0, (0.6, 1.9), KLEEFSMAN_FINE_TOLERANCES)


CASES = {
    "operators": (case_operators, "MPS models on the initial lattice (exact for linear / quadratic fields)"),
    "hydrostatic": (case_hydrostatic, "still tank: bottom pressure vs rho g h, no particle lost"),
    "dam_break": (case_dam_break, "Martin & Moyce (1952) surge front"),
    "dam_break_ko": (case_dam_break_ko, "Koshizuka & Oka (1996) column: surge front vs Martin & Moyce"),
    "operators_3d": (case_operators_3d, "3D: MPS models on the cubic lattice (exact for linear / quadratic fields)"),
    "hydrostatic_3d": (case_hydrostatic_3d, "3D still tank: bottom pressure vs rho g h, no particle lost"),
    "dam_break_3d": (case_dam_break_3d, "3D column across a narrow tank (l0 0.02 m) vs 2D front, Martin & Moyce"),
    "dam_break_3d_fine": (case_dam_break_3d_fine, "dam_break_3d at l0 = 0.01 m (minutes)"),
    "kleefsman_box_3d": (case_kleefsman_box_3d,
                         "3D dam break against a box (l0 0.05 m, 0-1 s) vs the MARIN record (Kleefsman et al. 2005)"),
    "kleefsman_box_3d_fine": (case_kleefsman_box_3d_fine, "kleefsman_box_3d at l0 = 0.025 m, 0-2 s (tens of minutes)"),
}

# --------------------------------------------------------------------------- structure cases
def _run_structure_scene(name, overrides=()):
    from mpsfem.scene import load_scene
    from coupler.runs.structure import run_structure

    sc = load_scene(name, overrides)
    out = Path(tempfile.mkdtemp(prefix=f"mpsfem-verify-{name}-"))
    res = run_structure(sc, out, quiet=True)
    return sc, out / "results.h5", res


def _structure_series(path, name):
    import h5py

    with h5py.File(path, "r") as f:
        g = f[f"structure/{name}"]
        return {k: g[k][()] for k in g}


def case_structure():
    """structure_fem.verification.cases(): beam statics, frequencies, elastica, pure moment, energy, damping."""
    from structure_fem.verification import cases

    rows = []
    for c in cases():
        r = row("structure", f"{c['case']}: {c['quantity']}", c["reference"], c["computed"], c["tolerance"])
        r["pass"] = r["pass"] and c["pass"]
        rows.append(r)
    return rows


def case_cantilever_elastica():
    """Built-in scene cantilever_elastica through `mpsfem run`: tip w/L, u/L at k = 1, 2, 5, 10 vs the
    elastica table."""
    from structure_fem.verification import elastica_table

    sc, path, res = _run_structure_scene("cantilever_elastica")
    st = sc["structures"][0]
    d = _structure_series(path, st["name"])
    L = st["length"]
    EI = st["youngs_modulus"] * st["thickness"] ** 3 / 12.0
    force = st["loads"][0]["force"]
    k_full = math.hypot(*force) * L ** 2 / EI
    axis = np.asarray(st["direction"], float) / math.hypot(*st["direction"])
    normal = np.array([-axis[1], axis[0]])
    side = -1.0 if np.dot(force, normal) < 0 else 1.0
    tab = elastica_table()
    rows = []
    for k_ref in (1.0, 2.0, 5.0, 10.0):
        j = np.flatnonzero(np.abs(d["load_factor"] * k_full - k_ref) < 1e-9)
        if not len(j):
            rows.append(row("cantilever_elastica", f"k = {k_ref:g} reached (status {res.status})", 1, 0, 0))
            continue
        tip = d["tip"][j[0]]
        i = int(np.flatnonzero(tab["k"] == k_ref)[0])
        w, u = side * float(tip @ normal) / L, -float(tip @ axis) / L
        rows.append(row("cantilever_elastica", f"w/L at k = PL^2/EI = {k_ref:g}", tab["w_over_L"][i], w, 0.005))
        rows.append(row("cantilever_elastica", f"u/L at k = PL^2/EI = {k_ref:g}", tab["u_over_L"][i], u, 0.005))
    i = int(np.flatnonzero(tab["k"] == 10.0)[0])
    r_ref = math.hypot(1 - tab["u_over_L"][i], tab["w_over_L"][i])
    rows.append(row("cantilever_elastica", "R/L (root-to-tip distance) at k = 10", r_ref, d["R"][-1] / L, 0.005))
    return rows


def case_plate_vibration():
    """Built-in scene plate_vibration: f1 of the seed plate from the tip history; with alpha2 = 0.025
    its damping ratio."""
    import structure_fem as sf
    from structure_fem.verification import peak_damping_ratio

    from coupler.runs.structure import build_beam

    sc, path, res = _run_structure_scene("plate_vibration")
    st = sc["structures"][0]
    d = _structure_series(path, st["name"])
    axis = np.asarray(st["direction"], float) / math.hypot(*st["direction"])
    w = d["tip"] @ np.array([-axis[1], axis[0]])
    f_sim = crossing_frequency(d["time"], np.sign(w[0]) * w)
    beam = build_beam(st, 0)
    f_eb = float(sf.cantilever_frequencies(beam, 1)[0])
    rows = [
        row("plate_vibration", f"f1 [Hz] from tip zero crossings vs Euler-Bernoulli (status {res.status})", f_eb,
            f_sim, 0.01),
        row("plate_vibration", "f1 [Hz] vs 1.64 Hz (Euler-Bernoulli, 3 digits)", 1.64, f_sim, 0.02),
    ]
    a2 = 0.025
    sc2, path2, res2 = _run_structure_scene("plate_vibration", [f"structures.0.rayleigh=[0.0,{a2}]"])
    d2 = _structure_series(path2, st["name"])
    w2 = d2["tip"] @ np.array([-axis[1], axis[0]])
    omega = 2 * math.pi * float(sf.natural_frequencies(build_beam(sc2["structures"][0], 0), 1)[0][0])
    rows.append(row("plate_vibration", f"damping ratio of mode 1, alpha2 = {a2}: alpha2 omega1 / 2 "
                    f"(status {res2.status})", a2 * omega / 2,
                    peak_damping_ratio(np.sign(w2[0]) * w2), 0.02))
    return rows


STRUCTURE_CASES = {
    "structure": (case_structure, "beam library: statics, frequencies, elastica, end moment, energy, damping"),
    "cantilever_elastica": (case_cantilever_elastica,
                            "scene cantilever_elastica: tip load up to k = 10 vs elastica table"),
    "plate_vibration": (case_plate_vibration, "scene plate_vibration: seed plate f1 = 1.64 Hz, Rayleigh damping ratio"),
}
CASES.update(STRUCTURE_CASES)

from mpsfem.verify_coupled import COUPLED_CASES  # noqa: E402

CASES.update(COUPLED_CASES)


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
