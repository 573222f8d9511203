"""Load on a plate wet on one side: the figures of docs/method.md ("Structure particles").

A cantilever plate clamped on the floor holds back 0.5 m of still water (spacing 0.02 m), dry on
its other face; window means over 0.75-1.5 s for 2 and 3 particle layers, serial-explicit (heavy
plate) and implicit coupling:

    python benchmarks/interface_load.py            # the four cases, one table
    python benchmarks/interface_load.py --json
    python benchmarks/interface_load.py --flap     # flap gate: flagged face particles, face vs reaction

Columns: resultant / (rho g H^2/2); tip / Euler-Bernoulli under the hydrostatic triangle;
wet-face pressure / rho g (H - y) for 0.1 < y < 0.4 m (min, mean, max); the integral of the
wetted face pressures / the fluid's reaction force; window-to-window load swing (std of the
difference / mean).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mpsfem.verify_coupled import ONE_SIDED_CASES, ONE_SIDED_PLATE, one_sided_plate, one_sided_summary


def flap_gate(t_end=1.5):
    """A plate clamped at its top (y = 0.75 m, 0.65 m long, 2 layers) holds back the same water,
    which escapes under it; implicit coupling. Per 0.25 s: share of the wetted face particles taken
    for free surface, share with P = 0, the fluid's reaction force and the face pressure integral."""
    from adapters import create
    from coupler.runs.coupled import participant_configs, settings
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle
    from mpsfem.scene import apply_override, parse_toml, resolve

    text = (ONE_SIDED_PLATE.replace("[0.0, 0.0], [1.0, 0.8]", "[0.0, 0.0], [1.5, 0.8]")
            .replace("root = [0.51, 0.0]\ndirection = [0.0, 1.0]\nlength = 0.7",
                     "root = [0.51, 0.75]\ndirection = [0.0, -1.0]\nlength = 0.65")
            .replace("thickness = 0.06", "thickness = 0.04"))
    raw = parse_toml(text, "flap_gate")
    for ov in (f"scene.t_end={t_end}", "coupling.scheme='implicit'"):
        apply_override(raw, ov)
    sc = resolve(raw)
    fluid = LocalHandle("fluid", create("fluid", "mps"))
    structure = LocalHandle("structure", create("structure", "beam"))
    rows = []

    def on_window(rec, fo, so):
        s = fluid.p.solver
        bi = fluid.p.interfaces[0]
        _, _, p = s.structure_state()
        w = s.structure_wetted() & bi.right  # direction (0, -1): the right face looks at the water
        n = max(int(w.sum()), 1)
        rows.append((rec.t, (s.surface[s._struct_idx] & w).sum() / n, ((p == 0) & w).sum() / n,
                     fo["interface"]["plate"]["force_fluid"][0], fo["interface"]["plate"]["force_face"][0]))

    c = Coupling(settings(sc), fluid, structure, on_window=on_window)
    c.initialize(*participant_configs(sc))
    c.run()
    r = np.array(rows)
    print("| t [s] | wetted face particles flagged surface | with P = 0 | reaction [N/m] | face integral [N/m] |")
    print("|---|---|---|---|---|")
    for t0 in np.arange(0.0, t_end - 1e-9, 0.25):
        sel = (r[:, 0] > t0) & (r[:, 0] <= t0 + 0.25)
        print(f"| {t0:.2f}-{t0 + 0.25:.2f} | {r[sel, 1].mean():.2f} | {r[sel, 2].mean():.2f} | {r[sel, 3].mean():.1f} "
              f"| {r[sel, 4].mean():.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--flap", action="store_true", help="the flap-gate flow instead of the still-water table")
    args = ap.parse_args(argv)
    if args.flap:
        flap_gate()
        return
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
