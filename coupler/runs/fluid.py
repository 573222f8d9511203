"""Fluid-only runs: scene -> particles -> MPS solver -> results.h5.

A scene without structures runs here directly, in this process: no coupler,
no sockets, no extra processes (model only what the scene requires).
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
import math
from pathlib import Path
import sys
import time

import numpy as np

from fluid_mps import Divergence, MPSSolver, PHASES

from adapters.fluid_setup import PARAM_KEYS, build_particles, fluid_parameters  # noqa: F401 (re-exported)
from adapters.spec import Scene

from coupler.io.output import OutputError, ResultsWriter, WriteError, check_out_folder
from coupler.io.progress import Progress
from coupler.runtime import signals

log = logging.getLogger("mpsfem")


def build_solver(scene: Scene) -> MPSSolver:
    """The MPS solver of a scene's fluid (a :class:`~adapters.spec.Scene` or its resolved table)."""
    scene = Scene.coerce(scene)
    pos, vel, kind, parent = build_particles(scene)
    dom = scene.fluid.domain
    return MPSSolver(pos, vel, kind, fluid_parameters(scene), (dom[0], dom[1]), parent)


def landing_dt(dt: float, remaining: float) -> float:
    """The next step that lands on t_end without a sliver step: ``dt`` while at least 2 dt
    remain, half the remainder when between dt and 2 dt (the last two steps are equal and
    within the step limit), the remainder when at most dt. A sliver (a last step a small
    fraction of dt) wrecks the pressure of the frame it ends, since the mixed source of the
    pressure Poisson equation has 1/dt and 1/dt^2 terms (fluid_mps/ppe.py): a 1e-5 s step after
    steps of 9.9e-4 s left 36 % of the fluid particles at p = 0 against 13 % in the frames before."""
    if remaining <= dt * (1.0 + 1e-12):
        return remaining
    if remaining < 2.0 * dt:
        return 0.5 * remaining
    return dt


@dataclass
class RunResult:
    status: str
    message: str
    steps: int
    time: float
    wall_time: float
    phase_seconds: dict


class _LogFile(logging.FileHandler):
    """run.log: a full disk loses log lines, never the run (no "--- Logging error ---" dumps)."""

    def handleError(self, record):
        pass


def setup_logging(out: Path, quiet: bool, append: bool = False):
    """Start run.log in ``out`` (checked first: a folder that cannot be written, or whose
    results.h5 is open elsewhere, raises :class:`~coupler.io.output.OutputError` before anything
    in it is touched)."""
    out = Path(out)
    check_out_folder(out)
    logger = logging.getLogger("mpsfem")
    logger.setLevel(logging.INFO)
    for h in list(logger.handlers):
        logger.removeHandler(h)
        h.close()
    fh = _LogFile(out / "run.log", mode="a" if append else "w")
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    logger.addHandler(fh)
    logger.propagate = False
    return logger


class FluidRun:
    """A fluid-only run, one step at a time: what ``mpsfem run`` does for a scene without structures.

    ``FluidRun(scene, out)`` sets up the solver, the log, ``results.h5`` (and ``results.xdmf``)
    and writes the first frame; each :meth:`advance` takes one step, samples the probes,
    writes a frame when one is due and updates the progress display, and returns whether
    t_end is still ahead; :meth:`finish` closes the output with the run's status.
    :func:`run_fluid` drives it to the end.
    """

    def __init__(self, scene: Scene, out, quiet: bool = False, restart=None):
        from coupler.io import checkpoint

        self.out = Path(out)
        setup_logging(self.out, quiet, append=restart is not None)
        self.t_wall = time.perf_counter()
        self.scene = scene = Scene.coerce(scene)
        self.solver = solver = build_solver(scene)
        fl = self.fl = scene.fluid
        info, output = scene.scene, scene.output
        self.t_end = info.t_end
        self.interval = info.output_interval
        self.probes = scene.probes
        self.probe_pos = np.array([p.position for p in self.probes], float).reshape(-1, info.dim)
        self.phase = {k: 0.0 for k in PHASES}
        self.frames_on = output.frames
        self.eps = 1e-9 * self.t_end
        self.next_frame = self.interval
        self.aside = None  # a damaged results.h5 to keep as results.h5.damaged once the restart commits
        ckpt = None
        if restart is not None:
            ckpt = checkpoint.load(restart)  # CheckpointError: the caller says so
            self._import(ckpt["fluid"])  # RestartRefused before anything is written
        else:
            _set_aside_checkpoints(self.out, quiet)
        self.run_id = (checkpoint.run_id(ckpt) if ckpt else "") or checkpoint.new_run_id()
        self.writer = self._open_writer(solver, defer_swap=restart is not None)
        log.info("scene %s: %d particles (%d fluid), spacing %g m, re/l0 %g, n0 %.4f, lambda/l0^2 %.4f, |F|0 %.4f",
                 info.name, len(solver.pos), solver.n_fluid, fl.spacing, fl.re_ratio,
                 solver.n0, solver.lam / fl.spacing ** 2, solver.f0)
        self.progress = Progress(self.t_end, info.name, quiet)
        self.checkpointer = None
        if output.checkpoint_interval > 0 or output.checkpoint_steps > 0:
            self.checkpointer = checkpoint.Checkpointer(self.out, output.checkpoint_interval, output.checkpoint_steps,
                                                        2, scene.to_toml(), run_id=self.run_id)
        try:
            if ckpt is not None:
                self._replay(restart, quiet)
            elif self.frames_on:
                self._save_frame()
        except WriteError as exc:  # not even the first frame fits: close the file as failed
            self.writer.close("failed", message=f"cannot write the results: {exc.strerror or exc}", t_final=0.0)
            raise

    def _open_writer(self, solver, defer_swap: bool) -> ResultsWriter:
        """A new results.h5 of this run (``defer_swap``: under a temporary name until :meth:`_commit`);
        ``solver`` gives the particle counts of its attributes."""
        sc = self.scene
        return ResultsWriter(self.out, sc.to_toml(), sc.dim, [p.name for p in self.probes],
                             write_xdmf=sc.output.xdmf and sc.output.frames,
                             extra_attrs={"n_particles": len(solver.pos), "n_fluid": solver.n_fluid,
                                          "run": "fluid", "run_id": self.run_id},
                             defer_swap=defer_swap)

    def _import(self, data: bytes) -> None:
        """Load a checkpoint's fluid state into the solver just built from the scene, after checking
        it against that solver (statecodec's structure check, then :func:`solver_state_problem`)."""
        from adapters.mps import solver_state_problem
        from adapters.statecodec import StateError, check_like, loads

        try:
            state = loads(data, fluid_state_classes(), what="fluid state")
            check_like(self._state(), state, "fluid state")
        except StateError as exc:
            raise RestartRefused(str(exc)) from None
        problem = solver_state_problem(self.solver, state["solver"])
        if problem:
            raise RestartRefused(f"fluid state: {problem}")
        self.solver, self.next_frame = state["solver"], state["next_frame"]
        self.phase.update(state["phase"])
        np.random.set_state(state["rng"])

    def _state(self) -> dict:
        """What a checkpoint holds of this run (bar the scene): the solver, the next frame time,
        the phase timings and numpy's generator."""
        return {"solver": self.solver, "next_frame": float(self.next_frame), "phase": dict(self.phase),
                "rng": np.random.get_state()}

    def _checkpoint_state(self) -> dict:
        from adapters.statecodec import dumps

        solver = self.solver
        if solver.ppe.method == "pyamg":  # a pyamg hierarchy is not plain data: rebuilt after the restart
            import copy

            solver = copy.copy(solver)
            solver.ppe = copy.copy(solver.ppe)
            solver.ppe._ml = solver.ppe._M = None
        return {"time": float(self.solver.time), "fluid": dumps(dict(self._state(), solver=solver),
                                                                fluid_state_classes())}

    def _replay(self, restart, quiet: bool) -> None:
        """A restart: the frames and probe samples of the earlier results.h5 up to the checkpoint's
        time go into the new file; a results.h5 that cannot be read is said so and kept aside."""
        import h5py

        previous = self.out / "results.h5"
        t = self.solver.time
        if previous.exists():
            try:
                with h5py.File(previous, "r") as f:
                    replay_fluid(self.writer, f, t, [p.name for p in self.probes])
            except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
                self.writer.close("failed")  # our partial copy: removed (the earlier file stays)
                self.writer = self._open_writer(self.solver, defer_swap=True)
                self.aside = damaged_results(previous, exc, t, quiet)
        self.writer.flush()
        log.info("restarted from %s at step %d, t = %.6g s", restart, self.solver.steps, t)
        if not quiet:
            print(f"mpsfem: restarting from {restart} (step {self.solver.steps}, t = {t:.6g} s)", file=sys.stderr)

    def _commit(self) -> None:
        """A restart's new results.h5 takes the name once a step from the checkpoint has succeeded."""
        if not self.writer.committed:
            self.writer.flush()
            commit_results(self.writer, self.aside)

    def _save_frame(self):
        s = self.solver
        self.writer.frame(s.time, s.pos, s.vel, s.pressure, s.kind)

    @property
    def running(self) -> bool:
        return self.solver.time < self.t_end - self.eps

    def advance(self) -> bool:
        """One step with its output; False once t_end is reached. Raises Divergence."""
        solver, fl = self.solver, self.fl
        dt = solver.stable_dt(fl.courant) if fl.dt == "auto" else fl.dt
        dt = landing_dt(dt, self.t_end - solver.time)
        st = solver.step(dt)
        for k, v in st.timings.items():
            self.phase[k] += v
        if st.removed:
            log.info("t = %.5f s: removed %d particles that left the domain (total %d)",
                     solver.time, st.removed, solver.removed_total)
        if len(self.probes):
            self.writer.probe(solver.time, solver.probe(self.probe_pos))
        if self.frames_on and solver.time >= self.next_frame - self.eps:
            self._save_frame()
            self.next_frame += self.interval * math.floor((solver.time - self.next_frame) / self.interval + 1 + 1e-9)
            log.info("t = %.5f s: frame written, step %d, dt %.3g s, PPE %d it (res %.2g), removed %d",
                     solver.time, solver.steps, dt, st.ppe_iterations, st.ppe_residual, solver.removed_total)
        self.progress.update(solver.time, solver.steps,
                             f"PPE {st.ppe_iterations:3d} it  removed {solver.removed_total}")
        self._commit()
        if self.checkpointer is not None:
            self.writer.flush()  # the file holds every step the checkpoint covers
            exact = solver.ppe.method != "pyamg" or solver.ppe._ml is None
            self.checkpointer.after_step(solver.steps, exact, self._checkpoint_state)
        return self.running

    def finish(self, status: str = "completed", message: str = "") -> RunResult:
        """Close the output with ``status``; "completed" only when t_end was reached (else "failed")."""
        solver = self.solver
        self.progress.done()
        if status == "completed" and self.running:
            status, message = "failed", f"the run stopped at t = {solver.time:.6g} s before t_end = {self.t_end:g} s"
        if status == "completed":
            self._commit()
        elif not self.writer.committed:
            message += f"; the restart did not get past its checkpoint: {self.out / 'results.h5'} is left as it was"
        wall = time.perf_counter() - self.t_wall
        problem = self.writer.close(status, wall_time=wall, steps=solver.steps, removed_particles=solver.removed_total,
                                    message=message, t_final=float(solver.time), ppe_missed=solver.ppe_missed,
                                    ppe_failed=solver.ppe_failed, ppe_worst_residual=solver.ppe_worst,
                                    **{f"seconds_{k}": v for k, v in self.phase.items()},
                                    **({"checkpoints_written": len(self.checkpointer.written),
                                        "seconds_checkpoints": self.checkpointer.seconds} if self.checkpointer else {}))
        if problem:
            if status != "failed":
                message = f"{message}; {problem}" if message else problem
            status = "failed"
        log.info("status %s after %d steps, t = %.6g s, wall %.2f s, removed %d particles; %s",
                 status, solver.steps, solver.time, wall, solver.removed_total,
                 ", ".join(f"{k} {v:.2f} s" for k, v in self.phase.items()))
        return RunResult(status, message, solver.steps, solver.time, wall, self.phase)


def run_fluid(scene: Scene, out, quiet: bool = False, restart=None) -> RunResult:
    """Run a fluid-only scene to scene.t_end, writing ``out/results.h5`` and ``out/results.xdmf``;
    ``restart``: a checkpoint of an earlier run in ``out`` to continue from (coupler/io/checkpoint.py)."""
    from coupler.io.checkpoint import CheckpointError

    with signals.handled(raise_now=False) as sig:
        try:
            run = FluidRun(scene, out, quiet, restart=restart)
        except WriteError as exc:
            return RunResult("failed", f"cannot write the results: {exc.strerror or exc}", 0, 0.0, 0.0, {})
        except (RestartRefused, CheckpointError) as exc:
            log.error("failed: --restart: %s", exc)
            return RunResult("failed", f"--restart: {exc}; {Path(out) / 'results.h5'} is left as it was",
                             0, 0.0, 0.0, {})
        status, message = "failed", ""
        try:
            while run.running and run.advance():
                sig.check()
            sig.check()
            status = "completed"
        except Divergence as exc:
            status, message = "diverged", str(exc)
            log.error("diverged: %s", message)
        except WriteError as exc:
            status = "failed"
            message = f"cannot write the results at t = {run.solver.time:.6g} s: {exc.strerror or exc}"
            log.error(message)
        except BaseException as exc:  # noqa: B036 - every end records its true status
            status, message = stop_status(exc, sig, run.solver.time)
            (log.warning if status == "interrupted" else log.exception)("%s: %s", status, message)
            if not isinstance(exc, (Exception, KeyboardInterrupt)):
                run.finish(status, message)
                raise
        result = run.finish(status, message)
    return result


class RestartRefused(ValueError):
    """A checkpoint whose state does not fit the scene's solver (a crafted or another scene's state)."""


def fluid_state_classes() -> tuple:
    """The fluid_mps classes a solver state is made of (adapters/statecodec.py; as adapters/mps.py)."""
    from fluid_mps.amg import Hierarchy
    from fluid_mps.neighbors import CellGrid
    from fluid_mps.ppe import PPESolver
    from fluid_mps.solver import MPSParameters, MPSSolver

    return (MPSSolver, MPSParameters, CellGrid, PPESolver, Hierarchy)


def _set_aside_checkpoints(out: Path, quiet: bool) -> None:
    """A new run owns OUT/checkpoints: an earlier run's are moved aside (said in run.log and on stderr)."""
    from coupler.io import checkpoint

    try:
        note = checkpoint.set_aside(out)
    except OSError as exc:
        raise OutputError(f"cannot move the earlier run's checkpoints in {out / 'checkpoints'} aside: "
                          f"{exc.strerror or exc}") from None
    if note:
        log.info(note)
        if not quiet:
            print(f"mpsfem: {note}", file=sys.stderr)


def replay_fluid(writer, f, t: float, probe_names) -> None:
    """Copy the particle frames and probe samples at times <= ``t`` from the open earlier
    results.h5 ``f`` into ``writer`` (a restart; the frames also when the restart turned
    output.frames off: they were written, they are kept)."""
    eps = 1e-9 * max(1.0, abs(t))
    if "fluid/frames" in f:
        for name in sorted(f["fluid/frames"]):
            g = f["fluid/frames"][name]
            if float(g.attrs["time"]) <= t + eps:
                writer.frame(float(g.attrs["time"]), g["position"][()], g["velocity"][()], g["pressure"][()],
                             g["kind"][()])
    names = list(probe_names)
    if names and all(f"probes/{n}" in f for n in names):
        ts = f[f"probes/{names[0]}/time"][()]
        vals = np.stack([f[f"probes/{n}/pressure"][()] for n in names], axis=1)
        for k in np.flatnonzero(ts <= t + eps):
            writer.probe(float(ts[k]), vals[k])


def damaged_results(path: Path, exc: BaseException, t: float, quiet: bool, records: bool = False) -> Path:
    """Say that the earlier results.h5 cannot be read back: the restart goes on from the checkpoint
    alone and keeps the damaged file beside the new one. Returns where it will be kept."""
    aside = path.with_name(path.name + ".damaged")
    kept = ", the window records from the checkpoint" if records else ""
    note = (f"warning: {path} cannot be read ({type(exc).__name__}: {str(exc)[:160]}): the restart goes on from "
            f"the checkpoint alone (frames and samples from t = {t:.6g} s on{kept}) and keeps the damaged file "
            f"as {aside} once its first step succeeds")
    log.warning(note)
    if not quiet:
        print(f"mpsfem: {note}", file=sys.stderr)
    return aside


def commit_results(writer, aside: Path | None) -> None:
    """Give a restart's new file the name results.h5; a damaged earlier one is renamed to ``aside`` first."""
    import os

    if aside is not None and writer.path.exists():
        os.replace(writer.path, aside)
    writer.commit()


def stop_status(exc: BaseException, sig, t: float) -> tuple[str, str]:
    """(status, message) of a run ended by ``exc``: "interrupted" for a signal (also when the
    signal surfaced as another exception inside compiled code), else "failed" with the reason."""
    if isinstance(exc, signals.Interrupted) or sig.received is not None:
        return "interrupted", f"interrupted by {sig.received or exc.signame} at t = {t:.6g} s"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", f"interrupted at t = {t:.6g} s"
    return "failed", f"{type(exc).__name__}: {exc} (at t = {t:.6g} s; traceback in run.log)"
