"""Kleefsman et al. (2005) / SPHERIC Test 2: a kleefsman_box_3d run against the measured MARIN record.

    mpsfem run kleefsman_box_3d --out runs/kleefsman_box_3d --single-process     # l0 = 0.025 m, 0-6 s
    python benchmarks/kleefsman_box_3d.py runs/kleefsman_box_3d/results.h5 --figure docs/figures/kleefsman_box_3d.png

Prints, for each 2 s window of the run (0-2, 2-4, 4-6 s, as far as it reaches), the mean absolute
difference of the water heights H1-H4 (mpsfem.analysis.gauge_height) from the record, over the
initial depth 0.55 m, and the mean pressures of P1-P8 against the record's (the first window from 0.6 s,
after the impact); then the arrival times of
the front at H3, H2, H1 (h first >= 0.05 m) and of the impact at P1 (p first >= 1000 Pa). With
--figure, the heights and the pressures P1, P3, P5, P7 (the sensors Kleefsman et al. plot; the run's
pressure as means over 10 ms bins, the record as shipped, every 5 ms) against time.
"""
from __future__ import annotations

import argparse

import numpy as np

from mpsfem import analysis as A
from mpsfem.verify import KLEEFSMAN_DEPTH, KLEEFSMAN_FRONT_LEVEL, KLEEFSMAN_IMPACT_LEVEL


def binned(t, p, width):
    """(bin centres, means) of p(t) over consecutive bins of ``width`` seconds (empty bins left out)."""
    k = np.floor(np.asarray(t) / width).astype(int)
    edges = np.flatnonzero(np.diff(k)) + 1
    groups = np.split(np.arange(len(t)), edges)
    return (np.array([(k[g[0]] + 0.5) * width for g in groups]), np.array([np.mean(p[g]) for g in groups]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="results.h5 of a kleefsman_box_3d run")
    ap.add_argument("--figure", help="write the comparison figure (PNG) here")
    args = ap.parse_args(argv)
    ref = A.kleefsman_reference()
    t, h = A.height_history(args.results)
    probes = {f"P{i}": A.probe_series(args.results, f"P{i}") for i in range(1, 9)}
    end = float(t[-1])
    windows = [(a, min(a + 2.0, end)) for a in (0.0, 2.0, 4.0) if a < end - 0.1]
    print("| window [s] | " + " | ".join(f"{g} mean abs / 0.55 m" for g in h) + " |")
    print("|---" * (len(h) + 1) + "|")
    for w in windows:
        errs = [A.mean_abs_difference(t, h[g], ref["t"], ref[g], w) / KLEEFSMAN_DEPTH for g in h]
        print(f"| {w[0]:g}-{w[1]:.3g} | " + " | ".join(f"{e:.4f}" for e in errs) + " |")
    print()
    print("| window [s] | " + " | ".join(f"{n} run / record [Pa]" for n in probes) + " |")
    print("|---" * (len(probes) + 1) + "|")
    for w in windows:
        w = (max(w[0], 0.6), w[1])  # after the impact (0.39-0.43 s on P1-P4 in the record)
        cells = [f"{A.window_mean(tp, p, w):.0f} / {A.window_mean(ref['t'], ref[n], w):.0f}"
                 for n, (tp, p) in probes.items()]
        print(f"| {w[0]:g}-{w[1]:.3g} | " + " | ".join(cells) + " |")
    print()
    for g in ("H3", "H2", "H1"):
        print(f"front at {g}: run {A.first_crossing(t, h[g], KLEEFSMAN_FRONT_LEVEL):.3f} s, "
              f"record {A.first_crossing(ref['t'], ref[g], KLEEFSMAN_FRONT_LEVEL):.3f} s")
    tp, p1 = probes["P1"]
    print(f"impact at P1: run {A.first_crossing(tp, p1, KLEEFSMAN_IMPACT_LEVEL):.3f} s, "
          f"record {A.first_crossing(ref['t'], ref['P1'], KLEEFSMAN_IMPACT_LEVEL):.3f} s; "
          f"peak run {p1.max():.0f} Pa at {tp[np.argmax(p1)]:.3f} s, record {ref['P1'].max():.0f} Pa")
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        sc = A.scene_of(args.results)
        fig, axes = plt.subplots(2, 4, figsize=(13, 5.5), sharex=True)
        for ax, g in zip(axes[0], h):
            ax.plot(ref["t"], ref[g], color="0.4", lw=0.8, label="MARIN record")
            ax.plot(t, h[g], color="C0", lw=1.0, label=f"MPS, l0 = {sc['fluid']['spacing']:g} m")
            ax.set_title(f"{g}, x = {A.KLEEFSMAN_GAUGES[g][0]} m")
            ax.set_ylabel("water height [m]")
        for ax, n in zip(axes[1], ("P1", "P3", "P5", "P7")):
            ax.plot(ref["t"], ref[n], color="0.4", lw=0.6)
            ax.plot(*binned(*probes[n], 0.01), color="C3", lw=0.8)
            ax.set_title(n)
            ax.set_ylabel("pressure [Pa]")
            ax.set_xlabel("t [s]")
            ax.set_ylim(-500, 12000 if n in ("P1", "P3") else 4000)
        axes[0][0].legend(fontsize=7)
        for ax in axes.flat:
            ax.set_xlim(0, max(end, 1.0))
            ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=80)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
