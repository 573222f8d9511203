"""Bounded fuzzing and fault injection of the wire protocol, on loopback only.

    python benchmarks/fuzz_protocol.py [--messages 5000] [--seconds 120] [--seed 1] [--json]

Part 1 (fuzz): a Hub (coupler/wire/hub.py) serves two live peers ("fluid", "structure", each a
PeerLink answering requests in a thread) on ipc in a temporary folder, while malformed messages
are sent (a) by a stranger that never says hello, (b) on the registered connection of a third
peer, and (c) by a raw ROUTER to a PeerLink and to examples/external_beam.py. Mutations: random
bytes, truncations, bit flips and byte insertions of valid messages, header fields of the wrong
type or range, unknown kinds and versions, replays and seq jumps, bad arrays (dtype, shape,
length), deep nesting, extension types, huge declared lengths. After every 100 messages the live
peers must still answer a request within 2 s and nobody may be declared lost. A "crash" is an
exception escaping the transport (its background thread's error log included), a hang (a
request not answered in time), a peer declared lost, or a dead example process.

Part 2 (faults): each injected fault must end as documented (named, refused, or unchanged run):
a peer killed (SIGKILL), a peer stopped (SIGSTOP), a result sent twice, a result of another
window, a reply without ref_seq, a pickle state in restore, an 18 MB stranger message, a hello
hijack without the run token, a stuck solver loop with live heartbeats, a 32 MB message of 3.6
million entries from an introduced peer (heartbeats must go on while it is decoded), and (issue 23)
the costly-decode attack (200 stranger messages of 65,000 empty lists while a peer with a 2 s
timeout idles), the port squat (another program binds the coupler's tcp port first and answers
hellos with a config naming "external": the coupler's bind must fail in one line, the peer must
refuse the unproven welcome, never run the command and never send the token), an 18 MB message of
2 million entries to a peer (its heartbeats must go on while it decodes), and a 300 MB message
from a stranger (the hub process's peak memory is measured: ZMQ_MAXMSGSIZE cannot be smaller
before hello, docs/protocol.md section 8).

Part 3 (log volume): --flood refused messages from one stranger; the log lines they cost.

Prints a tally (and JSON with --json). Counts and time are bounded by the arguments.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path
import pickle
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time

import msgpack
import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupler.wire.protocol import Message, encode  # noqa: E402
from coupler.wire.errors import PeerLost, RemoteError, ReplyMismatch  # noqa: E402
from coupler.wire.hub import Hub  # noqa: E402
from coupler.wire.link import PeerLink  # noqa: E402

FAST = dict(heartbeat_interval=0.2)


class _Errors(logging.Handler):
    def __init__(self):
        super().__init__(logging.ERROR)
        self.records = []

    def emit(self, record):
        self.records.append(record.getMessage())


def _valid(rng, sender="fuzz", seq=0):
    kind = rng.choice(["hello", "config", "advance", "result", "save", "restore", "heartbeat", "error", "bye"])
    body = {"a": np.arange(rng.randint(0, 6), dtype="<f8"), "tag": "w", "n": rng.randint(-5, 5)}
    return encode(Message(sender, kind, rng.randint(0, 9), float(rng.random()), seq, body))


def _header(**over):
    m = {"version": 1, "sender": "fuzz", "kind": "heartbeat", "window": 0, "time": 0.0, "seq": 0, "body": {}}
    m.update(over)
    return msgpack.packb(m, use_bin_type=True)


def _m_random(rng, base, seq):
    return os.urandom(rng.randint(0, 300))


def _m_truncated(rng, base, seq):
    return base[:rng.randint(0, len(base) - 1)]


def _m_flipped(rng, base, seq):
    b = bytearray(base)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def _m_inserted(rng, base, seq):
    i = rng.randrange(len(base))
    return base[:i] + os.urandom(rng.randint(1, 6)) + base[i:]


def _m_bad_field(rng, base, seq):
    field = rng.choice(["version", "sender", "kind", "window", "time", "seq", "body"])
    value = rng.choice([None, True, -1, 2**64 - 1, -(2**63), "x" * 70, 1.5, float("nan"), [], {}, b"\x00", 7])
    return _header(**{field: value})


def _m_bad_kind(rng, base, seq):
    return _header(kind=rng.choice(["explode", "", "HELLO", "advance\x00"]), version=rng.choice([1, 2, 0]))


def _m_bad_array(rng, base, seq):
    arr = {"__nd__": rng.choice([True, False, 1]), "dtype": rng.choice(["<f8", ">f8", "<c16", "O", "|b1"]),
           "shape": rng.choice([[2], [-1], [2**40, 2**40], ["2"], [3, 3]]), "data": os.urandom(rng.randint(0, 40))}
    return _header(kind="result", body={"x": arr})


def _m_deep(rng, base, seq):
    body = cur = {}
    for _ in range(rng.randint(30, 200)):
        cur["n"] = {}
        cur = cur["n"]
    try:
        return _header(kind="result", body=body)
    except Exception:
        return b"\x81\xa1n" * 300


def _m_ext(rng, base, seq):  # extension type, timestamp
    ext = msgpack.ExtType(rng.randint(0, 10), b"xx") if rng.random() < 0.8 else msgpack.Timestamp(1, 2)
    return _header(kind="result", body={"t": ext})


def _m_huge_length(rng, base, seq):  # map32 / array32 / bin32 / str32 headers with no data
    return rng.choice([b"\xdf\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff",
                       b"\xdb\x7f\xff\xff\xff"]) + os.urandom(rng.randint(0, 20))


def _m_bad_seq(rng, base, seq):
    return _header(seq=rng.choice([0, 10**6]), kind="heartbeat")


def _m_int_keys(rng, base, seq):
    return msgpack.packb({1: 2, "version": 1}, use_bin_type=True)


def _m_trailing(rng, base, seq):
    return msgpack.packb([1, 2, 3]) + b"trailing"


def _m_valid_result(rng, base, seq):
    return _header(kind="result", body={"data": {"x": list(range(rng.randint(0, 50)))}}, seq=seq)


#: the payload makers of :func:`mutate`, drawn with equal chance (the last one is a valid result)
MUTATIONS = [_m_random, _m_truncated, _m_flipped, _m_inserted, _m_bad_field, _m_bad_kind, _m_bad_array, _m_deep,
             _m_ext, _m_huge_length, _m_bad_seq, _m_int_keys, _m_trailing, _m_valid_result]


def mutate(rng, seq):
    """One malformed (or borderline) payload."""
    r = rng.randrange(len(MUTATIONS))
    base = _valid(rng, seq=seq)
    return MUTATIONS[r](rng, base, seq)


def _echo(link, stop):
    """A peer that answers every request with its own "x" until ``stop`` is set."""
    while not stop.is_set():
        try:
            m = link.recv(timeout=0.2)
        except Exception:
            continue
        try:
            link.reply(m, "result", {"x": m.body.get("x")})
        except Exception:
            pass


def _check_round(hub, w, tally):
    """Both echo peers still answer window ``w`` with its data (a crash, a loss or a hang counted in
    ``tally`` otherwise); the next window."""
    tally["checks"] += 1
    try:
        for name in ("fluid", "structure"):
            r = hub.request(name, "advance", {"x": np.full(2, float(w))}, window=w, timeout=2.0)
            if not np.array_equal(r.body["x"], np.full(2, float(w))):
                tally["crashes"] += 1
        w += 1
    except PeerLost:
        tally["lost"] += 1
    except Exception:
        tally["hangs"] += 1
    return w


def fuzz(n_messages, seconds, seed, tmp):
    rng = random.Random(seed)
    errors = _Errors()
    logging.getLogger("coupler.wire").addHandler(errors)
    logging.getLogger("coupler.wire").setLevel(logging.CRITICAL)  # refusals are expected
    ep = f"ipc://{tmp}/fuzz.ipc"
    tally = {"messages": 0, "crashes": 0, "hangs": 0, "lost": 0, "checks": 0, "example_messages": 0,
             "example_crashes": 0, "peer_messages": 0, "peer_crashes": 0}
    t_end = time.monotonic() + seconds
    with Hub(ep, ["fluid", "structure", "fuzz"], peer_timeout=2.0, **FAST) as hub:
        links = [PeerLink(ep, n, hub_timeout=2.0, **FAST) for n in ("fluid", "structure")]
        stop = threading.Event()
        for lk in links:
            lk.hello(timeout=5)
        ths = [threading.Thread(target=_echo, args=(lk, stop), daemon=True) for lk in links]
        for t in ths:
            t.start()
        ctx = zmq.Context()
        stranger = ctx.socket(zmq.DEALER)
        stranger.linger = 0
        stranger.connect(ep)
        member = ctx.socket(zmq.DEALER)
        member.linger = 0
        member.connect(ep)
        member.send(encode(Message("fuzz", "hello", seq=0)))
        seq = 1
        w = 0
        n_main = int(n_messages * 0.8)
        while tally["messages"] < n_main and time.monotonic() < t_end:
            sock = stranger if rng.random() < 0.5 else member
            payload = mutate(rng, seq)
            seq += 1
            frames = [payload] if rng.random() < 0.95 else [payload, payload]
            try:
                sock.send_multipart(frames, zmq.NOBLOCK)
            except zmq.Again:
                time.sleep(0.01)
            tally["messages"] += 1
            if tally["messages"] % 100 == 0:
                w = _check_round(hub, w, tally)
                for s in (stranger, member):  # drain the error replies
                    while s.poll(0):
                        s.recv_multipart()
        tally["crashes"] += len(errors.records)
        # the peer side: a raw ROUTER sends garbage to a PeerLink and to the example program
        tally.update(fuzz_peers(rng, n_messages - tally["messages"], tmp, t_end))
        stop.set()
        for lk in links:
            tally["lost"] += lk.lost is not None
            lk.close()
        ctx.destroy(linger=0)
    return tally


def fuzz_peers(rng, n, tmp, t_end):
    out = {"peer_messages": 0, "peer_crashes": 0, "example_messages": 0, "example_crashes": 0}
    ctx = zmq.Context()
    router = ctx.socket(zmq.ROUTER)
    router.linger = 0
    ep = f"ipc://{tmp}/router.ipc"
    router.bind(ep)
    link = PeerLink(ep, "structure", hub_timeout=30.0, **FAST)
    proc = subprocess.Popen([sys.executable, str(ROOT / "examples" / "external_beam.py"), ep],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with link._lock:  # a hello without waiting for the welcome: this ROUTER is not a hub
        link._send("hello", {}, 0, 0.0)
    rids = {}
    end = time.monotonic() + 30
    while len(rids) < 2 and time.monotonic() < end:
        if router.poll(200):
            rid, data = router.recv_multipart()
            rids[rid] = True
    seq = {r: 0 for r in rids}
    for r in rids:  # welcome both (the example then watches the coupler's liveness)
        router.send_multipart([r, encode(Message("coupler", "hello", seq=0, body={
            "accepted": True, "heartbeat_interval": 1.0, "peer_timeout": 30.0, "max_bytes": 1 << 28, "ref_seq": 0}))])
        seq[r] = 1
    k = 0
    while k < n and time.monotonic() < t_end:
        r = rng.choice(list(rids))
        router.send_multipart([r, mutate(rng, seq[r])])
        k += 1
        if k % 50 == 0:  # keep the example's view of the coupler alive with a valid heartbeat
            for rr in rids:
                router.send_multipart([rr, encode(Message("coupler", "heartbeat", seq=seq[rr] + 1000 * k))])
        while router.poll(0):
            router.recv_multipart()
    out["peer_messages"] = out["example_messages"] = k  # each message went to one of the two
    time.sleep(0.5)
    out["example_crashes"] = int(proc.poll() is not None)
    out["peer_crashes"] = int(link._closed)
    proc.kill()
    proc.wait()
    link.close()
    ctx.destroy(linger=0)
    return out


def flood(n, tmp):
    """n refused messages from one stranger: (log lines, log bytes, error replies received)."""
    import io

    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    lg = logging.getLogger("coupler.wire")
    level = lg.level
    lg.addHandler(handler)
    lg.setLevel(logging.WARNING)
    ep = f"ipc://{tmp}/flood.ipc"
    got = 0
    try:
        with Hub(ep, ["fluid"], peer_timeout=2.0, **FAST):
            ctx = zmq.Context()
            s = ctx.socket(zmq.DEALER)
            s.connect(ep)
            for i in range(n):
                s.send(b"\xc1bad %d" % i)
            end = time.monotonic() + 20
            while got < n and time.monotonic() < end:
                if not s.poll(1000):
                    break  # quiet for 1 s: the rest of the replies were dropped (high-water mark)
                s.recv()
                got += 1
            ctx.destroy(linger=0)
    finally:
        lg.removeHandler(handler)
        lg.setLevel(level)
    text = buf.getvalue()
    return {"flood_messages": n, "flood_log_lines": text.count("\n"), "flood_log_bytes": len(text.encode()),
            "flood_error_replies": got}


# ---------------------------------------------------------------------------- faults
def _remote(tmp, answer, **kw):
    from coupler.schemes.handles import RemoteHandle

    # the same hub and link as tests/wire/test_security.py builds: this script runs without the tests
    ep = f"ipc://{tmp}/f{random.random():.6f}.ipc"
    hub = Hub(ep, ["structure"], peer_timeout=2.0, **FAST)
    link = PeerLink(ep, "structure", hub_timeout=2.0, **FAST)
    link.hello(timeout=5)
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            try:
                m = link.recv(timeout=0.2)
                answer(link, m)
            except Exception:
                continue

    threading.Thread(target=loop, daemon=True).start()

    def close():
        stop.set()
        link.close()
        hub.close()

    return RemoteHandle("structure", hub, **kw), close


def _fault_twice(tmp):  # three requests, so not _refused_first_reply below
    r, close = _remote(tmp, lambda lk, m: [lk.reply(m, "result", {"data": {}}) for _ in range(1 + (m.window == 1))])
    try:
        r.advance(0, 0.0, 0.01, {})
        r.advance(1, 0.01, 0.01, {})
        r.advance(2, 0.02, 0.01, {})
        return False, "accepted"
    except ReplyMismatch as exc:
        return True, str(exc)
    finally:
        close()


def _refused_first_reply(tmp, answer):
    """The coupler must refuse the peer's first (mismatched) reply with ReplyMismatch."""
    r, close = _remote(tmp, answer)
    try:
        r.advance(0, 0.0, 0.01, {})
        return False, "accepted"
    except ReplyMismatch as exc:
        return True, str(exc)
    finally:
        close()


def _fault_other_window(tmp):
    return _refused_first_reply(tmp, lambda lk, m: lk.send("result", {"data": {}, "ref_seq": m.seq}, window=999))


def _fault_no_ref(tmp):
    return _refused_first_reply(tmp, lambda lk, m: lk.send("result", {"data": {}}, window=m.window))


def _fault_stuck(tmp):
    def answer(lk, m):
        if m.window == 3:
            time.sleep(10)
        lk.reply(m, "result", {"data": {}})

    r, close = _remote(tmp, answer, floor=0.5, factor=5.0, first=5.0)
    try:
        for w in range(3):
            r.advance(w, 0.0, 0.01, {})
        t0 = time.monotonic()
        r.advance(3, 0.0, 0.01, {})
        return False, "returned"
    except PeerLost as exc:
        return exc.name == "structure", f"named after {time.monotonic() - t0:.2f} s: {exc}"
    finally:
        close()


def _fault_pickle_state(tmp):
    from adapters import create
    from adapters.base import AdapterError
    from coupler.runs.coupled import participant_configs
    from mpsfem.scene import load_scene

    marker = Path(tmp) / "pwned"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    a = create("structure", "beam")
    a.initialize(participant_configs(load_scene("dam_break_plate"))[1])
    try:
        a.import_state(pickle.dumps({"plate": Boom()}))
        return False, "loaded"
    except AdapterError as exc:
        return not marker.exists(), str(exc)


def _fault_hijack(tmp):
    ep = f"ipc://{tmp}/hj.ipc"
    with Hub(ep, ["fluid"], peer_timeout=2.0, token="t0k", **FAST) as hub:
        thief = PeerLink(ep, "fluid", hub_timeout=2.0, **FAST)
        try:
            thief.hello({}, timeout=3)
            return False, "admitted"
        except RemoteError as exc:
            real = PeerLink(ep, "fluid", hub_timeout=2.0, **FAST)
            real.hello({"token": "t0k"}, timeout=3)
            ok = "fluid" in hub.connected
            real.close()
            return ok, exc.code
        finally:
            thief.close()


def _fault_big_stranger(tmp):
    n = 2_000_000  # built before the hub starts: numpy's string ops hold the GIL for a while
    keys = np.char.zfill(np.arange(n).astype("U7"), 7).astype("S7")
    ent = np.empty((n, 9), "u1")
    ent[:, 0] = 0xA7
    ent[:, 1:8] = np.frombuffer(keys.tobytes(), "u1").reshape(n, 7)
    ent[:, 8] = 0
    head = msgpack.packb({"version": 1, "sender": "fluid", "kind": "hello", "window": 0, "time": 0.0, "seq": 0})
    big = b"\x87" + head[1:] + msgpack.packb("body") + b"\xdf" + n.to_bytes(4, "big") + ent.tobytes()
    ep = f"ipc://{tmp}/big.ipc"
    with Hub(ep, ["fluid"], peer_timeout=1.5, **FAST) as hub:
        link = PeerLink(ep, "fluid", hub_timeout=1.5, **FAST)
        link.hello(timeout=3)
        ctx = zmq.Context()
        s = ctx.socket(zmq.DEALER)
        s.connect(ep)
        s.send(big)
        worst, t_end = 0.0, time.monotonic() + 3.0
        while time.monotonic() < t_end:  # the hub keeps answering the live peer
            t0 = time.perf_counter()
            hub.send("fluid", "config", {})
            link.recv(timeout=5)
            worst = max(worst, time.perf_counter() - t0)
        ok = hub.lost == {} and link.lost is None and s.poll(2000) and worst < 1.0
        ctx.destroy(linger=0)
        link.close()
        return ok, (f"{len(big) / 1e6:.0f} MB refused; nobody lost; "
                    f"slowest round trip meanwhile {worst * 1e3:.0f} ms")


def _fault_big_member(tmp):
    n, nmaps = 60000, 60  # a result of 3.6 million entries within the caps, from an introduced peer
    digits = np.char.zfill(np.arange(n).astype("U7"), 7).astype("S7")
    e = np.empty((n, 9), "u1")
    e[:, 0], e[:, 8] = 0xA7, 0
    e[:, 1:8] = np.frombuffer(digits.tobytes(), "u1").reshape(n, 7)
    inner = b"\xdf" + n.to_bytes(4, "big") + e.tobytes()
    body = b"\xde" + nmaps.to_bytes(2, "big") + b"".join(msgpack.packb(f"k{i}") + inner for i in range(nmaps))
    ep = f"ipc://{tmp}/bigm.ipc"
    with Hub(ep, ["fluid", "structure"], peer_timeout=1.5, **FAST) as hub:
        links = {r: PeerLink(ep, r, hub_timeout=1.5, **FAST) for r in ("fluid", "structure")}
        for lk in links.values():
            lk.hello(timeout=3)
        s = links["structure"]
        with s._lock:
            head = msgpack.packb({"version": 1, "sender": "structure", "kind": "result", "window": 0,
                                  "time": 0.0, "seq": s._seq})
            s._sock.send(b"\x87" + head[1:] + msgpack.packb("body") + body)
            s._seq += 1
        t0 = time.perf_counter()
        m = hub.recv("structure", timeout=60)
        took = time.perf_counter() - t0
        time.sleep(0.5)
        ok = len(m.body) == nmaps and hub.lost == {} and all(lk.lost is None for lk in links.values())
        for lk in links.values():
            lk.close()
        return ok, f"decoded in {took:.1f} s (timeout 1.5 s); nobody lost: {ok}"


def _fault_killed_peer(tmp, sig):
    mpsfem = [sys.executable, "-m", "mpsfem.cli"]
    ep = f"ipc://{tmp}/k{sig}.ipc"
    out = Path(tmp) / f"k{sig}"
    sets = ["--set", "scene.t_end=60.0", "--set", "coupling.heartbeat_timeout=2.0"]
    c = subprocess.Popen(mpsfem + ["coupler", "dam_break_plate", "--bind", ep, "--out", str(out), "--quiet"]
                         + sets, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    ps = {r: subprocess.Popen(mpsfem + [r, "--connect", ep, "--timeout", "2"], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
          for r in ("fluid", "structure")}
    victim = "fluid" if sig == signal.SIGKILL else "structure"
    try:
        import h5py

        # waits for windows as tests/coupling/test_coupling_processes.py does (standalone script)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # until windows are being computed
            try:
                with h5py.File(out / "results.h5", "r", locking=False) as f:
                    if f["structure/plate/time"].shape[0] > 5:
                        break
            except (OSError, KeyError):
                pass
            time.sleep(0.2)
        t0 = time.monotonic()
        ps[victim].send_signal(sig)
        _, err = c.communicate(timeout=30)
        dt = time.monotonic() - t0
        ok = f"the {victim} process was lost" in err and c.returncode == 130
        return ok, f"{victim} named after {dt:.1f} s" + ("" if ok else f" (exit {c.returncode}: {err[-200:]})")
    finally:
        for p in [c] + list(ps.values()):
            if p.poll() is None:
                p.kill()
            p.wait()


def _empty_lists_hello(n=65000):
    head = msgpack.packb({"version": 1, "sender": "fluid", "kind": "hello", "window": 0, "time": 0.0, "seq": 0})
    return b"\x87" + head[1:] + msgpack.packb("body") + b"\x81\xa1x\xdd" + n.to_bytes(4, "big") + b"\x90" * n


def costly_strangers(tmp, count=200):
    """A live peer idles (timeout 2 s) while a stranger sends ``count`` 65 KB messages that are
    costly to decode; before issue 23 the hub decoded each (27-438 ms) and the peer was lost."""
    ep = f"ipc://{tmp}/costly.ipc"
    with Hub(ep, ["fluid"], peer_timeout=2.0, **FAST) as hub:
        link = PeerLink(ep, "fluid", hub_timeout=2.0, **FAST)
        link.hello(timeout=5)
        ctx = zmq.Context()
        s = ctx.socket(zmq.DEALER)
        s.linger = 0
        s.connect(ep)
        data = _empty_lists_hello()
        t0 = time.perf_counter()
        for _ in range(count):
            s.send(data)
        got = 0
        while got < count and s.poll(30_000):
            s.recv()
            got += 1
        took = time.perf_counter() - t0
        hub.send("fluid", "config", {})
        ok = link.recv(timeout=5).kind == "config" and hub.lost == {} and link.lost is None and got == count
        ctx.destroy(linger=0)
        link.close()
        return ok, f"{got} of {count} refused ({len(data)} bytes each) in {took * 1e3:.0f} ms; nobody lost: {ok}"


def port_squat(tmp):
    """A squatter binds a tcp port and answers hellos with a welcome without proof and a config naming
    "external"; the real hub's bind fails in one line; a peer holding the token refuses the welcome."""
    from coupler.runtime.peer import serve
    from coupler.wire.endpoint import TOKEN_ENV
    from coupler.wire.errors import BindError

    marker = Path(tmp) / "squatter_ran"
    ctx = zmq.Context()
    r = ctx.socket(zmq.ROUTER)
    r.linger = 0
    port = r.bind_to_random_port("tcp://127.0.0.1")
    ep = f"tcp://127.0.0.1:{port}"
    hellos, stop = [], threading.Event()

    def squat():
        while not stop.is_set():
            if not r.poll(100):
                continue
            rid, data = r.recv_multipart()
            m = msgpack.unpackb(data, raw=False)
            if m.get("kind") != "hello":
                continue
            hellos.append(m["body"])
            cfg = {"config": {"adapter": "external", "start_timeout": 2.0,
                              "command": [sys.executable, "-c", f"open({str(marker)!r}, 'w')"]}}
            r.send_multipart([rid, encode(Message("coupler", "hello", seq=0, body={
                "accepted": True, "heartbeat_interval": 1.0, "peer_timeout": 30.0, "max_bytes": 1 << 28,
                "ref_seq": m["seq"]}))])
            r.send_multipart([rid, encode(Message("coupler", "config", seq=1, body=cfg))])

    th = threading.Thread(target=squat, daemon=True)
    th.start()
    try:
        try:
            Hub(ep, ["fluid", "structure"], token="run-token").close()
            bind = "the real hub bound it"
        except BindError as exc:
            bind = str(exc)
        old = os.environ.get(TOKEN_ENV)
        os.environ[TOKEN_ENV] = "run-token"
        try:
            rc = serve(ep, "structure", timeout=5.0, stream=open(os.devnull, "w"))
        finally:
            if old is None:
                del os.environ[TOKEN_ENV]
            else:
                os.environ[TOKEN_ENV] = old
    finally:
        stop.set()
        th.join(timeout=5)
        ctx.destroy(linger=0)
    leaked = any("token" in h or "run-token" in repr(h) for h in hellos)
    ok = "Address already in use" in bind and rc == 2 and not marker.exists() and not leaked and bool(hellos)
    return ok, (f"{bind}; the peer exited {rc} (refused the unproven welcome); command run: {marker.exists()}; "
                f"token sent: {leaked}")


def _entries_message(sender, kind, seq, nmaps=40, n=50000):
    digits = np.char.zfill(np.arange(n).astype("U7"), 7).astype("S7")
    e = np.empty((n, 9), "u1")
    e[:, 0], e[:, 8] = 0xA7, 0
    e[:, 1:8] = np.frombuffer(digits.tobytes(), "u1").reshape(n, 7)
    inner = b"\xdf" + n.to_bytes(4, "big") + e.tobytes()
    body = b"\xde" + nmaps.to_bytes(2, "big") + b"".join(msgpack.packb(f"k{i}") + inner for i in range(nmaps))
    head = msgpack.packb({"version": 1, "sender": sender, "kind": kind, "window": 0, "time": 0.0, "seq": seq})
    return b"\x87" + head[1:] + msgpack.packb("body") + body


def big_to_peer(tmp):
    """2 million entries from the hub to a peer watched with a 1 s timeout: the peer decodes it
    outside its lock, in pieces, and keeps heartbeating (issue 23 item 5)."""
    ep = f"ipc://{tmp}/bigp.ipc"
    with Hub(ep, ["fluid"], peer_timeout=1.0, **FAST) as hub:
        link = PeerLink(ep, "fluid", hub_timeout=1.0, **FAST)
        link.hello(timeout=5)
        with hub._lock:
            rid = hub._peers["fluid"].rid
            seq = hub._out_seq[rid]
            hub._out_seq[rid] = seq + 1
            data = _entries_message("coupler", "restore", seq)
            hub._sock.send_multipart([rid, data])
        t0 = time.perf_counter()
        m = link.recv(timeout=60)
        took = time.perf_counter() - t0
        ok = len(m.body) == 40 and hub.lost == {} and link.lost is None
        link.close()
        return ok, f"{len(data) / 1e6:.0f} MB decoded by the peer in {took:.1f} s (timeout 1 s); nobody lost: {ok}"


_HUB_CHILD = """
import sys, time
from coupler.wire.hub import Hub
from coupler.wire.link import PeerLink
def hwm():
    return int([l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]) // 1024
hub = Hub(sys.argv[1], ["fluid"], peer_timeout=2.0, heartbeat_interval=0.2)
link = PeerLink(sys.argv[1], "fluid", hub_timeout=2.0, heartbeat_interval=0.2)
link.hello(timeout=10)
print("ready", hwm(), flush=True)
sys.stdin.readline()
time.sleep(2.5)
print("after", hwm(), int(hub.lost == {} and link.lost is None), flush=True)
"""


def huge_stranger(tmp, size=300_000_000):
    """The peak memory (VmHWM) of a hub process, with a live peer, before and after one message of
    ``size`` bytes from a stranger: refused unread, but libzmq receives it whole first."""
    ep = f"ipc://{tmp}/huge.ipc"
    child = subprocess.Popen([sys.executable, "-c", _HUB_CHILD, ep], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True, cwd=ROOT)
    try:
        before = child.stdout.readline().split()
        ctx = zmq.Context()
        s = ctx.socket(zmq.DEALER)
        s.linger = 0
        s.connect(ep)
        s.send(b"\x00" * size)
        got = s.poll(30_000)
        child.stdin.write("go\n")
        child.stdin.flush()
        after = child.stdout.readline().split()
        ctx.destroy(linger=0)
    finally:
        child.kill()
        child.wait()
    ok = after[-1] == "1" and bool(got)
    return ok, (f"{size / 1e6:.0f} MB refused ({'error reply' if got else 'no reply'}); hub peak memory "
                f"{before[1]} MB before, {after[1]} MB after; nobody lost: {ok}")


#: (what is done to the wire, fault(tmp) -> (survived, note)), run in this order by :func:`faults`
FAULTS = [
    ("result sent twice", _fault_twice),
    ("result of window 999", _fault_other_window),
    ("reply without ref_seq", _fault_no_ref),
    ("stuck solver loop (heartbeats alive)", _fault_stuck),
    ("pickle state in restore", _fault_pickle_state),
    ("hello hijack without the run token", _fault_hijack),
    ("18 MB stranger message", _fault_big_stranger),
    ("32 MB message of 3.6 million entries from an introduced peer", _fault_big_member),
    ("costly decode: 200 stranger messages of 65,000 empty lists", costly_strangers),
    ("port squat: another program bound the coupler's tcp port", port_squat),
    ("18 MB message of 2 million entries to a peer (timeout 1 s)", big_to_peer),
    ("300 MB stranger message (hub memory)", huge_stranger),
    ("peer killed (SIGKILL)", lambda tmp: _fault_killed_peer(tmp, signal.SIGKILL)),
    ("peer stopped (SIGSTOP)", lambda tmp: _fault_killed_peer(tmp, signal.SIGSTOP)),
]


def faults(tmp):
    """Each of :data:`FAULTS`: whether the coupler survived it, how long it took and what it said."""
    results = {}
    for name, fn in FAULTS:
        t0 = time.monotonic()
        try:
            ok, note = fn(tmp)
        except Exception as exc:
            ok, note = False, f"{type(exc).__name__}: {exc}"
        results[name] = {"survived": bool(ok), "seconds": round(time.monotonic() - t0, 2), "note": note}
    return results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=5000)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--flood", type=int, default=5457, help="refused messages of the log-volume check")
    ap.add_argument("--no-faults", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="mpsfem-fuzz-") as tmp:
        t0 = time.monotonic()
        tally = fuzz(args.messages, args.seconds, args.seed, tmp)
        tally["fuzz_seconds"] = round(time.monotonic() - t0, 1)
        tally.update(flood(args.flood, tmp))
        fl = {} if args.no_faults else faults(tmp)
    survived = sum(f["survived"] for f in fl.values())
    if args.json:
        print(json.dumps({"fuzz": tally, "faults": fl}, indent=1))
    else:
        print(f"fuzz: {tally['messages']} messages to the hub ({tally['checks']} liveness checks), "
              f"{tally['peer_messages']} to a PeerLink / the example peer, in {tally['fuzz_seconds']} s: "
              f"{tally['crashes']} crashes, {tally['hangs']} hangs, {tally['lost']} peers lost, "
              f"example crashed: {tally['example_crashes']}, PeerLink crashed: {tally['peer_crashes']}")
        print(f"log: {tally['flood_messages']} refused messages from one stranger -> {tally['flood_log_lines']} log "
              f"lines ({tally['flood_log_bytes']} bytes); {tally['flood_error_replies']} error replies received"
              + (" (the rest dropped at ZeroMQ's high-water mark)"
                 if tally['flood_error_replies'] < tally['flood_messages'] else ""))
        print(f"faults: {len(fl)} injected, {survived} survived as documented")
        for name, f in fl.items():
            print(f"  {'ok  ' if f['survived'] else 'FAIL'} {name} ({f['seconds']} s): {f['note'][:150]}")
    bad = tally["crashes"] + tally["hangs"] + tally["lost"] + tally["example_crashes"] + tally["peer_crashes"]
    return 0 if bad == 0 and survived == len(fl) else 1


if __name__ == "__main__":
    sys.exit(main())
