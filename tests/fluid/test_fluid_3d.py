"""The MPS fluid in 3D at the numerics layer (fluid_mps): the reference values of the cubic lattice,
the operators (eqs. 3-7) on it, the tank geometry's solid layers, the free surface (eqs. 9-10),
the PPE (eq. 8), collisions and a still tank stepped with MPSSolver (bottom pressure against rho g h).
The 2D counterparts are in test_fluid_numerics.py and mpsfem/verify.py (case_operators)."""
import numpy as np
import pytest
import scipy.sparse as sp

from fluid_mps import FLUID, STRUCTURE, WALL, MPSParameters, MPSSolver, geometry
from fluid_mps import operators as ops
from fluid_mps import ppe
from fluid_mps.kernel import lattice_reference, weight_np
from fluid_mps.neighbors import CellGrid, neighbour_table

L0 = 0.01
RE = 2.1 * L0


def _table(pos, re=RE, width=32):
    grid = CellGrid(pos.min(0) - L0, pos.max(0) + L0, re)
    return neighbour_table(pos, grid, re, width)


def _cube(side=0.12):
    """A cubic lattice block [0, side]^3 and the mask of its particles >= 4 l0 from every face (full
    neighbourhoods: re = 2.1 l0 reaches 2 l0 along an axis)."""
    pos = geometry.lattice_in_box([0, 0, 0], [side] * 3, L0)
    inner = np.all((pos > 0.035) & (pos < side - 0.035), axis=1)
    return pos, inner


# ---------------------------------------------------------------- reference values of the lattice
def test_lattice_reference_3d_against_a_direct_sum():
    ref = lattice_reference(L0, RE, 3)
    ax = np.arange(-4, 5) * L0
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)  # the cubic lattice through 0
    r = np.linalg.norm(pts, axis=1)
    nz = r > 0
    w = weight_np(r[nz], RE)
    assert ref.neighbours == np.count_nonzero(w > 0) == 32  # 6 at l0, 12 at sqrt2 l0, 8 at sqrt3 l0, 6 at 2 l0
    assert ref.n0 == pytest.approx(w.sum(), rel=1e-12)
    assert ref.lam == pytest.approx((w * r[nz] ** 2).sum() / w.sum(), rel=1e-12)  # eq. 6
    # |F|0 (eq. 9) of a particle on a flat surface: neighbours of the half-space z <= 0 only
    q, rq = pts[nz], r[nz]
    half = q[:, 2] <= 0
    f = 3 / ref.n0 * (-(q[half] / rq[half, None]) * w[half, None]).sum(axis=0)
    assert f[0] == pytest.approx(0, abs=1e-12) and f[1] == pytest.approx(0, abs=1e-12)
    assert ref.f0 == pytest.approx(abs(f[2]), rel=1e-12)
    # the figures (docs/method.md gives the 2D ones, 4.916 and 1.416)
    assert ref.n0 == pytest.approx(11.079, abs=1e-3)
    assert ref.lam / L0**2 == pytest.approx(1.737, abs=1e-3)


# ------------------------------------------------------------------ operators on the cubic lattice
def test_operators_are_exact_on_the_cubic_lattice():
    """Linear fields: gradient (eq. 3, both forms) and divergence (eq. 4) exact; quadratic fields:
    Laplacian (eqs. 5-6 with the lambda of the lattice) exact; interior number density = n0 (eq. 7)."""
    pos, inner = _cube()
    ref = lattice_reference(L0, RE, 3)
    nbr, count, _ = _table(pos)
    kind = np.zeros(len(pos), np.int8)
    x, y, z = pos.T
    a = np.array([3.0, -2.0, 0.5])
    phi = pos @ a + 1.0
    for use_min in (False, True):
        grad = ops.pressure_gradient(pos, phi, nbr, count, RE, ref.n0, kind, use_min)
        np.testing.assert_allclose(grad[inner], np.broadcast_to(a, grad[inner].shape), rtol=1e-9, atol=1e-9)
    A = np.array([[2.0, 0.3, -1.0], [0.7, -0.5, 0.2], [-0.4, 1.1, 0.25]])  # u = A r: div u = tr A = 1.75
    div = ops.divergence(pos, pos @ A.T, nbr, count, RE, ref.n0)
    np.testing.assert_allclose(div[inner], np.trace(A), rtol=1e-9)
    # one quadratic per component, cross terms and linear parts included
    u = np.stack([x**2 + y**2 + z**2,                      # lap = 6
                  2 * x**2 - y**2 + 3 * x * y + y * z - x,   # lap = 2
                  -0.5 * z**2 + x * z + 4 * y + 1], axis=1)  # lap = -1
    lap = ops.velocity_laplacian(pos, u, nbr, count, RE, ref.n0, ref.lam, kind)
    np.testing.assert_allclose(lap[inner], np.broadcast_to([6.0, 2.0, -1.0], lap[inner].shape),
                               rtol=1e-9, atol=1e-9)
    nd = ops.number_density(pos, nbr, count, RE)
    np.testing.assert_allclose(nd[inner], ref.n0, rtol=1e-12)
    nd2, fmag = ops.density_and_asymmetry(pos, nbr, count, RE, ref.n0)
    np.testing.assert_array_equal(nd2, nd)
    assert np.max(fmag[inner]) < 1e-12


def test_neighbour_table_3d_matches_brute_force():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0.0, 0.08, size=(700, 3))
    nbr, count, width = _table(pos, width=8)  # too narrow on purpose: the table must grow
    assert width > 8
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    for i in range(len(pos)):
        brute = set(np.flatnonzero((d[i] < RE) & (np.arange(len(pos)) != i)))
        assert set(nbr[i, : count[i]]) == brute


# ------------------------------------------------------------------------------ tank geometry
@pytest.mark.parametrize("open_top", [False, True])
def test_3d_tank_solid_layers_complete_every_neighbourhood(open_top):
    """A 3D tank filled with fluid: every fluid and wall particle (edges and corners included) has the
    full lattice neighbourhood, n = n0, except near an open top; walls are the solid layer touching
    the interior and the dummies the next solid_layers - 1 layers."""
    tlo, thi = np.zeros(3), np.array([0.06, 0.05, 0.07])
    layers = geometry.solid_layers(2.1)
    boxes = geometry.tank_boxes((tlo, thi), open_top, layers * L0)
    space_hi = thi.copy()
    if open_top:
        space_hi[-1] = np.inf
    spos, skind = geometry.build_solids(boxes, L0, layers, tlo, space_hi)
    fpos = geometry.build_fluid([(tlo, thi)], L0, boxes)
    pos, _, kind = geometry.assemble(fpos, spos, skind)
    assert len(fpos) == 6 * 5 * 7
    nbr, count, _ = _table(pos)
    n0 = lattice_reference(L0, RE, 3).n0
    nd = ops.number_density(pos, nbr, count, RE)
    full = kind != ops.DUMMY
    if open_top:
        full &= pos[:, 2] < thi[2] - 2 * L0  # the top two layers see the open air
    np.testing.assert_allclose(nd[full], n0, rtol=1e-12)
    # Chebyshev distance (in l0) of each solid particle to the interior: 1 for walls, 2..layers for dummies
    out = np.maximum(np.maximum(tlo - spos, spos - (thi if not open_top else space_hi)), 0.0)
    cheb = np.ceil(out.max(axis=1) / L0 - 1e-9).astype(int)
    np.testing.assert_array_equal(skind == WALL, cheb == 1)
    assert cheb.max() == layers
    ncount = {False: (8 * 7 * 9 - 6 * 5 * 7), True: (8 * 7 * 8 - 6 * 5 * 7)}[open_top]
    assert np.count_nonzero(skind == WALL) == ncount
    parent = geometry.dummy_parents(pos, kind)
    dummies = kind == ops.DUMMY
    assert np.all(kind[parent[dummies]] == WALL) and np.all(parent[~dummies] == -1)


def test_build_fluid_with_no_regions_has_the_dimension_of_the_solids():
    boxes = geometry.tank_boxes((np.zeros(3), np.ones(3)), True, 0.03)
    assert geometry.build_fluid([], L0, boxes).shape == (0, 3)
    assert geometry.build_fluid([], L0, [], dim=3).shape == (0, 3)
    assert geometry.build_fluid([], L0, []).shape == (0, 2)


# ------------------------------------------------------------------ free surface, PPE, collision
def test_free_surface_3d_marks_the_outer_layer_of_a_block_only():
    pos, _ = _cube(0.1)
    ref = lattice_reference(L0, RE, 3)
    nbr, count, _ = _table(pos)
    kind = np.zeros(len(pos), np.int8)
    nd, fmag = ops.density_and_asymmetry(pos, nbr, count, RE, ref.n0)
    surf = ops.free_surface(kind, nd, fmag, ref.n0, ref.f0, 0.9, 0.97, 0.8)
    edge = np.any(np.isclose(pos, 0.005) | np.isclose(pos, 0.095), axis=1)
    deep = np.all((pos > 0.025) & (pos < 0.075), axis=1)
    assert surf[edge].all()
    assert not surf[deep].any()
    # a face particle's |F| is the |F|0 of the lattice (eq. 10)
    face = np.isclose(pos[:, 2], 0.095) & np.all((pos[:, :2] > 0.025) & (pos[:, :2] < 0.075), axis=1)
    np.testing.assert_allclose(fmag[face], ref.f0, rtol=1e-12)


def _block_system_3d():
    """PPE of a still 3D block of water on a wall with a smooth divergence source."""
    pos = geometry.lattice_in_box([0, 0, 0], [0.1, 0.08, 0.1], L0)
    kind = np.zeros(len(pos), np.int8)
    kind[pos[:, 2] < 0.5 * L0] = WALL
    ref = lattice_reference(L0, RE, 3)
    nbr, count, _ = _table(pos)
    nd, fmag = ops.density_and_asymmetry(pos, nbr, count, RE, ref.n0)
    surf = ops.free_surface(kind, nd, fmag, ref.n0, ref.f0, 0.9, 0.97, 0.8)
    div = np.sin(20 * pos[:, 0]) * np.cos(15 * pos[:, 1]) * np.cos(10 * pos[:, 2])
    return ppe.build_system(pos, kind, surf, nbr, count, RE, len(pos), div, nd, ref.n0, ref.lam,
                            1000.0, 1e-3, 0.01, 1e-8)


@pytest.mark.parametrize("method", ["amg", "ic0"])
def test_3d_ppe_is_symmetric_and_the_iterative_solvers_agree_with_the_direct_solve(method):
    indptr, indices, data, b, active = _block_system_3d()
    A = sp.csr_matrix((data, indices, indptr))
    assert abs(A - A.T).max() < 1e-12
    assert np.count_nonzero(~active) > 0 and np.all(b[~active] == 0.0)
    x_ref, _, _ = ppe.PPESolver("direct").solve(indptr, indices, data, b, None)
    x, it, res = ppe.PPESolver(method, tol=1e-10).solve(indptr, indices, data, b, None)
    assert it > 0 and res < 1e-9
    assert np.max(np.abs(x - x_ref)) <= 1e-7 * np.max(np.abs(x_ref))



def test_3d_wall_neumann_term_makes_the_hydrostatic_field_solve_the_ppe_of_a_full_closed_tank():
    """A closed 3D tank full of still water (n = n0, div u = 0, no free surface): with the dummies' term
    P_j = P_i + rho g.r_ij on the right-hand side (ppe.dummy_neumann), P = rho |g| (H - z) satisfies every
    row of the PPE (eq. 8, alpha = 0) to round-off, corner and edge walls included; without it the bottom and
    top wall rows miss their dummies' share."""
    tlo, thi = np.zeros(3), np.array([0.06, 0.05, 0.07])
    layers = geometry.solid_layers(2.1)
    boxes = geometry.tank_boxes((tlo, thi), False, layers * L0)
    spos, skind = geometry.build_solids(boxes, L0, layers, tlo, thi)
    pos, _, kind = geometry.assemble(geometry.build_fluid([(tlo, thi)], L0, boxes), spos, skind)
    order = np.argsort(kind == ops.DUMMY, kind="stable")  # non-dummies first, as MPSSolver keeps them
    pos, kind = np.ascontiguousarray(pos[order]), kind[order]
    m = int(np.count_nonzero(kind != ops.DUMMY))
    ref = lattice_reference(L0, RE, 3)
    nbr, count, _ = _table(pos)
    nd = ops.number_density(pos, nbr, count, RE)
    surface = np.zeros(len(pos), dtype=bool)
    g = np.array([0.0, 0.0, -9.81])
    p_hyd = 1000.0 * 9.81 * (thi[2] - pos[:m, 2])
    for neumann in (True, False):
        indptr, indices, data, b, active = ppe.build_system(
            pos, kind, surface, nbr, count, RE, m, np.zeros(len(pos)), nd, ref.n0, ref.lam, 1000.0, 1e-3, 0.01, 0.0,
            g if neumann else None)
        assert active.all()
        r = sp.csr_matrix((data, indices, indptr), shape=(m, m)) @ p_hyd - b
        scale = np.abs(data).max() * p_hyd.max()
        if neumann:
            assert np.max(np.abs(r)) < 1e-12 * scale
        else:  # the bottom and top walls lose the dummies' vertical share (a side wall's cancels up and down)
            bias = np.abs(r) > 1e-3 * scale
            floor = (kind[:m] == WALL) & ((pos[:m, 2] < 0) | (pos[:m, 2] > thi[2]))
            assert bias[floor].all()

def test_collision_3d_conserves_momentum_and_applies_restitution():
    n = np.array([1.0, 2.0, -2.0]) / 3.0  # unit vector off every axis
    pos = np.array([[0.0, 0.0, 0.0], list(0.8 * L0 * n)])
    vel = np.array([[1.0, 0.2, -0.1], [-1.0, 0.4, 0.3]])
    kind = np.zeros(2, np.int8)
    nbr, count, _ = _table(pos)
    p0 = vel.sum(axis=0).copy()
    vt0 = (vel[0] - vel[1]) - ((vel[0] - vel[1]) @ n) * n
    vn0 = (vel[0] - vel[1]) @ n
    hits = ops.collision(pos, vel, nbr, count, kind, 0.85 * L0, 0.2, 1e-4, np.zeros(0, bool))
    assert hits == 2
    np.testing.assert_allclose(vel.sum(axis=0), p0, atol=1e-14)
    rel = vel[0] - vel[1]
    assert rel @ n == pytest.approx(-0.2 * vn0)  # normal relative velocity reversed, times e
    np.testing.assert_allclose(rel - (rel @ n) * n, vt0, atol=1e-14)  # tangential part unchanged


def test_structure_dry_in_3d_follows_the_face_normals():
    """A plate of structure particles (two layers, z = -l0/2 and -3 l0/2) under a block of water:
    the top face (normal +z) is wetted, the bottom face (normal -z, no fluid below) is dry."""
    fluid = geometry.lattice_in_box([0, 0, 0], [0.06, 0.06, 0.04], L0)
    plate = geometry.lattice_in_box([0, 0, -0.02], [0.06, 0.06, 0.0], L0)
    pos = np.concatenate([fluid, plate])
    kind = np.concatenate([np.full(len(fluid), FLUID), np.full(len(plate), STRUCTURE)]).astype(np.int8)
    rows = np.arange(len(fluid), len(pos))
    normal = np.zeros((len(plate), 3))
    top = plate[:, 2] > -L0
    normal[top, 2], normal[~top, 2] = 1.0, -1.0
    nbr, count, _ = _table(pos)
    dry = ops.structure_dry(pos, nbr, count, kind, rows, normal)
    np.testing.assert_array_equal(dry[rows], ~top)
    assert not dry[: len(fluid)].any()


# ---------------------------------------------------------------------- the solver in 3D
def test_solver_refuses_coordinates_of_another_dimension():
    pos = geometry.lattice_in_box([0, 0, 0], [0.03] * 3, L0)
    kind = np.zeros(len(pos), np.int8)
    dom = (np.full(3, -0.1), np.full(3, 0.1))
    with pytest.raises(ValueError, match="pos has shape"):
        MPSSolver(pos, np.zeros_like(pos), kind, MPSParameters(spacing=L0), dom)  # dim = 2 by default
    with pytest.raises(ValueError, match="gravity"):
        MPSSolver(pos, np.zeros_like(pos), kind, MPSParameters(spacing=L0, dim=3), dom)
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        MPSSolver(pos, np.zeros_like(pos), kind, MPSParameters(spacing=L0, dim=4, gravity=(0, 0, 0, -9.81)), dom)
    s = MPSSolver(pos, np.zeros_like(pos), kind, MPSParameters(spacing=L0, dim=3, gravity=(0, 0, -9.81)), dom)
    assert s.n0 == pytest.approx(lattice_reference(L0, RE, 3).n0)


def still_tank(width, depth, spacing=L0, dim=3):
    """An open-top tank of ``width`` (each horizontal axis) holding water ``depth`` deep, laid out as
    adapters/fluid_setup.build_particles does (tank 1.5 depth high, the scene checks' particle domain)."""
    layers = geometry.solid_layers(2.1)
    tlo = np.zeros(dim)
    thi = np.full(dim, float(width))
    thi[-1] = 1.5 * depth
    boxes = geometry.tank_boxes((tlo, thi), True, layers * spacing)
    space_hi = thi.copy()
    space_hi[-1] = np.inf
    spos, skind = geometry.build_solids(boxes, spacing, layers, tlo, space_hi)
    water = thi.copy()
    water[-1] = depth
    fpos = geometry.build_fluid([(tlo, water)], spacing, boxes)
    pos, vel, kind = geometry.assemble(fpos, spos, skind)
    dlo, dhi = tlo - layers * spacing, thi + layers * spacing
    dhi[-1] = thi[-1] + 0.5 * (thi[-1] - tlo[-1])
    g = np.zeros(dim)
    g[-1] = -9.81
    params = MPSParameters(spacing=spacing, dim=dim, gravity=tuple(g))
    return MPSSolver(pos, vel, kind, params, (dlo, dhi), geometry.dummy_parents(pos, kind))


def settle(solver, t_end, probe, courant=0.2, fraction=0.25):
    """Step to t_end at dt = "auto" (the hydrostatic scene's courant 0.2); the probe's mean pressure
    over the last ``fraction`` of the run, sampled every step (as mpsfem/analysis.py
    hydrostatic_errors reads a run), and the rms fluid speed at the end."""
    samples = []
    while solver.time < t_end - 1e-12:
        solver.step(solver.stable_dt(courant))  # no shortened last step: its 1/dt^2 source would spoil P
        if solver.time >= (1 - fraction) * t_end:
            samples.append(solver.probe(probe)[0])
    f = solver.kind == FLUID
    return float(np.mean(samples)), float(np.sqrt((solver.vel[f] ** 2).sum(axis=1).mean()))


def _hydrostatic(width, depth, t_end):
    s = still_tank(width, depth)
    n = s.n_fluid
    p, urms = settle(s, t_end, np.array([[width / 2, width / 2, 0.0]]))  # a sensor mid-bottom
    ref = s.p.density * 9.81 * depth
    zmax = s.pos[s.kind == FLUID, 2].max()
    return n, p, ref, urms, zmax, s


def test_hydrostatic_3d_tank_bottom_pressure():
    """0.1 x 0.1 m of water 0.1 m deep at l0 = 0.01 (1000 fluid, 4108 particles), 0.6 s."""
    n, p, ref, urms, zmax, s = _hydrostatic(0.1, 0.1, 0.6)
    assert n == 1000 and s.removed_total == 0
    assert abs(p - ref) / ref < 0.02, (p, ref)
    assert urms < 0.1 * np.sqrt(9.81 * 0.1), urms  # still water: no fluid-scale motion
    assert 0.1 - 2 * L0 < zmax < 0.1 + L0


@pytest.mark.slow
def test_hydrostatic_3d_tank_bottom_pressure_at_the_2d_scene_depth():
    """The 2D hydrostatic scene's depth and run (0.3 m, 1.2 s), in a 0.1 x 0.1 m tank (3000 fluid)."""
    n, p, ref, urms, zmax, s = _hydrostatic(0.1, 0.3, 1.2)
    assert n == 3000 and s.removed_total == 0
    assert abs(p - ref) / ref < 0.02, (p, ref)
    assert urms < 0.1 * np.sqrt(9.81 * 0.3), urms

