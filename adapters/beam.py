"""The ``beam`` structure adapter: structure_fem beams (corotational or linear) with Newmark.

Each ``[[structures]]`` entry of the scene is one clamped-free :class:`structure_fem.Beam`
stepped by its own :class:`structure_fem.BeamSolver` (Zhang, Zou & Wan 2017 eqs. 11-14; docs/method.md). The
interface loads are the nodal forces and moments the fluid side maps from its
particle pressures (adapters/mapping.py), applied as :class:`structure_fem.NodalForces`
held over the step (the window mean of eq. 15).
"""
from __future__ import annotations

import time

import numpy as np

from .base import Adapter, AdapterError, ErrorCode, SceneError
from .structure_setup import build_beam, build_load, build_solver, structure_config, window_load


def interface_entry(st, nodes_ref) -> dict:
    """The interface description of one structure (:class:`~adapters.spec.StructureSpec`) for the fluid."""
    return {"name": st.name, "root": list(map(float, st.root)), "direction": list(map(float, st.direction)),
            "length": float(st.length), "thickness": float(st.thickness), "n_elements": int(st.elements),
            "density": float(st.density), "nodes": np.asarray(nodes_ref, float)}


class BeamAdapter(Adapter):
    role = "structure"
    name = "beam"

    def initialize(self, config: dict) -> dict:
        import structure_fem as sf

        self.settings, self.dt, entries = structure_config(config)
        self.entries = entries

        self.solvers = {}
        self.scene_loads = {}
        try:
            for i, st in enumerate(entries):
                self.solvers[st.name] = build_solver(self.settings, build_beam(st, i))
                self.scene_loads[st.name] = build_load(st, i)
        except (sf.StructureInputError, SceneError) as exc:
            raise AdapterError(f"structure: {exc}", "bad_config") from None
        self.steps = 0
        return {"structures": [interface_entry(st, self.solvers[st.name].node_positions()) for st in entries],
                "kinematics": self.kinematics(), "output": self.samples()}

    def kinematics(self) -> dict:
        out = {}
        for name, s in self.solvers.items():
            acc = s.a.reshape(-1, 3)
            out[name] = {"x": s.node_positions(), "theta": s.node_rotations(), "v": s.node_velocities(),
                         "omega": s.node_angular_velocities(), "a": acc[:, :2].copy(), "alpha": acc[:, 2].copy()}
        return out

    def samples(self) -> dict:
        """Per structure: what results.h5 records of it (time, nodes, tip, R, theta, energy)."""
        out = {}
        for name, s in self.solvers.items():
            R, th = s.root_to_tip()
            out[name] = {"time": s.time, "nodes": s.node_positions(), "tip": s.tip_displacement(),
                         "R": R, "theta": th, "energy": s.total_energy()}
        return out

    def advance(self, window, t, dt, data_in):
        import structure_fem as sf

        t0 = time.perf_counter()
        loads = data_in.get("loads", {})
        n_sub = max(1, int(round(dt / self.dt)))
        h = dt / n_sub
        iters = 0
        for name, s in self.solvers.items():
            F = window_load(loads, name, s.beam.ndof, window, "n_nodes x 3: F_x, F_y, M")
            load = sf.NodalForces(F)
            if self.scene_loads.get(name) is not None:
                load = load + self.scene_loads[name]
            for _ in range(n_sub):
                try:
                    info = s.advance(h, load)
                except sf.NewtonDivergence as exc:
                    raise AdapterError(f"structure {name!r}: {exc}", ErrorCode.DIVERGED) from None
                iters += info.iterations
        self.steps += n_sub
        self.last_output = {"output": self.samples(),
                            "stats": {"steps": n_sub, "iterations": iters, "wall": time.perf_counter() - t0}}
        return {"kinematics": self.kinematics()}

    def state_classes(self) -> tuple:
        from structure_fem.newmark import BeamState

        return (BeamState,)

    def _state(self):
        return {n: s.state() for n, s in self.solvers.items()}

    def _set_state(self, state):
        for n, s in self.solvers.items():
            s.set_state(state[n])


def warm_up() -> None:
    """Compile (or load) the beam kernels on a tiny beam before a peer says hello."""
    import structure_fem as sf

    for geometry in ("corotational", "linear"):
        s = sf.BeamSolver(sf.Beam(length=1.0, thickness=0.05, n_elements=2, geometry=geometry))
        s.advance(1e-3, sf.NodalForces(np.ones(9)))
