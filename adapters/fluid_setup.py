"""A scene's fluid sections -> the MPS solver's inputs (particles and parameters).

``build_particles`` lays out the tank, walls and fluid regions of a resolved scene
(:mod:`fluid_mps.geometry`); ``fluid_parameters`` turns ``[fluid]`` into
:class:`fluid_mps.MPSParameters`. Used by the fluid-only run and by the ``mps`` adapter alike,
so the two build the same particles from the same scene.
"""
from __future__ import annotations

import numpy as np

from fluid_mps import MPSParameters
from fluid_mps import geometry

PARAM_KEYS = ("spacing", "density", "viscosity", "gravity", "re_ratio", "gamma", "surface_threshold",
              "surface_beta", "surface_beta_low", "gradient", "negative_pressure", "compressibility",
              "wall_neumann", "collision", "collision_distance", "restitution", "ppe_method",
              "ppe_tolerance", "ppe_maxiter", "ppe_residual_limit", "on_ppe_nonconvergence", "warm_start", "amg_rebuild_interval", "velocity_limit", "threads")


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
