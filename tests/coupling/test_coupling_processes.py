"""Coupled runs as three processes: results as in one process, a dead peer named within seconds,
the external example beam, swapping the structure adapter by configuration."""
from pathlib import Path
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from coupler.runs.coupled import run_coupled
from mpsfem.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
EXTERNAL = ['structure.adapter=external',
            f'structure.command=["{sys.executable}","{ROOT / "examples" / "external_beam.py"}"]']


def _sets(items):
    return [a for kv in items for a in ("--set", kv)]


def _tip(path):
    with h5py.File(path / "results.h5") as f:
        return f["structure/plate/tip"][()], dict(f.attrs)


def test_three_processes_match_single_process(tmp_path):
    sets = ["scene.t_end=0.3", "coupling.transport=tcp"]
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "three"), "--quiet"] + _sets(sets),
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    res = run_coupled(load_scene("dam_break_plate", sets), tmp_path / "one", quiet=True)
    assert res.status == "completed"
    tip3, attrs3 = _tip(tmp_path / "three")
    tip1, _ = _tip(tmp_path / "one")
    assert attrs3["processes"] == "three" and attrs3["status"] == "completed"
    assert np.abs(tip1[:, 0]).max() > 1e-3  # the water reached the plate
    assert np.array_equal(tip3, tip1)  # deterministic: bit for bit the same run
    with h5py.File(tmp_path / "three" / "results.h5") as f:
        b = f["coupling/windows/bytes"][()]
        assert len(b) == 30 and b.min() > 1000  # interface data and frames travelled
        assert len(f["fluid/frames"]) == 16


@pytest.mark.parametrize("victim,sig", [("fluid", signal.SIGKILL), ("structure", signal.SIGSTOP)])
def test_dead_peer_is_named_within_seconds(tmp_path, victim, sig):
    """A peer that dies (SIGKILL) or stops answering (SIGSTOP) is named by the coupler."""
    ep = f"ipc://{tmp_path}/c.ipc"
    sets = _sets(["scene.t_end=5.0", "coupling.heartbeat_timeout=2.0"])
    coupler = subprocess.Popen(MPSFEM + ["coupler", "dam_break_plate", "--bind", ep, "--out", str(tmp_path)] + sets,
                               stderr=subprocess.PIPE, text=True, cwd=ROOT)
    fluid = subprocess.Popen(MPSFEM + ["fluid", "--connect", ep, "--timeout", "2"], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    struct = subprocess.Popen(MPSFEM + ["structure", "--connect", ep, "--timeout", "2"], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # wait until windows are being computed
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with h5py.File(tmp_path / "results.h5", "r", locking=False) as f:
                    if "structure/plate/time" in f and f["structure/plate/time"].shape[0] > 0:
                        break
            except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
                pass
            time.sleep(0.2)
        time.sleep(1.0)
        t_kill = time.monotonic()
        procs = {"fluid": fluid, "structure": struct}
        procs[victim].send_signal(sig)
        _, err = coupler.communicate(timeout=30)
        elapsed = time.monotonic() - t_kill
        survivor = procs["structure" if victim == "fluid" else "fluid"]
        survivor.wait(timeout=15)
    finally:
        for p in (coupler, fluid, struct):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
    assert coupler.returncode == 130, err
    assert f"the {victim} process was lost" in err, err
    print(f"{victim} ({sig.name}) named after {elapsed:.2f} s")
    assert elapsed < 6.0, elapsed  # timeout 2 s + teardown
    assert survivor.returncode == 0  # the other peer was told to finish
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["coupling/windows/window"].shape[0] > 0  # what was written is kept


def test_external_example_beam_joins_the_run(tmp_path):
    """examples/external_beam.py (numpy, pyzmq, msgpack only) against the built-in linear beam."""
    sets = ["scene.t_end=0.35", "structures.0.geometry=linear"]
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "ext"), "--quiet"]
                       + _sets(sets + EXTERNAL), capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    src = (ROOT / "examples" / "external_beam.py").read_text()
    assert "import mpsfem" not in src and "from coupler" not in src and "import structure_fem" not in src
    res = run_coupled(load_scene("dam_break_plate", sets), tmp_path / "beam", quiet=True)
    assert res.status == "completed"
    tip_e, attrs = _tip(tmp_path / "ext")
    tip_b, _ = _tip(tmp_path / "beam")
    assert attrs["processes"] == "three"
    assert np.abs(tip_b[:, 0]).max() > 3e-3
    assert np.abs(tip_e - tip_b).max() < 1e-6 * np.abs(tip_b).max()


def test_structure_adapter_swapped_by_configuration(tmp_path):
    """beam and skfem behind the same interface: same response to the same nodal loads (within the
    plane-strain stiffening of the continuum), and the coupled scene runs with either."""
    from adapters import create

    sc = load_scene("dam_break_plate")
    from coupler.runs.coupled import participant_configs

    _, scfg = participant_configs(sc)
    peaks = {}
    for adapter in ("beam", "skfem"):
        a = create("structure", adapter)
        desc = a.initialize(scfg)
        nn = len(desc["structures"][0]["nodes"])
        F = np.zeros((nn, 3))
        F[1:, 0] = 10.0 * 0.02  # 10 N/m across the plate, lumped on the nodes
        F[-1, 0] *= 0.5
        tips = [a.advance(w, 0.01 * w, 0.01, {"loads": {"plate": F}})["kinematics"]["plate"]["x"][-1, 0] - 0.5
                for w in range(30)]
        peaks[adapter] = max(tips)
    assert peaks["beam"] > 3e-4
    assert 0.85 < peaks["skfem"] / peaks["beam"] < 1.0  # E/(1 - nu^2): about 9 % stiffer
    sets = ["scene.t_end=0.35"]
    for adapter in ("beam", "skfem"):
        res = run_coupled(load_scene("dam_break_plate", sets + [f"structure.adapter={adapter}"]),
                          tmp_path / adapter, quiet=True)
        assert res.status == "completed"
        tip, _ = _tip(tmp_path / adapter)
        assert np.abs(tip[:, 0]).max() > 2e-3  # the water pushed the plate
        with h5py.File(tmp_path / adapter / "results.h5") as f:
            assert f["structure/plate"].attrs["kind"] == adapter


def test_ctrl_c_stops_all_three_processes(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(MPSFEM + ["run", "dam_break_plate", "--out", str(out), "--quiet", "--set", "scene.t_end=20"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with h5py.File(out / "results.h5", "r", locking=False) as f:
                if f["structure/plate/time"].shape[0] > 5:
                    break
        except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
            pass
        time.sleep(0.2)
    kids = [int(c) for c in Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()]
    assert len(kids) == 3
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert time.monotonic() - t0 < 15.0  # not the heartbeat-timeout stops of a silent peer (27 s seen)
    for k in kids:  # all gone (no zombies left: the launcher waited for them)
        assert not Path(f"/proc/{k}").exists() or "Z" in Path(f"/proc/{k}/stat").read_text().split()[2]
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["coupling/windows/window"].shape[0] > 5


def test_curve_keys_from_the_scene(tmp_path):
    keys = tmp_path / "keys"
    for name in ("coupler", "fluid", "structure"):
        subprocess.run(MPSFEM + ["keygen", str(keys), name], check=True, capture_output=True, cwd=ROOT)
    sets = ["scene.t_end=0.05", "coupling.transport=tcp", f'coupling.curve_keys="{keys}"']
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "run"), "--quiet"] + _sets(sets),
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr


def _tcp_connections_to(port):
    """Established loopback tcp connections to ``port`` (from /proc/net/tcp)."""
    n = 0
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        f = line.split()
        if int(f[2].split(":")[1], 16) == port and f[3] == "01":
            n += 1
    return n


@pytest.mark.parametrize("intruder", ["unknown_key", "fluid_key_as_structure"])
def test_curve_intruder_is_never_admitted(tmp_path, intruder):
    """The real fluid joins; then an intruder tries the structure seat (a key the coupler does not
    know, or the fluid's own key saying hello as the structure). Were it admitted, the run would
    start at once (results.h5 appears, t_end 0.05 s is reached): instead the intruder is refused
    (one line, exit 2) and the coupler keeps waiting with the seat empty."""
    keys = tmp_path / "keys"
    for name in ("coupler", "fluid", "structure"):
        subprocess.run(MPSFEM + ["keygen", str(keys), name], check=True, capture_output=True, cwd=ROOT)
    subprocess.run(MPSFEM + ["keygen", str(tmp_path / "other"), "structure"], check=True, capture_output=True)
    secret = {"unknown_key": tmp_path / "other" / "structure.key_secret",
              "fluid_key_as_structure": keys / "fluid.key_secret"}[intruder]
    sets = ["scene.t_end=0.05", "coupling.transport=tcp", f'coupling.curve_keys="{keys}"',
            "coupling.start_timeout=300"]
    port = __import__("coupler.runs.coupled", fromlist=["_free_port"])._free_port()
    ep = f"tcp://127.0.0.1:{port}"
    out = tmp_path / "refused"
    coupler = subprocess.Popen(MPSFEM + ["coupler", "dam_break_plate", "--bind", ep, "--out", str(out), "--quiet"]
                               + _sets(sets), stderr=subprocess.PIPE, text=True, cwd=ROOT)
    fluid = subprocess.Popen(MPSFEM + ["fluid", "--connect", ep, "--curve-secret", str(keys / "fluid.key_secret"),
                                       "--curve-server", str(keys / "coupler.key")], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, cwd=ROOT)
    thief = None
    try:
        deadline = time.monotonic() + 120  # the fluid warms up, then connects and says hello at once
        while _tcp_connections_to(port) < 1 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _tcp_connections_to(port) >= 1 and coupler.poll() is None
        time.sleep(0.5)
        thief = subprocess.Popen(MPSFEM + ["structure", "--connect", ep, "--curve-secret", str(secret),
                                           "--curve-server", str(keys / "coupler.key")], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        thief_out, _ = thief.communicate(timeout=60)
        time.sleep(2.0)  # an admitted structure would have started (and finished) the run by now
        assert coupler.poll() is None, coupler.communicate()[1]
        assert not (out / "results.h5").exists()
    finally:
        for p in (fluid, thief, coupler):
            if p is not None and p.poll() is None:
                p.kill()
            if p is not None:
                p.wait()
    assert thief.returncode == 2 and "refused" in thief_out, thief_out


def test_curve_keys_reach_an_external_structure(tmp_path):
    """With coupling.curve_keys, mpsfem run hands the external program its key files (environment)."""
    keys = tmp_path / "keys"
    for name in ("coupler", "fluid", "structure"):
        subprocess.run(MPSFEM + ["keygen", str(keys), name], check=True, capture_output=True, cwd=ROOT)
    sets = ["scene.t_end=0.05", "coupling.transport=tcp", f'coupling.curve_keys="{keys}"',
            "structures.0.geometry=linear",
            "coupling.start_timeout=20"]
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "run"), "--quiet"]
                       + _sets(sets + EXTERNAL), capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    tip, attrs = _tip(tmp_path / "run")
    assert attrs["status"] == "completed" and attrs["processes"] == "three" and len(tip) == 6  # t = 0 and 5 windows


def test_a_huge_stranger_message_during_a_run_changes_nothing(tmp_path):
    """Issue 12 point 2: 2 million tiny map entries (18 MB) sent to the coupler's endpoint by a
    connection that never said hello, mid-run: the run completes, bit for bit the run without it."""
    import zmq

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "wire"))  # tests/wire/ (test_security)
    from test_security import _big_hello

    big = _big_hello()
    ep = f"ipc://{tmp_path}/c.ipc"
    items = ["scene.t_end=0.4", "coupling.heartbeat_timeout=2.0"]
    coupler = subprocess.Popen(MPSFEM + ["coupler", "dam_break_plate", "--bind", ep, "--out", str(tmp_path / "hit"),
                                         "--quiet"] + _sets(items), stderr=subprocess.PIPE, text=True, cwd=ROOT)
    peers = [subprocess.Popen(MPSFEM + [role, "--connect", ep, "--timeout", "2"], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for role in ("fluid", "structure")]
    ctx = zmq.Context()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with h5py.File(tmp_path / "hit" / "results.h5", "r", locking=False) as f:
                    if f["structure/plate/time"].shape[0] > 2:
                        break
            except (OSError, KeyError, RuntimeError):  # RuntimeError: h5py reading a file mid-write
                pass
            time.sleep(0.1)
        s = ctx.socket(zmq.DEALER)
        s.linger = 0
        s.connect(ep)
        s.send(big)
        assert s.poll(20000)  # the stranger is answered (an error; only a live hub answers)
        _, err = coupler.communicate(timeout=120)
    finally:
        ctx.destroy(linger=0)
        for p in [coupler] + peers:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
    assert coupler.returncode == 0, err
    assert run_coupled(load_scene("dam_break_plate", items), tmp_path / "ref", quiet=True).status == "completed"
    tip_hit, attrs = _tip(tmp_path / "hit")
    tip_ref, _ = _tip(tmp_path / "ref")
    assert attrs["status"] == "completed" and np.array_equal(tip_hit, tip_ref)


@pytest.mark.parametrize("scheme", ["parallel-explicit", "implicit"])
def test_schemes_over_sockets_match_one_process(tmp_path, scheme):
    """parallel-explicit (concurrent advance) and implicit (save/restore over the wire) in three processes."""
    # "warn": window 28 of the impact stalls at a residual of 0.002 > 1e-4 (docs/coupling.md), accepted here
    sets = ["scene.t_end=0.3", f"coupling.scheme={scheme}", 'coupling.on_nonconvergence="warn"']
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "three"), "--quiet"] + _sets(sets),
                       capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert run_coupled(load_scene("dam_break_plate", sets), tmp_path / "one", quiet=True).status == "completed"
    tip3, _ = _tip(tmp_path / "three")
    tip1, _ = _tip(tmp_path / "one")
    assert np.abs(tip1[:, 0]).max() > 1e-3
    assert np.array_equal(tip3, tip1)
    with h5py.File(tmp_path / "three" / "results.h5") as f:
        its = f["coupling/windows/iterations"][()]
    assert (its.max() > 1) == (scheme == "implicit")


def test_a_duplicated_result_stops_the_run_as_a_protocol_error(tmp_path):
    """Issue 12 point 8 in a real run: an external structure that sends the result of window 5
    twice. Before, every later window shifted by one and the run said "completed"; now the run
    stops at window 6 with a protocol error naming the structure."""
    wrapper = tmp_path / "twice.py"
    wrapper.write_text(
        "import runpy, sys\n"
        f"ns = runpy.run_path({str(ROOT / 'examples' / 'external_beam.py')!r})\n"
        "Link, reply = ns['Link'], ns['Link'].reply\n"
        "def twice(self, to, kind, body=None):\n"
        "    reply(self, to, kind, body)\n"
        "    if kind == 'result' and to['window'] == 5:\n"
        "        reply(self, to, kind, body)\n"
        "Link.reply = twice\n"
        "sys.exit(ns['main'](sys.argv[1]))\n")
    sets = ["scene.t_end=0.2", "structures.0.geometry=linear", "structure.adapter=external",
            f'structure.command=["{sys.executable}","{wrapper}"]']
    r = subprocess.run(MPSFEM + ["run", "dam_break_plate", "--out", str(tmp_path / "run"), "--quiet"] + _sets(sets),
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode != 0, r.stderr
    assert "protocol error" in r.stderr and "structure" in r.stderr and "window 5" in r.stderr, r.stderr
    with h5py.File(tmp_path / "run" / "results.h5") as f:
        assert f.attrs["status"] != "completed"
        assert f["coupling/windows/window"].shape[0] == 6  # windows 0-5 kept, nothing after
