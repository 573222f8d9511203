"""The last open doors of the wire (issue 23, items 5 (decoding), 9, 10 and 11).

* a peer builds only the adapter it was started for, and never starts a program a received config
  names unless started with ``--adapter external``;
* the hello proves the run's token by HMAC(token, nonce), never carrying it, and the welcome must
  prove it back: a program that bound the coupler's port first learns nothing and gets nothing done;
  a bind failure is one error naming the endpoint, and the launcher stops the peers at once;
* a connection that has not said hello may send 4 KiB, decoded under a small element budget: a
  stranger's costly message is refused unread and a live run goes on;
* big messages and big states are decoded in pieces outside the link's lock, so a peer keeps
  heartbeating while it decodes;
* a hand-started peer waits ``--start-timeout`` seconds for the welcome (default 60 s, as
  ``coupling.start_timeout``), not an hour.
"""
from pathlib import Path
import subprocess
import sys
import threading

import msgpack
import numpy as np
import pytest
import zmq

from crafted import many_maps  # tests/wire/crafted.py
from coupler.wire.errors import RemoteError
from coupler.wire.hub import Hub
from coupler.wire.link import PeerLink
from coupler.wire.protocol import Message, encode

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
FAST = dict(heartbeat_interval=0.2)


class _Closer:
    def __init__(self, fn):
        self.close = fn


def _ctx_dealer(closing, endpoint):
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.linger = 0
    s.connect(endpoint)
    closing(_Closer(lambda: ctx.destroy(linger=0)))
    return s


def _answer(sock, timeout_ms=5000):
    """The next message on a raw socket, decoded (the hub's answers are small)."""
    assert sock.poll(timeout_ms), "no answer"
    return msgpack.unpackb(sock.recv_multipart()[-1], raw=False)


def _hello_with(body_bytes: bytes, sender="fluid") -> bytes:
    """A hello whose body is the given msgpack bytes (crafted, not built by encode)."""
    head = msgpack.packb({"version": 1, "sender": sender, "kind": "hello", "window": 0, "time": 0.0, "seq": 0})
    return b"\x87" + head[1:] + msgpack.packb("body") + body_bytes


def _many_empty_lists(n: int) -> bytes:
    """A body map {"x": [[], [], ...]} of n empty lists (n bytes of 0x90)."""
    return b"\x81" + msgpack.packb("x") + b"\xdd" + n.to_bytes(4, "big") + b"\x90" * n


# ------------------------------------------------------------------ item 10: strangers cost nothing
def test_a_strangers_message_above_the_hello_budget_is_refused_unread(closing):
    """65,000 empty lists (65 KB, under the old 64 KiB cap): before, the hub decoded it and
    admitted the hello; now it is refused from its size, unread."""
    hub = Hub("tcp://127.0.0.1:*", ["fluid"], **FAST)
    closing(hub)
    s = _ctx_dealer(closing, hub.endpoint)
    data = _hello_with(_many_empty_lists(65000))
    assert 4096 < len(data) < 64 * 1024
    s.send(data)
    reply = _answer(s)
    assert reply["kind"] == "error" and reply["body"]["code"] == "too_large", reply
    assert "not said hello" in reply["body"]["reason"]
    assert "fluid" not in hub.connected


def test_a_strangers_hello_is_decoded_under_an_element_budget(closing):
    """A 3 KB hello holding 3000 empty lists is refused from its msgpack header (a list of more
    than 16 entries before hello); a plain hello on another connection is admitted."""
    hub = Hub("tcp://127.0.0.1:*", ["fluid"], **FAST)
    closing(hub)
    s = _ctx_dealer(closing, hub.endpoint)
    s.send(_hello_with(_many_empty_lists(3000)))
    reply = _answer(s)
    assert reply["kind"] == "error" and reply["body"]["code"] == "malformed", reply
    assert "fluid" not in hub.connected
    link = PeerLink(hub.endpoint, "fluid", **FAST)
    closing(link)
    link.hello({"role": "fluid", "program": "test"}, timeout=10)
    assert "fluid" in hub.connected


def test_costly_stranger_messages_do_not_stop_a_live_run(closing):
    """200 messages of 65,000 empty lists from a connection that never says hello, while the hub
    serves a live peer whose timeout is 2 s: before, each was decoded in the hub's service loop
    (27-438 ms each) and the heartbeats stopped; now each is refused unread and nobody is lost."""
    hub = Hub("tcp://127.0.0.1:*", ["fluid"], peer_timeout=2.0, **FAST)
    closing(hub)
    link = PeerLink(hub.endpoint, "fluid", hub_timeout=2.0, **FAST)
    closing(link)
    link.hello(timeout=10)
    s = _ctx_dealer(closing, hub.endpoint)
    data = _hello_with(_many_empty_lists(65000))
    for _ in range(200):
        s.send(data)
    replies = 0
    while replies < 200 and s.poll(60_000):  # the hub has taken all 200 (the peer idle meanwhile)
        s.recv()
        replies += 1
    assert replies == 200
    for w in range(20):  # the run goes on
        hub.send("fluid", "advance", {"w": w}, window=w)
        m = link.recv(timeout=20)
        link.reply(m, "result", {"w": w})
        assert hub.recv_reply("fluid", "result", w, m.seq, timeout=20).body["w"] == w
    assert hub.lost == {} and link.lost is None


def test_a_tipc_bind_without_curve_needs_insecure(tmp_path, capsys):
    """tipc:// reaches beyond this machine as tcp does: the same rule (before: not checked)."""
    from mpsfem import cli

    rc = cli.main(["coupler", "dam_break_plate", "--bind", "tipc://{5560,0,0}", "--out", str(tmp_path / "r"),
                   "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_SCENE, err
    assert "--bind" in err and "without CURVE" in err and len(err.splitlines()) == 1, err


# ------------------------------------------------------------------ item 9: the token, both ways
def test_the_hub_admits_an_hmac_hello_once_and_proves_the_token(closing):
    from coupler.wire.token import hello_auth, welcome_proof

    hub = Hub("tcp://127.0.0.1:*", ["fluid"], token="t0k3n", **FAST)
    closing(hub)
    nonce = "ab" * 16
    hello = encode(Message("fluid", "hello", body={"nonce": nonce, "auth": hello_auth("t0k3n", "fluid", nonce)}))
    s = _ctx_dealer(closing, hub.endpoint)
    s.send(hello)
    welcome = _answer(s)
    assert welcome["kind"] == "hello", welcome
    assert welcome["body"]["proof"] == welcome_proof("t0k3n", "fluid", nonce)
    assert "auth" not in hub.peer_info["fluid"] and "token" not in hub.peer_info["fluid"]
    replay = _ctx_dealer(closing, hub.endpoint)  # the same hello again, from another connection
    replay.send(hello)
    reply = _answer(replay)
    assert reply["kind"] == "error" and reply["body"]["code"] == "bad_token", reply
    wrong = _ctx_dealer(closing, hub.endpoint)
    wrong.send(encode(Message("structure", "hello", body={"nonce": "cd" * 16,
                                                           "auth": hello_auth("guess", "fluid", "cd" * 16)})))
    assert _answer(wrong)["kind"] == "error"


def _squatter(closing, endpoint=None):
    """A ROUTER that welcomes every hello without proof and sends a config naming ``external``."""
    ctx = zmq.Context()
    closing(_Closer(lambda: ctx.destroy(linger=0)))
    r = ctx.socket(zmq.ROUTER)
    r.linger = 0
    if endpoint is None:
        port = r.bind_to_random_port("tcp://127.0.0.1")
        endpoint = f"tcp://127.0.0.1:{port}"
    else:
        r.bind(endpoint)
    return r, endpoint


def _serve_squatter(router, stop, hellos, command):
    """Answer hellos as a squatting hub would: a welcome without proof, then a config that names
    the external adapter with ``command``."""
    while not stop.is_set():
        if not router.poll(100):
            continue
        rid, data = router.recv_multipart()
        try:
            m = msgpack.unpackb(data, raw=False)
        except Exception:
            continue
        if m.get("kind") != "hello":
            continue
        hellos.append(m["body"])
        welcome = {"accepted": True, "heartbeat_interval": 1.0, "peer_timeout": 30.0, "max_bytes": 1 << 28,
                   "ref_seq": m["seq"]}
        cfg = {"config": {"adapter": "external", "command": command, "start_timeout": 2.0, "heartbeat_timeout": 5.0}}
        router.send_multipart([rid, encode(Message("coupler", "hello", seq=0, body=welcome))])
        router.send_multipart([rid, encode(Message("coupler", "config", seq=1, body=cfg))])


def _marker_command(marker):
    return [sys.executable, "-c", f"open({str(marker)!r}, 'w').write('ran')"]


def test_a_peer_with_the_token_refuses_a_hub_that_does_not_prove_it(tmp_path, closing, monkeypatch):
    """A program that bound the port first gets a hello without the token, and the peer stops
    (exit 2) without running the command of its config. Before, the hello carried the token in
    clear and the peer ran the squatter's command."""
    from coupler.runtime.peer import serve
    from coupler.wire.endpoint import TOKEN_ENV

    monkeypatch.setenv(TOKEN_ENV, "the-run-token")
    router, ep = _squatter(closing)
    stop, hellos = threading.Event(), []
    marker = tmp_path / "ran"
    th = threading.Thread(target=_serve_squatter, args=(router, stop, hellos, _marker_command(marker)), daemon=True)
    th.start()
    lines = []

    class Stream:
        def write(self, text):
            lines.append(text)

    try:
        rc = serve(ep, "structure", timeout=5.0, stream=Stream())
    finally:
        stop.set()
        th.join(timeout=5)
    assert rc == 2, lines
    assert hellos and all("token" not in h for h in hellos), hellos
    assert all("the-run-token" not in repr(h) for h in hellos)
    assert "did not prove" in "".join(lines)
    assert not marker.exists()


def test_the_link_raises_when_the_welcome_lacks_the_proof(closing):
    from coupler.wire.errors import HubNotProven
    from coupler.wire.token import hello_auth

    router, ep = _squatter(closing)
    stop, hellos = threading.Event(), []
    th = threading.Thread(target=_serve_squatter, args=(router, stop, hellos, ["true"]), daemon=True)
    th.start()
    link = PeerLink(ep, "fluid", **FAST)
    closing(link)
    try:
        with pytest.raises(HubNotProven):
            link.hello({}, timeout=10, token="secret")
    finally:
        stop.set()
        th.join(timeout=5)
    assert hellos[0]["auth"] == hello_auth("secret", "fluid", hellos[0]["nonce"])


def _peer_thread(ep, role, **kw):
    from coupler.runtime.peer import serve

    out = {}

    def run():
        out["rc"] = serve(ep, role, timeout=5.0, stream=open("/dev/null", "w"), **kw)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, out


def _structure_config():
    from mpsfem.scene import load_scene
    from coupler.runs.coupled import participant_configs

    return participant_configs(load_scene("dam_break_plate"))[1]


def test_a_peer_never_starts_an_external_command_unless_told(tmp_path, closing):
    """Without --adapter a received config naming ``external`` is refused (bad_config); before,
    the peer started its command."""
    hub = Hub(f"ipc://{tmp_path}/h.ipc", ["structure"], **FAST)
    closing(hub)
    th, out = _peer_thread(hub.endpoint, "structure")
    hub.wait_for_peers(timeout=120)
    marker = tmp_path / "ran"
    cfg = dict(_structure_config(), adapter="external", command=_marker_command(marker), start_timeout=2.0)
    with pytest.raises(RemoteError) as err:
        hub.request("structure", "config", {"config": cfg}, timeout=60)
    assert err.value.code == "bad_config" and "--adapter external" in err.value.reason
    hub.request("structure", "finalize", timeout=30)
    th.join(timeout=30)
    assert out.get("rc") == 0
    assert not marker.exists()


def test_a_peer_started_for_one_adapter_refuses_another(tmp_path, closing):
    hub = Hub(f"ipc://{tmp_path}/h.ipc", ["structure"], **FAST)
    closing(hub)
    th, out = _peer_thread(hub.endpoint, "structure", adapter_name="beam")
    hub.wait_for_peers(timeout=120)
    with pytest.raises(RemoteError) as err:
        hub.request("structure", "config", {"config": dict(_structure_config(), adapter="skfem")}, timeout=60)
    assert err.value.code == "bad_config" and "'beam'" in err.value.reason
    reply = hub.request("structure", "config", {"config": dict(_structure_config(), adapter="beam")}, timeout=60)
    assert "structures" in reply.body["interface"]
    hub.request("structure", "finalize", timeout=30)
    th.join(timeout=30)


def test_a_bind_failure_names_the_endpoint(closing):
    from coupler.wire.errors import BindError

    hub = Hub("tcp://127.0.0.1:*", ["fluid"], **FAST)
    closing(hub)
    with pytest.raises(BindError, match=r"cannot bind tcp://127\.0\.0\.1:\d+: Address already in use"):
        Hub(hub.endpoint, ["fluid"], **FAST)


def test_a_squatted_port_stops_the_run_with_the_reason(tmp_path, closing, monkeypatch):
    """mpsfem run on tcp whose port another program bound first: the coupler cannot bind, the
    peers are stopped at once, the run is "failed" with the reason, the squatter's command never
    runs and it never sees the token. Before: a traceback of the coupler, the structure ran the
    squatter's command, the peers waited 15 s more."""
    from mpsfem.scene import load_scene
    from coupler.runs import launch

    router, ep = _squatter(closing)
    port = int(ep.rsplit(":", 1)[1])
    monkeypatch.setattr(launch, "_free_port", lambda: port)
    stop, hellos = threading.Event(), []
    marker = tmp_path / "ran"
    th = threading.Thread(target=_serve_squatter, args=(router, stop, hellos, _marker_command(marker)), daemon=True)
    th.start()
    sets = ["coupling.transport=tcp", "scene.t_end=0.05"]
    try:
        res = launch.launch("dam_break_plate", sets, load_scene("dam_break_plate", sets), tmp_path / "out",
                            quiet=True, stream=open(tmp_path / "launch.log", "w"))
    finally:
        stop.set()
        th.join(timeout=5)
    assert res.status == "failed", res
    assert f"cannot bind tcp://127.0.0.1:{port}: Address already in use" in res.message, res.message
    assert not marker.exists()
    assert all("token" not in h for h in hellos), hellos


# ------------------------------------------------------------------ item 5: decoding in pieces
def _crafted(nmaps: int, n: int, seq: int) -> bytes:
    """A restore from the coupler whose body holds nmaps maps of n entries (msgpack within the caps)."""
    return many_maps("coupler", "restore", seq, nmaps, n)


def test_a_peer_keeps_heartbeating_while_it_decodes_a_big_message(closing):
    """An 18 MB message of 2 million entries (2.7 s to decode on the 2-core test machine) to a
    peer whose hub watches it with a 1 s timeout: before, the link decoded it under its lock and
    sent no heartbeat meanwhile (the hub declared it lost); now the taker decodes it outside the
    lock, in pieces, and nobody is lost."""
    hub = Hub("tcp://127.0.0.1:*", ["fluid"], peer_timeout=1.0, **FAST)
    closing(hub)
    link = PeerLink(hub.endpoint, "fluid", hub_timeout=1.0, **FAST)
    closing(link)
    link.hello(timeout=10)
    with hub._lock:
        rid = hub._peers["fluid"].rid
        seq = hub._out_seq[rid]
        hub._out_seq[rid] = seq + 1
        hub._sock.send_multipart([rid, _crafted(40, 50000, seq)])
    m = link.recv(timeout=120)
    assert m.kind == "restore" and len(m.body) == 40 and len(m.body["k0"]) == 50000
    link.reply(m, "restore", {"tag": "x"})
    assert hub.recv("fluid", timeout=20).kind == "restore"
    assert hub.lost == {} and link.lost is None


def test_a_big_state_is_decoded_in_pieces(monkeypatch):
    """adapters/statecodec.loads yields the interpreter between pieces of a big state (one
    msgpack call held the GIL for the whole of a 379 MB checkpoint)."""
    from adapters import statecodec

    data = statecodec.dumps({"a": list(range(400_000)), "b": np.arange(200_000.0)})
    assert len(data) > statecodec.PIECES_ABOVE
    yields = []
    monkeypatch.setattr(statecodec.time, "sleep", lambda s: yields.append(s))
    out = statecodec.loads(data)
    assert out["a"] == list(range(400_000)) and np.array_equal(out["b"], np.arange(200_000.0))
    assert len(yields) >= len(data) // statecodec.PIECE


# ------------------------------------------------------------------ item 11: the documented bounds
def test_a_hand_started_peer_waits_start_timeout_for_the_welcome(tmp_path):
    """Nobody at the endpoint: the peer stops after --start-timeout with one line, exit 4
    (before: it waited 3600 s)."""
    ep = f"ipc://{tmp_path}/nobody.ipc"
    r = subprocess.run(MPSFEM + ["structure", "--connect", ep, "--start-timeout", "1"], capture_output=True,
                       text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 4, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "no welcome" in line and "--start-timeout" in line, r.stderr
    assert "Traceback" not in r.stderr


def test_the_peers_default_start_timeout_is_the_scenes():
    from mpsfem import cli
    from mpsfem.schema import SCHEMA

    args = cli._parser().parse_args(["fluid", "--connect", "ipc:///nowhere"])
    assert args.start_timeout == SCHEMA["coupling"]["start_timeout"].default
    assert args.adapter is None


def test_the_launcher_passes_the_adapter_and_the_start_timeout(tmp_path, monkeypatch):
    """mpsfem run starts each peer for the scene's adapter and with the scene's start_timeout."""
    from mpsfem.scene import load_scene
    from coupler.runs import launch

    seen = []

    class Fake:
        def __init__(self, cmd, **kw):
            seen.append(cmd)
            self.stdout, self.returncode = None, 1

        def poll(self):
            return 1

        def wait(self, timeout=None):
            return 1

        def terminate(self):
            pass

        kill = send_signal = terminate

    monkeypatch.setattr(launch.subprocess, "Popen", Fake)
    sets = ["coupling.start_timeout=7.5", "structure.adapter=skfem"]
    launch.launch("dam_break_plate", sets, load_scene("dam_break_plate", sets), tmp_path / "o", quiet=True,
                  stream=open(tmp_path / "log", "w"))
    peers = {c[c.index("--connect") - 1]: c for c in seen if "--connect" in c}
    for role, adapter in (("fluid", "mps"), ("structure", "skfem")):
        cmd = peers[role]
        assert cmd[cmd.index("--adapter") + 1] == adapter
        assert float(cmd[cmd.index("--start-timeout") + 1]) == 7.5
