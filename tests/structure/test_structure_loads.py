"""Load mapping: conservation and load stiffness."""

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.verification import pressure_conservation


def test_pressure_mapping_conserves_force_and_moment():
    ef, em = pressure_conservation(n_elements=12, n_sub=4000)
    assert ef < 1e-9
    assert em < 1e-6          # midpoint-rule quadrature error of the reference integral


def test_pressure_mapping_uniform_closed_form():
    x = np.stack([np.linspace(0, 2, 9), np.zeros(9)], axis=1)
    F = sf.pressure_nodal_forces(x, p_left=3.0, p_right=1.0, p_end=2.0, thickness=0.1)
    Ftot, M0 = sf.resultant(x, F, about=(0.0, 0.0))
    # net transverse -(3 - 1) * 2 = -4 along +y; end pressure pushes back along -x
    np.testing.assert_allclose(Ftot, [-0.2, -4.0], atol=1e-13)
    assert M0 == pytest.approx(-4.0 * 1.0, abs=1e-12)


def test_sample_pressure_conservation():
    rng = np.random.default_rng(1)
    b = sf.Beam(direction=(0.3, 1.0), length=2.0, thickness=0.1, n_elements=7)
    x = b.X0 + 0.1 * rng.standard_normal(b.X0.shape)
    s = rng.uniform(0, b.length, 50)
    p = rng.uniform(-1, 3, 50)
    ds = rng.uniform(0.01, 0.05, 50)
    F = sf.sample_pressure_nodal_forces(x, b.s, "left", s, p, ds)
    # the same point forces, summed directly
    e = np.clip(np.searchsorted(b.s, s, side="right") - 1, 0, b.n_elements - 1)
    xi = (s - b.s[e]) / (b.s[e + 1] - b.s[e])
    d = x[e + 1] - x[e]
    n = np.stack([-d[:, 1], d[:, 0]], 1) / np.hypot(*d.T)[:, None]
    pts = x[e] + xi[:, None] * d
    f = -(p * ds)[:, None] * n
    Ftot, M = sf.resultant(x, F, about=(0.5, -1.0))
    np.testing.assert_allclose(Ftot, f.sum(0), rtol=1e-12, atol=1e-14)
    r = pts - np.array([0.5, -1.0])
    assert M == pytest.approx(np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]), rel=1e-12)


def _fd_element_stiffness(fun, x, theta_tip, h=1e-7):
    """-dF/du by central differences, gathered per element (ne, 6, 6)."""
    nn = x.shape[0]
    ndof = 3 * nn
    Kfd = np.zeros((ndof, ndof))
    for j in range(ndof):
        node, c = divmod(j, 3)
        for sgn in (1, -1):
            xx = x.copy()
            th = theta_tip
            if c < 2:
                xx[node, c] += sgn * h
            elif node == nn - 1:
                th = theta_tip + sgn * h
            Kfd[:, j] -= sgn * fun(xx, th) / (2 * h)
    return Kfd


def _assemble_dense(Ke, ndof):
    K = np.zeros((ndof, ndof))
    for e in range(Ke.shape[0]):
        K[3 * e:3 * e + 6, 3 * e:3 * e + 6] += Ke[e]
    return K


def test_pressure_load_stiffness_matches_finite_differences():
    rng = np.random.default_rng(0)
    nn = 6
    x = np.stack([np.linspace(0, 1, nn), 0.1 * rng.standard_normal(nn)], axis=1)
    pl, pr = rng.uniform(0, 2, nn), rng.uniform(0, 2, nn)
    def fun(xx, th):
        return sf.pressure_nodal_forces(xx, pl, pr, 1.5, 0.1, th)

    Ke = sf.pressure_load_stiffness(x, pl, pr, 1.5, 0.1, 0.3)
    K = _assemble_dense(Ke, 3 * nn)
    Kfd = _fd_element_stiffness(fun, x, 0.3)
    np.testing.assert_allclose(K, Kfd, atol=1e-6)
    assert np.max(np.abs(K)) > 0.1          # not trivially zero


def test_gravity_total_and_stiffness():
    b = sf.Beam(direction=(1, 1), length=2.0, thickness=0.1, density=500.0, n_elements=5)
    g = sf.Gravity((0.0, -9.81))
    x = b.X0 + 0.05 * np.random.default_rng(2).standard_normal(b.X0.shape)
    F = g.vector(0.0, b, x, np.zeros(b.n_nodes))
    Ftot, _ = sf.resultant(x, F)
    np.testing.assert_allclose(Ftot, [0.0, -9.81 * 500.0 * 0.1 * 2.0], rtol=1e-12)
    def fun(xx, th):
        return g.vector(0.0, b, xx, np.zeros(b.n_nodes))

    K = _assemble_dense(g.stiffness(0.0, b, x, None), b.ndof)
    np.testing.assert_allclose(K, _fd_element_stiffness(fun, x, 0.0), atol=1e-5)


def test_tip_force_ramp_and_follower_flag():
    b = sf.Beam(direction=(0, 1), length=1.0, thickness=0.1, n_elements=4)
    tf = sf.TipForce((2.0, 0.0), ramp_time=0.5)
    assert tf.vector(0.25, b, b.X0, None)[-3] == pytest.approx(1.0)
    assert tf.vector(1.0, b, b.X0, None)[-3] == pytest.approx(2.0)
    x = b.X0.copy()
    x[:, 0] += x[:, 1] ** 2          # bent geometry
    th = np.zeros(b.n_nodes)
    f_fol = sf.UniformPressure(1.0, "left").vector(0.0, b, x, th)
    f_dead = sf.UniformPressure(1.0, "left", follower=False).vector(0.0, b, x, th)
    np.testing.assert_allclose(f_dead.reshape(-1, 3)[:, 1], 0.0, atol=1e-15)
    assert np.abs(f_fol.reshape(-1, 3)[:, 1]).max() > 0.05
