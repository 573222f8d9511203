"""Implicit coupling on the MPS fluid at low density ratios (issue 11): every window converges.

Two things made the windows of an impact stall at a residual of 1e-3 to 1: the fluid's yes-or-no
decisions (free-surface flags, colliding pairs) flipped from one iteration to the next, which made
its response jump with the interface motion (fluid.freeze_in_iterations, fluid_mps/switches.py,
now keeps those of the window's first iteration), and the first iterate extrapolated the
structure's acceleration, which at low density ratio changes sign from window to window
(coupling.predictor = "velocity" now starts from x + dt v). docs/coupling.md has the figures.
"""
import h5py
import numpy as np
import pytest

from mpsfem.scene import load_scene
from coupler.runs.coupled import run_coupled

QUIET = ["output.xdmf=false", "output.frames=false", 'coupling.scheme="implicit"']


def _run(tmp_path, scene, *sets):
    out = tmp_path / "run"
    res = run_coupled(load_scene(scene, [*QUIET, *sets]), out, quiet=True)
    with h5py.File(out / "results.h5") as f:
        name = next(iter(f["structure"]))
        d = {"converged": f["coupling/windows/converged"][()], "iterations": f["coupling/windows/iterations"][()],
             "residual": f["coupling/windows/residual"][()], "tip": f[f"structure/{name}/tip"][()],
             "nonconverged": int(f.attrs["nonconverged_windows"]), "t_final": float(f.attrs["t_final"])}
    return res, d


def test_dam_break_plate_implicit_converges_in_every_window_with_the_defaults(tmp_path):
    """The scene's plate (density ratio 2.5) under implicit coupling with the default "stop": before
    the fix windows 28 and 58 stalled at residuals 8e-4 and 4.5e-3 and the run stopped there."""
    res, d = _run(tmp_path, "dam_break_plate")
    assert res.status == "completed", res.message
    assert len(d["converged"]) == 60 and d["converged"].all() and d["nonconverged"] == 0
    assert d["residual"].max() <= 1e-4
    assert d["iterations"].mean() < 4.0  # measured 2.9
    assert 5e-3 < np.abs(d["tip"][:, 0]).max() < 0.015  # measured 9.4 mm (serial-explicit: 9.42 mm)


def test_without_the_frozen_decisions_the_same_run_stalls_and_stops(tmp_path):
    """The mechanism: fluid.freeze_in_iterations = false decides again in every iteration, and an
    impact window misses the tolerance (the default "stop" then ends the run with the diagnosis)."""
    res, d = _run(tmp_path, "dam_break_plate", "fluid.freeze_in_iterations=false", "scene.t_end=0.35",
                  "coupling.newton_fallback=false", "coupling.window_splits=0")  # the accelerator alone
    assert res.status == "diverged"
    assert "did not converge in window" in res.message and "coupling.on_nonconvergence" in res.message
    assert d["t_final"] < 0.35


def test_walhorn_obstacle_at_density_ratio_0_05_completes_with_every_window_converged(tmp_path):
    """The issue's case: structures.0.density = 50 (ratio 0.05), implicit, to 0.3 s. Before: 22 of 208
    windows unconverged, then the fluid diverged at 0.209 s. An impact window takes up to 27 iterations
    here (of the default 30), and the flow amplifies round-off (tests/app/test_builtin_scenes.py), so
    coupling.max_iterations = 50 leaves headroom for another machine's libraries."""
    res, d = _run(tmp_path, "walhorn_obstacle", "scene.t_end=0.3", "structures.0.density=50.0",
                  "coupling.max_iterations=50")
    assert res.status == "completed", res.message
    assert len(d["converged"]) == 300 and d["converged"].all() and d["nonconverged"] == 0
    assert d["iterations"].mean() < 8.0  # measured 5.4
    assert np.isfinite(d["tip"]).all()
    assert 0.005 < np.abs(d["tip"][:, 0]).max() < 0.08  # bounded: less than the obstacle's length


@pytest.mark.slow
def test_walhorn_obstacle_at_density_ratio_0_01_completes_with_every_window_converged(tmp_path):
    """structures.0.density = 10 (ratio 0.01), implicit with the defaults, to 0.3 s: every window
    converges (measured: 6.31 iterations a window, one window by the Newton fallback). Slow and out
    of CI because it is not robust: settings next to the defaults (coupling.iqn_reuse = 0,
    coupling.iqn_filter = 0.01) still end in a fluid divergence at 0.20-0.24 s on this code, and a
    round-off change may do the same to the defaults (docs/coupling.md, "Not done / limits")."""
    res, d = _run(tmp_path, "walhorn_obstacle", "scene.t_end=0.3", "structures.0.density=10.0")
    assert res.status == "completed", res.message
    assert len(d["converged"]) == 300 and d["converged"].all() and d["nonconverged"] == 0
    assert d["residual"].max() <= 1e-4
    assert d["iterations"].mean() < 9.0
    assert np.isfinite(d["tip"]).all() and np.abs(d["tip"]).max() < 0.08  # bounded by the obstacle's height
