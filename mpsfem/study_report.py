"""The report of ``mpsfem study`` (:mod:`mpsfem.study`): ``study.csv``, the Markdown table
``study.md``, the observed convergence order between consecutive resolutions and ``pareto.png``
(error against wall time, the Pareto front highlighted; needs matplotlib). Reads the measured
:class:`mpsfem.study.Run` rows; runs nothing.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

DATA_DESCRIPTION = {
    "dam_break": "Martin & Moyce (1952), worse of the two data sets, T in [1.5, 3.5]",
    "hydrostatic": "rho g h at the bottom probe (mean over the last quarter of the run)",
    "structure": "elastica table (static tip force) or Euler-Bernoulli f1 (free vibration)",
}


def data_description(kind: str, sc: dict) -> str:
    if kind == "structure" and sc.get("structure"):
        return ("the elastica table (tip at the full tip force), structure_fem/reference/elastica_tipload_table.csv"
                if sc["structure"]["static"] else "the Euler-Bernoulli f1 of the clamped-free beam (free vibration)")
    return DATA_DESCRIPTION[kind]


HEADLINE = {  # what "error" is, per scene kind (structures with data: f1_error in free vibration)
    "dam_break": "front_error",
    "hydrostatic": "bottom_error",
    "structure": "tip_error",
    "generic": "probe_rms_error",
}


def resolution(key: str, value: float):
    """Mesh size h of a varied key for the observed order: the value of a spacing or time step
    (``fluid.spacing``, ``*.dt``), 1 / value of an element count (``structures.N.elements``);
    None for other keys."""
    last = key.split(".")[-1]
    if last in ("spacing", "dt"):
        return float(value)
    if last == "elements":
        return 1.0 / float(value)
    return None


def convergence_orders(runs, varies) -> dict:
    """Observed order p = ln(e_a / e_b) / ln(h_a / h_b) between consecutive resolutions h
    (:func:`resolution`) when one key is varied ({run name: p} for the finer run of each pair)."""
    if len(varies) != 1:
        return {}
    key = varies[0][0]
    pts = []
    for r in runs:
        e = r.metrics.get("error", np.nan)
        if r.status != "completed" or not np.isfinite(e) or e <= 0:
            continue
        try:
            h = resolution(key, analysis_value(r.scene, key))
        except (TypeError, ValueError, KeyError, IndexError, ZeroDivisionError):
            return {}
        if h is None or not h > 0:
            return {}
        pts.append((h, e, r.name))
    pts.sort(reverse=True)
    return {b[2]: math.log(a[1] / b[1]) / math.log(a[0] / b[0]) for a, b in zip(pts, pts[1:]) if a[0] != b[0]}


def analysis_value(sc: dict, key: str):
    """The value of a dotted key in a resolved scene (integers index arrays)."""
    node = sc
    for part in key.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def headline(runs, kind, metric=None) -> str:
    """Name of the figure that is the headline "error" of the runs."""
    if metric:
        return metric
    for r in runs:
        if r.error_name:
            return r.error_name
    return HEADLINE.get(kind, "error")


def metric_names(runs) -> list:
    names = []
    for r in runs:
        for k in r.metrics:
            if k != "error" and k not in names:
                names.append(k)
    return names


def _fmt(v, digits=4):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.{digits}g}"
    return str(v)


def write_csv(path, runs, varies, ref_run, mode, order) -> Path:
    keys = [k for k, _ in varies]
    mnames = metric_names(runs)
    coupled = any(r.nonconverged is not None for r in runs)
    head = (["run"] + keys + ["status", "wall_time_s", "process_s", "steps", "particles", "error"] + mnames
            + (["mean_iterations", "nonconverged_windows", "oscillation"] if coupled else [])
            + ["order", "reference", "message"])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for r in runs:
            vals = dict(r.assignments)
            is_ref = mode == "finest" and r is ref_run
            w.writerow([r.name] + [vals[k] for k in keys]
                       + [r.status, _fmt(r.wall_time, 6), _fmt(r.process_s, 6), _fmt(r.steps), _fmt(r.particles),
                          _fmt(r.metrics.get("error"), 6)] + [_fmt(r.metrics.get(k), 6) for k in mnames]
                       + ([_fmt(r.mean_iterations, 4), _fmt(r.nonconverged), r.oscillation or ""] if coupled else [])
                       + [_fmt(order.get(r.name), 4), "yes" if is_ref else "", r.message])
    return Path(path)


def markdown(runs, varies, ref_run, mode, kind, order, command="", metric=None) -> str:
    keys = [k for k, _ in varies]
    mnames = metric_names(runs)
    what = headline(runs, kind, metric)
    ref_values = ", ".join(f"{k}={v}" for k, v in ref_run.assignments)
    ref_text = (f"reference data: {data_description(kind, runs[0].scene)}" if mode == "data"
                else f"reference: the finest run, {ref_run.name} ({ref_values})")
    lines = []
    if command:
        lines += [f"`{command}`", ""]
    lines += [f"Scene `{runs[0].scene['scene']['name']}` ({kind}); {ref_text}; error = {what}.", ""]
    parts = any(r.particles for r in runs)
    head = ["run"] + [f"`{k}`" for k in keys] + ["status", "wall [s]"] + (["particles"] if parts else []) + mnames
    coupled = any(r.nonconverged is not None for r in runs)
    if coupled:
        head += ["it/window", "not converged", "oscillation"]
    if order:
        head.append("order")
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in runs:
        vals = dict(r.assignments)
        name = r.name + (" (ref)" if mode == "finest" and r is ref_run else "")
        row = [name] + [vals[k] for k in keys] + [r.status, _fmt(r.wall_time, 3)]
        row += [_fmt(r.particles)] if parts else []
        row += [_fmt(r.metrics.get(k), 3) for k in mnames]
        if coupled:
            row += [_fmt(r.mean_iterations, 3), _fmt(r.nonconverged), r.oscillation or ""]
        if order:
            row.append(_fmt(order.get(r.name), 2))
        lines.append("| " + " | ".join(row) + " |")
    noted = [r for r in runs if r.message]
    if noted:
        lines.append("")
        for r in noted:
            lines.append(f"- {r.name}: {r.status}: {r.message}")
    return "\n".join(lines) + "\n"


def pareto_front(points) -> list:
    """Indices of the points (cost, error) not dominated by another (lower or equal in both,
    lower in one), in order of increasing cost."""
    idx = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in idx:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def write_pareto(path, runs, ref_run, mode, kind, metric=None):
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [r for r in runs if r.status == "completed" and np.isfinite(r.metrics.get("error", np.nan))
           and r.metrics["error"] > 0 and np.isfinite(r.wall_time)]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    if pts:
        xy = [(r.wall_time, r.metrics["error"]) for r in pts]
        front = pareto_front(xy)
        ax.plot([p[0] for p in xy], [p[1] for p in xy], "o", color="0.6", label="runs")
        fx = [xy[i][0] for i in front]
        fy = [xy[i][1] for i in front]
        ax.plot(fx, fy, "-o", color="C3", label="Pareto front")
        for r, (x, y) in zip(pts, xy):
            ax.annotate(r.name + ": " + ", ".join(f"{k.split('.')[-1]}={v}" for k, v in r.assignments), (x, y),
                        textcoords="offset points", xytext=(4, 4), fontsize=7)
        from matplotlib import ticker

        def plain(v, _pos, minor=False):
            if v <= 0:
                return ""
            lead = round(v / 10 ** math.floor(math.log10(v) + 1e-9), 6)
            return f"{v:g}" if not minor or lead in (2.0, 5.0) else ""

        for axis, vals in ((ax.xaxis, [p[0] for p in xy]), (ax.yaxis, [p[1] for p in xy])):
            if max(vals) > 10 * min(vals):  # log scales where the values span a decade
                (ax.set_xscale if axis is ax.xaxis else ax.set_yscale)("log")
                axis.set_major_formatter(ticker.FuncFormatter(plain))
                axis.set_minor_formatter(ticker.FuncFormatter(lambda v, p: plain(v, p, True)))
        ax.margins(0.12)
    else:
        ax.text(0.5, 0.5, "no run with a measured error", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("wall time of the run [s]")
    ax.set_ylabel(f"error ({headline(runs, kind, metric)})")
    ref = "data" if mode == "data" else f"finest run {ref_run.name} (not shown)"
    ax.set_title(f"{runs[0].scene['scene']['name']}: error against cost; reference {ref}", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    if pts:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
