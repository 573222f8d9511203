"""The ``skfem`` structure adapter: the plane-strain continuum plate of structure_fem (scikit-fem).

The continuum exchanges the same centre-line interface as a beam, so the fluid
side and the coupler do not know which model runs: at each vertex station
``s_i = i L / nx`` the left and right face vertices ``x_l``, ``x_r`` give

    x_i = (x_l + x_r)/2,  n_i = (x_l - x_r)/|x_l - x_r|,  theta_i = angle(n_i) - angle(n_i^0),
    omega_i = (v_l - v_r) . (e_z x (x_l - x_r)) / |x_l - x_r|^2   (likewise alpha_i),

and a nodal load (F, M) at station i goes to the two face vertices as
``F/2 + c t`` and ``F/2 - c t`` with ``c = -M / h``: the same force and moment,
so the transfer stays conservative. The plate uses ``nx = elements`` quadrilaterals
along and ``ny = 2`` across, biquadratic, linear elasticity (small strains).

The accelerations handed to the fluid (``a``, ``alpha``, used by eq. 16 to move the
particles through the next window) are the mean over the last Newmark step,
(a_n + a_n+1)/2 = (v_n+1 - v_n)/dt. The trapezoidal rule leaves the continuum's
thickness modes undamped, and their step-to-step alternation in a_n+1, imposed on
the particles, drove the serial-explicit Walhorn run unstable at t = 0.13 s; the
mean cancels that alternation and keeps the velocity change of the step exactly.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .base import Adapter, AdapterError
from .beam import interface_entry
from .structure_setup import structure_config


class _Plate:
    def __init__(self, st, ss):
        """``st``: the :class:`~adapters.spec.StructureSpec`, ``ss``: the ``[structure]`` settings."""
        from structure_fem.continuum_skfem import ContinuumPlate

        self.plate = ContinuumPlate(root=tuple(st.root), direction=tuple(st.direction), length=st.length,
                                    thickness=st.thickness, density=st.density, E=st.youngs_modulus,
                                    nu=st.poisson_ratio, nx=st.elements, ny=2, order=2,
                                    rayleigh=tuple(st.rayleigh), formulation="linear", beta=ss.beta, gamma=ss.gamma)
        p = self.plate
        self.left = p.face_vertices["left"]
        self.right = p.face_vertices["right"]
        d0 = p.mesh.p[:, self.left].T - p.mesh.p[:, self.right].T
        self.ang0 = np.arctan2(d0[:, 1], d0[:, 0])
        self.h = p.thickness
        self.ndof = p.ndof
        # acceleration at the start of the last step: the interface acceleration handed to eq. 16
        # is the step's mean (a_n + a_n+1)/2 = (v_n+1 - v_n)/dt (see kinematics)
        self.a_prev = p.a.copy()

    def _pair(self, vec):
        p = self.plate
        return (np.stack([vec[p._vdofs[0, self.left]], vec[p._vdofs[1, self.left]]], 1),
                np.stack([vec[p._vdofs[0, self.right]], vec[p._vdofs[1, self.right]]], 1))

    def kinematics(self):
        p = self.plate
        ul, ur = self._pair(p.u)
        xl = p.mesh.p[:, self.left].T + ul
        xr = p.mesh.p[:, self.right].T + ur
        d = xl - xr
        d2 = (d ** 2).sum(1)
        perp = np.stack([-d[:, 1], d[:, 0]], 1)
        vl, vr = self._pair(p.v)
        al, ar = self._pair(0.5 * (p.a + self.a_prev))
        theta = np.arctan2(d[:, 1], d[:, 0]) - self.ang0
        theta = (theta + math.pi) % (2 * math.pi) - math.pi
        return {"x": 0.5 * (xl + xr), "theta": theta, "v": 0.5 * (vl + vr),
                "omega": ((vl - vr) * perp).sum(1) / d2, "a": 0.5 * (al + ar),
                "alpha": ((al - ar) * perp).sum(1) / d2}

    def load_vector(self, F):
        p = self.plate
        F = np.asarray(F, float).reshape(-1, 3)
        k = self.kinematics()
        # n = (cos ang, sin ang) points to the left face; the tangent t is n turned -90 degrees
        ang = self.ang0 + k["theta"]
        t = np.stack([np.sin(ang), -np.cos(ang)], 1)
        c = -F[:, 2] / self.h
        fl = 0.5 * F[:, :2] + c[:, None] * t
        fr = 0.5 * F[:, :2] - c[:, None] * t
        f = np.zeros(self.ndof)
        np.add.at(f, p._vdofs[0, self.left], fl[:, 0])
        np.add.at(f, p._vdofs[1, self.left], fl[:, 1])
        np.add.at(f, p._vdofs[0, self.right], fr[:, 0])
        np.add.at(f, p._vdofs[1, self.right], fr[:, 1])
        return f

    def output(self):
        p = self.plate
        k = self.kinematics()
        R, th = p.root_to_tip()
        return {"time": p.t, "nodes": k["x"], "tip": p.tip_displacement(), "R": R, "theta": th,
                "energy": p.kinetic_energy()}


class SkfemAdapter(Adapter):
    role = "structure"
    name = "skfem"

    def initialize(self, config):
        from structure_fem import StructureInputError

        self.settings, self.dt, entries = structure_config(config)
        try:
            self.plates = {st.name: _Plate(st, self.settings) for st in entries}
        except (StructureInputError, ImportError) as exc:
            raise AdapterError(f"structure (skfem): {exc}", "bad_config") from None
        return {"structures": [interface_entry(st, self.plates[st.name].kinematics()["x"]) for st in entries],
                "kinematics": self.kinematics(), "output": self.samples()}

    def kinematics(self):
        return {n: p.kinematics() for n, p in self.plates.items()}

    def samples(self):
        """Per structure: what results.h5 records of it (time, nodes, tip, R, theta, energy)."""
        return {n: p.output() for n, p in self.plates.items()}

    def advance(self, window, t, dt, data_in):
        t0 = time.perf_counter()
        n_sub = max(1, int(round(dt / self.dt)))
        iters = 0
        for name, pl in self.plates.items():
            F = data_in.get("loads", {}).get(name)
            f = np.zeros(pl.ndof) if F is None else pl.load_vector(F)
            for _ in range(n_sub):
                pl.a_prev = pl.plate.a.copy()
                iters += int(pl.plate.advance(dt / n_sub, f))
        self.last_output = {"output": self.samples(),
                            "stats": {"steps": n_sub, "iterations": iters, "wall": time.perf_counter() - t0}}
        return {"kinematics": self.kinematics()}

    def _state(self):
        return {n: dict(p.plate.state(), a_prev=p.a_prev.copy()) for n, p in self.plates.items()}

    def _set_state(self, state):
        for n, p in self.plates.items():
            st = dict(state[n])
            p.a_prev = np.asarray(st.pop("a_prev", p.plate.a), float).copy()
            p.plate.set_state(st)
