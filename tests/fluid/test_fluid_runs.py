"""Fluid-only runs end to end: validation numbers, output layout, failure handling."""
import math
import tomllib
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from mpsfem import cli

from mpsfem import verify
from mpsfem.analysis import front_history, martin_moyce
from coupler.runs.fluid import build_solver, run_fluid
from mpsfem.scene import load_scene
from fluid_mps import FLUID

COARSE = ["fluid.spacing=0.01", "scene.t_end=0.3", "scene.output_interval=0.01"]


@pytest.fixture(scope="module")
def coarse_dam_break(tmp_path_factory):
    """The dam break at l0 = 0.01 m (800 fluid particles) to T = 2.1, run through the command line."""
    out = tmp_path_factory.mktemp("db")
    argv = ["run", "dam_break", "--out", str(out), "--quiet"]
    for s in COARSE:
        argv += ["--set", s]
    rc = cli.main(argv)
    return rc, out


def test_hydrostatic_pressure_and_no_particle_lost():
    rows = verify.case_hydrostatic()
    p = rows[0]
    assert p["reference"] == pytest.approx(1000 * 9.81 * 0.3)
    assert p["error"] < 0.02, p
    assert rows[1]["computed"] == 0
    assert all(r["pass"] for r in rows)


def test_dam_break_front_speed_against_martin_moyce(coarse_dam_break):
    rc, out = coarse_dam_break
    assert rc == 0
    t, z = front_history(out / "results.h5")
    a = 0.2
    T, Z = t * math.sqrt(2 * 9.81 / a), z / a
    assert T[-1] == pytest.approx(0.3 * math.sqrt(2 * 9.81 / a), rel=1e-6)
    tr, zr = martin_moyce()["a=2.25in"]
    sel = (tr >= 1.5) & (tr <= T[-1])
    zs = np.interp(tr[sel], T, Z)
    assert np.all(np.diff(Z) > -0.05)  # the front advances
    # position runs ahead (gate-opening offset of the experiment), by less than 20 %
    assert np.max(np.abs(zs - zr[sel]) / zr[sel]) < 0.20
    # front speed over T in [1.5, 2.1] from a straight-line fit: within 15 % at this coarse spacing
    s_sim = np.polyfit(tr[sel], zs, 1)[0]
    s_ref = np.polyfit(tr[sel], zr[sel], 1)[0]
    assert abs(s_sim - s_ref) / s_ref < 0.15


def test_results_layout(coarse_dam_break):
    rc, out = coarse_dam_break
    assert (out / "run.log").read_text().count("status completed") == 1
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "completed"
        assert f.attrs["wall_time"] > 0
        assert isinstance(f.attrs["version"], str)
        sc = tomllib.loads(f.attrs["scene"])
        assert sc["fluid"]["spacing"] == 0.01 and sc["scene"]["t_end"] == 0.3
        frames = f["fluid/frames"]
        names = sorted(frames)
        assert names[0] == "000000" and len(names) == 31  # t = 0, 0.01, ..., 0.3
        times = [frames[n].attrs["time"] for n in names]
        np.testing.assert_allclose(times, np.arange(31) * 0.01, atol=2e-3)
        g = frames[names[-1]]
        n = g["pressure"].shape[0]
        assert g["position"].shape == (n, 2) and g["velocity"].shape == (n, 2) and g["kind"].shape == (n,)
        kinds = set(np.unique(g["kind"][()]))
        assert kinds == {0, 1, 2}
        assert int((g["kind"][()] == 0).sum()) == 800 - f.attrs["removed_particles"]
        pt, pp = f["probes/right_wall/time"][()], f["probes/right_wall/pressure"][()]
        assert len(pt) == f.attrs["steps"] and np.all(np.diff(pt) > 0)
        assert np.all(np.isfinite(pp)) and pp.max() == 0.0  # the surge (Z < 5 at T = 2.1) has not reached the wall
        for k in ("neighbours", "explicit", "ppe_assembly", "ppe_solve", "correction"):
            assert f.attrs[f"seconds_{k}"] >= 0
    root = ET.parse(out / "results.xdmf").getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    assert len(grids) == 31
    with h5py.File(out / "results.h5", "r") as f:
        for item in root.iter("DataItem"):
            text = (item.text or "").strip()
            if ".h5:" in text:
                assert text.split(":", 1)[1] in f, text


def test_diverging_run_stops_keeps_frames_and_says_why(tmp_path, capsys):
    out = tmp_path / "div"
    rc = cli.main(["run", "dam_break", "--out", str(out), "--quiet", "--set", "fluid.spacing=0.01",
                   "--set", "fluid.velocity_limit=0.5", "--set", "scene.output_interval=0.002"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "diverged" in err and "exceeds the physical bound" in err and "t = " in err
    assert "Traceback" not in err
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "diverged"
        assert "exceeds" in f.attrs["message"]
        frames = f["fluid/frames"]
        assert len(frames) >= 2
        for name in frames:
            assert np.all(np.isfinite(frames[name]["position"][()]))


def test_interrupted_run_keeps_its_output(tmp_path, monkeypatch):
    from fluid_mps import MPSSolver

    real = MPSSolver.step

    def step(self, dt):
        if self.steps == 30:
            raise KeyboardInterrupt
        return real(self, dt)

    monkeypatch.setattr(MPSSolver, "step", step)
    sc = load_scene("dam_break", COARSE)
    res = run_fluid(sc, tmp_path, quiet=True)
    assert res.status == "interrupted" and res.steps == 30
    with h5py.File(tmp_path / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert len(f["fluid/frames"]) >= 1


def test_particles_leaving_the_domain_are_removed_and_counted():
    sc = load_scene("hydrostatic", ["fluid.spacing=0.02"])
    solver = build_solver(sc)
    n = solver.n_fluid
    top = sc["fluid"]["domain"][1][1]
    i = np.flatnonzero(solver.kind == FLUID)[:3]
    solver.pos[i, 1] = top + 0.1 * np.arange(1, 4)  # thrown out over the open top, far apart
    solver.vel[i, 1] = 1.0
    st = solver.step(1e-3)
    assert st.removed == 3 and solver.removed_total == 3 and solver.n_fluid == n - 3
    st = solver.step(1e-3)
    assert st.removed == 0 and np.all(np.isfinite(solver.pressure))


def test_result_does_not_depend_on_the_thread_count():
    """Kernels run in parallel over particles, with every reduction sequential: the same bits."""
    import numba

    from coupler.runs.fluid import build_solver

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only")

    def run(threads):
        solver = build_solver(load_scene("dam_break", ["fluid.spacing=0.02", f"fluid.threads={threads}"]))
        for _ in range(25):  # past a reordering and an AMG rebuild (every 20 steps)
            solver.step(2e-3)
        assert numba.get_num_threads() == threads
        return solver

    one, two = run(1), run(2)
    assert np.array_equal(one.pos, two.pos)
    assert np.array_equal(one.pressure, two.pressure)
    assert np.abs(one.pressure).max() > 100.0  # a real pressure field was compared


def test_xdmf_index_is_rewritten_at_most_every_interval_and_at_close(tmp_path):
    from coupler.io.output import ResultsWriter

    w = ResultsWriter(tmp_path, "", 2)
    w.xdmf_interval = 3600.0
    pos, vel = np.zeros((4, 2)), np.zeros((4, 2))
    kind, p = np.zeros(4, np.int8), np.zeros(4)

    def listed():
        return len(ET.parse(tmp_path / "results.xdmf").getroot().findall(".//Grid[@GridType='Uniform']"))

    w.frame(0.0, pos, vel, p, kind)
    assert listed() == 1  # the first frame is indexed at once
    w.frame(0.1, pos, vel, p, kind)
    w.frame(0.2, pos, vel, p, kind)
    assert listed() == 1  # within the interval the index is not rewritten
    w.xdmf_interval = 0.0
    w.frame(0.3, pos, vel, p, kind)
    assert listed() == 4
    w.xdmf_interval = 3600.0
    w.frame(0.4, pos, vel, p, kind)
    w.close("completed")
    assert listed() == 5  # the close indexes every frame
    with h5py.File(tmp_path / "results.h5") as f:
        assert len(f["fluid/frames"]) == 5
