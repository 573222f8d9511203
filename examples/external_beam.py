"""An external structure solver for mpsfem, written against the wire protocol only.

    python examples/external_beam.py ENDPOINT          (e.g. tcp://127.0.0.1:5555)

It imports nothing from mpsfem: only numpy, pyzmq and msgpack, as a Fortran or C++
beam code would use its own ZeroMQ and msgpack bindings (docs/protocol.md). It
joins a coupled run as the peer "structure" when the scene says

    [structure]
    adapter = "external"
    command = ["python", "examples/external_beam.py"]

(the coupler appends its endpoint as the last argument).

Model: each [[structures]] entry is a straight clamped-free beam per unit width,
linear Euler-Bernoulli bending with Hermite cubics plus a linear bar (3 dofs per
node, global u_x, u_y, theta), consistent mass, Rayleigh damping C = a1 M + a2 K
(Zhang, Zou & Wan 2017 eqs. 11-12, docs/method.md), and Newmark average acceleration
beta = 1/4, gamma = 1/2 (eqs. 13-14). It follows docs/protocol.md to the letter: with the run's token
(``MPSFEM_RUN_TOKEN``, set by ``mpsfem run``) its hello carries a random nonce and HMAC-SHA256(token,
"mpsfem-hello", name, nonce), never the token, and it stops unless the welcome's ``proof`` is
HMAC-SHA256(token, "mpsfem-welcome", name, nonce) (another program that bound the port first gets
nothing done); when ``MPSFEM_CURVE_SECRET`` and
``MPSFEM_CURVE_SERVER`` name key files, connects with CURVE; every reply carries the
request's window and ``ref_seq``; a frame that is not a valid message or does not carry the
next seq of the coupler is answered with an error and otherwise ignored.
Messages (bodies as the built-in adapters use them):

    config  {"config": {"scene": {"structures": [...], "structure": {...}}, "dt": ...}}
         -> config {"interface": {"structures": [...], "kinematics": {...}, "output": {...}}}
    advance {"dt": T, "data": {"loads": {name: (nn, 3) nodal F_x, F_y, M}}}
         -> result {"data": {"kinematics": {...}, "output": {...}, "stats": {...}}}
    save / restore {"tag"} -> the same kind;  finalize -> bye {"stats"}
    save {"tag", "export": true} -> save {"tag", "state": {...}}; restore {"tag", "state"} (checkpoints)
"""
import hashlib
import hmac
import math
import os
import sys
import time

import msgpack
import numpy as np
import zmq

NAME = "structure"
HEARTBEAT = 1.0
DTYPES = ("<f8", "<f4", "<i8", "<i4", "|u1", "|b1")


# ----------------------------------------------------------------------------- wire format
def to_wire(obj):
    """numpy arrays -> {"__nd__": True, ...} maps (docs/protocol.md section 3), recursively."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":
            a = np.ascontiguousarray(obj, dtype="<f8")
        elif obj.dtype.kind == "b":
            a = np.ascontiguousarray(obj, dtype="|b1")
        else:
            a = np.ascontiguousarray(obj, dtype="<i8")
        return {"__nd__": True, "dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
    if isinstance(obj, dict):
        return {str(k): to_wire(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_wire(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def from_wire(obj):
    """The inverse of to_wire; ValueError on a malformed array map."""
    if isinstance(obj, dict):
        if "__nd__" in obj:
            if set(obj) != {"__nd__", "dtype", "shape", "data"} or obj["__nd__"] is not True:
                raise ValueError("malformed array map")
            if obj["dtype"] not in DTYPES:
                raise ValueError(f"array dtype {obj['dtype']!r} not allowed")
            shape = obj["shape"]
            if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
                raise ValueError("bad array shape")
            size = math.prod(shape) * np.dtype(obj["dtype"]).itemsize
            if not isinstance(obj["data"], bytes) or len(obj["data"]) != size:
                raise ValueError("array data does not match its shape")
            return np.frombuffer(obj["data"], dtype=obj["dtype"]).reshape(tuple(shape)).copy()
        return {k: from_wire(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_wire(v) for v in obj]
    return obj


HEADER = {"version": int, "sender": str, "kind": str, "window": int, "time": float, "seq": int, "body": dict}


def check_header(raw):
    """Raise ValueError unless ``raw`` is a message map of docs/protocol.md section 2."""
    if not isinstance(raw, dict) or set(raw) != set(HEADER):
        raise ValueError("not a message map with exactly the seven header keys")
    for k, t in HEADER.items():
        if not isinstance(raw[k], t) or isinstance(raw[k], bool):
            raise ValueError(f"header field {k!r} is not a {t.__name__}")
    if raw["version"] != 1:
        raise ValueError(f"protocol version {raw['version']} (this program speaks 1)")
    if raw["window"] < 0 or raw["seq"] < 0 or not math.isfinite(raw["time"]):
        raise ValueError("negative window or seq, or a non-finite time")


def _curve_keys(path):
    """(public, secret or None) Z85 keys of a key file written by ``mpsfem keygen``."""
    keys = {}
    for line in open(path, encoding="ascii"):
        k, sep, v = line.strip().partition("=")
        if sep and k.strip() in ("public-key", "secret-key"):
            keys[k.strip()] = v.strip().strip('"').encode("ascii")
    return keys["public-key"], keys.get("secret-key")


class Link:
    """A DEALER socket to the coupler with seq numbers and heartbeats."""

    def __init__(self, endpoint):
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        self.sock.setsockopt(zmq.ROUTING_ID, f"{NAME}-{os.urandom(6).hex()}".encode())
        if os.environ.get("MPSFEM_CURVE_SECRET") and os.environ.get("MPSFEM_CURVE_SERVER"):
            public, secret = _curve_keys(os.environ["MPSFEM_CURVE_SECRET"])
            self.sock.curve_publickey, self.sock.curve_secretkey = public, secret
            self.sock.curve_serverkey = _curve_keys(os.environ["MPSFEM_CURVE_SERVER"])[0]
        self.sock.connect(endpoint)
        self.seq = 0
        self.peer_seq = None  # the last seq accepted from the coupler
        self.last_sent = time.monotonic()
        self.last_heard = time.monotonic()
        self.timeout = 5.0
        self.refused = 0

    def send(self, kind, body=None, window=0, t=0.0):
        msg = {"version": 1, "sender": NAME, "kind": kind, "window": int(window), "time": float(t),
               "seq": self.seq, "body": to_wire(body or {})}
        self.sock.send(msgpack.packb(msg, use_bin_type=True))
        self.seq += 1
        self.last_sent = time.monotonic()

    def recv(self, timeout):
        """The next non-heartbeat message, or None after ``timeout`` seconds (heartbeats kept flowing)."""
        end = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if now - self.last_sent >= HEARTBEAT:
                self.send("heartbeat")
            if now - self.last_heard > self.timeout:
                sys.exit(f"external_beam: the coupler has been silent for {self.timeout:g} s; stopping")
            if now >= end:
                return None
            if not self.sock.poll(int(1000 * min(0.2, max(end - now, 0.0)))):
                continue
            frames = self.sock.recv_multipart()
            self.last_heard = time.monotonic()
            raw = None
            try:
                if len(frames) != 1:
                    raise ValueError(f"{len(frames)} frames (a message is one)")
                raw = msgpack.unpackb(frames[0], raw=False, strict_map_key=True, max_map_len=65536,
                                      max_array_len=1 << 20, max_ext_len=0)
                check_header(raw)
                if raw["sender"] != "coupler":
                    raise ValueError(f"sender {raw['sender']!r} is not the coupler")
                # seq rule (docs/protocol.md): each message carries the last accepted seq + 1
                if self.peer_seq is not None and raw["seq"] != self.peer_seq + 1:
                    due = self.peer_seq + 1
                    self.peer_seq = max(self.peer_seq, raw["seq"])  # resynchronise on a jump ahead
                    raise ValueError(f"seq {raw['seq']} where {due} was due")
                self.peer_seq = raw["seq"]
                if raw["kind"] == "heartbeat":
                    continue
                raw["body"] = from_wire(raw["body"])
                return raw
            except Exception as exc:  # refuse the frame, say why, carry on
                self.refused += 1
                if self.refused <= 10:
                    print(f"external_beam: refused a frame from the coupler: {exc}", file=sys.stderr)
                ok = isinstance(raw, dict) and raw.get("kind") != "error"
                self.send("error", {"code": "malformed", "reason": f"external_beam: {exc}"[:200],
                                    "ref_kind": raw.get("kind") if ok and isinstance(raw.get("kind"), str) else None,
                                    "ref_seq": raw.get("seq") if ok and isinstance(raw.get("seq"), int) else None})

    def reply(self, to, kind, body=None):
        """Answer ``to``: the same window and time, and its seq as ``ref_seq`` (docs/protocol.md)."""
        self.send(kind, dict(body or {}, ref_seq=to["seq"]), to["window"], to["time"])

    def close(self):
        self.ctx.destroy(linger=0)


# ----------------------------------------------------------------------------- the beam
class LinearBeam:
    """Clamped-free linear beam (bar + Euler-Bernoulli), Newmark average acceleration."""

    def __init__(self, st, beta=0.25, gamma=0.5):
        self.name = st["name"]
        self.root = np.asarray(st["root"], float)
        d = np.asarray(st["direction"], float)
        self.dir = d / np.hypot(*d)
        self.L = float(st["length"])
        self.h = float(st["thickness"])
        self.ne = int(st["elements"])
        E = float(st["youngs_modulus"])
        rho = float(st["density"])
        a1, a2 = (float(v) for v in st.get("rayleigh", (0.0, 0.0)))
        self.beta, self.gamma = beta, gamma
        nn = self.ne + 1
        self.nn = nn
        le = self.L / self.ne
        EA, EI, m = E * self.h, E * self.h ** 3 / 12.0, rho * self.h
        c, s = self.dir
        T = np.zeros((6, 6))
        R = np.array([[c, s], [-s, c]])
        T[0:2, 0:2] = R
        T[2, 2] = 1.0
        T[3:5, 3:5] = R
        T[5, 5] = 1.0
        kl = np.zeros((6, 6))
        ml = np.zeros((6, 6))
        ax = [0, 3]
        kl[np.ix_(ax, ax)] = EA / le * np.array([[1, -1], [-1, 1]])
        ml[np.ix_(ax, ax)] = m * le / 6.0 * np.array([[2, 1], [1, 2]])
        bd = [1, 2, 4, 5]
        L = le
        kl[np.ix_(bd, bd)] = EI / L ** 3 * np.array([[12, 6 * L, -12, 6 * L],
                                                    [6 * L, 4 * L * L, -6 * L, 2 * L * L],
                                                    [-12, -6 * L, 12, -6 * L],
                                                    [6 * L, 2 * L * L, -6 * L, 4 * L * L]])
        ml[np.ix_(bd, bd)] = m * L / 420.0 * np.array([[156, 22 * L, 54, -13 * L],
                                                      [22 * L, 4 * L * L, 13 * L, -3 * L * L],
                                                      [54, 13 * L, 156, -22 * L],
                                                      [-13 * L, -3 * L * L, -22 * L, 4 * L * L]])
        ke, me = T.T @ kl @ T, T.T @ ml @ T
        n = 3 * nn
        K, M = np.zeros((n, n)), np.zeros((n, n))
        for e in range(self.ne):
            idx = np.arange(3 * e, 3 * e + 6)
            K[np.ix_(idx, idx)] += ke
            M[np.ix_(idx, idx)] += me
        self.free = np.arange(3, n)  # node 0 clamped
        self.K, self.M = K, M
        self.C = a1 * M + a2 * K
        self.nodes_ref = self.root + np.outer(np.arange(nn) * le, self.dir)
        self.u, self.v, self.a = np.zeros(n), np.zeros(n), np.zeros(n)
        self.t = 0.0
        self._lu = {}

    def step(self, dt, f):
        b, g = self.beta, self.gamma
        fr = self.free
        if dt not in self._lu:
            A = self.K + g / (b * dt) * self.C + 1.0 / (b * dt * dt) * self.M
            self._lu = {dt: np.linalg.inv(A[np.ix_(fr, fr)])}
        u, v, a = self.u, self.v, self.a
        # predictors of Newmark's average acceleration
        up = u + dt * v + dt * dt * (0.5 - b) * a
        vp = v + dt * (1 - g) * a
        rhs = f + self.M @ (up / (b * dt * dt)) + self.C @ (g / (b * dt) * up - vp)
        un = np.zeros_like(u)
        un[fr] = self._lu[dt] @ rhs[fr]
        an = (un - up) / (b * dt * dt)
        vn = vp + g * dt * an
        self.u, self.v, self.a = un, vn, an
        self.t += dt

    def kinematics(self):
        u, v, a = (x.reshape(-1, 3) for x in (self.u, self.v, self.a))
        return {"x": self.nodes_ref + u[:, :2], "theta": u[:, 2].copy(), "v": v[:, :2].copy(),
                "omega": v[:, 2].copy(), "a": a[:, :2].copy(), "alpha": a[:, 2].copy()}

    def output(self):
        x = self.nodes_ref + self.u.reshape(-1, 3)[:, :2]
        d = x[-1] - self.root
        return {"time": self.t, "nodes": x, "tip": self.u[-3:-1].copy(), "R": float(np.hypot(*d)),
                "theta": math.degrees(math.atan2(d[1], d[0]))}

    def interface(self):
        return {"name": self.name, "root": self.root.tolist(), "direction": self.dir.tolist(), "length": self.L,
                "thickness": self.h, "n_elements": self.ne, "nodes": self.nodes_ref}

    def state(self):
        return (self.t, self.u.copy(), self.v.copy(), self.a.copy())

    def set_state(self, s):
        self.t, u, v, a = s
        self.u, self.v, self.a = u.copy(), v.copy(), a.copy()


def run_mac(token, label, nonce):
    """HMAC-SHA256(token, label NUL name NUL nonce) in hex (docs/protocol.md, section 5)."""
    msg = label + b"\0" + NAME.encode() + b"\0" + nonce.encode()
    return hmac.new(token.encode(), msg, hashlib.sha256).hexdigest()


# ----------------------------------------------------------------------------- requests
class Peer:
    """What the requests share: the link, the beams a config built, their states saved under tags,
    the structure's own dt and the steps taken so far."""

    def __init__(self, link):
        self.link, self.beams, self.saved, self.dt_s, self.steps = link, {}, {}, None, 0


def on_error(peer, msg):
    print(f"external_beam: coupler says: {msg['body'].get('reason')}", file=sys.stderr)


def on_config(peer, msg):
    """Build one linear beam per structure of the scene and answer with their interface."""
    cfg = msg["body"]["config"]
    sc = cfg["scene"]
    ss = sc.get("structure", {})
    peer.dt_s = float(cfg.get("dt") or ss.get("dt", 0.002))
    peer.beams = {st["name"]: LinearBeam(st, ss.get("beta", 0.25), ss.get("gamma", 0.5)) for st in sc["structures"]}
    beams = peer.beams
    peer.link.reply(msg, "config", {"interface": {
        "structures": [b.interface() for b in beams.values()],
        "kinematics": {n: b.kinematics() for n, b in beams.items()},
        "output": {n: b.output() for n, b in beams.items()}}})


def on_advance(peer, msg):
    """One window: the window's loads held over the structure's own sub-steps."""
    body, beams = msg["body"], peer.beams
    t0 = time.perf_counter()
    T = float(body["dt"])
    n_sub = max(1, int(round(T / peer.dt_s)))
    loads = body["data"].get("loads", {})
    for name, b in beams.items():
        F = np.asarray(loads.get(name, np.zeros((b.nn, 3))), float).reshape(-1)
        for _ in range(n_sub):
            b.step(T / n_sub, F)
    peer.steps += n_sub
    peer.link.reply(msg, "result", {"data": {
        "kinematics": {n: b.kinematics() for n, b in beams.items()},
        "output": {n: b.output() for n, b in beams.items()},
        "stats": {"steps": n_sub, "iterations": 1, "wall": time.perf_counter() - t0}}})


def on_save(peer, msg):
    body = msg["body"]
    tag = body.get("tag", "window")
    if body.get("export"):  # a checkpoint: send the state itself
        state = {n: dict(zip(("t", "u", "v", "a"), b.state())) for n, b in peer.beams.items()}
        peer.link.reply(msg, "save", {"tag": tag, "state": state})
    else:
        peer.saved[tag] = {n: b.state() for n, b in peer.beams.items()}
        peer.link.reply(msg, "save", {"tag": tag})


def on_restore(peer, msg):
    body = msg["body"]
    tag = body.get("tag", "window")
    for n, b in peer.beams.items():
        if "state" in body:
            st = body["state"][n]
            b.set_state((float(st["t"]), st["u"], st["v"], st["a"]))
        else:
            b.set_state(peer.saved[tag][n])
    peer.link.reply(msg, "restore", {"tag": tag})


def on_finalize(peer, msg):
    peer.link.reply(msg, "bye", {"stats": {"steps": peer.steps}})
    time.sleep(0.05)
    peer.link.close()
    return 0


#: request kind -> handler(peer, msg): None to go on, or the exit status
HANDLERS = {"error": on_error, "config": on_config, "advance": on_advance, "save": on_save,
            "restore": on_restore, "finalize": on_finalize}


# ----------------------------------------------------------------------------- main loop
def welcome(link, body, token, nonce):
    """Accept the coupler's welcome (it must prove the run's token when there is one)."""
    proof = body.get("proof")
    if token and not (isinstance(proof, str) and hmac.compare_digest(
            proof.encode(), run_mac(token, b"mpsfem-welcome", nonce).encode())):
        sys.exit("external_beam: the coupler did not prove that it knows the run's token; stopping")
    link.timeout = float(body.get("peer_timeout", 5.0))


def main(endpoint):
    link = Link(endpoint)
    hello = {"pid": os.getpid(), "program": "examples/external_beam.py"}
    token = os.environ.get("MPSFEM_RUN_TOKEN")
    nonce = None
    if token:  # prove the token without sending it
        nonce = os.urandom(16).hex()
        hello.update(nonce=nonce, auth=run_mac(token, b"mpsfem-hello", nonce))
    link.send("hello", hello)
    peer = Peer(link)
    welcomed = False
    while True:
        msg = link.recv(timeout=3600.0) if welcomed else link.recv(timeout=60.0)
        if msg is None:
            sys.exit("external_beam: no message from the coupler")
        kind, body = msg["kind"], msg["body"]
        if not welcomed and kind not in ("hello", "error"):
            continue  # nothing but the welcome counts before it
        try:
            if kind == "hello":
                welcome(link, body, token, nonce)
                welcomed = True
                continue
            handler = HANDLERS.get(kind)
            code = handler(peer, msg) if handler is not None else None
            if code is not None:
                return code
        except Exception as exc:  # answer the request with an error, as docs/protocol.md asks
            link.reply(msg, "error", {"code": "solver_error", "reason": f"external_beam: {exc}",
                                      "ref_kind": kind})


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "tcp://127.0.0.1:5555"))
