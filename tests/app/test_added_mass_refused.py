"""``fluid.adapter = "added_mass"`` is refused in a scene (issue 24, item 2).

The added-mass fluid (adapters/toy.py) is a stand-in for testing coupling schemes: it reads its added mass
and pressure from ``config["options"]``, which no scene key fills. On 758da93 a scene could choose it and a
run "completed" with zero load and a zero tip; now ``mpsfem validate`` and ``mpsfem run`` refuse it with one
line naming ``fluid.adapter``, exit 2 (the scene-error code), before anything starts. Tests that need it
build it in Python (tests/coupling/test_coupling_schedule.py), which still works.
"""
import pytest

from adapters.registry import create
from mpsfem import cli
from mpsfem.schema import SCHEMA

FAST = ["--set", "scene.t_end=0.01", "--set", "output.frames=false", "--set", "coupling.checkpoint_interval=0"]


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("scene", ["dam_break_plate", "dam_break"])
def test_validate_refuses_added_mass(scene, capsys):
    rc = cli.main(["validate", scene, "--set", "fluid.adapter=added_mass"])
    err = _one_line(capsys)
    assert rc == 2, err
    assert "fluid.adapter" in err and "added_mass" in err and "test stand-in" in err, err


def test_run_refuses_added_mass_before_anything_starts(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["run", "dam_break_plate", "--out", str(out), "--quiet", "--single-process",
                   "--set", "fluid.adapter=added_mass"] + FAST)
    err = _one_line(capsys)
    assert rc == 2, err
    assert "fluid.adapter" in err, err
    assert not (out / "results.h5").exists()


def test_listed_choices_leave_it_out_but_code_still_builds_it(capsys):
    """docs/scenes.md lists the choices a scene can take; Python code still creates the stand-in."""
    assert "added_mass" not in tuple(SCHEMA["fluid"]["adapter"].choices)
    assert create("fluid", "added_mass").name == "added_mass"
    assert cli.main(["validate", "dam_break_plate", "--set", "fluid.adapter=nosuch"]) == 2
    err = _one_line(capsys)
    assert "'mps'" in err and "added_mass" not in err, err
