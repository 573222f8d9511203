"""Is an implicit window that does not converge the fluid's fault or the update's?

    python benchmarks/interface_newton.py [SCENE] [--set key=value ...] [--newton 6]

runs the scene (default: walhorn_obstacle at structures.0.density = 50, implicit, to 0.14 s) and,
at its first window that misses the coupling tolerance, solves that window again by Newton's
method on the interface fixed point d = S(F(d)) with the Jacobian of every interface unknown by
finite differences (step 1e-4 of the window's displacement). For each Newton iteration it prints
the relative residual |S(F(d)) - d| / |S(F(d)) - d_n| and the spectral radius of the Jacobian. A
smooth map converges quadratically; a response that jumps with the iterate stalls.
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

import coupler.schemes.coupling as S
from coupler.runs.coupled import run_coupled
from coupler.app.scene import load_scene

DEFAULT = ["scene.t_end=0.14", "structures.0.density=50.0", 'coupling.scheme="implicit"',
           'coupling.on_nonconvergence="warn"']


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="walhorn_obstacle")
    ap.add_argument("--set", action="append", default=None)
    ap.add_argument("--newton", type=int, default=6)
    a = ap.parse_args(argv)
    sets = DEFAULT if a.set is None else a.set
    orig = S.Coupling._nonconverged
    done = []

    def at_first(self, w, t_end, res):
        if not done:
            done.append(w)
            t, dt = self.window_span(w)
            start = self.kin

            def fs(d):
                self.fluid.restore_state()
                self.structure.restore_state()
                fo = self.fluid.advance(w, t, dt, {"kinematics": start, "end": S._unpack(d, self.names, self.sizes,
                                                                                            self.scale)})
                so = self.structure.advance(w, t, dt, {"loads": fo["loads"]})
                return S._pack(so["kinematics"], self.names, self.scale)

            d_n = S._pack(start, self.names, self.scale)
            guess = {n: {"x": np.asarray(k["x"]) + dt * np.asarray(k["v"]) + 0.5 * dt * dt * np.asarray(k["a"]),
                         "theta": np.asarray(k["theta"]) + dt * np.asarray(k["omega"])
                         + 0.5 * dt * dt * np.asarray(k["alpha"])} for n, k in start.items()}
            d = S._pack(guess, self.names, self.scale)
            scale = float(np.linalg.norm(d - d_n))
            print(f"window {w} (t = {t_end:.4g} s): IQN-ILS ended at residual {res:.3g}; {len(d)} interface unknowns")
            for k in range(a.newton):
                f = fs(d)
                r = f - d
                h = 1e-4 * scale
                J = np.stack([(fs(d + h * e) - f) / h for e in np.eye(len(d))], axis=1)
                rho = float(np.abs(np.linalg.eigvals(J)).max())
                print(f"  Newton {k}: residual {np.linalg.norm(r) / max(np.linalg.norm(f - d_n), 1e-300):.3g}, "
                      f"spectral radius of the Jacobian {rho:.3g}", flush=True)
                d = d + np.linalg.solve(np.eye(len(d)) - J, r)
            fs(d)
        return orig(self, w, t_end, res)

    S.Coupling._nonconverged = at_first
    with tempfile.TemporaryDirectory() as out:
        run_coupled(load_scene(a.scene, sets + ["output.frames=false", "coupling.checkpoint_interval=0"]), out,
                    quiet=True)
    if not done:
        print("every window converged")


if __name__ == "__main__":
    main()
