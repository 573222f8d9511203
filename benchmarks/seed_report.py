"""The seed benchmark's table quantities (Zhang, Zou & Wan 2017; docs/seed_benchmark.md) taken
from the results.h5 of `mpsfem run elastic_window` runs, so that the report's numbers come from
the runs and not from reading plots.

    python benchmarks/seed_report.py /work/runs/elastic_window_005 /work/runs/elastic_window_0075
    python benchmarks/seed_report.py RUN_DIR --json

Works on a run still in progress (the file is opened without locking and every series is cut to
the samples written so far). Quantities, all from /structure/<name>/{time, tip, R, theta} and
/coupling/windows/{t, wall}:

* peak: time and value of the largest tip displacement |tip| and of the smallest chord angle
  theta (root to tip, from the horizontal; 90 deg at rest), the largest shortening of the root to
  tip distance R in % of its rest value (the paper: 4.54 % and 54.81 deg at t = 1.0 s);
* return: the smallest |tip| between 3 and 5 s, and at what time, in % of the peak (the paper:
  close to the initial position near t = 4 s);
* the largest |tip| between that return and 6.5 s (a second push of the sloshing water);
* settling: from 6.5 s to the end, the mean of |tip|, the range (max - min) of tip x and of theta;
* cost: particle counts, the simulated time reached, the wall time (the file's wall_time and the
  sum of the coupling windows' wall times) and wall seconds per simulated second, overall and per
  simulated second.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import tomllib

import h5py
import numpy as np

RETURN_WINDOW = (3.0, 5.0)
SETTLE_FROM = 6.5


def _cut(g, keys):
    data = {k: g[k][()] for k in keys if k in g}
    n = min(len(v) for v in data.values()) if data else 0
    return {k: v[:n] for k, v in data.items()}


def results_file(target) -> Path:
    p = Path(target)
    return p if p.suffix == ".h5" else p / "results.h5"


def seed_summary(target, name: str | None = None) -> dict:
    """The table quantities of one run (``target``: run folder or results.h5); ``name`` picks the
    structure (default: the first one)."""
    path = results_file(target)
    with h5py.File(path, "r", locking=False) as f:
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items() if k != "scene"}
        try:
            spacing = float(tomllib.loads(f.attrs["scene"])["fluid"]["spacing"])
        except (KeyError, ValueError, TypeError, tomllib.TOMLDecodeError):
            spacing = float("nan")
        grp = f["structure"]
        name = name or next(iter(grp))
        s = _cut(grp[name], ("time", "tip", "R", "theta"))
        w = _cut(f["coupling/windows"], ("t", "wall")) if "coupling/windows" in f else {}
    t, tip, R, theta = s["time"], s["tip"], s["R"], s["theta"]
    mag = np.hypot(tip[:, 0], tip[:, 1])
    out = {
        "run": str(path.parent),
        "structure": name,
        "spacing": spacing,
        "status": attrs.get("status"),
        "n_particles": attrs.get("n_particles"),
        "n_fluid": attrs.get("n_fluid"),
        "n_structure_particles": attrs.get("n_structure_particles"),
        "t_reached": float(t[-1]) if len(t) else 0.0,
        "wall_time": float(attrs.get("wall_time", np.nan)),
        "seconds_fluid": float(attrs.get("seconds_fluid", np.nan)),
        "seconds_structure": float(attrs.get("seconds_structure", np.nan)),
        "removed_particles": attrs.get("removed_particles"),
    }
    if not len(t):
        return out
    R0 = float(R[0])
    i_mag, i_th, i_R = int(np.argmax(mag)), int(np.argmin(theta)), int(np.argmin(R))
    out.update(
        t_peak_tip=float(t[i_mag]), peak_tip=[float(v) for v in tip[i_mag]], peak_tip_abs=float(mag[i_mag]),
        t_min_theta=float(t[i_th]), min_theta=float(theta[i_th]), theta0=float(theta[0]),
        t_max_R_shrink=float(t[i_R]), R0=R0, max_R_shrink_pct=float(100.0 * (R0 - R[i_R]) / R0),
        R_shrink_at_min_theta_pct=float(100.0 * (R0 - R[i_th]) / R0),
    )
    sel = (t >= RETURN_WINDOW[0]) & (t <= RETURN_WINDOW[1])
    if sel.any() and t[-1] >= RETURN_WINDOW[1]:
        j = np.flatnonzero(sel)[np.argmin(mag[sel])]
        out.update(t_return=float(t[j]), return_tip_abs=float(mag[j]), return_theta=float(theta[j]),
                   return_pct_of_peak=float(100.0 * mag[j] / mag[i_mag]) if mag[i_mag] > 0 else np.nan)
        after = (t > t[j]) & (t < SETTLE_FROM)
        if after.any():
            k = np.flatnonzero(after)[np.argmax(mag[after])]
            out.update(t_second_peak=float(t[k]), second_peak_tip_abs=float(mag[k]),
                       second_peak_theta=float(theta[k]))
    sel = t >= SETTLE_FROM
    if sel.sum() > 1:
        out.update(settle_mean_tip_abs=float(mag[sel].mean()),
                   settle_tip_x_range=float(np.ptp(tip[sel, 0])),
                   settle_theta_range=float(np.ptp(theta[sel])),
                   settle_theta_mean=float(theta[sel].mean()),
                   settle_until=float(t[-1]))
    if w and len(w["t"]):
        tw, wall = w["t"], w["wall"]
        out["wall_windows"] = float(wall.sum())
        out["wall_per_sim_s"] = float(wall.sum() / tw[-1]) if tw[-1] > 0 else np.nan
        seg = {}
        for a in range(int(np.ceil(tw[-1]))):
            m = (tw > a) & (tw <= a + 1)
            if m.any():
                seg[f"{a}-{a + 1}"] = float(wall[m].sum() / (tw[m][-1] - a))
        out["wall_per_sim_s_by_second"] = seg
    return out


def _f(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def markdown(rows) -> str:
    head = ["quantity", "paper"] + [Path(r["run"]).name for r in rows]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(label, paper, fn):
        lines.append("| " + " | ".join([label, paper] + [fn(r) for r in rows]) + " |")

    row("particle spacing [m]", "0.05", lambda r: _f(r.get("spacing"), "g"))
    row("particles (fluid)", "-", lambda r: f"{r.get('n_particles')} ({r.get('n_fluid')})")
    row("simulated time reached [s]", "10", lambda r: _f(r.get("t_reached"), ".2f") + f" ({r.get('status')})")
    row("time of the largest tip displacement [s]", "1.0", lambda r: _f(r.get("t_peak_tip"), ".3f"))
    row("largest tip displacement (x, y) [m]", "-",
        lambda r: ("(%.3f, %.3f)" % tuple(r["peak_tip"])) if "peak_tip" in r else "-")
    row("largest R shrink [%] (at t [s])", "4.54 (1.0)",
        lambda r: _f(r.get("max_R_shrink_pct"), ".2f") + " (" + _f(r.get("t_max_R_shrink"), ".3f") + ")")
    row("smallest theta [deg] (at t [s])", "54.81 (1.0)",
        lambda r: _f(r.get("min_theta"), ".1f") + " (" + _f(r.get("t_min_theta"), ".3f") + ")")
    row("return 3-5 s: smallest \\|tip\\| [m] (at t [s], % of peak)", "close to rest near 4.0",
        lambda r: _f(r.get("return_tip_abs"), ".3f") + " (" + _f(r.get("t_return"), ".2f") + ", "
        + _f(r.get("return_pct_of_peak"), ".0f") + " %)")
    row("theta at the return [deg]", "near 90", lambda r: _f(r.get("return_theta"), ".1f"))
    row("largest \\|tip\\| between the return and 6.5 s [m] (at t [s], theta [deg])", "-",
        lambda r: _f(r.get("second_peak_tip_abs"), ".3f") + " (" + _f(r.get("t_second_peak"), ".2f") + ", "
        + _f(r.get("second_peak_theta"), ".1f") + ")")
    row("from 6.5 s: mean \\|tip\\| [m], range of tip x [m]", "settles",
        lambda r: _f(r.get("settle_mean_tip_abs"), ".3f") + ", " + _f(r.get("settle_tip_x_range"), ".3f"))
    row("from 6.5 s: theta mean / range [deg]", "settles",
        lambda r: _f(r.get("settle_theta_mean"), ".1f") + " / " + _f(r.get("settle_theta_range"), ".1f"))
    row("wall time [s] (in the fluid solver; wall s per simulated s)", "-",
        lambda r: _f(r.get("wall_time"), ".0f") + " (" + _f(r.get("seconds_fluid"), ".0f") + "; "
        + _f(r.get("wall_per_sim_s"), ".0f") + ")")
    row("fluid particles removed (left the open top)", "-", lambda r: str(r.get("removed_particles", "-")))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run folders (or results.h5 files)")
    ap.add_argument("--structure", default=None)
    ap.add_argument("--json", action="store_true", help="print the quantities as JSON")
    a = ap.parse_args(argv)
    rows = [seed_summary(r, a.structure) for r in a.runs]
    print(json.dumps(rows, indent=1) if a.json else markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
