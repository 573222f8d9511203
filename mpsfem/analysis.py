"""Post-processing of results.h5: surge fronts, probe statistics, reference data."""
from __future__ import annotations

import csv
from importlib import resources
import io
import tomllib

import h5py
import numpy as np
from scipy.spatial import cKDTree

from coupler.io.output import read_frames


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
    text = (resources.files("mpsfem") / "reference" / name).read_text()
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


# --------------------------------------------------------------------------- accuracy metrics
# Used by `mpsfem study` (mpsfem/study.py) and docs/accuracy.md. Each returns a dict of named
# figures; "error" is the headline (relative) error of the run.
FRONT_WINDOW = (1.5, 3.5)  # T range of the dam-break front comparison (as in `mpsfem verify`)


def scene_kind(sc: dict) -> str:
    """"structure" (any [[structures]], coupled or not), "dam_break" (one fluid region narrower
    than the tank, on its floor against its left wall), "hydrostatic" (one region spanning the
    tank width) or "generic"."""
    if sc.get("structures"):
        return "structure"
    fl = sc.get("fluid")
    if not fl or "tank" not in sc or len(fl.get("regions", [])) != 1:
        return "generic"
    (rlo, rhi), (tlo, thi) = fl["regions"][0]["box"], sc["tank"]["interior"]
    tol = 1e-6 + 0.5 * fl["spacing"]
    if abs(rlo[-1] - tlo[-1]) > tol:
        return "generic"
    if abs(rlo[0] - tlo[0]) <= tol and abs(rhi[0] - thi[0]) <= tol:
        return "hydrostatic"
    if abs(rlo[0] - tlo[0]) <= tol and rhi[0] < thi[0] - 2 * fl["spacing"]:
        return "dam_break"
    return "generic"


def gravity_magnitude(g) -> float:
    """|g| of a 2D or 3D gravity vector (np.hypot in 2D, as before; np.hypot(*g) of three would take
    the third as its output array)."""
    return float(np.hypot(*g)) if len(g) == 2 else float(np.sqrt(sum(float(v) * float(v) for v in g)))


def dam_break_front(path):
    """(T, Z, T_wall) of a dam-break run: the front history in Martin & Moyce's variables
    Z = z/a, T = t sqrt(2g/a), and the T at which the front reaches the opposite wall (inf if not)."""
    sc = scene_of(path)
    a = sc["fluid"]["regions"][0]["box"][1][0] - sc["tank"]["interior"][0][0]
    g = gravity_magnitude(sc["fluid"]["gravity"])
    t, z = front_history(path)
    T, Z = t * np.sqrt(2 * g / a), z / a
    z_wall = (sc["tank"]["interior"][1][0] - sc["tank"]["interior"][0][0]) / a
    hit = np.flatnonzero(Z >= z_wall - 1.5 * sc["fluid"]["spacing"] / a)
    return T, Z, (T[hit[0]] if len(hit) else np.inf)


def front_errors(T, Z, T_ref, Z_ref, window=FRONT_WINDOW, t_stop=np.inf):
    """Worst relative front-position error and relative front-speed error (straight-line fits
    of Z(T)) at the reference points with T in ``window`` (and before ``t_stop`` and the end
    of the run). NaN when fewer than two reference points fall in the range."""
    T_ref, Z_ref = np.asarray(T_ref, float), np.asarray(Z_ref, float)
    ok = np.isfinite(Z)
    T, Z = np.asarray(T)[ok], np.asarray(Z)[ok]
    if len(T) < 2:
        return {"front_error": float("nan"), "speed_error": float("nan")}
    sel = (T_ref >= window[0]) & (T_ref <= min(window[1], t_stop, T[-1])) & (T_ref >= T[0]) & (Z_ref > 0)
    if sel.sum() < 2:
        return {"front_error": float("nan"), "speed_error": float("nan")}
    zs = np.interp(T_ref[sel], T, Z)
    pos = float(np.max(np.abs(zs - Z_ref[sel]) / Z_ref[sel]))
    s_ref = np.polyfit(T_ref[sel], Z_ref[sel], 1)[0]
    s_sim = np.polyfit(T_ref[sel], zs, 1)[0]
    return {"front_error": pos, "speed_error": float(abs(s_sim - s_ref) / abs(s_ref))}


def dam_break_errors(path, reference_path=None, window=FRONT_WINDOW):
    """Front errors of a dam-break run against Martin & Moyce (the worse of the two data
    sets) or, given ``reference_path``, against the front history of that (finer) run."""
    T, Z, t_wall = dam_break_front(path)
    if reference_path is None:
        errs = [front_errors(T, Z, tr, zr, window, t_wall) for tr, zr in martin_moyce().values()]
        out = {k: float(np.nanmax([e[k] for e in errs])) if any(np.isfinite(e[k]) for e in errs)
               else float("nan") for k in ("front_error", "speed_error")}
    else:
        Tr, Zr, wr = dam_break_front(reference_path)
        out = front_errors(T, Z, Tr, Zr, window, min(t_wall, wr))
    out["error"] = out["front_error"]
    return out


def bottom_probe(sc: dict):
    """Name of the lowest probe of a scene (None without probes)."""
    probes = sc.get("probes", [])
    if not probes:
        return None
    return min(probes, key=lambda p: (p["position"][-1], abs(p["position"][0])))["name"]


def mean_late_pressure(path, name, fraction=0.25):
    """Mean of a probe's pressure over the last ``fraction`` of its sampled time."""
    t, p = probe_series(path, name)
    if len(t) == 0:
        return float("nan")
    sel = t >= t[0] + (1 - fraction) * (t[-1] - t[0])
    return float(np.mean(p[sel]))


def hydrostatic_errors(path, reference_path=None, fraction=0.25):
    """Bottom-probe pressure (mean over the last quarter of the run) against rho g h, or
    against the same mean of ``reference_path``."""
    sc = scene_of(path)
    name = bottom_probe(sc)
    if name is None:
        return {"error": float("nan")}
    p = mean_late_pressure(path, name, fraction)
    if reference_path is None:
        fl = sc["fluid"]
        h = fl["regions"][0]["box"][1][-1] - sc["tank"]["interior"][0][-1]
        ref = fl["density"] * gravity_magnitude(fl["gravity"]) * h
    else:
        ref = mean_late_pressure(reference_path, name, fraction)
    err = abs(p - ref) / abs(ref)
    return {"bottom_pressure": p, "bottom_reference": ref, "bottom_error": err, "error": err}


def structure_series(path) -> dict:
    """{name: {dataset: array}} of every /structure/<name> of a results.h5."""
    with h5py.File(path, "r") as f:
        grp = f.get("structure")
        if grp is None:
            return {}
        out = {}
        for name in grp:
            d = {k: grp[name][k][()] for k in grp[name]}
            d["direction"] = np.asarray(grp[name].attrs.get("direction", [1.0, 0.0]), float)
            out[name] = d
        return out


def crossing_frequency(t, x):
    """Mean frequency from the first to the last upward zero crossing of x(t) (NaN if < 2)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    if len(i) < 2:
        return float("nan")
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    return float((len(tc) - 1) / (tc[-1] - tc[0]))


def tip_deflection(d):
    """Tip displacement normal to the undeformed axis, signed so that it starts positive
    (``d`` one entry of :func:`structure_series`)."""
    axis = d["direction"] / np.hypot(*d["direction"])
    w = d["tip"] @ np.array([-axis[1], axis[0]])
    nz = np.flatnonzero(np.abs(w) > 0)
    return w * (np.sign(w[nz[0]]) if len(nz) else 1.0)


def structure_errors(path, reference_path):
    """Tip-displacement and f1 errors of every structure against the run ``reference_path``
    (the worst structure counts): static runs compare the final tip displacement,
    |tip - tip_ref| / |tip_ref|; dynamic runs the largest difference of the tip displacement
    over the common time range (reference sample times) over the largest reference tip
    displacement, and f1 from upward zero crossings of the tip deflection."""
    run, ref = structure_series(path), structure_series(reference_path)
    tip_err, f_err, f1 = [], [], []
    for name, d in run.items():
        r = ref.get(name)
        if r is None or not len(d["time"]) or not len(r["time"]):
            continue
        if "load_factor" in d:
            scale = np.linalg.norm(r["tip"][-1])
            tip_err.append(np.linalg.norm(d["tip"][-1] - r["tip"][-1]) / scale if scale > 0 else np.nan)
            continue
        sel = (r["time"] >= d["time"][0]) & (r["time"] <= d["time"][-1])
        diff = np.stack([np.interp(r["time"][sel], d["time"], d["tip"][:, k]) for k in range(d["tip"].shape[1])], 1)
        diff -= r["tip"][sel]
        scale = np.max(np.linalg.norm(r["tip"], axis=1))
        tip_err.append(np.max(np.linalg.norm(diff, axis=1)) / scale if scale > 0 and sel.any() else np.nan)
        fd = crossing_frequency(d["time"], tip_deflection(d))
        fr = crossing_frequency(r["time"], tip_deflection(r))
        f1.append(fd)
        f_err.append(abs(fd - fr) / fr)
    out = {"tip_error": _worst(tip_err)}
    if f_err:
        out["f1"] = f1[0]
        out["f1_error"] = _worst(f_err)
    out["error"] = out["tip_error"]
    return out


def _worst(values):
    v = np.asarray(values, float)
    return float(np.nanmax(v)) if len(v) and np.isfinite(v).any() else float("nan")


def structure_has_data(sc: dict) -> bool:
    """Whether :func:`structure_data_errors` has reference data for a scene: a structure-only
    scene whose structures are either static under one tip force (the elastica table) or in
    free vibration (every load released at t = 0: Euler-Bernoulli f1)."""
    if sc.get("fluid") or not sc.get("structures"):
        return False
    if sc["structure"]["static"]:
        return all(len(st["loads"]) == 1 and st["loads"][0]["kind"] == "tip_force" for st in sc["structures"])
    return all(ld["release_time"] == 0.0 for st in sc["structures"] for ld in st["loads"])


def structure_data_errors(path):
    """Errors of a structure-only run against reference data (see :func:`structure_has_data`):
    static tip force: |tip - tip_elastica| / |tip_elastica| at the final load, the elastica tip
    (w/L, u/L) interpolated in k = P L^2 / EI from structure_fem/reference/elastica_tipload_table.csv;
    free vibration: |f1 - f1_EB| / f1_EB with f1 from the tip's zero crossings."""
    import structure_fem as sf
    from structure_fem.verification import elastica_table

    from coupler.runs.structure import build_beam

    sc = scene_of(path)
    run = structure_series(path)
    tip_err, f_err, f1 = [], [], []
    for i, st in enumerate(sc["structures"]):
        d = run.get(st["name"])
        if d is None or not len(d["time"]):
            continue
        beam = build_beam(st, i)
        if sc["structure"]["static"]:
            force = np.asarray(st["loads"][0]["force"], float)
            k = np.hypot(*force) * st["length"] ** 2 / beam.EI
            tab = elastica_table()
            if not tab["k"][0] <= k <= tab["k"][-1]:
                tip_err.append(np.nan)
                continue
            axis = np.asarray(st["direction"], float) / np.hypot(*st["direction"])
            normal = np.array([-axis[1], axis[0]])
            side = 1.0 if force @ normal >= 0 else -1.0
            w, u = np.interp(k, tab["k"], tab["w_over_L"]), np.interp(k, tab["k"], tab["u_over_L"])
            tip_ref = st["length"] * (side * w * normal - u * axis)
            tip_err.append(np.linalg.norm(d["tip"][-1] - tip_ref) / np.linalg.norm(tip_ref))
        else:
            f_eb = float(sf.cantilever_frequencies(beam, 1)[0])
            fd = crossing_frequency(d["time"], tip_deflection(d))
            f1.append(fd)
            f_err.append(abs(fd - f_eb) / f_eb)
    if sc["structure"]["static"]:
        return {"tip_error": _worst(tip_err), "error": _worst(tip_err)}
    return {"f1": f1[0] if f1 else float("nan"), "f1_error": _worst(f_err), "error": _worst(f_err)}


def probe_rms_errors(path, reference_path):
    """Probe pressures against the run ``reference_path``: per probe the RMS of the difference
    (this run interpolated in time onto the reference's samples, over the common time range)
    over the RMS of the reference pressure; the worst probe counts. Also the RMS in Pa."""
    with h5py.File(reference_path, "r") as f:
        names = list(f.get("probes", {}))
    rel, absolute = [], []
    for name in names:
        try:
            t, p = probe_series(path, name)
        except KeyError:
            continue
        tr, pr = probe_series(reference_path, name)
        if len(t) < 2 or len(tr) == 0:
            continue
        sel = (tr >= t[0]) & (tr <= t[-1])
        if not sel.any():
            continue
        d = np.interp(tr[sel], t, p) - pr[sel]
        rms = float(np.sqrt(np.mean(d ** 2)))
        ref = float(np.sqrt(np.mean(pr[sel] ** 2)))
        absolute.append(rms)
        rel.append(rms / ref if ref > 0 else np.nan)
    return {"probe_rms_pa": _worst(absolute), "probe_rms_error": _worst(rel), "error": _worst(rel)}


# --------------------------------------------------------------------------- Kleefsman et al. (2005)
# The MARIN dam break against a box (SPHERIC Test 2): built-in scene kleefsman_box_3d, `mpsfem verify
# kleefsman_box_3d`, docs/validation.md. Gauge positions (x, y) of SPHERIC Test 2 Fig. 6, in the scene's frame.
KLEEFSMAN_GAUGES = {"H1": (0.496, 0.5), "H2": (0.992, 0.5), "H3": (1.488, 0.5), "H4": (2.638, 0.5)}


def kleefsman_reference() -> dict:
    """{"t", "P1".."P8", "H1".."H4": array} of the measured MARIN record shipped in
    mpsfem/reference/kleefsman2005_marin.csv (every 5th sample, t <= 6 s; heights named by
    the gauge positions of SPHERIC Fig. 6, with the file's H1/H3 label swap undone: see its header)."""
    rows = reference_csv("kleefsman2005_marin.csv")
    head, data = rows[0], np.array(rows[1:], float)
    return {name: data[:, i] for i, name in enumerate(head)}


def gauge_height(pos, kind, spacing, xy, floor, radius=None, gap=2.0):
    """Water height at a vertical gauge at horizontal position ``xy`` of a 3D particle frame: the top of
    the continuous water column standing on the floor there.

    The fluid particles within ``radius`` (default one spacing) of the gauge's vertical line, taken from
    the lowest up to the first vertical gap of more than ``gap`` spacings; the height is the top one's z
    plus half a spacing (its own extent) above ``floor``. 0 (a dry gauge) where there is no such particle
    or the lowest one is more than ``gap`` spacings above the floor. Water above an air gap (a jet or
    splash crossing the gauge, a sheet falling back) does not count: at 0.05 m spacing the jet thrown
    back from the box made the highest-particle reading at x = 0.992 m four times the measured height.
    """
    radius = spacing if radius is None else radius
    fl = pos[kind == 0]
    z = np.sort(fl[np.hypot(fl[:, 0] - xy[0], fl[:, 1] - xy[1]) < radius, -1]) - floor
    if len(z) == 0 or z[0] > gap * spacing:
        return 0.0
    jump = np.flatnonzero(np.diff(z) > gap * spacing)
    return float((z[jump[0]] if len(jump) else z[-1]) + 0.5 * spacing)


def height_history(path, gauges=None, radius=None):
    """(t, {gauge: heights}) of every frame of a 3D run: :func:`gauge_height` at each (x, y) of
    ``gauges`` (default :data:`KLEEFSMAN_GAUGES`)."""
    gauges = KLEEFSMAN_GAUGES if gauges is None else gauges
    sc = scene_of(path)
    l0 = sc["fluid"]["spacing"]
    floor = sc["tank"]["interior"][0][-1]
    ts, hs = [], {name: [] for name in gauges}
    for t, fr in read_frames(path):
        ts.append(t)
        for name, xy in gauges.items():
            hs[name].append(gauge_height(fr["position"], fr["kind"], l0, xy, floor, radius))
    return np.array(ts), {name: np.array(h) for name, h in hs.items()}


def first_crossing(t, v, level):
    """Time at which v(t) first reaches ``level`` from below (linear interpolation between samples);
    NaN if it never does, t[0] if it starts there."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    i = np.flatnonzero(v >= level)
    if not len(i):
        return float("nan")
    i = int(i[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - v[i - 1]) * (t[i] - t[i - 1]) / (v[i] - v[i - 1]))


def window_mean(t, v, window):
    """Mean of the samples of v(t) with t in [window[0], window[1]] (NaN if none)."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    sel = (t >= window[0]) & (t <= window[1])
    return float(np.mean(v[sel])) if sel.any() else float("nan")


def mean_abs_difference(t, v, t_ref, v_ref, window):
    """Mean of |v - v_ref| over the reference samples with t_ref in ``window`` (v interpolated in time
    onto them; only the part of the window that v covers). NaN if no sample falls in it."""
    t, v, t_ref, v_ref = (np.asarray(a, float) for a in (t, v, t_ref, v_ref))
    sel = (t_ref >= max(window[0], t[0])) & (t_ref <= min(window[1], t[-1]))
    if not sel.any():
        return float("nan")
    return float(np.mean(np.abs(np.interp(t_ref[sel], t, v) - v_ref[sel])))
