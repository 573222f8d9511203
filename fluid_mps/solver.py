"""The semi-implicit MPS time step (Koshizuka & Oka 1996; Zhang, Zou & Wan 2017).

One step of :meth:`MPSSolver.step` from t to t + dt:

1. explicit prediction with viscosity and gravity (eq. 2 without the
   pressure term): u* = u + dt (nu <lap u> + g), r* = r + dt u*;
2. neighbour search at r*; optional collision model (Lee et al. 2011);
3. number density <n*> (eq. 7) and free-surface detection (eqs. 9, 10);
4. pressure Poisson equation with the mixed source (eq. 8), solved for the
   fluid and wall particles; dummy particles take the pressure of their
   nearest wall particle plus the hydrostatic difference (rho g . dr);
5. correction u = u* - dt/rho <grad P> (eq. 3), r = r* + dt (u - u*).

The solver is a plain numerical object: arrays in, arrays out. It never
writes files or prints; it raises :class:`Divergence` when the state stops
being physical, before the state is overwritten with garbage. A PPE solve that
ends above ``ppe_tolerance`` (at ``ppe_maxiter``) is counted (``ppe_missed``);
above ``max(ppe_residual_limit, ppe_tolerance)`` it is a failure (``ppe_failed``):
:class:`Divergence` with ``on_ppe_nonconvergence = "stop"``, a warning record on
the ``mpsfem.fluid`` logger with "warn".
"""
from __future__ import annotations

from dataclasses import dataclass, field
import logging
import time

import numpy as np
import numba
from numba import njit

from . import operators as ops
from .integrate import correct, outside, predict, state_health
from .switches import StepSwitches
from .timestep import auto_dt, domain_height, reference_speed
from .kernel import lattice_reference, weight
from .neighbors import CellGrid, cell_order, neighbour_table
from .ppe import PPESolver, build_system

_log = logging.getLogger("mpsfem.fluid")  # records only; the application decides where they go
# the clock of StepStats.timings: wall time; a benchmark on a shared machine may set time.process_time
clock = time.perf_counter


def _use_threads(threads: int) -> None:
    """Run this thread's numba parallel kernels on ``threads`` threads (0: all numba has)."""
    most = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(most if threads <= 0 else min(threads, most))


def _check_dimension(pos, vel, params, domain):
    """Refuse inputs whose coordinates disagree with ``params.dim`` (2 or 3).

    The reference values n0, lambda and |F|0 are those of the square (2D) or cubic (3D) lattice
    of ``params.dim``, so 3D particles with the default ``dim = 2`` would run with the wrong ones.
    """
    dim = params.dim
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    for name, arr in (("pos", pos), ("vel", vel), ("domain lower", domain[0]), ("domain upper", domain[1]),
                      ("gravity", params.gravity)):
        shape = np.shape(arr)
        if (shape[-1] if shape else 0) != dim:
            raise ValueError(f"{name} has shape {shape}, not {dim} coordinates (dim = {dim})")


class Divergence(RuntimeError):
    """The fluid state became unphysical (NaN, runaway velocity, PPE failure)."""


@dataclass
class MPSParameters:
    """Physical and numerical parameters of the fluid (see docs/scenes.md)."""

    spacing: float
    dim: int = 2
    density: float = 1000.0
    viscosity: float = 1.0e-6
    gravity: tuple = (0.0, -9.81)  # one component per axis, the last axis vertical: (0, 0, -9.81) in 3D
    re_ratio: float = 2.1
    gamma: float = 0.01
    surface_threshold: float = 0.9
    surface_beta: float = 0.97
    surface_beta_low: float = 0.8
    gradient: str = "sum"  # "sum" (eq. 3) | "min" (Koshizuka 1998)
    negative_pressure: str = "clamp"  # "clamp" | "keep"
    compressibility: float = 1.0e-8  # alpha [1/Pa] of the quasi-compressible PPE (Ikeda et al. 2001)
    wall_neumann: bool = False  # dummy neighbours enter the PPE as P_i + rho g.dr
    collision: bool = True
    collision_distance: float = 0.85  # in units of the spacing
    restitution: float = 0.2
    ppe_method: str = "amg"
    ppe_tolerance: float = 1.0e-8
    # the tolerance of a step replayed with recorded switches (fluid_mps/switches.py): an implicit window's
    # re-iterations, whose coupling residual cannot fall below the PPE's error
    ppe_replay_tolerance: float = 1.0e-11
    ppe_maxiter: int = 2000
    ppe_residual_limit: float = 1.0e-5  # a solve that ends above max(this, ppe_tolerance) has failed
    on_ppe_nonconvergence: str = "stop"  # "stop": Divergence; "warn": accepted, counted, logged
    warm_start: bool = True
    amg_rebuild_interval: int = 20
    velocity_limit: float = 0.0  # m/s; 0 = automatic
    threads: int = 1  # threads of the particle kernels; 0 = numba's default (all cores)

    @property
    def re(self) -> float:
        return self.re_ratio * self.spacing


@dataclass
class StepStats:
    """What one step did and what it cost (seconds by phase)."""

    dt: float
    ppe_iterations: int
    ppe_residual: float
    collisions: int
    removed: int
    timings: dict = field(default_factory=dict)


PHASES = ("neighbours", "explicit", "ppe_assembly", "ppe_solve", "correction")


class MPSSolver:
    """State and time stepping of an MPS fluid with walls and dummy particles.

    Parameters
    ----------
    pos, vel : (N, D) arrays
    kind : (N,) int array, 0 fluid, 1 wall, 2 dummy, 3 structure surface
    params : MPSParameters
    domain : (lower, upper) box; fluid particles leaving it are removed
    parent : (N,) index of the wall particle each dummy takes its pressure from
    """

    def __init__(self, pos, vel, kind, params: MPSParameters, domain, parent=None):
        _check_dimension(pos, vel, params, domain)
        self.p = params
        self.dim = params.dim
        ref = lattice_reference(params.spacing, params.re, params.dim)
        self.n0, self.lam, self.f0 = ref.n0, ref.lam, ref.f0
        self.g = np.asarray(params.gravity, dtype=float)
        self.domain = (np.asarray(domain[0], float), np.asarray(domain[1], float))
        # the particle order's cells (edge re); the neighbour search's: in 3D cells of edge re/2, 5^3 of them
        # around a particle (15.6 re^3 of candidates against 27 re^3, 42 % fewer), and the rows of the walls
        # that no fluid is near (most of a tank's walls) left empty; in 2D the cells of edge re and every row
        self.grid = CellGrid(self.domain[0], self.domain[1], params.re)
        self._search_reach = 2 if self.dim == 3 else 1
        self._search_grid = (self.grid if self._search_reach == 1 else
                             CellGrid(self.domain[0], self.domain[1], params.re / self._search_reach,
                                      self._search_reach))
        self._dry_walls = self.dim == 3
        # in 3D the AMG cycle's fine pre-smoothing gives its residual too (one pass over the matrix fewer);
        # 2D keeps the separate residual pass and its rounding
        self.ppe = PPESolver(params.ppe_method, params.ppe_tolerance, params.ppe_maxiter,
                             params.warm_start, params.amg_rebuild_interval, fused_fine=self.dim == 3)
        # PPE solves that ended above ppe_tolerance (at ppe_maxiter), those above the limit too,
        # and the largest such residual
        self.ppe_missed = self.ppe_failed = 0
        self.ppe_worst = 0.0
        n = len(pos)
        self.pos = np.ascontiguousarray(pos, dtype=float)
        self.vel = np.ascontiguousarray(vel, dtype=float)
        self.kind = np.asarray(kind, dtype=np.int8).copy()
        self.ids = np.arange(n, dtype=np.int64)
        self.pressure = np.zeros(n)
        # the PPE solution before clamping and surface zeroing: the warm start of the next solve
        # (about 10 % fewer CG iterations than starting from the clamped pressure; docs/performance.md)
        self.pressure_raw = np.zeros(n)
        self.surface = np.zeros(n, dtype=bool)
        self.number_density = np.zeros(n)
        parent = np.full(n, -1, np.int64) if parent is None else np.asarray(parent, np.int64)
        self._parent_id = np.where(parent >= 0, self.ids[np.maximum(parent, 0)], -1)
        self.time = 0.0
        self.steps = 0
        self.removed_total = 0
        self._width = 32
        # sqrt(2 g H) over the domain height: the speed of the auto time step (fluid_mps/timestep.py)
        self.u_ref = reference_speed(self.g, domain_height(self.domain))
        self.u_max = 0.0  # the largest fluid speed after the last step (set by _check)
        self.velocity_limit = params.velocity_limit or 10.0 * self.u_ref + 10.0
        # moving structure-surface particles (kind 3), in the order of the input arrays
        self._struct_ids = np.flatnonzero(self.kind == ops.STRUCTURE).astype(np.int64)
        # outward face normals of the structure particles (constructor order; zero inside a plate),
        # set by set_structure_motion; with none, any fluid neighbour wets a structure particle
        self._struct_normal = np.zeros((0, self.dim))
        self.dry = np.zeros(n, dtype=bool)
        self._reorder()

    # ------------------------------------------------------------------ layout
    @property
    def n_fluid(self) -> int:
        return int(np.count_nonzero(self.kind == ops.FLUID))

    @property
    def m(self) -> int:
        """Number of non-dummy particles: they come first and form the PPE system."""
        return self._m

    # the per-particle arrays, permuted or thinned together
    _PER_PARTICLE = ("pos", "vel", "kind", "ids", "pressure", "pressure_raw", "surface", "number_density",
                     "_parent_id", "dry")

    def _take(self, index):
        """Keep the particles ``index`` (a permutation or a mask) in every per-particle array."""
        for name in self._PER_PARTICLE:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[index]))

    def _reorder(self):
        """Sort particles by (is dummy, cell) for cache-friendly gathers."""
        group = (self.kind == ops.DUMMY).astype(np.int64)
        perm = cell_order(self.pos, self.grid, group)
        self._take(perm)
        self._m = int(np.count_nonzero(self.kind != ops.DUMMY))
        # map parent ids to current indices
        inv = np.full(self.ids.max() + 1 if len(self.ids) else 1, -1, np.int64)
        inv[self.ids] = np.arange(len(self.ids))
        self.parent = np.where(self._parent_id >= 0, inv[np.maximum(self._parent_id, 0)], -1)
        self._struct_idx = inv[self._struct_ids]
        self.ppe.invalidate()
        self._nbr = None

    def _neighbours(self):
        """The neighbour table at the current positions; self._near marks the rows with a pair the
        collision model can act on (closer than collision_distance l0)."""
        self._near = np.zeros(len(self.pos), dtype=np.bool_)
        nbr, count, self._width = neighbour_table(self.pos, self._search_grid, self.p.re, self._width, rows=self._m,
                                                  kind=self.kind if self._dry_walls else None, near=self._near,
                                                  close=self.p.collision_distance * self.p.spacing)
        self._nbr, self._count = nbr, count
        return nbr, count

    # ----------------------------------------------------------------- physics
    def stable_dt(self, courant: float) -> float:
        """Largest dt allowed by the Courant number (with u >= sqrt(2 g H)) and viscous diffusion.

        dt <= courant l0 / max(|u|_max, u_ref) and dt <= 0.2 l0^2 / nu: :func:`fluid_mps.timestep.auto_dt`,
        the rule the scene parser fixes a coupled run's dt with, here at the current |u|_max.
        """
        _, umax = state_health(self.pos, self.vel, self.kind)
        return auto_dt(self.p.spacing, courant, umax, self.u_ref, self.p.viscosity)

    def _collide(self, pos, vel, nbr, count, dt, switches, replay) -> int:
        """The collision model's velocity corrections at r* (ops.collision); with ``switches`` the
        colliding pairs are recorded, or (``replay``) the recorded pairs imposed. Returns the hits."""
        p = self.p
        if replay:
            return ops.collision_of_pairs(pos, vel, nbr, count, self.kind, p.restitution, dt, self.ids,
                                          switches.pairs, switches.stride)
        if switches is not None:
            switches.stride = switches.stride_of(self.ids)
            switches.pairs = ops.close_pairs(pos, nbr, count, self.kind, p.collision_distance * p.spacing,
                                             self._near, self.ids, switches.stride)
        return ops.collision(pos, vel, nbr, count, self.kind, p.collision_distance * p.spacing, p.restitution, dt,
                             self._near)

    def step(self, dt: float, switches: StepSwitches | None = None) -> StepStats:
        """Advance by dt (one prediction / PPE / correction step).

        ``switches`` (fluid_mps/switches.py): an empty one records the step's free-surface
        flags, dry structure particles and colliding pairs; a recorded one imposes them, so
        that evaluating the same step again from the same state with other structure motion
        is a smooth function of that motion (the re-iterations of an implicit coupling window).
        """
        p = self.p
        replay = switches is not None and switches.recorded
        _use_threads(p.threads)
        tm = {}
        t0 = clock()
        if self._nbr is None:
            self._neighbours()
        # 1. explicit prediction: viscosity and gravity
        if p.viscosity > 0:
            lap = ops.velocity_laplacian(self.pos, self.vel, self._nbr, self._count, p.re, self.n0, self.lam, self.kind)
        else:
            lap = np.zeros((0, self.dim))  # inviscid: the viscous kernel is skipped
        pos, vel = predict(self.pos, self.vel, lap, self.kind, dt, p.viscosity, self.g)
        t1 = clock()
        tm["explicit"] = t1 - t0
        # 2. neighbours at r*
        self.pos = pos
        nbr, count = self._neighbours()
        t2 = clock()
        tm["neighbours"] = t2 - t1
        hits = self._collide(pos, vel, nbr, count, dt, switches, replay) if p.collision else 0
        # 3. number density and free surface
        nd, fmag, div = ops.density_asymmetry_divergence(pos, vel, nbr, count, p.re, self.n0)
        surface = ops.free_surface(self.kind, nd, fmag, self.n0, self.f0, p.surface_threshold,
                                   p.surface_beta, p.surface_beta_low)
        dry = ops.structure_dry(pos, nbr, count, self.kind, self._struct_idx, self._struct_normal)
        if switches is not None:
            surface = switches.surface(self.ids, surface)
            dry = switches.dry(self.ids, dry)
        t3 = clock()
        tm["explicit"] += t3 - t2
        # 4. PPE
        m = self.m
        indptr, indices, data, b, active = build_system(
            pos, self.kind, surface, nbr, count, p.re, m, div, nd, self.n0, self.lam,
            p.density, dt, p.gamma, p.compressibility,
            self.g if p.wall_neumann else None, dry)
        t4 = clock()
        tm["ppe_assembly"] = t4 - t3
        tol = self.ppe.tol
        if replay:
            self.ppe.tol = min(tol, p.ppe_replay_tolerance)
        try:
            x, iters, res = self.ppe.solve(indptr, indices, data, b, self.pressure_raw[:m])
        finally:
            self.ppe.tol = tol
        t5 = clock()
        tm["ppe_solve"] = t5 - t4
        if not np.isfinite(res):
            raise Divergence(f"pressure Poisson equation failed at t = {self.time + dt:.6g} s (residual {res})")
        if res > p.ppe_tolerance:  # stopped at ppe_maxiter
            self.ppe_missed += 1
            self.ppe_worst = max(self.ppe_worst, float(res))
            if res > max(p.ppe_residual_limit, p.ppe_tolerance):
                self.ppe_failed += 1
                what = (f"pressure Poisson equation did not converge at t = {self.time + dt:.6g} s (relative "
                        f"residual {res:.3g} after {iters} iterations > fluid.ppe_residual_limit "
                        f"{p.ppe_residual_limit:g})")
                if p.on_ppe_nonconvergence == "stop":
                    raise Divergence(f"{what}; raise fluid.ppe_maxiter, try another fluid.ppe_method or a smaller "
                                     f"dt, or set fluid.on_ppe_nonconvergence = \"warn\" to accept such steps")
                _log.warning("%s; accepted (fluid.on_ppe_nonconvergence = \"warn\"), %d such step(s) so far",
                             what, self.ppe_failed)
        raw = np.zeros(len(pos))
        raw[:m] = x
        pressure = raw.copy()
        pressure[:m][~active] = 0.0
        if p.negative_pressure == "clamp":  # not recorded: a frozen clamp set keeps tension (see switches.py)
            np.maximum(pressure, 0.0, out=pressure)
        if self._struct_idx.size:
            ops.extrapolate_dry(pos, pressure, nbr, count, self.kind, dry, p.re, self.g, p.density,
                                self._struct_idx)
        self._dummy_pressure(pressure, pos)
        # 5. correction
        grad = ops.pressure_gradient(pos, pressure, nbr, count, p.re, self.n0, self.kind, p.gradient == "min")
        correct(pos, vel, grad, self.kind, dt, p.density)
        if self._struct_idx.size:  # the structure's share of that correction, before any reordering
            self._reaction = ops.solid_reaction(pos, pressure, nbr, count, p.re, self.n0, self.kind,
                                                p.gradient == "min", p.spacing ** self.dim, self._struct_idx)
        self.vel = vel
        self.pos = pos
        self.pressure = pressure
        self.pressure_raw = raw
        self.surface = surface
        self.number_density = nd
        self.dry = dry
        self.time += dt
        self.steps += 1
        self._check(dt)
        removed = self._remove_escaped()
        # the cell reordering shares the AMG interval: renumbering drops the hierarchy (PPESolver.invalidate),
        # so one rebuild an interval serves both; PPESolver._reuse's age rule serves a PPESolver used alone
        if self.steps % p.amg_rebuild_interval == 0 and not removed:
            self._reorder()
        tm["correction"] = clock() - t5
        return StepStats(dt, iters, res, hits, removed, tm)

    def _dummy_pressure(self, pressure, pos):
        """P_dummy = P_parent + rho g . (r_dummy - r_parent) (hydrostatic extrapolation)."""
        d = np.flatnonzero(self.parent >= 0)
        if d.size:
            par = self.parent[d]
            ph = pressure[par] + self.p.density * ((pos[d] - pos[par]) @ self.g)
            if self.p.negative_pressure == "clamp":
                np.maximum(ph, 0.0, out=ph)
            ph[pressure[par] == 0.0] = 0.0
            pressure[d] = ph

    def _check(self, dt):
        finite, umax = state_health(self.pos, self.vel, self.kind)
        self.u_max = float(umax)
        if not finite:
            raise Divergence(f"non-finite particle state at t = {self.time:.6g} s")
        if umax > self.velocity_limit:
            raise Divergence(f"particle speed {umax:.3g} m/s exceeds the physical bound "
                             f"{self.velocity_limit:.3g} m/s at t = {self.time:.6g} s "
                             f"(dt = {dt:.3g} s may be too large)")

    def _remove_escaped(self) -> int:
        out, k = outside(self.pos, self.kind, self.domain[0], self.domain[1])
        if k:
            self._take(~out)
            self.removed_total += k
            self._reorder()
        return k

    # ------------------------------------------------------- moving structures
    @property
    def n_structure(self) -> int:
        return len(self._struct_ids)

    def set_structure_motion(self, pos, vel, normal=None) -> None:
        """Impose positions and velocities of the structure particles (kind 3).

        ``pos``, ``vel`` are (n_structure, D) in the order the structure particles
        had in the arrays given to the constructor. Called before each step
        with the boundary motion of eq. (16); in the step the structure
        particles stay where they are put (like walls they enter the PPE and
        their velocity enters the viscous term, the divergence and collisions).
        ``normal`` (n_structure, D), optional: the outward unit normal of each face
        particle, zero for interior ones. A structure particle is wetted, and solved in
        the PPE, only when fluid lies on the outer side of its face; the others act as
        dummies (counted in the number density, left out of the pressure equation).
        """
        idx = self._struct_idx
        self.pos[idx] = np.asarray(pos, float).reshape(len(idx), self.dim)
        self.vel[idx] = np.asarray(vel, float).reshape(len(idx), self.dim)
        if normal is not None:
            self._struct_normal = np.ascontiguousarray(np.asarray(normal, float).reshape(len(idx), self.dim))

    def structure_state(self):
        """(pos, vel, pressure) of the structure particles, in constructor order."""
        idx = self._struct_idx
        return self.pos[idx].copy(), self.vel[idx].copy(), self.pressure[idx].copy()

    def structure_wetted(self) -> np.ndarray:
        """Mask of the structure particles that fluid wetted in the last step (constructor order)."""
        return ~self.dry[self._struct_idx]

    def structure_reaction(self) -> np.ndarray:
        """Pressure force of the fluid on each structure particle in the last step, (n_structure, D).

        Minus the structure particles' share of the fluid's pressure-gradient force
        (eq. 3, :func:`fluid_mps.operators.solid_reaction`), in constructor order: what
        the fluid loses the structure gets, pair by pair.
        """
        r = getattr(self, "_reaction", None)
        if r is None:
            return np.zeros((len(self._struct_ids), self.dim))
        return r.copy()

    # ----------------------------------------------------------------- queries
    def probe(self, points) -> np.ndarray:
        """Pressure read at each point, as a sensor there would read it.

        A point within one spacing of a wall or structure particle (a sensor on
        a solid face) reads the kernel-weighted mean of the solid particles'
        pressures within re; any other point reads the kernel-weighted mean of
        the fluid particles within re (0 where there is no fluid).
        """
        return probe_pressure(np.asarray(points, float).reshape(-1, self.dim), self.pos, self.pressure,
                              self.kind, self.p.re, self.p.spacing)


@njit(cache=True, nogil=True)
def probe_pressure(points, pos, pressure, kind, re, spacing):
    """Sensor pressure at each point (see :meth:`MPSSolver.probe`): one pass over the particles.

    The kernel-weighted mean of the solid (wall, structure) particles within re if
    one of them lies within one spacing of the point, else of the fluid particles
    within re, else 0.
    """
    npt, dim = points.shape
    out = np.zeros(npt)
    for k in range(npt):
        ws = ps = wf = pf = 0.0
        touching = False
        for i in range(pos.shape[0]):
            r2 = 0.0
            for d in range(dim):
                dx = pos[i, d] - points[k, d]
                r2 += dx * dx
            if r2 >= re * re:
                continue
            r = np.sqrt(r2)
            w = weight(r, re)
            if kind[i] == ops.WALL or kind[i] == ops.STRUCTURE:
                ws += w
                ps += w * pressure[i]
                if r < spacing:
                    touching = True
            elif kind[i] == ops.FLUID:
                wf += w
                pf += w * pressure[i]
        if touching:
            out[k] = ps / ws if ws > 0.0 else 0.0
        else:
            out[k] = pf / wf if wf > 0.0 else 0.0
    return out
