"""Stability at the extremes (issue 6, item 3) and "model only what a scene requires" (item 4).

Every case is coarse (the 0.02 m dam break, the 548-particle dam_break_plate in one process,
the 60-element seed plate alone) and asserts either a bounded, physically sane result or a clear
early diagnosis, and no NaN in what is written. The limits found are in docs/accuracy.md,
"Stability at the extremes".

Covered elsewhere, not repeated here:
* density ratio 0.01, serial-explicit, stopped with the added-mass message naming implicit
  coupling: tests/coupling/test_coupling_added_mass.py::test_light_plate_explicit_is_stopped_with_the_cause;
  ratio 2.5 (the scene's own plate) explicit with small residuals: ...::test_heavy_plate_explicit_stays_small;
* a fixed fluid dt above the Courant limit refused by `mpsfem validate` and `mpsfem run` (exit 2,
  one line naming fluid.dt) on the dam break, and fluid.courant > 0.5 refused:
  tests/app/test_scene_cli.py::test_bad_scene_is_one_line_naming_the_key_with_exit_code_2;
* a plate thinner than two particle layers refused (scene: tests/coupling/test_coupling_schedule.py::
  test_plate_thinner_than_two_layers_refused; mapping: tests/coupling/test_coupling_mapping.py).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from mpsfem import cli
from mpsfem.analysis import dam_break_errors
from coupler.runs.coupled import run_coupled
from coupler.runs.fluid import build_solver, run_fluid
from mpsfem.scene import load_scene
from coupler.runs.structure import run_structure

ROOT = Path(__file__).resolve().parents[2]
RHO_F = 1000.0  # fluid density of dam_break_plate
NO_XDMF = "output.xdmf=false"


def _coupled(tmp_path, name, *overrides):
    out = tmp_path / name
    res = run_coupled(load_scene("dam_break_plate", [NO_XDMF, *overrides]), out, quiet=True)
    with h5py.File(out / "results.h5") as f:
        data = {k: f[f"coupling/windows/{k}"][()] for k in ("residual", "iterations", "fluid_steps", "t")}
        data["tip"] = f["structure/plate/tip"][()]
        data["time"] = f["structure/plate/time"][()]
        data["status"] = f.attrs["status"]
        data["frames_finite"] = all(np.isfinite(g[d][()]).all() for g in f["fluid/frames"].values()
                                    for d in ("position", "velocity", "pressure"))
    return res, data


def _finite(d):
    return np.isfinite(d["tip"]).all() and np.isfinite(d["residual"]).all() and d["frames_finite"]


# =============================================================================== item 3
# ------------------------------------------------------------- density ratio, explicit
def test_explicit_residual_grows_as_the_plate_gets_lighter_but_stays_bounded_down_to_ratio_0_1(tmp_path):
    """Ratios 10 and 0.1 (2.5 and 0.01 are in test_coupling_added_mass.py): both complete with
    finite results; the eq. 16 residual (in plate thicknesses) grows as the plate gets lighter and
    at 0.1 it is large (0.14 h: the run is inaccurate) though under the stop limit 0.5 h."""
    peak, rmax = {}, {}
    for ratio in (10.0, 0.1):
        res, d = _coupled(tmp_path, f"ex_{ratio}", f"structures.0.density={ratio * RHO_F}", "scene.t_end=0.3")
        assert res.status == "completed", (ratio, res.message)
        assert _finite(d)
        assert len(d["residual"]) == 30
        rmax[ratio] = float(d["residual"].max())
        peak[ratio] = float(np.abs(d["tip"][:, 0]).max())
        assert 1e-3 < peak[ratio] < 0.03  # 1 mm .. 0.1 L: hit by the surge, no blow-up
    assert rmax[10.0] < 0.01  # measured 0.002
    assert 20 * rmax[10.0] < rmax[0.1]
    assert 0.05 < rmax[0.1] < 0.5  # measured 0.143: visible in /coupling/windows/residual


# ------------------------------------------------------------- density ratio, implicit
def test_implicit_iqn_ils_converges_every_window_at_ratio_0_1(tmp_path):
    res, d = _coupled(tmp_path, "im_0.1", f"structures.0.density={0.1 * RHO_F}", "scene.t_end=0.3",
                      "coupling.scheme=implicit", "coupling.accelerator=iqn-ils")
    assert res.status == "completed", res.message
    assert _finite(d)
    assert len(d["residual"]) == 30
    assert d["residual"].max() <= 1e-4  # the coupling tolerance: converged in every window
    assert d["iterations"].max() < 30  # never at max_iterations (measured at most 9, 2.7 on average)
    assert d["iterations"].max() > 1  # and it did iterate (the impact starts at about 0.2 s)
    assert 1e-3 < np.abs(d["tip"][:, 0]).max() < 0.03  # measured 3.3 mm at 0.25 s


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [0.03, 0.01, 0.005])
def test_implicit_iqn_ils_lowest_ratios(tmp_path, ratio):
    """Full run (0.6 s; 5-40 s each) with the default on_nonconvergence = "stop": every window
    converges (measured 4.1-4.3 iterations a window, at most 9). Before the fluid replayed its
    decisions in re-iterations, 0.01 and 0.005 had 3-4 of 60 windows at the 30-iteration cap."""
    res, d = _coupled(tmp_path, f"im_{ratio}", f"structures.0.density={ratio * RHO_F}", "coupling.scheme=implicit")
    assert res.status == "completed", res.message
    assert _finite(d)
    assert 1e-3 < np.abs(d["tip"][:, 0]).max() < 0.03  # measured 6.8-7.7 mm
    with h5py.File(tmp_path / f"im_{ratio}" / "results.h5") as f:
        assert int(f.attrs["nonconverged_windows"]) == 0
        assert f["coupling/windows/converged"][()].all()
    assert d["residual"].max() <= 1e-4
    assert d["iterations"].mean() < 6.0


# ------------------------------------------------------------- k from 1 to 100
@pytest.mark.parametrize("k, windows, lo, hi", [(1, 340, 8.5e-3, 1.1e-2), (100, 3, 1e-3, 8e-3)])
def test_k_1_and_100_give_finite_bounded_results(tmp_path, k, windows, lo, hi):
    """k = 1 (a structure step per fluid step): tip peak 9.76 mm at 0.336 s, near k = 10's 9.42 mm at
    0.35 s (`mpsfem run dam_break_plate --set coupling.k=1|10`; about 5.1 mm before the plate got the
    full reaction load); k = 100 (structure dt 0.1 s, 3 steps to 0.3 s): finite and bounded."""
    res, d = _coupled(tmp_path, f"k{k}", f"coupling.k={k}", "scene.t_end=0.34" if k == 1 else "scene.t_end=0.3")
    assert res.status == "completed", res.message
    assert _finite(d)
    assert len(d["residual"]) == windows
    assert (d["fluid_steps"] == k).all()
    assert lo < np.abs(d["tip"][:, 0]).max() < hi
    assert d["residual"].max() < 0.5


# ------------------------------------------------------------- Young's modulus
P, L, H = 3000.0, 3.0, 0.15  # plate_vibration: tip force released at t = 0, L, h


@pytest.mark.parametrize("E", [1e9, 1e10, 1e11, 1e12])
def test_stiff_plate_stays_stable_under_newmark(tmp_path, E):
    """E up to 1e12 Pa (f1 up to 52 Hz, 10 steps per period at dt = 0.002 s): the released plate
    starts at the linear static deflection P L^3 / (3 E I) and swings between +-that amplitude,
    neither growing (average-acceleration Newmark conserves energy) nor damped away."""
    res = run_structure(load_scene("plate_vibration", [f"structures.0.youngs_modulus={E}", "scene.t_end=0.5",
                                                       NO_XDMF]), tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        tip = f["structure/plate/tip"][()]
    assert tip.shape == (251, 2) and np.isfinite(tip).all()
    w0 = P * L ** 3 / (3 * E * H ** 3 / 12)
    assert tip[0, 0] == pytest.approx(w0, rel=0.01)
    assert tip[:, 0].max() <= 1.001 * tip[0, 0]
    assert tip[:, 0].min() <= -0.9 * tip[0, 0]  # measured -0.96 .. -0.996
    assert np.abs(tip[:, 1]).max() < 0.05 * tip[0, 0]


@pytest.mark.parametrize("E", [1e5, 1e6])
def test_very_soft_plate_newton_failure_is_diagnosed_naming_the_structure(tmp_path, capsys, E):
    """The 3000 N preload on a plate 1e4-1e3 times softer (P L^2 / EI = 960, 96) defeats
    Newton-Raphson even in 1/128 load increments: stopped at once, exit 3, the structure named."""
    out = tmp_path / "run"
    rc = cli.main(["run", "plate_vibration", "--out", str(out), "--quiet", "--set", f"structures.0.youngs_modulus={E}",
                   "--set", "scene.t_end=0.5"])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_DIVERGED
    assert 'structure "plate"' in err and "Newton-Raphson did not converge" in err
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["status"] == "diverged"
        assert 'structure "plate"' in f.attrs["message"]
        assert np.isfinite(f["structure/plate/tip"][()]).all()


@pytest.mark.parametrize("E", [1e5, 1e7])
def test_very_soft_plate_loaded_suddenly_completes_with_a_sane_large_deflection(tmp_path, E):
    """The same force applied at t = 0 on the plate at rest (dynamic, Newton per step, inertia
    helps): completes; the tip moves by metres, yet the chord never exceeds L by more than the
    axial strain P / (E h)."""
    res = run_structure(load_scene("plate_vibration", [f"structures.0.youngs_modulus={E}", "scene.t_end=0.5",
                                                       'structure.initial="rest"',
                                                       'structures.0.loads.0.release_time="never"', NO_XDMF]),
                        tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        tip, R = f["structure/plate/tip"][()], f["structure/plate/R"][()]
    assert np.isfinite(tip).all() and np.isfinite(R).all()
    assert tip[:, 0].max() > 1.0  # measured 1.37 (1e7) .. 1.51 m (1e5)
    assert tip[:, 0].min() > -1e-6  # pushed one way only
    assert R.max() <= L * (1 + P / (E * H)) + 1e-9


# ------------------------------------------------------------- fluid dt
def _fluid(tmp_path, name, *overrides):
    """The dam break at 0.02 m (200 fluid particles) to 0.36 s (T = 3.6), or 0.25 s when viscous."""
    t_end = 0.25 if any(o.startswith("fluid.viscosity") for o in overrides) else 0.36
    out = tmp_path / name
    res = run_fluid(load_scene("dam_break", ["fluid.spacing=0.02", f"scene.t_end={t_end}", NO_XDMF, *overrides]),
                    out, quiet=True)
    with h5py.File(out / "results.h5") as f:
        frames = [f["fluid/frames"][n] for n in sorted(f["fluid/frames"])]
        finite = all(np.isfinite(g[d][()]).all() for g in frames for d in ("position", "velocity", "pressure"))
        speed = max(float(np.sqrt((g["velocity"][()][g["kind"][()] == 0] ** 2).sum(1)).max()) for g in frames)
        status = f.attrs["status"]
        last = frames[-1]
        front = float(last["position"][()][last["kind"][()] == 0, 0].max())
    return res, out, len(frames), finite, speed, status, front


U_REF = math.sqrt(2 * 9.81 * 0.4)  # sqrt(2 g H) of the dam break, 2.8 m/s


@pytest.mark.parametrize("overrides, max_front_error", [
    (["fluid.courant=0.5"], 0.2),  # dt "auto" at the largest Courant number allowed
    (["fluid.viscosity=0.05", "fluid.courant=0.5"], None),  # auto dt limited by viscosity (0.0016 s)
])
def test_auto_dt_at_the_limits_stays_stable(tmp_path, overrides, max_front_error):
    res, out, n_frames, finite, speed, status, front = _fluid(tmp_path, "auto", *overrides)
    assert res.status == "completed", res.message
    assert n_frames == (37 if max_front_error else 26) and finite
    assert speed < 2 * U_REF
    assert 0.3 < front < 1.2
    if max_front_error is not None:  # against Martin & Moyce; 0.099 at courant 0.2 (docs/accuracy.md)
        assert dam_break_errors(out / "results.h5")["front_error"] < max_front_error
    else:  # every step at most the viscous limit 0.2 l0^2 / nu = 0.0016 s
        assert res.steps >= math.ceil(0.25 / (0.2 * 0.02 ** 2 / 0.05) - 1e-6)


@pytest.mark.parametrize("overrides", [
    ["fluid.dt=0.0035"],  # Courant 0.49 (limit 0.5 l0 / sqrt(2 g H) = 0.00357 s)
    ["fluid.viscosity=0.05", "fluid.dt=0.0015"],  # 0.94 of the viscous limit 0.0016 s
])
def test_fixed_dt_just_below_a_limit_runs_or_is_diagnosed(tmp_path, overrides):
    res, out, n_frames, finite, speed, status, front = _fluid(tmp_path, "fixed", *overrides)
    assert status == res.status
    assert finite  # in either case no NaN in what was written
    if res.status == "diverged":  # kept frames up to the divergence, and a message
        assert n_frames >= 1 and res.message
    else:
        assert res.status == "completed" and n_frames == (37 if len(overrides) == 1 else 26)
        assert speed < 2 * U_REF
        assert 0.3 < front < 1.2  # the surge has left the column (0.2 m) and stays in the tank
        if len(overrides) == 1:  # inviscid: against Martin & Moyce as at courant 0.2 (0.099)
            assert dam_break_errors(out / "results.h5")["front_error"] < 0.2


def test_dt_far_beyond_the_limit_that_slipped_past_the_scene_check_is_diagnosed(tmp_path):
    """The scene refuses dt = 0.01 s (Courant 1.4); set behind its back (as a limit computed from
    an underestimated speed would let through), the run blows up within 0.1 s and is stopped:
    status "diverged", the message names the speed and the step, the frames so far are kept, finite."""
    sc = load_scene("dam_break", ["fluid.spacing=0.02", "scene.t_end=0.36", "scene.output_interval=0.02", NO_XDMF])
    sc["fluid"]["dt"] = 0.01
    res = run_fluid(sc, tmp_path, quiet=True)
    assert res.status == "diverged"
    assert "exceeds the physical bound" in res.message and "dt = 0.01 s may be too large" in res.message
    assert res.time < 0.15
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "diverged"
        frames = list(f["fluid/frames"].values())
        assert len(frames) >= 2
        for g in frames:
            for d in ("position", "velocity", "pressure"):
                assert np.isfinite(g[d][()]).all()


@pytest.mark.parametrize("scene, overrides, key, reason", [
    ("dam_break", ["fluid.spacing=0.02", "fluid.dt=0.004"], "fluid.dt", "Courant number 0.56 > 0.5"),
    ("dam_break", ["fluid.spacing=0.02", "fluid.viscosity=0.05", "fluid.dt=0.0017"], "fluid.dt", "viscous limit"),
    ("dam_break_plate", ["fluid.dt=0.004"], "fluid.dt", "above the stability limit"),  # coupled: k fluid.dt derived
    ("dam_break", ["fluid.courant=0.51"], "fluid.courant", "must be <= 0.5"),
    ("dam_break_plate", ["fluid.spacing=0.03"], "structures.0.thickness", "less than two particle layers"),  # h/l0 1.33
])
def test_validate_refuses_beyond_the_limits(capsys, scene, overrides, key, reason):
    argv = ["validate", scene]
    for o in overrides:
        argv += ["--set", o]
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == cli.EXIT_SCENE
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert key in lines[0] and reason in lines[0]


# =============================================================================== item 4
_PROBE_MODULES = textwrap.dedent("""
    import json, sys
    from mpsfem import cli
    rc = cli.main(sys.argv[2:])
    print(json.dumps({"rc": rc, "modules": [m for m in sys.argv[1].split(",") if m in sys.modules]}))
""")


def _fresh_run(modules, *argv):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", _PROBE_MODULES, ",".join(modules), *argv], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_fluid_only_run_loads_no_coupler_transport_or_structure_code(tmp_path):
    """In a fresh interpreter: `mpsfem run dam_break` imports neither ZeroMQ, nor the coupler's
    schedule, runner or transport, nor a participant adapter (only the fluid builder of
    adapters/fluid_setup.py), nor structure_fem. (msgpack is loaded: it is the format of the
    checkpoint a fluid-only run writes after its first step, coupler/io/checkpoint.py.)"""
    never = ["zmq", "coupler.runs.coupled", "coupler.schemes.coupling", "coupler.wire.endpoint",
             "adapters.mps", "adapters.beam", "adapters.skfem", "adapters.structure_setup",
             "structure_fem", "coupler.runs.structure"]
    got = _fresh_run(never + ["fluid_mps"], "run", "dam_break", "--out", str(tmp_path), "--quiet",
                     "--set", "fluid.spacing=0.02", "--set", "scene.t_end=0.02")
    assert got["rc"] == 0
    assert got["modules"] == ["fluid_mps"]  # the probe works: fluid_mps is loaded, nothing else listed


def test_structure_only_run_loads_no_coupler_transport_or_ppe_solver(tmp_path):
    """`mpsfem run cantilever_elastica` imports no ZeroMQ, coupler runner or adapters, and not
    pyamg (the PPE solver). (fluid_mps itself is imported, 0.04 s, because coupler/runs/structure.py
    takes RunResult and setup_logging from coupler/runs/fluid.py; no fluid object is built, see below.)"""
    never = ["zmq", "msgpack", "coupler.runs.coupled", "coupler.schemes.coupling", "coupler.wire.endpoint",
             "adapters.mps", "adapters.beam", "adapters.skfem", "pyamg"]
    got = _fresh_run(never + ["structure_fem"], "run", "cantilever_elastica", "--out", str(tmp_path), "--quiet")
    assert got["rc"] == 0
    assert got["modules"] == ["structure_fem"]


class _Forbidden(Exception):
    pass


def _forbid(*_a, **_k):
    raise _Forbidden("a scene that does not need this started it")


def test_fluid_only_run_starts_no_process_socket_thread_or_coupler(tmp_path, monkeypatch):
    import socket
    import threading

    import zmq

    import coupler.runs.coupled
    import coupler.schemes.coupling
    import coupler.runs.structure

    class NoContext:
        def __init__(self, *a, **k):
            _forbid()

        instance = classmethod(lambda cls, *a, **k: _forbid())

    for mod, name in [(subprocess, "Popen"), (os, "fork"), (os, "posix_spawn"), (os, "system"),
                      (socket, "socket"), (threading.Thread, "start"), (coupler.runs.coupled, "run_coupled"),
                      (coupler.runs.coupled, "launch"), (coupler.schemes.coupling, "Coupling"),
                      (coupler.runs.structure, "run_structure")]:
        monkeypatch.setattr(mod, name, _forbid)
    monkeypatch.setattr(zmq, "Context", NoContext)
    threads = threading.active_count()
    rc = cli.main(["run", "dam_break", "--out", str(tmp_path), "--quiet", "--set", "fluid.spacing=0.02",
                   "--set", "scene.t_end=0.03"])
    assert rc == 0
    assert threading.active_count() == threads
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "completed" and "coupling" not in f and "structure" not in f


def test_structure_only_run_builds_no_fluid(tmp_path, monkeypatch):
    import fluid_mps
    import coupler.runs.fluid

    for mod, name in [(fluid_mps.MPSSolver, "__init__"), (coupler.runs.fluid, "build_particles"),
                      (coupler.runs.fluid, "build_solver"), (coupler.runs.fluid, "run_fluid"),
                      (subprocess, "Popen"), (os, "fork")]:
        monkeypatch.setattr(mod, name, _forbid)
    rc = cli.main(["run", "plate_vibration", "--out", str(tmp_path), "--quiet", "--set", "scene.t_end=0.1"])
    assert rc == 0
    with h5py.File(tmp_path / "results.h5") as f:
        assert "fluid" not in f and f["structure/plate/tip"].shape == (51, 2)


def _no_viscous_kernel(monkeypatch):
    import fluid_mps.operators as ops

    monkeypatch.setattr(ops, "velocity_laplacian", _forbid)


def test_zero_viscosity_skips_the_viscous_kernel(tmp_path, monkeypatch):
    def five_steps(viscosity):
        solver = build_solver(load_scene("dam_break", ["fluid.spacing=0.02", f"fluid.viscosity={viscosity}"]))
        for _ in range(5):
            solver.step(solver.stable_dt(0.2))
        return solver

    ref = five_steps(1e-6)  # water's viscosity changes nothing measurable in 5 steps
    _no_viscous_kernel(monkeypatch)
    solver = five_steps(0)
    assert solver.steps == 5 and np.isfinite(solver.vel).all()
    fluid = solver.kind == 0
    assert solver.vel[fluid, 1].mean() < -0.01  # gravity still applied: the column starts to fall
    assert np.abs(solver.vel - ref.vel).max() < 1e-5  # and everything else is as with viscosity
    with pytest.raises(_Forbidden):  # the patch is where the solver looks: with viscosity it is called
        build_solver(load_scene("dam_break", ["fluid.spacing=0.02"])).step(1e-3)
    # the coupled fluid (mps adapter) too: one window of 10 steps
    res, d = _coupled(tmp_path, "inviscid", "fluid.viscosity=0", "scene.t_end=0.01")
    assert res.status == "completed" and d["fluid_steps"].tolist() == [10]


def _no_corotational(monkeypatch):
    import structure_fem.beam

    monkeypatch.setattr(structure_fem.beam, "corot_assemble", _forbid)


def test_linear_geometry_uses_the_linear_beam(tmp_path, monkeypatch):
    _no_corotational(monkeypatch)
    res = run_structure(load_scene("plate_vibration", ['structures.0.geometry="linear"', "scene.t_end=0.1", NO_XDMF]),
                        tmp_path / "alone", quiet=True)
    assert res.status == "completed" and res.steps == 50
    with h5py.File(tmp_path / "alone/results.h5") as f:
        tip = f["structure/plate/tip"][()]
    # linear (the co-rotational beam: 0.1 % less)
    assert tip[0, 0] == pytest.approx(P * L ** 3 / (3 * 1e9 * H ** 3 / 12), rel=1e-6)
    assert abs(tip[0, 1]) < 1e-12  # no shortening: small-displacement beam
    res, d = _coupled(tmp_path, "coupled", 'structures.0.geometry="linear"', "scene.t_end=0.05")
    assert res.status == "completed" and _finite(d)
    # control: the co-rotational beam does call the patched kernel (the run records the error as "failed")
    res = run_structure(load_scene("plate_vibration", ["scene.t_end=0.1", NO_XDMF]), tmp_path / "corot", quiet=True)
    assert res.status == "failed" and "does not need this" in res.message


def test_frames_false_writes_and_computes_no_particle_frames(tmp_path, monkeypatch):
    rc = cli.main(["run", "dam_break", "--out", str(tmp_path / "fluid"), "--quiet", "--set", "fluid.spacing=0.02",
                   "--set", "scene.t_end=0.05", "--set", "output.frames=false"])
    assert rc == 0
    with h5py.File(tmp_path / "fluid/results.h5") as f:
        assert len(f["fluid/frames"]) == 0
        assert f["probes/right_wall/time"].shape[0] >= 30  # what was asked for is still written
    xdmf = tmp_path / "fluid/results.xdmf"
    assert not xdmf.exists() or "<DataItem" not in xdmf.read_text()
    # coupled: the fluid adapter never even gathers a frame
    from adapters.mps import MPSAdapter

    monkeypatch.setattr(MPSAdapter, "_frame", _forbid)
    out = tmp_path / "coupled"
    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.05", "output.frames=false"]), out, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(out / "results.h5") as f:
        assert len(f["fluid/frames"]) == 0
        assert f["structure/plate/tip"].shape[0] == 6 and np.isfinite(f["structure/plate/tip"][()]).all()
