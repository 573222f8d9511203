"""Structure-only runs: scene -> beams (structure_fem) -> static or dynamic analysis -> results.h5.

A scene with ``[[structures]]`` and no ``[fluid]`` runs here directly, in this process.

* ``[structure] static = true``: static equilibrium ``f_int(u) = lambda f_ext(u)`` by load
  stepping, ``lambda = k / load_steps`` (Newton-Raphson per step with the consistent tangent and
  the load stiffness of follower pressure; :func:`structure_fem.solve_static`). Each converged
  load step is one saved sample with ``time = lambda * t_end`` (and ``load_factor = lambda``);
  the first sample is the undeformed beam (``lambda = 0``).
* otherwise: ``M a + C v + f_int(u) = f_ext(u, t)`` integrated to ``scene.t_end`` with Newmark
  (beta = 1/4, gamma = 1/2 by default; Zhang, Zou & Wan 2017 eqs. 11-14; docs/method.md), generalized-alpha
  or HHT, Newton in every step of a co-rotational beam (:class:`structure_fem.BeamSolver`). ``initial =
  "static"`` starts at rest from the static equilibrium under the full loads (so a load with
  ``release_time = 0`` is a released preload: free vibration from a deflected shape).

Loads of a structure: ``tip_force`` (:class:`~structure_fem.TipForce`, fixed direction),
``pressure`` (:class:`~structure_fem.UniformPressure` on one face, follower by default) and
``gravity`` (:class:`~structure_fem.Gravity`, ``rho h g`` per unit length), each ramped
linearly over ``ramp_time`` and removed for ``t >= release_time``.

Several structures in one scene do not interact; each has its own solver, all advance with
the same ``dt``. A Newton failure ends the run with status ``diverged`` and a message naming
the structure, the step and the time; everything saved before it stays in results.h5.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
import time

import numpy as np

import structure_fem as sf
from structure_fem.loads import Load

from adapters.base import SceneError
from adapters.spec import Scene
from adapters.structure_setup import Scaled, build_beam, build_load, build_solver, build_structures  # noqa: F401
from coupler.io.output import ResultsWriter, WriteError
from coupler.io.progress import Progress
from coupler.runs.fluid import RunResult, setup_logging, stop_status
from coupler.runtime import signals

log = logging.getLogger("mpsfem")


class StaticDivergence(Exception):
    """A static load step did not converge even after bisection."""


def static_path(beam: sf.Beam, load: Load, n_steps: int, tol: float, max_iter: int,
                max_bisections: int = 6, on_step=None):
    """Load stepping ``lambda = k / n_steps`` (Crisfield 1991, vol. 1, ch. 3): each step is
    :func:`structure_fem.solve_static` of ``lambda f_ext`` started from the previous solution;
    a step that fails is retried as two halves, up to ``max_bisections`` times. ``on_step(lambda,
    u, iterations)`` is called after every converged step (so results are saved as they come).
    Returns the final ``u``; raises :class:`StaticDivergence` naming the load factor."""
    u = np.zeros(beam.ndof)
    lam_prev = 0.0
    targets = [k / n_steps for k in range(1, n_steps + 1)]
    while targets:
        lam = targets[0]
        try:
            res = sf.solve_static(beam, Scaled(load, lam), n_steps=1, tol=tol, max_iter=max_iter,
                                  u0=u, bisect=False)
        except sf.NewtonDivergence as exc:
            depth = round(math.log2(1.0 / n_steps / max(lam - lam_prev, 1e-300)))
            if depth >= max_bisections:
                raise StaticDivergence(
                    f"Newton-Raphson did not converge at load factor {lam:.6g} (from {lam_prev:.6g}, after "
                    f"{depth} bisections of the {n_steps} load steps) after {exc.iterations} iterations; "
                    f"last residual norm {exc.residual:.3e}") from None
            targets.insert(0, 0.5 * (lam_prev + lam))
            continue
        targets.pop(0)
        u, lam_prev = res.u, lam
        if on_step is not None:
            on_step(lam, u, res.iterations[-1] if res.iterations else 0)
    return u


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class _Recorder:
    """Samples of one structure: positions, tip displacement, R and a time-continuous theta."""

    def __init__(self, writer: ResultsWriter, name: str, beam: sf.Beam, static: bool):
        self.writer, self.name, self.beam = writer, name, beam
        self.theta = None
        attrs = {"kind": "beam", "length": beam.length, "thickness": beam.thickness,
                 "elements": beam.n_elements, "root": beam.root, "direction": beam.direction,
                 "EI": beam.EI, "mass_per_length": beam.mass_per_length, "static": static}
        writer.add_structure(name, beam.n_nodes, attrs, static=static, rotation=True)

    def sample(self, t: float, u: np.ndarray, load_factor=None):
        """Write the state of displacement ``u`` at time ``t``."""
        x = self.beam.positions(u)
        d = x[-1] - self.beam.root
        R = float(math.hypot(d[0], d[1]))
        raw = math.degrees(math.atan2(d[1], d[0]))
        # continuous in time: unwrap against the previous sample (R = 0 leaves it unchanged)
        self.theta = raw if self.theta is None else self.theta + _wrap_deg(raw - self.theta)
        self.writer.structure(self.name, t, x, u[-3:-1], R, self.theta, load_factor, self.beam.rotations(u))


def run_structure(scene: Scene, out, quiet: bool = False) -> RunResult:
    """Run a structure-only scene, writing ``out/results.h5`` (``/structure/<name>/...``)."""
    scene = Scene.coerce(scene)
    out = Path(out)
    setup_logging(out, quiet)
    t_wall = time.perf_counter()
    structs = build_structures(scene)
    if not structs:
        raise SceneError("structures", "a structure run needs at least one [[structures]]")
    p = scene.structure
    t_end = scene.scene.t_end
    static = p.static
    solvers = [build_solver(p, beam) for st, beam, _ in structs]
    try:
        writer = ResultsWriter(out, scene.to_toml(), scene.dim, (), write_xdmf=False, fluid=False,
                               extra_attrs={"run": "structure", "n_structures": len(structs),
                                            "structure_static": static})
    except WriteError as exc:
        return RunResult("failed", f"cannot write the results: {exc.strerror or exc}", 0, 0.0, 0.0, {})
    writer.structure_xdmf = scene.output.xdmf
    writer.structure_xdmf_interval = 0.0 if static else scene.scene.output_interval
    recs = [_Recorder(writer, st.name, beam, static) for st, beam, _ in structs]
    for st, beam, _ in structs:
        log.info("structure %s: %s beam, L %g m, h %g m, %d elements, EI %.6g N m, m %.6g kg/m",
                 st.name, beam.geometry, beam.length, beam.thickness, beam.n_elements, beam.EI,
                 beam.mass_per_length)
    progress = Progress(t_end, scene.scene.name, quiet)
    with signals.handled(raise_now=False) as sig:
        status, message, steps, t_now = _integrate(scene, structs, solvers, recs, writer, progress, sig)
    wall = time.perf_counter() - t_wall
    problem = writer.close(status, wall_time=wall, steps=steps, message=message, seconds_structure=wall,
                           t_final=float(t_now))
    if problem and status != "failed":
        status, message = "failed", f"{message}; {problem}" if message else problem
    log.info("status %s after %d steps, t = %.6g s, wall %.2f s", status, steps, t_now, wall)
    return RunResult(status, message, steps, t_now, wall, {"structure": wall})


def _integrate(scene, structs, solvers, recs, writer, progress, sig):
    """The load stepping or time integration of :func:`run_structure`: (status, message, steps, t)."""
    p = scene.structure
    t_end = scene.scene.t_end
    static = p.static
    status, message = "failed", ""
    steps, t_now, current = 0, 0.0, ""
    last_flush = time.perf_counter()
    try:
        if static:
            n = p.load_steps
            for (st, beam, load), rec in zip(structs, recs):
                current = st.name
                rec.sample(0.0, np.zeros(beam.ndof), 0.0)
                if load is None:
                    log.warning("structure %s has no loads: the static solution is the undeformed beam", st.name)
                    rec.sample(t_end, np.zeros(beam.ndof), 1.0)
                    continue
                count = [0]

                def on_step(lam, u, it, rec=rec, name=st.name, count=count):
                    rec.sample(lam * t_end, u, lam)
                    writer.flush()
                    count[0] += 1
                    log.info("structure %s: load factor %.4g converged in %d Newton iterations", name, lam, it)
                    progress.update(lam * t_end, count[0], f"load factor {lam:.3g}")
                    sig.check()

                static_path(beam, load, n, p.newton_tolerance, p.newton_max_iterations, on_step=on_step)
                steps = max(steps, count[0])
            t_now = t_end
        else:
            dt, every = p.dt, p.output_every
            for (st, beam, load), solver, rec in zip(structs, solvers, recs):
                current = st.name
                if p.initial == "static" and load is not None:
                    u0 = static_path(beam, load, p.load_steps, p.newton_tolerance, p.newton_max_iterations)
                    solver.set_initial(u=u0, load=load)
                    log.info("structure %s: starts from the static equilibrium, tip displacement %s m",
                             st.name, np.array2string(u0[-3:-1], precision=6))
                else:
                    solver.set_initial(load=load)
                rec.sample(0.0, solver.u)
            eps = 1e-9 * max(t_end, dt)
            while t_now < t_end - eps:
                h = min(dt, t_end - t_now)
                iters = []
                for (st, beam, load), solver in zip(structs, solvers):
                    current = st.name
                    info = solver.advance(h, load)
                    iters.append(info.iterations)
                t_now = solvers[0].time
                steps += 1
                last = t_now >= t_end - eps
                if steps % every == 0 or last:
                    for solver, rec in zip(solvers, recs):
                        rec.sample(solver.time, solver.u)
                if time.perf_counter() - last_flush > 2.0:
                    writer.flush()
                    last_flush = time.perf_counter()
                progress.update(t_now, steps, f"Newton {max(iters)} it")
                sig.check()
        sig.check()
        status = "completed"
    except (sf.NewtonDivergence, StaticDivergence) as exc:
        status, message = "diverged", f"structure \"{current}\": {exc}"
        log.error("diverged: %s", message)
    except WriteError as exc:
        status, message = "failed", f"cannot write the results at t = {t_now:.6g} s: {exc.strerror or exc}"
        log.error(message)
    except (Exception, KeyboardInterrupt) as exc:
        status, message = stop_status(exc, sig, t_now)
        (log.warning if status == "interrupted" else log.exception)("%s: %s", status, message)
    finally:
        progress.done()
    return status, message, steps, t_now


def structure_summary(scene: Scene) -> str:
    """One line per structure for ``mpsfem validate`` (builds the beams: model errors surface here)."""
    lines = []
    for st, beam, load in build_structures(scene):
        f1 = sf.cantilever_frequencies(beam, 1)[0]
        lines.append(f"  structure {st.name}: {beam.geometry} beam, L {beam.length:g} m, h {beam.thickness:g} m, "
                     f"{beam.n_elements} elements, EI {beam.EI:.4g} N m, f1 {f1:.4g} Hz"
                     f" (Euler-Bernoulli), {len(st.loads)} load(s)")
    return "\n".join(lines)
