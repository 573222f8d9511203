"""A scene's ``[[structures]]`` entries -> structure_fem beams, loads and solvers.

Errors name the scene key (:class:`adapters.base.SceneError`), so ``mpsfem validate`` and a
participant refusing its config say the same thing. Used by the structure-only run and by the
``beam`` and ``skfem`` adapters.
"""
from __future__ import annotations

import math

import numpy as np

import structure_fem as sf
from structure_fem.loads import Load

from .base import SceneError

# structure_fem.Beam argument -> scene key of [[structures]]
_BEAM_KEYS = {"root": "root", "direction": "direction", "length": "length", "thickness": "thickness",
              "density": "density", "E": "youngs_modulus", "nu": "poisson_ratio", "n_elements": "elements",
              "rayleigh": "rayleigh", "rayleigh.alpha1": "rayleigh", "rayleigh.alpha2": "rayleigh",
              "geometry": "geometry", "plane_strain": "plane_strain", "rayleigh_stiffness": "damping_stiffness"}


class Released(Load):
    """A load that is removed for ``t >= release_time`` (finite ``t``; a static analysis,
    which evaluates loads at ``t = inf``, sees the full load)."""

    def __init__(self, load: Load, release_time: float):
        self.load = load
        self.release_time = float(release_time)

    def _on(self, t):
        return not (math.isfinite(t) and t >= self.release_time)

    def vector(self, t, beam, x, theta):
        if self._on(t):
            return self.load.vector(t, beam, x, theta)
        return np.zeros(beam.ndof)

    def stiffness(self, t, beam, x, theta):
        return self.load.stiffness(t, beam, x, theta) if self._on(t) else None


class Scaled(Load):
    """``factor`` times a load (the load factor of a static load step)."""

    def __init__(self, load: Load, factor: float):
        self.load = load
        self.factor = float(factor)

    def vector(self, t, beam, x, theta):
        return self.factor * np.asarray(self.load.vector(t, beam, x, theta), dtype=float)

    def stiffness(self, t, beam, x, theta):
        k = self.load.stiffness(t, beam, x, theta)
        return None if k is None else self.factor * k


def build_beam(st: dict, i: int) -> sf.Beam:
    """The :class:`structure_fem.Beam` of ``[[structures]]`` entry ``i`` (errors as SceneError)."""
    try:
        return sf.Beam(root=st["root"], direction=st["direction"], length=st["length"],
                       thickness=st["thickness"], density=st["density"], E=st["youngs_modulus"],
                       nu=st["poisson_ratio"], n_elements=st["elements"], rayleigh=tuple(st["rayleigh"]),
                       geometry=st["geometry"], plane_strain=st["plane_strain"],
                       rayleigh_stiffness=st["damping_stiffness"])
    except sf.StructureInputError as exc:
        key = _BEAM_KEYS.get(exc.key, exc.key)
        raise SceneError(f"structures.{i}.{key}", f"{exc.reason} (structure \"{st['name']}\")") from None


def build_load(st: dict, i: int):
    """Sum of the structure's loads (``None`` when it has none)."""
    total = None
    for j, ld in enumerate(st["loads"]):
        try:
            if ld["kind"] == "tip_force":
                obj = sf.TipForce(ld["force"], ramp_time=ld["ramp_time"])
            elif ld["kind"] == "pressure":
                obj = sf.UniformPressure(ld["value"], face=ld["face"], follower=ld["follower"],
                                         ramp_time=ld["ramp_time"])
            elif ld["kind"] == "gravity":
                obj = sf.Gravity(ld["acceleration"], ramp_time=ld["ramp_time"])
            else:  # the scene schema already refuses other kinds
                raise SceneError(f"structures.{i}.loads.{j}.kind", f"unknown load kind {ld['kind']!r}")
        except sf.StructureInputError as exc:
            raise SceneError(f"structures.{i}.loads.{j}", f"{exc.reason} (structure \"{st['name']}\")") from None
        if ld["release_time"] != "never":
            obj = Released(obj, ld["release_time"])
        total = obj if total is None else total + obj
    return total


def build_solver(st: dict, i: int, beam: sf.Beam, params: dict) -> sf.BeamSolver:
    try:
        return sf.BeamSolver(beam, scheme=params["integrator"], beta=params["beta"], gamma=params["gamma"],
                             rho_inf=params["rho_inf"], alpha=params["hht_alpha"],
                             tol=params["newton_tolerance"], max_iter=params["newton_max_iterations"])
    except sf.StructureInputError as exc:
        raise SceneError(f"structure.{exc.key}", exc.reason) from None


def build_structures(sc: dict):
    """[(spec, beam, load)] of a resolved scene (validates what the schema cannot)."""
    return [(st, build_beam(st, i), build_load(st, i)) for i, st in enumerate(sc.get("structures", []))]
