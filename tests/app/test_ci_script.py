"""`.ci/run` runs the slow validation tests too (issue 23, item 13): before, the fine validations
(Kleefsman at 0.025 m, Walhorn 3D wide, density ratios 0.01 and 0.005, the fine one-sided plate) were
always deselected, so a regression there landed unseen."""
from pathlib import Path
import shlex

CI = Path(__file__).resolve().parents[2] / ".ci" / "run"


def _commands():
    lines = [line.split("#")[0].strip() for line in CI.read_text().splitlines()]
    return [shlex.split(part) for line in lines if line for part in line.split("&&")]


def test_ci_runs_the_fast_suite_then_the_slow_one():
    pytest_runs = [c for c in _commands() if c[:3] == ["python", "-m", "pytest"]]
    markers = [c[c.index("-m", 3) + 1] if "-m" in c[3:] else None for c in pytest_runs]
    assert markers == [None, "slow"], pytest_runs  # the README's command, then the slow runs
