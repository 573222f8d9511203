"""Static verification of the beam: small deflection, elastica, pure end moment."""
import math

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.verification import elastica_table, elastica_tip, pure_moment_tip, unit_beam


@pytest.mark.parametrize("geometry", ["linear", "corotational"])
@pytest.mark.parametrize("n", [4, 20])
def test_tip_load_small_deflection(geometry, n):
    b = unit_beam(n, geometry)
    P = 1e-3 * b.EI / b.length**2
    r = sf.solve_static(b, sf.TipForce((0.0, -P)), n_steps=1)
    w = -r.u[-2]
    assert w == pytest.approx(P * b.length**3 / (3 * b.EI), rel=5e-3)
    # tip rotation P L^2 / (2 EI)
    assert -r.u[-1] == pytest.approx(P * b.length**2 / (2 * b.EI), rel=5e-3)


@pytest.mark.parametrize("geometry", ["linear", "corotational"])
def test_uniform_load_small_deflection(geometry):
    b = unit_beam(20, geometry)
    q = 1e-3
    r = sf.solve_static(b, sf.UniformPressure(q, face="left"), n_steps=1)
    # left face (direction +x -> left normal +y): pressure pushes towards -y
    assert -r.u[-2] == pytest.approx(q * b.length**4 / (8 * b.EI), rel=5e-3)
    r2 = sf.solve_static(b, sf.UniformPressure(q, face="right"), n_steps=1)
    assert r2.u[-2] == pytest.approx(-r.u[-2], rel=1e-6)


def test_seed_plate_plane_strain_and_direction():
    """Same plate vertical, plane strain: deflection scales with 1 - nu^2."""
    kw = dict(root=(1.0, 2.0), direction=(0.0, 2.0), length=3.0, thickness=0.15,
              density=2700.0, E=1e9, n_elements=30, geometry="linear")
    b = sf.Beam(**kw)
    bp = sf.Beam(plane_strain=True, nu=0.3, **kw)
    P = 100.0
    w = sf.solve_static(b, sf.TipForce((P, 0.0))).u[-3]
    wp = sf.solve_static(bp, sf.TipForce((P, 0.0))).u[-3]
    EI = 1e9 * 0.15**3 / 12
    assert w == pytest.approx(P * 27.0 / (3 * EI), rel=1e-6)
    assert wp / w == pytest.approx(1 - 0.3**2, rel=1e-9)
    np.testing.assert_allclose(b.X0[-1], [1.0, 5.0])


def test_elastica_table_k_up_to_10():
    tab = elastica_table()
    sel = tab["k"] <= 10.0
    for n in (20, 40):
        tips = elastica_tip(tab["k"][sel], n_elements=n)
        w, u, th = tips.T
        # 5-digit table: allow its rounding (5e-6 absolute) on top of 0.5 %
        assert np.all(np.abs(w - tab["w_over_L"][sel]) <= 5e-3 * tab["w_over_L"][sel] + 5e-6)
        assert np.all(np.abs(u - tab["u_over_L"][sel]) <= 5e-3 * tab["u_over_L"][sel] + 5e-6)
        assert np.all(np.abs(th - tab["theta_tip"][sel]) <= 5e-3 * tab["theta_tip"][sel])
    # at k = 10 the 40-element result is well inside the tolerance
    assert w[-1] == pytest.approx(0.81061, rel=1e-3)
    assert u[-1] == pytest.approx(0.55500, rel=1e-3)


@pytest.mark.parametrize("phi", [0.5 * math.pi, math.pi, 1.5 * math.pi, 2 * math.pi])
def test_pure_end_moment_circular_arc(phi):
    u, w = pure_moment_tip(phi, n_elements=40)
    assert u == pytest.approx(1 - math.sin(phi) / phi, abs=5e-3 * max(1 - math.sin(phi) / phi, 0.1))
    assert w == pytest.approx((1 - math.cos(phi)) / phi, abs=1e-3)


def test_full_circle_nodes_on_circle():
    b = unit_beam(40)
    r = sf.solve_static(b, sf.TipMoment(2 * math.pi * b.EI / b.length), n_steps=8)
    x = r.positions(b)
    R = b.length / (2 * math.pi)
    centre = np.array([0.0, R])
    rad = np.hypot(*(x - centre).T)
    # chords of length L0 on an arc: radius error of order (kappa L0)^2 / 24 = 1e-3
    assert np.max(np.abs(rad - R)) / R < 3e-3
    assert np.hypot(*x[-1]) / b.length < 1e-8            # closes on the root
    assert r.u[-1] == pytest.approx(2 * math.pi, rel=1e-9)


def test_follower_pressure_static_converges_quadratically():
    """Large follower pressure: Newton with the load stiffness converges in few iterations."""
    b = unit_beam(20)
    r = sf.solve_static(b, sf.UniformPressure(3.0, face="right"), n_steps=3)
    assert max(r.iterations) <= 8
    # follower pressure stays normal to the deformed beam: moment balance at the root
    x = r.positions(b)
    F = sf.pressure_nodal_forces(x, 0.0, 3.0)
    f_int = b.internal_force(r.u)
    assert np.max(np.abs((f_int - F)[3:])) < 1e-7
