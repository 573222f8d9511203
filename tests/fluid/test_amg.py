"""The numba smoothed-aggregation AMG (fluid_mps/amg.py) against scipy."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fluid_mps import amg, amg_cycle


def poisson2d(n, shift=0.0, identity_rows=()):
    """5-point Laplacian on an n x n grid (Dirichlet), plus shift on the diagonal.

    Rows in ``identity_rows`` are replaced by identity rows (and their columns dropped),
    as the PPE does for free-surface particles.
    """
    main = sp.diags([4.0 + shift] * (n * n))
    e = np.ones(n * n)
    off = e.copy()
    off[n - 1::n] = 0.0
    A = (main - sp.diags(off[:-1], 1) - sp.diags(off[:-1], -1) - sp.diags(e[:-n], n) - sp.diags(e[:-n], -n)).tolil()
    for i in identity_rows:
        A[i, :] = 0.0
        A[:, i] = 0.0
        A[i, i] = 1.0
    A = A.tocsr()
    A.sort_indices()
    return A


def as_arrays(A):
    return A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data.astype(float)


def test_matmat_and_transpose_match_scipy():
    rng = np.random.default_rng(1)
    A = sp.random(40, 30, density=0.2, random_state=2, format="csr")
    B = sp.random(30, 25, density=0.2, random_state=3, format="csr")
    cp, ci, cd = amg.csr_matmat(*as_arrays(A), *as_arrays(B), 25)
    C = sp.csr_matrix((cd, ci, cp), shape=(40, 25))
    assert abs(C - A @ B).max() < 1e-14
    tp, ti, td = amg.csr_transpose(*as_arrays(A), 30)
    T = sp.csr_matrix((td, ti, tp), shape=(30, 40))
    assert abs(T - A.T).max() == 0.0
    x = rng.standard_normal(30)
    y = np.empty(40)
    amg.csr_matvec(*as_arrays(A), x, y)
    assert np.allclose(y, A @ x, rtol=1e-14, atol=1e-14)


def test_aggregation_covers_every_connected_node_and_skips_identity_rows():
    iso = [5, 77, 300]
    A = poisson2d(30, identity_rows=iso)
    agg, na = amg.aggregate(*as_arrays(A)[:2])
    assert set(np.flatnonzero(agg < 0)) == set(iso)
    assert 0 < na < A.shape[0] / 3  # aggregates of a few nodes each on a 2D grid
    assert np.array_equal(np.unique(agg[agg >= 0]), np.arange(na))


def test_spectral_radius_of_jacobi_scaled_matrix():
    A = poisson2d(40, shift=0.01)
    d = A.diagonal()
    S = sp.diags(d ** -0.5) @ A @ sp.diags(d ** -0.5)
    exact = spla.eigsh(S, k=1, which="LA", return_eigenvectors=False)[0]
    est = amg.spectral_radius(*as_arrays(A))
    assert est <= exact * (1 + 1e-12)
    assert est > 0.97 * exact


@pytest.mark.parametrize("n, shift", [(60, 0.0), (90, 1e-3)])
def test_amg_cg_solves_poisson_fast_and_exactly(n, shift):
    A = poisson2d(n, shift, identity_rows=range(0, n * n, 97))
    ip, ii, dd = as_arrays(A)
    H = amg.Hierarchy(ip, ii, dd, max_coarse=100)
    assert H.levels >= 3 and H.sizes[-1] <= 100
    assert H.operator_complexity < 1.6
    b = np.sin(np.arange(n * n) * 0.37)
    x = np.zeros(n * n)
    it, res = H.solve(ip, ii, dd, b, x, 1e-10, 200)
    assert res <= 1e-10
    assert it <= 25  # plain CG needs hundreds here
    exact = spla.spsolve(A.tocsc(), b)
    assert np.abs(x - exact).max() <= 1e-7 * np.abs(exact).max()
    true_res = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    assert true_res < 1e-9


def test_stale_hierarchy_still_solves_a_changed_matrix_and_refresh_restores_it():
    n = 70
    A0 = poisson2d(n, 1e-3)
    A1 = poisson2d(n, 1e-3, identity_rows=range(0, n * n, 13))  # rows switch to free surface
    H = amg.Hierarchy(*as_arrays(A0))
    b = np.cos(np.arange(n * n) * 0.11)
    x = np.zeros(n * n)
    it_stale, res = H.solve(*as_arrays(A1), b, x, 1e-9, 300)
    assert res <= 1e-9
    assert np.linalg.norm(b - A1 @ x) / np.linalg.norm(b) < 1e-8
    H.refresh(*as_arrays(A1))
    x = np.zeros(n * n)
    it_fresh, res = H.solve(*as_arrays(A1), b, x, 1e-9, 300)
    assert res <= 1e-9 and it_fresh <= it_stale


def test_build_is_deterministic():
    A = poisson2d(50, 1e-3)
    H1 = amg.Hierarchy(*as_arrays(A))
    H2 = amg.Hierarchy(*as_arrays(A))
    for (p1, i1, d1), (p2, i2, d2) in zip(H1.P, H2.P):
        assert np.array_equal(p1, p2) and np.array_equal(i1, i2) and np.array_equal(d1, d2)


def test_fused_fine_smoothing_gives_the_same_residual_and_solve():
    """The one-pass fine pre-smoothing with its residual (fused_fine, the 3D PPE's) is the V-cycle of the
    separate passes but for rounding: the same sweep, a residual equal to b - A x to round-off, and CG
    converging in the same iterations to the same solution within its tolerance."""
    A = poisson2d(40, shift=0.01, identity_rows=(0, 7, 333, 1599))
    ip, ii, dd = as_arrays(A)
    rng = np.random.default_rng(4)
    b = rng.standard_normal(A.shape[0])
    b[[0, 7, 333, 1599]] = 0.0
    u, ui = ip.astype(np.uint32), ii.astype(np.uint32)
    dinv = 1.0 / A.diagonal()
    x1 = np.zeros_like(b)
    amg_cycle._gauss_seidel(u, ui, dd, dinv, b, x1, 0, True)
    x2, res = np.zeros_like(b), np.zeros_like(b)
    amg_cycle._smooth_from_zero(u, ui, dd, dinv, b, x2, res, 0)
    np.testing.assert_array_equal(x2, x1)
    np.testing.assert_allclose(res, b - A @ x1, rtol=0, atol=1e-12 * np.abs(b).max())
    H = amg.Hierarchy(ip, ii, dd, max_coarse=100)
    xa, xb = np.zeros_like(b), np.zeros_like(b)
    ita, resa = H.solve(ip, ii, dd, b, xa, 1e-10, 200)
    itb, resb = H.solve(ip, ii, dd, b, xb, 1e-10, 200, fused_fine=True)
    assert ita == itb and resa <= 1e-10 and resb <= 1e-10
    assert np.abs(xa - xb).max() <= 1e-8 * np.abs(xa).max()


def test_coarse_factor_solves_like_lapack_and_falls_back_when_singular():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(120, 120))
    A = A @ A.T + 120 * np.eye(120)
    c, ok = amg.coarse_factor(A)
    assert ok and c.shape == (120, 121)
    b, x = rng.normal(size=130), np.zeros(130)
    amg_cycle._coarse_solve(c, b, x, 10, 120)  # at an offset, as in the stacked level arrays
    np.testing.assert_allclose(x[10:], np.linalg.solve(A, b[10:]), rtol=1e-12, atol=1e-12)
    assert not amg.coarse_factor(np.array([[1.0, 2.0], [2.0, 4.0]]))[1]


_BITS = """
import hashlib, sys
import numpy as np
sys.path.insert(0, {root!r})
from tests.fluid.test_amg import as_arrays, poisson2d
from fluid_mps import amg, amg_cycle
ip, ii, dd = as_arrays(poisson2d(40, shift=0.01))
H = amg.Hierarchy(ip, ii, dd, max_coarse=300)
b = np.sin(np.arange(ip.size - 1) * 0.37)
x = np.zeros_like(b)
H.solve(ip, ii, dd, b, x, 1e-10, 200)
print(H.sizes[-1], hashlib.md5(x.tobytes()).hexdigest())
"""


def test_amg_solution_has_the_same_bits_for_any_number_of_blas_threads():
    """LAPACK's inverse of the coarsest matrix (up to 300 unknowns) rounded differently with 1 and 2
    OpenBLAS threads, so a run in one process (2 threads) and in three (peers at 1) drifted apart."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", _BITS.format(root=root)], env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.split())
    assert int(out[0][0]) >= 150  # a coarse level large enough for threaded LAPACK to differ
    assert out[0] == out[1]
