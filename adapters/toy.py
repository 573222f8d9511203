"""The ``added_mass`` fluid: a linear stand-in for a fluid, to test coupling schemes.

It pushes every beam node with a given pressure across the beam and resists with
the inertia of an added mass (per unit length) ``m_a`` moving with the node:

    F_i = w_i (p n0 - m_a a_i),   M_i = 0,

``w_i`` the node's tributary length, ``a_i`` the node acceleration during the
window (explicit schemes: the last structure acceleration, as eq. 16 extrapolates;
implicit: the constant acceleration of the quadratic motion of the iterate). This
is the mechanism of the added-mass instability of partitioned schemes (Causin,
Gerbeau & Nobile 2005): explicit coupling amplifies it when m_a exceeds about the
structure's mass per length, implicit coupling does not.
"""
from __future__ import annotations

import time

import numpy as np

from .base import Adapter


class AddedMassFluid(Adapter):
    role = "fluid"
    name = "added_mass"

    def initialize(self, config):
        opts = config.get("options", {})
        self.m_a = float(opts.get("added_mass", 0.0))
        self.p = float(opts.get("pressure", 0.0))
        self.geo = {}
        for st in config.get("structures", []):
            nodes = np.asarray(st["nodes"], float)
            seg = np.hypot(*np.diff(nodes, axis=0).T)
            w = np.zeros(len(nodes))
            w[:-1] += 0.5 * seg
            w[1:] += 0.5 * seg
            d = np.asarray(st["direction"], float)
            d = d / np.hypot(*d)
            self.geo[st["name"]] = (w, np.array([-d[1], d[0]]))
        self.kin = config.get("kinematics", {})
        self.steps = 0
        return {"n_particles": 0, "frames": []}

    def advance(self, window, t, dt, data_in):
        t0 = time.perf_counter()
        start = data_in.get("kinematics", self.kin)
        end = data_in.get("end")
        loads = {}
        for name, (w, n0) in self.geo.items():
            s = start[name]
            if end is None:
                a = np.asarray(s["a"], float)
            else:
                a = 2.0 * (np.asarray(end[name]["x"]) - np.asarray(s["x"]) - np.asarray(s["v"]) * dt) / dt ** 2
            F = np.zeros((len(w), 3))
            F[:, :2] = w[:, None] * (self.p * n0[None, :] - self.m_a * a)
            loads[name] = F
        self.steps += 1
        self.last_output = {"frames": [], "stats": {"steps": 1, "wall": time.perf_counter() - t0}}
        return {"loads": loads}

    def _state(self):
        return {"steps": self.steps}

    def _set_state(self, state):
        self.steps = state["steps"]
