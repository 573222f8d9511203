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
    path = resources.files("mpsfem") / "reference" / "walhorn2005_meduri_ryzhakov.tsv"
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
    """Walhorn et al. (2005) dam break on an elastic obstacle, coupled: first displacement peak vs the
    Meduri/Ryzhakov band."""
    import h5py

    from coupler.runs.coupled import run_coupled
    from mpsfem.scene import load_scene
    from mpsfem.verify_row import row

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


# --------------------------------------------------------------------------- Walhorn obstacle in 3D
WALHORN_3D_COARSE = (0.006, 4, 0.26)  # (l0 [m], particles across the width, t_end [s]): the CI case, about a minute
WALHORN_3D_WIDE = (0.006, 32, 0.26)   # the side walls' effect below 5 %: the unshifted histories (several minutes)


def plate_top_left_corner(nodes, thickness, elements, elements_width):
    """``top_left_corner`` of a plate standing in the x-z plane: the corner of each of its width's node rows
    (nodes j (nx+1) + i, i along the height; structure_fem.Plate) in the x-z plane, averaged across the width."""
    X = np.asarray(nodes, float).reshape(len(nodes), elements_width + 1, elements + 1, 3)
    return np.mean([top_left_corner(X[:, j, :, ::2], thickness) for j in range(elements_width + 1)], axis=0)


def walhorn_3d_histories(spacing=0.004, across=4, t_end=0.3):
    """Run walhorn_obstacle (2D, beam) and walhorn_obstacle_3d (its column and obstacle across a tank of
    ``across`` particles' width, frictionless side walls, a plate) at the same spacing, dt, viscosity (0) and
    span; both beam and plate are geometrically linear. Returns (t, corner dx 2D, t, corner dx 3D)."""
    import h5py

    from coupler.runs.coupled import run_coupled
    from mpsfem.scene import load_scene

    w = across * spacing
    common = [f"fluid.spacing={spacing}", "fluid.viscosity=0.0", f"scene.t_end={t_end}", "output.frames=false"]
    runs = {"walhorn_obstacle": [*common, "structures.0.geometry='linear'"],
            "walhorn_obstacle_3d": [*common, f"fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.146, {w}, 0.292]]",
                                    f"tank.interior=[[0.0, 0.0, 0.0], [0.584, {w}, 0.4]]",
                                    f"structures.0.width={w}"]}
    got = []
    for name, ov in runs.items():
        sc = load_scene(name, ov)
        out = Path(tempfile.mkdtemp(prefix=f"mpsfem-verify-{name}-"))
        res = run_coupled(sc, out, quiet=True)
        if res.status != "completed":
            raise RuntimeError(f"{name}: {res.message}")
        st = sc["structures"][0]
        with h5py.File(out / "results.h5") as f:
            t, X = f["structure/obstacle/time"][()], f["structure/obstacle/nodes"][()]
        dx = (top_left_corner(X, st["thickness"]) if X.shape[-1] == 2 else
              plate_top_left_corner(X, st["thickness"], st["elements"], st["elements_width"]))
        got += [t, dx]
    return tuple(got)


def corner_difference(t2, d2, t3, d3):
    """The worst difference of the 3D corner history from the 2D one, shifted by tau, over the 2D peak:
    ``worst(tau)`` = max |dx3(t + tau) - dx2(t)| / max dx2 over the common span; and the delay, the shift in
    [0, 10] ms (0.5 ms steps) that brings the histories closest. Returns (worst, delay)."""
    peak2 = float(d2.max())

    def worst(tau):
        sel = t2 + tau <= t3[-1] + 1e-12
        return float(np.max(np.abs(np.interp(t2[sel] + tau, t3, d3) - d2[sel])) / peak2)

    return worst, min(np.arange(0.0, 0.0101, 0.0005), key=worst)


def walhorn_3d_rows(case, spacing, across, t_end=0.3, shift=True):
    """3D corner history against 2D's at the same l0, dt and span: the first peak and its time within 5 %; the
    3D impact arrives later by a delay tau (the shift in [0, 10] ms that brings the histories closest), which is
    held within 5 % of the 2D arrival (the corner past 10 % of its peak), and the worst difference of the
    histories shifted by tau, |dx3(t + tau) - dx2(t)| over the common span, within 5 % of the 2D peak. Unshifted,
    the worst difference sits on the steep rise (about 1 mm/ms) and is about 10 % with 4 particles across; it
    shrinks as the tank widens (the delay is the side walls', docs/validation.md): ``shift=False`` holds the
    unshifted histories within 5 % of the 2D peak instead."""
    from mpsfem.verify_row import row

    t2, d2, t3, d3 = walhorn_3d_histories(spacing, across, t_end)
    peak2, peak3 = float(d2.max()), float(d3.max())
    worst, tau = corner_difference(t2, d2, t3, d3)
    label = f"3D across {across} particles vs 2D, both at l0 = {spacing:g} m"
    rows = [row(case, f"first peak of the top-left corner's dx [m], {label}", peak2, peak3, 0.05),
            row(case, "time of the first peak [s]", float(t2[d2.argmax()]), float(t3[d3.argmax()]), 0.05)]
    if not shift:
        return rows + [row(case, f"worst |dx3(t) - dx2(t)| / 2D peak over t <= {t_end:g} s (absolute)", 0.0,
                           worst(0.0), 0.05, relative=False)]
    arrival = float(t2[np.argmax(d2 > 0.1 * peak2)])
    return rows + [
            row(case, f"arrival at the corner (dx > 10 % of the peak) [s]: 2D + 3D's delay {tau * 1e3:.1f} ms",
                arrival, arrival + tau, 0.05),
            row(case, f"worst |dx3(t + {tau * 1e3:.1f} ms) - dx2(t)| / 2D peak over t <= {t_end:g} s (absolute)",
                0.0, worst(tau), 0.05, relative=False)]


def case_walhorn_obstacle_3d():
    """walhorn_obstacle extruded across a narrow tank (4 particles wide at l0 = 0.006 m): corner vs 2D."""
    return walhorn_3d_rows("walhorn_obstacle_3d", *WALHORN_3D_COARSE)


def case_walhorn_obstacle_3d_wide():
    """walhorn_obstacle_3d in a tank 32 particles wide at l0 = 0.006 m: the unshifted corner history vs 2D."""
    return walhorn_3d_rows("walhorn_obstacle_3d_wide", *WALHORN_3D_WIDE, shift=False)


# --------------------------------------------------------------------------- one-sided plate
# A scene as TOML text: its keys repeat those of the test scenes' TOML (duplicates pairs them; data, not logic).
ONE_SIDED_PLATE = """
[scene]
name = "one_sided_plate"
t_end = 1.5
output_interval = 0.1
[fluid]
spacing = 0.02
# the step these cases were validated at (the former auto rule's C l0 / sqrt(2 g h) of the 0.5 m column;
# the auto rule now takes the domain's height, docs/method.md "The time step", and gives 0.000804 s)
dt = 0.00128
[[fluid.regions]]
box = [[0.0, 0.0], [0.48, 0.5]]
[tank]
interior = [[0.0, 0.0], [1.0, 0.8]]
[[structures]]
name = "plate"
root = [0.51, 0.0]
direction = [0.0, 1.0]
length = 0.7
thickness = 0.06
density = 2500.0
youngs_modulus = 1.0e8
poisson_ratio = 0.0
elements = 14
rayleigh = [15.0, 0.0]
geometry = "linear"
[coupling]
k = 10
checkpoint_interval = 0.0
"""
PLATE_DEPTH, PLATE_LENGTH = 0.5, 0.7

# (layers, scheme) -> overrides. The explicit runs use a heavy plate (30 t/m^3): its added-mass
# ratio keeps serial-explicit coupling stable; the 2-layer plate is stiffer, so both bend 6-9 mm.
ONE_SIDED_CASES = {
    (3, "serial-explicit"): ("structures.0.density=30000.0",),
    (2, "serial-explicit"): ("structures.0.density=30000.0", "structures.0.youngs_modulus=5e8"),
    (3, "implicit"): (),
    (2, "implicit"): ("structures.0.youngs_modulus=5e8",),
}


def one_sided_plate_scene(layers=3, scheme="implicit", overrides=()):
    """A cantilever plate clamped on the floor, 0.5 m of still water on its left, dry on its right."""
    from mpsfem.scene import apply_override, parse_toml, resolve

    h = layers * 0.02
    raw = parse_toml(ONE_SIDED_PLATE, "one_sided_plate")
    for ov in (f"structures.0.thickness={h}", f"structures.0.root=[{0.48 + h / 2},0.0]",
               f"coupling.scheme='{scheme}'", *overrides):
        apply_override(raw, ov)
    return resolve(raw)


def euler_bernoulli_triangle_tip(E, h, depth=PLATE_DEPTH, length=PLATE_LENGTH, rho=1000.0, g=9.81):
    """Tip deflection of a cantilever (EI = E h^3/12) under the load rho g (H - y) on 0 <= y <= H."""
    EI = E * h ** 3 / 12.0
    q0 = rho * g * depth
    return q0 * depth ** 4 / (30.0 * EI) + q0 * depth ** 3 / (24.0 * EI) * (length - depth)


def one_sided_plate(layers=3, scheme="implicit", overrides=None, settle=0.75):
    """Run the one-sided plate in this process; window means after ``settle`` seconds.

    Returns a dict: ``load`` (nn, 3) mean nodal loads, ``tip`` mean tip deflection [m], ``p``
    mean wetted structure-particle pressures, ``pos`` their positions, ``interface`` the
    per-window force balance dicts, ``windows`` the per-window loads, ``sc``, ``interface_map``.
    """
    from adapters import create

    from coupler.runs.coupled import participant_configs, settings
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle

    ov = ONE_SIDED_CASES.get((layers, scheme), ()) if overrides is None else tuple(overrides)
    sc = one_sided_plate_scene(layers, scheme, ov)
    fluid = LocalHandle("fluid", create("fluid", "mps"))
    structure = LocalHandle("structure", create("structure", "beam"))
    rec = []

    def on_window(r, fo, so):
        s = fluid.p.solver
        pos, _, p = s.structure_state()
        nodes = so["kinematics"]["plate"]["x"]
        rec.append({"t": r.t, "load": fo["loads"]["plate"].copy(), "tip": nodes[-1, 0] - nodes[0, 0],
                    "p": p * s.structure_wetted(), "pos": pos, "interface": fo["interface"]["plate"]})

    c = Coupling(settings(sc), fluid, structure, on_window=on_window)
    c.initialize(*participant_configs(sc))
    c.run()
    late = [r for r in rec if r["t"] > settle]
    return {"sc": sc, "interface_map": fluid.p.interfaces[0], "late": late,
            "load": np.mean([r["load"] for r in late], axis=0), "tip": float(np.mean([r["tip"] for r in late])),
            "p": np.mean([r["p"] for r in late], axis=0), "pos": late[-1]["pos"]}


def one_sided_summary(r) -> dict:
    """The figures of the one-sided plate: load, tip and wet-face pressure against hydrostatics."""
    rho, g, H = 1000.0, 9.81, PLATE_DEPTH
    st = r["sc"]["structures"][0]
    bi, pos, p = r["interface_map"], r["pos"], r["p"]
    wet = bi.left & (pos[:, 1] > 0.1) & (pos[:, 1] < 0.4)
    ratio = p[wet] / (rho * g * (H - pos[wet, 1]))
    ff = np.mean([w["interface"]["force_fluid"][0] for w in r["late"]])
    fp = np.mean([w["interface"]["force_face"][0] for w in r["late"]])
    loads = np.array([w["load"][:, 0].sum() for w in r["late"]])
    return {"load": float(r["load"][:, 0].sum() / (rho * g * H ** 2 / 2)),
            "tip": r["tip"] / euler_bernoulli_triangle_tip(st["youngs_modulus"], st["thickness"]),
            "wet_p_min": float(ratio.min()), "wet_p_max": float(ratio.max()), "wet_p_mean": float(ratio.mean()),
            "face_over_fluid": float(fp / ff), "swing": float(np.std(np.diff(loads)) / abs(loads.mean()))}


def case_one_sided_plate(overrides=()):
    """Plate wet on one side, 3 layers, implicit: settled load, tip and wet-face pressure vs hydrostatics."""
    from mpsfem.verify_row import row

    r = one_sided_summary(one_sided_plate(3, "implicit", tuple(overrides)))
    case = "one_sided_plate"
    return [row(case, "resultant / (rho g H^2/2)", 1.0, r["load"], 0.03),
            row(case, "tip / Euler-Bernoulli (hydrostatic triangle)", 1.0, r["tip"], 0.05),
            row(case, "wet-face pressure / rho g (H - y), 0.1 < y < 0.4 m (mean)", 1.0, r["wet_p_mean"], 0.05)]


COUPLED_CASES = {
    "walhorn_obstacle": (case_walhorn_obstacle,
                         "Walhorn et al. (2005) elastic obstacle, coupled: displacement vs Meduri/Ryzhakov band"),
    "one_sided_plate": (case_one_sided_plate,
                        "Plate wet on one side (3 layers, implicit): hydrostatic load, Euler-Bernoulli tip"),
    "walhorn_obstacle_3d": (case_walhorn_obstacle_3d,
                            "3D: Walhorn obstacle as a plate across a narrow tank (l0 0.006 m) vs 2D corner history"),
    "walhorn_obstacle_3d_wide": (case_walhorn_obstacle_3d_wide,
                                 "walhorn_obstacle_3d, 32 particles across (l0 0.006 m): unshifted vs 2D (minutes)"),
}
