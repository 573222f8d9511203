"""Interface mapping (adapters/mapping.py): conservation of force and moment, rigid motions."""
import math

import numpy as np
import pytest

from adapters.mapping import BeamInterface, MappingError, extrapolate, interpolate, resultant


def _beam(**kw):
    args = dict(root=(1.0, 0.0), direction=(0.0, 1.0), length=1.0, thickness=0.15, n_elements=12, spacing=0.05)
    args.update(kw)
    return BeamInterface(**args)


def _deformed(bi, amp=0.2):
    s = np.linspace(0.0, bi.length, bi.n_nodes)
    w = amp * (s / bi.length) ** 2
    theta = -np.arctan(2 * amp * s / bi.length ** 2)  # bending to +x: rotation clockwise
    x = bi.nodes_ref.copy()
    x[:, 0] += w
    return x, theta


def test_reference_layout():
    bi = _beam()
    assert bi.n_across == 3 and bi.n_along == 20 and bi.n_particles == 60
    p = bi.reference_positions()
    assert np.allclose(sorted(set(np.round(p[:, 0], 9))), [0.95, 1.0, 1.05])
    x, th = bi.nodes_ref, np.zeros(bi.n_nodes)
    assert np.allclose(bi.positions(x, th), p, atol=1e-14)


def test_too_thin_refused():
    with pytest.raises(MappingError, match="two particle layers"):
        _beam(spacing=0.1)


def test_force_and_moment_conserved():
    rng = np.random.default_rng(1)
    bi = _beam()
    x, th = _deformed(bi)
    pts = bi.positions(x, th)
    p = rng.uniform(0.0, 5e3, bi.n_particles)
    f = bi.particle_forces(th, p)
    F = bi.pressure_loads(x, th, p)
    for about in ((0.0, 0.0), (1.3, -0.7)):
        f_p, m_p = resultant(pts, f, about=about)
        f_n, m_n = resultant(x, F[:, :2], F[:, 2], about=about)
        assert np.allclose(f_p, f_n, rtol=1e-12, atol=1e-9)
        assert m_p == pytest.approx(m_n, rel=1e-12, abs=1e-9)
    assert np.abs(f_p).max() > 100.0  # a real load


def test_uniform_pressure_on_closed_faces():
    """Uniform pressure on both faces and the end: lateral force cancels, axial = -p h (root open)."""
    bi = _beam()
    x, th = bi.nodes_ref, np.zeros(bi.n_nodes)
    F = bi.pressure_loads(x, th, np.full(bi.n_particles, 1000.0))
    assert F[:, 0].sum() == pytest.approx(0.0, abs=1e-9)
    assert F[:, 1].sum() == pytest.approx(-1000.0 * 0.15, rel=1e-12)


def test_rigid_motion_moves_particles_rigidly():
    bi = _beam()
    x, th = _deformed(bi, 0.1)
    p0 = bi.positions(x, th)
    psi, c, shift = 0.7, np.array([0.3, 0.4]), np.array([-0.2, 1.1])
    R = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    x2 = (x - c) @ R.T + c + shift
    p2 = bi.positions(x2, th + psi)
    assert np.allclose(p2, (p0 - c) @ R.T + c + shift, atol=1e-13)
    # a rigid rotation rate: v = omega e_z x (r - c) for every particle
    om = 0.9
    v_nodes = om * np.stack([-(x2 - c)[:, 1], (x2 - c)[:, 0]], axis=1)
    vp = bi.velocities(th + psi, v_nodes, np.full(bi.n_nodes, om))
    assert np.allclose(vp, om * np.stack([-(p2 - c)[:, 1], (p2 - c)[:, 0]], axis=1), atol=1e-13)


def test_eq16_extrapolation_and_implicit_interpolation():
    kin = {"x": np.zeros((2, 2)), "theta": np.zeros(2), "v": np.ones((2, 2)), "omega": np.zeros(2),
           "a": np.full((2, 2), 2.0), "alpha": np.ones(2)}
    s = kin
    for _ in range(10):
        s = extrapolate(s, 0.01)
    # v_10 = v_0 + 10 a dt ; x_10 = sum_i (v_0 + i a dt) dt
    assert np.allclose(s["v"], 1.0 + 10 * 2.0 * 0.01)
    assert np.allclose(s["x"], sum((1.0 + i * 0.02) * 0.01 for i in range(1, 11)))
    end = {"x": np.full((2, 2), 0.5), "theta": np.full(2, 0.1)}
    m = interpolate(kin, end, 0.1, 0.1)
    assert np.allclose(m["x"], 0.5) and np.allclose(m["theta"], 0.1)
    m0 = interpolate(kin, end, 0.0, 0.1)
    assert np.allclose(m0["v"], 1.0) and np.allclose(m0["x"], 0.0)
