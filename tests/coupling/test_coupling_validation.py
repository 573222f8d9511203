"""Coupled validation runs: the Walhorn obstacle in the fast suite (about 13 s), the seed scene slow."""
import h5py
import pytest

from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene


@pytest.fixture(scope="module")
def walhorn_beam_rows():
    from mpsfem.verify_coupled import case_walhorn_obstacle

    return case_walhorn_obstacle()


def test_walhorn_obstacle_corner_peak_inside_the_reference_band(walhorn_beam_rows):
    """The top-left corner's first peak lies inside the Meduri/Ryzhakov band [0.0410, 0.0491] m,
    near 0.2346 s (it peaked at 0.0367 m when the plate received ~70 % of the fluid's load)."""
    rows = walhorn_beam_rows
    assert all(r["pass"] for r in rows), rows
    peak = rows[0]["computed"]
    assert 0.0410 <= peak <= 0.0491


def test_walhorn_obstacle_skfem_continuum_agrees_with_the_beam(walhorn_beam_rows, tmp_path):
    """Swapping the structure solver (structure.adapter = skfem, plane-strain continuum) runs the
    Walhorn case to 0.4 s (it diverged at 0.13-0.16 s) and its corner peak is within 10 % of the beam's."""
    from mpsfem.verify_coupled import top_left_corner

    sc = load_scene("walhorn_obstacle", ["structure.adapter=skfem"])
    res = run_coupled(sc, tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        dx = top_left_corner(f["structure/obstacle/nodes"][()], sc["structures"][0]["thickness"])
        t = f["structure/obstacle/time"][()]
    assert t[-1] == pytest.approx(0.4)
    assert dx.max() == pytest.approx(walhorn_beam_rows[0]["computed"], rel=0.10)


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
