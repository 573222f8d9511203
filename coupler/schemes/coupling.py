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

Non-convergence (implicit): a window that reaches ``max_iterations`` is logged with its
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
            fo, so, iters, res, wf, ws = self._implicit_window(w, t, dt)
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
        wf = ws = 0.0
        res = math.inf
        last = None  # (d, d~) of the last iteration that both sides completed
        best = (math.inf, None)  # (residual, d) of the best completed iteration
        fallbacks = 0
        it = 0
        while it < s.max_iterations:
            it += 1
            if it > 1:
                self.fluid.restore_state()
                self.structure.restore_state()
            end = _unpack(d, self.names, self.sizes, self.scale, self.shapes)
            try:
                fo = self._result(self.fluid, w, t, dt, {"kinematics": start, "end": end})
                so = self._result(self.structure, w, t, dt, {"loads": fo["loads"]})
            except Exception as exc:
                if not _is_participant_failure(exc) or last is None or fallbacks >= 3:
                    raise
                # the iterate was too far off for a solver (e.g. the fluid diverged): forget the
                # quasi-Newton model and step back towards the last completed iterate
                fallbacks += 1
                self.acc.forget()
                d0, dt0 = last
                d = d0 + 0.5 ** fallbacks * s.relaxation * (dt0 - d0)
                continue
            wf += fo["stats"].get("wall", 0.0)
            ws += so["stats"].get("wall", 0.0)
            d_tilde = _pack(so["kinematics"], self.names, self.scale)
            r = d_tilde - d
            ref = max(float(np.linalg.norm(d_tilde - d_n)), 1e-12 * self.thickness)
            res = float(np.linalg.norm(r)) / ref
            if not math.isfinite(res):
                raise CouplingError(f"implicit coupling: non-finite interface residual in window {w}")
            if res <= s.tolerance:
                return fo, so, it, res, wf, ws
            if res < best[0]:
                best = (res, d)
            last = (d, d_tilde)
            d = self.acc.update(d, d_tilde)
        if s.on_nonconvergence != "stop" and best[0] < res:
            # the window will be accepted unconverged: accept its best iterate, not the last one
            self.fluid.restore_state()
            self.structure.restore_state()
            fo = self._result(self.fluid, w, t, dt, {"kinematics": start,
                                                     "end": _unpack(best[1], self.names, self.sizes, self.scale,
                                                                    self.shapes)})
            so = self._result(self.structure, w, t, dt, {"loads": fo["loads"]})
            wf += fo["stats"].get("wall", 0.0)
            ws += so["stats"].get("wall", 0.0)
            d_tilde = _pack(so["kinematics"], self.names, self.scale)
            res = float(np.linalg.norm(d_tilde - best[1])) / max(float(np.linalg.norm(d_tilde - d_n)),
                                                                 1e-12 * self.thickness)
            it += 1
        return fo, so, it, res, wf, ws

    def finalize(self):
        out = {}
        for h in (self.fluid, self.structure):
            try:
                out[h.name] = h.finalize()
            except Exception as exc:  # a participant that is already gone
                out[h.name] = {"error": str(exc)}
        return out
