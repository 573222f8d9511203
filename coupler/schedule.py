"""The coupling schedule: who advances when, with which interface data (METHOD.md "Coupling").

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

The schedule talks to two *handles* with the same five calls whether the
participants live in this process (:class:`LocalHandle`) or in other processes
behind the ZeroMQ hub (:class:`RemoteHandle`). Every window leaves a record
(window, t, fluid steps, structure steps, iterations, residual, wall time of
each side, bytes exchanged) for ``/coupling/windows`` in results.h5.

Added-mass instability (explicit schemes): the residual of an explicit window is
how far the structure's solution lands from where eq. (16) moved the boundary
particles, relative to the thickness. When it grows by at least
``instability_growth`` in each of ``instability_windows`` consecutive windows
and exceeds ``instability_floor``, or when it exceeds ``instability_limit``
(a structure that lands half a thickness away from its boundary particles has
left the fluid behind), the run is stopped with
:class:`AddedMassInstability`, which names the cause and suggests implicit coupling.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

import numpy as np

SCHEMES = ("serial-explicit", "parallel-explicit", "implicit")
ACCELERATORS = ("aitken", "iqn-ils", "constant")


class CouplingError(RuntimeError):
    """The coupled run cannot go on (a participant failed, no convergence, instability)."""

    def __init__(self, message, status="diverged"):
        super().__init__(message)
        self.status = status


class AddedMassInstability(CouplingError):
    pass


@dataclass
class Settings:
    k: int
    dt_fluid: float
    t_end: float
    scheme: str = "serial-explicit"
    accelerator: str = "aitken"
    relaxation: float = 0.5
    tolerance: float = 1e-4
    max_iterations: int = 30
    iqn_columns: int = 20
    instability_growth: float = 1.5
    instability_windows: int = 6
    instability_floor: float = 1e-3
    instability_limit: float = 0.5
    stop_on_nonconvergence: bool = False

    @property
    def dt_structure(self) -> float:
        return self.k * self.dt_fluid


# --------------------------------------------------------------------------- handles
class LocalHandle:
    """A participant object in this process (``--single-process``)."""

    def __init__(self, name, participant):
        self.name = name
        self.p = participant
        self._pending = None

    def initialize(self, config):
        return self.p.initialize(config)

    def start(self, window, t, dt, data):
        t0 = time.perf_counter()
        out = self.p.advance(window, t, dt, data)
        out.setdefault("stats", {}).setdefault("wall", time.perf_counter() - t0)
        self._pending = out

    def finish(self):
        out, self._pending = self._pending, None
        return out

    def advance(self, window, t, dt, data):
        self.start(window, t, dt, data)
        return self.finish()

    def save(self, tag="window"):
        self.p.save_state(tag)

    def restore(self, tag="window"):
        self.p.restore_state(tag)

    def finalize(self):
        return self.p.finalize() or {}

    def take_bytes(self):
        return 0

    def export(self):
        return self.p.export_state()

    def import_(self, data):
        self.p.import_state(data)


class RemoteHandle:
    """A participant behind the hub (another process, maybe another machine)."""

    def __init__(self, name, hub, timeout=3600.0):
        self.name = name
        self.hub = hub
        self.timeout = timeout
        self._window = (0, 0.0)

    def _request(self, kind, body, window=0, t=0.0):
        return self.hub.request(self.name, kind, body, window=window, time=t, timeout=self.timeout)

    def initialize(self, config):
        return self._request("config", {"config": config}).body.get("interface", {})

    def start(self, window, t, dt, data):
        self._window = (window, t)
        self.hub.send(self.name, "advance", {"dt": float(dt), "data": data}, window=window, time=float(t))

    def finish(self):
        from .transport import _check_reply

        msg = self.hub.recv(self.name, self.timeout)
        return _check_reply(self.name, msg, "result").body.get("data", {})

    def advance(self, window, t, dt, data):
        self.start(window, t, dt, data)
        return self.finish()

    def save(self, tag="window"):
        self._request("save", {"tag": tag}, *self._window)

    def restore(self, tag="window"):
        self._request("restore", {"tag": tag}, *self._window)

    def finalize(self):
        return self.hub.request(self.name, "finalize", {}, timeout=60.0).body.get("stats", {})

    def take_bytes(self):
        return 0  # counted by the hub as a whole, see Coupling.traffic

    def export(self):
        return self._request("save", {"tag": "checkpoint", "export": True}, *self._window).body.get("state")

    def import_(self, data):
        self._request("restore", {"tag": "checkpoint", "state": data}, *self._window)


def _is_participant_failure(exc) -> bool:
    """A participant answered a request with a failure (not a lost process or a bug here)."""
    from adapters.base import AdapterError

    if isinstance(exc, AdapterError):
        return exc.code == "diverged"
    try:
        from .transport import RemoteError
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, RemoteError) and exc.code == "diverged"


# --------------------------------------------------------------------------- vectors
def _pack(kin: dict, names, scale) -> np.ndarray:
    """Interface displacement vector d of all structures: x (m) and theta times a length."""
    return np.concatenate([np.concatenate([np.asarray(kin[n]["x"], float).ravel(),
                                           scale[n] * np.asarray(kin[n]["theta"], float).ravel()]) for n in names])


def _unpack(d: np.ndarray, names, sizes, scale) -> dict:
    out, i = {}, 0
    for n in names:
        nn = sizes[n]
        x = d[i:i + 2 * nn].reshape(nn, 2)
        th = d[i + 2 * nn:i + 3 * nn] / scale[n]
        out[n] = {"x": x.copy(), "theta": th.copy()}
        i += 3 * nn
    return out


class Aitken:
    """Aitken's dynamic relaxation: omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2."""

    def __init__(self, omega0):
        self.omega0 = omega0

    def reset(self):
        self.prev_r = None
        self.omega = self.omega0

    def update(self, d, d_tilde):
        r = d_tilde - d
        if self.prev_r is not None:
            dr = r - self.prev_r
            den = float(dr @ dr)
            if den > 0:
                self.omega = -self.omega * float(self.prev_r @ dr) / den
        self.prev_r = r
        return d + self.omega * r


class IQNILS:
    """Interface quasi-Newton with inverse Jacobian from a least-squares model (IQN-ILS).

    With the columns V = [r_{i+1} - r_i], W = [d~_{i+1} - d~_i] of this window's
    iterations (and of the last ``reuse`` windows), solve min |V c + r_k| and set
    d_{k+1} = d~_k + W c; without columns yet, relax with omega0 (Degroote, Bathe &
    Vierendeels 2009; reuse of earlier windows as in their IQN-ILS(q)).
    """

    def __init__(self, omega0, columns=20, reuse=8):
        self.omega0 = omega0
        self.columns = columns
        self.reuse = reuse
        self.history = []  # (V, W) column lists of earlier windows
        self.V, self.W = [], []

    def reset(self):
        if self.V:
            self.history.append((self.V, self.W))
            self.history = self.history[-self.reuse:] if self.reuse > 0 else []
        self.V, self.W = [], []
        self.prev = None

    def update(self, d, d_tilde):
        r = d_tilde - d
        if self.prev is not None:
            pr, pd = self.prev
            self.V.append(r - pr)
            self.W.append(d_tilde - pd)
        self.prev = (r, d_tilde)
        V = self.V[::-1][: self.columns]
        W = self.W[::-1][: self.columns]
        for hv, hw in reversed(self.history):
            V = V + hv[::-1]
            W = W + hw[::-1]
        if not V:
            return d + self.omega0 * r
        V = np.stack(V[: self.columns], axis=1)
        W = np.stack(W[: self.columns], axis=1)
        c, *_ = np.linalg.lstsq(V, -r, rcond=1e-12)
        return d_tilde + W @ c


class Constant:
    def __init__(self, omega0):
        self.omega = omega0

    def reset(self):
        pass

    def update(self, d, d_tilde):
        return d + self.omega * (d_tilde - d)


# --------------------------------------------------------------------------- schedule
@dataclass
class WindowRecord:
    window: int
    t: float
    fluid_steps: int
    structure_steps: int
    iterations: int
    residual: float
    wall_fluid: float
    wall_structure: float
    bytes: int
    wall: float

    FIELDS = ("window", "t", "fluid_steps", "structure_steps", "iterations", "residual", "wall_fluid",
              "wall_structure", "bytes", "wall")


class Coupling:
    """Runs the windows of a coupled scene between a fluid and a structure handle.

    ``on_window(record, fluid_out, structure_out)`` is called after every accepted
    window (the recorder writes frames, probes, structure output and the record);
    ``traffic()`` returns the bytes exchanged since the last call (0 in one process).
    """

    def __init__(self, settings: Settings, fluid, structure, on_window=None, traffic=None, on_start=None):
        if settings.scheme not in SCHEMES:
            raise ValueError(f"unknown coupling scheme {settings.scheme!r}")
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
        self.last_loads = {n: np.zeros((self.sizes[n], 3)) for n in self.names}
        acc = {"aitken": Aitken, "iqn-ils": IQNILS, "constant": Constant}[self.s.accelerator]
        self.acc = acc(self.s.relaxation) if acc is not IQNILS else IQNILS(self.s.relaxation, self.s.iqn_columns)
        self.on_start(f_desc, s_desc)
        self.traffic()
        return f_desc, s_desc

    @property
    def n_windows(self) -> int:
        return int(math.ceil(self.s.t_end / self.s.dt_structure - 1e-9))

    def window_span(self, w: int):
        """(start, length) of window ``w``: ``dt_structure`` each, except that when t_end is not
        a whole number of windows the last two share what is left equally, so that no window
        (and no fluid step in it) is a sliver (as coupler.fluid_run.landing_dt for fluid runs)."""
        h, n = self.s.dt_structure, self.n_windows
        rest = self.s.t_end - (n - 1) * h
        if n >= 2 and w >= n - 2 and rest < h * (1.0 - 1e-9):
            half = 0.5 * (h + rest)
            return (n - 2) * h + (w - (n - 2)) * half, half
        return w * h, min(h, self.s.t_end - w * h)

    # --------------------------------------------------------------- windows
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
            fo = self.fluid.advance(w, t, dt, {"kinematics": self.kin})
            so = self.structure.advance(w, t, dt, {"loads": fo["loads"]})
            iters, res = 1, self._explicit_residual(self.kin, dt, so)
            wf, ws = fo["stats"].get("wall", 0.0), so["stats"].get("wall", 0.0)
        elif s.scheme == "parallel-explicit":
            self.fluid.start(w, t, dt, {"kinematics": self.kin})
            self.structure.start(w, t, dt, {"loads": self.last_loads})
            fo = self.fluid.finish()
            so = self.structure.finish()
            iters, res = 1, self._explicit_residual(self.kin, dt, so)
            wf, ws = fo["stats"].get("wall", 0.0), so["stats"].get("wall", 0.0)
        else:
            fo, so, iters, res, wf, ws = self._implicit_window(w, t, dt)
        self.last_loads = fo["loads"]
        self.kin = so["kinematics"]
        rec = WindowRecord(w, t + dt, int(fo["stats"].get("steps", 0)), int(so["stats"].get("steps", 0)), iters,
                           float(res), float(wf), float(ws), int(self.traffic()), time.perf_counter() - t0)
        self.records.append(rec)
        self.window += 1
        self.time = t + dt
        self.on_window(rec, fo, so)
        if s.scheme != "implicit":
            self._check_instability(rec)
        if self.checkpointer is not None:
            self.checkpointer.after_window(self, bool(fo["stats"].get("checkpoint_exact", True)))
        return rec

    # --------------------------------------------------------------- checkpoints
    STATE = ("window", "time", "kin", "last_loads", "residuals", "acc", "records")

    def export_state(self) -> dict:
        """Everything needed to continue this run exactly: the coupler's and both participants' state."""
        st = {k: getattr(self, k) for k in self.STATE}
        st["fluid"] = self.fluid.export()
        st["structure"] = self.structure.export()
        return st

    def import_state(self, st: dict) -> None:
        for k in self.STATE:
            setattr(self, k, st[k])
        self.fluid.import_(st["fluid"])
        self.structure.import_(st["structure"])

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
        self.fluid.save()
        self.structure.save()
        start = self.kin
        # predictor: eq. (16) extrapolation over the window
        guess = {}
        for n in self.names:
            k = start[n]
            guess[n] = {"x": np.asarray(k["x"]) + dt * np.asarray(k["v"]) + 0.5 * dt * dt * np.asarray(k["a"]),
                        "theta": np.asarray(k["theta"]) + dt * np.asarray(k["omega"])
                        + 0.5 * dt * dt * np.asarray(k["alpha"])}
        d = _pack(guess, self.names, self.scale)
        d_n = _pack(start, self.names, self.scale)
        self.acc.reset()
        wf = ws = 0.0
        res = math.inf
        last = None  # (d, d~) of the last iteration that both sides completed
        best = None  # (|r|, d, d~) of the smallest residual so far
        fallbacks = 0
        it = 0
        while it < s.max_iterations:
            it += 1
            if it > 1:
                self.fluid.restore()
                self.structure.restore()
            end = _unpack(d, self.names, self.sizes, self.scale)
            try:
                fo = self.fluid.advance(w, t, dt, {"kinematics": start, "end": end})
                so = self.structure.advance(w, t, dt, {"loads": fo["loads"]})
            except Exception as exc:
                if not _is_participant_failure(exc) or last is None or fallbacks >= 3:
                    raise
                # the iterate was too far off for a solver (e.g. the fluid diverged): forget the
                # quasi-Newton model and step back towards the last completed iterate
                fallbacks += 1
                self.acc.reset()
                if hasattr(self.acc, "history"):
                    self.acc.history = []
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
            last = (d, d_tilde)
            rn = float(np.linalg.norm(r))
            if best is not None and rn > 2.0 * best[0]:
                # the model (e.g. secants reused from earlier windows) sent the iterate the wrong
                # way: forget it and relax from the best iterate of this window
                self.acc.reset()
                if hasattr(self.acc, "history"):
                    self.acc.history = []
                d = best[1] + s.relaxation * (best[2] - best[1])
                continue
            if best is None or rn < best[0]:
                best = (rn, d, d_tilde)
            d = self.acc.update(d, d_tilde)
        if s.stop_on_nonconvergence:
            raise CouplingError(f"implicit coupling did not converge in window {w} (t = {t:.6g} s): residual "
                                f"{res:.3g} > tolerance {s.tolerance:g} after {s.max_iterations} iterations",
                                status="diverged")
        return fo, so, s.max_iterations, res, wf, ws

    def finalize(self):
        out = {}
        for h in (self.fluid, self.structure):
            try:
                out[h.name] = h.finalize()
            except Exception as exc:  # a participant that is already gone
                out[h.name] = {"error": str(exc)}
        return out
