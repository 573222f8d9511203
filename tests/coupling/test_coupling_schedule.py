"""Coupling schedule: eq. 15 window mean, k:1 step counts, dt checks, added-mass detection, implicit."""
import logging

import numpy as np
import pytest

from adapters import create
from adapters.mps import MPSAdapter
from coupler.runs.coupled import participant_configs, run_coupled
from mpsfem.scene import SceneError, load_scene
from coupler.schemes.accelerators import Aitken
from coupler.schemes.coupling import Coupling, _pack, _unpack, predict
from coupler.schemes.handles import LocalHandle
from coupler.schemes.records import WindowRecord
from coupler.schemes.settings import AddedMassInstability, CouplingError, Settings
from mpsfem.scene import resolve  # the schema fills in every default

import h5py

BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 10, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}


# still water 0.2 m deep on the left of the dam_break_plate plate only (its left face at x = 0.48 m)
ONE_SIDED = ["fluid.regions.0.box=[[0.0, 0.0], [0.48, 0.2]]", "output.frames=false", "coupling.checkpoint_interval=0"]


def _toy(ratio, scheme, accelerator="iqn-ils", t_end=0.3, tol=1e-6, k=5):
    m_s = BEAM["density"] * BEAM["thickness"]
    s = Settings(k=k, dt_fluid=0.002, t_end=t_end, scheme=scheme, accelerator=accelerator, tolerance=tol)
    c = Coupling(s, LocalHandle("fluid", create("fluid", "added_mass")),
                 LocalHandle("structure", create("structure", "beam")))
    c.initialize({"options": {"added_mass": ratio * m_s, "pressure": 100.0}},
                 {"scene": resolve({"scene": {"name": "toy", "t_end": 1.0},
                                   "structure": {"dt": k * 0.002}, "structures": [BEAM]}), "dt": k * 0.002})
    return c


def test_dt_checks():
    with pytest.raises(SceneError) as e:
        load_scene("dam_break_plate", ["structure.dt=0.02"])
    assert e.value.key == "structure.dt" and "k x fluid.dt" in e.value.reason
    sc = load_scene("dam_break_plate", ["coupling.k=4"])
    assert sc["structure"]["dt"] == pytest.approx(0.004)  # derived from fluid.dt
    sc = load_scene("dam_break_plate", ['fluid.dt="auto"', "structure.dt=0.006", "coupling.k=3"])
    assert sc["fluid"]["dt"] == pytest.approx(0.002)  # derived from structure.dt
    sc = load_scene("dam_break_plate", ["structure.dt=0.01"])  # consistent: accepted
    assert sc["coupling"]["k"] == 10
    with pytest.raises(SceneError, match="coupling"):
        load_scene("hydrostatic", ["coupling.k=3"])


def test_window_load_is_mean_of_k_step_loads(monkeypatch):
    """eq. 15: the load the fluid returns is the mean of the loads of its k steps."""
    sc = load_scene("dam_break_plate", ["fluid.spacing=0.04", "structures.0.thickness=0.08"])
    fcfg, scfg = participant_configs(sc)
    beam = create("structure", "beam")
    desc = beam.initialize(scfg)
    fcfg.update(structures=desc["structures"], kinematics=desc["kinematics"])
    fl = MPSAdapter()
    fl.initialize(fcfg)
    calls = []

    def fake_loads(states):
        calls.append(1)
        return {"plate": np.full((16, 3), float(len(calls)))}, {"plate": (np.zeros(2), np.zeros(2))}

    monkeypatch.setattr(fl, "_loads", fake_loads)
    out = fl.advance(0, 0.0, 0.01, {"kinematics": desc["kinematics"]})
    assert len(calls) == 10 and fl.output()["stats"]["steps"] == 10 and set(out) == {"loads"}
    assert np.allclose(out["loads"]["plate"], 5.5)  # (1 + ... + 10) / 10


def test_k_to_1_step_counts_and_records(tmp_path):
    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.05", "coupling.k=5"]), tmp_path, quiet=True)
    assert res.status == "completed" and res.steps == 50
    with h5py.File(tmp_path / "results.h5") as f:
        w = f["coupling/windows"]
        assert len(w["window"]) == 10
        assert np.all(w["fluid_steps"][()] == 5) and np.all(w["structure_steps"][()] == 1)
        assert np.allclose(w["t"][()], 0.005 * np.arange(1, 11))
        assert np.all(w["iterations"][()] == 1)
        assert f["structure/plate/time"].shape[0] == 11
        assert f.attrs["processes"] == "single"


def test_added_mass_instability_detected_and_named():
    c = _toy(5.0, "serial-explicit")
    with pytest.raises(AddedMassInstability) as e:
        c.run()
    msg = str(e.value)
    assert "added-mass instability" in msg and 'scheme = "implicit"' in msg
    assert len(c.records) < 15
    stable = _toy(0.3, "serial-explicit")
    stable.run()
    assert len(stable.records) == 30
    assert max(r.residual for r in stable.records) < 0.05


@pytest.mark.parametrize("accelerator,mean_iter", [("iqn-ils", 6.0), ("aitken", 16.0)])
def test_implicit_converges_where_explicit_fails(accelerator, mean_iter):
    c = _toy(5.0, "implicit", accelerator)
    c.run()
    its = [r.iterations for r in c.records]
    assert len(c.records) == 30
    assert all(r.residual <= 1e-6 for r in c.records)
    assert np.mean(its) < mean_iter
    ref = _toy(5.0, "implicit", "constant", tol=1e-10)
    ref.s.relaxation, ref.s.max_iterations = 0.1, 400
    ref.acc.omega = 0.1
    ref.run()
    tip, tip_ref = c.kin["plate"]["x"][-1], ref.kin["plate"]["x"][-1]
    assert abs(tip[0] - tip_ref[0]) < 1e-5 * abs(tip_ref[0])
    assert abs(tip_ref[0]) > 1e-3


def _reference_tip(ratio, t_end=0.3, k=5):
    """Tip x of the toy solved window by window with the exact interface Jacobian: the toy is
    linear, so d = S(F(d)) is J d + b; J by unit perturbations of each unknown, then one solve."""
    c = _toy(ratio, "implicit", "constant", t_end=t_end, k=k)
    dt = k * 0.002
    tips = []
    for w in range(c.n_windows):
        c.fluid.save_state()
        c.structure.save_state()
        start = c.kin
        d0 = _pack(start, c.names, c.scale)

        def fs(d):
            c.fluid.restore_state()
            c.structure.restore_state()
            fo = c.fluid.advance(w, w * dt, dt, {"kinematics": start, "end": _unpack(d, c.names, c.sizes, c.scale)})
            so = c.structure.advance(w, w * dt, dt, {"loads": fo["loads"]})
            return _pack(so["kinematics"], c.names, c.scale), so

        f0, _ = fs(d0)
        J = np.stack([fs(d0 + e)[0] - f0 for e in np.eye(len(d0))], axis=1)
        d = np.linalg.solve(np.eye(len(d0)) - J, f0 - J @ d0)
        d_tilde, so = fs(d)
        assert np.linalg.norm(d_tilde - d) <= 1e-6 * np.linalg.norm(d - d0)  # converged to round-off
        c.kin = so["kinematics"]
        tips.append(c.kin["plate"]["x"][-1, 0] - BEAM["root"][0])
    return np.array(tips)


# mean iterations a window measured on the toy at tolerance 1e-6 (docs/coupling.md): iqn-ils 3.9, 5.1,
# 5.9 at ratios 5, 100, 1000; aitken 10.5, 36.3, 55.9 (it needs more than the default 30 at 100 and 1000)
@pytest.mark.parametrize("accelerator,ratio,mean_iter,max_iter", [
    ("iqn-ils", 5.0, 5.0, 30), ("iqn-ils", 100.0, 7.0, 30), ("iqn-ils", 1000.0, 8.0, 30),
    ("aitken", 5.0, 13.0, 30), ("aitken", 100.0, 45.0, 80), ("aitken", 1000.0, 70.0, 100)])
def test_implicit_converges_at_any_added_mass_ratio(accelerator, ratio, mean_iter, max_iter):
    """Every window converges at m_a/m_s = 5, 100 and 1000, and the tip follows the exact
    (monolithic) solution of the same windows; before the fix, ratio 100 hit the 30-iteration cap
    in every window and the tip grew to 1e97 m."""
    c = _toy(ratio, "implicit", accelerator)
    c.s.max_iterations = max_iter
    tips = []
    for _ in range(c.n_windows):
        c.step_window()
        tips.append(c.kin["plate"]["x"][-1, 0] - BEAM["root"][0])
    assert len(c.records) == 30
    assert max(r.residual for r in c.records) <= 1e-6
    assert np.mean([r.iterations for r in c.records]) < mean_iter
    ref = _reference_tip(ratio)
    # bounded: within the static deflection p L^4 / (8 EI) = 0.12 m, and the exact solution's
    assert np.abs(ref).max() < 0.12
    assert np.abs(np.array(tips) - ref).max() < 1e-4 * np.abs(ref).max()
    assert c.nonconverged == 0 and all(r.converged == 1 for r in c.records)


def test_single_aitken_factor_is_slow_where_one_per_field_is_not():
    """The textbook Aitken (one factor for all unknowns) at m_a/m_s = 100 misses 30 iterations
    where the per-field factors converge (the rotations and axial motion, which the toy fluid does
    not load, converge only by 1 - omega an iteration under the one small factor)."""
    one = _toy(100.0, "implicit", "aitken", t_end=0.1)
    one.acc = Aitken(0.5)
    one.s.on_nonconvergence, one.s.newton_fallback, one.s.window_splits = "warn", False, 0  # the accelerator alone
    one.run()
    per_field = _toy(100.0, "implicit", "aitken", t_end=0.1)
    per_field.s.max_iterations, per_field.s.newton_fallback, per_field.s.window_splits = 80, False, 0
    per_field.run()
    assert one.nonconverged >= 5
    assert per_field.nonconverged == 0


class _Messages(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def test_nonconvergence_stops_by_default_and_warn_counts():
    c = _toy(100.0, "implicit", "iqn-ils")
    c.s.max_iterations, c.s.newton_fallback, c.s.window_splits = 3, False, 0
    with pytest.raises(CouplingError) as e:
        c.run()
    msg = str(e.value)
    assert e.value.status == "diverged"
    assert "did not converge in window 0" in msg and "coupling.max_iterations" in msg
    assert 'on_nonconvergence = "warn"' in msg
    assert c.records == [] and c.nonconverged == 1  # the unconverged window is not accepted
    w = _toy(100.0, "implicit", "iqn-ils", t_end=0.05)
    w.s.max_iterations, w.s.on_nonconvergence, w.s.newton_fallback, w.s.window_splits = 3, "warn", False, 0
    seen = _Messages()
    logging.getLogger("mpsfem").addHandler(seen)
    try:
        w.run()
    finally:
        logging.getLogger("mpsfem").removeHandler(seen)
    bad = [r for r in w.records if not r.converged]
    assert len(w.records) == 5 and w.nonconverged == len(bad) >= 1
    assert all(r.iterations in (3, 4) and r.residual > 1e-6 for r in bad)  # 4: the best iterate re-run
    warned = [m for m in seen.messages if "did not converge" in m]
    assert len(warned) == len(bad) and "residual" in warned[0]


def test_unconverged_window_accepts_its_best_iterate():
    """With "warn" a window at max_iterations is accepted at its best iterate: constant relaxation
    0.5 at m_a/m_s = 100 overshoots more at every iteration, so the predictor (iteration 1) is the
    best, and it is re-run once more (4 iterations recorded for max_iterations = 3)."""
    runs = {}
    for n in (1, 3):
        c = _toy(100.0, "implicit", "constant", t_end=0.01)
        c.s.max_iterations, c.s.on_nonconvergence, c.s.newton_fallback, c.s.window_splits = n, "warn", False, 0
        c.run()
        runs[n] = c
    one, three = runs[1].records[0], runs[3].records[0]
    assert one.iterations == 1 and three.iterations == 4 and not three.converged
    assert three.residual == pytest.approx(one.residual, rel=1e-12)
    assert np.allclose(runs[3].kin["plate"]["x"], runs[1].kin["plate"]["x"], rtol=0, atol=1e-15)


def test_newton_fallback_converges_what_the_accelerator_does_not():
    """Constant relaxation 0.5 at m_a/m_s = 100 diverges (the predictor stays its best iterate);
    with ``newton_fallback`` each window goes on from there by Newton's method on the finite-
    difference Jacobian (63 evaluations, one per interface unknown) and converges, on the toy's
    linear fluid in one or two Newton steps, to the monolithic solution of the window."""
    c = _toy(100.0, "implicit", "constant", t_end=0.03)
    c.s.max_iterations = 3
    tips = []
    for _ in range(c.n_windows):
        c.step_window()
        tips.append(c.kin["plate"]["x"][-1, 0] - BEAM["root"][0])
    n = 3 * c.sizes["plate"]
    assert c.nonconverged == 0 and c.newton_windows == len(c.records) == 3
    assert all(r.converged and r.residual <= 1e-6 for r in c.records)
    assert all(3 + n < r.iterations <= 3 + n + 3 for r in c.records)
    ref = _reference_tip(100.0)[:3]
    assert np.abs(np.array(tips) - ref).max() < 1e-4 * np.abs(ref).max()


def test_trust_region_halves_a_step_that_leaves_it():
    """``_trusted``: a step whose farthest node would land 3 spacings from the predictor is halved
    until it lands within trust_region = 0.5 spacings (1/8 of it here); inside, or without a fluid
    spacing, a step is kept."""
    c = _toy(100.0, "implicit", "iqn-ils", t_end=0.01)
    guess = predict(c.kin, 0.01)
    d = _pack(guess, c.names, c.scale)
    step = np.zeros_like(d)
    step[2 * (c.sizes["plate"] - 1)] = 0.03  # the tip node's x, 3 spacings of 0.01 m
    assert np.array_equal(c._trusted(d, d + step, guess), d + step)  # the toy fluid reports no spacing
    c.f_desc = dict(c.f_desc, spacing=0.01)
    assert np.allclose(c._trusted(d, d + step, guess), d + step / 8) and c.trust_cuts == 1
    assert np.array_equal(c._trusted(d, d + step / 20, guess), d + step / 20) and c.trust_cuts == 1


@pytest.mark.parametrize("policy", ["stop", "warn"])
def test_nonconverged_windows_in_results(tmp_path, policy):
    sc = load_scene("dam_break_plate", ONE_SIDED + ["scene.t_end=0.02", "coupling.scheme=\"implicit\"",
                                                    "coupling.tolerance=1e-14", "coupling.max_iterations=2",
                                                    "coupling.newton_fallback=false", "coupling.window_splits=0",
                                                    f"coupling.on_nonconvergence=\"{policy}\""])
    res = run_coupled(sc, tmp_path, quiet=True)
    with h5py.File(tmp_path / "results.h5") as f:
        status, n_bad = f.attrs["status"], int(f.attrs["nonconverged_windows"])
        conv = f["coupling/windows/converged"][()]
    if policy == "stop":
        assert res.status == status == "diverged" and "coupling.max_iterations" in res.message
        assert n_bad == 1 and len(conv) == 0
    else:
        assert res.status == status == "completed"
        assert n_bad == len(conv) == 2 and not conv.any()


def _feed(loads, **settings):
    """The oscillation detector of an explicit toy run fed window loads (N/m) one by one."""
    c = _toy(0.3, "serial-explicit")
    for k, v in settings.items():
        setattr(c.s, k, v)
    found = []
    for w, L in enumerate(loads):
        c.records.append(WindowRecord(w, 0.01 * (w + 1), 5, 1, 1, 0.0, 0.0, 0.0, 0, 0.0, 1, float(L)))
        c._check_oscillation()
        if c.oscillation is not None and not found:
            found.append(w)
    return c, found


def test_oscillation_detector_on_window_loads():
    n = np.arange(60)
    rng = np.random.default_rng(1)
    # a limit cycle (+-8 % about 200 N/m) starting at window 20 after a smooth ramp: found once,
    # 12 windows of alternation after it started, with the swing and the advice
    cyc = np.where(n < 20, 200.0 * n / 20, 200.0 + 16.0 * (-1.0) ** n)
    c, found = _feed(cyc)
    assert found == [20 + 12]
    o = c.oscillation
    assert o["swing"] == pytest.approx(32.0) and o["relative_swing"] == pytest.approx(0.16, rel=0.01)
    assert 'scheme = "implicit"' in o["message"] and "coupling.k" in o["message"]
    assert "acceleration_relaxation" in o["message"]
    # not reported: white noise of the same size (alternates in runs of a few windows only), an
    # alternation below the threshold (+-0.5 %), a growing or decaying smooth load, a cycle that
    # is too short (8 windows), or the detector switched off
    assert _feed(200.0 + 16.0 * rng.standard_normal(60))[1] == []
    assert _feed(200.0 + 1.0 * (-1.0) ** n)[1] == []
    assert _feed(200.0 * np.exp(0.05 * n))[1] == []
    assert _feed(np.where((n > 30) & (n < 39), 200.0 + 16.0 * (-1.0) ** n, 200.0))[1] == []
    assert _feed(cyc, oscillation_windows=0)[1] == []


def _one_sided(tmp_path, name, *extra):
    sc = load_scene("dam_break_plate", ONE_SIDED + ["scene.t_end=0.4"] + list(extra))
    res = run_coupled(sc, tmp_path / name, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / name / "results.h5") as f:
        return (str(f.attrs["oscillation"]), f["coupling/windows/load"][()], f["structure/plate/tip"][()],
                (tmp_path / name / "run.log").read_text())


def test_one_sided_plate_limit_cycle_detected_and_relaxed_away(tmp_path):
    """Water 0.2 m deep on one side of the plate: serial-explicit coupling sits in a limit cycle
    (the window load alternates between about 330 and 30 N/m, measured), reported once; with the
    acceleration handed to eq. 16 under-relaxed (beta = 0.5) the cycle is gone and the response is
    the implicit one."""
    osc, L, tip, log = _one_sided(tmp_path, "explicit")
    assert "oscillation" in osc and 'scheme = "implicit"' in osc
    assert log.count("explicit-coupling oscillation") == 1
    swing = np.abs(np.diff(L[10:]))
    assert np.median(swing) > 0.5 * np.abs(L[10:]).mean()
    osc_r, L_r, tip_r, _ = _one_sided(tmp_path, "relaxed", "coupling.acceleration_relaxation=0.5")
    osc_i, L_i, tip_i, _ = _one_sided(tmp_path, "implicit", "coupling.scheme=\"implicit\"",
                                      "coupling.on_nonconvergence=\"warn\"")
    assert osc_r == "" and osc_i == ""
    assert np.median(np.abs(np.diff(L_r[10:]))) < 0.05 * np.abs(L_r[10:]).mean()
    hydro = 0.5 * 1000.0 * 9.81 * 0.2 ** 2  # rho g H^2 / 2 on the wet face
    for load in (L, L_r, L_i):  # the mean of the cycle is not biased
        assert abs(np.abs(load[20:]).mean() - hydro) < 0.05 * hydro
    defl = np.abs(tip_i[:, 0] - tip_i[0, 0]).max()
    assert defl > 2e-3
    off = np.abs(tip[:, 0] - tip_i[:, 0]).max()
    off_r = np.abs(tip_r[:, 0] - tip_i[:, 0]).max()
    print(f"deflection {defl:.3e}, explicit off {off:.3e}, relaxed off {off_r:.3e}")
    assert off_r < 0.5 * off and off_r < 0.04 * defl


def test_parallel_explicit_lags_the_load_by_one_window():
    ser = _toy(0.3, "serial-explicit", t_end=0.01)
    ser.run()
    par = _toy(0.3, "parallel-explicit", t_end=0.01)
    par.run()
    assert np.abs(ser.kin["plate"]["x"] - np.asarray(BEAM["root"])).max() > 0  # moved
    assert np.allclose(par.kin["plate"]["v"], 0.0)  # first window: structure saw no load yet


def test_plate_thinner_than_two_layers_refused():
    with pytest.raises(SceneError) as e:
        load_scene("dam_break_plate", ["fluid.spacing=0.03"])
    assert e.value.key == "structures.0.thickness" and "two particle layers" in e.value.reason


def test_joined_halves_make_one_window():
    """``_joined``: the window load is the time mean of its parts' loads (eq. 15 over all its fluid
    steps: 1 and 3 steps here), frames and probe samples are kept in order, step counts and wall
    times add up, and the rest (kinematics, PPE counts so far) is the second part's."""
    from coupler.schemes.coupling import _joined

    a = {"loads": {"p": np.full((2, 3), 4.0)}, "interface": {"p": {"force_fluid": np.array([1.0, 0.0])}},
         "frames": [{"time": 0.1}], "probes": {"time": np.array([0.1]), "values": np.array([[1.0]])},
         "stats": {"steps": 1, "wall": 0.5, "ppe_missed": 0}, "kinematics": "a"}
    b = {"loads": {"p": np.zeros((2, 3))}, "interface": {"p": {"force_fluid": np.array([5.0, 4.0])}},
         "frames": [{"time": 0.2}], "probes": {"time": np.array([0.2, 0.3]), "values": np.array([[2.0], [3.0]])},
         "stats": {"steps": 3, "wall": 1.0, "ppe_missed": 2}, "kinematics": "b"}
    j = _joined(a, b, 0.25)
    assert np.allclose(j["loads"]["p"], 1.0) and np.allclose(j["interface"]["p"]["force_fluid"], [4.0, 3.0])
    assert [f["time"] for f in j["frames"]] == [0.1, 0.2]
    assert j["probes"]["time"].tolist() == [0.1, 0.2, 0.3] and j["probes"]["values"].shape == (3, 1)
    assert j["stats"] == {"steps": 4, "wall": 1.5, "ppe_missed": 2} and j["kinematics"] == "b"


def test_split_windows_keep_every_fluid_step(tmp_path):
    """A window that does not converge is taken again as two halves, each of which splits again
    (window_splits = 2): the window k = 10 of the one-sided plate becomes parts of 2, 3, 2 and 3
    fluid steps, and results.h5 still holds every fluid step once (steps, probe samples), the
    structure steps of the parts and each window's mean load."""
    sc = load_scene("dam_break_plate", ONE_SIDED + ["scene.t_end=0.02", "coupling.scheme=\"implicit\"",
                                                    "coupling.tolerance=1e-14", "coupling.max_iterations=2",
                                                    "coupling.newton_fallback=false",
                                                    "coupling.on_nonconvergence=\"warn\""])
    res = run_coupled(sc, tmp_path, quiet=True)
    with h5py.File(tmp_path / "results.h5") as f:
        w = {k: f["coupling/windows"][k][()] for k in ("fluid_steps", "structure_steps", "iterations", "load")}
        n_probe = len(f["probes/plate_foot/time"][()])
        splits = int(f.attrs["split_windows"])
    assert res.status == "completed"
    assert w["fluid_steps"].tolist() == [10, 10] and w["structure_steps"].tolist() == [4, 4]
    assert n_probe == 20 and splits == 2 * 3  # each window: itself, then its two halves
    assert w["iterations"].tolist() == [2 + 2 * (2 + 2 * 2)] * 2 and np.isfinite(w["load"]).all()
