"""Fluid-only runs: scene -> particles -> MPS solver -> results.h5.

A scene without structures runs here directly, in this process: no coupler,
no sockets, no extra processes (model only what the scene requires).
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
import math
from pathlib import Path
import time

import numpy as np

from fluid_mps import Divergence, MPSSolver, PHASES

from adapters.fluid_setup import PARAM_KEYS, build_particles, fluid_parameters  # noqa: F401 (re-exported)
from adapters.spec import Scene

from coupler.io.output import ResultsWriter, WriteError, check_out_folder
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

    def __init__(self, scene: Scene, out, quiet: bool = False):
        self.out = Path(out)
        setup_logging(self.out, quiet)
        self.t_wall = time.perf_counter()
        self.scene = scene = Scene.coerce(scene)
        self.solver = solver = build_solver(scene)
        fl = self.fl = scene.fluid
        info, output = scene.scene, scene.output
        self.t_end = info.t_end
        self.interval = info.output_interval
        self.probes = scene.probes
        self.probe_pos = np.array([p.position for p in self.probes], float).reshape(-1, info.dim)
        self.writer = ResultsWriter(self.out, scene.to_toml(), info.dim, [p.name for p in self.probes],
                                    write_xdmf=output.xdmf and output.frames,
                                    extra_attrs={"n_particles": len(solver.pos), "n_fluid": solver.n_fluid})
        log.info("scene %s: %d particles (%d fluid), spacing %g m, re/l0 %g, n0 %.4f, lambda/l0^2 %.4f, |F|0 %.4f",
                 info.name, len(solver.pos), solver.n_fluid, fl.spacing, fl.re_ratio,
                 solver.n0, solver.lam / fl.spacing ** 2, solver.f0)
        self.progress = Progress(self.t_end, info.name, quiet)
        self.phase = {k: 0.0 for k in PHASES}
        self.frames_on = output.frames
        self.eps = 1e-9 * self.t_end
        if self.frames_on:
            try:
                self._save_frame()
            except WriteError as exc:  # not even the first frame fits: close the file as failed
                self.writer.close("failed", message=f"cannot write the results: {exc.strerror or exc}", t_final=0.0)
                raise
        self.next_frame = self.interval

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
        return self.running

    def finish(self, status: str = "completed", message: str = "") -> RunResult:
        """Close the output with ``status``; "completed" only when t_end was reached (else "failed")."""
        solver = self.solver
        self.progress.done()
        if status == "completed" and self.running:
            status, message = "failed", f"the run stopped at t = {solver.time:.6g} s before t_end = {self.t_end:g} s"
        wall = time.perf_counter() - self.t_wall
        problem = self.writer.close(status, wall_time=wall, steps=solver.steps, removed_particles=solver.removed_total,
                                    message=message, t_final=float(solver.time), ppe_missed=solver.ppe_missed,
                                    ppe_failed=solver.ppe_failed, ppe_worst_residual=solver.ppe_worst,
                                    **{f"seconds_{k}": v for k, v in self.phase.items()})
        if problem:
            if status != "failed":
                message = f"{message}; {problem}" if message else problem
            status = "failed"
        log.info("status %s after %d steps, t = %.6g s, wall %.2f s, removed %d particles; %s",
                 status, solver.steps, solver.time, wall, solver.removed_total,
                 ", ".join(f"{k} {v:.2f} s" for k, v in self.phase.items()))
        return RunResult(status, message, solver.steps, solver.time, wall, self.phase)


def run_fluid(scene: Scene, out, quiet: bool = False) -> RunResult:
    """Run a fluid-only scene to scene.t_end, writing ``out/results.h5`` and ``out/results.xdmf``."""
    with signals.handled(raise_now=False) as sig:
        try:
            run = FluidRun(scene, out, quiet)
        except WriteError as exc:
            return RunResult("failed", f"cannot write the results: {exc.strerror or exc}", 0, 0.0, 0.0, {})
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


def stop_status(exc: BaseException, sig, t: float) -> tuple[str, str]:
    """(status, message) of a run ended by ``exc``: "interrupted" for a signal (also when the
    signal surfaced as another exception inside compiled code), else "failed" with the reason."""
    if isinstance(exc, signals.Interrupted) or sig.received is not None:
        return "interrupted", f"interrupted by {sig.received or exc.signame} at t = {t:.6g} s"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", f"interrupted at t = {t:.6g} s"
    return "failed", f"{type(exc).__name__}: {exc} (at t = {t:.6g} s; traceback in run.log)"
