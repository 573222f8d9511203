"""Crafted wire messages shared by the wire tests (benchmarks/fuzz_protocol.py, a standalone
script, builds its own)."""
import msgpack
import numpy as np


def many_maps(sender: str, kind: str, seq: int, nmaps: int = 60, n: int = 60000) -> bytes:
    """A message from ``sender`` of ``kind`` whose body holds ``nmaps`` maps of ``n`` tiny entries each,
    every map and list within the protocol's length caps: costly to decode, valid to the size check."""
    digits = np.char.zfill(np.arange(n).astype("U7"), 7).astype("S7")
    e = np.empty((n, 9), "u1")
    e[:, 0], e[:, 8] = 0xA7, 0x00
    e[:, 1:8] = np.frombuffer(digits.tobytes(), "u1").reshape(n, 7)
    inner = b"\xdf" + n.to_bytes(4, "big") + e.tobytes()
    body = b"\xde" + nmaps.to_bytes(2, "big") + b"".join(msgpack.packb(f"k{i}") + inner for i in range(nmaps))
    head = msgpack.packb({"version": 1, "sender": sender, "kind": kind, "window": 0, "time": 0.0, "seq": seq})
    return b"\x87" + head[1:] + msgpack.packb("body") + body
