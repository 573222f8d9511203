"""The discrete decisions of an MPS step recorded and replayed (fluid_mps/switches.py).

A recorded step evaluated again from the same state repeats itself bit for bit; evaluated from a
perturbed state it keeps the recorded free-surface flags and colliding pairs, so that its result is a
smooth function of the perturbation (what lets an implicit coupling window converge:
tests/coupling/test_implicit_real_scenes.py).
"""
import copy
import dataclasses

import numpy as np
import pytest

from fluid_mps import FLUID, StepSwitches
from fluid_mps import operators as ops
from mpsfem.scene import load_scene
from coupler.runs.fluid import build_solver


@pytest.fixture(scope="module")
def splashing():
    """The coarse dam break after its surge has hit the far wall: collisions and a broken surface."""
    s = build_solver(load_scene("dam_break", ["fluid.spacing=0.02", "fluid.dt=0.002"]))
    hits = 0
    for _ in range(300):
        hits += s.step(0.002).collisions
    assert hits > 0 and s.surface.any()
    return s


def _by_id(s, flags):
    out = np.zeros(s.ids.max() + 1, bool)
    out[s.ids] = flags
    return out


def test_a_replayed_step_repeats_the_recorded_one_bit_for_bit(splashing):
    """(With the replay's PPE tolerance that of the recorded step; by default a replay solves to 1e-11.)"""
    a, b = copy.deepcopy(splashing), copy.deepcopy(splashing)
    b.p = dataclasses.replace(b.p, ppe_replay_tolerance=b.p.ppe_tolerance)
    sw = StepSwitches()
    st_a = a.step(0.002, sw)
    assert sw.recorded and sw.pairs.size > 0
    st_b = b.step(0.002, sw)
    assert st_a.collisions == st_b.collisions > 0
    for name in ("pos", "vel", "pressure", "surface"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # and recording changes nothing: the same step without switches gives the same bits
    c = copy.deepcopy(splashing)
    c.step(0.002)
    np.testing.assert_array_equal(c.pos, a.pos)
    # by default the replay's PPE goes on to 1e-11: the same step within the PPE's error
    d = copy.deepcopy(splashing)
    d.step(0.002, sw)
    assert np.abs(d.pos - a.pos).max() < 1e-6 * splashing.p.spacing
    assert 0 < np.abs(d.pressure - a.pressure).max() < 1e-5 * np.abs(a.pressure).max()


def test_replayed_decisions_are_imposed_on_a_perturbed_state(splashing):
    sw = StepSwitches()
    copy.deepcopy(splashing).step(0.002, sw)
    rng = np.random.default_rng(1)
    s0 = copy.deepcopy(splashing)
    fluid = s0.kind == FLUID
    s0.pos[fluid] += rng.normal(scale=0.03 * s0.p.spacing, size=(int(fluid.sum()), s0.dim))
    free, held = copy.deepcopy(s0), copy.deepcopy(s0)
    free.step(0.002)
    held.step(0.002, sw)
    recorded = sw.surface_by_id
    # decided again, some flags flip; replayed, every flag is the recorded one
    assert (_by_id(free, free.surface) != recorded).sum() > 0
    np.testing.assert_array_equal(_by_id(held, held.surface), recorded)


def test_the_recorded_pairs_give_the_collision_models_correction():
    """collision_of_pairs on close_pairs' list is the distance-based collision model, on a random
    cloud with pairs approaching and receding, fluid-fluid and fluid-wall."""
    rng = np.random.default_rng(4)
    l0 = 0.01
    pos = rng.uniform(0.0, 0.1, size=(400, 2))
    vel = rng.normal(size=(400, 2))
    kind = np.where(rng.uniform(size=400) < 0.2, ops.WALL, ops.FLUID).astype(np.int8)
    ids = rng.permutation(400).astype(np.int64)
    from fluid_mps.neighbors import CellGrid, neighbour_table

    nbr, count, _ = neighbour_table(pos, CellGrid(pos.min(0) - l0, pos.max(0) + l0, 2.1 * l0), 2.1 * l0, 32)
    none = np.zeros(0, bool)
    stride = StepSwitches.stride_of(ids)
    keys = ops.close_pairs(pos, nbr, count, kind, 0.85 * l0, none, ids, stride)
    assert keys.size > 10 and np.all(np.diff(keys) > 0)
    p1, v1 = pos.copy(), vel.copy()
    p2, v2 = pos.copy(), vel.copy()
    h1 = ops.collision(p1, v1, nbr, count, kind, 0.85 * l0, 0.2, 1e-4, none)
    h2 = ops.collision_of_pairs(p2, v2, nbr, count, kind, 0.2, 1e-4, ids, keys, stride)
    assert h1 == h2 > 0
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(p1, p2)
