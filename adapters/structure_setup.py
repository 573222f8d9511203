"""A scene's ``[[structures]]`` entries -> structure_fem beams, loads and solvers.

Each builder takes the typed sections (:class:`~adapters.spec.StructureSpec`,
:class:`~adapters.spec.StructureSettings`) and passes every value on: none is defaulted here.
Errors name the scene key (:class:`adapters.base.SceneError`), so ``mpsfem validate`` and a
participant refusing its config say the same thing. Used by the structure-only run and by the
``beam`` and ``skfem`` adapters.
"""
from __future__ import annotations

import math

import numpy as np

import structure_fem as sf
from structure_fem.loads import Load

from .base import AdapterError, ErrorCode, SceneError
from .spec import Scene, StructureSettings, StructureSpec, scene_of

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


def _entry(st, i: int) -> StructureSpec:
    """The typed ``[[structures]]`` entry ``i`` (a resolved table is turned into one here)."""
    return st if isinstance(st, StructureSpec) else StructureSpec.from_dict(st, f"structures.{i}")


def build_beam(st: StructureSpec, i: int) -> sf.Beam:
    """The :class:`structure_fem.Beam` of ``[[structures]]`` entry ``i`` (errors as SceneError)."""
    st = _entry(st, i)
    try:
        return sf.Beam(root=st.root, direction=st.direction, length=st.length, thickness=st.thickness,
                       density=st.density, E=st.youngs_modulus, nu=st.poisson_ratio, n_elements=st.elements,
                       rayleigh=tuple(st.rayleigh), geometry=st.geometry, plane_strain=st.plane_strain,
                       rayleigh_stiffness=st.damping_stiffness)
    except sf.StructureInputError as exc:
        key = _BEAM_KEYS.get(exc.key, exc.key)
        raise SceneError(f"structures.{i}.{key}", f"{exc.reason} (structure \"{st.name}\")") from None


def build_load(st: StructureSpec, i: int):
    """Sum of the structure's loads (``None`` when it has none)."""
    st = _entry(st, i)
    total = None
    for j, ld in enumerate(st.loads):
        try:
            if ld.kind == "tip_force":
                obj = sf.TipForce(ld.force, ramp_time=ld.ramp_time)
            elif ld.kind == "pressure":
                obj = sf.UniformPressure(ld.value, face=ld.face, follower=ld.follower, ramp_time=ld.ramp_time)
            elif ld.kind == "gravity":
                obj = sf.Gravity(ld.acceleration, ramp_time=ld.ramp_time)
            else:  # the scene schema already refuses other kinds
                raise SceneError(f"structures.{i}.loads.{j}.kind", f"unknown load kind {ld.kind!r}")
        except sf.StructureInputError as exc:
            raise SceneError(f"structures.{i}.loads.{j}", f"{exc.reason} (structure \"{st.name}\")") from None
        if ld.release_time != "never":
            obj = Released(obj, ld.release_time)
        total = obj if total is None else total + obj
    return total


def build_solver(settings: StructureSettings, beam: sf.Beam) -> sf.BeamSolver:
    """The time integrator of ``[structure]`` for one beam (errors name ``structure.<key>``)."""
    try:
        return sf.BeamSolver(beam, scheme=settings.integrator, beta=settings.beta, gamma=settings.gamma,
                             rho_inf=settings.rho_inf, alpha=settings.hht_alpha, tol=settings.newton_tolerance,
                             max_iter=settings.newton_max_iterations, bisections=settings.newton_bisections)
    except sf.StructureInputError as exc:
        raise SceneError(f"structure.{exc.key}", exc.reason) from None


def build_structures(scene: Scene):
    """[(spec, beam, load)] of a scene's structures (validates what the schema cannot)."""
    scene = Scene.coerce(scene)
    return [(st, build_beam(st, i), build_load(st, i)) for i, st in enumerate(scene.structures or ())]


def structure_config(config: dict) -> tuple[StructureSettings, float, tuple]:
    """(``[structure]``, the structure dt, the ``[[structures]]``) of a structure participant's config.

    The dt the coupler sends (k fluid steps) wins over ``structure.dt``; a scene without
    structures is a configuration error."""
    try:
        scene = scene_of(config)
    except SceneError as exc:
        raise AdapterError(f"structure: {exc}", ErrorCode.BAD_CONFIG) from None
    if not scene.structures:
        raise AdapterError("the scene has no [[structures]]", ErrorCode.BAD_CONFIG)
    if scene.structure is None:
        raise AdapterError("structure: the scene has no [structure] table", ErrorCode.BAD_CONFIG)
    return scene.structure, float(config.get("dt") or scene.structure.dt), scene.structures


def window_load(loads: dict, name: str, ndof: int, window: int, layout: str = "") -> np.ndarray:
    """The nodal load vector (ndof,) that a window sent for structure ``name`` (eq. 15's window
    mean; zeros when none came). A load of another size or with a non-finite value is refused
    (``bad_load``); ``layout`` says what the values are, for the message."""
    F = loads.get(name)
    F = np.zeros(ndof) if F is None else np.asarray(F, float).reshape(-1)
    if F.shape != (ndof,):
        raise AdapterError(f"structure {name!r}: window {window} sent {F.size} interface load values, "
                           f"the structure has {ndof}{f' ({layout})' if layout else ''}", ErrorCode.BAD_LOAD)
    if not np.all(np.isfinite(F)):
        raise AdapterError(f"structure {name!r}: non-finite interface load in window {window}", ErrorCode.BAD_LOAD)
    return F
