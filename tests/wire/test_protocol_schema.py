"""docs/protocol.md is the exact contract: its schema (section 4a) against every message body the
coupler sends and accepts in real runs (issue 12 point 13), and examples/external_beam.py keeps
its own rules (sequence numbers, malformed frames)."""
import json
from pathlib import Path
import re
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq

import coupler.wire.hub as T
from coupler.wire.protocol import Message, decode, encode

ROOT = Path(__file__).resolve().parents[2]
TYPES = {"float": lambda v: isinstance(v, float), "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
         "str": lambda v: isinstance(v, str), "bool": lambda v: isinstance(v, bool),
         "bytes": lambda v: isinstance(v, bytes), "null": lambda v: v is None, "any": lambda v: True}


def doc_schema() -> dict:
    text = (ROOT / "docs" / "protocol.md").read_text()
    section = text[text.index("## 4a."):]
    block = re.search(r"```json\n(.*?)```", section, re.S).group(1)
    return json.loads(block)


def _check_oneof(schema, value, defs, path):
    errors = []
    for alt in schema["oneof"]:
        try:
            return check(alt, value, defs, path)
        except ValueError as exc:
            errors.append(str(exc))
    raise ValueError(f"{path}: matches no alternative ({'; '.join(errors)})")


def _check_map(schema, value, defs, path):
    """A map with required keys, optional keys and (only with "extra") others."""
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a map, got {type(value).__name__}")
    req, opt = schema["map"], schema.get("optional", {})
    for k in req:
        if k not in value:
            raise ValueError(f"{path}: key {k!r} missing")
    for k, v in value.items():
        if k in req:
            check(req[k], v, defs, f"{path}.{k}")
        elif k in opt:
            check(opt[k], v, defs, f"{path}.{k}")
        elif not schema.get("extra", False):
            raise ValueError(f"{path}: key {k!r} not allowed")


def _check_dict(schema, value, defs, path):
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a map, got {type(value).__name__}")
    for k, v in value.items():
        check(schema["dict"], v, defs, f"{path}.{k}")


def _check_list(schema, value, defs, path):
    if not isinstance(value, list) or ("len" in schema and len(value) != schema["len"]):
        raise ValueError(f"{path}: expected a list{' of ' + str(schema.get('len')) if 'len' in schema else ''}")
    for i, v in enumerate(value):
        check(schema["list"], v, defs, f"{path}[{i}]")


def _check_array(schema, value, defs, path):
    ok = (isinstance(value, np.ndarray) and value.dtype.str in schema["array"]
          and value.ndim == schema.get("ndim", value.ndim)
          and ("cols" not in schema or (value.ndim > 1 and value.shape[1] == schema["cols"]))
          and ("len" not in schema or value.shape[0] == schema["len"]))
    if not ok:
        got = f"{value.dtype.str} {value.shape}" if isinstance(value, np.ndarray) else type(value).__name__
        raise ValueError(f"{path}: expected array {schema}, got {got}")


#: the schema's key -> its checker, tried in this order
_CHECKS = {"oneof": _check_oneof, "map": _check_map, "dict": _check_dict, "list": _check_list,
           "array": _check_array}


def check(schema, value, defs, path="body"):
    """Raise ValueError naming the path where ``value`` breaks ``schema`` (docs/protocol.md 4a)."""
    if isinstance(schema, str):
        if not TYPES[schema](value):
            raise ValueError(f"{path}: expected {schema}, got {type(value).__name__}")
        return None
    if "ref" in schema:
        return check(defs[schema["ref"]], value, defs, path)
    for key, checker in _CHECKS.items():
        if key in schema:
            return checker(schema, value, defs, path)
    raise ValueError(f"bad schema {schema}")


def validate(msg: Message, direction: str, schema: dict) -> None:
    table = schema[direction]
    if msg.kind not in table:
        raise ValueError(f"{direction}: kind {msg.kind!r} not in the schema")
    check(table[msg.kind], msg.body, schema["definitions"], f"{direction}.{msg.kind}")


class Capture:
    """Records (direction, Message) of everything a Hub sends and accepts."""

    def __init__(self, monkeypatch):
        self.seen = []
        orig_send, orig_handle = T.Hub._send_to, T.Hub._handle
        cap = self

        def send_to(hub, rid, kind, body, window, time, deadline=None):
            seq = orig_send(hub, rid, kind, body, window, time, deadline)
            name = hub._rid_name.get(rid)
            if seq is not None and name is not None:
                # what the peer receives: the encoded message decoded again
                wire = decode(encode(Message(hub.name, kind, window, time, seq, body)))
                cap.seen.append((f"to_{name}", wire))
            return seq

        def handle(hub, rid, name, parts):
            before = {n: len(q) for n, q in hub._inbox.items()}
            orig_handle(hub, rid, name, parts)
            for n, q in hub._inbox.items():
                if len(q) > before[n]:  # accepted into the inbox (a large one still undecoded: decode it)
                    item = q[-1][1]
                    cap.seen.append((f"from_{n}", decode(item.data) if isinstance(item, T._Raw) else item))
            if name is None and hub._rid_name.get(rid):  # an accepted hello
                cap.seen.append((f"from_{hub._rid_name[rid]}", decode(parts[0], hub.max_bytes)))

        monkeypatch.setattr(T.Hub, "_send_to", send_to)
        monkeypatch.setattr(T.Hub, "_handle", handle)


def _run(tmp_path, name, sets, restart=None, external=False):
    from coupler.runtime.peer import serve
    from coupler.runs.coupled import run_coupler
    from mpsfem.scene import load_scene

    sc = load_scene("dam_break_plate", sets)
    ep = f"ipc://{tmp_path}/{name}.ipc"
    threads = [threading.Thread(target=serve, args=(ep, "fluid"), kwargs={"timeout": 5.0}, daemon=True)]
    procs = []
    if external:
        procs.append(subprocess.Popen([sys.executable, str(ROOT / "examples" / "external_beam.py"), ep]))
    else:
        threads.append(threading.Thread(target=serve, args=(ep, "structure"), kwargs={"timeout": 5.0}, daemon=True))
    for t in threads:
        t.start()
    try:
        res = run_coupler(sc, tmp_path / name, ep, quiet=True, restart=restart)
    finally:
        for t in threads:
            t.join(timeout=10)
        for p in procs:
            p.wait(timeout=10)
    assert res.status == "completed", res.message
    return tmp_path / name


def test_every_message_of_real_runs_follows_the_documented_schema(tmp_path, monkeypatch):
    from coupler.io import checkpoint

    schema = doc_schema()
    cap = Capture(monkeypatch)
    out = _run(tmp_path, "explicit", ["scene.t_end=0.04", "coupling.checkpoint_windows=2"])
    _run(tmp_path, "restart", ["scene.t_end=0.06", "coupling.checkpoint_windows=2"], restart=checkpoint.latest(out))
    _run(tmp_path, "implicit", ["scene.t_end=0.02", "coupling.scheme=implicit"])
    _run(tmp_path, "parallel", ["scene.t_end=0.02", "coupling.scheme=parallel-explicit"])
    _run(tmp_path, "external", ["scene.t_end=0.03", "structures.0.geometry=linear", "coupling.checkpoint_windows=2"],
         external=True)
    kinds = {}
    for direction, msg in cap.seen:
        validate(msg, direction, schema)
        kinds.setdefault(direction, set()).add(msg.kind)
    for d in ("to_fluid", "to_structure"):
        assert {"hello", "config", "advance", "save", "restore", "finalize"} <= kinds[d], (d, kinds[d])
    for d in ("from_fluid", "from_structure"):
        assert {"hello", "config", "result", "save", "restore", "bye"} <= kinds[d], (d, kinds[d])
    assert len(cap.seen) > 100


def test_schema_refuses_what_the_coupler_would_not_accept():
    """The schema is strict where the coupler is: a structure result without output keys the
    recorder needs, a fluid result without loads, a reply without ref_seq."""
    schema = doc_schema()
    kin = {k: np.zeros((3, 2)) if k in ("x", "v", "a") else np.zeros(3)
           for k in ("x", "theta", "v", "omega", "a", "alpha")}
    out = {"time": 0.1, "nodes": np.zeros((3, 2)), "tip": np.zeros(2), "R": 1.0, "theta": 90.0}
    good = {"data": {"kinematics": {"plate": kin}, "output": {"plate": out}, "stats": {"steps": 1}}, "ref_seq": 4}
    validate(Message("structure", "result", body=good), "from_structure", schema)
    bad_out = {k: v for k, v in out.items() if k != "tip"}
    for body, fragment in [
        ({"data": good["data"]}, "ref_seq"),
        ({"data": dict(good["data"], output={"plate": bad_out}), "ref_seq": 4}, "tip"),
        ({"data": dict(good["data"], kinematics={"plate": dict(kin, x=np.zeros((3, 3)))}), "ref_seq": 4}, "x"),
    ]:
        with pytest.raises(ValueError, match=fragment):
            validate(Message("structure", "result", body=body), "from_structure", schema)
    with pytest.raises(ValueError, match="loads"):
        validate(Message("fluid", "result", body={"data": {"stats": {}}, "ref_seq": 1}), "from_fluid", schema)


# ------------------------------------------------------------------ the example peer keeps the rules
def _router(tmp_path):
    ctx = zmq.Context()
    s = ctx.socket(zmq.ROUTER)
    s.linger = 0
    ep = f"ipc://{tmp_path}/r.ipc"
    s.bind(ep)
    return ctx, s, ep


def _next(s, kind=None, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if s.poll(200):
            rid, data = s.recv_multipart()
            m = msgpack.unpackb(data, raw=False)
            if m["kind"] != "heartbeat" and (kind is None or m["kind"] == kind):
                return rid, m
    raise AssertionError(f"no {kind or 'message'} from the example")


def test_external_example_refuses_malformed_frames_and_checks_seq(tmp_path):
    """A garbage frame, a frame that is not a message, and a message that skips a seq are each
    answered with an error; the example keeps serving and finishes cleanly."""
    ctx, s, ep = _router(tmp_path)
    proc = subprocess.Popen([sys.executable, str(ROOT / "examples" / "external_beam.py"), ep],
                            stderr=subprocess.PIPE, text=True)
    try:
        rid, hello = _next(s, "hello")
        seq = 0

        def send(kind, body=None, window=0, skip=0):
            nonlocal seq
            seq += skip
            s.send_multipart([rid, encode(Message("coupler", kind, window, 0.0, seq, body or {}))])
            seq += 1
            return seq - 1

        send("hello", {"accepted": True, "heartbeat_interval": 1.0, "peer_timeout": 5.0, "max_bytes": 1 << 28,
                       "ref_seq": hello["seq"]})
        s.send_multipart([rid, b"\xc1\xff not msgpack"])
        _, err = _next(s, "error")
        assert err["body"]["code"] == "malformed" and err["body"]["ref_seq"] is None
        s.send_multipart([rid, msgpack.packb([1, 2, 3])])
        _, err = _next(s, "error")
        assert err["body"]["code"] == "malformed"
        send("save", {"tag": "w"}, skip=5)  # seq jumps ahead: refused once
        _, err = _next(s, "error")
        assert "seq" in err["body"]["reason"]
        q = send("finalize")  # next in line after the resynchronised seq
        _, bye = _next(s, "bye")
        assert bye["body"]["ref_seq"] == q
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        ctx.destroy(linger=0)
