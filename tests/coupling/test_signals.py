"""SIGTERM, SIGINT and SIGHUP end every kind of run as "interrupted", flushed, peers told;
the launcher's three processes die with it (issue 12 point 9, issue 13 point 4)."""
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import h5py
import pytest

from coupler.io.output import read_frames

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
LONG_FLUID = ["--set", "fluid.spacing=0.01", "--set", "scene.t_end=5", "--set", "scene.output_interval=0.01"]
LONG_COUPLED = ["--set", "scene.t_end=20", "--set", "coupling.heartbeat_timeout=2.0",
                "--set", "coupling.checkpoint_interval=0"]


def _wait(cond, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _frames(h5):
    try:
        with h5py.File(h5, "r", locking=False) as f:
            return len(f["fluid/frames"])
    except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
        return 0


def _windows(h5):
    try:
        with h5py.File(h5, "r", locking=False) as f:
            return len(f["coupling/windows/window"])
    except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
        return 0


def _children(pid):
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid):
    try:
        st = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return st != "Z"


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_a_signal_stops_a_fluid_run_as_interrupted(tmp_path, sig):
    """Before: SIGTERM/SIGHUP killed the process with status "running"; Ctrl-C recorded
    "completed" in 3 of 6 tries (a numba SystemError). Now exit 130, "interrupted by SIG...",
    the frames so far readable."""
    out = tmp_path / "run"
    p = subprocess.Popen(MPSFEM + ["run", "dam_break", "--out", str(out), "--quiet"] + LONG_FLUID,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        _wait(lambda: _frames(out / "results.h5") >= 3, 60, "three frames")
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-2000:]
    assert f"interrupted by {sig}" in err and "Traceback" not in err, err[-2000:]
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted" and sig in f.attrs["message"]
        assert 0.02 < f.attrs["t_final"] < 5
    assert len(list(read_frames(out / "results.h5"))) >= 3


def _start_three(out, extra=()):
    p = subprocess.Popen(MPSFEM + ["run", "dam_break_plate", "--out", str(out), "--quiet"] + LONG_COUPLED + list(extra),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    _wait(lambda: len(_children(p.pid)) == 3, 30, "the three processes")
    kids = _children(p.pid)
    _wait(lambda: _windows(out / "results.h5") > 0, 90, "the first flushed windows")
    return p, kids


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_launcher_takes_its_three_processes_along(tmp_path, how):
    """Before: SIGTERM to `mpsfem run` killed only the launcher, the coupler, fluid and structure
    kept running as orphans and results.h5 said "running". Now SIGTERM stops all three in order
    (exit 130, "interrupted"), and even a SIGKILLed launcher's children get SIGTERM from the
    kernel and record "interrupted"."""
    out = tmp_path / "run"
    p, kids = _start_three(out)
    try:
        p.send_signal(getattr(signal, how))
        p.wait(timeout=30)
        _wait(lambda: not any(_alive(k) for k in kids), 30, "the children to exit")
    finally:
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
    if how == "SIGTERM":
        assert p.returncode == 130, p.stderr.read()[-2000:]
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted", dict(f.attrs)
        assert "SIGTERM" in f.attrs["message"], f.attrs["message"]
        assert f.attrs["t_final"] < 20


def test_sigterm_to_the_fluid_process_is_reported_by_name_at_once(tmp_path):
    """A peer that gets SIGTERM tells the coupler before it goes: the run ends "interrupted"
    naming the fluid, well before the heartbeat timeout would (2 s here)."""
    out = tmp_path / "run"
    p, kids = _start_three(out, ["--set", "coupling.heartbeat_timeout=30"])
    try:
        fluid = [k for k in kids if "fluid\0--connect" in Path(f"/proc/{k}/cmdline").read_text()]
        assert len(fluid) == 1
        t0 = time.monotonic()
        os.kill(fluid[0], signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-2000:]
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert "fluid" in f.attrs["message"], f.attrs["message"]
    assert took < 25, took  # not the 30 s heartbeat timeout


def test_sigterm_stops_a_structure_run_as_interrupted(tmp_path):
    """A structure-only run: before, SIGTERM killed it with status "running"."""
    out = tmp_path / "run"
    p = subprocess.Popen(MPSFEM + ["run", "plate_vibration", "--out", str(out), "--quiet", "--set", "scene.t_end=500"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)

    def samples():
        try:
            with h5py.File(out / "results.h5", "r", locking=False) as f:
                return len(f["structure/plate/time"])
        except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
            return 0
    try:
        _wait(lambda: samples() > 10, 60, "the first flushed samples")
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-2000:]
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "interrupted" and "SIGTERM" in f.attrs["message"]
        n = len(f["structure/plate/time"])
        assert n > 10 and f["structure/plate/time"][-1] == pytest.approx(f.attrs["t_final"], abs=0.01)
