"""A coupled run on a busy machine (issue 23, item 5): with four other processes spinning on the
two cores, the peers' heartbeats must still be answered while their kernels run (numba kernels
compiled with ``nogil=True``; big messages decoded outside the lock) and the run must complete.
Before, such runs ended with a peer "lost"."""
from pathlib import Path
import subprocess
import sys

import h5py
import pytest

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
BUSY = "import time\nend = time.time() + 1200\nwhile time.time() < end: pass\n"


@pytest.mark.slow
def test_walhorn_obstacle_completes_beside_four_busy_processes(tmp_path):
    hogs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(4)]
    try:
        out = tmp_path / "run"
        r = subprocess.run(MPSFEM + ["run", "walhorn_obstacle", "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=1200, cwd=ROOT)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "completed"
        assert f.attrs["t_final"] >= 0.4 * (1 - 1e-9)
