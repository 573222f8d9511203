"""Is the fluid's response to the interface motion smooth enough for an implicit window to converge?

    python benchmarks/interface_newton.py [SCENE] [--window W] [--set key=value ...] [--newton 6]

runs the scene (default: walhorn_obstacle at structures.0.density = 50, implicit, "warn") up to
window W (default 141, an impact window that stalls at a residual of 1e-2 when the fluid decides
again in every iteration) and solves that window again by Newton's method on the
interface fixed point d = S(F(d)), from the window's predictor, with the Jacobian of every
interface unknown by finite differences (step 1e-4 of the window's displacement). For each Newton
iteration it prints the relative residual |S(F(d)) - d| / |S(F(d)) - d_n| and the spectral radius
of the Jacobian. A smooth map converges quadratically; a response that jumps with the iterate
stalls. Compare `--set fluid.freeze_in_iterations=false` (every iteration decides its free-surface
flags, dry structure particles and colliding pairs again).
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

import coupler.schemes.coupling as S
from coupler.schemes.implicit import Implicit
from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene

DEFAULT = ["scene.t_end=0.3", "structures.0.density=50.0", 'coupling.scheme="implicit"',
           'coupling.on_nonconvergence="warn"']


class _Done(Exception):
    pass


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="walhorn_obstacle")
    ap.add_argument("--window", type=int, default=141)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--newton", type=int, default=6)
    a = ap.parse_args(argv)
    orig = Implicit.window
    done = []

    def at_window(scheme, w, t, dt):
        self = scheme.c  # the Coupling the implicit scheme steps
        start = self.kin
        out = orig(scheme, w, t, dt)
        if w != a.window:
            return out
        print(f"window {w} (t = {t + dt:.4g} s): the coupling took {out.iterations} iterations to residual "
              f"{out.residual:.3g}")

        def fs(d):  # restore_state: the fluid replays the decisions of the window's first iteration
            self.fluid.restore_state()
            self.structure.restore_state()
            fo = self.fluid.advance(w, t, dt, {"kinematics": start,
                                               "end": S._unpack(d, self.names, self.sizes, self.scale)})
            so = self.structure.advance(w, t, dt, {"loads": fo["loads"]})
            return S._pack(so["kinematics"], self.names, self.scale)

        d_n = S._pack(start, self.names, self.scale)
        guess = S.predict(start, dt, self.s.predictor)
        d = S._pack(guess, self.names, self.scale)
        scale = float(np.linalg.norm(fs(d) - d_n))
        print(f"{len(d)} interface unknowns; Newton from the predictor:")
        for k in range(a.newton):
            f = fs(d)
            r = f - d
            h = 1e-4 * scale
            J = np.stack([(fs(d + h * e) - f) / h for e in np.eye(len(d))], axis=1)
            rho = float(np.abs(np.linalg.eigvals(J)).max())
            print(f"  Newton {k}: residual {np.linalg.norm(r) / max(np.linalg.norm(f - d_n), 1e-300):.3g}, "
                  f"spectral radius of the Jacobian {rho:.3g}", flush=True)
            d = d + np.linalg.solve(np.eye(len(d)) - J, r)
        done.append(w)
        raise _Done

    Implicit.window = at_window
    with tempfile.TemporaryDirectory() as out:
        try:
            res = run_coupled(load_scene(a.scene, DEFAULT + a.set + ["output.frames=false",
                                                                   "coupling.checkpoint_interval=0"]),
                              out, quiet=True)
        except _Done:
            return
    if not done:  # (a runner that reports the exception as the run's end lands here too)
        print(f"the run ended before window {a.window}: {res.status} {res.message}")


if __name__ == "__main__":
    main()
