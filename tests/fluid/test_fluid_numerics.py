"""Unit checks of the MPS models: kernel, neighbours, operators (eqs. 3-7), free surface
(eqs. 9-10), the PPE (eq. 8) and its solvers, the collision model."""
import numpy as np
import pytest

from fluid_mps import operators as ops
from fluid_mps import ppe
from fluid_mps.geometry import lattice_in_box, solid_layers
from fluid_mps.kernel import lattice_reference, weight_np
from fluid_mps.neighbors import CellGrid, neighbour_table

L0 = 0.01
RE = 2.1 * L0


def _table(pos, re=RE, width=32):
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, re)
    return neighbour_table(pos, grid, re, width)


def test_kernel_is_the_mlparticle_sjtu_kernel():
    r = np.array([0.1, 0.5, 1.0, 2.0, 2.1, 3.0]) * L0
    w = weight_np(r, RE)
    expected = np.where(r < RE, RE / (0.85 * r + 0.15 * RE) - 1.0, 0.0)  # kernel of docs/method.md
    np.testing.assert_allclose(w, expected, rtol=1e-14, atol=0)
    assert w[-1] == 0.0 and w[-2] == 0.0
    assert weight_np(0.0, RE) == pytest.approx(1.0 / 0.15 - 1.0)  # finite at r = 0


def test_lattice_reference_values_at_re_2_1():
    ref = lattice_reference(L0, RE, 2)
    assert ref.n0 == pytest.approx(4.916, abs=2e-3)
    assert ref.lam / L0**2 == pytest.approx(1.416, abs=2e-3)
    # lambda is the kernel-weighted mean of r^2 (eq. 6) over the lattice neighbours
    ax = np.arange(-5, 6) * L0
    pts = np.stack(np.meshgrid(ax, ax), axis=-1).reshape(-1, 2)  # the lattice through 0
    r = np.linalg.norm(pts, axis=1)
    assert np.isclose(r, 0).sum() == 1
    w = weight_np(r[r > 0], RE)
    assert ref.n0 == pytest.approx(w.sum(), rel=1e-12)
    assert ref.lam == pytest.approx((w * r[r > 0] ** 2).sum() / w.sum(), rel=1e-12)


def test_solid_layers_cover_the_influence_radius():
    assert solid_layers(2.1) == 3
    assert solid_layers(3.0) == 3
    assert solid_layers(3.1) == 4


def test_neighbour_table_matches_brute_force():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 0.2, size=(600, 2))
    nbr, count, _ = _table(pos, width=8)  # too narrow on purpose: the table must grow
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    for i in range(len(pos)):
        brute = set(np.flatnonzero((d[i] < RE) & (np.arange(len(pos)) != i)))
        assert set(nbr[i, : count[i]]) == brute


def test_operators_are_exact_on_the_lattice():
    from mpsfem.verify import case_operators

    rows = case_operators()
    failed = [r for r in rows if not r["pass"]]
    assert not failed, failed


def test_free_surface_marks_the_outer_layer_of_a_block_only():
    pos = lattice_in_box([0, 0], [0.2, 0.2], L0)
    ref = lattice_reference(L0, RE, 2)
    nbr, count, _ = _table(pos)
    kind = np.zeros(len(pos), np.int8)
    nd, fmag = ops.density_and_asymmetry(pos, nbr, count, RE, ref.n0)
    surf = ops.free_surface(kind, nd, fmag, ref.n0, ref.f0, 0.9, 0.97, 0.8)
    edge = np.any(np.isclose(pos, 0.0) | np.isclose(pos, 0.2), axis=1)
    deep = np.all((pos > 0.025) & (pos < 0.175), axis=1)
    assert surf[edge].all()
    assert not surf[deep].any()


def _block_system():
    """PPE of a still block of water on a wall with a sinusoidal divergence source."""
    pos = lattice_in_box([0, 0], [0.3, 0.2], L0)
    kind = np.zeros(len(pos), np.int8)
    kind[pos[:, 1] < 0.5 * L0] = ops.WALL
    ref = lattice_reference(L0, RE, 2)
    nbr, count, _ = _table(pos)
    nd, fmag = ops.density_and_asymmetry(pos, nbr, count, RE, ref.n0)
    surf = ops.free_surface(kind, nd, fmag, ref.n0, ref.f0, 0.9, 0.97, 0.8)
    div = np.sin(20 * pos[:, 0]) * np.cos(15 * pos[:, 1])
    sysm = ppe.build_system(pos, kind, surf, nbr, count, RE, len(pos), div, nd, ref.n0, ref.lam,
                            1000.0, 1e-3, 0.01, 0.0)
    return sysm, ref


def test_ppe_matrix_is_symmetric_with_identity_rows_for_surface_particles():
    (indptr, indices, data, b, active), _ = _block_system()
    import scipy.sparse as sp

    A = sp.csr_matrix((data, indices, indptr))
    assert abs(A - A.T).max() < 1e-12
    inactive = np.flatnonzero(~active)
    assert len(inactive) > 0
    np.testing.assert_array_equal(A[inactive][:, inactive].diagonal(), 1.0)
    assert np.all(b[inactive] == 0.0)


@pytest.mark.parametrize("method", ["amg", "pyamg", "ic0", "jacobi"])
def test_iterative_ppe_solvers_agree_with_the_direct_solve(method):
    if method == "pyamg":
        pytest.importorskip("pyamg")
    (indptr, indices, data, b, _), _ = _block_system()
    x_ref, _, _ = ppe.PPESolver("direct").solve(indptr, indices, data, b, None)
    x, it, res = ppe.PPESolver(method, tol=1e-10).solve(indptr, indices, data, b, None)
    assert res < 1e-9
    assert np.max(np.abs(x - x_ref)) <= 1e-7 * np.max(np.abs(x_ref))
    assert it > 0


def test_warm_start_needs_fewer_iterations():
    (indptr, indices, data, b, _), _ = _block_system()
    s = ppe.PPESolver("jacobi", tol=1e-8)
    x, it_cold, _ = s.solve(indptr, indices, data, b, None)
    _, it_warm, _ = s.solve(indptr, indices, data, 1.01 * b, x)
    assert it_warm < it_cold


def test_mixed_source_limits():
    """gamma = 0: pure divergence source; gamma = 1: pure number-density source (eq. 8)."""
    div = np.array([0.5, -1.0])
    nd = np.array([5.0, 4.8])
    act = np.array([True, True])
    n0, rho, dt, scale = 4.916, 1000.0, 1e-3, 2.0
    b0 = ppe.mixed_source(div, nd, act, n0, rho, dt, 0.0, scale)
    np.testing.assert_allclose(b0, -scale * rho / dt * div)
    b1 = ppe.mixed_source(div, nd, act, n0, rho, dt, 1.0, scale)
    np.testing.assert_allclose(b1, scale * rho / dt**2 * (nd - n0) / n0)


def test_collision_conserves_momentum_and_applies_restitution():
    pos = np.array([[0.0, 0.0], [0.8 * L0, 0.0]])
    vel = np.array([[1.0, 0.3], [-1.0, 0.3]])
    kind = np.zeros(2, np.int8)
    nbr, count, _ = _table(pos)
    p0 = vel.sum(axis=0).copy()
    hits = ops.collision(pos, vel, nbr, count, kind, 0.85 * L0, 0.2, 1e-4, np.zeros(0, bool))
    assert hits == 2
    np.testing.assert_allclose(vel.sum(axis=0), p0, atol=1e-14)
    # normal relative velocity reversed and scaled by the restitution coefficient
    assert vel[0, 0] - vel[1, 0] == pytest.approx(-0.2 * 2.0)
    np.testing.assert_allclose(vel[:, 1], 0.3)
