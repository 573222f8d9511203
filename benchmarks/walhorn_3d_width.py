"""The Walhorn obstacle extruded across tanks of several widths against the 2D scene (docs/validation.md).

For each (l0, particles across, t_end) runs ``walhorn_3d_histories`` of mpsfem/verify_coupled.py (the
2D scene and walhorn_obstacle_3d at the same spacing, dt, viscosity 0 and span) and prints a row: the 2D and
3D first peaks of the top-left corner's dx and their times, the 3D peak's difference, the delay tau (the
shift in [0, 10] ms that brings the histories closest), and the worst difference of the histories, shifted
by tau and unshifted, over the 2D peak.

    python benchmarks/walhorn_3d_width.py [--cases 0.006:4:0.26,0.006:8:0.26,0.006:16:0.26,0.006:32:0.26,0.004:4:0.3]

The 32-across case takes about 5 minutes of one core.
"""
from __future__ import annotations

import argparse

from mpsfem.verify_coupled import corner_difference, walhorn_3d_histories

DEFAULT = "0.006:4:0.26,0.006:8:0.26,0.006:16:0.26,0.006:32:0.26,0.004:4:0.3"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=DEFAULT, help="l0:across:t_end, comma-separated")
    a = ap.parse_args(argv)
    print("| l0 [m], across (width) | 2D peak [mm] at [s] | 3D peak [mm] at [s] | peak | delay | "
          "worst, shifted by the delay | worst, unshifted |")
    print("|---|---|---|---|---|---|---|")
    for case in a.cases.split(","):
        l0, across, t_end = (float(v) for v in case.split(":"))
        across = int(across)
        t2, d2, t3, d3 = walhorn_3d_histories(l0, across, t_end)
        peak2 = float(d2.max())
        worst, tau = corner_difference(t2, d2, t3, d3)
        print(f"| {l0:g}, {across} ({across * l0:.3g} m), to {t_end:g} s | "
              f"{1e3 * peak2:.2f} at {t2[d2.argmax()]:.3f} | "
              f"{1e3 * d3.max():.2f} at {t3[d3.argmax()]:.3f} | {100 * (d3.max() - peak2) / peak2:+.1f} % | "
              f"{1e3 * tau:.1f} ms | {100 * worst(tau):.1f} % | {100 * worst(0.0):.1f} % |", flush=True)


if __name__ == "__main__":
    main()
