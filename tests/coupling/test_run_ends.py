"""Every end of a coupled run says what happened, on the last line, with the documented exit code
(issue 23, items 6 and 7). Before: a start timeout, a peer refused by CURVE and a coupler that
stopped answering all ended "interrupted", exit 130, with the reason lines above (or a launcher
that waited for ever); a Ctrl-C just after the coupler completed gave 130 and an empty reason."""
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import h5py

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]


def _sets(pairs):
    return [a for kv in pairs for a in ("--set", kv)]


def _last_line(text):
    return [line for line in text.splitlines() if line.strip()][-1]


def test_peers_that_never_connect_fail_with_the_reason(tmp_path):
    """A coupler whose peers never come: "failed", exit 1, naming both and the key to raise."""
    r = subprocess.run(MPSFEM + ["coupler", "dam_break_plate", "--bind", f"ipc://{tmp_path}/c.ipc", "--out",
                                 str(tmp_path / "run"), "--set", "coupling.start_timeout=1"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 1, r.stderr
    last = _last_line(r.stderr)
    assert "failed" in last and "fluid and structure did not connect within 1 s" in last, last
    assert "coupling.start_timeout" in last


def test_a_peer_refused_by_curve_ends_failed_naming_it(tmp_path):
    keys = tmp_path / "keys"
    for name in ("coupler", "fluid", "structure"):
        subprocess.run(MPSFEM + ["keygen", str(keys), name], check=True, capture_output=True, cwd=ROOT)
    subprocess.run(MPSFEM + ["keygen", str(tmp_path / "other"), "structure"], check=True, capture_output=True)
    # the structure presents a key the coupler does not know
    os.replace(tmp_path / "other" / "structure.key_secret", keys / "structure.key_secret")
    sets = ["scene.t_end=0.05", "coupling.transport=tcp", f'coupling.curve_keys="{keys}"',
            "coupling.heartbeat_timeout=2", "coupling.start_timeout=300"]
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "run"), "--quiet"] + _sets(sets),
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 1, r.stderr[-2000:]
    last = _last_line(r.stderr)
    assert last.startswith("mpsfem: run failed: the structure process exited with status 2"), last
    assert "--curve-secret" in last, last  # the peer's own reason, on the last line


def test_a_coupler_that_stops_answering_is_killed_and_named(tmp_path):
    """SIGSTOP the coupler mid-run: both peers lose it and exit; the launcher sends SIGTERM (which a
    stopped process does not act on), then SIGKILL, and reports it (before: it waited for ever)."""
    out = tmp_path / "run"
    p = subprocess.Popen(MPSFEM + ["run", "dam_break_plate", "--out", str(out), "--quiet"]
                         + _sets(["scene.t_end=20", "coupling.heartbeat_timeout=2", "coupling.checkpoint_interval=0"]),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    coupler = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and coupler is None:
            try:
                with h5py.File(out / "results.h5", "r", locking=False) as f:
                    if f["structure/plate/time"].shape[0] > 3:
                        kids = Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()
                        coupler = next(int(k) for k in kids
                                       if "\0coupler\0" in Path(f"/proc/{k}/cmdline").read_text())
            except (OSError, KeyError, RuntimeError, StopIteration):
                pass
            time.sleep(0.2)
        assert coupler is not None, "the run did not start"
        os.kill(coupler, signal.SIGSTOP)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        if coupler is not None and Path(f"/proc/{coupler}").exists():  # a stopped process ignores PDEATHSIG
            os.kill(coupler, signal.SIGKILL)
    assert p.returncode == 1, err[-2000:]
    last = _last_line(err)
    assert "failed" in last and "the coupler was killed" in last, last


def test_an_interrupt_after_the_coupler_completed_leaves_the_run_completed(tmp_path):
    from mpsfem.scene import load
    from coupler.runs import coupled, launch

    out = tmp_path / "run"
    res = coupled.run_coupled(load("dam_break_plate", ["scene.t_end=0.02"]), out, quiet=True)
    assert res.status == "completed"
    late = launch._result_from_file(out, "interrupted", 1.0, {"coupler": 0, "fluid": 0, "structure": 0})
    assert late.status == "completed" and late.message, late
