"""The plate's membrane (structure_fem/membrane.py): plane stress with incompatible modes, verified
against exact linear fields, beam theory in the plane and the axial vibration of a bar."""
import math

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.membrane import q4_membrane_matrices

A, B, H, E = 2.0, 0.2, 0.01, 1.0e9


def _membrane(nx, ny, nu=0.0, clamped=("x0",), density=1000.0, rayleigh=(0.0, 0.0)):
    return sf.Membrane(sf.Plate(a=A, b=B, thickness=H, E=E, nu=nu, density=density, nx=nx, ny=ny,
                                clamped=clamped, rayleigh=rayleigh))


def test_a_linear_field_is_in_equilibrium_inside_and_its_energy_is_exact():
    """Patch test: under u = (2x - y + 1, x/2 + 3y) the interior nodes carry no force, and the strain
    energy is 1/2 eps^T D_m eps times the area (M1-M2)."""
    m = _membrane(6, 4, nu=0.3, clamped=())
    x, y = m.nodes[:, 0], m.nodes[:, 1]
    u = np.column_stack([2 * x - y + 1.0, 0.5 * x + 3.0 * y]).ravel()
    f = (m.K @ u).reshape(-1, 2)
    inner = (x > 1e-9) & (x < A - 1e-9) & (y > 1e-9) & (y < B - 1e-9)
    assert np.abs(f[inner]).max() < 1e-9 * np.abs(f).max()
    eps = np.array([2.0, 3.0, -1.0 + 0.5])
    nu = 0.3
    Dm = E * H / (1 - nu ** 2) * np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])
    assert m.strain_energy(u) == pytest.approx(0.5 * eps @ Dm @ eps * A * B, rel=1e-12)
    # a rigid motion costs nothing
    rigid = np.column_stack([0.3 - 0.1 * y, -0.2 + 0.1 * x]).ravel()
    assert abs(m.strain_energy(rigid)) < 1e-12 * m.strain_energy(u)


@pytest.mark.parametrize("nx, ny", [(10, 1), (40, 4)])
def test_pure_bending_in_the_plane_is_exact(nx, ny):
    """A cantilever (nu = 0, clamped at x = 0) under an end couple M in its plane: the elasticity solution
    is the beam's, v(a) = M a^2 / (2 E I), I = h b^3 / 12, and the incompatible modes reproduce it."""
    m = _membrane(nx, ny)
    I_b, M0 = H * B ** 3 / 12.0, 3.0
    u = m.solve_static(m.edge_traction("x1", lambda x, y: (-M0 * (y - B / 2) / I_b * H, 0.0)))
    v_tip = m.displacement_at(u, [[A, B / 2]])[0, 1]
    assert v_tip == pytest.approx(M0 * A ** 2 / (2.0 * E * I_b), rel=1e-9)


@pytest.mark.parametrize("nx, ny, tol", [(10, 1, 0.005), (40, 4, 0.001)])
def test_end_shear_against_timoshenko(nx, ny, tol):
    """End shear P on a slender cantilever (a/b = 10, nu = 0): tip v within tol of Timoshenko's
    P a^3 / (3 E I) + P a / (k G A_s), k = 5/6 (measured 0.35 % and 0.04 % low)."""
    m = _membrane(nx, ny)
    edge = m.plate.edge_nodes("x1")
    F = np.zeros(m.ndof)
    F[2 * edge + 1] = 1.0 / len(edge)
    u = m.solve_static(F)
    I_b, G = H * B ** 3 / 12.0, E / 2.0
    timoshenko = A ** 3 / (3.0 * E * I_b) + A / (5.0 / 6.0 * G * B * H)
    assert u[2 * edge + 1].mean() == pytest.approx(timoshenko, rel=tol)


def test_axial_frequency_of_a_clamped_free_bar():
    """In-plane modes of a strip clamped at x = 0 (nu = 0): the first axial one is sqrt(E/rho) / (4 a)
    within 0.2 % on 40 elements (the first in-plane bending mode comes lower, near the beam's)."""
    rho = 7800.0
    m = _membrane(40, 2, density=rho)
    f, V = m.natural_frequencies(6)
    u_share = [np.linalg.norm(V[0::2, j]) ** 2 / np.linalg.norm(V[:, j]) ** 2 for j in range(len(f))]
    axial = f[int(np.argmax(u_share))]                      # the mode moving along x
    assert axial == pytest.approx(math.sqrt(E / rho) / (4.0 * A), rel=2e-3)
    beam = 1.875104 ** 2 / (2 * math.pi) * math.sqrt(E * H * B ** 3 / 12.0 / (rho * H * B * A ** 4))
    assert f[0] == pytest.approx(beam, rel=0.01)            # in-plane bending, Euler-Bernoulli (a/b = 10)


def test_point_loads_keep_resultant_and_moment_and_the_solver_steps_a_membrane():
    """point_load keeps the force and its moment about the normal; PlateSolver steps a Membrane to its
    static solution under a held load (critically damped in mode 1), and M, K are symmetric."""
    m = _membrane(8, 2, nu=0.3, density=2000.0)
    xy = np.array([[0.3, 0.05], [1.7, 0.15], [1.1, 0.02]])
    f = np.array([[1.0, -2.0], [0.5, 0.25], [-0.75, 1.5]])
    F = m.point_load(xy, f).reshape(-1, 2)
    assert np.allclose(F.sum(axis=0), f.sum(axis=0), rtol=1e-13)
    def mom(p, q):
        return np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0])

    assert mom(m.nodes, F) == pytest.approx(mom(xy, f), rel=1e-12)
    assert abs(m.K - m.K.T).max() < 1e-9 * abs(m.K).max() and abs(m.M - m.M.T).max() == 0.0
    Ke, Me = q4_membrane_matrices(m.nodes[m.elements][:1], E, 0.3, H, 2000.0)
    assert Me[0].sum() == pytest.approx(2000.0 * H * (A / 8) * (B / 2) * 2, rel=1e-12)   # mass, both directions
    w1 = 2.0 * math.pi * m.natural_frequencies(1)[0][0]
    md = sf.Membrane(sf.Plate(a=A, b=B, thickness=H, E=E, nu=0.3, density=2000.0, nx=8, ny=2,
                              rayleigh=(2.0 * w1, 0.0)))
    s = sf.PlateSolver(md)
    load = md.point_load(xy, f)
    for _ in range(400):
        s.advance(2.0 * math.pi / w1 / 40.0, load)
    u_static = md.solve_static(load)
    # after 10 periods of mode 1 (the faster modes, less damped by alpha1 alone, leave about 0.06 %)
    assert np.abs(s.state().u - u_static).max() < 2e-3 * np.abs(u_static).max()
