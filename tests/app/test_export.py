"""`mpsfem export DIR --vtk --csv`: VTP files + .pvd time indexes read back with VTK's own XML
reader, and CSV tables read back, each compared with results.h5."""
import csv
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from mpsfem import cli

vtk_xml = pytest.importorskip("vtkmodules.vtkIOXML", reason="the vtk wheel (test extra) reads the VTP files")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402


@pytest.fixture(scope="module")
def coupled(tmp_path_factory):
    out = tmp_path_factory.mktemp("exc") / "ew"
    assert cli.main(["run", "elastic_window", "--single-process", "--out", str(out), "--quiet",
                     "--set", "scene.t_end=0.02", "--set", "scene.output_interval=0.01"]) == 0
    return out


@pytest.fixture(scope="module")
def elastica(tmp_path_factory):
    out = tmp_path_factory.mktemp("exs") / "ce"
    assert cli.main(["run", "cantilever_elastica", "--out", str(out), "--quiet"]) == 0
    return out


def read_vtp(path):
    r = vtk_xml.vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    pd = r.GetOutput()
    d = {"points": vtk_to_numpy(pd.GetPoints().GetData()), "verts": pd.GetNumberOfVerts(),
         "lines": pd.GetNumberOfLines()}
    for data, pre in ((pd.GetPointData(), ""), (pd.GetCellData(), "cell:")):
        for i in range(data.GetNumberOfArrays()):
            d[pre + data.GetArrayName(i)] = vtk_to_numpy(data.GetArray(i))
    return d


def pvd(path):
    return [(float(e.get("timestep")), path.parent / e.get("file"))
            for e in ET.parse(path).getroot().iter("DataSet")]


def _pad3(a):
    return np.column_stack([a, np.zeros((len(a), 3 - a.shape[1]))]) if a.shape[1] < 3 else a


def test_export_vtk_particles_and_structure(coupled, mpsfem):
    rc, out, err = mpsfem("export", coupled, "--vtk")
    assert rc == 0, err
    vdir = coupled / "export" / "vtk"
    assert {p.strip() for p in out.splitlines()} >= {str(vdir / "particles.pvd"), str(vdir / "window.pvd")}
    assert not (coupled / "export" / "csv").exists()
    with h5py.File(coupled / "results.h5", "r") as f:
        frames = [f["fluid/frames"][k] for k in sorted(f["fluid/frames"])]
        entries = pvd(vdir / "particles.pvd")
        assert len(entries) == len(frames) == 3
        for (t, path), g in zip(entries, frames):
            assert t == g.attrs["time"]
            d = read_vtp(path)
            n = g["pressure"].shape[0]
            assert d["verts"] == n and d["lines"] == 0
            np.testing.assert_array_equal(d["points"], _pad3(g["position"][()]))
            np.testing.assert_array_equal(d["velocity"], _pad3(g["velocity"][()]))
            np.testing.assert_array_equal(d["pressure"], g["pressure"][()])
            np.testing.assert_array_equal(d["kind"], g["kind"][()])
        s = f["structure/window"]
        entries = pvd(vdir / "window.pvd")
        np.testing.assert_allclose([t for t, _ in entries], [0.0, 0.01, 0.02], atol=1e-12)
        nn = s["nodes"].shape[1]
        for t, path in entries:
            k = int(np.argmin(np.abs(s["time"][()] - t)))
            d = read_vtp(path)
            assert d["lines"] == nn - 1 and d["verts"] == 0
            np.testing.assert_array_equal(d["points"], _pad3(s["nodes"][k]))
            np.testing.assert_array_equal(d["rotation"], s["rotation"][k])
            assert d["displacement"].shape == (nn, 3) and d["cell:bending_moment"].shape == (nn - 1,)


def test_export_vtk_structure_values_of_the_elastica(elastica, mpsfem):
    rc, _, err = mpsfem("export", elastica, "--vtk", "--out", elastica / "e2")
    assert rc == 0, err
    entries = pvd(elastica / "e2" / "vtk" / "beam.pvd")
    assert len(entries) == 11  # static: every load step
    d = read_vtp(entries[-1][1])
    with h5py.File(elastica / "results.h5", "r") as f:
        tip = f["structure/beam/tip"][-1]
    np.testing.assert_allclose(d["displacement"][-1, :2], tip, atol=1e-14)
    x_mid = 0.5 * (d["points"][1:, 0] + d["points"][:-1, 0])
    expected = -1000.0 * (d["points"][-1, 0] - x_mid)  # M(s) = -P (x_tip - x(s)) under the tip force
    assert np.abs(d["cell:bending_moment"] - expected).max() < 0.02 * np.abs(expected).max()


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_export_csv(coupled, mpsfem):
    rc, out, err = mpsfem("export", coupled, "--csv")
    assert rc == 0, err
    cdir = coupled / "export" / "csv"
    with h5py.File(coupled / "results.h5", "r") as f:
        head, data = _read_csv(cdir / "probes.csv")
        names = sorted(f["probes"])
        assert head[0] == "time [s]" and sorted(h.split(" ")[0] for h in head[1:]) == names
        assert len(data) == f.attrs["steps"] == 100
        np.testing.assert_array_equal(data[:, 0], f[f"probes/{names[0]}/time"][()])
        for j, h in enumerate(head[1:], 1):
            np.testing.assert_array_equal(data[:, j], f[f"probes/{h.split(' ')[0]}/pressure"][()])
        assert data[:, 1:].max() > 100.0  # real pressures, exactly as stored
        head, data = _read_csv(cdir / "tip_window.csv")
        s = f["structure/window"]
        assert head == ["time [s]", "tip x displacement [m]", "tip y displacement [m]", "R [m]", "theta [deg]"]
        np.testing.assert_array_equal(data[:, 0], s["time"][()])
        np.testing.assert_array_equal(data[:, 1:3], s["tip"][()])
        np.testing.assert_array_equal(data[:, 3], s["R"][()])
        head, data = _read_csv(cdir / "coupling_windows.csv")
        assert head[:3] == ["window", "t", "fluid_steps"] and len(data) == 10
        for j, h in enumerate(head):
            np.testing.assert_array_equal(data[:, j], f[f"coupling/windows/{h}"][()])


def test_export_static_csv_has_the_load_factor(elastica, mpsfem):
    rc, _, err = mpsfem("export", elastica, "--csv", "--out", elastica / "e3")
    assert rc == 0, err
    head, data = _read_csv(elastica / "e3" / "csv" / "tip_beam.csv")
    assert head[-1] == "load_factor"
    np.testing.assert_allclose(data[:, -1], np.arange(11) / 10, atol=1e-12)


def test_export_bad_folder_is_one_line(tmp_path, mpsfem):
    rc, out, err = mpsfem("export", tmp_path / "nothing", "--vtk")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "no results.h5" in err and "Traceback" not in err
