"""The cell-list neighbour search (fluid_mps.neighbors): cells of edge re/reach with reach 1 and 2 in 2D and
3D give the brute-force neighbour sets (the table growing when too narrow), the table that
leaves the dry walls' rows empty (kind given) keeps every other row as it was and empties exactly the walls
with no fluid within re, and the one-pass density, asymmetry and divergence kernel against the separate ones."""
import numpy as np
import pytest

from fluid_mps import FLUID, WALL
from fluid_mps.neighbors import CellGrid, neighbour_table

L0 = 0.01
RE = 2.1 * L0


def _brute(pos):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    return [set(np.flatnonzero((d[i] < RE) & (np.arange(len(pos)) != i))) for i in range(len(pos))]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("reach", [1, 2, 3])
def test_neighbour_sets_match_brute_force_for_any_cell_size(dim, reach):
    rng = np.random.default_rng(11 + dim)
    pos = rng.uniform(0.0, 0.08, size=(600, dim))
    pos[:5] = pos[5]  # coincident particles are neighbours at r = 0
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, RE / reach, reach)
    nbr, count, width = neighbour_table(pos, grid, RE, 4)  # too narrow: the table grows
    assert width > 4
    for i, brute in enumerate(_brute(pos)):
        assert count[i] == len(brute)
        assert set(nbr[i, :count[i]]) == brute


def test_dry_wall_rows_are_empty_and_the_others_unchanged():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 0.1, size=(900, 3))
    kind = np.full(len(pos), WALL, np.int8)
    kind[pos[:, 0] < 0.04] = FLUID  # fluid on one side: walls far from it are dry
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, RE / 2, 2)
    nbr, count, _ = neighbour_table(pos, grid, RE, 64)
    nbr2, count2, _ = neighbour_table(pos, grid, RE, 64, kind=kind)
    wet = np.zeros(len(pos), bool)
    for i, brute in enumerate(_brute(pos)):
        wet[i] = kind[i] != WALL or any(kind[j] == FLUID for j in brute)
    assert 100 < np.count_nonzero(~wet) < len(pos) - 100
    np.testing.assert_array_equal(count2[~wet], 0)
    np.testing.assert_array_equal(count2[wet], count[wet])
    for i in np.flatnonzero(wet):
        np.testing.assert_array_equal(nbr2[i, :count2[i]], nbr[i, :count[i]])


@pytest.mark.parametrize("dim", [2, 3])
def test_fused_density_asymmetry_divergence_matches_the_separate_kernels(dim):
    """One pass for <n>, |F| and <div u>: bit for bit the separate kernels' values, but the 3D |F|, whose
    unit vectors take one division for three (equal to round-off)."""
    from fluid_mps import operators as ops
    from fluid_mps.kernel import lattice_reference

    rng = np.random.default_rng(8)
    pos = rng.uniform(0.0, 0.06, size=(500, dim))
    vel = rng.standard_normal((500, dim))
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, RE)
    nbr, count, _ = neighbour_table(pos, grid, RE)
    n0 = lattice_reference(L0, RE, dim).n0
    nd, fmag, div = ops.density_asymmetry_divergence(pos, vel, nbr, count, RE, n0)
    nd1, fmag1 = ops.density_and_asymmetry(pos, nbr, count, RE, n0)
    np.testing.assert_array_equal(nd, nd1)
    np.testing.assert_array_equal(div, ops.divergence(pos, vel, nbr, count, RE, n0))
    if dim == 2:
        np.testing.assert_array_equal(fmag, fmag1)
    else:
        np.testing.assert_allclose(fmag, fmag1, rtol=1e-13, atol=1e-13 * fmag1.max())


def test_near_rows_are_exactly_those_with_a_pair_closer_than_the_collision_distance():
    rng = np.random.default_rng(6)
    pos = rng.uniform(0.0, 0.1, size=(800, 3))
    pos[1] = pos[0]  # r = 0 is no collision pair
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, RE / 2, 2)
    near = np.zeros(len(pos), bool)
    nbr, count, _ = neighbour_table(pos, grid, RE, 64, near=near, close=0.85 * L0)
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    expect = ((d > 0) & (d < 0.85 * L0)).any(axis=1)
    assert 10 < np.count_nonzero(expect) < len(pos) - 10
    np.testing.assert_array_equal(near, expect)
