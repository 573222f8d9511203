"""Longer coupled validation runs (pytest -m slow)."""
import h5py
import numpy as np
import pytest

from coupler.coupled_run import run_coupled
from coupler.scene import load_scene


@pytest.mark.slow
def test_walhorn_obstacle_against_the_reference_band():
    from coupler.verify_coupled import case_walhorn_obstacle

    rows = case_walhorn_obstacle()
    assert all(r["pass"] for r in rows), rows


@pytest.mark.slow
def test_elastic_window_coarse_bends_like_the_paper(tmp_path):
    """Seed scene at 0.075 m (two layers across the window) to 1.2 s: the window bends
    towards +x, its tip moves on an arc (R nearly constant) and theta drops well below 90 deg."""
    sc = load_scene("elastic_window", ["fluid.spacing=0.075", "scene.t_end=1.2"])
    res = run_coupled(sc, tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        g = f["structure/window"]
        tip, R, theta = g["tip"][()], g["R"][()], g["theta"][()]
    assert tip[:, 0].max() > 0.1
    assert theta.min() < 85.0
    shrink = 1 - R.min() / R[0]
    assert shrink < 0.2  # an arc: R changes far less than the tip moves
