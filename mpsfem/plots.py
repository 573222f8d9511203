"""``mpsfem plot DIR``: figures of one run's results.h5, written into ``DIR/plots/`` (PNG by default).

* ``snapshot_NN_t<time>.png`` and ``snapshots.png`` (all of them as panels): particles at the
  frames nearest to the requested times (a 3D run in two views, a side view x-z from the front and
  a plan view x-y from below, which shows the floor's pressure; walls behind, dummies left out),
  fluid coloured by pressure on one colour scale, wall
  and dummy particles grey, structure-surface particles magenta, and each structure's centre
  line (``/structure/<name>/nodes`` at the nearest saved time) drawn on top. Default times: the
  paper's Fig. 3 times (0.5, 0.75, 1, 1.5, 2.5, 3.75, 6.25, 10 s) for a coupled scene, those
  within the run (when at least three are); otherwise six frames evenly spaced over the run.
* ``tip_displacement.png`` (tip x and y displacement against time), ``R_theta.png`` (root-to-tip
  distance R and angle theta against time), ``tip_trajectory.png`` (tip y against tip x
  displacement), ``structure_shapes.png`` (centre lines at six times) for scenes with structures.
* ``probes.png``: probe pressures against time, for scenes with probes.
* ``surge_front.png``: for a dam break (a fluid scene with one region narrower than the tank,
  on its floor and against its left wall), the surge front Z = z/a against T = t sqrt(2g/a)
  with the Martin & Moyce (1952) data.
* ``animation.gif``: the particle frames (matplotlib's PillowWriter; skipped with a note when
  pillow is missing, or with ``--no-animation``).

Options: ``--format png|pdf|svg`` (every figure but the GIF), ``--dpi`` (raster output: PNG and
the GIF's frames are drawn at it; default 150), ``--magnify M`` (structure deflections drawn M times
their size in the snapshots, the animation and structure_shapes, said in the titles). Pressure
is coloured with viridis (perceptually uniform, Smith & van der Walt 2015) on one scale for all
snapshots and the animation: from min(0, the 0.5th percentile) to the 99.5th percentile of the
fluid pressure over the snapshot frames and up to 12 frames evenly spaced over the run. Axes never use an offset
("1e-6 + 2.9999e-1"): tick labels are the plain values.

The file is opened read-only without HDF5 file locking, so a run still in progress can be
plotted: everything is drawn from what has been flushed so far (frames whose datasets are not
all there yet are skipped; time series of unequal lengths are cut to the shortest; the reading
is :mod:`mpsfem.results`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mpsfem.results import (ResultsError, frame_index, open_results, probe_data, read_frame, results_path,
                                 scene_from, structure_series)

PAPER_TIMES = (0.5, 0.75, 1.0, 1.5, 2.5, 3.75, 6.25, 10.0)
MAX_ANIMATION_FRAMES = 150
FORMATS = ("png", "pdf", "svg")
PRESSURE_CMAP = "viridis"
NORM_FRAMES = 12  # frames evenly spaced over the run that set the shared pressure scale
_OPTS = {"format": "png", "dpi": 150, "magnify": 1.0}  # set by plot_run for the one call


class PlotError(ResultsError):
    """Bad input of ``mpsfem plot``, or no readable results.h5 (one line, exit code 2)."""


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


# --------------------------------------------------------------------------- drawing helpers
def magnified(nodes, reference, factor: float):
    """Centre-line nodes with the deflection from ``reference`` scaled by ``factor``."""
    nodes = np.asarray(nodes, float)
    if reference is None or factor == 1.0:
        return nodes
    ref = np.asarray(reference, float)[..., : nodes.shape[-1]]
    return ref + factor * (nodes - ref)


def _magnify_label():
    m = _OPTS["magnify"]
    return "" if m == 1.0 else f", deflection x {m:g}"


# --------------------------------------------------------------------------- choosing
def is_dam_break(sc: dict) -> bool:
    """A fluid scene without structures whose one region is narrower than the tank and
    stands on its floor against its left wall (the Martin & Moyce set-up)."""
    fl = sc.get("fluid")
    if not fl or sc.get("structures") or len(fl.get("regions", [])) != 1 or "tank" not in sc:
        return False
    (rlo, rhi), (tlo, thi) = fl["regions"][0]["box"], sc["tank"]["interior"]
    tol = 1e-6 + 0.5 * fl["spacing"]
    return (abs(rlo[0] - tlo[0]) <= tol and abs(rlo[-1] - tlo[-1]) <= tol
            and rhi[0] < thi[0] - 2 * fl["spacing"])


def default_times(sc: dict, frame_times, n: int = 6):
    """The paper's times (those within the run) for a coupled scene, else ``n`` evenly spaced frames."""
    if not len(frame_times):
        return []
    t_last = frame_times[-1]
    if sc.get("fluid") and sc.get("structures"):
        interval = sc.get("scene", {}).get("output_interval", 0.0)
        times = [t for t in PAPER_TIMES if t <= t_last + 0.5 * interval + 1e-9]
        if len(times) >= 3:  # a short run gets evenly spaced frames instead
            return times
    k = np.unique(np.round(np.linspace(0, len(frame_times) - 1, min(n, len(frame_times)))).astype(int))
    return [frame_times[i] for i in k]


def nearest(times, t) -> int:
    times = np.asarray(times)
    return int(np.argmin(np.abs(times - t)))


def parse_times(text) -> list:
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise PlotError(f"--times must be comma-separated numbers (got {text!r})") from None
    if not vals or not all(math.isfinite(v) and v >= 0 for v in vals):
        raise PlotError(f"--times must be comma-separated numbers >= 0 (got {text!r})")
    return vals


# --------------------------------------------------------------------------- drawing
# 3: a red that is not a colour of viridis
KIND_STYLE = {1: ("#b8b8b8", "wall"), 2: ("#7a7a7a", "dummy"), 3: ("#e8112d", "structure surface")}


def _marker_area(ax, fig, spacing):
    """Scatter marker area (points^2) of a disc one spacing across, in the current axes."""
    x0, x1 = ax.get_xlim()
    width_in = ax.get_position().width * fig.get_figwidth()
    d_pt = spacing / max(x1 - x0, 1e-12) * width_in * 72.0
    return max(0.3, 0.9 * d_pt ** 2)


def _bounds(frame, structs):
    pts = [frame["position"]]
    for d in structs.values():
        pts.append(d["nodes"].reshape(-1, d["nodes"].shape[-1]))
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.02 * max(hi - lo)
    return lo - pad, hi + pad


# the views of a frame: (horizontal axis, vertical axis, depth axis or None, title); in 3D a side view
# x-z seen from the front (y = min) and a plan view x-y seen from below (the lowest particle of each
# column in front: the floor's pressure), since seen from above every column would show its free surface
VIEWS = {2: ((0, 1, None, ""),),
         3: ((0, 2, 1, "side view x-z"), (0, 1, 2, "plan view x-y, from below"))}
AXES = "xyz"


def views(frame):
    """The views of a frame of this dimension (:data:`VIEWS`)."""
    return VIEWS[frame["position"].shape[1]]


def draw_particles(ax, fig, frame, spacing, norm, cmap, structs, t, bounds, view=VIEWS[2][0]):
    """One snapshot: solids grey, fluid by pressure, structure centre lines on top. A 3D frame is
    drawn in the ``view`` of :data:`VIEWS`: its walls (no dummies) behind, the fluid in depth order."""
    from matplotlib import patheffects

    pos, kind, p = frame["position"], frame["kind"], frame["pressure"]
    h, v, depth, label = view
    lo, hi = bounds
    ax.set_xlim(lo[h], hi[h])
    ax.set_ylim(lo[v], hi[v])
    ax.set_aspect("equal")
    s = _marker_area(ax, fig, spacing)
    for k, (colour, _) in KIND_STYLE.items():
        sel = kind == k
        if sel.any() and not (depth is not None and k == 2):
            ax.scatter(pos[sel, h], pos[sel, v], s=s, c=colour, linewidths=0, zorder=1)
    sel = np.flatnonzero(kind == 0)
    if depth is not None:  # far particles first, so that the near ones are drawn over them
        sel = sel[np.argsort(-pos[sel, depth], kind="stable")]
    sc = ax.scatter(pos[sel, h], pos[sel, v], s=s, c=p[sel], cmap=cmap, norm=norm, linewidths=0, zorder=2)
    for name, d in structs.items():
        j = nearest(d["time"], t)
        xy = magnified(d["nodes"][j], d.get("reference"), _OPTS["magnify"])
        if xy.shape[-1] == 3:  # a plate's node grid, projected on the view
            ax.plot(xy[:, h], xy[:, v], "o", color="white", mec="black", mew=0.5, ms=2.5, zorder=4, label=name)
            continue
        halo = [patheffects.Stroke(linewidth=4.0, foreground="black"), patheffects.Normal()]
        ax.plot(xy[:, 0], xy[:, 1], "-", color="white", lw=2.0, zorder=4, label=name, path_effects=halo)
        ax.plot(xy[-1, 0], xy[-1, 1], "o", color="white", mec="black", ms=4, zorder=5)
    ax.set_title(f"t = {t:.4g} s{_magnify_label() if structs else ''}{', ' + label if label else ''}", fontsize=9)
    ax.set_xlabel(f"{AXES[h]} [m]", fontsize=8)
    ax.set_ylabel(f"{AXES[v]} [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    return sc


def _aspect(bounds, view):
    return (bounds[1][view[1]] - bounds[0][view[1]]) / max(bounds[1][view[0]] - bounds[0][view[0]], 1e-12)


def _pressure_norm(frames):
    import matplotlib.colors as mcolors

    vals = np.concatenate([fr["pressure"][fr["kind"] == 0] for fr in frames] or [np.zeros(1)])
    vals = vals[np.isfinite(vals)]
    vmax = float(np.percentile(vals, 99.5)) if len(vals) else 1.0
    vmin = min(0.0, float(np.percentile(vals, 0.5))) if len(vals) else 0.0
    if not vmax > vmin:
        vmax = vmin + 1.0
    return mcolors.Normalize(vmin=vmin, vmax=vmax)


def _time_label(d):
    return ("time = load factor x t_end [s]" if "load_factor" in d else "t [s]")


def plot_structures(structs, outdir, files):
    import matplotlib.pyplot as plt

    # the two components drawn: x and the vertical one (y in 2D, z in 3D)
    i, j = (0, 2) if next(iter(structs.values()))["tip"].shape[-1] == 3 else (0, 1)
    X, Y = AXES[i], AXES[j]
    files.append(_two_panels(structs, (lambda d: d["tip"][:, i], f"tip {X} displacement [m]"),
                             (lambda d: d["tip"][:, j], f"tip {Y} displacement [m]"), outdir / "tip_displacement.png"))
    files.append(_two_panels(structs, (lambda d: d["R"], "R [m] (root to tip)"),
                             (lambda d: d["theta"], "theta [deg]"), outdir / "R_theta.png"))

    fig, ax = plt.subplots(figsize=(5.5, 5))
    for name, d in structs.items():
        ax.plot(d["tip"][:, i], d["tip"][:, j], "-", lw=1, label=name)
        ax.plot(d["tip"][0, i], d["tip"][0, j], "o", color="green", ms=4)
        ax.plot(d["tip"][-1, i], d["tip"][-1, j], "s", color="red", ms=4)
    ax.set_title("tip trajectory (circle: start, square: end)", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    files.append(_panel(fig, ax, f"tip {X} displacement [m]", f"tip {Y} displacement [m]",
                        outdir / "tip_trajectory.png"))

    fig, ax = plt.subplots(figsize=(6, 5))
    cmap = plt.get_cmap("viridis")
    for name, d in structs.items():
        idx = np.unique(np.round(np.linspace(0, len(d["time"]) - 1, min(6, len(d["time"])))).astype(int))
        for c, k in enumerate(idx):
            when = (f"load factor {d['load_factor'][k]:.3g}" if "load_factor" in d
                    else f"t = {d['time'][k]:.3g} s")
            xy = magnified(d["nodes"][k], d.get("reference"), _OPTS["magnify"])
            ax.plot(xy[:, i], xy[:, j], "-" if xy.shape[-1] == 2 else ".", color=cmap(c / max(1, len(idx) - 1)),
                    label=f"{name}, {when}")
    ax.set_aspect("equal", adjustable="datalim")
    if _OPTS["magnify"] != 1.0:
        ax.set_title(f"centre lines (deflection x {_OPTS['magnify']:g})", fontsize=9)
    files.append(_panel(fig, ax, f"{X} [m]", f"{Y} [m]", outdir / "structure_shapes.png", legend=7))


def plot_probes(probes, outdir, files):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (t, p) in probes.items():
        ax.plot(t, p, lw=0.8, label=name)
    files.append(_panel(fig, ax, "t [s]", "pressure [Pa]", outdir / "probes.png"))


def plot_surge_front(f, sc, index, outdir, files):
    import matplotlib.pyplot as plt

    from mpsfem.analysis import martin_moyce, surge_front

    fl = sc["fluid"]
    lo = sc["tank"]["interior"][0]
    a = fl["regions"][0]["box"][1][0] - lo[0]
    g = math.hypot(*fl["gravity"])
    ts, zs = [], []
    for t, name in index:
        fr = read_frame(f, name)
        ts.append(t)
        zs.append(surge_front(fr["position"], fr["kind"], fl["spacing"], lo[-1], lo[0]))
    T = np.array(ts) * math.sqrt(2 * g / a)
    Z = np.array(zs) / a
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(T, Z, "-", color="C0", label=f"MPS, l0 = {fl['spacing']:g} m")
    t_max = 1.15 * float(np.nanmax(T)) if len(T) else 1.0
    for (label, (tr, zr)), m in zip(martin_moyce().items(), "os^v"):
        sel = tr <= t_max
        tr, zr = tr[sel], zr[sel]
        ax.plot(tr, zr, m, mfc="none", color="black", ms=5, label=f"Martin & Moyce 1952, {label}")
    files.append(_panel(fig, ax, "T = t sqrt(2 g / a)", "Z = z / a", outdir / "surge_front.png"))


def _two_panels(structs, top, bottom, path):
    """Two stacked time series (``(value of structure data, y label)`` each) of every structure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, (value, label) in zip(axes, (top, bottom)):
        for name, d in structs.items():
            ax.plot(d["time"], value(d), label=name)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel(_time_label(next(iter(structs.values()))))
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _panel(fig, ax, xlabel: str, ylabel: str, path, legend: float = 8):
    """Finish a one-panel figure (axis labels, grid, legend of that font size) and :func:`_save` it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path):
    """Save in the chosen format (the name's suffix follows it) at the chosen dpi, and close."""
    import matplotlib.pyplot as plt

    path = Path(path).with_suffix("." + _OPTS["format"])
    fig.savefig(path, dpi=_OPTS["dpi"])
    plt.close(fig)
    return path


def snapshot_picks(sc, index, times, notes):
    """Indices into ``index`` of the frames nearest to ``times`` (those beyond the run noted)."""
    ftimes = [t for t, _ in index]
    picks = []
    for t in times:
        interval = sc.get("scene", {}).get("output_interval", 0.0)
        if t > ftimes[-1] + 0.5 * interval + 1e-9:
            notes.append(f"t = {t:g} s is beyond the last frame (t = {ftimes[-1]:.4g} s); skipped")
            continue
        j = nearest(ftimes, t)
        if j not in picks:
            picks.append(j)
    return picks


def shared_norm(f, index, picks):
    """The one pressure scale of the snapshots and the animation (see the module docstring)."""
    k = np.unique(np.round(np.linspace(0, len(index) - 1, min(NORM_FRAMES, len(index)))).astype(int))
    return _pressure_norm([read_frame(f, index[j][1]) for j in sorted(set(k.tolist()) | set(picks))])


def plot_snapshots(f, sc, index, picks, structs, outdir, files, norm):
    import matplotlib.pyplot as plt

    if not picks:
        return
    for old in outdir.glob(f"snapshot_*.{_OPTS['format']}"):  # those of an earlier call
        old.unlink()
    frames = [read_frame(f, index[j][1]) for j in picks]
    spacing = sc.get("fluid", {}).get("spacing", 0.01)
    cmap = plt.get_cmap(PRESSURE_CMAP)
    bounds = _bounds(frames[0], structs)
    vs = views(frames[0])
    aspects = [_aspect(bounds, vw) for vw in vs]
    for n, (j, fr) in enumerate(zip(picks, frames)):
        t = index[j][0]
        heights = [max(2.5, min(8.0, 6.5 * a + 1.0)) for a in aspects]
        fig, axes = plt.subplots(len(vs), 1, figsize=(8, sum(heights)), squeeze=False,
                                 gridspec_kw={"height_ratios": heights})
        if len(vs) == 1:
            fig.subplots_adjust(left=0.1, right=0.88, bottom=0.12, top=0.92)
        for ax, vw in zip(axes[:, 0], vs):
            sc_ = draw_particles(ax, fig, fr, spacing, norm, cmap, structs, t, bounds, vw)
            fig.colorbar(sc_, ax=ax, label="pressure [Pa]", shrink=0.8)
        if len(vs) > 1:
            fig.tight_layout()
        files.append(_save(fig, outdir / f"snapshot_{n:02d}_t{t:.4f}.png"))
    if len(vs) == 1:  # 2D: the frames in two columns; 3D: a row a frame, its views side by side
        ncol = 2 if len(frames) > 1 else 1
        nrow = math.ceil(len(frames) / ncol)
        panels = [(j, fr, vs[0]) for j, fr in zip(picks, frames)]
        row_height = max(2.0, 4.2 * aspects[0] + 0.8)
    else:
        ncol, nrow = len(vs), len(frames)
        panels = [(j, fr, vw) for j, fr in zip(picks, frames) for vw in vs]
        row_height = max(2.0, 4.2 * max(aspects) + 0.8)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, row_height * nrow), squeeze=False)
    for ax, (j, fr, vw) in zip(axes.flat, panels):
        sc_ = draw_particles(ax, fig, fr, spacing, norm, cmap, structs, index[j][0], bounds, vw)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    fig.colorbar(sc_, ax=axes.ravel().tolist(), label="pressure [Pa]", shrink=0.6)
    files.append(_save(fig, outdir / "snapshots.png"))


def write_animation(f, sc, index, structs, outdir, files, notes, norm):
    import matplotlib.pyplot as plt

    try:
        import PIL  # noqa: F401
        from matplotlib.animation import PillowWriter
    except ImportError:
        notes.append("animation skipped: pillow is not installed (pip install pillow)")
        return
    step = max(1, math.ceil(len(index) / MAX_ANIMATION_FRAMES))
    picks = list(range(0, len(index), step))
    if picks[-1] != len(index) - 1:
        picks.append(len(index) - 1)
    first = read_frame(f, index[picks[0]][1])
    spacing = sc.get("fluid", {}).get("spacing", 0.01)
    cmap = plt.get_cmap(PRESSURE_CMAP)
    bounds = _bounds(first, structs)
    view = views(first)[0]  # 3D: the side view
    aspect = _aspect(bounds, view)
    fig, ax = plt.subplots(figsize=(6.4, max(2.5, min(7.0, 5.0 * aspect + 1.0))))
    fig.subplots_adjust(left=0.12, right=0.86, bottom=0.12, top=0.92)
    path = outdir / "animation.gif"
    writer = PillowWriter(fps=10)
    cbar = None
    with writer.saving(fig, str(path), dpi=min(_OPTS["dpi"], 100)):
        for j in picks:
            ax.clear()
            fr = first if j == picks[0] else read_frame(f, index[j][1])
            sc_ = draw_particles(ax, fig, fr, spacing, norm, cmap, structs, index[j][0], bounds, view)
            if cbar is None:
                cbar = fig.colorbar(sc_, ax=ax, label="pressure [Pa]", shrink=0.8)
            writer.grab_frame()
    plt.close(fig)
    files.append(path)


def plot_run(target, times=None, animation: bool = True, fmt: str = "png", dpi: float = 150,
             magnify: float = 1.0):
    """Write the figures of one run into ``<folder>/plots/``; return (files, notes)."""
    if not have_matplotlib():
        raise ImportError("matplotlib")
    if fmt not in FORMATS:
        raise PlotError(f"--format must be one of {', '.join(FORMATS)} (got {fmt!r})")
    if not (math.isfinite(dpi) and 10 <= dpi <= 2400):
        raise PlotError(f"--dpi must be a number from 10 to 2400 (got {dpi:g})")
    if not (math.isfinite(magnify) and magnify > 0):
        raise PlotError(f"--magnify must be a number > 0 (got {magnify:g})")
    import matplotlib

    matplotlib.use("Agg")
    saved = dict(_OPTS)
    _OPTS.update(format=fmt, dpi=dpi, magnify=float(magnify))
    try:
        with matplotlib.rc_context({"axes.formatter.useoffset": False}):
            return _plot_run(target, times, animation)
    finally:
        _OPTS.update(saved)


def _plot_run(target, times, animation):
    h5 = results_path(target)
    outdir = h5.parent / "plots"
    outdir.mkdir(exist_ok=True)
    files, notes = [], []
    f = open_results(h5)
    try:
        status = f.attrs.get("status", "unknown")
        if status == "running":
            notes.append("the run is still in progress: plotted what has been written so far")
        sc = scene_from(f)
        index = frame_index(f)
        structs = structure_series(f)
        probes = probe_data(f)
        norm = None
        if index:
            ts = default_times(sc, [t for t, _ in index]) if times is None else times
            picks = snapshot_picks(sc, index, ts, notes)
            norm = shared_norm(f, index, picks)
            plot_snapshots(f, sc, index, picks, structs, outdir, files, norm)
        elif sc.get("fluid"):
            notes.append("no particle frames in results.h5 (output.frames = false, or none written yet)")
        if structs:
            plot_structures(structs, outdir, files)
        if probes and any(len(t) for t, _ in probes.values()):
            plot_probes(probes, outdir, files)
        if index and is_dam_break(sc):
            plot_surge_front(f, sc, index, outdir, files)
        if index and animation:
            write_animation(f, sc, index, structs, outdir, files, notes, norm)
    finally:
        f.close()
    return files, notes
