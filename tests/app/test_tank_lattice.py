"""A tank's wall particles close it at any spacing (fluid_mps.geometry.lattice_interior).

Each solid box carries its own lattice, aligned to its lower corner. Before the tank's interior was put
on one lattice, a floor of 128.8 spacings (the Kleefsman tank's 3.22 m at 0.025 m) held 128 particles a
row and stopped 1.8 l0 short of the far wall's first row: the water of kleefsman_box_3d leaked through
that slot. These tests failed on that code (widest gap of the floor row 1.8 l0; in the closed 3D tank
particles 0.4 l0 apart where the lid's lattice met the side walls').
"""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from adapters.fluid_setup import build_particles
from mpsfem.scene import load
from fluid_mps.geometry import WALL

L0 = 0.025


def _nearest(pos):
    return cKDTree(pos).query(pos, k=2)[0][:, 1]


@pytest.mark.parametrize("length, bare", [(1.2, 0.0), (1.22, 0.8), (1.2083, 0.33), (1.2125, 0.5)])
def test_the_floor_reaches_the_far_wall(length, bare):
    """dam_break at 0.025 m in tanks of 48, 48.8, 48.33 and 48.5 spacings: the floor's wall row runs l0 apart
    into the far wall's (widest gap 1 l0, 1 + ``bare`` on the old code), and no two particles of the tank are
    closer than l0; the far wall stands at the nearest whole number of spacings."""
    sc = load("dam_break", [f"fluid.spacing={L0}", f"tank.interior=[[0.0, 0.0], [{length}, 0.6]]"])
    pos, _, kind, _ = build_particles(sc)
    solid = pos[kind != 0]
    row = solid[(solid[:, 1] < 0.0) & (solid[:, 1] > -L0)]          # y = -l0/2, the side walls' bottom included
    assert np.diff(np.sort(row[:, 0])).max() == pytest.approx(L0, rel=1e-9)
    assert _nearest(solid).min() == pytest.approx(L0, rel=1e-9)
    side = solid[:, 0].max() - 2.5 * L0              # the far side x1': its three layers at x1' + (j + 1/2) l0
    assert side == pytest.approx(np.floor(length / L0 + 0.5) * L0, abs=1e-9)
    assert abs(side - length) <= 0.5 * L0 + 1e-12
    assert np.all(kind[(pos[:, 1] < 0.0) & (pos[:, 1] > -L0) & (pos[:, 0] > 0.0) & (pos[:, 0] < length)] == WALL)


def test_a_closed_3d_tank_of_fractional_sides_is_one_lattice():
    """hydrostatic_3d at 0.025 m in a closed tank of 0.47 x 0.33 x 0.31 m (18.8, 13.2, 12.4 spacings): every
    tank particle is l0 from its nearest neighbour (0.4 l0 at the lid's edges on the old code), and every wall
    layer of a face is a whole lattice, without a slot."""
    hi = [0.47, 0.33, 0.31]
    sc = load("hydrostatic_3d", [f"fluid.spacing={L0}", f"tank.interior=[[0.0, 0.0, 0.0], {hi}]",
                                 "tank.open_top=false", "fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.3, 0.3, 0.2]]",
                                 "probes.0.position=[0.15, 0.15, 0.0]", "probes.1.position=[0.15, 0.15, 0.1]"])
    pos, _, kind, _ = build_particles(sc)
    solid, skind = pos[kind != 0], kind[kind != 0]
    assert _nearest(solid).min() == pytest.approx(L0, rel=1e-9)
    from fluid_mps.geometry import lattice_interior
    _, top = lattice_interior(([0.0, 0.0, 0.0], hi), L0, open_top=False)
    assert np.allclose(top, [0.475, 0.325, 0.3])
    walls = solid[skind == WALL]
    for d in range(3):
        face = walls[np.abs(walls[:, d] - (top[d] + 0.5 * L0)) < 1e-9]   # the far face normal to axis d
        n_in_plane = [round(top[e] / L0) for e in range(3) if e != d]
        assert len(face) >= n_in_plane[0] * n_in_plane[1]                # at least the face itself, whole


def test_validate_names_a_moved_side(capsys):
    from mpsfem import cli

    assert cli.main(["validate", "dam_break", "--set", f"fluid.spacing={L0}",
                     "--set", "tank.interior=[[0.0, 0.0], [1.22, 0.6]]"]) == 0
    out = capsys.readouterr().out
    assert "x 1.22 -> 1.225 m" in out and "y " not in out.split("tank:")[1].split("\n")[0]
    assert cli.main(["validate", "dam_break", "--set", f"fluid.spacing={L0}"]) == 0
    assert "tank:" not in capsys.readouterr().out
