"""Load on a plate wet on one side: the figures of docs/method.md ("Structure particles").

A cantilever plate clamped on the floor holds back 0.5 m of still water (spacing 0.02 m), dry on
its other face; window means over 0.75-1.5 s for 2 and 3 particle layers, serial-explicit (heavy
plate) and implicit coupling:

    python benchmarks/interface_load.py            # the four cases, one table
    python benchmarks/interface_load.py --json

Columns: resultant / (rho g H^2/2); tip / Euler-Bernoulli under the hydrostatic triangle;
wet-face pressure / rho g (H - y) for 0.1 < y < 0.4 m (min, mean, max); the integral of the
wetted face pressures / the fluid's reaction force; window-to-window load swing (std of the
difference / mean).
"""
from __future__ import annotations

import argparse
import json
import time

from coupler.verify_coupled import ONE_SIDED_CASES, one_sided_plate, one_sided_summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for (layers, scheme) in ONE_SIDED_CASES:
        t0 = time.perf_counter()
        r = one_sided_summary(one_sided_plate(layers, scheme))
        r.update(layers=layers, scheme=scheme, wall=time.perf_counter() - t0)
        rows.append(r)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print("| layers | scheme | resultant / rho g H^2/2 | tip / EB | wet-face p / rho g (H-y) (min-mean-max) "
          "| face integral / reaction | load swing | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['layers']} | {r['scheme']} | {r['load']:.3f} | {r['tip']:.3f} | {r['wet_p_min']:.3f}-"
              f"{r['wet_p_mean']:.3f}-{r['wet_p_max']:.3f} | {r['face_over_fluid']:.3f} | {r['swing']:.3f} "
              f"| {r['wall']:.1f} |")


if __name__ == "__main__":
    main()
