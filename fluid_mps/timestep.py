"""The fluid time step of ``fluid.dt = "auto"``: one rule for fluid-only and coupled runs.

The Courant condition of an explicit particle method (docs/method.md, "The time step"):

    dt = C l0 / u_ref,    u_ref = max(|u|_max, sqrt(2 |g| H)),

capped by the viscous diffusion limit dt <= 0.2 l0^2 / nu. ``H`` is the height of the
particle domain (the vertical extent of ``fluid.domain``, the box the solver keeps its
particles in): no particle can fall further than that, so sqrt(2 g H) bounds the free-fall
speed of the flow before it is known. The water column would give a larger dt (1.4 to 1.7
times on the built-in scenes) that a splash running up a wall and falling back exceeds.

A fluid-only run recomputes dt before every step from the current |u|_max
(:meth:`fluid_mps.solver.MPSSolver.stable_dt`); a coupled run fixes it once at t = 0
(|u|_max = 0, the scene parser) because its window dt_s = k dt_f is fixed, and stops when
the flow's Courant number |u|_max dt / l0 passes :data:`COURANT_LIMIT`.
"""
from __future__ import annotations

import math

#: The largest Courant number a step may reach: the bound of ``fluid.courant`` in the scene
#: schema and of a fixed ``fluid.dt`` checked against sqrt(2 g H) when a scene is read.
COURANT_LIMIT = 0.5


def reference_speed(gravity, height: float) -> float:
    """sqrt(2 |g| H), the free-fall speed over the domain height H; 1 m/s without gravity."""
    g = math.sqrt(sum(float(c) * float(c) for c in gravity))
    return math.sqrt(2.0 * g * float(height)) if g > 0 else 1.0


def domain_height(domain) -> float:
    """H of the time step: the vertical extent (last axis) of the particle domain ``(lower, upper)``."""
    lower, upper = domain
    return float(upper[-1]) - float(lower[-1])


def auto_dt(spacing: float, courant: float, u_max: float, u_ref: float, viscosity: float = 0.0) -> float:
    """The Courant step C l0 / max(u_max, u_ref), capped by 0.2 l0^2 / nu when nu > 0.

    ``u_ref`` is :func:`reference_speed` of the domain height; ``u_max`` the largest fluid
    particle speed now (0 at the start of a run at rest).
    """
    dt = courant * spacing / max(u_max, u_ref)
    if viscosity > 0:
        dt = min(dt, 0.2 * spacing ** 2 / viscosity)
    return dt


def courant_number(u_max: float, dt: float, spacing: float) -> float:
    """|u|_max dt / l0: the fraction of a particle spacing the fastest particle moves in a step."""
    return float(u_max) * float(dt) / float(spacing)
