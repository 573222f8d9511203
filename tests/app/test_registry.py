"""The adapter registry: the built-in table equals the entry points mpsfem declares, and a
third-party package's entry point adds an adapter that ``create`` builds."""
import sys
import tomllib
from pathlib import Path

import pytest

from adapters import registry
from adapters.base import AdapterError

ROOT = Path(__file__).resolve().parents[2]


def test_builtin_table_equals_the_declared_entry_points():
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"][registry.GROUP]
    table = {f"{role}.{name}": target for role, names in registry.BUILTIN.items() for name, target in names.items()}
    assert table == declared


def test_every_builtin_target_loads_a_class_with_the_participant_calls():
    for role, names in registry.BUILTIN.items():
        for name, target in names.items():
            cls = registry.load(target)
            for call in ("initialize", "advance", "finalize"):
                assert callable(getattr(cls, call, None)), (target, call)


def test_an_entry_point_on_the_path_adds_an_adapter(tmp_path, monkeypatch):
    pkg = tmp_path / "thirdparty_fem"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from adapters.beam import BeamAdapter\n\n\nclass Mine(BeamAdapter):\n    name = 'mine'\n")
    info = tmp_path / "thirdparty_fem-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: thirdparty-fem\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{registry.GROUP}]\nstructure.mine = thirdparty_fem:Mine\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert registry.adapters()["structure"]["mine"] == "thirdparty_fem:Mine"
    obj = registry.create("structure", "mine")
    assert type(obj).__name__ == "Mine" and obj.role == "structure"
    monkeypatch.delitem(sys.modules, "thirdparty_fem", raising=False)


def test_unknown_adapter_and_unloadable_target_are_named():
    with pytest.raises(AdapterError, match="unknown structure adapter 'nope'"):
        registry.create("structure", "nope")
    with pytest.raises(AdapterError, match="cannot load adapter 'no_such_module:X'"):
        registry.load("no_such_module:X")


@pytest.mark.parametrize("mode", [["--single-process"], []])
def test_a_broken_plug_in_is_named_in_one_line_before_anything_starts(tmp_path, mode):
    """An entry point whose module cannot be imported: exit 2 and one line naming structure.adapter
    (before: a traceback from registry.load and exit 1)."""
    import subprocess

    info = tmp_path / "broken-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{registry.GROUP}]\nstructure.broken = no_such_module_xyz:X\n")
    env = dict(__import__("os").environ, PYTHONPATH=str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "mpsfem", "run", "dam_break_plate", "--out", str(tmp_path / "run"),
                        "--set", "structure.adapter=broken", "--set", "scene.t_end=0.01"] + mode,
                       capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert "structure.adapter: cannot load adapter 'no_such_module_xyz:X'" in r.stderr
