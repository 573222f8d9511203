"""results.xdmf and structure.xdmf opened by real XDMF readers: the vtk wheel's legacy
vtkXdmfReader (always, with the test extra), ParaView's Xdmf3 readers through pvpython or
pvbatch (when installed) and meshio's TimeSeriesReader (when installed). Counts and values
are compared with results.h5, frame by frame."""
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from mpsfem import cli
from coupler.io.output import ResultsWriter, bending_moment

vtk_xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2", reason="the vtk wheel (test extra) carries vtkXdmfReader")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP  # noqa: E402


def _run(out, *argv):
    rc = cli.main(["run", *argv, "--out", str(out), "--quiet"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def fluid_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("xf") / "db", "dam_break", "--set", "fluid.spacing=0.04",
                "--set", "scene.t_end=0.05")


@pytest.fixture(scope="module")
def coupled_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("xc") / "ew", "elastic_window", "--single-process",
                "--set", "scene.t_end=0.02", "--set", "scene.output_interval=0.01")


@pytest.fixture(scope="module")
def elastica_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("xs") / "ce", "cantilever_elastica")


def _blocks(obj):
    """The datasets of a reader's output (a multiblock is flattened)."""
    if obj.IsA("vtkMultiBlockDataSet"):
        out = []
        for i in range(obj.GetNumberOfBlocks()):
            out += _blocks(obj.GetBlock(i))
        return out
    return [obj]


def legacy_read(path):
    """[(time, {"points", "cells", point arrays..., "cell:"+cell arrays...})] of every time step."""
    r = vtk_xdmf.vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = list(r.GetOutputInformation(0).Get(SDDP.TIME_STEPS()) or [])
    out = []
    for t in times:
        r.UpdateTimeStep(t)
        (ds,) = _blocks(r.GetOutputDataObject(0))
        d = {"points": vtk_to_numpy(ds.GetPoints().GetData()), "cells": ds.GetNumberOfCells(),
             "cell_types": {ds.GetCellType(i) for i in range(ds.GetNumberOfCells())}}
        for data, pre in ((ds.GetPointData(), ""), (ds.GetCellData(), "cell:")):
            for i in range(data.GetNumberOfArrays()):
                d[pre + data.GetArrayName(i)] = vtk_to_numpy(data.GetArray(i))
        out.append((t, d))
    return out


def h5_frames(path):
    with h5py.File(path, "r") as f:
        g = f["fluid/frames"]
        return [(float(g[k].attrs["time"]), {n: g[k][n][()] for n in g[k]}) for k in sorted(g)]


def _pad3(a):
    return np.column_stack([a, np.zeros((len(a), 3 - a.shape[1]))]) if a.shape[1] < 3 else a


def check_particles(read, h5):
    assert len(read) == len(h5) >= 2
    for (t, d), (th, fr) in zip(read, h5):
        n = len(fr["pressure"])
        assert t == pytest.approx(th, abs=1e-12)
        assert d["cells"] == n and d["cell_types"] == {2}  # VTK_POLY_VERTEX of one point per particle
        np.testing.assert_array_equal(d["points"], _pad3(fr["position"]))
        assert d["velocity"].shape == (n, 3)  # float32 in 2D (a view; results.h5 keeps float64)
        np.testing.assert_array_equal(d["velocity"], _pad3(fr["velocity"]).astype(np.float32))
        np.testing.assert_array_equal(d["pressure"], fr["pressure"])
        np.testing.assert_array_equal(d["kind"], fr["kind"])
    assert np.abs(h5[-1][1]["velocity"]).max() > 0.01 and h5[-1][1]["pressure"].max() > 10.0  # real fields


def check_structure(read, path, name):
    with h5py.File(path, "r") as f:
        g = f[f"structure/{name}"]
        times, nodes, rot = g["time"][()], g["nodes"][()], g["rotation"][()]
        attrs = dict(g.attrs)
    nn = nodes.shape[1]
    ref = attrs["root"] + np.linspace(0, attrs["length"], nn)[:, None] * attrs["direction"]
    assert len(read) >= 2
    for t, d in read:
        k = int(np.argmin(np.abs(times - t)))
        assert times[k] == pytest.approx(t, abs=1e-12)
        assert d["cells"] == nn - 1 and d["cell_types"] == {4}  # VTK_POLY_LINE segments, one per element
        np.testing.assert_array_equal(d["points"], _pad3(nodes[k]))
        np.testing.assert_allclose(d["displacement"], _pad3(nodes[k] - ref), atol=1e-14)
        np.testing.assert_array_equal(d["rotation"], rot[k])
        if "EI" in attrs:
            np.testing.assert_allclose(d["cell:bending_moment"],
                                       attrs["EI"] * np.diff(rot[k]) / (attrs["length"] / (nn - 1)), rtol=1e-12)
    assert read[-1][0] == pytest.approx(times[-1], abs=1e-12)  # the last sample is listed
    return read


def test_legacy_reader_fluid_run(fluid_run):
    check_particles(legacy_read(fluid_run / "results.xdmf"), h5_frames(fluid_run / "results.h5"))


def test_legacy_reader_coupled_run(coupled_run):
    check_particles(legacy_read(coupled_run / "results.xdmf"), h5_frames(coupled_run / "results.h5"))
    read = check_structure(legacy_read(coupled_run / "structure.xdmf"), coupled_run / "results.h5", "window")
    assert [round(t, 9) for t, _ in read] == [0.0, 0.01, 0.02]
    assert "cell:bending_moment" in read[-1][1]
    # (the surge has not reached the window by 0.02 s: the elastica test checks deflected values)


def test_structure_xdmf_bending_moment_of_the_elastica(elastica_run):
    """Tip force P = (0, -1000) N/m at load factor 1: the moment about a point of the deformed
    centre line is M(s) = -P (x_tip - x(s)); the element means match it at the element midpoints."""
    read = check_structure(legacy_read(elastica_run / "structure.xdmf"), elastica_run / "results.h5", "beam")
    assert len(read) == 11  # static run: every load step
    t, d = read[-1]
    x = d["points"][:, 0]
    x_mid = 0.5 * (x[1:] + x[:-1])
    expected = -1000.0 * (x[-1] - x_mid)
    m = d["cell:bending_moment"]
    assert np.abs(m - expected).max() < 0.02 * np.abs(expected).max()
    assert np.abs(expected).max() > 300.0  # a large deflection: the tip has moved far in


def test_bending_moment_of_a_circular_arc():
    rot = np.linspace(0.0, 0.5, 11)  # constant curvature 0.5 rad over length 2: kappa = 0.25
    np.testing.assert_allclose(bending_moment(rot, 100.0, 2.0), 25.0, rtol=1e-12)


def test_xdmf_readable_while_the_run_goes(tmp_path):
    """After the first frame (and first structure flush) both files are there and readable by a
    reader started while the writer still holds results.h5 (HDF5 locking off for the reader)."""
    w = ResultsWriter(tmp_path, "", 2)
    w.add_structure("s", 5, {"root": np.zeros(2), "direction": np.array([1.0, 0.0]), "length": 1.0}, rotation=True)
    rng = np.random.default_rng(1)
    pos, vel = rng.random((7, 2)), rng.random((7, 2))
    w.frame(0.0, pos, vel, np.arange(7.0), np.zeros(7, np.int8))
    nodes = np.column_stack([np.linspace(0, 1, 5), 0.01 * np.arange(5)])
    w.structure("s", 0.0, nodes, nodes[-1] - [1, 0], 1.0, 0.5, rotation=np.arange(5) * 0.1)
    w.flush()
    code = textwrap.dedent(f"""
        import json, sys
        sys.path[:0] = {sys.path!r}
        from test_xdmf_readers import legacy_read
        out = {{}}
        for name in ("results", "structure"):
            (t, d), = legacy_read({str(tmp_path)!r} + "/" + name + ".xdmf")
            out[name] = [t, d["points"].tolist(), d.get("velocity", d.get("displacement")).tolist()]
        print(json.dumps(out))
    """)
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE", PYTHONPATH=str(Path(__file__).parent))
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    np.testing.assert_array_equal(np.array(got["results"][1]), _pad3(pos))
    np.testing.assert_array_equal(np.array(got["results"][2]), _pad3(vel).astype(np.float32))
    np.testing.assert_allclose(np.array(got["structure"][2])[:, 1], 0.01 * np.arange(5), atol=1e-15)
    w.close("completed")


PV_SCRIPT = r"""
import json, sys
from paraview import simple as S
from paraview import servermanager as sm
from vtkmodules.util.numpy_support import vtk_to_numpy
out = {}
for reader in ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT"):
    rows = []
    for path in sys.argv[1:]:
        try:
            r = getattr(S, reader)(FileNames=[path])
        except AttributeError:
            r = getattr(S, reader)(FileName=[path])
        r.UpdatePipelineInformation()
        for t in r.TimestepValues:
            r.UpdatePipeline(t)
            d = sm.Fetch(r)
            arrays = {}
            for data, pre in ((d.GetPointData(), ""), (d.GetCellData(), "cell:")):
                for i in range(data.GetNumberOfArrays()):
                    a = vtk_to_numpy(data.GetArray(i))
                    arrays[pre + data.GetArrayName(i)] = [list(a.shape), float(abs(a).sum())]
            rows.append([path, t, d.GetNumberOfPoints(), d.GetNumberOfCells(), arrays])
    out[reader] = rows
print("JSON" + json.dumps(out))
"""


def _paraview_python():
    for exe in ("pvpython", "pvbatch"):
        path = shutil.which(exe)
        if path:
            return path
    return None


@pytest.mark.skipif(_paraview_python() is None,
                    reason="ParaView's Xdmf3 readers need pvpython or pvbatch (Debian package paraview + "
                           "python3-paraview); not installed")
def test_paraview_readers_coupled_run(coupled_run, tmp_path):
    script = tmp_path / "pv.py"
    script.write_text(PV_SCRIPT)
    files = [str(coupled_run / "results.xdmf"), str(coupled_run / "structure.xdmf")]
    res = subprocess.run([_paraview_python(), str(script), *files], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]  # a SIGSEGV of Xdmf3 Reader S/T ends here
    got = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("JSON"))[4:])
    frames = h5_frames(coupled_run / "results.h5")
    with h5py.File(coupled_run / "results.h5", "r") as f:
        n_samples = 3  # t = 0, 0.01, 0.02
        nn = f["structure/window/nodes"].shape[1]
    for reader, rows in got.items():
        fluid = [r for r in rows if r[0] == files[0]]
        struct = [r for r in rows if r[0] == files[1]]
        assert len(fluid) == len(frames) and len(struct) == n_samples, reader
        for (_, t, npts, ncells, arrays), (th, fr) in zip(fluid, frames):
            n = len(fr["pressure"])
            assert t == pytest.approx(th) and npts == ncells == n, reader
            assert arrays["velocity"][0] == [n, 3], reader
            assert arrays["velocity"][1] == pytest.approx(np.abs(fr["velocity"]).sum(), rel=1e-6), reader
            assert arrays["pressure"][1] == pytest.approx(np.abs(fr["pressure"]).sum(), rel=1e-12), reader
            assert arrays["kind"][0] == [n], reader
        for _, t, npts, ncells, arrays in struct:
            assert npts == nn and ncells == nn - 1, reader
            assert arrays["displacement"][0] == [nn, 3] and arrays["rotation"][0] == [nn], reader
            assert arrays["cell:bending_moment"][0] == [nn - 1], reader


def test_meshio_time_series_reader(coupled_run):
    """meshio reads both files' data at every step (its TimeSeriesReader takes the mesh of the
    first grid: right for the structures' connectivity, the particles' points move)."""
    meshio = pytest.importorskip("meshio")
    frames = h5_frames(coupled_run / "results.h5")
    with meshio.xdmf.TimeSeriesReader(str(coupled_run / "results.xdmf")) as r:
        pts, cells = r.read_points_cells()
        assert cells[0].type == "vertex" and len(cells[0].data) == len(frames[0][1]["pressure"])
        assert r.num_steps == len(frames)
        for k, (th, fr) in enumerate(frames):
            t, pd, _ = r.read_data(k)
            assert t == pytest.approx(th)
            np.testing.assert_array_equal(pd["pressure"], fr["pressure"])
            np.testing.assert_array_equal(pd["velocity"], _pad3(fr["velocity"]).astype(np.float32))
    with meshio.xdmf.TimeSeriesReader(str(coupled_run / "structure.xdmf")) as r:
        pts, cells = r.read_points_cells()
        assert cells[0].type == "line" and r.num_steps == 3
        t, pd, cd = r.read_data(2)
        assert pd["displacement"].shape[1] == 3 and cd["bending_moment"][0].shape == (len(pts) - 1,)
