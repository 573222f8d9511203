"""Time integration: energy conservation, Rayleigh damping, schemes, state save/restore."""

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.verification import energy_drift, measured_damping_ratio, unit_beam


def test_energy_conservation_linear_newmark_100_periods():
    dev, final = energy_drift("linear", n_periods=100, steps_per_period=50)
    assert dev < 1e-6
    assert final < 1e-6


def test_energy_bounded_corotational_newmark_100_periods():
    dev, final = energy_drift("corotational", n_periods=100, steps_per_period=50,
                              amplitude=0.02)
    assert dev < 5e-3


def _free_vibration(scheme, amp, n_periods, spp=50, **kw):
    beam = unit_beam(20, "corotational", slenderness=100.0)
    f1 = sf.natural_frequencies(beam, 1)[0][0]
    u0 = sf.solve_static(beam, sf.TipForce((0.0, -3 * amp)), n_steps=4).u
    s = sf.BeamSolver(beam, scheme=scheme, **kw)
    s.set_initial(u=u0)
    e0 = s.total_energy()
    E = []
    for _ in range(n_periods * spp):
        s.advance(1.0 / f1 / spp)
        E.append(s.total_energy() / e0)
    return np.array(E)


def test_generalized_alpha_large_amplitude_bounded_and_dissipative():
    E = _free_vibration("generalized-alpha", 0.1, 40, rho_inf=0.9)
    assert E.max() < 1.0 + 1e-3          # never gains energy beyond round-off of the start
    assert 0.95 < E[-1] < 1.0            # loses a little (high-frequency dissipation)


def test_hht_runs_and_dissipates_little():
    E = _free_vibration("hht", 0.02, 10, alpha=-0.05)
    assert 0.9 < E[-1] <= 1.0 + 1e-6


@pytest.mark.parametrize("geometry", ["linear", "corotational"])
@pytest.mark.parametrize("a1,a2", [(0.05, 0.002), (0.0, 0.01), (0.2, 0.0)])
def test_rayleigh_damping_ratio_mode1(geometry, a1, a2):
    zm, zf = measured_damping_ratio(a1, a2, geometry=geometry)
    assert zm == pytest.approx(zf, rel=0.02)


def test_state_save_restore_is_exact():
    b = sf.Beam(direction=(0, 1), length=3.0, thickness=0.15, density=2700.0, E=1e9,
                n_elements=20, rayleigh=(0.0, 0.025))
    s = sf.BeamSolver(b)
    ld = sf.UniformPressure(5000.0, "left", ramp_time=0.1)
    for _ in range(10):
        s.advance(0.002, ld)
    st = s.state()
    for _ in range(5):
        s.advance(0.002, ld)
    x1, v1, t1 = s.node_positions(), s.node_velocities(), s.time
    s.set_state(st)
    assert s.time == pytest.approx(0.02)
    for _ in range(5):
        s.advance(0.002, ld)
    np.testing.assert_array_equal(s.node_positions(), x1)
    np.testing.assert_array_equal(s.node_velocities(), v1)
    assert s.time == t1
    # the saved state was not modified by stepping
    assert st.t == pytest.approx(0.02)


def test_damped_dynamics_settle_on_static_solution():
    """Seed plate under a ramped follower pressure with strong damping: the dynamic state
    settles on the static equilibrium (large rotation)."""
    b = sf.Beam(direction=(0, 1), length=3.0, thickness=0.15, density=2700.0, E=1e9,
                n_elements=20, rayleigh=(6.0, 0.025))
    ld = sf.UniformPressure(50000.0, "left", ramp_time=0.5)
    stat = sf.solve_static(b, ld, n_steps=5)
    s = sf.BeamSolver(b)
    for _ in range(1500):
        s.advance(0.004, ld)
    np.testing.assert_allclose(s.tip_displacement(), stat.tip_displacement(), rtol=2e-3)
    R, theta = s.root_to_tip()
    assert theta < 65.0                  # large rotation: the tip line leans well over
    assert R < 3.0 * 0.99                 # root-to-tip distance shortens


def test_small_amplitude_corotational_matches_linear():
    out = {}
    for g in ("linear", "corotational"):
        b = sf.Beam(direction=(1, 0), length=1.0, thickness=0.02, density=1000.0, E=1e9,
                    n_elements=10, geometry=g)
        s = sf.BeamSolver(b)
        ld = sf.TipForce((0.0, 1e-2), ramp_time=0.01)
        for _ in range(200):
            s.advance(1e-3, ld)
        out[g] = s.tip_displacement()[1]
    assert out["corotational"] == pytest.approx(out["linear"], rel=1e-4)


def test_surface_points_and_velocities():
    b = sf.Beam(direction=(0, 1), length=1.0, thickness=0.1, density=1000.0, E=1e7,
                n_elements=10)
    s = sf.BeamSolver(b)
    ld = sf.TipForce((5.0, 0.0))
    for _ in range(20):
        s.advance(1e-3, ld)
    pl, pr = s.surface_points("left"), s.surface_points("right")
    np.testing.assert_allclose(np.hypot(*(pl - pr).T), 0.1, rtol=1e-12)
    np.testing.assert_allclose(0.5 * (pl + pr), s.node_positions(), atol=1e-15)
    # velocity of the face points vs central difference over two small steps
    dt = 1e-6
    st = s.state()
    s.advance(dt, ld)
    xp = s.surface_points("left")
    s.set_state(st)
    vl = s.surface_velocities("left")
    fd = (xp - pl) / dt
    assert np.max(np.abs(fd - vl)) < 1e-3 * np.max(np.abs(vl))


def test_initial_acceleration_gravity():
    b = sf.Beam(direction=(1, 0), length=1.0, thickness=0.02, density=1000.0, E=1e9,
                n_elements=8)
    s = sf.BeamSolver(b)
    g = sf.Gravity((0.0, -9.81))
    s.set_initial(load=g)
    # M a0 = f_ext on the free dofs, a0 = 0 on the clamped ones
    F = g.vector(0.0, b, b.X0, np.zeros(b.n_nodes))
    r = b.mass_matvec(s.a) - F
    assert np.max(np.abs(r[3:])) < 1e-12 * np.max(np.abs(F))
    np.testing.assert_array_equal(s.a[:3], 0.0)
    # the total inertia force of the free part carries the weight minus the root reaction
    assert np.sum(s.node_accelerations()[:, 1]) < 0.0


def test_a_failed_newton_step_is_split_in_halves_when_allowed():
    """bisections = 0: a step of a co-rotational cantilever under a sudden tip load too large for 3 Newton
    iterations raises and leaves the state unchanged; bisections = 5: the same call succeeds through
    steps of dt / 2, dt / 4 ... where needed and lands where fine steps land."""
    beam = unit_beam(10, "corotational", slenderness=100.0)
    load = sf.TipForce((0.0, -10.0 * beam.EI))
    strict = sf.BeamSolver(beam, max_iter=3, bisections=0)
    with pytest.raises(sf.NewtonDivergence):
        strict.advance(0.05, load)
    assert strict.time == 0.0 and np.all(strict.state().u == 0.0)
    split = sf.BeamSolver(beam, max_iter=3, bisections=5)
    info = split.advance(0.05, load)
    assert split.time == pytest.approx(0.05) and info.time == pytest.approx(0.05)
    assert info.iterations > 3  # the iterations of the partial steps together
    fine = sf.BeamSolver(beam, max_iter=30, bisections=0)
    for _ in range(16):
        fine.advance(0.05 / 16, load)
    tip = fine.tip_displacement()
    assert np.linalg.norm(tip) > 1e-3 * beam.length
    np.testing.assert_allclose(split.tip_displacement(), tip, rtol=0.05, atol=0.02 * np.linalg.norm(tip))
    with pytest.raises(sf.NewtonDivergence):  # not enough halvings: still raised, state unchanged
        sf.BeamSolver(beam, max_iter=3, bisections=1).advance(0.05, load)
    with pytest.raises(sf.StructureInputError):
        sf.BeamSolver(beam, bisections=-1)
