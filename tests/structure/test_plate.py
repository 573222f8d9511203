"""Verification of the Mindlin-Reissner plate (MITC4) against plate and beam theory."""
import math

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.errors import StructureInputError

ALL_EDGES = ("x0", "x1", "y0", "y1")


def strip(nx, ny, nu=0.0, a=1.0, b=0.1, h=0.01, **kw):
    return sf.Plate(a=a, b=b, thickness=h, E=1.0e9, nu=nu, density=1000.0, nx=nx, ny=ny,
                    clamped=("x0",), **kw)


def tip_deflection(p, u):
    return float(np.mean(u[3 * p.edge_nodes("x1")]))


# ---------------------------------------------------------------------------- statics
@pytest.mark.parametrize("nx, ny", [(4, 1), (16, 2), (32, 4)])
def test_cantilever_strip_uniform_load_nu0(nx, ny):
    """nu = 0: the strip bends as a beam, w_tip = q a^4 / (8 E I / b) (Euler-Bernoulli), plus the
    Timoshenko shear deflection q a^2 / (2 k G h) that a Mindlin plate carries."""
    p = strip(nx, ny, b=0.2)
    q = 1.0
    w = tip_deflection(p, p.solve_static(p.pressure_load(q)))
    EI_b = p.E * p.thickness**3 / 12.0
    w_eb = q * p.a**4 / (8.0 * EI_b)
    assert w == pytest.approx(w_eb, rel=0.01)
    w_timo = w_eb + q * p.a**2 / (2.0 * 5.0 / 6.0 * p.E / 2.0 * p.thickness)
    assert w == pytest.approx(w_timo, rel=1e-5)
    # no twist, no spurious transverse bending: w is the same across the width
    u = p.solve_static(p.pressure_load(q))
    tip = p.edge_nodes("x1")
    assert np.ptp(u[3 * tip]) <= 1e-9 * abs(w)
    # right-handed rotations: theta_y = -w_x = -q a^3 / (6 E I / b) at the tip (O(1/nx^2)), theta_x = 0
    np.testing.assert_allclose(u[3 * tip + 2], -q * p.a**3 / (6.0 * EI_b), rtol=1.0 / nx**2)
    assert np.all(np.abs(u[3 * tip + 1]) <= 1e-9 * abs(u[3 * tip + 2]).max())


def test_cantilever_strip_nu03_between_beam_values():
    """With nu > 0 the free side edges let the strip bend anticlastically: the tip deflection lies
    between the beam values with E (narrow) and E/(1 - nu^2) (wide, cylindrical bending)."""
    p = strip(32, 8, nu=0.3, b=0.3)
    w = tip_deflection(p, p.solve_static(p.pressure_load(1.0)))
    w_narrow = p.a**4 / (8.0 * p.E * p.thickness**3 / 12.0)
    w_wide = (1.0 - p.nu**2) * w_narrow
    assert w_wide < w < w_narrow


@pytest.mark.parametrize("n, tol", [(16, 0.01), (32, 0.006)])
def test_clamped_square_plate_centre_deflection(n, tol):
    """Timoshenko & Woinowsky-Krieger (1959, Theory of Plates and Shells, table 35): the centre
    deflection of a clamped square thin plate under uniform load is 0.00126 q a^4 / D (nu = 0.3)."""
    p = sf.Plate(a=1.0, b=1.0, thickness=0.001, E=1.0e9, nu=0.3, nx=n, ny=n, clamped=ALL_EDGES)
    u = p.solve_static(p.pressure_load(1.0))
    w = p.deflection_at(u, [[0.5, 0.5]])[0]
    assert w * p.D == pytest.approx(0.00126, rel=tol)


def test_clamped_square_plate_converges():
    """The error against the series value 0.00126532 q a^4/D (Taylor & Govindjee 2004, Commun. Numer.
    Meth. Eng. 20:757) falls by about 4 per mesh halving (bilinear elements, O(h^2))."""
    err = []
    for n in (8, 16, 32):
        p = sf.Plate(a=1.0, b=1.0, thickness=0.001, E=1.0e9, nu=0.3, nx=n, ny=n, clamped=ALL_EDGES)
        w = p.deflection_at(p.solve_static(p.pressure_load(1.0)), [[0.5, 0.5]])[0]
        err.append(abs(w * p.D / 0.00126532 - 1.0))
    assert err[2] < 1e-3
    assert err[0] / err[1] > 3.0 and err[1] / err[2] > 3.0


def test_simply_supported_square_plate_navier():
    """Navier's series (Timoshenko & Woinowsky-Krieger 1959, table 8): 0.00406 q a^4 / D at the centre."""
    p = sf.Plate(a=1.0, b=1.0, thickness=0.001, E=1.0e9, nu=0.3, nx=16, ny=16, clamped=(),
                 simply_supported=ALL_EDGES)
    w = p.deflection_at(p.solve_static(p.pressure_load(1.0)), [[0.5, 0.5]])[0]
    assert w * p.D == pytest.approx(0.00406, rel=0.01)


def test_mitc4_is_free_of_shear_locking():
    """Thinning the clamped plate by 100x changes w D / (q a^4) by the shear part only (no locking)."""
    out = []
    for h in (1e-2, 1e-4):
        p = sf.Plate(a=1.0, b=1.0, thickness=h, E=1.0e9, nu=0.3, nx=8, ny=8, clamped=ALL_EDGES)
        out.append(p.deflection_at(p.solve_static(p.pressure_load(1.0)), [[0.5, 0.5]])[0] * p.D)
    assert out[1] == pytest.approx(out[0], rel=0.01)


# ---------------------------------------------------------------------------- operators
def test_free_plate_has_exactly_three_rigid_modes():
    """A free MITC4 plate: three zero-energy modes (w = 1, x, y), no spurious ones."""
    p = sf.Plate(a=1.0, b=0.8, thickness=0.02, nx=4, ny=3, clamped=())
    f, _ = p.natural_frequencies(4, method="dense")
    assert np.all((f[:3] / f[3]) ** 2 < 1e-8)            # omega^2 at round-off of the largest
    assert f[3] > 0.1


def test_mass_load_and_point_load_resultants():
    p = sf.Plate(a=2.0, b=0.5, thickness=0.03, density=2700.0, nx=6, ny=3)
    ones = np.zeros(p.ndof)
    ones[0::3] = 1.0
    assert p.kinetic_energy(ones) * 2 == pytest.approx(p.mass, rel=1e-12)
    F = p.pressure_load(3.0)
    assert F[0::3].sum() == pytest.approx(3.0 * p.a * p.b, rel=1e-12)
    assert np.all(F[1::3] == 0.0) and np.all(F[2::3] == 0.0)
    rng = np.random.default_rng(1)
    xy = rng.uniform([0, 0], [p.a, p.b], size=(50, 2))
    fz = rng.normal(size=50)
    Fp = p.point_load(xy, fz)
    x, y = p.nodes[:, 0], p.nodes[:, 1]
    np.testing.assert_allclose([Fp[0::3].sum(), Fp[0::3] @ x, Fp[0::3] @ y],
                               [fz.sum(), fz @ xy[:, 0], fz @ xy[:, 1]], rtol=1e-12, atol=1e-12)
    # bilinear fields are interpolated exactly
    u = np.zeros(p.ndof)
    u[0::3] = 1.0 + 2.0 * x - 3.0 * y + 0.5 * x * y
    np.testing.assert_allclose(p.deflection_at(u, xy), 1 + 2 * xy[:, 0] - 3 * xy[:, 1] + 0.5 * xy.prod(1))
    Fn = p.nodal_forces([0, 0, 5], fz=2.0, my=1.0)
    assert Fn[0] == 4.0 and Fn[2] == 2.0 and Fn[15] == 2.0 and Fn[17] == 1.0


# ---------------------------------------------------------------------------- modes
def test_cantilever_strip_frequencies_nu0_match_euler_bernoulli():
    """nu = 0: bending modes of the strip are beam modes, f_n = (beta_n a)^2 / (2 pi a^2) sqrt(EI/(rho A))
    with beta_n a = 1.875104, 4.694091 (Blevins 1979, table 8-1); the torsion mode is skipped."""
    p = strip(20, 2)
    f, phi = p.natural_frequencies(4)
    bending = [k for k in range(4) if np.ptp(phi[0::3, k][p.edge_nodes("x1")]) < 1e-6 * np.abs(phi[0::3, k]).max()]
    EI, rhoA = p.E * p.b * p.thickness**3 / 12.0, p.density * p.b * p.thickness
    f_eb = np.array([1.875104, 4.694091]) ** 2 / (2 * math.pi * p.a**2) * math.sqrt(EI / rhoA)
    np.testing.assert_allclose(f[bending[:2]], f_eb, rtol=0.01)
    np.testing.assert_allclose(phi.T @ (p.M @ phi), np.eye(4), atol=1e-8)


def test_cantilever_square_plate_leissa():
    """Leissa (1969, Vibration of Plates, NASA SP-160, table 4.51; nu = 0.3): CFFF square plate,
    lambda = omega a^2 sqrt(rho h / D) = 3.492, 8.525, 21.43 (modes 1-3).  Those are Ritz values (upper
    bounds); the mesh converges to about 0.6 % below (3.4704 at 64 x 64), within the 1 % asked."""
    p = sf.Plate(a=1.0, b=1.0, thickness=0.01, E=1.0e9, nu=0.3, density=1000.0, nx=32, ny=32, clamped=("x0",))
    f, _ = p.natural_frequencies(3, method="sparse")
    lam = 2 * math.pi * f * p.a**2 * math.sqrt(p.density * p.thickness / p.D)
    np.testing.assert_allclose(lam, [3.492, 8.525, 21.43], rtol=0.01)


def test_dense_and_sparse_eigensolvers_agree():
    p = strip(12, 2, nu=0.3)
    fd, pd = p.natural_frequencies(3, method="dense")
    fs, ps = p.natural_frequencies(3, method="sparse")
    np.testing.assert_allclose(fs, fd, rtol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(pd * (p.M @ ps), axis=0)), 1.0, rtol=1e-6)


# ---------------------------------------------------------------------------- dynamics
def _free_vibration(p, n_per_period=100, periods=5):
    f, phi = p.natural_frequencies(1)
    T = 1.0 / f[0]
    s = sf.PlateSolver(p)
    mode = phi[:, 0] / np.abs(phi[0::3, 0]).max()
    s.set_initial(u=1e-3 * mode)
    dt = T / n_per_period
    tip = 3 * p.edge_nodes("x1")[0]
    t, w, q, e = [0.0], [s.u[tip]], [phi[:, 0] @ (p.M @ s.u)], [s.total_energy()]
    for _ in range(n_per_period * periods):
        s.advance(dt)
        t.append(s.time)
        w.append(s.u[tip])
        q.append(phi[:, 0] @ (p.M @ s.u))
        e.append(s.total_energy())
    return f[0], np.array(t), np.array(w), np.array(q), np.array(e)


def test_newmark_free_vibration_period_and_energy():
    p = strip(20, 2)
    f1, t, w, _, e = _free_vibration(p)
    down = np.flatnonzero((w[:-1] > 0) & (w[1:] <= 0))
    tc = t[down] + (t[down + 1] - t[down]) * w[down] / (w[down] - w[down + 1])
    T = float(np.mean(np.diff(tc)))
    assert T * f1 == pytest.approx(1.0, rel=0.01)
    # average acceleration: period elongation (omega dt)^2 / 12 (Hughes 1987, sec. 9.3)
    assert T * f1 - 1.0 == pytest.approx((2 * math.pi / 100) ** 2 / 12, rel=0.02)
    EI, rhoA = p.E * p.b * p.thickness**3 / 12.0, p.density * p.b * p.thickness
    assert f1 == pytest.approx(1.875104**2 / (2 * math.pi * p.a**2) * math.sqrt(EI / rhoA), rel=0.01)
    np.testing.assert_allclose(e, e[0], rtol=1e-7)


def test_newmark_rayleigh_damping_decay():
    """Rayleigh damping keeps the first mode a mode; its amplitude decays as exp(-zeta omega t),
    zeta = alpha1/(2 omega) + alpha2 omega/2."""
    p0 = strip(20, 2)
    omega = 2 * math.pi * p0.natural_frequencies(1)[0][0]
    a1, a2 = 0.02 * omega, 0.02 / omega                 # zeta = 0.01 + 0.01
    p = strip(20, 2, rayleigh=(a1, a2))
    zeta = p.damping_ratio(omega)
    assert zeta == pytest.approx(0.02)
    _, t, _, q, e = _free_vibration(p, periods=6)
    assert np.all(np.diff(e) <= 1e-12 * e[0])           # damping only takes energy out
    peaks = [k for k in range(1, len(q) - 1) if q[k] >= q[k - 1] and q[k] > q[k + 1]]
    tp, qp = [], []
    for k in peaks:                                      # parabola through the three samples
        y0, y1, y2 = q[k - 1], q[k], q[k + 1]
        d = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        tp.append(t[k] + d * (t[1] - t[0]))
        qp.append(y1 - 0.25 * (y0 - y2) * d)
    slope = np.polyfit(tp, np.log(qp), 1)[0]
    zeta_d = math.sqrt(1 - zeta**2)                      # omega_d = omega sqrt(1 - zeta^2)
    assert -slope / omega == pytest.approx(zeta, rel=0.02)
    assert zeta_d > 0.99


def test_generalized_alpha_and_state_roundtrip():
    p = strip(8, 1)
    s = sf.PlateSolver(p, scheme="generalized-alpha", rho_inf=0.5)
    F = p.pressure_load(1.0)
    s.set_initial(load=F)
    for _ in range(5):
        s.advance(1e-3, F)
    snap = s.state()
    s.advance(1e-3, F)
    u6 = s.u
    s.set_state(snap)
    s.advance(1e-3, F)
    np.testing.assert_array_equal(s.u, u6)
    assert s.step_count == 6


def test_static_load_reached_by_damped_dynamics():
    """A heavily damped plate under a constant load settles at the static solution."""
    p = strip(8, 1, rayleigh=(20.0, 1e-3))               # about critical for the first mode
    F = p.pressure_load(2.0)
    s = sf.PlateSolver(p)
    for _ in range(400):
        s.advance(0.01, F)
    u_s = p.solve_static(F)
    np.testing.assert_allclose(s.u, u_s, rtol=0, atol=1e-6 * np.abs(u_s).max())


# ---------------------------------------------------------------------------- input errors
@pytest.mark.parametrize("kw, key", [
    ({"clamped": ("x2",)}, "clamped"),
    ({"nu": 0.5}, "nu"),
    ({"nx": 0}, "nx"),
    ({"thickness": -1.0}, "thickness"),
    ({"rayleigh": (1.0, -1.0)}, "rayleigh.alpha2"),
    ({"clamped": ("x0",), "simply_supported": ("x0",)}, "simply_supported"),
])
def test_bad_input_names_the_key(kw, key):
    with pytest.raises(StructureInputError) as exc:
        sf.Plate(**kw)
    assert exc.value.key == key


def test_bad_loads_name_the_key():
    p = sf.Plate(nx=2, ny=2)
    with pytest.raises(StructureInputError, match="'load'"):
        p.solve_static(np.zeros(5))
    with pytest.raises(StructureInputError, match="'pressure'"):
        p.pressure_load([1.0, 2.0])
    with pytest.raises(StructureInputError, match="'points'"):
        p.point_load([[2.0, 0.5]], 1.0)
    with pytest.raises(StructureInputError, match="'dt'"):
        sf.PlateSolver(p).advance(-1.0)


def test_plate_verification_cases_pass():
    from structure_fem.plate_verification import cases
    rows = cases()
    assert len(rows) == 15            # 10 of the plate, 5 of its membrane
    assert all(r["pass"] for r in rows), [r for r in rows if not r["pass"]]


def test_face_motion_and_face_load_are_adjoint():
    """Face kinematics of a rigid rotation, and work equivalence of the face loads (conservative transfer)."""
    p = sf.Plate(a=1.5, b=0.6, thickness=0.05, nx=5, ny=3, clamped=())
    rng = np.random.default_rng(3)
    xy = rng.uniform([0, 0], [p.a, p.b], size=(40, 2))
    th = 1e-3                                            # small rigid rotation about +x: w = y th
    u = np.zeros(p.ndof)
    u[0::3] = p.nodes[:, 1] * th
    u[1::3] = th
    top = p.face_motion(u, xy, "top")
    np.testing.assert_allclose(top, np.column_stack([0 * xy[:, 0], -0.5 * p.thickness * th + 0 * xy[:, 0],
                                                     xy[:, 1] * th]), atol=1e-15)
    F = rng.normal(size=(40, 3))
    u = rng.normal(size=p.ndof)
    for face in ("top", "bottom"):
        assert np.sum(F * p.face_motion(u, xy, face)) == pytest.approx(p.face_load(xy, F, face) @ u, rel=1e-12)
    Fn = p.face_load(xy, F, "bottom")
    z = -0.5 * p.thickness
    x, y = p.nodes[:, 0], p.nodes[:, 1]
    # moment about +x through the mid-surface: sum (y F_z - z F_y); about +y: sum (z F_x - x F_z)
    assert Fn[0::3].sum() == pytest.approx(F[:, 2].sum(), rel=1e-12)
    assert Fn[0::3] @ y + Fn[1::3].sum() == pytest.approx(np.sum(xy[:, 1] * F[:, 2] - z * F[:, 1]), rel=1e-12)
    assert -Fn[0::3] @ x + Fn[2::3].sum() == pytest.approx(np.sum(z * F[:, 0] - xy[:, 0] * F[:, 2]), rel=1e-12)
    with pytest.raises(StructureInputError, match="'face'"):
        p.face_motion(u, xy, "left")
