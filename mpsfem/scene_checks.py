"""Scene checks that span keys: geometry, placement, sizes and time-step limits of a resolved scene.

Called by :func:`mpsfem.scene.resolve` once every key has its type and default; each
raises :class:`~adapters.base.SceneError` naming the dotted key to change.
"""
from __future__ import annotations

import math
import os
import reprlib
import unicodedata

from adapters.base import SceneError

# Resident memory of a fluid run: BASE_BYTES for the process (numpy, numba's kernels, h5py) and per
# particle a + b (fluid), the fluid's share being its neighbour-table row and its PPE row (with the AMG
# levels above it). Measured: peak RSS (ru_maxrss) after 3 steps of the built-in dam_break and
# hydrostatic scenes, each at two spacings in a fresh process (2D 0.004 / 0.002 m, 3D 0.012 / 0.008 m),
# the differences between the sizes fitted as a n_all + b n_fluid: 3D a = 417, b = 1058 B; 2D a = 434,
# b = 333 B; rounded up here. The fit is rough: the same measurement after later changes of the 3D
# kernels gave a = 225, b = 1450 B, and hydrostatic_3d between 0.014 and 0.01 m takes 0.72 of the model.
# That is the solver after its first steps: a whole run can peak above it (the
# built-in dam_break_3d, estimated 247 MB: 251 MB over its 0.45 s, 325 MB in an earlier run, 245 MB
# with output.frames = false), which the refusal at MEMORY_FRACTION of the available memory leaves room for.
BYTES_PER_PARTICLE = {2: 450.0, 3: 450.0}
BYTES_PER_FLUID = {2: 350.0, 3: 1100.0}
BASE_BYTES = 210e6
MEMORY_FRACTION = 0.8  # a scene whose estimate is above this fraction of the available memory is refused
# Time-step bounds. A run of more than MAX_STEPS steps (scene.t_end / dt, fluid or structure) is refused:
# at the fastest, a coarse 2D step of a few hundred particles, about a millisecond, that is more than a day
# of wall time, and every built-in scene takes fewer than 10**6. A step below MIN_DT is refused whatever
# t_end: the pressure equation divides by dt^2 (fluid.dt = 1e-300 s underflowed to 0 and ended the run in a
# ZeroDivisionError), and no scene this code can hold (fluid.max_particles) has a physical step that small.
MAX_STEPS = 10**8
MIN_DT = 1e-12
SHOWN_CHARS = 80  # a value echoed in an error message is cut to this many characters (a 2,000,000-item
# list would otherwise make a 10 MB "one line")
_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxtuple, _SHOWN.maxdict = 4, 8, 8, 8
_SHOWN.maxstring, _SHOWN.maxother, _SHOWN.maxlong = SHOWN_CHARS, SHOWN_CHARS, SHOWN_CHARS
# characters refused in a name that becomes a folder or an HDF5 group: control (Cc), format (Cf: the
# bidirectional overrides such as U+202E, zero-width joiners), surrogates, private use, unassigned,
# line and paragraph separators
_NOT_PRINTABLE = ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp")


def shown(value, limit: int = SHOWN_CHARS) -> str:
    """``repr(value)`` for an error message, at most ``limit`` characters: long lists, strings and
    nested arrays end in "...", so an error stays one short line whatever the input held."""
    try:
        text = _SHOWN.repr(value)
    except RecursionError:  # pragma: no cover - reprlib stops at maxlevel
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _inside(box_lo, box_hi, lo, hi, tol):
    return all(lo[d] >= box_lo[d] - tol and hi[d] <= box_hi[d] + tol for d in range(len(lo)))




def _check_plain_name(key: str, name: str) -> None:
    """A name that becomes a folder or an HDF5 group: non-empty, no path separator, no control or
    format characters, not "." or ".." (``scene.name = "/abs/path"`` must not write there, and a
    right-to-left override U+202E must not make a folder whose name reads other than it is)."""
    bad = [c for c in name if c in "/\\" or unicodedata.category(c) in _NOT_PRINTABLE]
    if not name.strip() or bad or name.strip() in (".", "..") or name != name.strip():
        which = f"; it holds {', '.join(sorted({f'U+{ord(c):04X}' for c in bad}))[:60]}" if bad else ""
        raise SceneError(key, f"must be a plain name (letters, digits, '_', '-', '.'; no '/', no spaces at the "
                         f"ends, no control or bidirectional-format characters, not empty) (got {shown(name)}"
                         f"{which})")


def _segment_distance(a0, a1, b0, b1) -> float:
    """Shortest distance between the 2D segments a0-a1 and b0-b1."""
    def point_seg(p, q0, q1):
        dx, dy = q1[0] - q0[0], q1[1] - q0[1]
        L2 = dx * dx + dy * dy
        u = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - q0[0]) * dx + (p[1] - q0[1]) * dy) / L2))
        return math.hypot(p[0] - q0[0] - u * dx, p[1] - q0[1] - u * dy)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    d1, d2 = cross(b0, b1, a0), cross(b0, b1, a1)
    d3, d4 = cross(a0, a1, b0), cross(a0, a1, b1)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 != 0 and d3 * d4 != 0:
        return 0.0
    return min(point_seg(a0, b0, b1), point_seg(a1, b0, b1), point_seg(b0, a0, a1), point_seg(b1, a0, a1))


def _check_structure_placement(sc: dict) -> None:
    """Plates of a coupled scene must not overlap each other or lie inside a [[walls]] box."""
    sts = sc.get("structures", [])
    if sc["scene"]["dim"] != 2 or not sts:
        return
    segs = [(st["root"], structure_tip(st)) for st in sts]
    for j in range(len(sts)):
        for i in range(j):
            gap = _segment_distance(*segs[i], *segs[j])
            if gap < 0.5 * (sts[i]["thickness"] + sts[j]["thickness"]) * (1 - 1e-9):
                raise SceneError(f"structures.{j}.root",
                                 f"structure \"{sts[j]['name']}\" overlaps structure \"{sts[i]['name']}\" (centre "
                                 f"lines {gap:.3g} m apart, less than half their thicknesses added)")
    for j, st in enumerate(sts):
        (x0, y0), (x1, y1) = segs[j]
        for i, w in enumerate(sc.get("walls", [])):
            (lo, hi) = w["box"]
            tol = 1e-9 * max(1.0, *(abs(v) for c in w["box"] for v in c))
            for k in range(1, 21):  # the centre line (the root may sit on the wall's face)
                u = k / 20
                x, y = x0 + u * (x1 - x0), y0 + u * (y1 - y0)
                if lo[0] + tol < x < hi[0] - tol and lo[1] + tol < y < hi[1] - tol:
                    raise SceneError(f"structures.{j}.root",
                                     f"structure \"{st['name']}\" lies inside walls.{i} {w['box']} (at "
                                     f"{[round(x, 9), round(y, 9)]})")


def _check_steps(sc: dict) -> None:
    """Time steps a run can take: at least MIN_DT, at most MAX_STEPS of them to scene.t_end, and a
    coupled window (k fluid steps) no longer than the run (coupling.k = 10**9 made the whole run one
    structure step, without a word)."""
    t_end = sc["scene"]["t_end"]
    steps = []
    if "fluid" in sc and sc["fluid"]["dt"] != "auto":
        steps.append(("fluid.dt", sc["fluid"]["dt"]))
    if sc.get("structures") and not sc["structure"]["static"] and "fluid" not in sc:
        steps.append(("structure.dt", sc["structure"]["dt"]))
    for key, dt in steps:
        if dt < MIN_DT:
            raise SceneError(key, f"{dt:g} s is below the smallest step a run takes, {MIN_DT:g} s (a step's "
                             f"equations divide by dt^2)")
        if t_end / dt > MAX_STEPS:
            raise SceneError(key, f"{dt:g} s would take {t_end / dt:.3g} steps to scene.t_end = {t_end:g} s, more "
                             f"than the {MAX_STEPS:.0e} a run may take (use a larger step or a shorter t_end)")
    cp = sc.get("coupling")
    if cp is not None and sc["structure"]["dt"] > t_end * (1 + 1e-9):
        dt_f = sc["fluid"]["dt"]
        raise SceneError("coupling.k", f"{cp['k']} fluid steps a window make the structure step "
                         f"{sc['structure']['dt']:g} s (k x fluid.dt {dt_f:g} s), longer than the whole run "
                         f"(scene.t_end {t_end:g} s): the structure would take one step; use k <= "
                         f"{max(1, math.floor(t_end / dt_f * (1 + 1e-9)))}")


def _overlap(a, b, tol) -> bool:
    """Whether the open boxes a and b ([lo, hi] each) share a volume thicker than ``tol``."""
    return all(a[0][d] < b[1][d] - tol and b[0][d] < a[1][d] - tol for d in range(len(a[0])))


def _check_fluid_left(sc: dict) -> None:
    """Some fluid must be left once the solid boxes have taken their place: a [[walls]] box over the
    fluid regions, or one filling the tank, made a run that "completed" with no fluid at all."""
    import numpy as np

    from fluid_mps import geometry

    fl = sc["fluid"]
    l0 = fl["spacing"]
    regions = [r["box"] for r in fl["regions"]]
    if not any(geometry.lattice_in_box(lo, hi, l0).size for lo, hi in regions):
        raise SceneError("fluid.regions", f"hold no fluid particle at fluid.spacing {l0:g} m (every region is "
                         f"thinner than one spacing)")
    hits = [i for i, w in enumerate(sc["walls"]) if any(_overlap(r, w["box"], 1e-9 * l0) for r in regions)]
    if not hits:  # the tank's own wall boxes lie outside its interior, which holds the regions
        return
    tank = sc["tank"]
    tlo, thi = geometry.lattice_interior(tank["interior"], l0, tank["open_top"])
    boxes = geometry.tank_boxes((tlo, thi), tank["open_top"], geometry.solid_layers(fl["re_ratio"]) * l0)
    boxes += [(np.asarray(w["box"][0], float), np.asarray(w["box"][1], float)) for w in sc["walls"]]
    fluid = geometry.build_fluid([(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in regions], l0, boxes)
    if len(fluid) == 0:
        walls = ", ".join(f"walls.{i}" for i in hits) + (" cover" if len(hits) > 1 else " covers")
        raise SceneError(f"walls.{hits[0]}.box", f"{shown(sc['walls'][hits[0]]['box'])} leaves no fluid: {walls} "
                         f"every fluid particle of fluid.regions (a solid box takes its place from the fluid)")


def _centre_points(sc: dict, st: dict) -> list:
    """Points of a structure's undeformed centre line (2D beam) or mid-surface (3D plate)."""
    if st["kind"] == "plate":
        c00, c01, c10, c11 = plate_corners("", st)
        return [[(1 - u) * (1 - v) * c00[d] + (1 - u) * v * c01[d] + u * (1 - v) * c10[d] + u * v * c11[d]
                 for d in range(3)] for u in (i / 10 for i in range(11)) for v in (j / 10 for j in range(11))]
    root, tip = st["root"], structure_tip(st)
    return [[root[d] + k / 20 * (tip[d] - root[d]) for d in range(len(root))] for k in range(21)]


def _check_structures_dry(sc: dict) -> None:
    """A structure must not stand inside the initial water: its particles would take the place of the
    fluid there (removed without a word) and the run starts from a column with a hole. Touching the
    water is allowed (the one-sided plates of tests/coupling stand against the column's face)."""
    l0 = sc["fluid"]["spacing"]
    for j, st in enumerate(sc.get("structures", [])):
        pts = _centre_points(sc, st)
        for i, r in enumerate(sc["fluid"]["regions"]):
            lo, hi = r["box"]
            tol = 1e-9 * max(l0, *(abs(v) for c in r["box"] for v in c))
            for x in pts:
                if all(lo[d] + tol < x[d] < hi[d] - tol for d in range(len(x))):
                    key = "origin" if st["kind"] == "plate" else "root"
                    raise SceneError(f"structures.{j}.{key}",
                                     f"structure \"{st['name']}\" stands inside the initial water of fluid.regions.{i}"
                                     f" {shown(r['box'])} (at {[round(float(v), 9) for v in x]}): place it out of the "
                                     f"fluid regions (it may touch them)")


def available_memory() -> float:
    """Bytes of memory available to a new run: MemAvailable of /proc/meminfo (free memory plus what the
    kernel can reclaim), else the free physical pages of os.sysconf."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def memory_estimate(dim: int, n_all: float, n_fluid: float) -> float:
    """Estimated peak resident bytes of a fluid run of ``n_all`` particles, ``n_fluid`` of them fluid."""
    return BASE_BYTES + BYTES_PER_PARTICLE[dim] * n_all + BYTES_PER_FLUID[dim] * n_fluid


def _estimate_particles(sc: dict, fluid_only: bool = False) -> float:
    """Upper estimate of the particle count on the lattice of the spacing (the tank's wall layers,
    the walls' boxes with theirs, and the fluid regions) before anything is built; with
    ``fluid_only`` that of the fluid regions alone."""
    fl = sc["fluid"]
    l0 = fl["spacing"]
    dim = sc["scene"]["dim"]
    layers = math.ceil(fl["re_ratio"]) + 1

    def count(lo, hi, pad):
        return math.prod((hi[d] - lo[d]) / l0 + 1 + 2 * pad for d in range(dim))

    n_fluid = sum(count(*r["box"], 0) for r in fl["regions"])
    if fluid_only:
        return n_fluid
    tlo, thi = sc["tank"]["interior"]
    n = count(tlo, thi, layers) - count(tlo, thi, 0)  # the tank's wall and dummy layers
    n += sum(count(*w["box"], layers) for w in sc["walls"])
    return n + n_fluid


def _check_structure(prefix: str, st: dict) -> None:
    """Ranges that the per-key checks cannot express (beam model: structure_fem.Beam)."""
    name = st["name"]
    if not name.strip() or "/" in name or name in (".", ".."):
        raise SceneError(f"{prefix}.name", f"must be a non-empty name without '/' (got {shown(name)})")
    if math.hypot(*st["direction"]) == 0.0:
        raise SceneError(f"{prefix}.direction", "must not be the zero vector")
    if not -1.0 < st["poisson_ratio"] < 0.5:
        raise SceneError(f"{prefix}.poisson_ratio", f"must lie in (-1, 0.5) (got {st['poisson_ratio']!r})")


def _check_plate(prefix: str, st: dict) -> None:
    """A 3D plate's edges, faces and frame (the model's own ranges are structure_fem.Plate's)."""
    for key, allowed in (("clamped", ("x0", "x1", "y0", "y1")), ("simply_supported", ("x0", "x1", "y0", "y1")),
                         ("faces", ("top", "bottom"))):
        bad = [v for v in st[key] if v not in allowed]
        if bad or len(set(st[key])) != len(st[key]):
            raise SceneError(f"{prefix}.{key}", f"entries must be distinct, of {', '.join(allowed)} "
                             f"(got {shown(st[key])})")
    if set(st["clamped"]) & set(st["simply_supported"]):
        raise SceneError(f"{prefix}.simply_supported", "an edge cannot be clamped and simply supported")
    if not st["clamped"] and not st["simply_supported"]:
        raise SceneError(f"{prefix}.clamped", "a plate needs at least one clamped or simply supported edge")
    if not st["faces"]:
        raise SceneError(f"{prefix}.faces", "a plate needs at least one wetted face")
    if ("axis_b" in st) == ("normal" in st):
        raise SceneError(f"{prefix}.axis_b", "give either axis_b or normal (the plate's second direction)")
    if not -1.0 < st["poisson_ratio"] < 0.5:
        raise SceneError(f"{prefix}.poisson_ratio", f"must lie in (-1, 0.5) (got {st['poisson_ratio']!r})")
    plate_corners(prefix, st)


def plate_corners(prefix: str, st: dict) -> list:
    """The four corners of a plate's mid-surface (errors of its frame name axis_a / axis_b / normal)."""
    from adapters.mapping import MappingError
    from adapters.plate_interface import plate_frame

    try:
        e1, e2, _ = plate_frame(st["axis_a"], st.get("axis_b"), st.get("normal"))
    except (MappingError, ValueError) as exc:
        key = "axis_a" if "axis_a" in str(exc) or "first" in str(exc) else ("axis_b" if "axis_b" in st else "normal")
        raise SceneError(f"{prefix}.{key}", str(exc)) from None
    o = st["origin"]
    return [[o[d] + u * st["length"] * e1[d] + v * st["width"] * e2[d] for d in range(3)]
            for u in (0, 1) for v in (0, 1)]


def structure_tip(st: dict) -> list:
    """Free-end centre of an undeformed structure: root + length * direction / |direction|."""
    d = st["direction"]
    n = math.hypot(*d)
    return [st["root"][k] + st["length"] * d[k] / n for k in range(len(d))]


# adapters that are registered (Python code builds them) but that a scene cannot choose, each with the reason:
# "added_mass" (adapters/toy.py) reads its added mass and pressure from config["options"], which no scene key
# fills, so from a scene it ran with zero load and zero motion and "completed" (issue 24, item 2)
NOT_IN_SCENES = {
    ("fluid", "added_mass"): "is a test stand-in for the coupling schemes (adapters/toy.py), built in Python "
                             "with its options (added_mass, pressure) that no scene key fills: from a scene it "
                             "would run with zero load; use \"mps\" or \"external\"",
}


def _check_adapters(sc: dict) -> None:
    """Refuse an adapter of :data:`NOT_IN_SCENES`: the schema's choices are every registered adapter,
    but some exist only for tests that build them in code."""
    for role in ("fluid", "structure"):
        name = sc.get(role, {}).get("adapter")
        reason = NOT_IN_SCENES.get((role, name))
        if reason is not None:
            raise SceneError(f"{role}.adapter", f"\"{name}\" {reason}")


def particle_domain(sc: dict) -> tuple[list, list]:
    """The box the fluid solver keeps its particles in (``fluid.domain``): the tank interior and
    ceil(re_ratio) wall layers around it, with half the tank's height above an open top. Its height
    is the H of the auto time step (fluid_mps/timestep.py)."""
    fl, (tlo, thi) = sc["fluid"], sc["tank"]["interior"]
    pad = math.ceil(fl["re_ratio"]) * fl["spacing"]
    dlo = [tlo[d] - pad for d in range(len(tlo))]
    dhi = [thi[d] + pad for d in range(len(thi))]
    if sc["tank"]["open_top"]:
        dhi[-1] = thi[-1] + 0.5 * (thi[-1] - tlo[-1])
    return dlo, dhi


def _check_in_tank(sc: dict) -> None:
    """Every structure (a beam's root and free end, a plate's corners) inside the tank interior."""
    dim = sc["scene"]["dim"]
    tlo, thi = sc["tank"]["interior"]
    tol = 1e-9 * max(1.0, *(abs(v) for c in sc["tank"]["interior"] for v in c))

    def inside(x):
        return all(tlo[d] - tol <= x[d] <= thi[d] + tol for d in range(dim))

    for i, st in enumerate(sc.get("structures", [])):
        if st["kind"] == "plate":
            for x in plate_corners(f"structures.{i}", st):
                if not inside(x):
                    raise SceneError(f"structures.{i}.origin", f"the corner {[round(v, 12) for v in x]} lies "
                                     f"outside the tank interior {sc['tank']['interior']} (structure "
                                     f"\"{st['name']}\")")
            continue
        for what, x in (("root", st["root"]), ("free end", structure_tip(st))):
            if not inside(x):
                raise SceneError(f"structures.{i}.root" if what == "root" else f"structures.{i}.length",
                                 f"the {what} {[round(v, 12) for v in x]} lies outside the tank interior "
                                 f"{sc['tank']['interior']} (structure \"{st['name']}\")")


def _check_structure_only(sc: dict) -> None:
    """A scene without a [fluid]: structures, and no walls or probes."""
    if not sc.get("structures"):
        raise SceneError("fluid", "section is required (or at least one [[structures]] for a structure-only scene)")
    for sec in ("walls", "probes"):
        if sc[sec]:
            raise SceneError(sec, "need a [fluid]; this scene has only structures")


def _check_size(sc: dict) -> None:
    """The particle count under fluid.max_particles and its memory under MEMORY_FRACTION of the machine's."""
    fl, dim = sc["fluid"], sc["scene"]["dim"]
    l0 = fl["spacing"]
    n_est = _estimate_particles(sc)
    if n_est > fl["max_particles"]:
        raise SceneError("fluid.spacing", f"{l0:g} m would make about {n_est:.3g} particles, more than "
                         f"fluid.max_particles = {fl['max_particles']} (use a coarser spacing, or raise "
                         f"fluid.max_particles to run it anyway)")
    need, have = memory_estimate(dim, n_est, _estimate_particles(sc, fluid_only=True)), available_memory()
    if need > MEMORY_FRACTION * have:
        raise SceneError("fluid.spacing", f"{l0:g} m would make about {n_est:.3g} particles "
                         f"({_estimate_particles(sc, fluid_only=True):.3g} fluid) needing about {need / 1e9:.3g} GB"
                         f" of memory, more than {MEMORY_FRACTION:.0%} of the {have / 1e9:.3g} GB available on "
                         f"this machine (use a coarser spacing or a smaller tank)")


def _check_boxes(sc: dict) -> None:
    """The tank at least 4 spacings across, each fluid region inside it, regions and walls at least a
    spacing thick."""
    fl, dim = sc["fluid"], sc["scene"]["dim"]
    l0 = fl["spacing"]
    tlo, thi = sc["tank"]["interior"]
    tol = 1e-9 + 1e-6 * l0
    if min(thi[d] - tlo[d] for d in range(dim)) < 4 * l0:
        raise SceneError("tank.interior", f"is smaller than 4 particle spacings ({l0} m) across")
    for i, r in enumerate(fl["regions"]):
        lo, hi = r["box"]
        if not _inside(tlo, thi, lo, hi, tol):
            raise SceneError(f"fluid.regions.{i}.box",
                             f"{r['box']} is not inside the tank interior {sc['tank']['interior']}")
        if min(hi[d] - lo[d] for d in range(dim)) < l0 - tol:
            raise SceneError(f"fluid.regions.{i}.box", f"is thinner than one particle spacing ({l0} m)")
    for i, w in enumerate(sc["walls"]):
        lo, hi = w["box"]
        if min(hi[d] - lo[d] for d in range(dim)) < l0 - tol:
            raise SceneError(f"walls.{i}.box", f"is thinner than one particle spacing ({l0} m)")


def _check_probes(sc: dict) -> None:
    """Every probe inside the particle domain, and the probe names unique."""
    dim, tol = sc["scene"]["dim"], 1e-9 + 1e-6 * sc["fluid"]["spacing"]
    dlo, dhi = particle_domain(sc)
    for i, pr in enumerate(sc["probes"]):
        x = pr["position"]
        if not all(dlo[d] - tol <= x[d] <= dhi[d] + tol for d in range(dim)):
            raise SceneError(f"probes.{i}.position", f"{x} lies outside the domain {[dlo, dhi]}")
    names = [p["name"] for p in sc["probes"]]
    if len(set(names)) != len(names):
        raise SceneError("probes", "probe names must be unique")


def _check_fixed_dt(sc: dict) -> None:
    """A fixed fluid.dt within the Courant limit 0.5 for sqrt(2 g H) of the water column and within
    the viscous limit 0.2 l0^2 / nu."""
    fl, tlo = sc["fluid"], sc["tank"]["interior"][0]
    if fl["dt"] == "auto":
        return
    l0 = fl["spacing"]
    g = math.sqrt(sum(v * v for v in fl["gravity"]))
    height = max(r["box"][1][-1] for r in fl["regions"]) - tlo[-1]
    u_ref = math.sqrt(2 * g * height) if g > 0 else 1.0
    courant = fl["dt"] * u_ref / l0
    if courant > 0.5:
        raise SceneError("fluid.dt", f"{fl['dt']} s is above the stability limit: Courant number "
                         f"{courant:.2f} > 0.5 for sqrt(2 g H) = {u_ref:.3g} m/s at spacing {l0} m "
                         f"(use dt <= {0.5 * l0 / u_ref:.3g} s or dt = \"auto\")")
    if fl["viscosity"] > 0 and fl["dt"] > 0.2 * l0 * l0 / fl["viscosity"]:
        raise SceneError("fluid.dt", f"{fl['dt']} s is above the viscous limit 0.2 l0^2/nu = "
                         f"{0.2 * l0 * l0 / fl['viscosity']:.3g} s")


def check_scene(sc: dict) -> None:
    """The checks that span keys, in order, on a resolved scene (SceneError naming the key). Writes
    nothing: the fluid's domain is set by the parser (mpsfem/scene.py, :func:`particle_domain`)."""
    _check_adapters(sc)
    if "tank" in sc:
        _check_in_tank(sc)
    if "fluid" not in sc:
        _check_structure_only(sc)
        _check_steps(sc)
        return
    _check_size(sc)
    _check_structure_placement(sc)
    _check_steps(sc)
    _check_boxes(sc)
    _check_fluid_left(sc)
    _check_structures_dry(sc)
    _check_probes(sc)
    _check_fixed_dt(sc)
