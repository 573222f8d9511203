"""The 3D plate's side of the coupling: the interface mapping (adapters/plate_interface.py) conserves
force and moment, and the ``plate`` structure adapter (adapters/plate.py) keeps the participant contract
and reaches the static plate deflection under a pressure mapped from particle forces."""
import numpy as np
import pytest

import structure_fem as sf
from adapters import registry
from adapters.base import Adapter, AdapterError
from adapters.mapping import MappingError, extrapolate, interpolate
from adapters.plate import PlateAdapter, plate_interface
from adapters.plate_interface import PlateInterface, plate_frame, resultant3

# a vertical cantilever plate standing on the floor z = 0 of a 3D tank: side a along +z (clamped edge x0
# at the floor), side b along +y, top face towards -x (n = e1 x e2 = z x y = -x)
AXES = plate_frame((0.0, 0.0, 1.0), (0.0, 1.0, 0.0))
ORIGIN = (0.6, 0.1, 0.0)
A, B, H = 0.4, 0.3, 0.04


def _iface(**kw):
    args = dict(origin=ORIGIN, axes=AXES, length=A, width=B, thickness=H, elements=(8, 6), spacing=0.01)
    args.update(kw)
    return PlateInterface(**args)


def _deformed(pi, amp=0.02, seed=3):
    """Global nodal kinematics of a smooth bending field plus noise in the rotations."""
    rng = np.random.default_rng(seed)
    xy = pi.frame.nodes_local
    u = np.zeros((pi.n_nodes, 3))
    u[:, 0] = amp * (xy[:, 0] / A) ** 2 * (1 + 0.3 * xy[:, 1] / B)
    u[:, 1] = rng.normal(0, 0.01, pi.n_nodes)
    u[:, 2] = -2 * amp * xy[:, 0] / A**2
    v = rng.normal(size=(pi.n_nodes, 3))
    return pi.frame.kinematics(u.ravel(), v.ravel(), 0 * v.ravel()), u.ravel(), v.ravel()


def test_frame_and_layout():
    assert np.allclose(AXES[2], [-1.0, 0.0, 0.0])
    assert np.allclose(plate_frame((0, 0, 1), normal=(-1, 0, 0)), AXES)
    pi = _iface()
    assert pi.n_stations == (40, 30) and pi.n_across == 4 and pi.n_particles == 4800
    p = pi.reference_positions()
    assert np.allclose(sorted(set(np.round(p[:, 0], 9))), [0.585, 0.595, 0.605, 0.615])
    assert p[:, 2].min() == pytest.approx(0.005) and p[:, 1].max() == pytest.approx(0.395)
    assert pi.inside(p).all() and not pi.inside(np.array([[0.5, 0.2, 0.2]])).any()
    kin = pi.frame.kinematics(np.zeros(3 * pi.n_nodes), np.zeros(3 * pi.n_nodes), np.zeros(3 * pi.n_nodes))
    assert np.array_equal(pi.positions(kin["x"], kin["theta"]), p)
    # the clamped edge x0 is closed: no particle there is wetted through it, the other three edges are
    assert set(pi.wetted) == {"top", "bottom", "x1", "y0", "y1"}
    with pytest.raises(MappingError, match="two particle layers"):
        _iface(spacing=0.03)
    with pytest.raises(MappingError, match="exactly one of axis_b and normal"):
        plate_frame((1, 0, 0))


def test_motion_is_the_plates_face_motion():
    """Particles of the top and bottom layers move as structure_fem.Plate.face_motion (scaled from
    z = +-h/2 to the particle's own height), and the dofs round-trip through the global kinematics."""
    pi = _iface()
    plate = sf.Plate(a=A, b=B, thickness=H, nx=8, ny=6)
    kin, u, v = _deformed(pi)
    assert np.allclose(pi.frame.dofs(kin["x"], kin["theta"]), u, rtol=0, atol=1e-15)
    assert np.allclose(pi.frame.rates(kin["v"], kin["omega"]), v, rtol=0, atol=1e-14)
    d = pi.positions(kin["x"], kin["theta"]) - pi.reference_positions()
    for face, z0 in (("top", H / 2), ("bottom", -H / 2)):
        m = pi.wetted[face]
        fm = plate.face_motion(u, pi.local[m, :2], face)                  # local (x, y, z) components
        z = pi.local[m, 2:3]
        want = np.column_stack([fm[:, :2] * z / z0, fm[:, 2]]) @ AXES
        assert np.allclose(d[m], want, rtol=0, atol=1e-15)
    vp = pi.velocities(kin["theta"], kin["v"], kin["omega"])
    assert np.allclose(vp, (pi.P @ v).reshape(-1, 3) @ AXES, rtol=0, atol=1e-14)


def test_a_small_rigid_motion_moves_the_particles_rigidly():
    """w = c + alpha y - beta x with theta = (alpha, beta): the bilinear shape functions reproduce it, so
    every particle moves by c n + theta x r (the linearised rigid motion), whatever its height."""
    pi = _iface()
    c, al, be = 2e-3, 0.01, -0.02
    xy = pi.frame.nodes_local
    u = np.column_stack([c + al * xy[:, 1] - be * xy[:, 0], np.full(pi.n_nodes, al), np.full(pi.n_nodes, be)])
    kin = pi.frame.kinematics(u.ravel(), u.ravel(), 0 * u.ravel())
    rot = al * AXES[0] + be * AXES[1]
    r = pi.reference_positions() - np.asarray(ORIGIN)
    want = c * AXES[2] + np.cross(rot, r)
    assert np.allclose(pi.positions(kin["x"], kin["theta"]) - pi.reference_positions(), want, rtol=0, atol=1e-15)
    assert np.allclose(pi.velocities(kin["theta"], kin["v"], kin["omega"]), want, rtol=0, atol=1e-15)
    # the normals turn with it, to first order n0 + theta x n0 (corners included), and stay unit
    n = pi.normals(kin["theta"])
    n0 = pi.normals(0 * kin["theta"])
    wet = np.linalg.norm(n0, axis=1) > 0
    assert np.allclose(n[wet], n0[wet] + np.cross(rot, n0[wet]), rtol=0, atol=0.6 * (al**2 + be**2))
    assert np.allclose(np.linalg.norm(n[wet], axis=1), 1.0, rtol=0, atol=1e-15) and np.all(n[~wet] == 0)


def test_loads_are_the_transpose_and_conserve_force_and_moment():
    rng = np.random.default_rng(7)
    pi = _iface()
    kin, u, _ = _deformed(pi)
    f = rng.normal(0.0, 10.0, (pi.n_particles, 3))
    L = pi.nodal_loads(kin["x"], kin["theta"], f)
    # virtual work: the nodal loads do the work of the particle forces for every dof vector
    d = pi.displacements(u)
    assert float(L.ravel() @ u) == pytest.approx(float(np.sum(f * d)), rel=1e-12)
    # and equal structure_fem.Plate.face_load on the top layer (its height scaled to h/2)
    plate = sf.Plate(a=A, b=B, thickness=H, nx=8, ny=6)
    m = pi.wetted["top"]
    f_top = np.where(m[:, None], f, 0.0)
    f_loc = f_top[m] @ AXES.T
    z = pi.local[m, 2:3]
    ref = plate.face_load(pi.local[m, :2], np.column_stack([f_loc[:, :2] * z / (H / 2), f_loc[:, 2]]), "top")
    assert np.allclose(pi.nodal_loads(kin["x"], kin["theta"], f_top).ravel(), ref, rtol=0, atol=1e-12)
    # general forces: the normal force and the moments about the in-plane axes through any point of the
    # mid-plane are kept to round-off; what is dropped is exactly the in-plane force and the drilling moment
    pts = pi.reference_positions()
    n, e1, e2 = AXES[2], AXES[0], AXES[1]
    drop = pi.dropped(f)
    for about in (ORIGIN, pi.frame.to_global([[0.13, -0.4, 0.0]])[0]):
        Fp, Mp = resultant3(pts, f, about)
        Fn, Mn = pi.frame.nodal_resultant(L, about)
        assert Fn @ n == pytest.approx(Fp @ n, rel=1e-12)
        for e in (e1, e2):
            assert Mn @ e == pytest.approx(Mp @ e, rel=1e-12, abs=1e-10 * np.abs(Mp).max())
        assert np.allclose(Fp - Fn, drop["force"], rtol=1e-12, atol=1e-10)
    Fp, Mp = resultant3(pts, f, ORIGIN)
    Fn, Mn = pi.frame.nodal_resultant(L, ORIGIN)
    assert (Mp - Mn) @ n == pytest.approx(drop["moment"], rel=1e-12)
    assert np.linalg.norm(drop["force"]) > 1.0          # random forces do have an in-plane part


def test_normal_pressure_drops_nothing():
    """A pressure on the top face of the undeformed plate: all of it reaches the plate, force and moment
    about any point (in or off the mid-plane) equal to round-off, the dropped share is zero."""
    pi = _iface(faces=("top",), closed=("x0", "x1", "y0", "y1"))
    kin0 = pi.frame.kinematics(*(np.zeros(3 * pi.n_nodes),) * 3)
    z = pi.reference_positions()[:, 2]
    p = 1000.0 * 9.81 * (0.35 - z)                                       # a hydrostatic field
    f = pi.particle_forces(kin0["theta"], p)
    L = pi.nodal_loads(kin0["x"], kin0["theta"], f)
    drop = pi.dropped(f)
    share = np.linalg.norm(drop["force"]) / drop["total"]
    assert share < 1e-14 and abs(drop["moment"]) < 1e-12 * drop["total"]
    for about in (ORIGIN, (0.0, 0.0, 0.0), (1.0, -2.0, 3.0)):
        Fp, Mp = resultant3(pi.reference_positions(), f, about)
        Fn, Mn = pi.frame.nodal_resultant(L, about)
        assert np.allclose(Fn, Fp, rtol=1e-12, atol=1e-12 * np.abs(Fp).max())
        assert np.allclose(Mn, Mp, rtol=1e-12, atol=1e-12 * np.abs(Mp).max())
    # the total force is the integral of p over the face, along -n (the top face pushes towards the bottom)
    exact = 1000.0 * 9.81 * (0.35 * A - A * A / 2) * B
    assert -(Fp @ AXES[2]) == pytest.approx(exact, rel=1e-12)
    # a pressure on a free edge is in-plane: all of its force is dropped
    pe = _iface(faces=())
    fe = pe.particle_forces(kin0["theta"], np.full(pe.n_particles, 100.0))
    de = pe.dropped(fe)
    assert np.allclose(de["force"], fe.sum(axis=0), rtol=1e-12, atol=1e-12)
    assert de["force"] @ AXES[0] == pytest.approx(-100.0 * B * H, rel=1e-12)   # edge x1 pushes along -e1


def test_normals_turn_with_the_plate():
    pi = _iface()
    kin, u, _ = _deformed(pi)
    n = pi.normals(kin["theta"])
    top = pi.wetted["top"] & ~pi.wetted["x1"] & ~pi.wetted["y0"] & ~pi.wetted["y1"]
    rot = pi._rotations(kin["theta"])
    want = np.column_stack([rot[:, 1], -rot[:, 0], np.ones(len(rot))]) @ AXES          # n0 + theta x n0
    phi2 = np.sum(rot**2, axis=1)
    assert np.all(np.linalg.norm(n[top] - want[top], axis=1) <= 0.6 * phi2[top] + 1e-15)
    assert phi2.max() > 1e-4                                                  # rotations that show
    inner = ~np.any(np.stack(list(pi.wetted.values())), axis=0)
    assert inner.sum() > 0 and np.all(n[inner] == 0.0)
    assert np.allclose(np.linalg.norm(n[~inner], axis=1), 1.0)


# ------------------------------------------------------------------------------------ the adapter
def _table(**kw):
    t = {"name": "gate", "kind": "plate", "origin": list(ORIGIN), "axis_a": [0.0, 0.0, 1.0],
         "axis_b": [0.0, 1.0, 0.0], "length": A, "width": B, "thickness": H, "density": 2000.0,
         "youngs_modulus": 5.0e7, "poisson_ratio": 0.3, "elements": 8, "elements_width": 6,
         "clamped": ["x0"], "simply_supported": [], "faces": ["top", "bottom"], "rayleigh": [0.0, 0.0],
         "loads": [], "membrane": False}   # the bending plate (tests/coupling/test_plate_membrane.py: with it)
    t.update(kw)
    return t


_SETTINGS = {"dt": 1e-3, "static": False, "integrator": "newmark", "beta": 0.25, "gamma": 0.5, "rho_inf": 0.9,
             "hht_alpha": -0.05, "newton_tolerance": 1e-8, "newton_max_iterations": 20, "newton_bisections": 4,
             "load_steps": 1,
             "initial": "rest", "output_every": 1, "adapter": "plate", "command": []}


def _config(dt=1e-3, **kw):
    return {"scene": {"scene": {"dim": 3}, "structure": dict(_SETTINGS, dt=dt), "structures": [_table(**kw)]},
            "dt": dt}


def _hydrostatic_loads(desc, spacing=0.01):
    """Nodal loads of a one-sided hydrostatic pressure on the top face, through the particle forces."""
    pi = plate_interface(desc["structures"][0], spacing)
    kin = desc["kinematics"]["gate"]
    z = pi.reference_positions()[:, 2]
    p = np.where(pi.wetted["top"], 1000.0 * 9.81 * (0.35 - z), 0.0)
    return pi.pressure_loads(kin["x"], kin["theta"], p), pi


def test_registered_and_initialized():
    assert registry.BUILTIN["structure"]["plate"] == "adapters.plate:PlateAdapter"
    ad = registry.create("structure", "plate")
    desc = ad.initialize(_config())
    st = desc["structures"][0]
    assert st["kind"] == "plate" and st["nodes"].shape == (63, 3) and st["n_elements"] == 8
    assert np.allclose(st["root"], [0.6, 0.25, 0.0]) and np.allclose(st["direction"], [0.0, 0.0, 1.0])
    k = desc["kinematics"]["gate"]
    assert set(k) == {"x", "theta", "v", "omega", "a", "alpha"} and k["x"].shape == (63, 3)
    assert desc["output"]["gate"]["tip"].shape == (3,)
    # a typed scene whose structures are PlateSpecs gives the same plate
    from adapters.plate import PlateSpec
    from adapters.spec import Scene, SceneInfo, StructureSettings

    typed = Scene(scene=SceneInfo("s", "", 3, 1.0, 0.1), structures=(PlateSpec.from_dict(_table(), "structures.0"),),
                  structure=StructureSettings.from_dict(_SETTINGS, "structure"))
    desc2 = PlateAdapter().initialize({"scene": typed, "dt": 1e-3})
    assert np.array_equal(desc2["structures"][0]["nodes"], st["nodes"])
    with pytest.raises(AdapterError, match=r"structures\.0\.youngs_modulus") as e:
        PlateAdapter().initialize(_config(youngs_modulus=-1.0))
    assert e.value.code == "bad_config"
    with pytest.raises(AdapterError, match=r"structures\.0\.width: is missing"):
        cfg = _config()
        del cfg["scene"]["structures"][0]["width"]
        PlateAdapter().initialize(cfg)
    with pytest.raises(AdapterError, match=r"scene\.dim"):
        cfg = _config()
        cfg["scene"]["scene"]["dim"] = 2
        PlateAdapter().initialize(cfg)


def test_settles_on_the_static_deflection_under_mapped_pressure():
    """A uniform pressure on the top face as particle forces -> nodal loads -> the adapter, critically
    damped in its first mode: the mapped loads are the plate's consistent pressure load to round-off
    (the particle lattice is aligned with the elements), and the tip deflection settles on
    Plate.solve_static within 0.5 %."""
    cfg = _config()
    plate = sf.Plate(a=A, b=B, thickness=H, E=5.0e7, nu=0.3, density=2000.0, nx=8, ny=6)
    f1 = plate.natural_frequencies(1)[0][0]
    om = 2 * np.pi * f1
    cfg["scene"]["structures"][0]["rayleigh"] = [2.0 * om, 0.0]            # zeta = 1 in mode 1
    ad = PlateAdapter()
    desc = ad.initialize(cfg)
    pi = plate_interface(desc["structures"][0], 0.01)
    kin = desc["kinematics"]["gate"]
    top = pi.wetted["top"]
    f = -(1000.0 * pi.area["top"]) * top[:, None] * pi.face_normals(kin["theta"])["top"]   # -p n dA, top face
    L = pi.nodal_loads(kin["x"], kin["theta"], f)
    assert np.allclose(L.ravel(), plate.pressure_load(-1000.0), rtol=0, atol=1e-12)
    static = plate.solve_static(plate.pressure_load(-1000.0))
    w_tip = ad.plates["gate"].point(static, (A, B / 2))[0]
    assert w_tip < -1e-3                                                   # pushed along -n, a real deflection
    T = 1.0 / f1
    dt_w = T / 40
    n = int(round(8 * T / dt_w))
    for w in range(n):
        data = ad.advance(w, w * dt_w, dt_w, {"loads": {"gate": L}})
    out = ad.output()["output"]["gate"]
    assert out["tip_deflection"] == pytest.approx(w_tip, rel=0.005)
    assert np.allclose(out["tip"], w_tip * AXES[2], rtol=0.005)
    # the kinematics handed back are those of the solver, in the global frame
    x = data["kinematics"]["gate"]["x"]
    assert np.allclose((x - pi.nodes_ref) @ AXES[2], ad.plates["gate"].solver.deflections(), rtol=0, atol=1e-15)


def test_save_restore_repeats_a_window_bit_for_bit():
    ad = PlateAdapter()
    desc = ad.initialize(_config(dt=5e-4))
    L, _ = _hydrostatic_loads(desc)
    for w in range(3):
        ad.advance(w, w * 1e-3, 1e-3, {"loads": {"gate": L}})
    ad.save_state("w3")
    a = ad.advance(3, 3e-3, 1e-3, {"loads": {"gate": 1.5 * L}})
    out_a = ad.output()
    ad.restore_state("w3")
    assert ad.phase == "initialized"
    b = ad.advance(3, 3e-3, 1e-3, {"loads": {"gate": 1.5 * L}})
    for k in a["kinematics"]["gate"]:
        assert np.array_equal(a["kinematics"]["gate"][k], b["kinematics"]["gate"][k])
    assert out_a["stats"]["steps"] == 2                                   # two structure steps a window
    assert np.array_equal(out_a["output"]["gate"]["nodes"], ad.output()["output"]["gate"]["nodes"])
    with pytest.raises(AdapterError) as e:
        ad.restore_state("never")
    assert e.value.code == "no_state"


def test_phase_guard_and_bad_loads():
    ad = PlateAdapter()
    with pytest.raises(AdapterError, match="advance called before initialize") as e:
        ad.advance(0, 0.0, 1e-3, {})
    assert e.value.code == "out_of_order"
    ad.initialize(_config())
    with pytest.raises(AdapterError, match="output called before advance"):
        ad.output()
    with pytest.raises(AdapterError, match="initialize called twice"):
        ad.initialize(_config())
    with pytest.raises(AdapterError, match="189") as e:
        ad.advance(0, 0.0, 1e-3, {"loads": {"gate": np.zeros((10, 3))}})
    assert e.value.code == "bad_load" and ad.phase == "initialized"
    bad = np.zeros((63, 3))
    bad[5, 0] = np.nan
    with pytest.raises(AdapterError, match="non-finite") as e:
        ad.advance(0, 0.0, 1e-3, {"loads": {"gate": bad}})
    assert e.value.code == "bad_load"
    ad.finalize()
    with pytest.raises(AdapterError, match="after finalize"):
        ad.advance(0, 0.0, 1e-3, {})


def test_export_import_round_trip():
    a = PlateAdapter()
    desc = a.initialize(_config())
    L, _ = _hydrostatic_loads(desc)
    for w in range(4):
        a.advance(w, w * 1e-3, 1e-3, {"loads": {"gate": L}})
    blob = a.export_state()
    b = PlateAdapter()
    b.initialize(_config())
    b.import_state(blob)
    assert b.phase == "initialized"
    ka = a.advance(4, 4e-3, 1e-3, {"loads": {"gate": L}})["kinematics"]["gate"]
    kb = b.advance(4, 4e-3, 1e-3, {"loads": {"gate": L}})["kinematics"]["gate"]
    assert all(np.array_equal(ka[k], kb[k]) for k in ka)
    with pytest.raises(AdapterError) as e:
        b.import_state(b"\x80\x04not a state")
    assert e.value.code == "bad_state"
    c = PlateAdapter()
    c.initialize(_config(elements=4))                                      # another mesh: another shape
    with pytest.raises(AdapterError) as e:
        c.import_state(blob)
    assert e.value.code == "bad_state"


def test_eq16_moves_the_particles_of_the_plate():
    """eq. 16 extrapolation applies unchanged to the plate's global kinematics, and the particles follow."""
    ad = PlateAdapter()
    desc = ad.initialize(_config())
    L, pi = _hydrostatic_loads(desc)
    k = ad.advance(0, 0.0, 1e-3, {"loads": {"gate": L}})["kinematics"]["gate"]
    k2 = extrapolate(k, 1e-4)
    x_p = pi.positions(k2["x"], k2["theta"])
    u2 = pi.frame.dofs(k2["x"], k2["theta"])
    assert np.allclose(x_p - pi.reference_positions(), pi.displacements(u2), rtol=0, atol=1e-15)
    s = ad.plates["gate"].solver
    assert np.allclose(u2, s.u + 1e-4 * (s.v + 1e-4 * s.a), rtol=0, atol=1e-15)


def test_scene_pressure_load_matches_the_plate():
    """The plate's own ``pressure`` load (no interface load): the static-deflection limit of the adapter."""
    load = {"kind": "pressure", "value": 500.0, "face": "bottom", "ramp_time": 0.0, "release_time": "never"}
    ad = PlateAdapter()
    cfg = _config(loads=[load])
    ad.initialize(cfg)
    p = ad.plates["gate"]
    F = p.scene_load(1.0)
    assert np.array_equal(F, p.plate.pressure_load(500.0))
    ad.advance(0, 0.0, 1e-3, {})
    assert ad.output()["output"]["gate"]["tip_deflection"] > 0.0            # bottom pushes along +n


# ------------------------------------------------------------------------ through the coupling engine
class _HydrostaticFluid(Adapter):
    """A stand-in fluid for the structure side of a 3D coupled run: still water of depth ``depth`` on the
    top side of the plate (pressure rho g (depth - z) on the wetted top-face particles, at their moved
    positions), k sub-steps a window, the particles moved by eq. 16 and the loads the window mean (eq. 15)."""

    role = "fluid"
    name = "hydrostatic_stand_in"

    def initialize(self, config):
        self.k = int(config["k"])
        self.depth = float(config["depth"])
        self.ifaces = {st["name"]: plate_interface(st, float(config["spacing"])) for st in config["structures"]}
        self.kin = config["kinematics"]
        return {"n_particles": sum(pi.n_particles for pi in self.ifaces.values()), "frames": []}

    def advance(self, window, t, dt, data_in):
        loads = {}
        end = data_in.get("end")
        for name, pi in self.ifaces.items():
            s = start = data_in["kinematics"][name]
            top = pi.wetted["top"]
            total = np.zeros((pi.n_nodes, 3))
            for i in range(1, self.k + 1):    # eq. 16, or the implicit iterate's motion through the window
                s = extrapolate(s, dt / self.k) if end is None else interpolate(start, end[name], i * dt / self.k, dt)
                z = pi.positions(s["x"], s["theta"])[:, 2]
                p = np.where(top, 1000.0 * 9.81 * np.maximum(self.depth - z, 0.0), 0.0)
                f = -(p * pi.area["top"])[:, None] * pi.face_normals(s["theta"])["top"]
                total += pi.nodal_loads(s["x"], s["theta"], f)
            loads[name] = total / self.k
        self.last_output = {"frames": [], "stats": {"steps": self.k, "wall": 0.0}}
        return {"loads": loads}

    def _state(self):
        return {}

    def _set_state(self, state):
        pass


def test_serial_explicit_coupling_settles_on_the_hydrostatic_static_deflection():
    """The plate adapter behind the coupling engine (serial-explicit, k = 5) with a hydrostatic stand-in
    fluid (0.35 m of water against the top face of the 0.4 m cantilever plate), critically damped in
    mode 1: the tip settles on the static solution of the pressures at the settled particle positions
    (the fixed point) within 1e-4, and within 1 % of that of the undeformed plate (measured 0.42 %: the
    face particles rise by z theta_y as the plate bends, so they see a little less pressure)."""
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle
    from coupler.schemes.settings import Settings

    plate = sf.Plate(a=A, b=B, thickness=H, E=5.0e7, nu=0.3, density=2000.0, nx=8, ny=6)
    f1 = plate.natural_frequencies(1)[0][0]
    dt_w = 1.0 / f1 / 40
    cfg = _config(dt=dt_w, rayleigh=[4.0 * np.pi * f1, 0.0])                 # zeta = 1 in mode 1
    s = Settings(k=5, dt_fluid=dt_w / 5, t_end=6.0 / f1, scheme="serial-explicit", accelerator="constant")
    c = Coupling(s, LocalHandle("fluid", _HydrostaticFluid()), LocalHandle("structure", PlateAdapter()))
    c.initialize({"k": 5, "depth": 0.35, "spacing": 0.02}, cfg)
    recs = c.run()
    assert len(recs) == 240 and all(r.fluid_steps == 5 and r.structure_steps == 1 for r in recs)
    assert max(r.residual for r in recs) < 0.01                               # eq. 16 tracks the plate
    w_tip, w_fixed = _tips(c, plate)
    w_flat = _tips(c, plate, c.s_desc["kinematics"]["gate"])[1]
    assert w_flat < -1e-3
    assert w_tip == pytest.approx(w_fixed, rel=1e-4) and w_tip == pytest.approx(w_flat, rel=0.01)


def _tips(c, plate, kin=None):
    """(the coupled run's tip deflection, the static tip deflection under the stand-in's pressures at the
    particle positions of ``kin``, by default the run's last)."""
    pi = plate_interface(c.s_desc["structures"][0], 0.02)
    tip = plate.edge_nodes("x1")
    kin = c.kin["gate"] if kin is None else kin
    z = pi.positions(kin["x"], kin["theta"])[:, 2]
    p = np.where(pi.wetted["top"], 1000.0 * 9.81 * np.maximum(0.35 - z, 0.0), 0.0)
    f = -(p * pi.area["top"])[:, None] * pi.face_normals(kin["theta"])["top"]
    w_static = plate.solve_static(pi.nodal_loads(None, None, f).ravel())[0::3][tip].mean()
    return ((c.kin["gate"]["x"] - pi.nodes_ref) @ AXES[2])[tip].mean(), w_static


@pytest.mark.parametrize("accelerator", ["iqn-ils", "aitken"])
def test_implicit_coupling_of_the_plate_converges_and_settles_alike(accelerator):
    """The implicit scheme with the plate's (nn, 3) kinematics packed and unpacked by the coupling engine:
    every window converges to coupling.tolerance, and the tip settles on the same fixed point as the
    explicit run (the static solution of the pressures at the settled particle positions)."""
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle
    from coupler.schemes.settings import Settings

    plate = sf.Plate(a=A, b=B, thickness=H, E=5.0e7, nu=0.3, density=2000.0, nx=8, ny=6)
    f1 = plate.natural_frequencies(1)[0][0]
    dt_w = 1.0 / f1 / 20
    cfg = _config(dt=dt_w, rayleigh=[4.0 * np.pi * f1, 0.0])
    s = Settings(k=5, dt_fluid=dt_w / 5, t_end=4.0 / f1, scheme="implicit", accelerator=accelerator,
                 tolerance=1e-6, max_iterations=30)
    c = Coupling(s, LocalHandle("fluid", _HydrostaticFluid()), LocalHandle("structure", PlateAdapter()))
    c.initialize({"k": 5, "depth": 0.35, "spacing": 0.02}, cfg)
    recs = c.run()
    assert len(recs) == 80 and all(r.converged for r in recs) and max(r.residual for r in recs) <= 1e-6
    assert max(r.iterations for r in recs) < 30 and sum(r.iterations for r in recs) > len(recs)
    w_tip, w_fixed = _tips(c, plate)
    assert w_fixed < -1e-3 and w_tip == pytest.approx(w_fixed, rel=1e-4)


def test_a_plate_in_the_3d_mps_fluid_buoyancy_and_force_balance():
    """The real 3D MPS fluid (built-in hydrostatic_3d, l0 = 0.02 m) and the plate adapter behind the coupling
    engine (serial-explicit, k = 5, 40 windows): a stiff horizontal plate 0.2 x 0.2 x 0.04 m clamped on all
    edges, submerged at mid-depth. Every window, the nodal loads carry exactly the force the fluid exerts on
    the plate's particles (eq. 3 reaction; normal part to round-off, the in-plane part nil); its mean over
    windows 10-39 is the buoyancy rho g V within 15 % (measured -0.6 %), and the plate's mean centre deflection
    is the static one of the mean load within 2 % (measured 0.07 %: the stiff plate follows quasi-statically)."""
    from adapters.mps import MPSAdapter
    from adapters.spec import Scene
    from mpsfem.scene import load_scene
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle
    from coupler.schemes.settings import Settings

    sc = Scene.coerce(load_scene("hydrostatic_3d", ["output.frames=false"]))
    tab = _table(origin=[0.05, 0.05, 0.14], axis_a=[1.0, 0.0, 0.0], axis_b=[0.0, 1.0, 0.0], length=0.2, width=0.2,
                 thickness=0.04, elements=8, elements_width=8, clamped=["x0", "x1", "y0", "y1"], density=1000.0,
                 youngs_modulus=1e9)
    got = []
    plate = PlateAdapter()
    c = Coupling(Settings(k=5, dt_fluid=1e-3, t_end=0.2, scheme="serial-explicit", accelerator="constant"),
                 LocalHandle("fluid", MPSAdapter()), LocalHandle("structure", plate),
                 on_window=lambda rec, fo, so: got.append((fo["loads"]["gate"], fo["interface"]["gate"]["force_fluid"],
                                                           so["output"]["gate"]["centre_deflection"])))
    c.initialize({"scene": sc.to_dict(("scene", "fluid", "tank", "walls", "probes", "output")), "dt": 1e-3},
                 {"scene": {"scene": {"dim": 3}, "structure": dict(_SETTINGS, dt=5e-3), "structures": [tab]},
                  "dt": 5e-3})
    assert c.f_desc["n_structure_particles"] == 200                          # 10 x 10 stations, 2 layers
    c.run()
    assert len(got) == 40
    p = plate.plates["gate"]
    for loads, force_fluid, _ in got:
        F, _ = p.frame.nodal_resultant(loads)
        assert F[2] == pytest.approx(force_fluid[2], rel=1e-12, abs=1e-12)
        assert np.abs(force_fluid[:2]).max() < 1e-3 * abs(force_fluid[2])
    Fz = np.array([g[1][2] for g in got[10:]])
    assert Fz.mean() == pytest.approx(1000.0 * 9.81 * 0.2 * 0.2 * 0.04, rel=0.15)
    mean_load = np.mean([g[0] for g in got[10:]], axis=0)
    w_static = p.point(p.plate.solve_static(mean_load.ravel()), (0.1, 0.1))[0]
    w_mean = np.mean([g[2] for g in got[10:]])
    assert w_static > 0.0 and w_mean == pytest.approx(w_static, rel=0.02)


@pytest.mark.parametrize("membrane", [False, True])
def test_run_coupled_writes_a_3d_plate_run(tmp_path, membrane):
    """run_coupled (one process, the results recorder) of a typed 3D scene with a plate (bending only, or with
    its membrane): results.h5 holds the plate's samples in 3D (nodes (nn, 3), the centre of an all-clamped plate
    as its tip) and its checkpoints, from which a restart repeats the run bit for bit."""
    import dataclasses
    import shutil

    import h5py

    from adapters.plate import PlateSpec
    from adapters.spec import Scene
    from mpsfem.scene import load_scene
    from coupler.runs.coupled import run_coupled

    sc = Scene.coerce(load_scene("hydrostatic_3d", ["output.frames=false", "scene.t_end=0.03"]))
    ref = Scene.coerce(load_scene("dam_break_plate"))            # [structure] and [coupling] of a built-in scene
    tab = _table(origin=[0.05, 0.05, 0.14], axis_a=[1.0, 0.0, 0.0], axis_b=[0.0, 1.0, 0.0], length=0.2, width=0.2,
                 thickness=0.04, elements=8, elements_width=8, clamped=["x0", "x1", "y0", "y1"], density=1000.0,
                 youngs_modulus=1e9, membrane=membrane)
    scene = dataclasses.replace(
        sc, fluid=dataclasses.replace(sc.fluid, dt=1e-3), structures=(PlateSpec.from_dict(tab, "structures.0"),),
        structure=dataclasses.replace(ref.structure, adapter="plate", dt=5e-3),
        coupling=dataclasses.replace(ref.coupling, k=5, checkpoint_interval=0.01, checkpoint_keep=5),
        order=(*sc.order, "structures", "structure", "coupling"))
    first, again = tmp_path / "first", tmp_path / "again"
    res = run_coupled(scene, first, quiet=True)
    assert res.status == "completed" and res.steps == 30
    with h5py.File(first / "results.h5") as f:
        g = f["structure/gate"]
        assert g["nodes"].shape == (7, 81, 3) and g["tip"].shape == (7, 3) and "rotation" not in g
        assert np.allclose(g["tip"][-1][:2], 0.0) and g["tip"][-1][2] != 0.0      # the centre moves along n = z
        assert np.allclose(np.asarray(g.attrs["root"]), [0.05, 0.15, 0.14])
        assert f["coupling/windows/load"].shape == (6,)
    assert (first / "structure.xdmf").exists()
    # a restart from the earliest checkpoint repeats the rest of the run bit for bit
    shutil.copytree(first, again)
    ckpt = sorted((again / "checkpoints").glob("*.ckpt"))[0]
    assert run_coupled(scene, again, quiet=True, restart=ckpt).status == "completed"
    with h5py.File(first / "results.h5") as a, h5py.File(again / "results.h5") as b:
        for key in ("structure/gate/nodes", "structure/gate/tip", "coupling/windows/load"):
            assert np.array_equal(a[key][()], b[key][()]), key


def _one_sided_3d(l0, dt, periods):
    """Water 0.3 m deep on one side of a vertical cantilever plate (0.4 m tall, h = 2 l0, clamped at the floor,
    spanning the 0.2 m width of the tank) in the 3D MPS fluid, serial-explicit k = 5, critically damped in mode 1,
    for ``periods`` periods. Returns the window-mean normal load and tip deflection over the second half of the
    run, and the static tip of the same plate under the hydrostatic pressure of a depth ``H`` (a function)."""
    from adapters.mps import MPSAdapter
    from adapters.spec import Scene
    from mpsfem.scene import load_scene
    from coupler.schemes.coupling import Coupling
    from coupler.schemes.handles import LocalHandle
    from coupler.schemes.settings import Settings

    depth, a, b, h = 0.3, 0.4, 0.2, 2 * l0
    sc = Scene.coerce(load_scene("hydrostatic_3d", [
        "output.frames=false", f"fluid.spacing={l0}", f"fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.2, {b}, {depth}]]",
        f"tank.interior=[[0.0, 0.0, 0.0], [0.3, {b}, 0.45]]"]))
    plate = sf.Plate(a=a, b=b, thickness=h, E=1e9, nu=0.3, density=8000.0, nx=8, ny=4)
    f1 = plate.natural_frequencies(1)[0][0]
    tab = _table(origin=[0.2 + h / 2, 0.0, 0.0], length=a, width=b, thickness=h, elements=8, elements_width=4,
                 density=8000.0, youngs_modulus=1e9, rayleigh=[4.0 * np.pi * f1, 0.0])   # top face towards -x
    got = []
    c = Coupling(Settings(k=5, dt_fluid=dt, t_end=periods / f1, scheme="serial-explicit", accelerator="constant"),
                 LocalHandle("fluid", MPSAdapter()), LocalHandle("structure", PlateAdapter()),
                 on_window=lambda rec, fo, so: got.append((fo["loads"]["gate"][:, 0].sum(),
                                                           so["output"]["gate"]["tip_deflection"])))
    c.initialize({"scene": sc.to_dict(("scene", "fluid", "tank", "walls", "probes", "output")), "dt": dt},
                 {"scene": {"scene": {"dim": 3}, "structure": dict(_SETTINGS, dt=5 * dt), "structures": [tab]},
                  "dt": 5 * dt})
    c.run()
    late = got[len(got) // 2:]
    pi = plate_interface(c.s_desc["structures"][0], l0)
    z = pi.reference_positions()[:, 2]

    def static_tip(H):
        p = np.where(pi.wetted["top"], 1000.0 * 9.81 * np.maximum(H - z, 0.0), 0.0)
        f = -(p * pi.area["top"])[:, None] * pi.face_normals(np.zeros((pi.n_nodes, 3)))["top"]
        return c.structure.p.plates["gate"].point(plate.solve_static(pi.nodal_loads(None, None, f).ravel()),
                                                  (a, b / 2))[0]

    return -np.mean([g[0] for g in late]), np.mean([g[1] for g in late]), static_tip


def test_one_sided_hydrostatic_plate_in_the_3d_mps_fluid():
    """l0 = 0.02 m, dt = 1e-3 s, 4 periods. The settled normal load is the hydrostatic force of the depth
    H - l0/2 (the free surface of the particles sits half a spacing below the fluid block's top),
    rho g b (H - l0/2)^2 / 2, within 2 % (measured -0.25 %); the tip deflection lies between the static
    plate's under the depths H - l0/2 (where the particles' pressure vanishes) and H (the block's top),
    within 5 % of the former: measured 1.031 and 0.908 of them. Against the geometric depth H the deflection
    converges slowly with l0 (9.2 % -> 7.1 % low at 0.01 m, the slow test below), as the MPS free surface's
    half-spacing offset does."""
    l0, depth, b = 0.02, 0.3, 0.2
    F, w, static_tip = _one_sided_3d(l0, 1e-3, 4.0)
    assert F == pytest.approx(1000.0 * 9.81 * b * (depth - l0 / 2) ** 2 / 2, rel=0.02)
    assert static_tip(depth) < w < static_tip(depth - l0 / 2) < 0.0
    assert w == pytest.approx(static_tip(depth - l0 / 2), rel=0.05)


@pytest.mark.slow
def test_one_sided_hydrostatic_plate_in_the_3d_mps_fluid_fine():
    """l0 = 0.01 m (12000 fluid particles, a plate of h = 0.02 m), dt = 5e-4 s, 8 periods, several minutes:
    measured load 0.990 of rho g b (H - l0/2)^2 / 2, tip 0.992 of the static plate's at the depth H - l0/2
    and 0.929 of the one at H."""
    l0, depth, b = 0.01, 0.3, 0.2
    F, w, static_tip = _one_sided_3d(l0, 5e-4, 8.0)
    assert F == pytest.approx(1000.0 * 9.81 * b * (depth - l0 / 2) ** 2 / 2, rel=0.02)
    assert w == pytest.approx(static_tip(depth - l0 / 2), rel=0.05)
    assert w / static_tip(depth) == pytest.approx(0.929, abs=0.02)
