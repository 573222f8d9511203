"""The implicit coupling scheme: fixed-point iterations within a window (docs/coupling.md).

Within a window, fixed-point iterations on the end-of-window interface displacement d (node
positions and rotations, packed by the coupling's :class:`~coupler.schemes.layout.InterfaceLayout`):
both states are saved at the window start; each iteration restores them, runs the fluid with the
boundary moving on the quadratic through the start state and d, runs the structure with the
resulting load, and updates d from the residual r = S(F(d)) - d with Aitken's dynamic relaxation
(Kuettler & Wall 2008) or IQN-ILS (Degroote, Bathe & Vierendeels 2009) until
||r|| <= tolerance * max(||d~ - d_n||, tiny).

Safeguards (coupler/schemes/safeguards.py): iterates stay within ``trust_region`` fluid spacings of
the window's predictor (:class:`TrustRegion`); a window the accelerator does not converge in
``max_iterations`` goes on by Newton's method on the finite-difference interface Jacobian
(:class:`NewtonFallback`), and one that still does not converge is taken again as two half windows
(:class:`WindowSplit`, ``window_splits`` times at most).

Non-convergence: a window that none of these converges is logged with its residual and counted
(``Coupling.nonconverged``; results.h5 attribute ``nonconverged_windows`` and
``/coupling/windows/converged``); with ``on_nonconvergence = "stop"`` (default) the run ends with
:class:`CouplingError` (status "diverged") saying what to change, with "warn" the window is accepted.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from .handles import _is_participant_failure
from .layout import predict
from .safeguards import Evaluation, Iterate, NewtonFallback, TrustRegion, WindowResult, WindowSplit
from .scheme import Scheme
from .settings import CouplingError

log = logging.getLogger("mpsfem")

FALLBACKS = 3  # failed evaluations of a window answered by stepping back before Newton's method (or the error)


class _Evaluations:
    """The evaluations d -> S(F(d)) of one implicit window from its start: their count, both sides'
    wall times summed, and the last one (None when it failed). Each one after the first restores
    both participants to the window's start; they are left in the state after the last."""

    def __init__(self, c, w, t, dt, start, d_n):
        self.c, self.w, self.t, self.dt, self.start, self.d_n = c, w, t, dt, start, d_n
        self.n = 0
        self.wall_fluid = 0.0
        self.wall_structure = 0.0
        self.last: Evaluation | None = None

    def __call__(self, d) -> Evaluation:
        c = self.c
        if self.n:
            c.fluid.restore_state()
            c.structure.restore_state()
        self.n += 1
        self.last = None
        end = c.layout.unpack(d)
        fo = c._result(c.fluid, self.w, self.t, self.dt, {"kinematics": self.start, "end": end})
        so = c._result(c.structure, self.w, self.t, self.dt, {"loads": fo["loads"]})
        self.wall_fluid += fo["stats"].get("wall", 0.0)
        self.wall_structure += so["stats"].get("wall", 0.0)
        d_tilde = c.layout.pack(so["kinematics"])
        res = float(np.linalg.norm(d_tilde - d)) / max(float(np.linalg.norm(d_tilde - self.d_n)),
                                                        1e-12 * c.layout.thickness)
        if not math.isfinite(res):
            raise CouplingError(f"implicit coupling: non-finite interface residual in window {self.w}")
        self.last = Evaluation(fo, so, d_tilde, res)
        return self.last

    def result(self) -> WindowResult:
        """The window as its last evaluation left it."""
        e = self.last
        return WindowResult(e.fluid, e.structure, self.n, e.residual, self.wall_fluid, self.wall_structure)


class Implicit(Scheme):
    """Fixed-point iterations of the window with the coupling's accelerator and the safeguards."""

    name = "implicit"

    def __init__(self, coupling):
        super().__init__(coupling)
        self.radius_scale = 1.0  # of the trust region, halved after each failed iterate of a window

    def window(self, w, t, dt):
        return self.split(w, t, dt, self.c.s.window_splits)

    def converged(self, result):
        return result.residual <= self.c.s.tolerance

    def nonconverged(self, w, t_end, result):
        """An implicit window reached max_iterations: count it, log it, stop unless told to warn."""
        c, s = self.c, self.c.s
        c.nonconverged += 1
        what = (f"implicit coupling did not converge in window {w} (t = {t_end:.6g} s): interface residual "
                f"{result.residual:.3g} > tolerance {s.tolerance:g} after {s.max_iterations} iterations "
                f"({s.accelerator})")
        log.warning("%s; %d window(s) not converged so far", what, c.nonconverged)
        if s.on_nonconvergence == "stop":
            advice = ("raise coupling.max_iterations"
                      + (", use coupling.accelerator = \"iqn-ils\"" if s.accelerator != "iqn-ils" else "")
                      + ", a smaller coupling.k (shorter windows) or a looser coupling.tolerance; "
                        "or set coupling.on_nonconvergence = \"warn\" to accept such windows (counted in results.h5)")
            raise CouplingError(f"{what}. The run stopped: {advice}.", status="diverged")

    def split(self, w, t, dt, splits) -> WindowResult:
        """An implicit window; where it does not converge (and the :class:`WindowSplit` applies), the
        participants go back to its start and it is taken as two implicit half windows, each of which
        may split again: closer to its predictor, a shorter window is a milder fixed point. The
        halves' results are joined into the window's (:meth:`WindowResult.of_halves`)."""
        c = self.c
        out = self.iterate(w, t, dt)
        cut = WindowSplit.of(splits, dt, c.s.dt_fluid)
        if not cut.applies(out.residual, c.s.tolerance):
            return out
        log.info("implicit window %d (t = %.6g s) not converged in %d iterations (residual %.3g): "
                 "taken as two halves", w, t + dt, out.iterations, out.residual)
        c.split_windows += 1
        c.fluid.restore_state()
        c.structure.restore_state()
        kin0 = c.kin
        dt1 = cut.first(dt)
        try:
            a = self.split(w, t, dt1, splits - 1)
            c.kin = a.structure["kinematics"]
            b = self.split(w, t + dt1, dt - dt1, splits - 1)
        finally:
            c.kin = kin0
        return WindowResult.of_halves(out, a, b, dt1 / dt)

    def trusted(self, d, d_next, guess):
        """The step from ``d`` to ``d_next`` within the window's :class:`TrustRegion` around the
        predictor ``guess`` (off without a fluid spacing or with trust_region = 0); counts the cuts."""
        c = self.c
        region = TrustRegion(c.s.trust_region * self.radius_scale * float(c.f_desc.get("spacing", 0.0) or 0.0))
        out, cut = region.step(d, d_next, guess, c.layout)
        if cut:
            c.trust_cuts += 1
        return out

    def iterate(self, w, t, dt) -> WindowResult:
        """The iterations of one window from the predictor: the accelerator's updates within the trust
        region, a step back towards the last completed iterate when a participant fails (up to
        :data:`FALLBACKS` times), then the :class:`NewtonFallback` from the best iterate; an
        unconverged window left at its best iterate where it is accepted ("warn")."""
        c, s = self.c, self.c.s
        c.fluid.save_state()
        c.structure.save_state()
        start = c.kin
        guess = predict(start, dt, s.predictor)
        d = c.layout.pack(guess)
        evaluate = _Evaluations(c, w, t, dt, start, c.layout.pack(start))
        c.acc.reset()
        last = None  # the last iteration that both sides completed
        best = Iterate(math.inf, None, None)  # the best completed iteration
        fallbacks = 0
        newton = NewtonFallback(s.tolerance, c.layout.thickness, s.newton_max_unknowns)
        use_newton = newton.applies(s.newton_fallback, len(d))
        self.radius_scale = 1.0
        while evaluate.n < s.max_iterations:
            try:
                e = evaluate(d)
            except Exception as exc:
                if not _is_participant_failure(exc) or last is None:
                    raise
                if fallbacks >= FALLBACKS:
                    if not use_newton:
                        raise
                    log.info("implicit window %d, iteration %d: %s; Newton's method from the best iterate",
                             w, evaluate.n, exc)
                    break
                log.info("implicit window %d, iteration %d: %s; stepping back towards the last completed "
                         "iterate (%d of 3)", w, evaluate.n, exc, fallbacks + 1)
                # the iterate was too far off for a solver (e.g. the fluid diverged): forget the
                # quasi-Newton model, halve the trust region and step back towards the last completed iterate
                fallbacks += 1
                self.radius_scale *= 0.5
                c.acc.forget()
                d = last.d + 0.5 ** fallbacks * s.relaxation * (last.d_tilde - last.d)
                continue
            if e.residual <= s.tolerance:
                return evaluate.result()
            if e.residual < best.residual:
                best = Iterate(e.residual, d, e.d_tilde)
            last = Iterate(e.residual, d, e.d_tilde)
            d = self.trusted(d, c.acc.update(d, e.d_tilde), guess)
        if use_newton and best.d is not None:
            c.newton_windows += 1
            best = newton.solve(evaluate, best, lambda a, b: self.trusted(a, b, guess), s.max_iterations)
            if best.residual <= s.tolerance:
                return evaluate.result()
        if evaluate.last is None or (s.on_nonconvergence != "stop" and best.residual < evaluate.last.residual):
            # the window ends unconverged: leave the participants at its best iterate, not the last one
            evaluate(best.d)
        return evaluate.result()
