"""docs/python.md: every python block runs, in order, in an empty folder, and does what it says."""
import re
from pathlib import Path

import numpy as np
import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "python.md"


def test_python_md_examples_run(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(tmp_path)
    ns = {}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), ns)
    out = capsys.readouterr().out
    assert ns["result"].status == "completed" and ns["result"].time == pytest.approx(0.05, abs=1e-12)
    assert (tmp_path / "runs/small_dam_break/results.h5").is_file()
    assert "1000.0 auto" in out
    assert len(re.findall(r"t = [0-9.]+ s: 200 fluid particles", out)) == 6  # frames every 0.01 s
    solver = ns["solver"]
    assert solver.time >= 0.02 and solver.steps >= 5
    assert ns["fluid"].sum() == 200 and solver.pressure[ns["fluid"]].max() > 100.0
    assert np.isfinite(ns["probe_p"]).all() and len(ns["probe_t"]) == ns["result"].steps
    assert ns["run"].solver.time == pytest.approx(0.05, abs=1e-12)
    assert out.strip().splitlines()[-1].startswith("completed")


def test_readme_python_api_example_runs(tmp_path, monkeypatch, capsys):
    text = (DOC.parents[1] / "README.md").read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, re.S)
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert (tmp_path / "runs/db/results.h5").is_file()
    assert ns["solver"].steps == 1 and ns["solver"].pressure.max() > 100.0
