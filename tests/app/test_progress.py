"""The progress display: fits the terminal, plain lines elsewhere, ETA from measured steps,
and the first-run compile notice."""
import io
import os
import subprocess
import sys

import pytest

from coupler.io import progress as prog
from coupler.io.progress import Progress


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


class Clock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = Clock(100.0)
    monkeypatch.setattr(prog.time, "perf_counter", c)
    return c


def _redraws(text):
    """The lines a terminal shows: what follows each carriage return."""
    return [chunk for chunk in text.split("\r") if chunk]


@pytest.mark.parametrize("columns", [40, 80, 200])
def test_tty_line_never_exceeds_the_terminal_width(monkeypatch, clock, columns):
    monkeypatch.setenv("COLUMNS", str(columns))
    s = FakeTTY()
    p = Progress(10.0, "walhorn_obstacle", stream=s)
    for k in range(1, 6):
        clock.t += 1.0
        p.update(0.5 * k, 40 * k, "window 12  it 3  res 4.2e-05  plate tip (+0.0041, -0.0003) m")
    p.done()
    shown = _redraws(s.getvalue().rstrip("\n"))
    assert len(shown) == 5
    assert all(len(line) <= columns - 1 for line in shown), [len(x) for x in shown]
    assert "\n" not in s.getvalue().rstrip("\n")  # redrawn in place, one newline at the end
    if columns >= 80:  # the ETA is among the first fields kept
        assert "ETA 00:" in shown[-1]
    if columns == 200:  # nothing is dropped when there is room, and no padding to a fixed width
        assert shown[-1].rstrip().endswith("(+0.0041, -0.0003) m") and len(shown[-1]) < 160


def test_shorter_redraw_blanks_the_rest_of_the_previous_line(monkeypatch, clock):
    s = FakeTTY()
    p = Progress(1.0, "x", stream=s, width=200)
    clock.t += 1
    p.update(0.1, 10, "a long extra field " * 3)
    clock.t += 1
    p.update(0.2, 20, "")
    first, second = _redraws(s.getvalue())
    assert len(second) == len(first) <= 199 and len(first) > 100 and second.rstrip() != second


def test_not_a_tty_writes_plain_periodic_lines(clock):
    s = io.StringIO()
    p = Progress(1.0, "db", stream=s, every=5.0)
    for k in range(1, 21):  # 20 updates one second apart: lines at 1 s, 6 s, 11 s, 16 s
        clock.t += 1.0
        p.update(0.05 * k, k)
    p.done()
    lines = s.getvalue().splitlines()
    assert "\r" not in s.getvalue() and len(lines) == 4
    assert lines[0].startswith("db t 0.0500/1 s") and "t 0.8000/1 s" in lines[-1]


def test_eta_comes_from_measured_steps_not_from_the_compile(clock):
    s = io.StringIO()
    p = Progress(0.1, "db", stream=s, every=0.0)
    clock.t += 20.0  # the first step took 20 s (numba compiles)
    p.update(0.001, 1)
    assert "ETA --:--" in s.getvalue()  # nothing measured yet
    clock.t += 2.0  # then 0.004 s of simulated time in 2 s of wall time
    p.update(0.005, 41)
    # (0.1 - 0.005) s left at 0.002 s per wall second: 47.5 s, not 22 s * 0.95 / 0.05 = 418 s
    assert s.getvalue().splitlines()[-1].split("ETA ")[1].startswith("00:48")


def test_fit_drops_trailing_fields_first():
    from coupler.io.progress import fit

    assert fit(["abc", "defg", "hi"], 9) == "abc  defg"
    assert fit(["abc", "defg", "hi"], 8) == "abc"
    assert fit(["abcdefghij", "x"], 4) == "abcd"


def test_kernels_compiled_false_with_an_empty_numba_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty"))
    code = "from coupler.runtime.kernels import compiled; print(compiled())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_first_run_announces_the_compile(monkeypatch, tmp_path, capsys):
    from mpsfem import cli

    from coupler.runtime import kernels

    monkeypatch.setattr(kernels, "compiled", lambda package="fluid_mps": False)
    rc = cli.main(["run", "hydrostatic", "--out", str(tmp_path / "h"), "--set", "scene.t_end=0.002",
                   "--set", "fluid.spacing=0.05"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "first run: compiling the numba kernels" in err


def test_version(capsys):
    import tomllib
    from pathlib import Path

    from coupler import __version__

    from mpsfem import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"mpsfem {__version__}"
    root = Path(__file__).resolve().parents[2]
    assert tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"] == __version__
