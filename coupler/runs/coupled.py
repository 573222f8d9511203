"""Coupled runs: a scene with a [fluid] and [[structures]] -> coupler + fluid + structure.

* :func:`run_coupled` runs the schedule (coupler/schemes/coupling.py) in this process
  with the participants as objects (``mpsfem run SCENE --single-process``).
* :func:`run_coupler` is the coupler process (``mpsfem coupler SCENE --bind EP``):
  it binds a :class:`~coupler.wire.hub.Hub`, waits for the peers "fluid" and
  "structure" (any order, any machine), sends each its part of the scene,
  runs the schedule and writes results.h5 (fluid frames, probes,
  /structure/<name>/..., /coupling/windows).
* :func:`~coupler.runs.launch.launch` (coupler/runs/launch.py) is ``mpsfem run SCENE`` for a
  coupled scene: the coupler and both peers as three OS processes.

Each takes the typed scene (:class:`adapters.spec.Scene`; a resolved scene table is turned into
one on entry); each participant receives its sections as plain data (:func:`participant_configs`).
"""
from __future__ import annotations

import logging
from pathlib import Path
import sys
import time

import numpy as np

from adapters.base import DIVERGED_CODES, ErrorCode  # codes meaning a numerical divergence: "diverged"
from adapters.spec import Scene
from coupler.io.output import ResultsWriter
from coupler.io.progress import Progress
from coupler.runs.fluid import RunResult, setup_logging
from coupler.runs.launch import _free_port, check_external_programs, launch  # noqa: F401 (re-exported)
from coupler.runtime import signals
from coupler.schemes.coupling import Coupling
from coupler.schemes.handles import LocalHandle, RemoteHandle
from coupler.schemes.records import WindowRecord
from coupler.schemes.settings import AddedMassInstability, CouplingError, Settings

log = logging.getLogger("mpsfem")

FLUID_SECTIONS = ("scene", "fluid", "tank", "walls", "probes", "output")
STRUCTURE_SECTIONS = ("scene", "structure", "structures", "output")


# --------------------------------------------------------------------------- configuration
def settings(scene: Scene) -> Settings:
    """The schedule's settings of the scene's ``[coupling]`` (and the fluid step and end time): every
    Settings field copied by name from the typed spec (:meth:`Settings.from_spec`), so no key is listed here."""
    scene = Scene.coerce(scene)
    return Settings.from_spec(scene.coupling, dt_fluid=scene.fluid.dt, t_end=scene.scene.t_end)


def participant_configs(scene: Scene):
    """(fluid config, structure config): each side's part of the scene, as plain data (the wire
    carries it; the adapter turns it back into its typed sections), and the coupling settings."""
    scene = Scene.coerce(scene)
    cp, fl, ss = scene.coupling, scene.fluid, scene.structure
    common = {"k": cp.k, "scheme": cp.scheme, "heartbeat_timeout": cp.heartbeat_timeout,
              "start_timeout": cp.start_timeout}
    fluid = dict(common, scene=scene.to_dict(FLUID_SECTIONS), dt=fl.dt, adapter=fl.adapter, command=list(fl.command))
    structure = dict(common, scene=scene.to_dict(STRUCTURE_SECTIONS), dt=ss.dt, adapter=ss.adapter,
                     command=list(ss.command))
    return fluid, structure


# --------------------------------------------------------------------------- results
def courant_problem(stats: dict, scene: Scene, t: float) -> str | None:
    """Why a window's flow is past the Courant limit, or None: the fluid's reported Courant number
    u_max dt_f / l0 (adapters/mps.py window stats) above its ``courant_limit`` (fluid_mps/timestep.py).
    A coupled run's dt is fixed at t = 0 (docs/method.md, "The time step"); a flow that speeds up past
    the limit stops the run as "diverged" rather than stepping on silently. An external fluid that
    reports no Courant number is not checked."""
    c, limit = stats.get("courant"), stats.get("courant_limit")
    if c is None or limit is None or not float(c) > float(limit):
        return None
    fl, k = scene.fluid, scene.coupling.k if scene.coupling is not None else 1
    return (f"the flow's Courant number u_max dt / l0 = {float(c):.3g} passed the limit {float(limit):g} at "
            f"t = {t:.6g} s (u_max {float(stats.get('u_max', 0.0)):.3g} m/s, fluid.dt {fl.dt:.3g} s, "
            f"fluid.spacing {fl.spacing:g} m): lower fluid.dt (structure.dt = coupling.k x fluid.dt, "
            f"coupling.k = {k}) so that u_max dt / l0 stays below {float(limit):g}")


class Recorder:
    """Writes a coupled run into results.h5 as the windows complete."""

    def __init__(self, scene: Scene, out: Path, mode: str, restarting: bool = False, run_id: str = ""):
        self.scene = scene = Scene.coerce(scene)
        self.probe_names = [p.name for p in scene.probes]
        self.restarting = restarting
        self.out = Path(out)
        self.mode, self.run_id = mode, run_id
        self.aside = None  # a damaged earlier results.h5, renamed to this when the restart commits
        self.descs = ({}, {})
        self._open()

    def _open(self):
        """A new results.h5 (under a temporary name on a restart: it replaces the earlier file only
        once the first window from the checkpoint has succeeded, :meth:`commit`)."""
        scene, output = self.scene, self.scene.output
        self.writer = ResultsWriter(self.out, scene.to_toml(), scene.dim, self.probe_names,
                                    write_xdmf=output.xdmf and output.frames,
                                    extra_attrs={"run": "coupled", "processes": self.mode, "run_id": self.run_id},
                                    defer_swap=self.restarting)
        self.writer.structure_xdmf = output.xdmf
        self.writer.structure_xdmf_interval = scene.scene.output_interval
        g = self.writer.f.create_group("coupling/windows")
        self.cols = {}
        for name in WindowRecord.fields(scene.dim):  # 3D: the force columns get their z component
            ints = ("window", "fluid_steps", "structure_steps", "iterations", "bytes", "converged")
            dtype = "i8" if name in ints else "f8"
            self.cols[name] = g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
        self.writer.reserve_chunks(len(self.cols) * 1024 * 8)
        self.buf = []
        self.theta = {}
        self.last_flush = time.perf_counter()
        self.frames_on = output.frames
        self.last_out = {}

    def on_start(self, f_desc, s_desc):
        self.descs = (f_desc, s_desc)
        w = self.writer
        w.set_attr("n_particles", int(f_desc.get("n_particles", 0)))
        w.set_attr("n_fluid", int(f_desc.get("n_fluid", 0)))
        w.set_attr("n_structure_particles", int(f_desc.get("n_structure_particles", 0)))
        kin = s_desc.get("kinematics", {})
        for i, st in enumerate(s_desc.get("structures", [])):
            attrs = {"kind": self.scene.structure.adapter, "length": st["length"], "thickness": st["thickness"],
                     "elements": st["n_elements"], "root": np.asarray(st["root"]),
                     "direction": np.asarray(st["direction"])}
            if attrs["kind"] == "beam":  # EI gives the bending moment in structure.xdmf
                from coupler.runs.structure import build_beam

                attrs["EI"] = build_beam(self.scene.structures[i], i).EI
            theta = kin.get(st["name"], {}).get("theta")  # a beam's nodal rotations; a 3D plate's are vectors
            w.add_structure(st["name"], len(st["nodes"]), attrs, rotation=theta is not None and np.ndim(theta) == 1)
        if self.restarting:  # the samples come from the earlier file (replay)
            return
        self._structure(s_desc.get("output", {}), kin)
        self._frames(f_desc.get("frames", []))
        w.flush()

    def replay(self, path, window: int, t: float, records=()):
        """Copy what an earlier run wrote up to the checkpoint (time t, windows < window).

        ``records``: the window records the checkpoint carries; those the earlier file never
        received (it flushes them every 2 s, a crash loses the rest) are taken from there."""
        import h5py

        from coupler.runs.fluid import replay_fluid

        eps = 1e-9 * max(1.0, abs(t))
        with h5py.File(path, "r") as f:
            replay_fluid(self.writer, f, t, self.probe_names)
            for name in f.get("structure", {}):
                g = f[f"structure/{name}"]
                for k in np.flatnonzero(g["time"][()] <= t + eps):
                    self.writer.structure(name, g["time"][k], g["nodes"][k], g["tip"][k], g["R"][k], g["theta"][k],
                                          rotation=g["rotation"][k] if "rotation" in g else None)
                self.theta[name] = float(g["theta"][()][g["time"][()] <= t + eps][-1])
            if "coupling/windows/window" in f:
                cols = {k: f[f"coupling/windows/{k}"][()] for k in WindowRecord.FIELDS}
                zs = {k: f[f"coupling/windows/{k}"][()] for k in WindowRecord.FIELDS_Z if f"coupling/windows/{k}" in f}
                for k in np.flatnonzero(cols["window"] < window):
                    r = WindowRecord(*[cols[c][k].item() for c in WindowRecord.FIELDS])
                    for c, v in zs.items():
                        setattr(r, c, v[k].item())
                    self.buf.append(r)
        have = {r.window for r in self.buf}
        self.buf.extend(r for r in records if r.window < window and r.window not in have)
        self.buf.sort(key=lambda r: r.window)
        self.flush()

    def replay_records(self, records, window: int):
        """Without an earlier results.h5: the window records the checkpoint carries."""
        self.buf.extend(r for r in records if r.window < window)
        self.flush()

    def replay_or_keep_aside(self, path, window: int, t: float, records, quiet: bool):
        """A restart's copy of the earlier results.h5; one that cannot be read back (damaged) does
        not stop the restart: said so, the new file starts from the checkpoint (its window records
        included) and the damaged one is kept as results.h5.damaged when the restart commits."""
        from coupler.io.output import WriteError
        from coupler.runs.fluid import damaged_results

        if not path.exists():
            return self.replay_records(records, window)
        try:
            self.replay(path, window, t, records=records)
        except WriteError:
            raise
        except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
            self.writer.close("failed")  # our partial copy goes; the earlier file is not touched
            self.buf, self.theta = [], {}
            self._open()
            self.on_start(*self.descs)
            self.aside = damaged_results(path, exc, t, quiet, records=True)
            self.replay_records(records, window)

    def commit(self):
        """The restart's file becomes results.h5 (a damaged earlier one is renamed aside first)."""
        from coupler.runs.fluid import commit_results

        if not self.writer.committed:
            self.flush()
            commit_results(self.writer, self.aside)

    def _frames(self, frames):
        if not self.frames_on:
            return
        for fr in frames:
            self.writer.frame(fr["time"], fr["position"], fr["velocity"], fr["pressure"], fr["kind"])

    def _structure(self, outputs, kinematics=None):
        for name, o in outputs.items():
            raw = float(o["theta"])
            prev = self.theta.get(name)
            th = raw if prev is None else prev + ((raw - prev + 180.0) % 360.0 - 180.0)
            self.theta[name] = th
            self.writer.structure(name, o["time"], o["nodes"], o["tip"], o["R"], th,
                                  rotation=(kinematics or {}).get(name, {}).get("theta"))
        self.last_out = outputs

    def on_window(self, rec: WindowRecord, fo: dict, so: dict):
        self.removed = int(fo.get("stats", {}).get("removed", getattr(self, "removed", 0)))
        st = fo.get("stats", {})  # the fluid's PPE counts so far (an external fluid may not send them)
        self.ppe = {k: st[k] for k in ("ppe_missed", "ppe_failed", "ppe_worst") if k in st}
        self._frames(fo.get("frames", []))
        pr = fo.get("probes")
        if pr is not None and len(self.probe_names):
            for t, v in zip(np.asarray(pr["time"]), np.asarray(pr["values"])):
                self.writer.probe(float(t), v)
        self._structure(so.get("output", {}), so.get("kinematics", {}))
        self.buf.append(rec)
        if not self.writer.committed:  # the first window after a restart went well
            self.commit()
        if time.perf_counter() - self.last_flush > 2.0:
            self.flush()
        problem = courant_problem(st, self.scene, rec.t)  # the window is recorded, then the run stops
        if problem:
            raise CouplingError(problem, "diverged")

    def flush(self):
        if self.buf:
            self.writer._need(len(self.buf) * 8 * len(self.cols) + self.writer._pending_bytes())
            self.writer._guard("the window records", self._flush_rows)
        self.writer.flush()
        self.last_flush = time.perf_counter()

    def _flush_rows(self):
        n0 = self.cols["window"].shape[0]
        for name, ds in self.cols.items():
            ds.resize((n0 + len(self.buf),))
            ds[n0:] = [getattr(r, name) for r in self.buf]
        self.buf.clear()

    def close(self, status, **attrs):
        """Close results.h5 with ``status``; returns the reason when writing failed (else None)."""
        from coupler.io.output import WriteError

        problem = None
        if self.writer.broken is None and self.writer.f.id.valid:
            try:
                self.flush()
            except WriteError as exc:
                problem = str(exc)
                self.buf.clear()
        return self.writer.close(status, **attrs) or problem


# --------------------------------------------------------------------------- the schedule loop
def _drive(scene: Scene, out, fluid, structure, quiet, mode, traffic=None, restart=None) -> RunResult:
    from coupler.io import checkpoint

    from coupler.io.output import WriteError

    t_wall = time.perf_counter()
    st = settings(scene)
    ckpt, previous = None, None
    run_id = checkpoint.new_run_id()
    if restart is not None:
        try:
            ckpt = checkpoint.load(restart)
        except checkpoint.CheckpointError as exc:
            from adapters.base import SceneError

            raise SceneError("--restart", str(exc)) from None
        # the earlier results stay where they are until the first window from the checkpoint succeeded
        previous = Path(out) / "results.h5"
        run_id = checkpoint.run_id(ckpt) or run_id
    else:  # a new run owns OUT/checkpoints: an earlier run's are moved aside
        from coupler.runs.fluid import _set_aside_checkpoints

        _set_aside_checkpoints(Path(out), quiet)
    try:
        rec = Recorder(scene, out, mode, restarting=ckpt is not None, run_id=run_id)
    except WriteError as exc:
        log.error("failed: cannot write the results: %s", exc)
        for h in (fluid, structure):  # tell the peers
            try:
                h.finalize()
            except Exception:
                pass
        return RunResult("failed", f"cannot write the results: {exc.strerror or exc}", 0, 0.0, 0.0, {})
    coupling = Coupling(st, fluid, structure, on_window=rec.on_window, on_start=rec.on_start, traffic=traffic)
    cp = scene.coupling
    if cp.checkpoint_interval > 0 or cp.checkpoint_windows > 0:
        coupling.checkpointer = checkpoint.Checkpointer(out, cp.checkpoint_interval, cp.checkpoint_windows,
                                                        cp.checkpoint_keep, scene.to_toml(),
                                                        extra=lambda: _before_checkpoint(rec), run_id=run_id)
    fcfg, scfg = participant_configs(scene)
    progress = Progress(scene.scene.t_end, scene.scene.name, quiet)
    status, message = "failed", ""
    totals = {"fluid": 0.0, "structure": 0.0}
    signal_guard = signals.handled(raise_now=True)
    sig = signal_guard.__enter__()
    gone = None

    def show(c):
        sig.check()  # a signal whose exception Python dropped (a __del__, a weakref callback) stops here
        r = c.records[-1]
        totals["fluid"] += r.wall_fluid
        totals["structure"] += r.wall_structure
        extra = f"window {r.window}  it {r.iterations}  res {r.residual:.2g}"
        for name, o in rec.last_out.items():  # a 3D plate's tip has three components
            extra += f"  {name} tip (" + ", ".join(f"{c:+.4f}" for c in np.ravel(o["tip"])[:3]) + ") m"
        totals["steps"] = totals.get("steps", 0) + r.fluid_steps
        progress.update(c.time, totals["steps"], extra)

    try:
        f_desc, s_desc = coupling.initialize(fcfg, scfg)
        log.info("coupled scene %s (%s): %d particles (%d fluid, %d structure), %d structure(s), k %d, "
                 "dt_f %g s, dt_s %g s, scheme %s", scene.scene.name, mode, f_desc.get("n_particles", 0),
                 f_desc.get("n_fluid", 0), f_desc.get("n_structure_particles", 0), len(s_desc.get("structures", [])),
                 st.k, st.dt_fluid, st.dt_structure, st.scheme)
        if ckpt is not None:
            coupling.import_state(ckpt)  # each participant checks its state against the scene's
            rec.replay_or_keep_aside(previous, coupling.window, coupling.time, coupling.records, quiet)
            rec.theta.update(ckpt.get("extra", {}).get("theta", {}))
            totals["steps"] = sum(r.fluid_steps for r in coupling.records)
            log.info("restarted from %s at window %d, t = %.6g s", restart, coupling.window, coupling.time)
            if not quiet:
                print(f"mpsfem: restarting from {restart} (window {coupling.window}, t = {coupling.time:.6g} s)",
                      file=sys.stderr)
        coupling.run(progress=show)
        if coupling.time >= st.t_end * (1 - 1e-9):
            status = "completed"
            rec.commit()  # (a restart from a checkpoint at t_end ran no window)
        else:
            message = f"the schedule stopped at t = {coupling.time:.6g} s before t_end = {st.t_end:g} s"
    except AddedMassInstability as exc:
        status, message = "diverged", str(exc)
    except CouplingError as exc:
        status, message = exc.status if exc.status in ("diverged", "interrupted") else "diverged", str(exc)
    except WriteError as exc:
        status, message = "failed", f"cannot write the results or a checkpoint at t = {coupling.time:.6g} s: " \
                                    f"{exc.strerror or exc}"
    except KeyboardInterrupt as exc:
        from coupler.runs.fluid import stop_status

        sig.raise_now = False  # the stop under way is not cut short by a second signal
        status, message = stop_status(exc, sig, coupling.time)
    except Exception as exc:
        from adapters.base import AdapterError
        from coupler.wire.errors import PeerLost, RemoteError, TransportError

        if sig.received is not None:
            from coupler.runs.fluid import stop_status

            status, message = stop_status(exc, sig, coupling.time)
        elif isinstance(exc, PeerLost):
            status, message = "interrupted", f"the {exc.name} process was lost ({exc.reason})"
        elif isinstance(exc, RemoteError) and exc.code == ErrorCode.INTERRUPTED:
            status, message = "interrupted", exc.reason or f"the {exc.name} process was stopped"
            gone = exc.name  # it has said goodbye: no finalize to wait for
        elif isinstance(exc, RemoteError):  # "diverged" only for a numerical divergence
            status = "diverged" if exc.code in DIVERGED_CODES else "failed"
            message = f"the {exc.name} participant failed: {exc.reason}"
        elif isinstance(exc, AdapterError):
            status, message = ("diverged" if exc.code in DIVERGED_CODES else "failed"), str(exc)
        elif isinstance(exc, TransportError):  # a protocol error, a timeout: not a divergence
            status, message = "failed", f"{type(exc).__name__}: {exc}"
        elif isinstance(exc, OSError):  # e.g. a checkpoint that does not fit (removed: the previous one stays)
            status, message = "failed", f"{type(exc).__name__} at t = {coupling.time:.6g} s: {exc}"
        else:  # a bug or an unexpected failure: recorded as such, the traceback goes to run.log
            status, message = "failed", (f"{type(exc).__name__}: {exc} (at t = {coupling.time:.6g} s; "
                                         f"traceback in run.log)")
            log.exception("unexpected failure")
    finally:
        sig.raise_now = False  # a signal from here on must not cut the status and the close short
        progress.done()
        if status != "completed":
            log.error("%s: %s", status, message)
        if gone is None:
            stats = coupling.finalize()
        else:
            stats = {gone: {"error": "stopped"}}
            for h in (coupling.fluid, coupling.structure):
                if h.name != gone:
                    try:
                        stats[h.name] = h.finalize()
                    except Exception as exc:  # already gone too
                        stats[h.name] = {"error": str(exc)}
        wall = time.perf_counter() - t_wall
        if coupling.checkpointer is not None:
            try:
                rec.writer.set_attr("checkpoints_written", len(coupling.checkpointer.written))
                rec.writer.set_attr("seconds_checkpoints", coupling.checkpointer.seconds)
            except WriteError:
                pass
        if not rec.writer.committed:
            message += f"; the restart did not get past its checkpoint: {Path(out) / 'results.h5'} is left as it was"
        problem = rec.close(status, wall_time=wall, steps=sum(r.fluid_steps for r in coupling.records),
                            removed_particles=getattr(rec, "removed", 0),
                            windows=len(coupling.records), message=message, seconds_fluid=totals["fluid"],
                            seconds_structure=totals["structure"], t_final=float(coupling.time),
                            nonconverged_windows=coupling.nonconverged,
                            trust_region_cuts=getattr(coupling, "trust_cuts", 0),
                            newton_windows=getattr(coupling, "newton_windows", 0),
                            split_windows=getattr(coupling, "split_windows", 0),
                            oscillation=(coupling.oscillation or {}).get("message", ""),
                            **_ppe_attrs(getattr(rec, "ppe", {})))
        if problem:
            log.error("results: %s", problem)
            if status == "completed":
                status, message = "failed", problem
        signal_guard.__exit__(None, None, None)
        log.info("status %s after %d windows, t = %.6g s, wall %.2f s (fluid %.2f s, structure %.2f s); %s",
                 status, len(coupling.records), coupling.time, wall, totals["fluid"], totals["structure"], stats)
    steps = sum(r.fluid_steps for r in coupling.records)
    return RunResult(status, message, steps, coupling.time, wall,
                     {"fluid": totals["fluid"], "structure": totals["structure"]})


def _before_checkpoint(rec: Recorder) -> dict:
    """Flush results.h5 before a checkpoint is written (so the file holds every window the
    checkpoint covers); the extra data of the checkpoint."""
    rec.flush()
    return {"theta": dict(rec.theta)}


def _ppe_attrs(ppe: dict) -> dict:
    """results.h5 attributes of the fluid's PPE counts, named as in fluid-only runs."""
    names = {"ppe_missed": "ppe_missed", "ppe_failed": "ppe_failed", "ppe_worst": "ppe_worst_residual"}
    return {names[k]: v for k, v in ppe.items()}


def run_coupled(scene: Scene, out, quiet: bool = False, restart=None) -> RunResult:
    """The whole coupled run in this process (participants as objects, no sockets).

    ``restart``: a checkpoint file to continue from (see coupler/io/checkpoint.py)."""
    from adapters import create

    scene = Scene.coerce(scene)
    out = Path(out)
    check_external_programs(scene)
    setup_logging(out, quiet, append=restart is not None)
    fluid = LocalHandle("fluid", create("fluid", scene.fluid.adapter))
    structure = LocalHandle("structure", create("structure", scene.structure.adapter))
    return _drive(scene, out, fluid, structure, quiet, "single", restart=restart)


def run_coupler(scene: Scene, out, bind: str, quiet: bool = False, curve=None, ready_file=None,
                restart=None, token=None) -> RunResult:
    """The coupler process: bind, wait for both peers, run the schedule, write results."""
    from coupler.wire.errors import PeerLost, TransportTimeout
    from coupler.wire.hub import Hub

    scene = Scene.coerce(scene)
    out = Path(out)
    setup_logging(out, quiet, append=restart is not None)
    cp = scene.coupling
    hub = Hub(bind, ["fluid", "structure"], peer_timeout=cp.heartbeat_timeout, curve=curve, token=token)
    try:
        if ready_file:
            Path(ready_file).write_text(hub.endpoint)
        log.info("coupler listening on %s", hub.endpoint)
        if not quiet:
            print(f"mpsfem coupler: listening on {hub.endpoint}, waiting for fluid and structure", file=sys.stderr)
        try:
            hub.wait_for_peers(timeout=cp.start_timeout)
        except (TransportTimeout, PeerLost) as exc:  # "failed": nothing stopped it, the peers never came
            missing = sorted(set(hub.peer_names) - set(hub.connected))
            return RunResult("failed", f"{' and '.join(missing) or 'a peer'} did not connect within "
                             f"{cp.start_timeout:g} s (coupling.start_timeout; {exc})", 0, 0.0, 0.0, {})

        _say_compiling(hub, quiet)

        def traffic():
            c = hub.take_counters()
            return sum(v.bytes_sent + v.bytes_received for v in c.values())

        return _drive(scene, out, RemoteHandle("fluid", hub), RemoteHandle("structure", hub), quiet, "three",
                      traffic=traffic, restart=restart)
    finally:
        hub.close()


def _say_compiling(hub, quiet: bool) -> None:
    """A peer whose hello says it compiles its kernels (a first run on its machine) answers the
    config only once they are built: say so, so that the wait does not look like a hang."""
    names = [n for n in ("fluid", "structure") if hub.peer_info.get(n, {}).get("compiling") is True]
    if not names:
        return
    bound = RemoteHandle.FIRST_ANSWER
    who = " and ".join(names)
    text = f"{who}: compiling the numba kernels (a first run on that machine); waiting up to {bound:g} s"
    log.info(text)
    if not quiet:
        print(f"mpsfem coupler: {text}", file=sys.stderr)


def curve_server(folder):
    """CurveServer of the coupler from ``folder``: its own pair, authorising fluid.key and structure.key."""
    from adapters.base import SceneError
    from coupler.wire.keys import CurveServer, load_keypair

    d = Path(folder)
    try:
        public, secret = load_keypair(d / "coupler.key_secret")
        roles = {r: frozenset([load_keypair(d / f"{r}.key")[0]]) for r in ("fluid", "structure")}
    except (OSError, ValueError) as exc:
        raise SceneError("coupling.curve_keys", f"cannot read the CURVE keys in {d}: {exc}") from None
    if secret is None:
        raise SceneError("coupling.curve_keys", f"{d / 'coupler.key_secret'} has no secret-key line")
    # each key joins as its own role only
    return CurveServer(public, secret, roles["fluid"] | roles["structure"], roles)
