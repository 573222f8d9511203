"""How soon a coupled run stops after SIGTERM to its fluid peer (docs/reliability.md).

    python benchmarks/peer_signal.py [--tries 2] [--heartbeat 30]

Starts ``mpsfem run dam_break_plate`` (three processes, a long heartbeat timeout so that only
the peer's own message can stop the run quickly), waits for the first flushed windows, sends
SIGTERM to the fluid process and prints the seconds until the launcher has exited, its exit
code and the status and message in results.h5.
"""
import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import h5py


# _children and _windows as in tests/coupling/test_signals.py: this script runs without the tests
def _children(pid):
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _windows(h5):
    try:
        with h5py.File(h5, "r", locking=False) as f:
            return len(f["coupling/windows/window"])
    except (OSError, KeyError):
        return 0


def one(out: Path, heartbeat: float):
    cmd = [sys.executable, "-m", "mpsfem.cli", "run", "dam_break_plate", "--out", str(out), "--quiet",
           "--set", "scene.t_end=20", "--set", f"coupling.heartbeat_timeout={heartbeat}",
           "--set", "coupling.checkpoint_interval=0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 120
    while time.monotonic() < end and not (len(_children(p.pid)) == 3 and _windows(out / "results.h5") > 0):
        time.sleep(0.05)
    fluid = [k for k in _children(p.pid) if "fluid\0--connect" in Path(f"/proc/{k}/cmdline").read_text()]
    t0 = time.monotonic()
    os.kill(fluid[0], signal.SIGTERM)
    p.communicate(timeout=heartbeat + 60)
    took = time.monotonic() - t0
    with h5py.File(out / "results.h5", "r") as f:
        return took, p.returncode, str(f.attrs["status"]), str(f.attrs["message"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tries", type=int, default=2)
    ap.add_argument("--heartbeat", type=float, default=30.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.tries):
            took, rc, st, msg = one(Path(d) / f"run{i}", a.heartbeat)
            print(f"try {i + 1}: launcher exited {took:.2f} s after SIGTERM to the fluid, "
                  f"exit {rc}, status {st}: {msg}")


if __name__ == "__main__":
    main()
