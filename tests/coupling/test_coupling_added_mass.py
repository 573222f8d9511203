"""Added-mass instability of explicit coupling on the real MPS fluid: detected, named, stopped early."""
import h5py
import numpy as np

from mpsfem import cli
from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene


def test_light_plate_explicit_is_stopped_with_the_cause(tmp_path, capsys):
    rc = cli.main(["run", "dam_break_plate", "--single-process", "--out", str(tmp_path), "--quiet",
                   "--set", "structures.0.density=10"])  # structure/fluid density ratio 0.01
    err = capsys.readouterr().err
    assert rc == cli.EXIT_DIVERGED
    assert "added-mass instability" in err and "implicit" in err
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "diverged"
        n = f["coupling/windows/window"].shape[0]
        res = f["coupling/windows/residual"][()]
        tip = f["structure/plate/tip"][()]
    assert 20 < n < 60  # stopped after the impact, before t_end
    assert np.all(np.isfinite(tip)) and np.all(np.isfinite(res))
    assert res[-1] > 0.1  # the residual had grown by orders of magnitude over its floor (1e-3 h)
    assert res[-1] > 20 * res[-7]


def test_heavy_plate_explicit_stays_small(tmp_path):
    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.45"]), tmp_path, quiet=True)
    assert res.status == "completed"
    with h5py.File(tmp_path / "results.h5") as f:
        r = f["coupling/windows/residual"][()]
    assert r.max() < 0.05  # in thicknesses: eq. 16 tracks the structure well
