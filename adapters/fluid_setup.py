"""A scene's fluid sections -> the MPS solver's inputs (particles and parameters).

``build_particles`` lays out the tank, walls and fluid regions of a scene
(:mod:`fluid_mps.geometry`); ``fluid_parameters`` turns its :class:`~adapters.spec.FluidSpec`
into :class:`fluid_mps.MPSParameters`. Used by the fluid-only run and by the ``mps`` adapter
alike, so the two build the same particles from the same scene.
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np

from fluid_mps import MPSParameters
from fluid_mps import geometry

from .spec import Scene

# the [fluid] keys that are MPS parameters: every field of MPSParameters but the dimension
PARAM_KEYS = tuple(f.name for f in fields(MPSParameters) if f.name != "dim")


def fluid_parameters(scene: Scene) -> MPSParameters:
    """The MPS parameters of the scene's ``[fluid]`` (every value from the scene, none defaulted here)."""
    scene = Scene.coerce(scene)
    fl = scene.fluid
    return MPSParameters(dim=scene.dim, **{k: getattr(fl, k) for k in PARAM_KEYS})


def build_particles(scene: Scene):
    """Initial (pos, vel, kind, parent) of a scene."""
    scene = Scene.coerce(scene)
    fl, tank = scene.fluid, scene.tank
    l0 = fl.spacing
    layers = geometry.solid_layers(fl.re_ratio)
    tlo, thi = geometry.lattice_interior(tank.interior, l0, tank.open_top)  # the walls on one lattice
    boxes = geometry.tank_boxes((tlo, thi), tank.open_top, layers * l0)
    boxes += [(np.asarray(w.box[0], float), np.asarray(w.box[1], float)) for w in scene.walls]
    space_hi = thi.copy()
    if tank.open_top:
        space_hi[-1] = np.inf
    spos, skind = geometry.build_solids(boxes, l0, layers, tlo, space_hi)
    regions = [(np.asarray(r.box[0], float), np.asarray(r.box[1], float)) for r in fl.regions]
    fpos = geometry.build_fluid(regions, l0, boxes)
    pos, vel, kind = geometry.assemble(fpos, spos, skind)
    parent = geometry.dummy_parents(pos, kind)
    return pos, vel, kind, parent
