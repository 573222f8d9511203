"""3D fluid scenes end to end: scene.dim = 3 in the schema (vector keys and boxes with three
coordinates, errors naming the key), the memory estimate of `mpsfem validate` and its refusal,
a 3D run's results.xdmf read back by the vtk wheel's vtkXdmfReader, `mpsfem plot` of a 3D run,
and the 3D verification cases of `mpsfem verify` (the fine dam break under -m slow)."""
import json
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from mpsfem import scene_checks, verify
from mpsfem.scene import SceneError, load_scene, resolve


def _raw_3d(**fluid):
    return {"scene": {"name": "t3", "dim": 3, "t_end": 0.01},
            "fluid": {"spacing": 0.02, **fluid, "regions": [{"box": [[0, 0, 0], [0.1, 0.1, 0.1]]}]},
            "tank": {"interior": [[0, 0, 0], [0.2, 0.1, 0.2]]},
            "probes": [{"name": "b", "position": [0.05, 0.05, 0.0]}]}


def test_dim3_scene_takes_three_coordinates_and_a_vertical_z_gravity():
    sc = resolve(_raw_3d())
    assert sc["scene"]["dim"] == 3
    assert sc["fluid"]["gravity"] == [0.0, 0.0, -9.81]  # the 2D default (0, -9.81) with z vertical
    lo, hi = sc["fluid"]["domain"]
    assert len(lo) == len(hi) == 3 and hi[2] > 0.2  # the open top's headroom is on z
    assert resolve({**_raw_3d(), "scene": {"name": "t2", "t_end": 0.01}} | {
        "fluid": {"spacing": 0.02, "regions": [{"box": [[0, 0], [0.1, 0.1]]}]},
        "tank": {"interior": [[0, 0], [0.2, 0.2]]}, "probes": []})["fluid"]["gravity"] == [0.0, -9.81]
    built = load_scene("dam_break_3d")
    assert built["scene"]["dim"] == 3 and built["probes"][0]["position"] == [1.2, 0.05, 0.01]


@pytest.mark.parametrize("argv, key", [
    (["--set", "fluid.gravity=[0.0, -9.81]"], "fluid.gravity"),
    (["--set", "fluid.regions.0.box=[[0, 0], [0.2, 0.4]]"], "fluid.regions.0.box"),
    (["--set", "tank.interior=[[0, 0, 0], [1.2, 0.6]]"], "tank.interior"),
    (["--set", "probes.0.position=[1.2, 0.01]"], "probes.0.position"),
    (["--set", "scene.dim=4"], "scene.dim"),
    (["--set", "fluid.regions.0.box=[[0, 0, 0], [0.2, 0.3, 0.4]]"], "fluid.regions.0.box"),  # outside the tank
])
def test_dim3_errors_name_the_key(mpsfem, argv, key):
    rc, out, err = mpsfem("validate", "dam_break_3d", *argv)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and f"scene error: {key}:" in err and "Traceback" not in err


def test_3d_structures_need_a_fluid_naming_scene_dim():
    raw = {"scene": {"name": "p", "dim": 3, "t_end": 1.0}, "structures": [{"name": "p"}]}
    with pytest.raises(SceneError) as exc:
        resolve(raw)
    assert exc.value.key == "scene.dim" and "needs a [fluid]" in str(exc.value)


def test_3d_coupled_scene_has_plates():
    from adapters.plate import PlateSpec
    from adapters.spec import Scene

    sc = load_scene("dam_break_plate_3d")
    st = sc["structures"][0]
    assert st["kind"] == "plate" and "normal" not in st and st["origin"] == [0.5, 0.0, 0.0]
    typed = Scene.from_dict(sc)
    assert isinstance(typed.structures[0], PlateSpec) and typed.structures[0].normal is None
    assert typed.to_dict() == sc


@pytest.mark.parametrize("argv, key", [
    (["--set", "structure.adapter=beam"], "structure.adapter"),
    (["--set", "structures.0.clamped=[\"z9\"]"], "structures.0.clamped"),
    (["--set", "structures.0.origin=[0.5, 0.05, 0.0]"], "structures.0.origin"),  # a corner outside the tank
    (["--set", "structures.0.axis_a=[0.0, 0.0, 0.0]"], "structures.0.axis_a"),
    (["--set", "structures.0.normal=[1.0, 0.0, 0.0]"], "structures.0.axis_b"),  # both given
    (["--set", "structures.0.faces=[]"], "structures.0.faces"),
    (["--set", "structures.0.root=[0.5, 0.0, 0.0]"], "structures.0.root"),  # a beam's key
    (["--set", "structures.0.thickness=0.02"], "structures.0.thickness"),  # one particle layer
])
def test_3d_plate_errors_name_the_key(mpsfem, argv, key):
    rc, out, err = mpsfem("validate", "dam_break_plate_3d", *argv)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and f"scene error: {key}:" in err and "Traceback" not in err


def test_the_plate_adapter_in_a_2d_scene_is_refused(mpsfem):
    rc, _, err = mpsfem("validate", "dam_break_plate", "--set", "structure.adapter=plate")
    assert rc == 2 and "scene error: structure.adapter:" in err and "scene.dim = 3" in err


def test_mpsfem_run_of_the_3d_plate_scene_in_three_processes(tmp_path, mpsfem):
    """`mpsfem run dam_break_plate_3d` (coupler, fluid and structure peers): the plate's samples in 3D, and
    its tip deflection against the 2D scene's beam at t = 0.3 s (measured 0.00527 vs 0.00536 m: the plate
    spans the tank with free side edges, stiffer than the beam by up to 1/(1 - nu^2) = 1.10)."""
    rc, _, err = mpsfem("run", "dam_break_plate_3d", "--set", "scene.t_end=0.3", "--out", tmp_path / "p3", "--quiet")
    assert rc == 0, err
    with h5py.File(tmp_path / "p3" / "results.h5", "r") as f:
        assert f.attrs["status"] == "completed"
        g = f["structure/plate"]
        assert g["nodes"].shape[1:] == (16 * 6, 3) and g["tip"].shape[1] == 3
        tip = float(g["tip"][-1][0])
    assert tip == pytest.approx(0.00536, rel=0.05)
    assert (tmp_path / "p3" / "structure.xdmf").exists()


def test_validate_reports_counts_and_memory(mpsfem):
    rc, out, _ = mpsfem("validate", "dam_break_3d")
    assert rc == 0
    assert "63008 particles (8000 fluid)" in out
    need = scene_checks.memory_estimate(3, 63008, 8000)
    assert f"memory: about {need / 1e6:.0f} MB estimated for 3D" in out


def test_a_scene_too_large_for_the_memory_is_refused_naming_fluid_spacing(monkeypatch):
    monkeypatch.setattr(scene_checks, "available_memory", lambda: 1e9)  # a machine with 1 GB free
    resolve(_raw_3d())  # 0.2 GB: fits
    with pytest.raises(SceneError) as exc:
        load_scene("dam_break_3d", ["fluid.spacing=0.003"])  # about 3e5 fluid of 9e5 particles: 0.9 GB
    msg = str(exc.value)
    assert exc.value.key == "fluid.spacing" and "GB of memory" in msg and "80% of the 1 GB available" in msg


_MEASURE = textwrap.dedent("""
    import json, sys
    from mpsfem.scene import load
    from coupler.runs.fluid import build_solver
    def peak():  # VmHWM of this process image (ru_maxrss would start at the forking parent's peak)
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmHWM:"))
    name, spacing = sys.argv[1], float(sys.argv[2])
    warm = build_solver(load(name, ["fluid.spacing=0.025"]))  # the kernels loaded before the baseline
    warm.step(1e-4)
    del warm
    base = peak()
    s = build_solver(load(name, [f"fluid.spacing={spacing}"]))
    for _ in range(3):
        s.step(1e-4)
    print(json.dumps({"n": len(s.pos), "fluid": s.n_fluid, "bytes": peak() - base}))
""")


def test_memory_per_particle_of_the_estimate_is_measured_in_3d():
    """Peak RSS (VmHWM) at two spacings of hydrostatic_3d (each in a fresh process): the difference between them
    lies between 0.5 and 1.3 times the estimate's (measured 1.0 at 0.012 / 0.008 m; the constants of
    scene_checks are a rough fit, rounded up, and RSS moves in pages)."""
    got = [json.loads(subprocess.run([sys.executable, "-c", _MEASURE, "hydrostatic_3d", str(h)], check=True,
                                     capture_output=True, text=True).stdout) for h in (0.012, 0.008)]
    measured = got[1]["bytes"] - got[0]["bytes"]
    model = (scene_checks.memory_estimate(3, got[1]["n"], got[1]["fluid"])
             - scene_checks.memory_estimate(3, got[0]["n"], got[0]["fluid"]))
    assert 0.5 * model <= measured <= 1.3 * model, got


@pytest.fixture(scope="module")
def run_3d(tmp_path_factory):
    from mpsfem import cli

    out = tmp_path_factory.mktemp("r3") / "hs"
    assert cli.main(["run", "hydrostatic_3d", "--set", "fluid.spacing=0.05", "--set", "scene.t_end=0.05",
                     "--set", "scene.output_interval=0.025", "--out", str(out), "--quiet"]) == 0
    return out


def test_xdmf_of_a_3d_run_is_an_xyz_time_series_for_vtk(run_3d):
    vtk_xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2", reason="the vtk wheel (test extra)")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP

    assert 'GeometryType="XYZ"' in (run_3d / "results.xdmf").read_text()
    r = vtk_xdmf.vtkXdmfReader()
    r.SetFileName(str(run_3d / "results.xdmf"))
    r.UpdateInformation()
    times = list(r.GetOutputInformation(0).Get(SDDP.TIME_STEPS()) or [])
    with h5py.File(run_3d / "results.h5", "r") as f:
        g = f["fluid/frames"]
        frames = [(float(g[k].attrs["time"]), {n: g[k][n][()] for n in g[k]}) for k in sorted(g)]
    assert len(times) == len(frames) == 3
    for t, (th, fr) in zip(times, frames):
        r.UpdateTimeStep(t)
        ds = r.GetOutputDataObject(0)
        while ds.IsA("vtkMultiBlockDataSet"):
            ds = ds.GetBlock(0)
        assert t == pytest.approx(th, abs=1e-12)
        assert fr["position"].shape[1] == 3
        np.testing.assert_array_equal(vtk_to_numpy(ds.GetPoints().GetData()), fr["position"])
        pd = ds.GetPointData()
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("velocity")), fr["velocity"])
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("pressure")), fr["pressure"])
    assert frames[-1][1]["pressure"].max() > 1000.0  # a real hydrostatic field


def test_paraview_xdmf3_readers_open_a_3d_run_as_a_time_series(run_3d, tmp_path):
    from test_xdmf_readers import PV_SCRIPT, _paraview_python  # tests/app is on sys.path (no __init__.py)

    exe = _paraview_python()
    if exe is None:
        pytest.skip("ParaView's readers need pvpython or pvbatch; not installed")
    script = tmp_path / "pv.py"
    script.write_text(PV_SCRIPT)
    res = subprocess.run([exe, str(script), str(run_3d / "results.xdmf")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("JSON"))[4:])
    with h5py.File(run_3d / "results.h5", "r") as f:
        g = f["fluid/frames"]
        frames = [(float(g[k].attrs["time"]), g[k]["velocity"][()], g[k]["pressure"][()]) for k in sorted(g)]
    for reader, rows in got.items():
        assert len(rows) == len(frames) == 3, reader
        for (_, t, npts, ncells, arrays), (th, vel, p) in zip(rows, frames):
            assert t == pytest.approx(th) and npts == ncells == len(p), reader
            assert arrays["velocity"][0] == [len(p), 3], reader
            assert arrays["velocity"][1] == pytest.approx(np.abs(vel).sum(), rel=1e-12), reader
            assert arrays["pressure"][1] == pytest.approx(np.abs(p).sum(), rel=1e-12), reader


def test_plot_of_a_3d_run_writes_side_and_plan_views(run_3d, mpsfem):
    pytest.importorskip("matplotlib")
    rc, out, err = mpsfem("plot", run_3d, "--no-animation")
    assert rc == 0, err
    files = sorted(p.name for p in (run_3d / "plots").iterdir())
    assert "snapshots.png" in files and "probes.png" in files
    snaps = [run_3d / "plots" / n for n in files if n.startswith("snapshot_0")]
    assert len(snaps) == 3 and all(p.stat().st_size > 10000 for p in snaps)
    from mpsfem import plots

    assert [v[3] for v in plots.VIEWS[3]] == ["side view x-z", "plan view x-y, from below"]


def _rows_pass(rows):
    for r in rows:
        assert r["pass"], r
    return rows


def test_verify_operators_3d_exact():
    rows = _rows_pass(verify.case_operators_3d())
    assert len(rows) == 6 and max(r["error"] for r in rows) < 1e-9


def test_verify_hydrostatic_3d_bottom_pressure_within_2_percent():
    rows = _rows_pass(verify.case_hydrostatic_3d())
    assert rows[0]["reference"] == pytest.approx(1000.0 * 9.81 * 0.3)


def test_verify_dam_break_3d_matches_2d_and_martin_moyce():
    rows = _rows_pass(verify.case_dam_break_3d())
    assert "vs 2D" in rows[0]["quantity"] and rows[0]["tolerance"] == 0.03
    assert len(rows) == 6 and rows[-1]["computed"] <= rows[-1]["reference"] + 0.03


@pytest.mark.slow
def test_verify_dam_break_3d_fine():
    _rows_pass(verify.case_dam_break_3d_fine())


def test_study_analysis_of_a_3d_run_takes_the_vertical_gravity(run_3d):
    """mpsfem study's hydrostatic measure on a 3D run: rho g h from the 3-component gravity."""
    from mpsfem import analysis

    m = analysis.hydrostatic_errors(run_3d / "results.h5", None)
    assert m["bottom_reference"] == pytest.approx(1000.0 * 9.81 * 0.3, rel=1e-12)
    assert np.isfinite(m["bottom_error"])
    assert analysis.gravity_magnitude([0.0, -9.81]) == 9.81 and analysis.gravity_magnitude([3.0, 0.0, -4.0]) == 5.0
