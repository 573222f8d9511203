"""Input validation and Newton failure reporting."""

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.errors import NewtonDivergence, StructureInputError
from structure_fem.verification import unit_beam

GOOD = dict(root=(0, 0), direction=(0, 1), length=3.0, thickness=0.15, density=2700.0,
            E=1e9, nu=0.3, n_elements=10)


@pytest.mark.parametrize("key,value", [
    ("E", 0.0), ("E", -1e9), ("E", float("nan")), ("density", 0.0), ("density", -1.0),
    ("thickness", 0.0), ("thickness", -0.1), ("length", 0.0), ("length", float("inf")),
    ("n_elements", 0), ("n_elements", -3), ("n_elements", 2.5), ("direction", (0.0, 0.0)),
    ("direction", (1.0, 2.0, 3.0)), ("root", (float("nan"), 0.0)), ("nu", 0.5),
    ("geometry", "nonlinear"), ("rayleigh_stiffness", "secant"),
])
def test_bad_beam_input_names_key(key, value):
    kw = dict(GOOD)
    kw[key] = value
    with pytest.raises(StructureInputError) as exc:
        sf.Beam(**kw)
    assert exc.value.key == key
    assert key in str(exc.value)


def test_bad_rayleigh_names_key():
    with pytest.raises(StructureInputError, match="rayleigh.alpha2"):
        sf.Beam(rayleigh=(0.0, -0.1), **GOOD)


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), "x"])
def test_bad_dt(dt):
    s = sf.BeamSolver(sf.Beam(**GOOD))
    with pytest.raises(StructureInputError, match="'dt'"):
        s.advance(dt)


def test_bad_loads():
    b = sf.Beam(**GOOD)
    s = sf.BeamSolver(b)
    f = np.zeros(b.ndof)
    f[-2] = np.nan
    with pytest.raises(StructureInputError, match="load"):
        s.advance(1e-3, f)
    with pytest.raises(StructureInputError, match="p_left"):
        s.advance(1e-3, sf.FacePressure(p_left=np.ones(3)))
    with pytest.raises(StructureInputError, match="face"):
        sf.UniformPressure(1.0, face="top")
    with pytest.raises(StructureInputError, match="load"):
        s.advance(1e-3, lambda t, x, th: np.full(b.ndof, np.inf))
    with pytest.raises(StructureInputError, match="scheme"):
        sf.BeamSolver(b, scheme="euler")
    with pytest.raises(StructureInputError, match="rho_inf"):
        sf.BeamSolver(b, scheme="generalized-alpha", rho_inf=1.5)
    # a failed input leaves the solver usable
    s.advance(1e-3)
    assert s.time == pytest.approx(1e-3)


def test_static_newton_divergence_names_step():
    b = unit_beam(20)
    with pytest.raises(NewtonDivergence) as exc:
        sf.solve_static(b, sf.TipForce((0.0, -10.0)), n_steps=1, max_iter=3, bisect=False)
    assert exc.value.step == 1
    assert exc.value.time == pytest.approx(1.0)
    assert "load step 1" in str(exc.value)


def test_dynamic_newton_divergence_names_step_and_time():
    b = sf.Beam(direction=(0, 1), length=1.0, thickness=0.01, density=1000.0, E=1e9,
                n_elements=20)
    s = sf.BeamSolver(b, max_iter=2, bisections=0)
    s.advance(1e-3)
    st = s.state()
    with pytest.raises(NewtonDivergence) as exc:
        s.advance(0.05, sf.TipForce((50.0, 0.0)))
    assert exc.value.step == 2
    assert exc.value.time == pytest.approx(0.051)
    assert "time step 2" in str(exc.value) and "t = 0.051" in str(exc.value)
    # the state is unchanged after the failure
    np.testing.assert_array_equal(s.state().u, st.u)
    assert s.time == pytest.approx(1e-3)
    # with halvings of the step that do not help either, the error still names the step asked for
    s2 = sf.BeamSolver(b, max_iter=1, bisections=2)
    s2.advance(1e-3)
    with pytest.raises(NewtonDivergence) as exc:
        s2.advance(0.05, sf.TipForce((50.0, 0.0)))
    assert exc.value.step == 2 and "t = 0.051" in str(exc.value) and "2**2 steps of dt/2**2" in str(exc.value)
    assert s2.time == pytest.approx(1e-3)
