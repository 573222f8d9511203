"""The load a plate wet on one side receives: exact hydrostatics, and action = reaction.

A cantilever plate clamped on the floor of a tank holds back 0.5 m of still water on its
left; its right face is dry. Settled, the plate must carry the hydrostatic triangle: resultant
rho g H^2 / 2, the tip deflection of an Euler-Bernoulli cantilever under that triangle, and
wet-face pressures rho g (H - y). H is the column's geometric height (its top particle layer,
at H - l0/2, is the free surface with P = 0; the reaction load needs no offset). Before the
fix of the PPE rows of dry structure particles the plate received about 0.68 of this load
(3 layers) and 0.54 (2 layers).
"""
import numpy as np
import pytest

from mpsfem.scene import load_scene
from mpsfem.verify_coupled import (ONE_SIDED_CASES, ONE_SIDED_PLATE, euler_bernoulli_triangle_tip,
                                    one_sided_plate)

L0, H, L, RHO, G = 0.02, 0.5, 0.7, 1000.0, 9.81
CASES = ONE_SIDED_CASES
_RUNS = {}


def settled(layers, scheme):
    """Window means over 0.75-1.5 s (the start-up sloshing has decayed), one run per case."""
    if (layers, scheme) not in _RUNS:
        _RUNS[layers, scheme] = one_sided_plate(layers, scheme)
    return _RUNS[layers, scheme]


@pytest.mark.parametrize("layers,scheme", list(CASES))
def test_one_sided_plate_carries_the_hydrostatic_load(layers, scheme):
    r = settled(layers, scheme)
    st = r["sc"]["structures"][0]
    resultant = r["load"][:, 0].sum()  # towards +x, the dry side
    assert resultant == pytest.approx(RHO * G * H ** 2 / 2, rel=0.03)
    assert r["tip"] == pytest.approx(euler_bernoulli_triangle_tip(st["youngs_modulus"], st["thickness"]), rel=0.05)
    bi, pos, p = r["interface_map"], r["pos"], r["p"]
    wet = bi.left & (pos[:, 1] > 0.1) & (pos[:, 1] < 0.4)  # away from the root and the surface
    assert wet.sum() >= 10
    np.testing.assert_allclose(p[wet], RHO * G * (H - pos[wet, 1]), rtol=0.05)
    assert np.all(p[bi.right] == 0.0)  # the dry face carries no pressure


@pytest.mark.parametrize("layers,scheme", [(3, "serial-explicit"), (2, "implicit")])
def test_fluid_and_structure_forces_balance(layers, scheme):
    """The structure receives what the fluid loses (eq. 3 pair forces), window by window; the
    integral of the wetted face pressures agrees with it within 5 %."""
    r = settled(layers, scheme)
    for w in r["late"]:
        f_fluid = w["interface"]["force_fluid"]
        np.testing.assert_allclose(w["load"][:, :2].sum(axis=0), f_fluid, rtol=1e-9, atol=1e-9)
    ff = np.mean([w["interface"]["force_fluid"][0] for w in r["late"]])
    fp = np.mean([w["interface"]["force_face"][0] for w in r["late"]])
    assert fp == pytest.approx(ff, rel=0.05)


def test_force_balance_is_recorded_per_window(tmp_path):
    """results.h5 /coupling/windows has the fluid's and the structure's resultant of every window."""
    import h5py

    from coupler.runs.coupled import run_coupled

    sc = load_scene("dam_break_plate", ["scene.t_end=0.3"])
    res = run_coupled(sc, tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        g = f["coupling/windows"]
        ff = np.stack([g["force_fluid_x"][()], g["force_fluid_y"][()]], axis=1)
        fs = np.stack([g["force_structure_x"][()], g["force_structure_y"][()]], axis=1)
        fp = g["force_face_x"][()]
    assert len(ff) == 30
    assert np.abs(ff[:, 0]).max() > 10.0  # the surge hits the plate before 0.3 s
    np.testing.assert_allclose(fs, ff, rtol=1e-9, atol=1e-9)
    assert np.abs(fp).max() > 10.0


def test_wet_face_disordered_by_a_surge_then_settled_carries_the_hydrostatic_load(tmp_path):
    """A column 0.8 m high collapses onto a fixed one-sided plate (the wet face is hit and its
    particles disordered), then sloshes down: over 2-4 s the mean load is within 5 % of
    rho g H^2 / 2 for the mean depth H. The load comes from the fluid's pressures (eq. 3 pairs),
    so wet face particles taken for free surface (P = 0) still receive the fluid's push."""
    from adapters.mps import MPSAdapter

    path = tmp_path / "surge.toml"
    path.write_text(ONE_SIDED_PLATE.replace("box = [[0.0, 0.0], [0.48, 0.5]]",
                                  "box = [[0.0, 0.0], [0.2, 0.8]]\n[[fluid.regions]]\nbox = [[0.2, 0.0], [0.48, 0.36]]")
                    .replace("[0.0, 0.0], [1.0, 0.8]", "[0.0, 0.0], [1.0, 1.0]"))
    sc = load_scene(str(path), [])
    ne, h = 14, 0.06
    nodes = np.array([[0.51, L / ne * i] for i in range(ne + 1)])
    z = np.zeros(ne + 1)
    kin = {"plate": {"x": nodes, "theta": z, "v": np.zeros((ne + 1, 2)), "omega": z,
                     "a": np.zeros((ne + 1, 2)), "alpha": z}}
    st = {"name": "plate", "root": [0.51, 0.0], "direction": [0.0, 1.0], "length": L, "thickness": h,
          "n_elements": ne}
    a = MPSAdapter()
    dt = sc["fluid"]["dt"]
    a.initialize({"scene": sc, "dt": dt, "structures": [dict(st, nodes=nodes)], "kinematics": kin})
    n_fluid = a.solver.n_fluid
    depth = n_fluid * L0 * L0 / 0.48  # the pool's mean depth (no particle leaves the closed pool)
    window, loads = 10 * dt, []
    for w in range(int(round(4.0 / window))):
        out = a.advance(w, w * window, window, {"kinematics": kin})
        if (w + 1) * window > 2.0:
            loads.append(out["loads"]["plate"][:, 0].sum())
    assert a.solver.n_fluid == n_fluid
    assert np.mean(loads) == pytest.approx(RHO * G * depth ** 2 / 2, rel=0.05)
