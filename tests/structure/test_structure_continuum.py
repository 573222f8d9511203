"""The scikit-fem plane-strain continuum plate against the beam (L/h = 20)."""

import numpy as np
import pytest

pytest.importorskip("skfem")

import structure_fem as sf  # noqa: E402
from structure_fem.continuum_skfem import ContinuumPlate  # noqa: E402

KW = dict(root=(0.5, -0.2), direction=(1.0, 1.0), length=1.0, thickness=0.05,
          density=1000.0, E=1e9, nu=0.3)


@pytest.fixture(scope="module")
def pair():
    cp = ContinuumPlate(nx=40, ny=2, **KW)
    b = sf.Beam(n_elements=20, plane_strain=True, geometry="linear", **KW)
    return cp, b


def test_first_frequency_agrees_with_beam(pair):
    cp, b = pair
    fc = cp.natural_frequencies(2)
    fb, _ = sf.natural_frequencies(b, 2, kind="bending")
    assert fc[0] == pytest.approx(fb[0], rel=0.03)
    assert fc[1] == pytest.approx(fb[1], rel=0.03)


def test_static_deflection_agrees_with_beam(pair):
    cp, b = pair
    n = np.array([-b.direction[1], b.direction[0]])
    P = 100.0
    wc = cp.tip_displacement_of(cp.solve_static(cp.tip_load(P * n))) @ n
    wb = sf.solve_static(b, sf.TipForce(P * n)).u[-3:-1] @ n
    assert wb == pytest.approx(P / (3 * b.EI), rel=1e-9)
    assert wc == pytest.approx(wb, rel=0.03)
    q = 1000.0
    wc = cp.tip_displacement_of(cp.solve_static(cp.pressure_load(p_right=q))) @ n
    wb = sf.solve_static(b, sf.UniformPressure(q, "right")).u[-3:-1] @ n
    assert wc == pytest.approx(wb, rel=0.03)


def test_pressure_load_total_force(pair):
    cp, _ = pair
    f = cp.pressure_load(p_left=(np.array([0.0, 1.0]), np.array([0.0, 2.0])), p_end=5.0)
    # sum of all x / y components (ElementQuad2 also has edge and interior dofs)
    n = np.array([-cp.direction[1], cp.direction[0]])
    expected = -1.0 * n - 5.0 * cp.thickness * cp.direction      # int_0^1 2 s ds = 1
    Fx = f @ np.tile([1.0, 0.0], cp.ndof // 2)
    Fy = f @ np.tile([0.0, 1.0], cp.ndof // 2)
    np.testing.assert_allclose([Fx, Fy], expected, rtol=1e-10, atol=1e-12)


def test_newmark_step_response_agrees_with_beam(pair):
    cp, b = pair
    cp.set_state({"t": 0.0, "u": np.zeros(cp.ndof), "v": np.zeros(cp.ndof),
                  "a": np.zeros(cp.ndof)})
    n = np.array([-b.direction[1], b.direction[0]])
    f = cp.tip_load(100.0 * n)
    s = sf.BeamSolver(b)
    T = 1.0 / sf.natural_frequencies(b, 1)[0][0]
    dt = T / 100
    wc, wb = [], []
    for _ in range(120):
        cp.advance(dt, f)
        s.advance(dt, sf.TipForce(100.0 * n))
        wc.append(cp.tip_displacement() @ n)
        wb.append(s.tip_displacement() @ n)
    assert max(wc) == pytest.approx(max(wb), rel=0.03)
    assert np.argmax(wc) == pytest.approx(np.argmax(wb), abs=3)
    pts = cp.surface_points("left")
    assert pts.shape == (41, 2)


def test_svk_large_deflection_agrees_with_corotational_beam():
    kw = dict(KW, direction=(1.0, 0.0), root=(0.0, 0.0))
    cp = ContinuumPlate(nx=40, ny=2, formulation="svk", **kw)
    b = sf.Beam(n_elements=20, plane_strain=True, **kw)
    P = 3.0 * b.EI / b.length**2                  # k = 3: w/L about 0.6
    uc = cp.tip_displacement_of(cp.solve_static(cp.tip_load((0.0, -P)), n_steps=6))
    ub = sf.solve_static(b, sf.TipForce((0.0, -P)), n_steps=6).u[-3:-1]
    assert ub[1] == pytest.approx(-0.60325, rel=0.01)          # elastica table, k = 3
    np.testing.assert_allclose(uc, ub, rtol=0.03)
