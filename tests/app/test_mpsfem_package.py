"""The application is the package ``mpsfem`` (issue 24, item 6): ``import mpsfem`` gives the Python
API, ``python -m mpsfem`` the command line, and a foreign package answering to the import name
``adapters`` (AdapterHub's has the same name) is reported in one line instead of being imported."""
from pathlib import Path
import subprocess
import sys

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def test_import_mpsfem_gives_the_python_api(tmp_path):
    import mpsfem

    sc = mpsfem.load("dam_break", ["fluid.spacing=0.02", "scene.t_end=0.02", "scene.output_interval=0.01"])
    res = mpsfem.run(sc, tmp_path / "db")
    assert res.status == "completed", res.message
    got = mpsfem.read_results(tmp_path / "db")
    assert got.status == "completed"
    assert len(got.frames) >= 2 and got.frames[-1]["pressure"].shape == (got.frames[-1]["position"].shape[0],)
    assert np.isfinite(got.frames[-1]["pressure"]).all()
    assert set(got.probes) == {p.name for p in sc.probes}
    try:
        mpsfem.load("dam_break", ["fluid.spacing=-1"])
    except mpsfem.SceneError as exc:
        assert "fluid.spacing" in str(exc)
    else:
        raise AssertionError("a bad override was accepted")


def test_python_m_mpsfem_is_the_command_line():
    r = subprocess.run([sys.executable, "-m", "mpsfem", "--version"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("mpsfem "), r.stderr


def test_a_foreign_adapters_package_is_named_in_one_line(tmp_path):
    fake = tmp_path / "adapters"
    fake.mkdir()
    (fake / "__init__.py").write_text("'''Another project that uses the import name adapters.'''\n")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "mpsfem", "--version"], capture_output=True, text=True, env=env,
                       timeout=120, cwd=tmp_path)  # not the checkout, whose own adapters/ would come first
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not mpsfem's" in lines[0] and str(fake) in lines[0], r.stderr
    lib = subprocess.run([sys.executable, "-c", "import coupler"], capture_output=True, text=True, env=env,
                         timeout=120, cwd=tmp_path)
    assert lib.returncode == 1 and "ImportError: mpsfem: the package 'adapters'" in lib.stderr
