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

from fluid_mps import Divergence, MPSParameters, MPSSolver, PHASES
from fluid_mps import geometry

from .output import ResultsWriter
from .progress import Progress
from .scene import to_toml

log = logging.getLogger("mpsfem")

PARAM_KEYS = ("spacing", "density", "viscosity", "gravity", "re_ratio", "gamma", "surface_threshold",
              "surface_beta", "surface_beta_low", "gradient", "negative_pressure", "compressibility",
              "wall_neumann", "collision", "collision_distance", "restitution", "ppe_method",
              "ppe_tolerance", "ppe_maxiter", "warm_start", "amg_rebuild_interval", "velocity_limit")


def fluid_parameters(sc: dict) -> MPSParameters:
    fl = sc["fluid"]
    kw = {k: fl[k] for k in PARAM_KEYS}
    kw["gravity"] = tuple(fl["gravity"])
    return MPSParameters(dim=sc["scene"]["dim"], **kw)


def build_particles(sc: dict):
    """Initial (pos, vel, kind, parent) of a resolved scene."""
    fl = sc["fluid"]
    l0 = fl["spacing"]
    layers = geometry.solid_layers(fl["re_ratio"])
    tlo, thi = (np.asarray(c, float) for c in sc["tank"]["interior"])
    boxes = geometry.tank_boxes((tlo, thi), sc["tank"]["open_top"], layers * l0)
    boxes += [(np.asarray(w["box"][0], float), np.asarray(w["box"][1], float)) for w in sc["walls"]]
    space_hi = thi.copy()
    if sc["tank"]["open_top"]:
        space_hi[-1] = np.inf
    spos, skind = geometry.build_solids(boxes, l0, layers, tlo, space_hi)
    regions = [(np.asarray(r["box"][0], float), np.asarray(r["box"][1], float)) for r in fl["regions"]]
    fpos = geometry.build_fluid(regions, l0, boxes)
    pos, vel, kind = geometry.assemble(fpos, spos, skind)
    parent = geometry.dummy_parents(pos, kind)
    return pos, vel, kind, parent


def build_solver(sc: dict) -> MPSSolver:
    pos, vel, kind, parent = build_particles(sc)
    dom = sc["fluid"]["domain"]
    return MPSSolver(pos, vel, kind, fluid_parameters(sc), (dom[0], dom[1]), parent)


@dataclass
class RunResult:
    status: str
    message: str
    steps: int
    time: float
    wall_time: float
    phase_seconds: dict


def setup_logging(out: Path, quiet: bool):
    out.mkdir(parents=True, exist_ok=True)
    logger = logging.getLogger("mpsfem")
    logger.setLevel(logging.INFO)
    for h in list(logger.handlers):
        logger.removeHandler(h)
        h.close()
    fh = logging.FileHandler(out / "run.log", mode="w")
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    logger.addHandler(fh)
    logger.propagate = False
    return logger


def run_fluid(sc: dict, out, quiet: bool = False) -> RunResult:
    """Run a fluid-only scene to scene.t_end, writing ``out/results.h5`` and ``out/results.xdmf``."""
    out = Path(out)
    setup_logging(out, quiet)
    t_wall = time.perf_counter()
    solver = build_solver(sc)
    fl = sc["fluid"]
    t_end = sc["scene"]["t_end"]
    interval = sc["scene"]["output_interval"]
    probes = sc["probes"]
    probe_pos = np.array([p["position"] for p in probes], float).reshape(-1, sc["scene"]["dim"])
    writer = ResultsWriter(out, to_toml(sc), sc["scene"]["dim"], [p["name"] for p in probes],
                           write_xdmf=sc["output"]["xdmf"] and sc["output"]["frames"],
                           extra_attrs={"n_particles": len(solver.pos), "n_fluid": solver.n_fluid})
    log.info("scene %s: %d particles (%d fluid), spacing %g m, re/l0 %g, n0 %.4f, lambda/l0^2 %.4f, |F|0 %.4f",
             sc["scene"]["name"], len(solver.pos), solver.n_fluid, fl["spacing"], fl["re_ratio"],
             solver.n0, solver.lam / fl["spacing"] ** 2, solver.f0)
    progress = Progress(t_end, sc["scene"]["name"], quiet)
    phase = {k: 0.0 for k in PHASES}
    next_frame = 0.0
    frames_on = sc["output"]["frames"]
    status, message = "completed", ""
    eps = 1e-9 * t_end

    def save_frame():
        writer.frame(solver.time, solver.pos, solver.vel, solver.pressure, solver.kind)

    try:
        if frames_on:
            save_frame()
        next_frame = interval
        while solver.time < t_end - eps:
            dt = solver.stable_dt(fl["courant"]) if fl["dt"] == "auto" else fl["dt"]
            dt = min(dt, t_end - solver.time)
            st = solver.step(dt)
            for k, v in st.timings.items():
                phase[k] += v
            if st.removed:
                log.info("t = %.5f s: removed %d particles that left the domain (total %d)",
                         solver.time, st.removed, solver.removed_total)
            if len(probes):
                writer.probe(solver.time, solver.probe(probe_pos))
            if frames_on and solver.time >= next_frame - eps:
                save_frame()
                next_frame += interval * math.floor((solver.time - next_frame) / interval + 1 + 1e-9)
                log.info("t = %.5f s: frame written, step %d, dt %.3g s, PPE %d it (res %.2g), removed %d",
                         solver.time, solver.steps, dt, st.ppe_iterations, st.ppe_residual, solver.removed_total)
            progress.update(solver.time, solver.steps, f"PPE {st.ppe_iterations:3d} it  removed {solver.removed_total}")
    except Divergence as exc:
        status, message = "diverged", str(exc)
        log.error("diverged: %s", message)
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted at t = {solver.time:.6g} s"
        log.warning(message)
    finally:
        progress.done()
        wall = time.perf_counter() - t_wall
        writer.close(status, wall_time=wall, steps=solver.steps, removed_particles=solver.removed_total,
                     message=message, **{f"seconds_{k}": v for k, v in phase.items()})
        log.info("status %s after %d steps, t = %.6g s, wall %.2f s, removed %d particles; %s",
                 status, solver.steps, solver.time, wall, solver.removed_total,
                 ", ".join(f"{k} {v:.2f} s" for k, v in phase.items()))
    return RunResult(status, message, solver.steps, solver.time, wall, phase)
