"""Three processes on three "machines": network namespaces joined by veth links, tcp with CURVE.

Skipped unless run as root with iproute2 (``ip netns``). The coupler binds tcp://0.0.0.0:PORT in
its namespace; the fluid and the structure reach it over their own veth links, each with its
own subnet, and authenticate with CURVE keys made by ``mpsfem keygen``. No file is shared at run
time except the keys (the coupler sends each peer its part of the scene).
"""
import os
from pathlib import Path
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
PY = [sys.executable, "-m", "mpsfem.cli"]


def _ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True)


def _netns_available():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    name = f"mpsprobe{os.getpid()}"
    try:
        _ip("netns", "add", name)
        _ip("netns", "del", name)
        return True
    except (subprocess.CalledProcessError, OSError):
        return False


@pytest.fixture
def namespaces():
    if not _netns_available():
        pytest.skip("needs root and ip netns")
    pid = os.getpid() % 100000
    ns = {"coupler": f"mc{pid}", "fluid": f"mf{pid}", "structure": f"ms{pid}"}
    for n in ns.values():
        _ip("netns", "add", n)
    try:
        addr = {}
        for i, role in enumerate(("fluid", "structure"), start=1):
            a, b = f"v{role[0]}{pid}", f"v{role[0]}c{pid}"
            _ip("link", "add", a, "type", "veth", "peer", "name", b)
            _ip("link", "set", a, "netns", ns[role])
            _ip("link", "set", b, "netns", ns["coupler"])
            _ip("-n", ns[role], "addr", "add", f"10.77.{i}.2/24", "dev", a)
            _ip("-n", ns["coupler"], "addr", "add", f"10.77.{i}.1/24", "dev", b)
            _ip("-n", ns[role], "link", "set", a, "up")
            _ip("-n", ns["coupler"], "link", "set", b, "up")
            addr[role] = f"10.77.{i}.1"
        for n in ns.values():
            _ip("-n", n, "link", "set", "lo", "up")
        yield ns, addr
    finally:
        for n in ns.values():
            subprocess.run(["ip", "netns", "del", n], capture_output=True)


def test_three_namespaces_over_veth_with_curve(namespaces, tmp_path):
    ns, addr = namespaces
    keys = tmp_path / "keys"
    auth = tmp_path / "authorized"
    auth.mkdir()
    for name in ("coupler", "fluid", "structure"):
        subprocess.run(PY + ["keygen", str(keys), name], check=True, capture_output=True, cwd=ROOT)
    for name in ("fluid", "structure"):
        shutil.copy(keys / f"{name}.key", auth / f"{name}.key")
    sets = ["scene.t_end=0.3", "coupling.transport=tcp"]
    port = 5790
    coupler = subprocess.Popen(["ip", "netns", "exec", ns["coupler"]] + PY + [
        "coupler", "dam_break_plate", "--bind", f"tcp://0.0.0.0:{port}", "--out", str(tmp_path / "run"), "--quiet",
        "--curve-secret", str(keys / "coupler.key_secret"), "--curve-authorized", str(auth)]
        + [a for kv in sets for a in ("--set", kv)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    peers = [subprocess.Popen(["ip", "netns", "exec", ns[role]] + PY + [
        role, "--connect", f"tcp://{addr[role]}:{port}", "--curve-secret", str(keys / f"{role}.key_secret"),
        "--curve-server", str(keys / "coupler.key")], cwd=ROOT, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True) for role in ("fluid", "structure")]
    try:
        _, err = coupler.communicate(timeout=120)
        for p in peers:
            p.wait(timeout=30)
    finally:
        for p in [coupler] + peers:
            if p.poll() is None:
                p.kill()
    assert coupler.returncode == 0, err
    assert all(p.returncode == 0 for p in peers)
    ref = run_coupled(load_scene("dam_break_plate", sets), tmp_path / "ref", quiet=True)
    assert ref.status == "completed"
    with h5py.File(tmp_path / "run" / "results.h5") as a, h5py.File(tmp_path / "ref" / "results.h5") as b:
        assert a.attrs["processes"] == "three"
        assert np.array_equal(a["structure/plate/tip"][()], b["structure/plate/tip"][()])
        assert a["coupling/windows/bytes"][()].min() > 1000
