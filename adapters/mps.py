"""The ``mps`` fluid adapter: fluid_mps with moving structure-surface particles.

In a window of k fluid steps from t_n (Zhang, Zou & Wan 2017 eqs. 15-16; docs/method.md, "Coupling"):

* explicit schemes: the beams' nodes move with eq. (16) from the last structure
  kinematics, y'_{n+i} = y'_{n+i-1} + y''_n dt_f, y_{n+i} = y_{n+i-1} + y'_{n+i} dt_f;
* implicit scheme: they follow the quadratic through the start position and
  velocity and the end position of the current iterate (mapping.interpolate);

every step the structure particles are placed on the moved beams through the
mapping's shape functions (adapters/mapping.py), the MPS step runs, and the
particle pressures are integrated into nodal loads; the window's load is the mean
over the k steps (eq. 15).
"""
from __future__ import annotations

import copy
import math
import time

import numpy as np
from scipy.spatial import cKDTree

from fluid_mps.timestep import COURANT_LIMIT, courant_number

from .base import Adapter, AdapterError, ErrorCode, SceneError
from .fluid_setup import build_particles, fluid_parameters
from .spec import scene_of
from .mapping import BeamInterface, MappingError, extrapolate, interpolate


class MPSAdapter(Adapter):
    role = "fluid"
    name = "mps"

    def initialize(self, config: dict) -> dict:
        from fluid_mps import MPSSolver, STRUCTURE, FLUID
        from fluid_mps import geometry

        try:
            scene = scene_of(config)
        except SceneError as exc:
            raise AdapterError(f"fluid: {exc}", ErrorCode.BAD_CONFIG) from None
        if scene.fluid is None or scene.tank is None or scene.output is None:
            raise AdapterError("fluid: the scene has no [fluid], [tank] or [output]", ErrorCode.BAD_CONFIG)
        fl = scene.fluid
        self.scene = scene
        # with ppe_method = "pyamg" the spectral-radius estimate starts from np.random: seed it, and
        # keep its state in saved states, so that runs, implicit iterations and restarts repeat bit for bit
        np.random.seed(int(config.get("seed", 0)))
        self.dt = float(config["dt"])
        self.interface_load = fl.interface_load
        # fluid.freeze_in_iterations: the steps of a window's first advance after save_state record their
        # discrete decisions, the advances after restore_state replay them (fluid_mps/switches.py)
        self.freeze = bool(fl.freeze_in_iterations)
        self._switch_log = {}
        self._switch_mode = None
        l0 = fl.spacing
        pos, vel, kind, _ = build_particles(scene)
        self.interfaces = []
        self.offsets = []
        extra = []
        n_struct = 0
        try:
            for st in config.get("structures", []):
                if st.get("kind") == "plate":  # a 3D plate (adapters/plate.py), imported only then
                    from .plate import plate_interface

                    bi = plate_interface(st, l0)
                else:
                    bi = BeamInterface(st["root"], st["direction"], st["length"], st["thickness"],
                                       st["n_elements"], l0, st["name"])
                self.interfaces.append(bi)
                self.offsets.append((n_struct, n_struct + bi.n_particles))
                n_struct += bi.n_particles
                extra.append(bi.reference_positions())
        except MappingError as exc:
            raise AdapterError(str(exc), "bad_config") from None
        removed = 0
        if extra:
            sp = np.concatenate(extra)
            d, _ = cKDTree(sp).query(pos)
            keep = ~((kind == FLUID) & (d < 0.75 * l0))
            removed = int((~keep).sum())
            pos, vel, kind = pos[keep], vel[keep], kind[keep]
            pos = np.concatenate([pos, sp])
            vel = np.concatenate([vel, np.zeros_like(sp)])
            kind = np.concatenate([kind, np.full(len(sp), STRUCTURE, np.int8)])
        parent = geometry.dummy_parents(pos, kind)
        dom = fl.domain
        self.solver = MPSSolver(pos, vel, kind, fluid_parameters(scene), (dom[0], dom[1]), parent)
        self.kin = {bi.name: {k: np.asarray(v, float) for k, v in config["kinematics"][bi.name].items()}
                    for bi in self.interfaces} if self.interfaces else {}
        self._place(self.kin)
        self.probes = scene.probes or ()
        self.probe_pos = np.array([p.position for p in self.probes], float).reshape(-1, scene.dim)
        self.interval = scene.scene.output_interval
        self.frames_on = scene.output.frames
        self.next_frame = self.interval
        frames = [self._frame()] if self.frames_on else []
        return {"n_particles": len(self.solver.pos), "n_fluid": self.solver.n_fluid,
                "n_structure_particles": n_struct, "removed_for_structures": removed,
                "frames": frames, "n0": self.solver.n0, "spacing": float(l0)}

    # ----------------------------------------------------------------- helpers
    def _place(self, states):
        if not self.interfaces:
            return
        n = self.solver.n_structure
        P = np.zeros((n, self.solver.dim))
        V = np.zeros_like(P)
        N = np.zeros_like(P)
        for bi, (a, b) in zip(self.interfaces, self.offsets):
            s = states[bi.name]
            P[a:b] = bi.positions(s["x"], s["theta"])
            V[a:b] = bi.velocities(s["theta"], s["v"], s["omega"])
            N[a:b] = bi.normals(s["theta"])
        self.solver.set_structure_motion(P, V, N)

    def _loads(self, states):
        """Nodal loads of this step, and the resultant force (2,) of each side for the balance.

        ``interface_load = "reaction"`` (default): each structure particle receives minus its
        share of the fluid's eq. 3 pressure force (MPSSolver.structure_reaction), so the
        structure gets exactly what the fluid loses. ``"pressure"``: the wetted face
        particles' pressures times their face length (BeamInterface.particle_forces).
        Returns ({name: (nn, 3) or a plate's (nn, 5)}, {name: (force_on_structure, face_pressure_force)}).
        """
        _, _, p = self.solver.structure_state()
        p = p * self.solver.structure_wetted()  # a dry face carries no load
        react = self.solver.structure_reaction()
        loads, forces = {}, {}
        for bi, (a, b) in zip(self.interfaces, self.offsets):
            x, th = states[bi.name]["x"], states[bi.name]["theta"]
            f_face = bi.particle_forces(th, p[a:b])
            f = react[a:b] if self.interface_load == "reaction" else f_face
            loads[bi.name] = bi.nodal_loads(x, th, f)
            forces[bi.name] = (react[a:b].sum(axis=0), f_face.sum(axis=0))
        return loads, forces

    def _frame(self):
        s = self.solver
        return {"time": s.time, "position": s.pos.copy(), "velocity": s.vel.copy(),
                "pressure": s.pressure.copy(), "kind": s.kind.astype(np.uint8)}

    # ----------------------------------------------------------------- advance
    def advance(self, window, t, dt, data_in):
        from fluid_mps import Divergence

        t0 = time.perf_counter()
        start = {n: {k: np.asarray(v, float) for k, v in kin.items()}
                 for n, kin in data_in.get("kinematics", self.kin).items()}
        end = data_in.get("end")
        n_steps = max(1, int(round(dt / self.dt)))
        h = dt / n_steps
        total = {bi.name: np.zeros((bi.n_nodes, getattr(bi, "load_columns", 3))) for bi in self.interfaces}
        balance = {bi.name: np.zeros(2 * self.solver.dim) for bi in self.interfaces}
        states = start
        probe_t, probe_v, frames = [], [], []
        ppe_iters = 0
        u_max = 0.0  # the largest fluid speed after any step of the window (the Courant check of the run)
        eps = 1e-9 * max(dt, 1e-30)
        try:
            log = self._switches(n_steps)
            for i in range(1, n_steps + 1):
                if end is not None:
                    states = {n: interpolate(start[n], end[n], i * h, dt) for n in start}
                else:
                    states = {n: extrapolate(states[n], h) for n in states}
                self._place(states)
                st = self.solver.step(h, log[i - 1] if log else None)
                ppe_iters += st.ppe_iterations
                u_max = max(u_max, self.solver.u_max)
                loads, forces = self._loads(states)
                for name, F in loads.items():
                    total[name] += F
                    balance[name] += np.concatenate(forces[name])
                if len(self.probes):
                    probe_t.append(self.solver.time)
                    probe_v.append(self.solver.probe(self.probe_pos))
                if self.frames_on and self.solver.time >= self.next_frame - eps:
                    frames.append(self._frame())
                    self.next_frame += self.interval * math.floor(
                        (self.solver.time - self.next_frame) / self.interval + 1 + 1e-9)
        except Divergence as exc:
            raise AdapterError(f"fluid diverged: {exc}", ErrorCode.DIVERGED) from None
        self.kin = states
        loads = {n: F / n_steps for n, F in total.items()}
        d = self.solver.dim
        # window means: the force the fluid's pressure exerts on each structure (minus what the
        # fluid's particles lose, eq. 3) and the integral of the wetted face pressures
        interface = {n: {"force_fluid": B[:d] / n_steps, "force_face": B[d:] / n_steps}
                     for n, B in balance.items()}
        predicted = {n: {"x": np.asarray(s["x"]), "theta": np.asarray(s["theta"])} for n, s in states.items()}
        # output(): what this window produced for the results (never sent to the structure)
        self.last_output = {
            "predicted": predicted, "frames": frames, "interface": interface,
            "probes": {"time": np.asarray(probe_t, float),
                       "values": np.asarray(probe_v, float).reshape(len(probe_t), len(self.probes))},
            "stats": {"steps": n_steps, "ppe_iterations": ppe_iters, "wall": time.perf_counter() - t0,
                      "checkpoint_exact": self.checkpoint_exact(),
                      "removed": self.solver.removed_total, "time": self.solver.time,
                      # PPE solves of the run so far that missed ppe_tolerance / failed (fluid_mps.solver)
                      "ppe_missed": self.solver.ppe_missed, "ppe_failed": self.solver.ppe_failed,
                      "ppe_worst": float(self.solver.ppe_worst),
                      # the flow's Courant number u_max h / l0 at the fluid step h, and the limit past
                      # which the coupled run stops (fluid_mps/timestep.py; coupler/runs/coupled.py)
                      "u_max": u_max, "courant": courant_number(u_max, h, self.solver.p.spacing),
                      "courant_limit": COURANT_LIMIT}}
        return {"loads": loads}

    def _switches(self, n_steps):
        """The StepSwitches of this advance's steps: new ones to fill (the first advance after
        save_state), the recorded ones (an advance after restore_state), or None."""
        from fluid_mps import StepSwitches

        mode, self._switch_mode = self._switch_mode, None
        if not self.freeze or mode is None:
            return None
        kind, tag = mode
        log = self._switch_log.setdefault(tag, [])
        if kind == "record" or len(log) != n_steps:
            log[:] = [StepSwitches() for _ in range(n_steps)]
        return log

    def save_state(self, tag: str = "window") -> None:
        """The base class's copy; the next advance records its steps' decisions under ``tag``."""
        super().save_state(tag)
        self._switch_mode = ("record", tag)

    def restore_state(self, tag: str = "window") -> None:
        """The base class's restore; the next advance replays the decisions recorded under ``tag``."""
        super().restore_state(tag)
        self._switch_mode = ("replay", tag)

    def import_state(self, data: bytes) -> None:
        super().import_state(data)
        self._switch_log, self._switch_mode = {}, None

    def _state(self):
        return {"solver": self.solver, "kin": self.kin, "next_frame": self.next_frame,
                "rng": np.random.get_state()}

    def state_classes(self) -> tuple:
        """The fluid_mps classes a solver state is made of (adapters/statecodec.py)."""
        from fluid_mps.amg import Hierarchy
        from fluid_mps.neighbors import CellGrid
        from fluid_mps.ppe import PPESolver
        from fluid_mps.solver import MPSParameters, MPSSolver

        return (MPSSolver, MPSParameters, CellGrid, PPESolver, Hierarchy)

    def export_state(self) -> bytes:
        """The state as data-only msgpack (adapters/statecodec.py), never a pickle. The built-in
        AMG hierarchy (numpy arrays) is kept; a pyamg one (``ppe_method = "pyamg"``) is not plain
        data and is rebuilt."""
        from .statecodec import dumps

        solver = self.solver
        if self.solver.ppe.method == "pyamg":
            solver = copy.copy(self.solver)
            solver.ppe = copy.copy(self.solver.ppe)
            solver.ppe._ml = None
            solver.ppe._M = None
        state = dict(self._state(), solver=solver)
        return dumps(state, self.state_classes())

    def checkpoint_exact(self) -> bool:
        """A restart repeats the run exactly: the state is complete, or the dropped pyamg
        hierarchy is rebuilt at the next step anyway (just after a reordering)."""
        return self.solver.ppe.method != "pyamg" or self.solver.ppe._ml is None

    def _check_state(self, state) -> None:
        """The imported solver must be one of this scene: its parameters, domain, grids and
        particle arrays (adapters/mps.py :func:`solver_state_problem`)."""
        from .statecodec import StateError

        problem = solver_state_problem(self.solver, state["solver"])
        if problem:
            raise StateError(f"fluid state: {problem}")

    def _set_state(self, state):
        self.solver = state["solver"]
        self.kin = state["kin"]
        self.next_frame = state["next_frame"]
        if "rng" in state:
            np.random.set_state(state["rng"])


def _same(a, b) -> bool:
    """Equal values: numbers, strings, arrays, tuples and lists of them."""
    if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
        try:
            return np.shape(a) == np.shape(b) and bool(np.array_equal(np.asarray(a), np.asarray(b)))
        except (TypeError, ValueError):
            return False
    numbers = (int, float, np.number)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        return float(a) == float(b)
    return type(a) is type(b) and a == b


def _params_problem(fresh, loaded) -> str | None:
    from dataclasses import fields

    for f in fields(fresh.p):
        a, b = getattr(fresh.p, f.name), getattr(loaded.p, f.name, None)
        if not _same(a, b):
            key = "scene.dim" if f.name == "dim" else f"fluid.{f.name}"
            return f"{key} is {b!r:.40} in the checkpoint's state, {a!r:.40} in the scene"
    return None


def _arrays_problem(fresh, loaded) -> str | None:
    """The per-particle arrays: one length n (at most the scene's count: particles are only removed),
    the scene's trailing shape, indices inside [0, n)."""
    n, dim = len(loaded.pos), fresh.dim
    if np.shape(loaded.pos) != (n, dim) or n > len(fresh.pos):
        return (f"positions of shape {np.shape(loaded.pos)}, the scene has {len(fresh.pos)} particles in "
                f"{dim}D (a checkpoint of another scene?)")
    for name in fresh._PER_PARTICLE + ("parent",):
        a, ref = getattr(loaded, name), getattr(fresh, name)
        if np.shape(a) != (n,) + np.shape(ref)[1:]:
            return f"{name} of shape {np.shape(a)} beside {n} positions"
    n_struct = len(fresh._struct_ids)
    if np.shape(loaded._struct_ids) != (n_struct,) or np.shape(loaded._struct_idx) != (n_struct,):
        return f"{len(loaded._struct_ids)} structure particles, the scene has {n_struct}"
    if int(np.count_nonzero(loaded.kind == 3)) != n_struct or not np.isin(loaded.kind, (0, 1, 2, 3)).all():
        return "particle kinds that are not the scene's"
    if n and (loaded.parent.min() < -1 or loaded.parent.max() >= n or loaded._struct_idx.min(initial=0) < 0
              or loaded._struct_idx.max(initial=0) >= n or not 0 <= loaded._m <= n):
        return "particle indices out of range"
    if getattr(loaded, "_nbr", None) is not None and not _neighbours_fit(loaded._nbr, loaded._count, n):
        return "a neighbour table that does not fit the particles"
    return None


def _neighbours_fit(nbr, count, n: int) -> bool:
    """The cached neighbour table: row i holds count[i] particle indices in [0, n) (the rest is unused)."""
    if np.ndim(nbr) != 2 or np.ndim(count) != 1 or len(nbr) > n or len(count) < len(nbr):
        return False
    used = count[:len(nbr)]
    if len(used) and (used.min() < 0 or used.max() > nbr.shape[1]):
        return False
    held = nbr[np.arange(nbr.shape[1]) < used[:, None]]
    return not held.size or (held.min() >= 0 and held.max() < n)


def solver_state_problem(fresh, loaded) -> str | None:
    """Why the MPS solver ``loaded`` (from a checkpoint) cannot continue the run that ``fresh``
    (built from the scene) starts, or None: other parameters, domain or grid, per-particle arrays
    of different lengths, more particles than the scene has, indices out of range. The structure
    check of adapters/statecodec.py sees types and dimensions only; these would otherwise reach
    the compiled kernels (an edited scene "completed" with the old particles, a crafted one failed
    in its first step)."""
    problem = _params_problem(fresh, loaded)
    if problem:
        return problem
    for name in ("domain", "n0", "lam", "f0"):
        if not _same(getattr(fresh, name), getattr(loaded, name)):
            return f"{name} differs from the scene's"
    for name in ("grid", "_search_grid"):
        a, b = vars(getattr(fresh, name)), vars(getattr(loaded, name))
        if set(a) != set(b) or not all(_same(a[k], b[k]) for k in a):
            return f"the cell grid ({name}) differs from the scene's"
    return _arrays_problem(fresh, loaded)


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of an MPS step on a tiny case.

    A peer process calls this before it says hello: compiling holds the GIL, and a peer
    that compiles for longer than the heartbeat timeout after its hello would be declared lost.
    """
    from fluid_mps import MPSParameters, MPSSolver, STRUCTURE
    from fluid_mps import geometry

    l0 = 0.1
    lo, hi = np.zeros(2), np.array([1.0, 1.0])
    boxes = geometry.tank_boxes((lo, hi), True, 3 * l0)
    spos, skind = geometry.build_solids(boxes, l0, 3, lo, np.array([1.0, np.inf]))
    fpos = geometry.build_fluid([(lo, np.array([0.4, 0.6]))], l0, boxes)
    pos, vel, kind = geometry.assemble(fpos, spos, skind)
    plate = np.array([[0.75, 0.05 + l0 * i] for i in range(3)] + [[0.85, 0.05 + l0 * i] for i in range(3)])
    pos = np.concatenate([pos, plate])
    vel = np.concatenate([vel, np.zeros_like(plate)])
    kind = np.concatenate([kind, np.full(len(plate), STRUCTURE, np.int8)])
    s = MPSSolver(pos, vel, kind, MPSParameters(spacing=l0), (lo - 0.3, np.array([1.3, 1.5])),
                  geometry.dummy_parents(pos, kind))
    s.set_structure_motion(plate, np.zeros_like(plate))
    s.step(1e-3)
    s.probe(np.array([[0.5, 0.0]]))
