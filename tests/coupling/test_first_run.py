"""The first coupled run after ``pip install``, on a busy machine (issue 23, item 4).

Before, the fluid peer compiled its numba kernels before it connected, and the coupler gave up
after ``coupling.start_timeout`` (60 s; the compile took 144 s with both cores busy) with
"interrupted", exit 130, and nothing about compiling. Now a peer says hello at once, tells the
coupler that it compiles, and compiles in a child process while its heartbeats go on.
Here: an empty numba cache (NUMBA_CACHE_DIR), both cores busy, and a start timeout of 5 s, far
shorter than any cold compile.
"""
import os
from pathlib import Path
import subprocess
import sys

import h5py

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
BUSY = "import time\nend = time.time() + 900\nwhile time.time() < end: pass\n"


def test_a_cold_cache_on_a_busy_machine_still_runs(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    hogs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(2)]
    try:
        out = tmp_path / "run"
        r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(out), "--set", "scene.t_end=0.02",
                                     "--set", "coupling.start_timeout=5"],
                           capture_output=True, text=True, timeout=900, cwd=ROOT, env=env)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert r.returncode == 0, r.stderr[-3000:]
    assert "compiling the numba kernels" in r.stderr  # the peer says so, and the coupler waits
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "completed"
    shown = subprocess.run(MPSFEM + ["cache"], capture_output=True, text=True, timeout=300, env=env, check=True)
    assert str(tmp_path / "numba-cache") in shown.stdout
    fluid = next(line for line in shown.stdout.splitlines() if line.startswith("fluid"))
    assert ", compiled;" in fluid, shown.stdout
    cleared = subprocess.run(MPSFEM + ["cache", "clear"], capture_output=True, text=True, timeout=300, env=env,
                             check=True)
    fluid = next(line for line in cleared.stdout.splitlines() if line.startswith("fluid"))
    assert " 0 of " in fluid and "not compiled" in fluid, cleared.stdout
