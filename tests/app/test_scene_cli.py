"""Scene files and the command line: defaults, --set overrides, clear errors with exit code 2."""
from pathlib import Path

import pytest

from mpsfem import cli
from mpsfem.scene import SceneError, builtin_scenes, load_scene, markdown, parse_toml, to_toml

ROOT = Path(__file__).resolve().parents[2]


def _cli(capsys, *argv):
    rc = cli.main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_builtin_fluid_scenes_exist_and_load():
    names = builtin_scenes()
    for n in ("hydrostatic", "dam_break", "dam_break_ko"):
        assert n in names
        sc = load_scene(n)
        assert sc["scene"]["name"] == n
        assert sc["fluid"]["re_ratio"] == 2.1  # default of the paper


def test_scenes_command_lists_one_line_each(capsys):
    rc, out, _ = _cli(capsys, "scenes")
    assert rc == 0
    lines = out.strip().splitlines()
    assert len(lines) == len(builtin_scenes())
    assert any(line.startswith("dam_break ") for line in lines)


def test_set_overrides_by_dotted_path_and_array_index():
    sc = load_scene("dam_break", ["fluid.spacing=0.01", "scene.t_end=0.2", "probes.0.position=[1.2, 0.02]",
                                  "fluid.ppe_method=\"ic0\""])
    assert sc["fluid"]["spacing"] == 0.01
    assert sc["scene"]["t_end"] == 0.2
    assert sc["probes"][0]["position"] == [1.2, 0.02]
    assert sc["fluid"]["ppe_method"] == "ic0"


def test_resolved_scene_round_trips_through_toml():
    sc = load_scene("dam_break", ["fluid.spacing=0.01"])
    again = parse_toml(to_toml(sc), "round trip")
    assert again["fluid"]["spacing"] == 0.01
    assert again["tank"]["interior"] == sc["tank"]["interior"]


def test_validate_reports_particle_counts(capsys):
    rc, out, _ = _cli(capsys, "validate", "dam_break", "--set", "fluid.spacing=0.01")
    assert rc == 0
    assert "800 fluid" in out  # 0.2 x 0.4 m at 0.01 m


@pytest.mark.parametrize("override, key, reason", [
    ("fluid.bogus=1", "fluid.bogus", "unknown key"),
    ("fluid.spacing=-0.01", "fluid.spacing", "must be > 0"),
    ("fluid.spacing=\"fine\"", "fluid.spacing", "must be a number"),
    ("fluid.dt=0", "fluid.dt", "must be > 0"),
    ("fluid.dt=0.01", "fluid.dt", "above the stability limit"),
    ("fluid.regions.0.box=[[0, 0], [2, 0.4]]", "fluid.regions.0.box", "not inside the tank"),
    ("probes.0.position=[5, 5]", "probes.0.position", "outside the domain"),
    ("tank.interior=[[0, 0], [1]]", "tank.interior", "must be"),
    ("fluid.ppe_method=\"magic\"", "fluid.ppe_method", ""),
    ("fluid.courant=0.9", "fluid.courant", ""),
])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_bad_scene_is_one_line_naming_the_key_with_exit_code_2(capsys, tmp_path, command, override, key, reason):
    argv = [command, "dam_break", "--set", override]
    if command == "run":
        argv += ["--out", str(tmp_path / "out"), "--quiet"]
    rc, out, err = _cli(capsys, *argv)
    assert rc == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert key in lines[0] and reason in lines[0]
    assert not (tmp_path / "out" / "results.h5").exists()


def test_bad_toml_file_and_unknown_scene(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene\nname = 1\n")
    rc, _, err = _cli(capsys, "validate", str(bad))
    assert rc == 2 and "not valid TOML" in err
    rc, _, err = _cli(capsys, "validate", "no_such_scene")
    assert rc == 2 and "no scene file or built-in scene" in err


def test_missing_required_key_is_named(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[scene]\nname = "x"\n\n[fluid]\nspacing = 0.01\n')
    with pytest.raises(SceneError) as e:
        load_scene(str(f))
    assert e.value.key == "scene.t_end"


def test_docs_scenes_md_is_generated_from_the_schema():
    """docs/scenes.md must be the output of `python -m mpsfem.scene` (regenerate it after a schema change)."""
    assert (ROOT / "docs" / "scenes.md").read_text() == markdown()


def test_pyamg_method_without_pyamg_installed_is_a_scene_error(capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyamg" else real(name, *a))
    rc, _, err = _cli(capsys, "validate", "dam_break", "--set", 'fluid.ppe_method="pyamg"')
    assert rc == 2 and "Traceback" not in err
    assert "fluid.ppe_method" in err and "mpsfem[pyamg]" in err
    monkeypatch.setattr(importlib.util, "find_spec", real)
    rc, _, _ = _cli(capsys, "validate", "dam_break", "--set", 'fluid.ppe_method="pyamg"')
    assert rc == 0  # installed here (the test extra): accepted
