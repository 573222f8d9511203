"""Tests of the transport (coupler/wire/hub.py, link.py, endpoint.py, keys.py) on loopback
(tcp://127.0.0.1 and ipc in a tmp dir).

Timeouts are short (heartbeat 0.1 s, timeout 1 s) except in the SIGKILL
test, which uses the defaults (1 s / 5 s) to check the documented bound.
"""

import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq
import zmq.auth as zmq_auth

from coupler.wire.protocol import Message, ProtocolError, decode, encode
from coupler.wire.errors import HandshakeError, PeerLost, RemoteError, TransportTimeout
from coupler.wire.hub import Hub
from coupler.wire.keys import CurveClient, CurveServer, generate_keypair, load_authorized_keys, load_keypair
from coupler.wire.link import PeerLink

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/wire/ -> the root
FAST = dict(heartbeat_interval=0.1)
PEERS = ("fluid", "structure")


def ipc_endpoint(tmp_path, name="hub"):
    return f"ipc://{tmp_path}/{name}.sock"


def hub(closing, endpoint="tcp://127.0.0.1:*", names=PEERS, **kw):
    h = Hub(endpoint, names, **{**FAST, "peer_timeout": 1.0, **kw})
    closing(h)
    return h


def peer(closing, endpoint, name, **kw):
    p = PeerLink(endpoint, name, **{**FAST, "hub_timeout": 1.0, **kw})
    closing(p)
    return p


def serve(link, n, fn=None):
    """Run a tiny solver loop in a thread: answer n requests."""

    def run():
        for _ in range(n):
            m = link.recv(timeout=5)
            kind = {"advance": "result", "finalize": "bye"}.get(m.kind, m.kind)
            link.reply(m, kind, fn(m) if fn else {"echo": m.body})

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


# ------------------------------------------------------------------ exchange


@pytest.mark.parametrize("transport", ["tcp", "ipc"])
@pytest.mark.parametrize("order", [PEERS, PEERS[::-1]], ids=["fluid-first", "structure-first"])
def test_two_peers_connect_in_either_order(closing, tmp_path, transport, order):
    h = hub(closing, "tcp://127.0.0.1:*" if transport == "tcp" else ipc_endpoint(tmp_path))
    assert h.endpoint.startswith("tcp://127.0.0.1:" if transport == "tcp" else "ipc://")
    links = {}
    for name in order:
        links[name] = peer(closing, h.endpoint, name)
        welcome = links[name].hello(body={"program": name}, timeout=5)
        assert welcome["accepted"] is True and welcome["heartbeat_interval"] == 0.1
    info = h.wait_for_peers(timeout=5)
    assert set(info) == set(PEERS) and info["fluid"]["program"] == "fluid"
    assert h.connected == set(PEERS)

    x = np.linspace(0.0, 1.0, 1001)
    for name, link in links.items():
        serve(link, 2 if name == "fluid" else 1,
              lambda m: {"f": m.body["x"] * 2} if "x" in m.body else {})
    replies = h.request_all("advance", {"fluid": {"x": x}, "structure": {"x": -x}},
                            window=3, time=0.75, timeout=5)
    assert np.array_equal(replies["fluid"].body["f"], 2 * x)
    assert np.array_equal(replies["structure"].body["f"], -2 * x)
    assert all(r.kind == "result" and r.window == 3 and r.time == 0.75 for r in replies.values())
    r = h.request("fluid", "save", {"tag": "w3"}, window=3, timeout=5)
    assert r.kind == "save" and r.sender == "fluid"

    counters = h.take_counters()
    assert counters["fluid"].bytes_sent > x.nbytes and counters["fluid"].bytes_received > x.nbytes
    assert counters["fluid"].messages_received >= 3  # hello, result, save
    assert h.counters().get("fluid") is None or h.counters()["fluid"].bytes_sent < x.nbytes
    assert links["fluid"].counters().bytes_received > x.nbytes


def test_peers_may_connect_before_the_hub_binds(closing, tmp_path):
    ep = ipc_endpoint(tmp_path)
    links = [peer(closing, ep, n) for n in PEERS]
    results = {}

    def say_hello(link):
        results[link.name] = link.hello(timeout=5)

    threads = [threading.Thread(target=say_hello, args=(p,)) for p in links]
    for t in threads:
        t.start()
    time.sleep(0.3)  # peers are already trying
    h = hub(closing, ep)
    h.wait_for_peers(timeout=5)
    for t in threads:
        t.join(5)
    assert set(results) == set(PEERS)


def test_wait_for_peers_times_out_naming_the_missing(closing):
    h = hub(closing)
    peer(closing, h.endpoint, "fluid").hello(timeout=5)
    t0 = time.monotonic()
    with pytest.raises(TransportTimeout) as ei:
        h.wait_for_peers(timeout=0.5)
    assert "structure" in str(ei.value) and "fluid" not in str(ei.value)
    assert 0.4 < time.monotonic() - t0 < 2.0


def test_recv_times_out(closing):
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    t0 = time.monotonic()
    with pytest.raises(TransportTimeout):
        h.recv("fluid", timeout=0.3)  # heartbeats arrive but are not messages
    with pytest.raises(TransportTimeout):
        p.recv(timeout=0.3)
    assert time.monotonic() - t0 < 2.0


def test_remote_error_and_unexpected_reply(closing):
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    t = serve(p, 2, None)
    h.send("fluid", "config", {"dt": 1e-4})
    assert h.recv("fluid", timeout=5).kind == "config"
    with pytest.raises(ProtocolError) as ei:
        h.request("fluid", "advance", {}, timeout=5, expect="result_x")
    assert ei.value.code == "unexpected_kind"
    t.join(5)

    def err_loop():
        m = p.recv(timeout=5)
        p.reply(m, "error", {"code": "diverged", "reason": "pressure solve failed"})

    t = threading.Thread(target=err_loop, daemon=True)
    t.start()
    with pytest.raises(RemoteError) as ei:
        h.request("fluid", "advance", {}, window=4, timeout=5)
    assert ei.value.name == "fluid" and ei.value.code == "diverged"
    assert "pressure solve failed" in str(ei.value)


def test_duplicate_and_unknown_names_are_refused(closing):
    h = hub(closing, names=["fluid"])
    peer(closing, h.endpoint, "fluid").hello(timeout=5)
    with pytest.raises(RemoteError) as ei:
        peer(closing, h.endpoint, "fluid").hello(timeout=5)
    assert ei.value.code == "duplicate_peer"
    with pytest.raises(RemoteError) as ei:
        peer(closing, h.endpoint, "structure").hello(timeout=5)
    assert ei.value.code == "unknown_peer" and "not expected" in ei.value.reason
    assert h.connected == {"fluid"}


# ------------------------------------------------------------------ liveness


PEER_SCRIPT = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {repo!r})
    from coupler.wire.link import PeerLink
    link = PeerLink({endpoint!r}, "fluid")
    link.hello(timeout=20)
    print("ready", flush=True)
    time.sleep(120)
    """
)


def test_killed_peer_is_named_lost_within_the_timeout(closing):
    h = Hub("tcp://127.0.0.1:*", ["fluid"])  # defaults: heartbeat 1 s, timeout 5 s
    closing(h)
    proc = subprocess.Popen(
        [sys.executable, "-c", PEER_SCRIPT.format(repo=REPO, endpoint=h.endpoint)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        h.wait_for_peers(timeout=30)
        assert proc.stdout.readline().strip() == "ready"
        # alive and quiet: heartbeats keep it from being declared lost
        with pytest.raises(TransportTimeout):
            h.recv("fluid", timeout=2.0)
        proc.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        with pytest.raises(PeerLost) as ei:
            h.recv("fluid", timeout=20)
        elapsed = time.monotonic() - t0
    finally:
        proc.kill()
        proc.wait()
    assert ei.value.name == "fluid" and "silent for" in ei.value.reason
    assert elapsed < 8.0, elapsed  # liveness bound (timeout 5 s + 1 heartbeat)
    assert elapsed > 3.0, elapsed  # and not declared lost on the first gap
    assert "fluid" in h.lost and "fluid" not in h.connected
    with pytest.raises(PeerLost):
        h.send("fluid", "advance", {})


def test_peer_detects_lost_hub(closing):
    h = Hub("tcp://127.0.0.1:*", ["fluid"], **FAST, peer_timeout=1.0)
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    h.close()
    t0 = time.monotonic()
    with pytest.raises(PeerLost) as ei:
        p.recv(timeout=5)
    assert ei.value.name == "coupler"
    assert time.monotonic() - t0 < 3.0
    with pytest.raises(PeerLost):
        p.send("result", {})


def test_busy_peer_keeps_heartbeating(closing):
    """A peer whose main thread is busy (not calling the link) is not lost."""
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    with pytest.raises(TransportTimeout):
        h.recv("fluid", timeout=2.0)  # 2 x the timeout, peer main thread idle
    assert h.connected == {"fluid"} and not h.lost
    assert p.lost is None
    p.send("result", {"ok": True})
    assert h.recv("fluid", timeout=5).body == {"ok": True}


def test_bye_stops_liveness_checks(closing):
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    serve(p, 1)
    assert h.request("fluid", "finalize", {}, timeout=5).kind == "bye"
    p.close()
    time.sleep(1.0)
    assert not h.lost


# ------------------------------------------------------------------ bad input


def raw_dealer(closing, endpoint):
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.linger = 0
    s.connect(endpoint)

    class Raw:
        def send(self, *frames):
            s.send_multipart(list(frames))

        def reply(self, timeout=3.0):
            """Next non-heartbeat message, or None on timeout."""
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not s.poll(int(left * 1000)):
                    return None
                m = decode(s.recv())
                if m.kind != "heartbeat":
                    return m

        def close(self):
            ctx.destroy(linger=0)

    r = Raw()
    closing(r)
    return r


def good(kind="hello", sender="fluid", seq=0, **kw):
    return encode(Message(sender, kind, seq=seq, **kw))


def test_garbage_gets_error_replies_and_hub_keeps_serving(closing, caplog):
    h = hub(closing, max_bytes=4096, peer_timeout=5.0)
    raw = raw_dealer(closing, h.endpoint)

    def expect_error(code, fragment, *frames):
        raw.send(*frames)
        m = raw.reply()
        assert m is not None, f"no reply to {frames!r:.60}"
        assert m.kind == "error" and m.sender == "coupler"
        assert m.body["code"] == code, m.body
        assert fragment in m.body["reason"], m.body
        return m

    expect_error("malformed", "not a valid msgpack", b"\xc1 garbage")
    expect_error("malformed", "must be a msgpack map", msgpack.packb([1, 2]))
    expect_error("malformed", "expected 1 frame", b"a", b"b")
    wrong_version = msgpack.packb({"version": 2, "sender": "fluid", "kind": "hello",
                                   "window": 0, "time": 0.0, "seq": 0, "body": {}})
    expect_error("bad_version", "unsupported protocol version 2", wrong_version)
    bad_kind = msgpack.unpackb(good())
    bad_kind["kind"] = "explode"
    expect_error("unknown_kind", "explode", msgpack.packb(bad_kind))
    expect_error("not_introduced", "send hello first", good("result"))
    expect_error("too_large", "limit 4096", good("result", body={"x": b"\0" * 5000}))
    expect_error("unknown_peer", "not expected", good("hello", sender="intruder"))

    # far beyond the limit: libzmq drops the connection, nobody crashes
    raw.send(good("result", body={"x": b"\0" * 20000}))
    assert raw.reply(timeout=0.5) is None

    # introduce the raw socket properly, then break the sequence
    raw2 = raw_dealer(closing, h.endpoint)
    raw2.send(good("hello", seq=0))
    welcome = raw2.reply()
    assert welcome.kind == "hello" and welcome.body["accepted"] is True
    raw2.send(good("result", seq=1))
    raw2.send(good("result", seq=1))  # replay
    m = raw2.reply()
    assert m.kind == "error" and m.body["code"] == "out_of_sequence"
    assert m.body["ref_seq"] == 1 and m.body["ref_kind"] == "result"
    raw2.send(good("result", sender="structure", seq=2))
    assert raw2.reply().body["code"] == "sender_mismatch"
    assert h.recv("fluid", timeout=2).seq == 1  # the first result got through

    # an error message is never answered with an error
    raw2.send(good("error", seq=1, body={"code": "x", "reason": "stale"}))
    assert raw2.reply(timeout=0.4) is None

    # the hub still serves a good peer
    s = peer(closing, h.endpoint, "structure", hub_timeout=5.0)
    s.hello(timeout=5)
    serve(s, 1)
    assert h.request("structure", "advance", {"n": 1}, timeout=5).body == {"echo": {"n": 1}, "ref_seq": 1}
    refusals = [r for r in caplog.records if "refused message" in r.getMessage()]
    assert len(refusals) >= 10
    assert all("\n" not in r.getMessage() for r in refusals)


def test_hub_survives_a_stream_of_mutated_messages(closing):
    """Randomly corrupted messages: each refused one is answered, none hangs the hub."""
    import random

    rng = random.Random(1234)
    h = hub(closing, peer_timeout=5.0)
    raw = raw_dealer(closing, h.endpoint)
    seeds = [good("hello", seq=0), good("result", seq=1, body={"a": np.arange(4.0)}),
             good("advance", sender="structure", seq=5, body={"b": np.zeros((2, 0), bool)})]
    answered = 0
    for i in range(80):
        data = bytearray(rng.choice(seeds))
        for _ in range(rng.randint(1, 3)):
            pos = rng.randrange(len(data))
            if rng.random() < 0.5:
                data[pos] = rng.randrange(256)
            else:
                del data[pos:pos + rng.randint(1, 4)]
        try:
            decode(bytes(data))
            continue  # still valid: not garbage, skip it
        except ProtocolError as e:
            code = e.code
        raw.send(bytes(data))
        m = raw.reply(timeout=3.0)
        assert m is not None, f"no answer to mutation {i}"
        assert m.kind == "error" and m.body["code"] == code
        answered += 1
    assert answered > 50
    s = peer(closing, h.endpoint, "structure", hub_timeout=5.0)
    s.hello(timeout=5)
    serve(s, 1)
    assert h.request("structure", "save", {}, timeout=5).kind == "save"


def test_peer_answers_garbage_from_the_hub_with_an_error(closing, tmp_path):
    ctx = zmq.Context()
    closing(type("C", (), {"close": lambda self: ctx.destroy(linger=0)})())
    router = ctx.socket(zmq.ROUTER)
    router.bind(ipc_endpoint(tmp_path, "fake"))
    p = peer(closing, ipc_endpoint(tmp_path, "fake"), "fluid")
    result = {}
    t = threading.Thread(target=lambda: result.update(w=p.hello(timeout=5)), daemon=True)
    t.start()
    assert router.poll(3000)
    rid, hello = router.recv_multipart()
    assert decode(hello).kind == "hello"
    router.send_multipart([rid, b"\x92\x01"])  # a msgpack list, not a message
    assert router.poll(3000)
    rid2, err = router.recv_multipart()
    err = decode(err)
    assert rid2 == rid and err.kind == "error" and err.body["code"] == "malformed"
    router.send_multipart([rid, encode(Message("coupler", "hello", seq=0,
                                               body={"accepted": True}))])
    t.join(5)
    assert result["w"] == {"accepted": True}


def test_encode_errors_surface_to_the_caller(closing):
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    with pytest.raises(ProtocolError):
        p.send("result", {"x": np.zeros(2, complex)})
    with pytest.raises(ProtocolError):
        h.send("fluid", "nonsense", {})
    p.send("result", {"ok": 1})  # the seq was not consumed by the failures
    assert h.recv("fluid", timeout=5).body == {"ok": 1}


def test_close_is_prompt_with_unsent_messages(closing, tmp_path):
    p = PeerLink(ipc_endpoint(tmp_path, "nobody"), "fluid", **FAST)
    for _ in range(50):
        p.send("result", {"x": np.zeros(1000)})  # queued, no hub there
    t0 = time.monotonic()
    p.close()
    h = Hub("tcp://127.0.0.1:*", ["fluid"])
    h.close()
    assert time.monotonic() - t0 < 2.0


# ------------------------------------------------------------------ CURVE


def test_key_files(tmp_path):
    pub_file, sec_file = generate_keypair(tmp_path, "fluid")
    assert pub_file.name == "fluid.key" and sec_file.name == "fluid.key_secret"
    assert stat.S_IMODE(os.stat(sec_file).st_mode) == 0o600
    public, secret = load_keypair(sec_file)
    assert load_keypair(pub_file) == (public, None)
    assert len(public) == 40 and len(secret) == 40
    assert zmq.curve_public(secret) == public
    assert "secret-key" not in pub_file.read_text()
    # the format is the one zmq.auth reads
    assert zmq_auth.load_certificate(sec_file) == (public, secret)
    assert load_authorized_keys(tmp_path) == {public}
    bad = tmp_path / "bad.key"
    bad.write_text('curve\n    public-key = "short"\n')
    with pytest.raises(ValueError):
        load_keypair(bad)


def test_curve_refuses_unauthorised_key(closing, tmp_path):
    keys = tmp_path / "keys"
    authorised = tmp_path / "authorised"
    _, server_sec = generate_keypair(keys, "coupler")
    good_pub, good_sec = generate_keypair(keys, "fluid")
    _, bad_sec = generate_keypair(keys, "intruder")
    generate_keypair(authorised, "unused")  # a second authorised key
    authorised.joinpath("fluid.key").write_text(good_pub.read_text())
    server = CurveServer.from_files(server_sec, authorised)
    assert len(server.authorized) == 2
    h = hub(closing, names=["fluid"], curve=server, peer_timeout=5.0)
    server_pub = keys / "coupler.key"

    # unauthorised key: the handshake is refused
    intruder = peer(closing, h.endpoint, "fluid",
                    curve=CurveClient.from_files(bad_sec, server_pub))
    t0 = time.monotonic()
    with pytest.raises(HandshakeError) as ei:
        intruder.hello(timeout=5)
    assert "refused" in str(ei.value) and time.monotonic() - t0 < 5
    # no CURVE at all: the handshake fails too
    plain = peer(closing, h.endpoint, "fluid")
    with pytest.raises(HandshakeError) as ei:
        plain.hello(timeout=5)
    assert "protocol error" in str(ei.value)
    assert h.connected == set()

    # the authorised key gets in and talks
    ok = peer(closing, h.endpoint, "fluid", curve=CurveClient.from_files(good_sec, server_pub))
    ok.hello(timeout=5)
    h.wait_for_peers(timeout=5)
    serve(ok, 1)
    assert h.request("fluid", "advance", {"x": np.ones(3)}, timeout=5).kind == "result"


# ------------------------------------------------------------------ the spec's example


def _doc_python_blocks():
    text = open(os.path.join(REPO, "docs", "protocol.md"), encoding="utf-8").read()
    section = text[text.index("## 11."):]
    blocks = section.split("```python\n")[1:]
    return [b[: b.index("```")] for b in blocks]


def test_example_peer_in_the_spec_talks_to_the_hub(closing, tmp_path, capsys):
    """The stand-alone example of docs/protocol.md (pyzmq + msgpack + numpy
    only) runs against the reference hub, driven by the doc's coupler snippet."""
    peer_code, coupler_code = _doc_python_blocks()
    assert "coupler" not in peer_code.replace('"coupler lost"', "")  # no package import
    script = tmp_path / "example_peer.py"
    script.write_text(peer_code)
    ep = ipc_endpoint(tmp_path, "example")
    proc = subprocess.Popen([sys.executable, str(script), ep], stderr=subprocess.PIPE, text=True)
    try:
        exec(coupler_code.replace("tcp://127.0.0.1:5555", ep), {})
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("0 [0.5 0.5 0.5 0.5]") and len(out) == 3


def test_a_send_interrupted_after_its_frames_left_does_not_reuse_its_seq(closing, monkeypatch):
    """Ctrl-C can land between the frames leaving and the seq counter moving on; the next
    message must not carry the same seq (the peer refused the coupler's finalize as out of
    sequence and the three-process stop waited for the heartbeat timeout)."""
    h = hub(closing, names=["fluid"])
    p = peer(closing, h.endpoint, "fluid")
    p.hello(timeout=5)
    real = h._send_frames

    def sent_then_interrupted(frames, deadline):
        real(frames, deadline)
        raise KeyboardInterrupt

    monkeypatch.setattr(h, "_send_frames", sent_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        h.send("fluid", "advance", {"n": 1}, window=1)
    monkeypatch.setattr(h, "_send_frames", real)
    h.send("fluid", "finalize", {})
    first, second = p.recv(timeout=5), p.recv(timeout=5)  # the second is refused if it reuses the seq
    assert (first.kind, second.kind) == ("advance", "finalize") and second.seq == first.seq + 1


def test_finalize_skips_the_answer_of_a_request_still_in_flight(closing):
    """A run interrupted while a window's request is out: the peer's result comes before its bye,
    and finalize takes the bye (it raised ReplyMismatch on the result)."""
    from coupler.schemes.handles import RemoteHandle

    h = hub(closing, names=["structure"])
    p = peer(closing, h.endpoint, "structure")
    p.hello(timeout=5)
    h.send("structure", "advance", {"dt": 0.01}, window=7)
    adv = p.recv(timeout=5)
    fin_seen = threading.Event()

    def late_solver():
        fin = p.recv(timeout=5)
        fin_seen.set()
        p.reply(adv, "result", {"data": {}})  # the window finishes after the stop was asked
        p.reply(fin, "bye", {"stats": {"steps": 7}})

    t = threading.Thread(target=late_solver, daemon=True)
    t.start()
    assert RemoteHandle("structure", h).finalize() == {"steps": 7}
    t.join(5)
    assert fin_seen.is_set()
