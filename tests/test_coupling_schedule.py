"""Coupling schedule: eq. 15 window mean, k:1 step counts, dt checks, added-mass detection, implicit."""
import numpy as np
import pytest

from adapters import create
from adapters.mps import MPSAdapter
from coupler.coupled_run import participant_configs, run_coupled
from coupler.scene import SceneError, load_scene
from coupler.schedule import AddedMassInstability, Coupling, LocalHandle, Settings

import h5py

BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 10, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}


def _toy(ratio, scheme, accelerator="iqn-ils", t_end=0.3, tol=1e-6, k=5):
    m_s = BEAM["density"] * BEAM["thickness"]
    s = Settings(k=k, dt_fluid=0.002, t_end=t_end, scheme=scheme, accelerator=accelerator, tolerance=tol)
    c = Coupling(s, LocalHandle("fluid", create("fluid", "added_mass")),
                 LocalHandle("structure", create("structure", "beam")))
    c.initialize({"options": {"added_mass": ratio * m_s, "pressure": 100.0}},
                 {"scene": {"structure": {"dt": k * 0.002}, "structures": [BEAM]}, "dt": k * 0.002})
    return c


def test_dt_checks():
    with pytest.raises(SceneError) as e:
        load_scene("dam_break_plate", ["structure.dt=0.02"])
    assert e.value.key == "structure.dt" and "k x fluid.dt" in e.value.reason
    sc = load_scene("dam_break_plate", ["coupling.k=4"])
    assert sc["structure"]["dt"] == pytest.approx(0.004)  # derived from fluid.dt
    sc = load_scene("dam_break_plate", ['fluid.dt="auto"', "structure.dt=0.006", "coupling.k=3"])
    assert sc["fluid"]["dt"] == pytest.approx(0.002)  # derived from structure.dt
    sc = load_scene("dam_break_plate", ["structure.dt=0.01"])  # consistent: accepted
    assert sc["coupling"]["k"] == 10
    with pytest.raises(SceneError, match="coupling"):
        load_scene("hydrostatic", ["coupling.k=3"])


def test_window_load_is_mean_of_k_step_loads(monkeypatch):
    """eq. 15: the load the fluid returns is the mean of the loads of its k steps."""
    sc = load_scene("dam_break_plate", ["fluid.spacing=0.04", "structures.0.thickness=0.08"])
    fcfg, scfg = participant_configs(sc)
    beam = create("structure", "beam")
    desc = beam.initialize(scfg)
    fcfg.update(structures=desc["structures"], kinematics=desc["kinematics"])
    fl = MPSAdapter()
    fl.initialize(fcfg)
    calls = []

    def fake_loads(states):
        calls.append(1)
        return {"plate": np.full((16, 3), float(len(calls)))}

    monkeypatch.setattr(fl, "_loads", fake_loads)
    out = fl.advance(0, 0.0, 0.01, {"kinematics": desc["kinematics"]})
    assert len(calls) == 10 and out["stats"]["steps"] == 10
    assert np.allclose(out["loads"]["plate"], 5.5)  # (1 + ... + 10) / 10


def test_k_to_1_step_counts_and_records(tmp_path):
    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.05", "coupling.k=5"]), tmp_path, quiet=True)
    assert res.status == "completed" and res.steps == 50
    with h5py.File(tmp_path / "results.h5") as f:
        w = f["coupling/windows"]
        assert len(w["window"]) == 10
        assert np.all(w["fluid_steps"][()] == 5) and np.all(w["structure_steps"][()] == 1)
        assert np.allclose(w["t"][()], 0.005 * np.arange(1, 11))
        assert np.all(w["iterations"][()] == 1)
        assert f["structure/plate/time"].shape[0] == 11
        assert f.attrs["processes"] == "single"


def test_added_mass_instability_detected_and_named():
    c = _toy(5.0, "serial-explicit")
    with pytest.raises(AddedMassInstability) as e:
        c.run()
    msg = str(e.value)
    assert "added-mass instability" in msg and 'scheme = "implicit"' in msg
    assert len(c.records) < 15
    stable = _toy(0.3, "serial-explicit")
    stable.run()
    assert len(stable.records) == 30
    assert max(r.residual for r in stable.records) < 0.05


@pytest.mark.parametrize("accelerator,mean_iter", [("iqn-ils", 6.0), ("aitken", 16.0)])
def test_implicit_converges_where_explicit_fails(accelerator, mean_iter):
    c = _toy(5.0, "implicit", accelerator)
    c.run()
    its = [r.iterations for r in c.records]
    assert len(c.records) == 30
    assert all(r.residual <= 1e-6 for r in c.records)
    assert np.mean(its) < mean_iter
    ref = _toy(5.0, "implicit", "constant", tol=1e-10)
    ref.s.relaxation, ref.s.max_iterations = 0.1, 400
    ref.acc.omega = 0.1
    ref.run()
    tip, tip_ref = c.kin["plate"]["x"][-1], ref.kin["plate"]["x"][-1]
    assert abs(tip[0] - tip_ref[0]) < 1e-5 * abs(tip_ref[0])
    assert abs(tip_ref[0]) > 1e-3


def test_parallel_explicit_lags_the_load_by_one_window():
    ser = _toy(0.3, "serial-explicit", t_end=0.01)
    ser.run()
    par = _toy(0.3, "parallel-explicit", t_end=0.01)
    par.run()
    assert np.abs(ser.kin["plate"]["x"] - np.asarray(BEAM["root"])).max() > 0  # moved
    assert np.allclose(par.kin["plate"]["v"], 0.0)  # first window: structure saw no load yet


def test_plate_thinner_than_two_layers_refused():
    with pytest.raises(SceneError) as e:
        load_scene("dam_break_plate", ["fluid.spacing=0.03"])
    assert e.value.key == "structures.0.thickness" and "two particle layers" in e.value.reason
