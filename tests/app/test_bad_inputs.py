"""Bad scenes and overrides: each is one line on stderr naming the key, exit 2, no traceback.

The list is the tally of docs/reliability.md ("bad inputs tried / handled"): every case runs
``mpsfem validate`` (or ``mpsfem run`` where only a run can tell) in this process.
"""
from pathlib import Path
import os
import subprocess

import pytest

from mpsfem import cli

ROOT = Path(__file__).resolve().parents[2]

# (name, argv after "mpsfem", text the one line must contain)
CASES = [
    # --set paths through a number or a string (TypeError before)
    ("set_through_number", ["validate", "dam_break", "--set", "fluid.spacing.x=1"], "fluid.spacing.x"),
    ("set_through_box_corner", ["validate", "dam_break", "--set", "fluid.regions.0.box.0.0.0=1"],
     "fluid.regions.0.box.0.0.0"),
    ("set_through_string", ["validate", "dam_break", "--set", "scene.name.x=1"], "scene.name.x"),
    ("set_through_bool_last", ["validate", "dam_break", "--set", "tank.open_top.0=1"], "tank.open_top.0"),
    ("set_index_out_of_range", ["validate", "dam_break", "--set", "fluid.regions.5.box=[[0,0],[1,1]]"],
     "fluid.regions.5"),
    ("set_no_equals", ["validate", "dam_break", "--set", "fluid.spacing"], "fluid.spacing"),
    # size guards (MemoryError after 10.8 s before)
    ("spacing_tiny", ["validate", "dam_break", "--set", "fluid.spacing=1e-5"], "fluid.spacing"),
    ("elements_huge", ["validate", "dam_break_plate", "--set", "structures.0.elements=100000000"],
     "structures.0.elements"),
    ("elements_float", ["validate", "dam_break_plate", "--set", "structures.0.elements=1e8"], "structures.0.elements"),
    # non-finite vectors and boxes
    ("gravity_inf", ["validate", "dam_break", "--set", "fluid.gravity=[0,-inf]"], "fluid.gravity"),
    ("gravity_nan", ["validate", "dam_break", "--set", "fluid.gravity=[nan,-9.81]"], "fluid.gravity"),
    ("tank_inf", ["validate", "dam_break", "--set", "tank.interior=[[0,0],[inf,0.6]]"], "tank.interior"),
    ("tank_nan", ["validate", "dam_break", "--set", "tank.interior=[[nan,0],[1,0.6]]"], "tank.interior"),
    ("region_inf", ["validate", "dam_break", "--set", "fluid.regions.0.box=[[0,0],[0.2,inf]]"], "fluid.regions.0.box"),
    ("probe_nan", ["validate", "dam_break", "--set", "probes.0.position=[nan,0]"], "probes.0.position"),
    ("root_inf", ["validate", "dam_break_plate", "--set", "structures.0.root=[inf,0]"], "structures.0.root"),
    ("tip_force_nan", ["validate", "plate_vibration", "--set", "structures.0.loads.0.force=[nan,0]"],
     "structures.0.loads.0.force"),
    # plates that overlap each other or lie inside a wall
    ("plate_in_wall", ["validate", "dam_break_plate", "--set",
                       "walls=[{box = [[0.45, 0.0], [0.55, 0.2]]}]"], "structures.0"),
    # scene names that are paths
    ("name_empty", ["validate", "dam_break", "--set", "scene.name=\"\""], "scene.name"),
    ("name_absolute", ["validate", "dam_break", "--set", "scene.name=\"/tmp/elsewhere\""], "scene.name"),
    ("name_parent", ["validate", "dam_break", "--set", "scene.name=\"..\""], "scene.name"),
    ("name_slash", ["validate", "dam_break", "--set", "scene.name=\"a/b\""], "scene.name"),
    ("name_newline", ["validate", "dam_break", "--set", "scene.name=\"a\\nb\""], "scene.name"),
    # a sample of what already worked (kept so that it stays so)
    ("unknown_key", ["validate", "dam_break", "--set", "fluid.spacingg=0.01"], "fluid.spacingg"),
    ("negative_spacing", ["validate", "dam_break", "--set", "fluid.spacing=-0.01"], "fluid.spacing"),
    ("string_t_end", ["validate", "dam_break", "--set", "scene.t_end=soon"], "scene.t_end"),
    ("dt_too_large", ["validate", "dam_break", "--set", "fluid.dt=1.0"], "fluid.dt"),
    ("unknown_section", ["validate", "dam_break", "--set", "fluidd.spacing=1"], "fluidd"),
]


@pytest.mark.parametrize("name,argv,key", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_key(name, argv, key, capsys):
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert key in err, err
    assert "Traceback" not in err


def _scene_with(tmp_path, extra: str) -> str:
    from mpsfem.scene import builtin_scenes

    p = tmp_path / "scene.toml"
    p.write_text(builtin_scenes()["dam_break_plate"].read_text() + "\n" + extra)
    return str(p)


TWIN = """
[[structures]]
name = "twin"
root = [{x}, 0.0]
direction = [0.0, 1.0]
length = 0.2
thickness = 0.04
density = 2500.0
youngs_modulus = 1.0e7
"""


@pytest.mark.parametrize("x,ok", [(0.5, False), (0.53, False), (0.3, True)])
def test_overlapping_plates_are_refused(tmp_path, capsys, x, ok):
    """A second plate on the built-in one (root [0.5, 0], h 0.04) or 0.03 m beside it overlaps;
    0.2 m away it is accepted (so the check is not simply "one plate only")."""
    rc = cli.main(["validate", _scene_with(tmp_path, TWIN.format(x=x))])
    err = capsys.readouterr().err.strip()
    if ok:
        assert rc == 0, err
    else:
        assert rc == 2 and len(err.splitlines()) == 1 and "structures.1.root" in err and "overlaps" in err, err


def test_binary_scene_file(tmp_path, capsys):
    p = tmp_path / "scene.toml"
    p.write_bytes(bytes(range(256)) * 4)
    assert cli.main(["validate", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a text file" in err, err


@pytest.mark.parametrize("mode", [[], ["--single-process"]], ids=["three", "single"])
def test_missing_external_program_is_refused_before_anything_starts(tmp_path, capsys, mode):
    out = tmp_path / "run"
    rc = cli.main(["run", "dam_break_plate", "--out", str(out), "--quiet", "--set", "structure.adapter=external",
                   "--set", 'structure.command=["mpsfem-no-such-program-xyz"]'] + mode)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "structure.command" in err and "not found" in err, err
    assert not (out / "results.h5").exists()


def _readonly_mount(tmp_path):
    """A read-only folder even for root: a read-only tmpfs (skip where mounting is impossible)."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        os.chmod(d, 0o555)
        return d, lambda: os.chmod(d, 0o755)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {r.stderr.strip()}")
    return d, lambda: subprocess.run(["umount", str(d)], check=False)


@pytest.mark.parametrize("argv", [
    ["run", "hydrostatic", "--set", "scene.t_end=0.01"],
    ["run", "cantilever_elastica"],
    ["run", "dam_break_plate", "--single-process", "--set", "scene.t_end=0.01"],
    ["run", "dam_break_plate", "--set", "scene.t_end=0.01"],
], ids=["fluid", "structure", "coupled-single", "coupled-three"])
def test_read_only_out_is_one_line(tmp_path, capsys, argv):
    d, undo = _readonly_mount(tmp_path)
    try:
        rc = cli.main(argv + ["--out", str(d / "run"), "--quiet"])
    finally:
        undo()
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "--out" in err, err
