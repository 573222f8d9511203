"""A PPE solve that misses its tolerance: counted, and past fluid.ppe_residual_limit it stops the
run (default) or is accepted with a warning (fluid.on_ppe_nonconvergence = "warn")."""
import h5py
import pytest

from coupler.runs.fluid import run_fluid
from mpsfem.scene import SceneError, load_scene

BASE = ["fluid.spacing=0.02", "scene.t_end=0.02", "output.frames=false", "fluid.ppe_method=\"jacobi\""]


def _run(tmp_path, name, *extra):
    res = run_fluid(load_scene("hydrostatic", BASE + list(extra)), tmp_path / name, quiet=True)
    with h5py.File(tmp_path / name / "results.h5") as f:
        attrs = {k: f.attrs[k] for k in ("status", "ppe_missed", "ppe_failed", "ppe_worst_residual")}
    return res, attrs, (tmp_path / name / "run.log").read_text()


def test_ppe_that_misses_its_tolerance(tmp_path):
    res, a, _ = _run(tmp_path, "ok")
    assert res.status == "completed" and a["ppe_missed"] == 0 and a["ppe_failed"] == 0
    # two CG iterations cannot reach 1e-8: the default stops at the first step, naming the keys
    res, a, _ = _run(tmp_path, "stop", "fluid.ppe_maxiter=2")
    assert res.status == a["status"] == "diverged"
    assert "fluid.ppe_residual_limit" in res.message and "fluid.ppe_maxiter" in res.message
    assert 'on_ppe_nonconvergence = "warn"' in res.message
    assert a["ppe_failed"] == 1 and a["ppe_worst_residual"] > 1e-5
    # "warn": every step accepted, counted and logged
    res, a, log = _run(tmp_path, "warn", "fluid.ppe_maxiter=2", 'fluid.on_ppe_nonconvergence="warn"')
    assert res.status == "completed" and a["ppe_failed"] == a["ppe_missed"] > 0
    assert log.count("pressure Poisson equation did not converge") == a["ppe_failed"]
    # 30 Jacobi-CG iterations end at relative residuals up to 3e-4 (measured): with the limit above
    # that, every step is accepted without a failure, but counted
    res, a, log = _run(tmp_path, "limit", "fluid.ppe_maxiter=30", "fluid.ppe_residual_limit=0.01")
    assert res.status == "completed" and a["ppe_failed"] == 0 and a["ppe_missed"] > 0
    assert "did not converge" not in log and 1e-8 < a["ppe_worst_residual"] < 0.01


def test_bad_ppe_keys_refused():
    with pytest.raises(SceneError) as e:
        load_scene("hydrostatic", ["fluid.ppe_residual_limit=0"])
    assert e.value.key == "fluid.ppe_residual_limit"
    with pytest.raises(SceneError) as e:
        load_scene("hydrostatic", ['fluid.on_ppe_nonconvergence="ignore"'])
    assert e.value.key == "fluid.on_ppe_nonconvergence"
