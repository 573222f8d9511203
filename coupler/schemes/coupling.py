"""The coupling schemes: who advances when, with which interface data (docs/coupling.md).

One coupling window is one structure step ``dt_s = k dt_f`` (k integer).

* ``serial-explicit`` (the paper's weak coupling, default): the fluid runs its k
  steps with the structure-surface particles moved by eq. (16) from the last
  structure kinematics and returns the mean of the k interface loads (eq. 15);
  the structure advances dt_s with that load; its new kinematics go to the fluid.
* ``parallel-explicit``: both advance the same window at once, the fluid on the
  last kinematics (eq. 16), the structure on the load of the previous window
  (Jacobi); over sockets on two machines the two run concurrently.
* ``implicit``: within a window, fixed-point iterations on the end-of-window
  interface displacement d (node positions and rotations): both states are saved
  at the window start; each iteration restores them, runs the fluid with the
  boundary moving on the quadratic through the start state and d, runs the
  structure with the resulting load, and updates d from the residual
  r = S(F(d)) - d with Aitken's dynamic relaxation (Kuettler & Wall 2008) or
  IQN-ILS (Degroote, Bathe & Vierendeels 2009) until
  ||r|| <= tolerance * max(||d~ - d_n||, tiny).

The schedule talks to two *handles* with the calls of :class:`adapters.base.Participant`
whether the participants live in this process (``LocalHandle``) or in other processes behind
the ZeroMQ hub (``RemoteHandle``, coupler/schemes/handles.py): ``advance`` hands over the
interface data, ``output()`` what the window produced for the results (stats, frames, probes).
Every window leaves a record (window, t, fluid steps, structure steps, iterations, residual,
wall time of each side, bytes exchanged) for ``/coupling/windows`` in results.h5.

Added-mass instability (explicit schemes): the residual of an explicit window is
how far the structure's solution lands from where eq. (16) moved the boundary
particles, relative to the thickness. When it grows by at least
``instability_growth`` in each of ``instability_windows`` consecutive windows
and exceeds ``instability_floor``, or when it exceeds ``instability_limit``
(a structure that lands half a thickness away from its boundary particles has
left the fluid behind), the run is stopped with
:class:`AddedMassInstability`, which names the cause and suggests implicit coupling.

Safeguards (implicit; docs/coupling.md): iterates stay within ``trust_region`` fluid spacings of
the window's predictor; a window the accelerator does not converge in ``max_iterations`` goes on by
Newton's method on the finite-difference interface Jacobian (``newton_fallback``), and one that
still does not converge is taken again as two half windows (``window_splits`` times at most).

Non-convergence (implicit): a window that none of these converges is logged with its
residual and counted (``Coupling.nonconverged``; results.h5 attribute ``nonconverged_windows``
and ``/coupling/windows/converged``); with ``on_nonconvergence = "stop"`` (default) the run
ends with :class:`CouplingError` (status "diverged") saying what to change, with "warn" the
window is accepted.

Oscillation (explicit schemes): the structure's acceleration, computed without the fluid's
added mass, moves the boundary particles through eq. (16); a plate wet on one side can then sit
in a limit cycle whose window load alternates up and down every window around an unbiased
mean, which the growth test above does not see. When the window-to-window change of the load
(``WindowRecord.load``, along the structures' initial normals) flips sign in each of the last
``oscillation_windows`` windows and its median exceeds ``oscillation_threshold`` of the mean
load, it is reported once (log and results.h5 attribute ``oscillation``) with the advice.
``acceleration_relaxation`` beta < 1 hands eq. (16) beta a_{n+1} + (1 - beta) a*_n instead.
"""
from __future__ import annotations

import logging
import math
import time

import numpy as np

from adapters.base import merge_result

from .accelerators import IQNILS, Aitken, Constant
from .handles import _is_participant_failure
from .records import WindowRecord
from .settings import NONCONVERGENCE, SCHEMES, AddedMassInstability, CouplingError, Settings

log = logging.getLogger("mpsfem")


def _pack(kin: dict, names, scale) -> np.ndarray:
    """Interface displacement vector d of all structures: x (m) and theta times a length."""
    return np.concatenate([np.concatenate([np.asarray(kin[n]["x"], float).ravel(),
                                           scale[n] * np.asarray(kin[n]["theta"], float).ravel()]) for n in names])


def _unpack(d: np.ndarray, names, sizes, scale, shapes=None) -> dict:
    """The inverse of :func:`_pack`: per structure x (nn, 2) and theta (nn,) of a 2D beam, or the shapes
    ``shapes[name] = (x shape, theta shape)`` (a 3D plate: (nn, 3) each, adapters/plate.py)."""
    out, i = {}, 0
    for n in names:
        nn = sizes[n]
        sx, sth = shapes[n] if shapes and n in shapes else ((nn, 2), (nn,))
        nx, nth = int(np.prod(sx)), int(np.prod(sth))
        x = d[i:i + nx].reshape(sx)
        th = d[i + nx:i + nx + nth].reshape(sth) / scale[n]
        out[n] = {"x": x.copy(), "theta": th.copy()}
        i += nx + nth
    return out


def predict(start: dict, dt: float, predictor: str = "velocity") -> dict:
    """The first iterate of an implicit window: each structure's x and theta after ``dt`` at
    constant velocity (``"velocity"``) or with the eq. (16) extrapolation of the acceleration too
    (``"acceleration"``: x + dt v + dt^2 a / 2)."""
    c2 = 0.5 * dt * dt if predictor == "acceleration" else 0.0
    return {n: {"x": np.asarray(k["x"]) + dt * np.asarray(k["v"]) + c2 * np.asarray(k["a"]),
                "theta": np.asarray(k["theta"]) + dt * np.asarray(k["omega"]) + c2 * np.asarray(k["alpha"])}
            for n, k in start.items()}


_SUMMED = ("steps", "wall", "iterations", "ppe_iterations")


def _joined(a: dict, b: dict, f: float = 0.5) -> dict:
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


def _mean(x, y, f):
    if isinstance(x, dict):
        return {k: _mean(x[k], y[k], f) for k in x}
    return f * np.asarray(x, float) + (1.0 - f) * np.asarray(y, float)


class Coupling:
    """Runs the windows of a coupled scene between a fluid and a structure handle.

    ``on_window(record, fluid_out, structure_out)`` is called after every accepted window (the
    recorder writes frames, probes, structure output and the record), each ``*_out`` the side's
    interface data and its ``output()`` in one map (:meth:`_result`);
    ``traffic()`` returns the bytes exchanged since the last call (0 in one process).
    """

    def __init__(self, settings: Settings, fluid, structure, on_window=None, traffic=None, on_start=None):
        if settings.scheme not in SCHEMES:
            raise ValueError(f"unknown coupling scheme {settings.scheme!r}")
        if settings.on_nonconvergence not in NONCONVERGENCE:
            raise ValueError(f"on_nonconvergence must be one of {NONCONVERGENCE}, not {settings.on_nonconvergence!r}")
        self.s = settings
        self.fluid = fluid
        self.structure = structure
        self.on_window = on_window or (lambda *a: None)
        self.on_start = on_start or (lambda *a: None)
        self.traffic = traffic or (lambda: 0)
        self.records: list[WindowRecord] = []
        self.residuals: list[float] = []
        self.window = 0
        self.time = 0.0
        self.checkpointer = None
        self.nonconverged = 0  # implicit windows that reached max_iterations
        self.trust_cuts = 0  # implicit steps shortened by the trust region
        self.newton_windows = 0  # implicit windows that went on by Newton's method
        self.radius_scale = 1.0  # of the trust region, halved after each failed iterate of a window
        self.split_windows = 0  # implicit windows taken as two halves (window_splits)
        self.oscillation = None  # the explicit-coupling limit cycle, once detected (dict)

    # --------------------------------------------------------------- setup
    def initialize(self, fluid_config: dict, structure_config: dict):
        s_desc = self.structure.initialize(structure_config)
        fluid_config = dict(fluid_config)
        fluid_config["structures"] = s_desc.get("structures", [])
        fluid_config["kinematics"] = s_desc.get("kinematics", {})
        f_desc = self.fluid.initialize(fluid_config)
        self.s_desc, self.f_desc = s_desc, f_desc
        self.kin = s_desc.get("kinematics", {})
        self.names = [st["name"] for st in s_desc.get("structures", [])]
        self.sizes = {st["name"]: len(st["nodes"]) for st in s_desc.get("structures", [])}
        self.scale = {st["name"]: float(st["length"]) / max(int(st["n_elements"]), 1)
                      for st in s_desc.get("structures", [])}
        self.thickness = min([float(st["thickness"]) for st in s_desc.get("structures", [])] or [1.0])
        cols = {st["name"]: int(st.get("load_columns", 3)) for st in s_desc.get("structures", [])}
        self.last_loads = {n: np.zeros((self.sizes[n], cols.get(n, 3))) for n in self.names}
        self.shapes = {n: (np.shape(self.kin[n]["x"]), np.shape(self.kin[n]["theta"])) for n in self.names
                       if "x" in self.kin.get(n, {}) and "theta" in self.kin.get(n, {})}
        self.normals = {}
        self.plate_axes = {}  # a 3D plate's axes (rows e1, e2, n; its reference frame), global
        for st in s_desc.get("structures", []):
            if st.get("kind") == "plate":  # loads (F_w, M_x, M_y): the normal load is the first column
                self.normals[st["name"]] = np.array([1.0, 0.0])
                if "axes" in st:
                    self.plate_axes[st["name"]] = np.asarray(st["axes"], float).reshape(3, 3)
                continue
            t_ = np.asarray(st.get("direction", (0.0, 1.0)), float)
            t_ = t_ / max(float(np.hypot(*t_)), 1e-300)
            self.normals[st["name"]] = np.array([-t_[1], t_[0]])
        if self.s.accelerator == "iqn-ils":
            self.acc = IQNILS(self.s.relaxation, self.s.iqn_columns, self.s.iqn_reuse, self.s.iqn_filter)
        elif self.s.accelerator == "aitken":
            self.acc = Aitken(self.s.relaxation, self._field_groups(s_desc.get("structures", [])))
        else:
            self.acc = Constant(self.s.relaxation)
        self.on_start(f_desc, s_desc)
        self.traffic()
        return f_desc, s_desc

    def _field_groups(self, structures):
        """Orthonormal bases of the normal displacement, tangential displacement and rotation of
        each structure in the packed vector d: the fields of :class:`Aitken`."""
        if any(st.get("kind") == "plate" for st in structures):
            return None  # fields of a 2D beam's packed vector; a 3D plate gets one Aitken factor
        n = sum(3 * self.sizes[nm] for nm in self.names)
        groups, i = [], 0
        for st in structures:
            nn = self.sizes[st["name"]]
            t = np.asarray(st.get("direction", (0.0, 1.0)), float)
            t = t / max(float(np.hypot(*t)), 1e-300)
            for axis in (np.array([-t[1], t[0]]), t):
                P = np.zeros((n, nn))
                for j in range(nn):
                    P[i + 2 * j:i + 2 * j + 2, j] = axis
                groups.append(P)
            P = np.zeros((n, nn))
            P[i + 2 * nn:i + 3 * nn, :] = np.eye(nn)
            groups.append(P)
            i += 3 * nn
        return groups or None

    @property
    def n_windows(self) -> int:
        return int(math.ceil(self.s.t_end / self.s.dt_structure - 1e-9))

    def window_span(self, w: int):
        """(start, length) of window ``w``: ``dt_structure`` each, except that when t_end is not
        a whole number of windows the last two share what is left equally, so that no window
        (and no fluid step in it) is a sliver (as coupler.runs.fluid.landing_dt for fluid runs)."""
        h, n = self.s.dt_structure, self.n_windows
        rest = self.s.t_end - (n - 1) * h
        if n >= 2 and w >= n - 2 and rest < h * (1.0 - 1e-9):
            half = 0.5 * (h + rest)
            return (n - 2) * h + (w - (n - 2)) * half, half
        return w * h, min(h, self.s.t_end - w * h)

    # --------------------------------------------------------------- windows
    @staticmethod
    def _result(handle, w, t, dt, data_in) -> dict:
        """One side's window: ``advance`` (the interface data) and the ``output()`` it produced,
        in one map (the view of the window records and ``on_window``)."""
        return merge_result(handle.advance(w, t, dt, data_in), handle.output())

    def run(self, progress=None):
        while self.window < self.n_windows:
            self.step_window()
            if progress is not None:
                progress(self)
        return self.records

    def step_window(self):
        s = self.s
        w = self.window
        t, dt = self.window_span(w)
        t0 = time.perf_counter()
        if s.scheme == "serial-explicit":
            fo = self._result(self.fluid, w, t, dt, {"kinematics": self.kin})
            so = self._result(self.structure, w, t, dt, {"loads": fo["loads"]})
            iters, res = 1, self._explicit_residual(self.kin, dt, so)
            wf, ws = fo["stats"].get("wall", 0.0), so["stats"].get("wall", 0.0)
        elif s.scheme == "parallel-explicit":
            self.fluid.start(w, t, dt, {"kinematics": self.kin})
            self.structure.start(w, t, dt, {"loads": self.last_loads})
            fo = merge_result(self.fluid.finish(), self.fluid.output())
            so = merge_result(self.structure.finish(), self.structure.output())
            iters, res = 1, self._explicit_residual(self.kin, dt, so)
            wf, ws = fo["stats"].get("wall", 0.0), so["stats"].get("wall", 0.0)
        else:
            fo, so, iters, res, wf, ws = self._implicit_split(w, t, dt, s.window_splits)
        converged = s.scheme != "implicit" or res <= s.tolerance
        if not converged:
            self._nonconverged(w, t + dt, res)
        self.last_loads = fo["loads"]
        self.kin = self._relaxed(so["kinematics"]) if s.scheme != "implicit" else so["kinematics"]
        rec = WindowRecord(w, t + dt, int(fo["stats"].get("steps", 0)), int(so["stats"].get("steps", 0)), iters,
                           float(res), float(wf), float(ws), int(self.traffic()), time.perf_counter() - t0,
                           int(converged), self._normal_load(fo["loads"]))
        rec.set_forces(fo.get("interface", {}), fo["loads"], getattr(self, "plate_axes", None))
        self.records.append(rec)
        self.window += 1
        self.time = t + dt
        self.on_window(rec, fo, so)
        if s.scheme != "implicit":
            self._check_instability(rec)
            self._check_oscillation()
        if self.checkpointer is not None:
            self.checkpointer.after_window(self, bool(fo["stats"].get("checkpoint_exact", True)))
        return rec

    # --------------------------------------------------------------- checkpoints
    STATE = ("window", "time", "kin", "last_loads", "residuals", "acc", "records")

    def export_state(self) -> dict:
        """Everything needed to continue this run exactly: the coupler's and both participants' state."""
        st = {k: getattr(self, k) for k in self.STATE}
        st["fluid"] = self.fluid.export_state()
        st["structure"] = self.structure.export_state()
        return st

    def import_state(self, st: dict) -> None:
        for k in self.STATE:
            setattr(self, k, st[k])
        self.nonconverged = sum(1 for r in self.records if not getattr(r, "converged", 1))
        self.fluid.import_state(st["fluid"])
        self.structure.import_state(st["structure"])

    def _relaxed(self, kin):
        """Kinematics for eq. (16) with the accelerations under-relaxed (explicit schemes):
        a* = beta a_{n+1} + (1 - beta) a*_n, likewise alpha; positions and velocities unchanged.
        beta = coupling.acceleration_relaxation (1 = the structure's own acceleration)."""
        b = self.s.acceleration_relaxation
        if b >= 1.0:
            return kin
        out = {}
        for name, k in kin.items():
            prev = self.kin.get(name, k)
            k = dict(k)
            for q in ("a", "alpha"):
                k[q] = b * np.asarray(k[q], float) + (1.0 - b) * np.asarray(prev[q], float)
            out[name] = k
        return out

    def _check_oscillation(self):
        """Explicit limit cycle: the window-to-window change of the load flips sign in each of the
        last ``oscillation_windows`` windows and its median exceeds ``oscillation_threshold``
        times the mean |load| of those windows. Reported once (log, results.h5)."""
        s = self.s
        m = s.oscillation_windows
        if self.oscillation is not None or m <= 0 or len(self.records) < m + 2:
            return
        L = np.array([r.load for r in self.records[-(m + 2):]])
        dL = np.diff(L)
        if not np.all(dL[1:] * dL[:-1] < 0.0):
            return
        mean = float(np.abs(L[1:]).mean())
        swing = float(np.median(np.abs(dL[1:])))
        rel = swing / max(mean, 1e-300)
        if rel < s.oscillation_threshold:
            return
        w = self.records[-1].window
        self.oscillation = {"window": w, "t": self.records[-1].t, "swing": swing, "relative_swing": rel,
                            "mean_load": float(L[1:].mean()), "windows": m}
        self.oscillation["message"] = (
            f"explicit-coupling oscillation from window {w - m} to {w} (t = {self.records[-1].t:.6g} s): the "
            f"window load alternates up and down every window, swing {swing:.3g} N/m = {100 * rel:.2g} % of its "
            f"mean {self.oscillation['mean_load']:.4g} N/m. The structure's acceleration (without the water's "
            f"added mass) imposed through eq. (16) drives a limit cycle: use [coupling] scheme = \"implicit\", a "
            f"smaller coupling.k, or coupling.acceleration_relaxation < 1")
        log.warning("%s", self.oscillation["message"])

    def _normal_load(self, loads) -> float:
        """Resultant of the window load along each structure's initial normal, summed (N/m)."""
        out = 0.0
        for name, nrm in self.normals.items():
            F = np.asarray(loads.get(name, np.zeros((1, 2))), float)
            out += float(F[:, :2].sum(axis=0) @ nrm)
        return out

    def _nonconverged(self, w, t_end, res):
        """An implicit window reached max_iterations: count it, log it, stop unless told to warn."""
        s = self.s
        self.nonconverged += 1
        what = (f"implicit coupling did not converge in window {w} (t = {t_end:.6g} s): interface residual "
                f"{res:.3g} > tolerance {s.tolerance:g} after {s.max_iterations} iterations "
                f"({s.accelerator})")
        log.warning("%s; %d window(s) not converged so far", what, self.nonconverged)
        if s.on_nonconvergence == "stop":
            advice = ("raise coupling.max_iterations"
                      + (", use coupling.accelerator = \"iqn-ils\"" if s.accelerator != "iqn-ils" else "")
                      + ", a smaller coupling.k (shorter windows) or a looser coupling.tolerance; "
                        "or set coupling.on_nonconvergence = \"warn\" to accept such windows (counted in results.h5)")
            raise CouplingError(f"{what}. The run stopped: {advice}.", status="diverged")

    def _explicit_residual(self, start, dt, so) -> float:
        """max |x_structure - x_eq16| / thickness at the window end (eq. 16 applied k times)."""
        from adapters.mapping import extrapolate

        n = max(1, int(round(dt / self.s.dt_fluid)))
        h = dt / n
        r = 0.0
        for name in self.names:
            p = start[name]
            for _ in range(n):
                p = extrapolate(p, h)
            dx = np.asarray(so["kinematics"][name]["x"], float) - p["x"]
            r = max(r, float(np.abs(dx).max()) / self.thickness)
        return r

    def _check_instability(self, rec):
        s = self.s
        r = rec.residual
        if not math.isfinite(r):
            self._raise_added_mass(f"the interface residual became {r} in window {rec.window}")
        self.residuals.append(r)
        if r > s.instability_limit:
            self._raise_added_mass(
                f"the structure ended the window {r:.3g} thicknesses away from where eq. (16) had moved "
                f"its boundary particles (limit {s.instability_limit:g})")
        m = s.instability_windows
        if len(self.residuals) <= m:
            return
        tail = self.residuals[-(m + 1):]
        growing = all(b > s.instability_growth * a and a > 0 for a, b in zip(tail[:-1], tail[1:]))
        if growing and tail[-1] > s.instability_floor:
            self._raise_added_mass(
                f"the interface residual grew from {tail[0]:.3g} to {tail[-1]:.3g} (in units of the thickness) "
                f"over the last {m} windows (factor > {s.instability_growth:g} in each)")

    def _raise_added_mass(self, what):
        raise AddedMassInstability(
            f"added-mass instability of the {self.s.scheme} coupling at t = {self.time:.6g} s (window "
            f"{self.window - 1}): {what}. The structure is too light for the fluid mass it moves "
            f"(structure/fluid density ratio too small for explicit coupling); use "
            f"[coupling] scheme = \"implicit\" (with accelerator = \"iqn-ils\" or \"aitken\"), "
            f"or a heavier or stiffer structure.", status="unstable")

    def _implicit_window(self, w, t, dt):
        s = self.s
        self.fluid.save_state()
        self.structure.save_state()
        start = self.kin
        guess = predict(start, dt, s.predictor)
        d = _pack(guess, self.names, self.scale)
        d_n = _pack(start, self.names, self.scale)
        self.acc.reset()
        cost = {"wf": 0.0, "ws": 0.0, "n": 0, "last": None}

        def evaluate(d):
            """S(F(d)) from the window's start: (fluid result, structure result, d~, residual); the
            participants are left in the state after it (``cost["last"]`` None when it failed)."""
            if cost["n"]:
                self.fluid.restore_state()
                self.structure.restore_state()
            cost["n"] += 1
            cost["last"] = None
            end = _unpack(d, self.names, self.sizes, self.scale, self.shapes)
            fo = self._result(self.fluid, w, t, dt, {"kinematics": start, "end": end})
            so = self._result(self.structure, w, t, dt, {"loads": fo["loads"]})
            cost["wf"] += fo["stats"].get("wall", 0.0)
            cost["ws"] += so["stats"].get("wall", 0.0)
            d_tilde = _pack(so["kinematics"], self.names, self.scale)
            res = float(np.linalg.norm(d_tilde - d)) / max(float(np.linalg.norm(d_tilde - d_n)),
                                                            1e-12 * self.thickness)
            if not math.isfinite(res):
                raise CouplingError(f"implicit coupling: non-finite interface residual in window {w}")
            cost["last"] = (fo, so, d_tilde, res)
            return cost["last"]

        def done():
            fo, so, _, res = cost["last"]
            return fo, so, cost["n"], res, cost["wf"], cost["ws"]

        last = None  # (d, d~) of the last iteration that both sides completed
        best = (math.inf, None, None)  # (residual, d, d~) of the best completed iteration
        fallbacks = 0
        newton = s.newton_fallback and len(d) <= s.newton_max_unknowns
        self.radius_scale = 1.0
        while cost["n"] < s.max_iterations:
            try:
                fo, so, d_tilde, res = evaluate(d)
            except Exception as exc:
                if not _is_participant_failure(exc) or last is None:
                    raise
                if fallbacks >= 3:
                    if not newton:
                        raise
                    log.info("implicit window %d, iteration %d: %s; Newton's method from the best iterate",
                             w, cost["n"], exc)
                    break
                log.info("implicit window %d, iteration %d: %s; stepping back towards the last completed "
                         "iterate (%d of 3)", w, cost["n"], exc, fallbacks + 1)
                # the iterate was too far off for a solver (e.g. the fluid diverged): forget the
                # quasi-Newton model, halve the trust region and step back towards the last completed iterate
                fallbacks += 1
                self.radius_scale *= 0.5
                self.acc.forget()
                d0, dt0 = last
                d = d0 + 0.5 ** fallbacks * s.relaxation * (dt0 - d0)
                continue
            if res <= s.tolerance:
                return done()
            if res < best[0]:
                best = (res, d, d_tilde)
            last = (d, d_tilde)
            d = self._trusted(d, self.acc.update(d, d_tilde), guess)
        if newton and best[1] is not None:
            best = self._newton(evaluate, best, guess, s.max_iterations)
            if best[0] <= s.tolerance:
                return done()
        if cost["last"] is None or (s.on_nonconvergence != "stop" and best[0] < cost["last"][3]):
            # the window ends unconverged: leave the participants at its best iterate, not the last one
            evaluate(best[1])
        return done()

    def _implicit_split(self, w, t, dt, splits):
        """An implicit window; where it does not converge (and ``splits`` > 0 and it has at least two
        fluid steps), the participants go back to its start and it is taken as two implicit half
        windows (whole fluid steps each; an odd count gives the second one more), each of which may
        split again: closer to its predictor, a shorter window is a milder fixed point. The halves'
        results are joined (:func:`_joined`) into the window's."""
        out = self._implicit_window(w, t, dt)
        n = max(1, int(round(dt / self.s.dt_fluid)))  # the window's fluid steps (as the fluid counts them)
        if out[3] <= self.s.tolerance or splits <= 0 or n < 2:
            return out
        log.info("implicit window %d (t = %.6g s) not converged in %d iterations (residual %.3g): "
                 "taken as two halves", w, t + dt, out[2], out[3])
        self.split_windows += 1
        self.fluid.restore_state()
        self.structure.restore_state()
        kin0 = self.kin
        dt1 = dt * (n // 2) / n  # whole fluid steps in each part (an odd count: one more in the second)
        try:
            a = self._implicit_split(w, t, dt1, splits - 1)
            self.kin = a[1]["kinematics"]
            b = self._implicit_split(w, t + dt1, dt - dt1, splits - 1)
        finally:
            self.kin = kin0
        f = dt1 / dt
        return (_joined(a[0], b[0], f), _joined(a[1], b[1], f), out[2] + a[2] + b[2], max(a[3], b[3]),
                out[4] + a[4] + b[4], out[5] + a[5] + b[5])

    def _trusted(self, d, d_next, guess):
        """The step from ``d`` to ``d_next``, shortened by halves until no interface node of the new
        iterate lies farther than ``trust_region`` particle spacings from its place in the window's
        predictor ``guess`` (``d`` itself is inside; off without a fluid spacing or with 0)."""
        radius = self.s.trust_region * self.radius_scale * float(self.f_desc.get("spacing", 0.0) or 0.0)
        if radius <= 0.0:
            return d_next
        step = d_next - d

        def farthest(y):
            x = _unpack(y, self.names, self.sizes, self.scale, self.shapes)
            return max(float(np.linalg.norm(np.asarray(x[n]["x"]) - np.asarray(guess[n]["x"]), axis=-1).max())
                       for n in self.names)

        if farthest(d_next) <= radius:
            return d_next
        scale = 0.5
        while farthest(d + scale * step) > radius and scale > 1.0 / 1024:
            scale *= 0.5
        self.trust_cuts += 1
        return d + scale * step

    def _newton(self, evaluate, best, guess, budget):
        """Newton's method on d = S(F(d)) from the best iterate ``best`` = (residual, d, d~) of a
        window the accelerator did not converge in ``max_iterations`` (``newton_fallback``): the
        Jacobian J = dS(F)/dd by forward differences (one evaluation per interface unknown, step
        1e-4 of the residual), then steps d += (I - J)^-1 (d~ - d) within the trust region, each
        halved (up to three times) while the residual does not fall, with Broyden's update of J
        after each accepted step; at most ``budget`` evaluations after the differences. Returns the
        best (residual, d, d~); the participants are left after the last evaluation, which is that
        iterate when it converged."""
        res, d, d_tilde = best
        n = len(d)
        h = 1e-4 * max(float(np.linalg.norm(d_tilde - d)), 1e-9 * self.thickness)
        J = np.empty((n, n))
        self.newton_windows += 1
        try:
            for i in range(n):
                e = np.zeros(n)
                e[i] = h
                J[:, i] = (evaluate(d + e)[2] - d_tilde) / h
        except Exception as exc:
            if not _is_participant_failure(exc):
                raise
            return best
        eye = np.eye(n)
        while budget > 0 and res > self.s.tolerance:
            try:
                step = np.linalg.solve(eye - J, d_tilde - d)
            except np.linalg.LinAlgError:
                break
            d_try = self._trusted(d, d + step, guess)
            accepted = False
            for _ in range(4):
                if budget <= 0:
                    break
                budget -= 1
                try:
                    _, _, dt_try, res_try = evaluate(d_try)
                except Exception as exc:
                    if not _is_participant_failure(exc):
                        raise
                    d_try = d + 0.5 * (d_try - d)
                    continue
                if res_try < res:
                    accepted = True
                    break
                d_try = d + 0.5 * (d_try - d)
            if not accepted:
                break
            dd, dr = d_try - d, dt_try - d_tilde
            J += np.outer(dr - J @ dd, dd) / float(dd @ dd)
            d, d_tilde, res = d_try, dt_try, res_try
        return res, d, d_tilde

    def finalize(self):
        out = {}
        for h in (self.fluid, self.structure):
            try:
                out[h.name] = h.finalize()
            except Exception as exc:  # a participant that is already gone
                out[h.name] = {"error": str(exc)}
        return out
