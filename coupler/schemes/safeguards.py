"""The safeguards of the coupling schemes, each a named object (docs/coupling.md).

Implicit windows: :class:`TrustRegion` (iterates stay within ``trust_region`` fluid spacings of the
window's predictor), :class:`NewtonFallback` (a window the accelerator does not converge goes on by
Newton's method on the finite-difference interface Jacobian) and :class:`WindowSplit` (one that still
does not converge is taken again as two half windows). Explicit windows: :class:`InstabilityCheck`
(the added-mass instability) and :class:`OscillationCheck` (the limit cycle of a plate wet on one side).

The results they pass around are named too: :class:`WindowResult` (one window: both sides' results,
iterations, residual, wall times), :class:`Evaluation` (one evaluation d -> S(F(d))) and :class:`Iterate`
(an iterate d, its image d~ and residual). The checks read their thresholds from the settings when they
run (``of(settings)``), so a setting changed between windows takes effect at the next one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .handles import _is_participant_failure

_SUMMED = ("steps", "wall", "iterations", "ppe_iterations")


def _mean(x, y, f):
    """``f x + (1 - f) y``, element by element, through nested dicts."""
    if isinstance(x, dict):
        return {k: _mean(x[k], y[k], f) for k in x}
    return f * np.asarray(x, float) + (1.0 - f) * np.asarray(y, float)


def joined(a: dict, b: dict, f: float = 0.5) -> dict:
    """One window's result of the results of its two parts ``a`` then ``b``, ``a`` the fraction ``f``
    of the window: the time means of the window loads and interface forces (eq. 15 over all the
    fluid steps), the frames and probe samples of both, the step counts and wall times summed, and
    everything else (kinematics, output, the PPE counts so far) of the second."""
    out = dict(b)
    for key in ("loads", "interface"):
        if key in a and key in b:
            out[key] = _mean(a[key], b[key], f)
    if "frames" in a or "frames" in b:
        out["frames"] = list(a.get("frames", [])) + list(b.get("frames", []))
    pa, pb = a.get("probes"), b.get("probes")
    if pa is not None and pb is not None:
        out["probes"] = {"time": np.concatenate([np.asarray(pa["time"], float), np.asarray(pb["time"], float)]),
                         "values": np.concatenate([np.asarray(pa["values"], float),
                                                   np.asarray(pb["values"], float)])}
    if "stats" in b:
        out["stats"] = {k: (a.get("stats", {}).get(k, 0) + v if k in _SUMMED else v) for k, v in b["stats"].items()}
    return out


@dataclass
class WindowResult:
    """One window as a scheme took it: the fluid's and the structure's result (interface data and
    ``output()`` in one map each), the iterations, the interface residual and each side's wall time."""

    fluid: dict
    structure: dict
    iterations: int
    residual: float
    wall_fluid: float
    wall_structure: float

    @classmethod
    def of_halves(cls, whole: "WindowResult", a: "WindowResult", b: "WindowResult", f: float) -> "WindowResult":
        """The window taken again as the halves ``a`` (the fraction ``f`` of it) and ``b`` after the
        unconverged attempt ``whole``: the halves' results joined (:func:`joined`), the iterations and
        wall times of all three summed, the worse residual of the halves."""
        return cls(joined(a.fluid, b.fluid, f), joined(a.structure, b.structure, f),
                   whole.iterations + a.iterations + b.iterations, max(a.residual, b.residual),
                   whole.wall_fluid + a.wall_fluid + b.wall_fluid,
                   whole.wall_structure + a.wall_structure + b.wall_structure)


@dataclass
class Evaluation:
    """One evaluation of an implicit window, d -> S(F(d)): both sides' results, d~ and the residual."""

    fluid: dict
    structure: dict
    d_tilde: np.ndarray
    residual: float


@dataclass
class Iterate:
    """An iterate d of an implicit window with its image d~ = S(F(d)) and its residual."""

    residual: float
    d: np.ndarray | None
    d_tilde: np.ndarray | None


@dataclass(frozen=True)
class TrustRegion:
    """Iterates stay within ``radius`` (m) of the window's predictor: ``trust_region`` fluid spacings,
    times the window's ``radius_scale`` (halved after each failed iterate); off at 0."""

    radius: float

    def step(self, d, d_next, reference: dict, layout) -> tuple:
        """(the step from ``d`` to ``d_next``, shortened by halves until no interface node of the new
        iterate lies farther than :attr:`radius` from its place in ``reference``; whether it was cut).
        ``d`` itself is inside."""
        if self.radius <= 0.0:
            return d_next, False
        step = d_next - d
        if layout.farthest(d_next, reference) <= self.radius:
            return d_next, False
        scale = 0.5
        while layout.farthest(d + scale * step, reference) > self.radius and scale > 1.0 / 1024:
            scale *= 0.5
        return d + scale * step, True


@dataclass(frozen=True)
class NewtonFallback:
    """Newton's method on d = S(F(d)) for a window the accelerator did not converge (``newton_fallback``,
    at most ``max_unknowns`` interface unknowns); ``tolerance`` the window's, ``thickness`` the floor of
    the difference step (``step`` times the residual)."""

    tolerance: float
    thickness: float
    max_unknowns: int
    step: float = 1e-4

    def applies(self, enabled: bool, unknowns: int) -> bool:
        """Whether a window of ``unknowns`` unknowns may go on by Newton's method."""
        return enabled and unknowns <= self.max_unknowns

    def solve(self, evaluate: Callable, best: Iterate, trusted: Callable, budget: int) -> Iterate:
        """From the best iterate ``best``: the Jacobian J = dS(F)/dd by forward differences (one
        evaluation per interface unknown), then steps d += (I - J)^-1 (d~ - d) within the trust region
        (``trusted(d, d_next)``), each halved (up to three times) while the residual does not fall, with
        Broyden's update of J after each accepted step; at most ``budget`` evaluations after the
        differences. Returns the best iterate; the participants are left after the last evaluation,
        which is that iterate when it converged."""
        res, d, d_tilde = best.residual, best.d, best.d_tilde
        n = len(d)
        h = self.step * max(float(np.linalg.norm(d_tilde - d)), 1e-9 * self.thickness)
        J = np.empty((n, n))
        try:
            for i in range(n):
                e = np.zeros(n)
                e[i] = h
                J[:, i] = (evaluate(d + e).d_tilde - d_tilde) / h
        except Exception as exc:
            if not _is_participant_failure(exc):
                raise
            return best
        eye = np.eye(n)
        while budget > 0 and res > self.tolerance:
            try:
                step = np.linalg.solve(eye - J, d_tilde - d)
            except np.linalg.LinAlgError:
                break
            d_try = trusted(d, d + step)
            accepted = False
            for _ in range(4):
                if budget <= 0:
                    break
                budget -= 1
                try:
                    e = evaluate(d_try)
                except Exception as exc:
                    if not _is_participant_failure(exc):
                        raise
                    d_try = d + 0.5 * (d_try - d)
                    continue
                dt_try, res_try = e.d_tilde, e.residual
                if res_try < res:
                    accepted = True
                    break
                d_try = d + 0.5 * (d_try - d)
            if not accepted:
                break
            dd, dr = d_try - d, dt_try - d_tilde
            J += np.outer(dr - J @ dd, dd) / float(dd @ dd)
            d, d_tilde, res = d_try, dt_try, res_try
        return Iterate(res, d, d_tilde)


@dataclass(frozen=True)
class WindowSplit:
    """An unconverged implicit window of ``fluid_steps`` fluid steps is taken again as two halves
    (whole fluid steps each; an odd count gives the second one more) while ``left`` splits remain."""

    left: int
    fluid_steps: int

    @classmethod
    def of(cls, left: int, dt: float, dt_fluid: float) -> "WindowSplit":
        """The split of a window of length ``dt`` (its fluid steps as the fluid counts them)."""
        return cls(left, max(1, int(round(dt / dt_fluid))))

    def applies(self, residual: float, tolerance: float) -> bool:
        """Whether a window that ended at ``residual`` is taken again as two halves."""
        return not (residual <= tolerance or self.left <= 0 or self.fluid_steps < 2)

    def first(self, dt: float) -> float:
        """The length of the first half of a window of length ``dt``."""
        return dt * (self.fluid_steps // 2) / self.fluid_steps


@dataclass(frozen=True)
class InstabilityCheck:
    """Added-mass instability of an explicit scheme: the residual grows by at least ``growth`` in each
    of ``windows`` consecutive windows and exceeds ``floor``, or it exceeds ``limit``."""

    growth: float
    windows: int
    floor: float
    limit: float

    @classmethod
    def of(cls, s) -> "InstabilityCheck":
        return cls(s.instability_growth, s.instability_windows, s.instability_floor, s.instability_limit)

    def reason(self, history: list, r: float, window: int) -> str | None:
        """What is unstable when window ``window`` ends at residual ``r`` after the residuals
        ``history`` of the windows before it; None when nothing is."""
        if not math.isfinite(r):
            return f"the interface residual became {r} in window {window}"
        if r > self.limit:
            return (f"the structure ended the window {r:.3g} thicknesses away from where eq. (16) had moved "
                    f"its boundary particles (limit {self.limit:g})")
        m = self.windows
        residuals = list(history) + [r]
        if len(residuals) <= m:
            return None
        tail = residuals[-(m + 1):]
        growing = all(b > self.growth * a and a > 0 for a, b in zip(tail[:-1], tail[1:]))
        if growing and tail[-1] > self.floor:
            return (f"the interface residual grew from {tail[0]:.3g} to {tail[-1]:.3g} (in units of the thickness) "
                    f"over the last {m} windows (factor > {self.growth:g} in each)")
        return None


@dataclass(frozen=True)
class OscillationCheck:
    """Explicit limit cycle: the window-to-window change of the load flips sign in each of the last
    ``windows`` windows and its median exceeds ``threshold`` times the mean |load| of those windows."""

    windows: int
    threshold: float

    @classmethod
    def of(cls, s) -> "OscillationCheck":
        return cls(s.oscillation_windows, s.oscillation_threshold)

    def detect(self, records: list) -> dict | None:
        """The oscillation the window records show (window, t, swing, relative swing, mean load,
        windows and the message with the advice), or None."""
        m = self.windows
        if m <= 0 or len(records) < m + 2:
            return None
        L = np.array([r.load for r in records[-(m + 2):]])
        dL = np.diff(L)
        if not np.all(dL[1:] * dL[:-1] < 0.0):
            return None
        mean = float(np.abs(L[1:]).mean())
        swing = float(np.median(np.abs(dL[1:])))
        rel = swing / max(mean, 1e-300)
        if rel < self.threshold:
            return None
        w, t = records[-1].window, records[-1].t
        found = {"window": w, "t": t, "swing": swing, "relative_swing": rel, "mean_load": float(L[1:].mean()),
                 "windows": m}
        found["message"] = (
            f"explicit-coupling oscillation from window {w - m} to {w} (t = {t:.6g} s): the "
            f"window load alternates up and down every window, swing {swing:.3g} N/m = {100 * rel:.2g} % of its "
            f"mean {found['mean_load']:.4g} N/m. The structure's acceleration (without the water's "
            f"added mass) imposed through eq. (16) drives a limit cycle: use [coupling] scheme = \"implicit\", a "
            f"smaller coupling.k, or coupling.acceleration_relaxation < 1")
        return found
