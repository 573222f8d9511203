"""The fluid side of the coupling: moving structure particles in fluid_mps through the mps adapter."""
import numpy as np
import pytest

from adapters.mps import MPSAdapter
from mpsfem.scene import load_scene


def _still_water_with_plate(thickness=0.03):
    sc = load_scene("hydrostatic", ["fluid.spacing=0.01"])
    st = {"name": "plate", "root": [0.155, 0.0], "direction": [0.0, 1.0], "length": 0.2,
          "thickness": thickness, "n_elements": 10}
    nodes = np.array([[0.155, 0.02 * i] for i in range(11)])
    kin = {"plate": {"x": nodes, "theta": np.zeros(11), "v": np.zeros((11, 2)), "omega": np.zeros(11),
                     "a": np.zeros((11, 2)), "alpha": np.zeros(11)}}
    a = MPSAdapter()
    desc = a.initialize({"scene": sc, "dt": 5e-4, "structures": [dict(st, nodes=nodes)], "kinematics": kin})
    return a, kin, desc


def test_plate_in_still_water_feels_hydrostatic_pressure():
    a, kin, desc = _still_water_with_plate()
    assert desc["n_structure_particles"] == 60
    acc, load, n = 0.0, 0.0, 0
    for w in range(80):  # 0.4 s; mean pressure and load over the last 0.2 s (the start-up waves decay)
        out = a.advance(w, w * 5e-3, 5e-3, {"kinematics": kin})
        if w >= 40:
            acc = acc + a.solver.structure_state()[2]
            load = load + out["loads"]["plate"]
            n += 1
    pos, vel, _ = a.solver.structure_state()
    p = acc / n
    bi = a.interfaces[0]
    s = a.solver
    wet = bi.station < bi.n_along - 2  # below the top rows
    mid = wet & (bi.station >= 2)  # away from the corner with the floor
    for layer in range(bi.n_across):
        sel = (bi.layer == layer) & mid
        hydro = 1000 * 9.81 * (0.3 - pos[sel, 1])
        assert np.allclose(p[sel], hydro, rtol=0.1), (layer, p[sel], hydro)
    # no wet structure particle (interior layer included) taken for a free surface
    assert not s.surface[s._struct_idx][wet].any()
    F = load / n
    # both faces wet: the lateral forces cancel; the end face pushes down with about p(top) h
    assert abs(F[:, 0].sum()) < 0.02 * 1000 * 9.81 * 0.3 * 0.2
    assert F[:, 1].sum() == pytest.approx(-1000 * 9.81 * 0.1 * 0.03, rel=0.25)


def test_structure_particles_follow_imposed_motion_across_reordering():
    a, kin, _ = _still_water_with_plate()
    bi = a.interfaces[0]
    moved = {k: np.array(v, float) for k, v in kin["plate"].items()}
    moved["v"][:, 0] = 0.01  # the whole plate translates at 1 cm/s
    for w in range(8):  # 80 steps: the solver reorders its particles every 20
        a.advance(w, w * 5e-3, 5e-3, {"kinematics": {"plate": moved}})
        moved = {k: np.asarray(v, float) for k, v in a.kin["plate"].items()}
    pos, vel, _ = a.solver.structure_state()
    ref = bi.reference_positions()
    assert np.allclose(pos[:, 0] - ref[:, 0], 0.01 * 0.04, atol=1e-12)
    assert np.allclose(pos[:, 1], ref[:, 1], atol=1e-12)
    assert np.allclose(vel[:, 0], 0.01) and np.allclose(vel[:, 1], 0.0)


def test_coupled_results_count_the_fluids_missed_ppe_solves(tmp_path):
    """A coupled run writes the fluid's PPE counts into results.h5, as a fluid-only run does: none
    missed at the defaults; with 2 CG iterations and "warn" every solve misses and is counted."""
    import h5py

    from coupler.runs.coupled import run_coupled

    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.05"]), tmp_path / "ok", quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "ok/results.h5") as f:
        assert f.attrs["ppe_missed"] == 0 and f.attrs["ppe_failed"] == 0
    sc = load_scene("dam_break_plate", ["scene.t_end=0.05", "fluid.ppe_maxiter=2",
                                        "fluid.on_ppe_nonconvergence='warn'"])
    res = run_coupled(sc, tmp_path / "few", quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "few/results.h5") as f:
        assert f.attrs["ppe_missed"] == f.attrs["steps"] == 50
        assert f.attrs["ppe_failed"] > 0 and f.attrs["ppe_worst_residual"] > 1e-5
