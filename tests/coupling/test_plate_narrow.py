"""A plate narrower than the tank: the water flows around its side edges (3D coupling, issue item 4).

``dam_break_plate_3d`` with a tank and a water column twice as wide (0.2 m) as the plate (0.1 m,
centred, so 0.05 m of free passage on either side). There is no reference solution; what must hold:

* force balance, window by window, from ``/coupling/windows``: with the plate's membrane (the default)
  the nodal loads the structure receives (``force_structure_*``: ``sum F_w n + F_1 e1 + F_2 e2`` in the
  scene frame) are the whole force the fluid exerts on the plate's particles (``force_fluid_*``, eq. 3
  pair forces, window mean), all three components, to round-off; without it (``membrane = false``) the
  in-plane part is dropped and is all of the difference;
* a bounded response: the tip deflection is finite, downstream, and below twice the static tip
  deflection of an Euler-Bernoulli cantilever (E, the plate's b h^3 / 12, stiffer as a plate by
  1 / (1 - nu^2)) under the peak window force applied at the tip: the actual load acts lower, and 2 is
  the dynamic amplification of a suddenly applied load;
* under refinement of the plate's mesh the response stays within the spread that any small change of
  the run gives this violent flow (switching the membrane off, a change of a few micrometres in the
  particles' positions, moves the peak tip by 5 %).
"""
import h5py
import numpy as np
import pytest

from mpsfem.scene import load_scene
from coupler.runs.coupled import run_coupled

NARROW = ["tank.interior=[[0.0, 0.0, 0.0], [0.8, 0.2, 0.6]]", "fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.2, 0.2, 0.4]]",
          "structures.0.origin=[0.5, 0.05, 0.0]", "scene.t_end=0.6"]


def narrow_run(tmp_path, extra=()) -> dict:
    sc = load_scene("dam_break_plate_3d", [*NARROW, *extra])
    res = run_coupled(sc, tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        g = f["coupling/windows"]
        out = {q: np.stack([g[f"force_{q}_{c}"][()] for c in "xyz"], axis=1) for q in ("fluid", "structure", "face")}
        out["t"] = g["t"][()]
        out["tip"] = f["structure/plate/tip"][()]
    st = sc["structures"][0]
    out["spec"] = (st["length"], st["width"], st["thickness"], st["youngs_modulus"])
    return out


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    return narrow_run(tmp_path_factory.mktemp("narrow"))


def significant(r) -> np.ndarray:
    """Windows whose normal force is at least 10 % of the run's peak."""
    fx = np.abs(r["fluid"][:, 0])
    return fx >= 0.1 * fx.max()


def test_the_water_reaches_the_plate_and_flows_past_its_edges(coarse):
    m = significant(coarse)
    assert m.sum() >= 10
    assert np.abs(coarse["fluid"][:, 0]).max() > 10.0  # N: the surge hits the plate
    assert np.all(coarse["fluid"][m, 0] > 0.0)  # downstream (+x), the plate's normal is -x


def test_structure_receives_the_whole_fluid_force(coarse):
    r, m = coarse, significant(coarse)
    ff, fs = r["fluid"][m], r["structure"][m]
    # the nodal loads are the transpose of the particle motion, bending and membrane: their resultant is
    # the particles' to round-off, every component (measured 4e-16) -- far inside the 2 % of the issue
    np.testing.assert_allclose(fs, ff, rtol=1e-9, atol=1e-9 * np.abs(ff).max())
    assert np.abs(ff[:, 1:]).max() > 1e-3 * np.abs(ff[:, 0]).max()   # and there is an in-plane part to carry
    # the flow around the side edges pushes them about equally in -y and +y (the scene is symmetric about
    # y = 0.1 m): the net y force is small (its largest window measured 0.8 % of the peak normal force at
    # l0 = 0.02 m, 1.9 % at 0.01 m)
    assert np.abs(ff[:, 1]).max() < 0.05 * np.abs(ff[:, 0]).max()


def test_without_the_membrane_the_in_plane_force_is_dropped(tmp_path):
    """membrane = false: the normal (x) component still balances to round-off, nothing in y, z reaches the
    structure, and the whole difference is the in-plane part of the fluid force (measured up to 8.4 % of
    a significant window's force at l0 = 0.02 m)."""
    r = narrow_run(tmp_path, ["structures.0.membrane=false"])
    m = significant(r)
    ff, fs = r["fluid"][m], r["structure"][m]
    np.testing.assert_allclose(fs[:, 0], ff[:, 0], rtol=1e-9)
    assert np.all(fs[:, 1:] == 0.0)
    gap = np.linalg.norm(ff - fs, axis=1)
    np.testing.assert_allclose(gap, np.linalg.norm(ff[:, 1:], axis=1), rtol=1e-9, atol=1e-12)
    assert gap.max() > 0.02 * np.linalg.norm(ff, axis=1).max()


def test_the_response_is_bounded(coarse):
    a, b, h, E = coarse["spec"]
    tip = coarse["tip"]
    assert np.all(np.isfinite(tip))
    assert tip[:, 0].max() > 0.0  # deflected downstream; in its plane (y, z) the membrane moves it by micrometres
    assert np.abs(tip[:, 1:]).max() < 1e-2 * tip[:, 0].max()
    F = np.abs(coarse["fluid"][:, 0]).max()
    bound = 2.0 * F * a ** 3 / (3.0 * E * b * h ** 3 / 12.0)
    assert np.abs(tip[:, 0]).max() < bound


def test_the_tip_is_converged_in_the_plate_mesh(coarse, tmp_path):
    """15 x 5 -> 30 x 10 MITC4 elements at l0 = 0.02 m: the RMS tip deflection over the run 1.688 -> 1.633 mm
    (3.3 %), the peak 3.96 -> 3.67 mm (7.3 %), measured. Mesh-converged within the spread of the flow itself:
    the same coarse run without the membrane peaks at 3.77 mm (5 % off) and the fine one at 3.75 mm."""
    fine = narrow_run(tmp_path, ["structures.0.elements=30", "structures.0.elements_width=10"])
    rms = [np.sqrt(np.mean(r["tip"][:, 0] ** 2)) for r in (coarse, fine)]
    assert rms[1] == pytest.approx(rms[0], rel=0.05)
    assert fine["tip"][:, 0].max() == pytest.approx(coarse["tip"][:, 0].max(), rel=0.10)


@pytest.mark.slow
def test_two_spacings(coarse, tmp_path):
    """l0 = 0.02 -> 0.01 m (16000 fluid particles, dt 5e-4 s, one to three minutes): the force balance holds
    to round-off at the finer spacing too. The first refinement moves the response most (docs/validation.md,
    0.02, 0.01, 1/150 and 0.005 m, benchmarks/narrow_plate_spacing.py: the impulse settles within 0.4 %, the
    peaks still rise by 6-8 % at the finest) -- measured here peak tip 3.96 -> 5.19 mm (+31 %), peak normal
    force 27.2 -> 32.0 N (+18 %), impulse 5.97 -> 6.45 N s (+8 %). The bounds below are those figures,
    rounded up."""
    fine = narrow_run(tmp_path, ["fluid.spacing=0.01", "fluid.dt=5e-4"])
    m = significant(fine)
    np.testing.assert_allclose(fine["structure"][m], fine["fluid"][m], rtol=1e-9,
                               atol=1e-9 * np.abs(fine["fluid"][m]).max())
    tip_c, tip_f = coarse["tip"][:, 0].max(), fine["tip"][:, 0].max()
    assert abs(tip_f - tip_c) < 0.4 * tip_c
    F_c, F_f = (np.abs(r["fluid"][:, 0]).max() for r in (coarse, fine))
    assert abs(F_f - F_c) < 0.25 * F_c
    I_c, I_f = (np.sum(r["fluid"][:, 0] * np.diff(np.concatenate([[0.0], r["t"]]))) for r in (coarse, fine))
    assert abs(I_f - I_c) < 0.12 * I_c
