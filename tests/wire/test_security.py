"""Security and wire-protocol hardening (issue 12, points 1-5, 8, 11 and the refusal log limit).

Everything runs on loopback (ipc in a tmp dir or tcp://127.0.0.1). Each test names the point it
covers; each fails on the code before the fix (see docs/reliability.md).
"""
import logging
import os
from pathlib import Path
import pickle
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq

from crafted import many_maps  # tests/wire/crafted.py
from adapters import create
from adapters.base import AdapterError
from adapters.statecodec import StateError, check_like, dumps, loads
from coupler.runs.coupled import participant_configs
from mpsfem.scene import load_scene
from coupler.wire.errors import PeerLost, RemoteError, ReplyMismatch
from coupler.wire.hub import Hub
from coupler.wire.keys import CurveClient, CurveServer, generate_keypair
from coupler.wire.link import PeerLink

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
FAST = dict(heartbeat_interval=0.1)


class _Boom:
    """Unpickling this runs ``open(marker, "w")``: what a forged state would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _evil(marker) -> bytes:
    return pickle.dumps({"plate": _Boom(marker)}, protocol=5)


def _structure_config():
    return participant_configs(load_scene("dam_break_plate"))[1]


# ------------------------------------------------------------------ 1. no pickle anywhere
def test_state_codec_round_trip_is_exact_and_data_only():
    from structure_fem.newmark import BeamState

    st = {"a": np.arange(6, dtype="<i4").reshape(2, 3), "f": np.float64(0.1), "t": (1, 2.5, "x"),
          "keys": {3: "int key"}, "b": np.array([True, False]), "u": np.uint32(7),
          "s": BeamState(0.5, np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 4)}
    back = loads(dumps(st, (BeamState,)), (BeamState,))
    assert type(back["f"]) is np.float64 and type(back["u"]) is np.uint32 and back["t"] == (1, 2.5, "x")
    assert back["keys"] == {3: "int key"} and np.array_equal(back["a"], st["a"]) and back["a"].dtype == "<i4"
    assert isinstance(back["s"], BeamState) and back["s"].step == 4 and np.array_equal(back["s"].u, np.ones(3))
    with pytest.raises(StateError, match="BeamState.*not one this state may contain"):
        loads(dumps(st, (BeamState,)), ())  # a class the reader did not list
    with pytest.raises(StateError, match="cannot be stored"):
        dumps({"f": open}, ())
    with pytest.raises(StateError, match="dtype"):
        dumps(np.array([object()]), ())
    with pytest.raises(StateError, match="expected a 1-d float64 array"):
        check_like({"u": np.zeros(3)}, {"u": np.zeros((3, 1))})


def test_crafted_pickle_state_is_refused_by_the_adapter(tmp_path):
    """Point 1: import_state of a pickle that would run code is refused, and runs nothing."""
    marker = tmp_path / "pwned"
    a = create("structure", "beam")
    a.initialize(_structure_config())
    with pytest.raises(AdapterError) as ei:
        a.import_state(_evil(marker))
    assert ei.value.code == "bad_state" and "pickle" in str(ei.value)
    assert not marker.exists()
    # the adapter's own export still round-trips (and is not a pickle)
    a.advance(0, 0.0, 0.01, {"loads": {}})
    data = a.export_state()
    assert data[:1] != b"\x80"
    b = create("structure", "beam")
    b.initialize(_structure_config())
    b.import_state(data)
    assert np.array_equal(a.kinematics()["plate"]["x"], b.kinematics()["plate"]["x"])


def test_crafted_pickle_over_the_wire_is_refused_by_the_peer(tmp_path, closing):
    """Point 1: a restore {"state": <pickle>} sent to a peer process's loop is answered with
    error "bad_state" and never executed."""
    from coupler.runtime.peer import serve

    marker = tmp_path / "pwned"
    ep = f"ipc://{tmp_path}/h.ipc"
    h = Hub(ep, ["structure"], peer_timeout=5.0)
    closing(h)
    th = threading.Thread(target=serve, args=(ep, "structure"), kwargs={"timeout": 5.0}, daemon=True)
    th.start()
    h.wait_for_peers(timeout=60)
    h.request("structure", "config", {"config": _structure_config()}, timeout=60)
    with pytest.raises(RemoteError) as ei:
        h.request("structure", "restore", {"tag": "checkpoint", "state": _evil(marker)}, timeout=10)
    assert ei.value.code == "bad_state" and "pickle" in ei.value.reason
    assert not marker.exists()
    h.request("structure", "finalize", {}, timeout=10)
    th.join(timeout=10)


def test_forged_checkpoint_is_refused_with_one_line(tmp_path):
    """Point 1: --restart on a folder whose newest checkpoint is a pickle: exit 2, one line, no code run."""
    marker = tmp_path / "pwned"
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    evil = pickle.dumps({"version": 1, "scene": "", "boom": _Boom(marker)}, protocol=5)
    for suffix in (".pkl", ".ckpt"):  # the old and the new file name
        (out / "checkpoints" / f"window_0000010{suffix}").write_bytes(evil)
    r = subprocess.run(MPSFEM + ["run", "--restart", str(out), "--single-process", "--quiet"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert not marker.exists()
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pickle" in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("tamper", ["unknown_class", "object_array", "not_a_checkpoint"])
def test_tampered_checkpoint_in_the_new_format_is_refused(tmp_path, tamper):
    """Point 1: a msgpack checkpoint that names a class outside the allow-list (e.g. os.system),
    holds an object array, or is some other document: exit 2, one line, nothing imported."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    tree = {"unknown_class": {"__t__": "obj", "class": "posix.system", "attrs": {}},
            "object_array": {"__t__": "nd", "dtype": "|O", "shape": [1], "data": b"\x00" * 8},
            "not_a_checkpoint": {"hello": 1}}[tamper]
    doc = {"format": "mpsfem-state", "version": 1, "data": {"version": 2, "scene": "", "acc": tree}}
    (out / "checkpoints" / "window_0000010.ckpt").write_bytes(msgpack.packb(doc, use_bin_type=True))
    r = subprocess.run(MPSFEM + ["run", "--restart", str(out), "--single-process", "--quiet"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "window_0000010.ckpt" in lines[0], r.stderr
    assert {"unknown_class": "posix.system", "object_array": "dtype",
            "not_a_checkpoint": "not a checkpoint"}[tamper] in lines[0], lines[0]


# ------------------------------------------------------------------ 2. one message cannot stop a run
def _big_hello(n=2_000_000) -> bytes:
    """A hello whose body is one map of n distinct tiny entries (about 10 n bytes), built directly."""
    digits = np.char.zfill(np.arange(n).astype("U7"), 7).astype("S7")
    entries = np.empty((n, 9), "u1")
    entries[:, 0] = 0xA7  # fixstr of 7 bytes
    entries[:, 1:8] = np.frombuffer(digits.tobytes(), "u1").reshape(n, 7)
    entries[:, 8] = 0x00  # the value 0
    head = msgpack.packb({"version": 1, "sender": "fluid", "kind": "hello", "window": 0, "time": 0.0, "seq": 0})
    # the header map has 6 entries; make it 7 with "body": map32 of n entries
    return (b"\x87" + head[1:] + msgpack.packb("body") + b"\xdf" + n.to_bytes(4, "big") + entries.tobytes())


def _live_pair(tmp_path, closing):
    """A hub with both peers introduced, heartbeats every 0.2 s, declared lost after 1.5 s."""
    ep = f"ipc://{tmp_path}/h.ipc"
    h = Hub(ep, ["fluid", "structure"], heartbeat_interval=0.2, peer_timeout=1.5)
    closing(h)
    links = {n: PeerLink(ep, n, heartbeat_interval=0.2, hub_timeout=1.5) for n in ("fluid", "structure")}
    for link in links.values():
        closing(link)
        link.hello(timeout=5)
    h.wait_for_peers(timeout=5)
    return ep, h, links


def test_a_huge_message_from_a_stranger_changes_nothing(tmp_path, closing):
    """Point 2: 2 million map entries (18 MB) from a connection that never said hello, during a
    live exchange: the hub keeps answering (round trips < 1 s), nobody is declared lost."""
    big = _big_hello()  # before the hub starts: numpy's string ops hold the GIL for a while
    ep, h, links = _live_pair(tmp_path, closing)
    stop = threading.Event()

    def echo(link):
        while not stop.is_set():
            try:
                m = link.recv(timeout=0.2)
                link.reply(m, "result", {"x": m.body["x"]})
            except Exception:  # closed at the end of the test
                continue

    threads = [threading.Thread(target=echo, args=(lk,), daemon=True) for lk in links.values()]
    for t in threads:
        t.start()
    ctx = zmq.Context()
    closing(type("C", (), {"close": lambda self: ctx.destroy(linger=0)})())
    s = ctx.socket(zmq.DEALER)
    s.connect(ep)
    worst = 0.0
    t_end = time.monotonic() + 3.0
    w = 0
    s.send(big)
    while time.monotonic() < t_end:
        t0 = time.perf_counter()
        r = h.request("fluid", "advance", {"x": np.full(3, w, float)}, window=w, timeout=10)
        worst = max(worst, time.perf_counter() - t0)
        assert np.array_equal(r.body["x"], np.full(3, w, float))
        w += 1
        time.sleep(0.02)
    stop.set()
    assert h.lost == {} and all(lk.lost is None for lk in links.values())
    assert worst < 1.0, worst
    assert w > 10
    assert s.poll(2000), "the stranger got no answer"
    err = msgpack.unpackb(s.recv(), raw=False)
    assert err["kind"] == "error" and err["body"]["code"] == "too_large"


def _many_maps(seq, nmaps=60, n=60000) -> bytes:
    """A structure result whose body holds nmaps maps of n tiny entries each (within the caps)."""
    return many_maps("structure", "result", seq, nmaps, n)


def test_decoding_a_huge_message_of_a_peer_does_not_stall_heartbeats(tmp_path, closing):
    """Point 2: even an introduced peer's 32 MB message of 3.6 million entries (within the caps)
    is decoded outside the hub's lock and in pieces, so heartbeats to the other peer keep flowing
    while it is decoded: nobody is declared lost (timeout 1.5 s)."""
    ep, h, links = _live_pair(tmp_path, closing)
    s = links["structure"]
    with s._lock:  # send the big message on the structure's own connection, in sequence
        big = _many_maps(s._seq)
        s._sock.send(big)
        s._seq += 1
        s._last_sent = time.monotonic()
    t0 = time.perf_counter()
    msg = h.recv("structure", timeout=60)
    took = time.perf_counter() - t0
    assert msg.kind == "result" and len(msg.body) == 60 and len(msg.body["k0"]) == 60000
    time.sleep(0.5)
    assert h.lost == {} and all(lk.lost is None for lk in links.values()), (took, h.lost)
    print(f"decoded {len(big) / 1e6:.0f} MB in {took:.2f} s")


def test_msgpack_length_caps_refuse_before_decoding():
    """Point 2: even from a registered peer, one map of millions of entries is refused at its header."""
    from coupler.wire.protocol import ProtocolError, decode

    with pytest.raises(ProtocolError, match="max_map_len"):
        decode(_big_hello(200_000))


# ------------------------------------------------------------------ 3. no silent plain-text binds
@pytest.mark.parametrize("host", ["0.0.0.0", "*", "192.0.2.7"])
def test_non_loopback_bind_without_curve_needs_insecure(tmp_path, host):
    r = subprocess.run(MPSFEM + ["coupler", "dam_break_plate", "--bind", f"tcp://{host}:0", "--out",
                                 str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "--bind" in r.stderr and "--insecure" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_insecure_bind_warns_loudly(tmp_path):
    r = subprocess.run(MPSFEM + ["coupler", "dam_break_plate", "--bind", "tcp://0.0.0.0:0", "--insecure", "--out",
                                 str(tmp_path), "--quiet", "--set", "coupling.start_timeout=0.5"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert "WARNING" in r.stderr and "unencrypted" in r.stderr, r.stderr
    assert r.returncode == 1  # it ran, and nobody came: "failed" (peers did not connect), exit 1
    assert "did not connect" in r.stderr.strip().splitlines()[-1]


# ------------------------------------------------------------------ 4. hello hijack
def test_run_token_keeps_a_hijacker_out(tmp_path, closing):
    """Point 4: a local client that says hello as "fluid" first, without the run's token, is
    refused; the real fluid (with the token) gets in."""
    ep = f"ipc://{tmp_path}/h.ipc"
    h = Hub(ep, ["fluid"], peer_timeout=2.0, token="s3cret-token", **FAST)
    closing(h)
    thief = PeerLink(ep, "fluid", hub_timeout=2.0, **FAST)
    closing(thief)
    with pytest.raises(RemoteError) as ei:
        thief.hello({"token": "guess"}, timeout=5)
    assert ei.value.code == "bad_token"
    real = PeerLink(ep, "fluid", hub_timeout=2.0, **FAST)
    closing(real)
    real.hello({"token": "s3cret-token"}, timeout=5)
    assert h.wait_for_peers(timeout=5) == {"fluid": {"pid": os.getpid()}}  # the token is not kept


def test_coupler_takes_the_token_from_the_environment(tmp_path):
    """Point 4: ``mpsfem coupler`` started by ``mpsfem run`` (token in MPSFEM_RUN_TOKEN) refuses a
    peer without the token: the peer says so in one line and exits 2."""
    ep = f"ipc://{tmp_path}/c.ipc"
    env = dict(os.environ, MPSFEM_RUN_TOKEN="abc123")
    coupler = subprocess.Popen(MPSFEM + ["coupler", "dam_break_plate", "--bind", ep, "--out", str(tmp_path / "o"),
                                         "--quiet", "--set", "coupling.start_timeout=20"],
                               stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    noenv = {k: v for k, v in os.environ.items() if k != "MPSFEM_RUN_TOKEN"}
    try:
        r = subprocess.run(MPSFEM + ["structure", "--connect", ep], capture_output=True, text=True,
                           timeout=60, cwd=ROOT, env=noenv)
    finally:
        coupler.kill()
        coupler.communicate()
    assert r.returncode == 2 and "bad_token" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_curve_key_is_bound_to_its_role(tmp_path, closing):
    """Point 4: with CURVE, the fluid's authorised key cannot join as the structure."""
    keys = tmp_path / "keys"
    _, server_sec = generate_keypair(keys, "coupler")
    fluid_pub, fluid_sec = generate_keypair(keys, "fluid")
    struct_pub, struct_sec = generate_keypair(keys, "structure")
    auth = tmp_path / "auth"
    auth.mkdir()
    for p in (fluid_pub, struct_pub):
        (auth / p.name).write_text(p.read_text())
    server = CurveServer.from_files(server_sec, auth)
    h = Hub("tcp://127.0.0.1:*", ["fluid", "structure"], peer_timeout=2.0, curve=server, **FAST)
    closing(h)
    wrong = PeerLink(h.endpoint, "structure", hub_timeout=2.0,
                     curve=CurveClient.from_files(fluid_sec, keys / "coupler.key"), **FAST)
    closing(wrong)
    with pytest.raises(RemoteError) as ei:
        wrong.hello(timeout=5)
    assert ei.value.code == "key_not_for_role"
    ok = PeerLink(h.endpoint, "structure", hub_timeout=2.0,
                  curve=CurveClient.from_files(struct_sec, keys / "coupler.key"), **FAST)
    closing(ok)
    ok.hello(timeout=5)
    assert "structure" in h.connected


# ------------------------------------------------------------------ 5. CURVE misconfigurations
def _keys(tmp_path):
    keys = tmp_path / "keys"
    for n in ("coupler", "fluid", "structure"):
        generate_keypair(keys, n)
    return keys


@pytest.mark.parametrize("case", ["peer_no_server", "peer_no_secret", "peer_public_as_secret",
                                  "coupler_no_authorized", "coupler_missing_folder", "coupler_public_as_secret",
                                  "coupler_empty_folder"])
def test_curve_misconfiguration_is_one_line_naming_the_flag(tmp_path, case):
    keys = _keys(tmp_path)
    (tmp_path / "empty").mkdir()
    peer = MPSFEM + ["structure", "--connect", "tcp://127.0.0.1:9"]
    coupler = MPSFEM + ["coupler", "dam_break_plate", "--bind", "tcp://127.0.0.1:0", "--out", str(tmp_path / "o")]
    cmd, flag = {
        "peer_no_server": (peer + ["--curve-secret", str(keys / "structure.key_secret")], "--curve-server"),
        "peer_no_secret": (peer + ["--curve-server", str(keys / "coupler.key")], "--curve-secret"),
        "peer_public_as_secret": (peer + ["--curve-secret", str(keys / "structure.key"), "--curve-server",
                                          str(keys / "coupler.key")], "--curve-secret"),
        "coupler_no_authorized": (coupler + ["--curve-secret", str(keys / "coupler.key_secret")],
                                  "--curve-authorized"),
        "coupler_missing_folder": (coupler + ["--curve-secret", str(keys / "coupler.key_secret"),
                                              "--curve-authorized", str(tmp_path / "nope")], "--curve-authorized"),
        "coupler_public_as_secret": (coupler + ["--curve-secret", str(keys / "coupler.key"),
                                                "--curve-authorized", str(keys)], "--curve-secret"),
        "coupler_empty_folder": (coupler + ["--curve-secret", str(keys / "coupler.key_secret"),
                                            "--curve-authorized", str(tmp_path / "empty")], "--curve-authorized"),
    }[case]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_refused_peer_is_one_line_exit_2(tmp_path):
    """Point 5: a peer whose key the coupler does not authorise: one line, exit 2."""
    keys = _keys(tmp_path)
    generate_keypair(tmp_path / "other", "structure")
    port = __import__("coupler.runs.coupled", fromlist=["_free_port"])._free_port()
    coupler = subprocess.Popen(MPSFEM + ["coupler", "dam_break_plate", "--bind", f"tcp://127.0.0.1:{port}", "--out",
                                         str(tmp_path / "o"), "--quiet", "--set", "coupling.start_timeout=30",
                                         "--curve-secret", str(keys / "coupler.key_secret"), "--curve-authorized",
                                         str(keys)], stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        r = subprocess.run(MPSFEM + ["structure", "--connect", f"tcp://127.0.0.1:{port}", "--curve-secret",
                                     str(tmp_path / "other" / "structure.key_secret"), "--curve-server",
                                     str(keys / "coupler.key")], capture_output=True, text=True, timeout=60, cwd=ROOT)
    finally:
        coupler.kill()
        coupler.communicate()
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.startswith("mpsfem")]
    assert len(lines) == 1 and "refused" in lines[0] and "--curve-secret" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


# ------------------------------------------------------------------ 8. replies matched to requests
def _remote(tmp_path, closing, answer, **kw):
    """A hub, a RemoteHandle "structure" and a peer thread that answers with ``answer(link, msg)``."""
    from coupler.schemes.handles import RemoteHandle

    ep = f"ipc://{tmp_path}/r.ipc"
    h = Hub(ep, ["structure"], peer_timeout=2.0, **FAST)
    closing(h)
    link = PeerLink(ep, "structure", hub_timeout=2.0, **FAST)
    closing(link)
    link.hello(timeout=5)
    h.wait_for_peers(timeout=5)
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            try:
                m = link.recv(timeout=0.2)
                answer(link, m)
            except Exception:  # closed at the end of the test
                continue

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    closing(type("S", (), {"close": lambda self: stop.set()})())
    return RemoteHandle("structure", h, **kw)


def test_result_sent_twice_is_a_protocol_error(tmp_path, closing):
    """Point 8: a structure that answers window 2 twice would shift every later window by one."""
    def answer(link, m):
        link.reply(m, "result", {"data": {"w": m.window}})
        if m.window == 2:
            link.reply(m, "result", {"data": {"w": m.window}})

    r = _remote(tmp_path, closing, answer)
    for w in range(3):
        assert r.advance(w, 0.01 * w, 0.01, {}) == {"w": w}
    with pytest.raises(ReplyMismatch) as ei:
        r.advance(3, 0.03, 0.01, {})
    assert "window 2" in str(ei.value) and "window 3" in str(ei.value) and "structure" in str(ei.value)


def test_result_of_another_window_is_a_protocol_error(tmp_path, closing):
    """Point 8: a result labelled window 999 is not the answer to window 1."""
    def answer(link, m):
        body = {"data": {}, "ref_seq": m.seq}
        link.send("result", body, window=999 if m.window == 1 else m.window, time=m.time)

    r = _remote(tmp_path, closing, answer)
    r.advance(0, 0.0, 0.01, {})
    with pytest.raises(ReplyMismatch, match="window 999"):
        r.advance(1, 0.01, 0.01, {})


def test_reply_without_ref_seq_is_refused(tmp_path, closing):
    """Point 8: a reply must name its request; an implicit iteration's stale result (same window,
    earlier request) is caught by ref_seq."""
    def answer(link, m):
        link.send("result", {"data": {}, "ref_seq": m.seq - 1}, window=m.window, time=m.time)

    r = _remote(tmp_path, closing, answer)
    with pytest.raises(ReplyMismatch, match="names request seq"):
        r.advance(0, 0.0, 0.01, {})


# ------------------------------------------------------------------ 11. a live but stuck peer
def test_stuck_solver_loop_is_named_after_a_bound_from_measured_steps(tmp_path, closing):
    """Point 11: heartbeats flow (the link's thread lives) but the solver loop hangs in window 4:
    reported by name after factor x the slowest window (here 5 x ~0.05 s, at least 0.5 s)."""
    def answer(link, m):
        if m.window == 4:
            time.sleep(30)  # stuck; the PeerLink thread keeps heartbeating
        time.sleep(0.05)
        link.reply(m, "result", {"data": {}})

    r = _remote(tmp_path, closing, answer, floor=0.5, factor=5.0, first=10.0)
    for w in range(4):
        r.advance(w, 0.01 * w, 0.01, {})
    t0 = time.monotonic()
    with pytest.raises(PeerLost) as ei:
        r.advance(4, 0.04, 0.01, {})
    waited = time.monotonic() - t0
    assert ei.value.name == "structure" and "window 4" in str(ei.value)
    assert 0.4 < waited < 3.0, waited
    assert r.hub.lost == {}  # it was alive all along: only the bound caught it


# ------------------------------------------------------------------ 12. refusal log lines are rate-limited
def test_refused_message_log_is_rate_limited(tmp_path, closing, caplog):
    ep = f"ipc://{tmp_path}/g.ipc"
    h = Hub(ep, ["fluid"], peer_timeout=2.0, **FAST)
    closing(h)
    ctx = zmq.Context()
    closing(type("C", (), {"close": lambda self: ctx.destroy(linger=0)})())
    s = ctx.socket(zmq.DEALER)
    s.connect(ep)
    caplog.set_level(logging.WARNING, logger="coupler.wire")
    for i in range(500):
        s.send(b"\xc1garbage %d" % i)
    got = 0
    deadline = time.monotonic() + 10
    while got < 500 and time.monotonic() < deadline:
        if s.poll(500):
            s.recv()
            got += 1
    assert got == 500  # every message still gets its error reply
    lines = [r for r in caplog.records if "refused message" in r.getMessage()]
    assert 1 <= len(lines) <= 12, len(lines)


# ------------------------------------------------------------------ the fuzz script itself
def test_fuzz_script_bounded_run_finds_no_crash():
    """benchmarks/fuzz_protocol.py with 1000 messages and no fault runs: 0 crashes, hangs, losses."""
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fuzz_protocol.py"), "--messages", "1000",
                        "--seconds", "60", "--no-faults", "--flood", "300", "--json"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    import json

    fz = json.loads(r.stdout)["fuzz"]
    assert fz["messages"] + fz["peer_messages"] == 1000 and fz["checks"] >= 8
    assert fz["crashes"] == fz["hangs"] == fz["lost"] == fz["example_crashes"] == fz["peer_crashes"] == 0
    assert fz["flood_error_replies"] == 300 and fz["flood_log_lines"] <= 12  # answered, but not logged each
