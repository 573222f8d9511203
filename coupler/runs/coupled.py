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

The results are written by :class:`~coupler.runs.recorder.Recorder` (coupler/runs/recorder.py).

Each takes the typed scene (:class:`adapters.spec.Scene`; a resolved scene table is turned into
one on entry); each participant receives its sections as plain data (:func:`participant_configs`).
"""
from __future__ import annotations

import logging
from pathlib import Path
import sys
import time

import numpy as np

from adapters.base import DIVERGED_CODES, AdapterError, ErrorCode, SceneError  # DIVERGED_CODES: "diverged"
from adapters.spec import Scene
from coupler.io import checkpoint
from coupler.io.output import WriteError
from coupler.io.progress import Progress
from coupler.runs.fluid import RunResult, _set_aside_checkpoints, setup_logging, stop_status
from coupler.runs.launch import _free_port, check_external_programs, launch  # noqa: F401 (re-exported)
from coupler.runs.recorder import Recorder, courant_problem  # noqa: F401 (re-exported)
from coupler.runtime import signals
from coupler.schemes.coupling import Coupling
from coupler.schemes.handles import LocalHandle, RemoteHandle
from coupler.schemes.settings import AddedMassInstability, CouplingError, Settings
from coupler.wire.errors import PeerLost, RemoteError, TransportError, TransportTimeout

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


# --------------------------------------------------------------------------- the schedule loop
def _restart_state(restart, out, quiet):
    """(checkpoint or None, the earlier results.h5 or None, run id) of a run: a restart reads its
    checkpoint (SceneError naming --restart when it cannot be used) and keeps its run id; a new run
    owns OUT/checkpoints, so an earlier run's are moved aside."""
    if restart is None:
        _set_aside_checkpoints(Path(out), quiet)
        return None, None, checkpoint.new_run_id()
    try:
        ckpt = checkpoint.load(restart)
    except checkpoint.CheckpointError as exc:
        raise SceneError("--restart", str(exc)) from None
    # the earlier results stay where they are until the first window from the checkpoint succeeded
    return ckpt, Path(out) / "results.h5", checkpoint.run_id(ckpt) or checkpoint.new_run_id()


def _failure(exc: Exception, sig, t: float):
    """(status, message, name of a peer that said goodbye or None) of a run that raised ``exc``:
    "interrupted" for a signal or a lost or stopped peer, "diverged" only for a numerical
    divergence, "failed" for everything else (the traceback of an unexpected one goes to run.log)."""
    if sig.received is not None:
        return (*stop_status(exc, sig, t), None)
    if isinstance(exc, PeerLost):
        return "interrupted", f"the {exc.name} process was lost ({exc.reason})", None
    if isinstance(exc, RemoteError) and exc.code == ErrorCode.INTERRUPTED:  # it has said goodbye
        return "interrupted", exc.reason or f"the {exc.name} process was stopped", exc.name
    if isinstance(exc, RemoteError):
        status = "diverged" if exc.code in DIVERGED_CODES else "failed"
        return status, f"the {exc.name} participant failed: {exc.reason}", None
    if isinstance(exc, AdapterError):
        return ("diverged" if exc.code in DIVERGED_CODES else "failed"), str(exc), None
    if isinstance(exc, TransportError):  # a protocol error, a timeout: not a divergence
        return "failed", f"{type(exc).__name__}: {exc}", None
    if isinstance(exc, OSError):  # e.g. a checkpoint that does not fit (removed: the previous one stays)
        return "failed", f"{type(exc).__name__} at t = {t:.6g} s: {exc}", None
    log.exception("unexpected failure")
    return "failed", f"{type(exc).__name__}: {exc} (at t = {t:.6g} s; traceback in run.log)", None


def _finalize_peers(coupling, gone):
    """Finalize both participants (``gone``: one that has said goodbye, not waited for)."""
    if gone is None:
        return coupling.finalize()
    stats = {gone: {"error": "stopped"}}
    for h in (coupling.fluid, coupling.structure):
        if h.name != gone:
            try:
                stats[h.name] = h.finalize()
            except Exception as exc:  # already gone too
                stats[h.name] = {"error": str(exc)}
    return stats


def _close_results(rec: Recorder, coupling, out, status: str, message: str, wall: float, totals: dict):
    """Write the run's final status and attributes into results.h5; (status, message), "failed"
    when the results could not be written."""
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
            return "failed", problem
    return status, message


def _refuse_peers(exc, fluid, structure) -> RunResult:
    """results.h5 cannot be written: tell the peers, and fail at once."""
    log.error("failed: cannot write the results: %s", exc)
    for h in (fluid, structure):
        try:
            h.finalize()
        except Exception:
            pass
    return RunResult("failed", f"cannot write the results: {exc.strerror or exc}", 0, 0.0, 0.0, {})


def _drive(scene: Scene, out, fluid, structure, quiet, mode, traffic=None, restart=None) -> RunResult:
    """The schedule of a coupled run with its two participants (objects or peers): results.h5,
    checkpoints, restart, progress, signals, and the run's one true end (status and reason)."""
    t_wall = time.perf_counter()
    st = settings(scene)
    ckpt, previous, run_id = _restart_state(restart, out, quiet)
    try:
        rec = Recorder(scene, out, mode, restarting=ckpt is not None, run_id=run_id)
    except WriteError as exc:
        return _refuse_peers(exc, fluid, structure)
    coupling = Coupling(st, fluid, structure, on_window=rec.on_window, on_start=rec.on_start, traffic=traffic)
    cp = scene.coupling
    if cp.checkpoint_interval > 0 or cp.checkpoint_windows > 0:
        coupling.checkpointer = checkpoint.Checkpointer(out, cp.checkpoint_interval, cp.checkpoint_windows,
                                                        cp.checkpoint_keep, scene.to_toml(),
                                                        extra=lambda: _before_checkpoint(rec), run_id=run_id)
    fcfg, scfg = participant_configs(scene)
    progress = Progress(scene.scene.t_end, scene.scene.name, quiet)
    status, message = "failed", ""
    totals = {"fluid": 0.0, "structure": 0.0, "steps": 0}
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
        totals["steps"] += r.fluid_steps
        progress.update(c.time, totals["steps"], extra)

    try:
        f_desc, s_desc = coupling.initialize(fcfg, scfg)
        log.info("coupled scene %s (%s): %d particles (%d fluid, %d structure), %d structure(s), k %d, "
                 "dt_f %g s, dt_s %g s, scheme %s", scene.scene.name, mode, f_desc.get("n_particles", 0),
                 f_desc.get("n_fluid", 0), f_desc.get("n_structure_particles", 0), len(s_desc.get("structures", [])),
                 st.k, st.dt_fluid, st.dt_structure, st.scheme)
        if ckpt is not None:
            _continue_from(coupling, rec, ckpt, previous, restart, quiet)
            totals["steps"] = sum(r.fluid_steps for r in coupling.records)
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
        sig.raise_now = False  # the stop under way is not cut short by a second signal
        status, message = stop_status(exc, sig, coupling.time)
    except Exception as exc:
        status, message, gone = _failure(exc, sig, coupling.time)
    finally:
        sig.raise_now = False  # a signal from here on must not cut the status and the close short
        progress.done()
        if status != "completed":
            log.error("%s: %s", status, message)
        stats = _finalize_peers(coupling, gone)
        wall = time.perf_counter() - t_wall
        status, message = _close_results(rec, coupling, out, status, message, wall, totals)
        signal_guard.__exit__(None, None, None)
        log.info("status %s after %d windows, t = %.6g s, wall %.2f s (fluid %.2f s, structure %.2f s); %s",
                 status, len(coupling.records), coupling.time, wall, totals["fluid"], totals["structure"], stats)
    steps = sum(r.fluid_steps for r in coupling.records)
    return RunResult(status, message, steps, coupling.time, wall,
                     {"fluid": totals["fluid"], "structure": totals["structure"]})


def _continue_from(coupling, rec: Recorder, ckpt: dict, previous, restart, quiet: bool) -> None:
    """A restart: the participants' and the schedule's states from the checkpoint (each participant
    checks its state against the scene's), the earlier results replayed (or kept aside)."""
    coupling.import_state(ckpt)
    rec.replay_or_keep_aside(previous, coupling.window, coupling.time, coupling.records, quiet)
    rec.theta.update(ckpt.get("extra", {}).get("theta", {}))
    log.info("restarted from %s at window %d, t = %.6g s", restart, coupling.window, coupling.time)
    if not quiet:
        print(f"mpsfem: restarting from {restart} (window {coupling.window}, t = {coupling.time:.6g} s)",
              file=sys.stderr)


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
