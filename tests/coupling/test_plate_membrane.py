"""A plate with its membrane (``membrane = true``, the default): the interface mapping moves the particles
with the in-plane motion and gives the structure every component of the particle forces, and the ``plate``
adapter steps the membrane beside the bending plate (adapters/plate_interface.py, adapters/plate.py)."""
import numpy as np
import pytest

import structure_fem as sf
from adapters.plate import PlateAdapter
from adapters.plate_interface import PlateInterface, plate_frame, resultant3

from test_plate_coupling import _SETTINGS, _table

AXES = plate_frame((0.0, 0.0, 1.0), (0.0, 1.0, 0.0))
ORIGIN = (0.6, 0.1, 0.0)
A, B, H = 0.4, 0.3, 0.04


def _iface(membrane=True):
    return PlateInterface(ORIGIN, AXES, A, B, H, (8, 6), 0.01, membrane=membrane)


def _config(dt=1e-3, **kw):
    kw.setdefault("membrane", True)
    return {"scene": {"scene": {"dim": 3}, "structure": dict(_SETTINGS, dt=dt), "structures": [_table(**kw)]},
            "dt": dt}


def test_in_plane_rigid_motion_moves_the_particles_rigidly():
    """Node positions X0 + c + omega n x (X - o) (a translation in the plane and a small drilling rotation):
    every particle moves by the same linear field, whatever its height; rates likewise."""
    pi = _iface()
    c = 1e-3 * AXES[0] - 2e-3 * AXES[1]
    om = 0.01
    r_nodes = pi.nodes_ref - np.asarray(ORIGIN)
    d_nodes = c + om * np.cross(AXES[2], r_nodes)
    x = pi.nodes_ref + d_nodes
    theta = np.zeros_like(x)
    r = pi.reference_positions() - np.asarray(ORIGIN)
    want = c + om * np.cross(AXES[2], r - np.outer(r @ AXES[2], AXES[2]))     # in-plane part of the position
    assert np.allclose(pi.positions(x, theta) - pi.reference_positions(), want, rtol=0, atol=1e-15)
    assert np.allclose(pi.velocities(theta, d_nodes, theta), want, rtol=0, atol=1e-15)
    # without the membrane the in-plane part of x is ignored, as before
    assert np.allclose(_iface(False).positions(x, theta), pi.reference_positions(), rtol=0, atol=1e-15)


def test_loads_carry_every_component_of_force_and_moment():
    """Random particle forces: the (nn, 5) nodal loads do the particle forces' work for every bending and
    membrane dof vector, and keep all six components of the resultant about any point (round-off);
    nothing is dropped."""
    rng = np.random.default_rng(11)
    pi = _iface()
    f = rng.normal(0.0, 10.0, (pi.n_particles, 3))
    L = pi.nodal_loads(None, None, f)
    assert L.shape == (pi.n_nodes, 5)
    u = rng.normal(0.0, 1e-3, 3 * pi.n_nodes)
    m = rng.normal(0.0, 1e-3, 2 * pi.n_nodes)
    work = float(L[:, :3].ravel() @ u + L[:, 3:].ravel() @ m)
    assert work == pytest.approx(float(np.sum(f * pi.displacements(u, m))), rel=1e-12)
    for about in (ORIGIN, (0.3, -0.2, 0.5)):
        Fp, Mp = resultant3(pi.reference_positions(), f, about)
        Fn, Mn = pi.frame.nodal_resultant(L, about)
        assert np.allclose(Fn, Fp, rtol=1e-12, atol=1e-10) and np.allclose(Mn, Mp, rtol=1e-12, atol=1e-10)
    drop = pi.dropped(f)
    assert np.all(drop["force"] == 0.0) and drop["moment"] == 0.0
    # the bending columns are those of the plate without its membrane
    assert np.array_equal(L[:, :3], _iface(False).nodal_loads(None, None, f))


def test_adapter_steps_the_membrane_to_its_static_solution():
    """The adapter under held in-plane nodal forces (and bending ones), damped: the membrane settles on
    Membrane.solve_static, the bending plate on Plate.solve_static, and the nodes' in-plane positions and
    the tip sample carry the membrane's displacement. Save / restore repeats a window bit for bit."""
    plate = sf.Plate(a=A, b=B, thickness=H, E=5e7, nu=0.3, density=2000.0, nx=8, ny=6)
    f1 = plate.natural_frequencies(1)[0][0]
    ad = PlateAdapter()
    desc = ad.initialize(_config(dt=2e-3, rayleigh=[4.0 * np.pi * f1, 1e-4]))
    st = desc["structures"][0]
    assert st["membrane"] is True and st["load_columns"] == 5
    pi = _iface()
    rng = np.random.default_rng(5)
    f = np.zeros((pi.n_particles, 3))
    edge = pi.wetted["y1"]                            # a pressure on the free edge y = b: in-plane, along -e2
    f[edge] = -50.0 * AXES[1]
    f[pi.wetted["top"]] += rng.normal(0.0, 0.2, (pi.wetted["top"].sum(), 3))
    L = pi.nodal_loads(None, None, f)
    for w in range(300):
        ad.advance(w, w * 2e-3, 2e-3, {"loads": {"gate": L}})
    one = ad.plates["gate"]
    u_m = one.membrane.solve_static(L[:, 3:].ravel())
    u_b = one.plate.solve_static(L[:, :3].ravel())
    assert np.allclose(one.msolver.u, u_m, rtol=0, atol=1e-4 * np.abs(u_m).max())
    assert np.allclose(one.solver.u, u_b, rtol=0, atol=1e-3 * np.abs(u_b).max())
    x = ad.kinematics()["gate"]["x"]
    assert np.allclose(pi.frame.in_plane(x), one.msolver.u, rtol=0, atol=1e-15)
    assert np.abs(one.msolver.u).max() > 1e-7                              # it does move in its plane
    # restart: a window repeated from a saved state is bit for bit the same, membrane included
    ad.save_state("w")
    a = ad.advance(300, 0.6, 2e-3, {"loads": {"gate": 2.0 * L}})
    ad.restore_state("w")
    b = ad.advance(300, 0.6, 2e-3, {"loads": {"gate": 2.0 * L}})
    for k in a["kinematics"]["gate"]:
        assert np.array_equal(a["kinematics"]["gate"][k], b["kinematics"]["gate"][k])
    # a bending-only load vector is refused by a plate with its membrane, naming the layout
    from adapters.base import AdapterError

    with pytest.raises(AdapterError, match="n_nodes x 5"):
        ad.advance(301, 0.602, 2e-3, {"loads": {"gate": L[:, :3]}})


def test_in_plane_gravity_loads_the_membrane():
    """A vertical plate's own weight (scene load ``gravity``) is in its plane: with the membrane it
    compresses the plate towards the clamped floor edge by the static rho g a^2 / (2 E) at the top (a bar
    under its own weight, nu = 0), without bending it."""
    tab = dict(loads=[{"kind": "gravity", "acceleration": [0.0, 0.0, -9.81], "value": 0.0, "face": "top",
                       "ramp_time": 0.0, "release_time": "never"}], poisson_ratio=0.0, density=2000.0,
               youngs_modulus=5e7, elements=16, elements_width=2)
    ad = PlateAdapter()
    ad.initialize(_config(dt=1e-3, **tab))
    one = ad.plates["gate"]
    F = one.scene_load(0.0)
    u_m = one.membrane.solve_static(F[one.plate.ndof:])
    top = one.membrane.displacement_at(u_m, [[A, B / 2]])[0, 0]
    assert top == pytest.approx(-2000.0 * 9.81 * A ** 2 / (2.0 * 5e7), rel=1e-3)
    assert np.all(F[:one.plate.ndof] == 0.0)                                # no normal part: no bending
