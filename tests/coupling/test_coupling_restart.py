"""Checkpoints and restart: a run killed mid-way and restarted repeats the uninterrupted run bit for bit."""
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np

from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
SETS = ["scene.t_end=0.5", "coupling.checkpoint_windows=10", "coupling.checkpoint_keep=10",
        "coupling.heartbeat_timeout=2.0"]


def _series(path):
    with h5py.File(path / "results.h5") as f:
        return ({k: f[f"structure/plate/{k}"][()] for k in ("time", "tip", "R", "theta")},
                f["coupling/windows/window"][()], f["probes/plate_foot/pressure"][()], dict(f.attrs),
                len(f["fluid/frames"]))


def _restart_repeats_the_run(tmp_path, sets, keep):
    """Run to the end, delete all checkpoints but the first ``keep``, restart in one process
    from the last one kept, and compare the results bit for bit."""
    full = tmp_path / "full"
    assert run_coupled(load_scene("dam_break_plate", sets), full, quiet=True).status == "completed"
    part = tmp_path / "part"
    shutil.copytree(full, part)
    for p in sorted((part / "checkpoints").glob("*.ckpt"))[keep:]:
        p.unlink()
    r = subprocess.run(MPSFEM + ["run", "--restart", str(part), "--single-process", "--quiet"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    a, b = _series(full), _series(part)
    for k in a[0]:
        assert np.array_equal(a[0][k], b[0][k]), k
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2]) and a[4] == b[4]


def test_restart_from_checkpoint_in_one_process_is_bitwise(tmp_path):
    _restart_repeats_the_run(tmp_path, SETS, keep=2)  # windows 10 and 20


def test_killed_three_process_run_restarts_and_matches(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(MPSFEM + ["run", "dam_break_plate", "--out", str(out), "--quiet"]
                         + [a for kv in SETS for a in ("--set", kv)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (out / "checkpoints" / "window_0000020.ckpt").exists():
        time.sleep(0.05)
    assert (out / "checkpoints" / "window_0000020.ckpt").exists()
    # kill the fluid process that our launcher started (a peer dying mid-run)
    fluid = [c for c in _children(p.pid) if "fluid\0--connect" in _cmdline(c)]
    assert len(fluid) == 1
    os.kill(fluid[0], signal.SIGKILL)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["status"] == "interrupted"
    r = subprocess.run(MPSFEM + ["run", "--restart", str(out), "--quiet"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ref = tmp_path / "ref"
    assert run_coupled(load_scene("dam_break_plate", SETS), ref, quiet=True).status == "completed"
    a, b = _series(ref), _series(out)
    assert b[3]["status"] == "completed" and b[3]["processes"] == "three"
    for k in a[0]:
        assert np.array_equal(a[0][k], b[0][k]), k
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def _children(pid):
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(c) for c in text.split()]


def _cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def test_restart_of_an_implicit_run_is_bitwise(tmp_path):
    """An implicit run restarts from its checkpoint too (the fluid's stored boundary motion after an
    implicit window lacked the accelerations a fresh participant has, so the restart refused the
    checkpoint: "keys ... differ")."""
    sets = ["scene.t_end=0.06", "coupling.checkpoint_windows=2", "coupling.checkpoint_keep=10",
            'coupling.scheme="implicit"', 'coupling.on_nonconvergence="warn"']
    _restart_repeats_the_run(tmp_path, sets, keep=1)
