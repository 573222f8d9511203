"""Bad input, round two (issue 23 item 12): each is one line on stderr naming the key or the flag, exit 2
(141 for a reader that closed the pipe), no traceback, and never a silent "completed".

Counted in the tally of docs/reliability.md ("Bad input, round two"). Every case checks a scene with
``mpsfem validate`` in this process (no run), so the file takes a few seconds.
"""
import os
from pathlib import Path
import re
import socket
import subprocess
import sys

import msgpack
import pytest

from adapters import statecodec
from mpsfem import cli
from mpsfem.scene import builtin_scenes

ROOT = Path(__file__).resolve().parents[2]
DEEP = "[" * 5000 + "]" * 5000

# (name, argv after "mpsfem", text the one line must contain)
CASES = [
    # time steps: 1e-300 s underflowed dt^2 to 0 in the PPE (ZeroDivisionError naming no key, after the start-up)
    ("dt_underflow", ["validate", "dam_break", "--set", "fluid.dt=1e-300"], "fluid.dt"),
    ("dt_underflow_coupled", ["validate", "dam_break_plate", "--set", "fluid.dt=1e-300"], "fluid.dt"),
    ("dt_tiny_short_run", ["validate", "dam_break", "--set", "fluid.dt=1e-13", "--set", "scene.t_end=1e-12"],
     "fluid.dt"),
    ("dt_too_many_steps", ["validate", "dam_break", "--set", "fluid.dt=1e-9"], "fluid.dt"),
    ("structure_dt_underflow", ["validate", "plate_vibration", "--set", "structure.dt=1e-300"], "structure.dt"),
    # one window longer than the run: one structure step for the whole run, without a word
    ("k_huge", ["validate", "dam_break_plate", "--set", "coupling.k=1000000000"], "coupling.k"),
    ("k_one_above", ["validate", "dam_break_plate", "--set", "coupling.k=601"], "coupling.k"),
    # walls that leave no fluid: the run "completed" with no fluid
    ("wall_over_fluid", ["validate", "dam_break", "--set", "walls=[{box = [[0.0, 0.0], [0.3, 0.5]]}]"],
     "walls.0.box"),
    ("wall_fills_tank", ["validate", "dam_break", "--set", "walls=[{box = [[0.0, 0.0], [1.2, 0.6]]}]"],
     "walls.0.box"),
    ("two_walls_over_fluid", ["validate", "dam_break", "--set",
                              "walls=[{box = [[0.0, 0.0], [0.1, 0.5]]}, {box = [[0.1, 0.0], [0.3, 0.5]]}]"],
     "walls.0.box"),
    # a structure standing in the initial water column: accepted before
    ("beam_in_water", ["validate", "dam_break_plate", "--set", "structures.0.root=[0.1, 0.0]"], "structures.0.root"),
    ("plate_in_water_3d", ["validate", "dam_break_plate_3d", "--set", "structures.0.origin=[0.1, 0.0, 0.0]"],
     "structures.0.origin"),
    # names with bidirectional-format, zero-width and line-separator characters became folder names
    ("name_rtl_override", ["validate", "dam_break", "--set", 'scene.name="abc\\u202Ecba"'], "scene.name"),
    ("name_zero_width", ["validate", "dam_break", "--set", 'scene.name="a\\u200Bb"'], "scene.name"),
    ("name_line_separator", ["validate", "dam_break", "--set", 'scene.name="a\\u2028b"'], "scene.name"),
    # a --set value nested 5000 deep: RecursionError traceback
    ("set_nested_deep", ["validate", "dam_break", "--set", f"fluid.gravity={DEEP}"], "fluid.gravity"),
]


def _one_line(rc, err, key):
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err[:2000]
    assert key in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("name,argv,key", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_naming_the_key(name, argv, key, capsys):
    rc = cli.main(argv)
    _one_line(rc, capsys.readouterr().err.strip(), key)


@pytest.mark.parametrize("argv", [
    ["dam_break_plate", "--set", "coupling.k=600"],  # the window as long as the run: still one window
    ["dam_break", "--set", "walls=[{box = [[0.0, 0.0], [0.1, 0.5]]}]"],  # a wall over half the column
    ["dam_break_plate", "--set", "fluid.regions.0.box=[[0.0, 0.0], [0.48, 0.2]]"],  # water against the plate
    ["dam_break", "--set", 'scene.name="caf\u00e9 run"'],  # letters beyond ASCII and inner spaces stay allowed
] + [[name] for name in builtin_scenes()], ids=["k_at_bound", "wall_half", "touching", "name_unicode"]
    + list(builtin_scenes()))
def test_good_neighbours_still_validate(argv, capsys):
    """The limits refuse only the bad cases: their neighbours and every built-in scene validate."""
    rc = cli.main(["validate"] + argv)
    assert rc == 0, capsys.readouterr().err


def test_deeply_nested_toml_file_is_one_line_naming_the_file(tmp_path, capsys):
    p = tmp_path / "deep.toml"
    p.write_text(f"x = {DEEP}\n")
    rc = cli.main(["validate", str(p)])
    err = capsys.readouterr().err.strip()
    _one_line(rc, err, str(p))
    assert "nested too deeply" in err, err


def test_a_huge_value_is_echoed_short(tmp_path, capsys):
    """A 200,000-item gravity list (the issue's had 2,000,000: 10 MB on one line) is echoed cut short."""
    text = builtin_scenes()["dam_break"].read_text()
    big = "gravity = [" + ", ".join(["0.0"] * 200_000) + "]"
    p = tmp_path / "big.toml"
    p.write_text(re.sub(r"(?m)^gravity = .*$", big, text))
    rc = cli.main(["validate", str(p)])
    err = capsys.readouterr().err.strip()
    _one_line(rc, err, "fluid.gravity")
    assert len(err) < 300 and "..." in err, err[:400]


def test_a_long_name_is_echoed_short(capsys):
    rc = cli.main(["validate", "dam_break", "--set", "scene.name=\"" + "a/" * 50_000 + "\""])
    err = capsys.readouterr().err.strip()
    _one_line(rc, err, "scene.name")
    assert len(err) < 400, err[:500]


@pytest.mark.parametrize("command", [["validate", "dam_break"], ["scenes"]])
def test_a_closed_pipe_ends_quietly(command):
    """``mpsfem validate X | head -1``: the reader is gone before the output is written (its read end
    is closed before the program starts, so this is the case every time): exit 141, no traceback."""
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-m", "mpsfem"] + command, stdout=w, stderr=subprocess.PIPE,
                              text=True, timeout=300, cwd=ROOT)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr  # cli.EXIT_PIPE
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_ipv6_bind_is_one_line_naming_bind(tmp_path, capsys):
    rc = cli.main(["coupler", "dam_break_plate", "--bind", "tcp://[::1]:5999", "--out", str(tmp_path / "r"),
                   "--quiet"])
    _one_line(rc, capsys.readouterr().err.strip(), "--bind")


def test_bind_to_a_port_in_use_is_one_line_naming_bind(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = cli.main(["coupler", "dam_break_plate", "--bind", f"tcp://127.0.0.1:{port}", "--out",
                       str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err.strip()
    _one_line(rc, err, "--bind")
    assert "in use" in err, err


@pytest.mark.parametrize("key", [
    {"__t__": "tuple", "items": [[1, 2]]},  # a tuple holding a list: TypeError before
    {"__t__": "tuple", "items": [{"a": 1}]},  # a tuple holding a map
    [1, 2],  # a bare list (refused before too)
], ids=["tuple_list", "tuple_map", "list"])
def test_unhashable_state_map_key_is_a_state_error(key):
    data = msgpack.packb({"format": statecodec.FORMAT, "version": statecodec.VERSION,
                          "data": {"__t__": "map", "items": [[0, 1], [key, 2]]}}, use_bin_type=True)
    with pytest.raises(statecodec.StateError, match="unhashable map key .* entry 1"):
        statecodec.loads(data, what="checkpoint x.ckpt")
