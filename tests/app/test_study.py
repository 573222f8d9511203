"""`mpsfem study`: sweeps, their rows and figures, convergence, diverged runs and bad input."""
import csv
from pathlib import Path

import pytest

from mpsfem.study import finest, parse_vary, plan, split_values, StudyError
from mpsfem.study_report import pareto_front

PNG = b"\x89PNG\r\n\x1a\n"


def _rows(folder):
    with open(Path(folder) / "study.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _png(path):
    data = Path(path).read_bytes()
    return data[:8] == PNG and len(data) > 2000


def test_dam_break_spacing_study_against_martin_moyce(tmp_path, mpsfem):
    """Two spacings to T = 3.6: both runs measured against Martin & Moyce; the finer one has the
    smaller front-speed error (0.14 -> 0.08 to 0.09 measured), more particles and more steps."""
    out = tmp_path / "db"
    rc, stdout, err = mpsfem("study", "dam_break", "--vary", "fluid.spacing=0.02,0.01",
                           "--set", "scene.t_end=0.36", "--jobs", "2", "--out", out)
    assert rc == 0, err
    rows = _rows(out)
    assert [r["run"] for r in rows] == ["run_00", "run_01"]
    assert [r["fluid.spacing"] for r in rows] == ["0.02", "0.01"]
    for col in ("status", "wall_time_s", "process_s", "steps", "particles", "error", "front_error", "speed_error",
                "order", "reference", "message"):
        assert col in rows[0]
    assert all(r["status"] == "completed" for r in rows)
    coarse, fine = rows
    assert 0 < float(coarse["wall_time_s"]) < float(coarse["process_s"])
    assert int(fine["particles"]) > int(coarse["particles"]) and int(fine["steps"]) > int(coarse["steps"])
    for r in rows:
        assert 0 < float(r["front_error"]) < 0.25 and 0 < float(r["speed_error"]) < 0.25
        assert float(r["error"]) == float(r["front_error"])  # the headline error of a dam break
    assert float(fine["speed_error"]) < 0.8 * float(coarse["speed_error"])
    md = (out / "study.md").read_text()
    assert md == stdout
    assert "Martin & Moyce" in md and md.count("| completed |") == 2
    assert _png(out / "pareto.png")
    assert (out / "run_00" / "results.h5").is_file() and (out / "run_01" / "results.h5").is_file()


def test_diverged_run_is_a_row(tmp_path, mpsfem):
    out = tmp_path / "div"
    rc, stdout, err = mpsfem("study", "dam_break", "--vary", "fluid.velocity_limit=0.2,0",
                           "--set", "fluid.spacing=0.02", "--set", "scene.t_end=0.05", "--jobs", "2",
                           "--out", out)
    assert rc == 0, err
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["diverged", "completed"]
    assert "0.2" in rows[0]["message"] or "velocity" in rows[0]["message"].lower()
    assert rows[0]["error"] == ""
    assert "run_00: diverged:" in stdout
    assert _png(out / "pareto.png")


def test_structure_time_step_study_against_finest(tmp_path, mpsfem):
    """plate_vibration with Newmark dt 0.01, 0.005, 0.0025 s: tip error against the dt = 0.0025 s run
    falls about 4x per halving (second order)."""
    out = tmp_path / "pv"
    rc, _, err = mpsfem("study", "plate_vibration", "--vary", "structure.dt=0.01,0.005,0.0025",
                      "--set", "scene.t_end=1.0", "--reference", "finest", "--jobs", "2", "--out", out)
    assert rc == 0, err
    rows = _rows(out)
    e = [float(r["tip_error"]) for r in rows]
    assert rows[2]["reference"] == "yes" and e[2] == 0.0
    assert e[0] > 2.5 * e[1] > 0
    assert 1.5 < float(rows[1]["order"]) < 2.5


def test_elastica_element_study_against_data(tmp_path, mpsfem):
    out = tmp_path / "ce"
    rc, stdout, err = mpsfem("study", "cantilever_elastica", "--vary", "structures.0.elements=2,4,8",
                           "--jobs", "2", "--out", out)
    assert rc == 0, err
    e = [float(r["tip_error"]) for r in _rows(out)]
    assert e[0] > e[1] > e[2] > 0 and e[2] < 0.005  # against the elastica table at k = 10
    assert "elastica table" in stdout
    # measured again against the finest run, without running again
    rc, stdout, err = mpsfem("study", "cantilever_elastica", "--vary", "structures.0.elements=2,4,8",
                           "--reference", "finest", "--reuse", "--out", out)
    assert rc == 0, err
    assert err.count("(reused)") == 3
    rows = _rows(out)
    assert [r["reference"] for r in rows] == ["", "", "yes"] and float(rows[2]["tip_error"]) == 0.0
    assert float(rows[0]["tip_error"]) > float(rows[1]["tip_error"]) > 0


@pytest.mark.parametrize("argv, words", [
    (["--vary", "fluid.no_such_key=1,2"], "fluid.no_such_key: unknown key"),
    (["--vary", "fluid.spacing="], "non-empty"),
    (["--vary", "fluid.spacing=0.02,,0.01"], "non-empty"),
    (["--vary", "fluid.spacing"], "KEY=v1,v2"),
    ([], "at least one --vary"),
    (["--vary", "fluid.spacing=-0.01"], "must be > 0"),
    (["--vary", "fluid.spacing=0.02", "--metric", "nonsense"], "--metric nonsense"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, mpsfem, argv, words):
    rc, out, err = mpsfem("study", "dam_break", *argv, "--out", tmp_path / "s")
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and words in err and "Traceback" not in err
    assert not (tmp_path / "s" / "run_00").exists()


def test_no_reference_data_is_refused(tmp_path, mpsfem):
    rc, _, err = mpsfem("study", "plate_vibration", "--vary", "structure.dt=0.01",
                      "--set", "structures.0.loads.0.release_time=1.0", "--reference", "data", "--out", tmp_path)
    assert rc == 2 and "no reference data" in err


def test_values_plan_and_finest():
    assert split_values("[0.0,0.025],[0.0,0.05], 3") == ["[0.0,0.025]", "[0.0,0.05]", "3"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]
    varies = [parse_vary("coupling.k=5,10"), parse_vary("fluid.spacing=0.02,0.01")]
    runs = plan("dam_break_plate", varies, ["scene.t_end=0.1"])
    assert len(runs) == 4
    assert runs[1].assignments == [("coupling.k", "5"), ("fluid.spacing", "0.01")]
    assert runs[1].scene["fluid"]["spacing"] == 0.01 and runs[1].scene["structure"]["dt"] == pytest.approx(0.005)
    ref = finest(runs, varies)  # smallest spacing, last value of the other key
    assert ref.assignments == [("coupling.k", "10"), ("fluid.spacing", "0.01")]
    varies = [parse_vary("structures.0.elements=4,8"), parse_vary("structure.dt=0.002,0.001")]
    runs = plan("plate_vibration", varies, [])
    assert finest(runs, varies).assignments == [("structures.0.elements", "8"), ("structure.dt", "0.001")]
    with pytest.raises(StudyError):
        plan("dam_break", [parse_vary("fluid.spacing=0.01"), parse_vary("fluid.spacing=0.02")], [])


def test_pareto_front():
    pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.1), (4.0, 0.1), (0.5, 0.9), (5.0, 0.01)]
    assert pareto_front(pts) == [4, 0, 2, 5]


def test_coupled_rows_show_nonconvergence_and_oscillation(tmp_path, mpsfem):
    """Plate wet on one side: the serial-explicit row shows the detected limit cycle, the implicit
    row held to 2 iterations of the accelerator alone (no Newton fallback, no split windows;
    accepted with "warn") its non-converged windows."""
    out = tmp_path / "cp"
    rc, stdout, err = mpsfem("study", "dam_break_plate", "--vary", "coupling.scheme=serial-explicit,implicit",
                           "--set", "fluid.regions.0.box=[[0.0, 0.0], [0.48, 0.2]]", "--set", "scene.t_end=0.25",
                           "--set", "coupling.max_iterations=2", "--set", 'coupling.on_nonconvergence="warn"',
                           "--set", "coupling.newton_fallback=false", "--set", "coupling.window_splits=0",
                           "--set", "output.frames=false", "--out", out)
    assert rc == 0, err
    explicit, implicit = _rows(out)
    assert explicit["status"] == implicit["status"] == "completed"
    assert explicit["oscillation"] == "yes" and explicit["nonconverged_windows"] == "0"
    assert float(explicit["mean_iterations"]) == 1.0
    assert implicit["oscillation"] == "" and 0 < int(implicit["nonconverged_windows"]) <= 25
    assert 1.0 < float(implicit["mean_iterations"]) <= 2.0
    assert "| it/window | not converged | oscillation |" in stdout
