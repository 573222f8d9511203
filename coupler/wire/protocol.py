"""Wire protocol of the MPS-FEM coupler: msgpack messages with a versioned header.

Every message is one msgpack map with exactly these seven keys::

    version  int    protocol version, currently 1 (PROTOCOL_VERSION)
    sender   str    name of the sending process ("coupler", "fluid", ...)
    kind     str    one of KINDS ("hello", "config", "advance", ...)
    window   int    coupling window index (>= 0)
    time     float  physical time of the window (finite)
    seq      int    per-sender, per-connection message counter (>= 0)
    body     map    kind-specific payload with str keys

numpy arrays may appear anywhere in the body.  They travel as a tagged map::

    {"__nd__": True, "dtype": "<f8", "shape": [3, 2], "data": <bin, 48 bytes>}

with ``dtype`` one of ``DTYPES`` (little-endian only), ``shape`` a list of
non-negative ints and ``data`` the raw C-order bytes, whose length must be
``prod(shape) * itemsize``.  The key ``"__nd__"`` is reserved: any map that
contains it must be a valid array.

:func:`encode` turns a :class:`Message` into bytes and :func:`decode` turns
bytes back into a :class:`Message`.  Both raise :class:`ProtocolError` on
anything they refuse; ``decode`` never lets another exception type escape,
whatever bytes it is given.  :class:`SequenceChecker` enforces the ``seq``
rule per sender; the run token's proofs in the hello and the welcome are coupler/wire/token.py.
The full specification is ``docs/protocol.md``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Hashable

import msgpack
import numpy as np

from adapters.base import ErrorCode
from adapters.statecodec import unpack_in_pieces

__all__ = [
    "PROTOCOL_VERSION",
    "KINDS",
    "DTYPES",
    "DEFAULT_MAX_BYTES",
    "MAX_DEPTH",
    "MAX_NDIM",
    "MAX_MAP_LEN",
    "MAX_ARRAY_LEN",
    "ProtocolError",
    "Message",
    "encode",
    "decode",
    "error_body",
    "SequenceChecker",
    "valid_name",
    "HELLO_MAX_BYTES",
    "decode_hello",
]

#: The protocol version this module speaks.  Receivers refuse any other.
PROTOCOL_VERSION = 1

#: The message kinds.  Anything else is refused with code "unknown_kind".
KINDS = frozenset(
    {
        "hello",
        "config",
        "advance",
        "result",
        "save",
        "restore",
        "heartbeat",
        "error",
        "finalize",
        "bye",
    }
)

#: Array dtypes allowed on the wire, as numpy ``dtype.str`` spellings.
DTYPES = {
    "<f8": np.dtype("<f8"),
    "<f4": np.dtype("<f4"),
    "<i8": np.dtype("<i8"),
    "<i4": np.dtype("<i4"),
    "|u1": np.dtype("|u1"),
    "|b1": np.dtype("|b1"),
}

#: Default limit on the size of one encoded message (256 MiB).
DEFAULT_MAX_BYTES = 256 * 1024 * 1024

#: Maximum nesting depth of maps/lists in a body (the body itself is depth 1).
MAX_DEPTH = 32

#: Maximum number of array dimensions.
MAX_NDIM = 32

#: Decoding limits passed to msgpack (``max_map_len`` / ``max_array_len``): a map or list longer
#: than this is refused from its header, before its entries are read, so a message of millions
#: of tiny entries costs no decoding time.  Bulk data travels as arrays (one bin each).
MAX_MAP_LEN = 65536
MAX_ARRAY_LEN = 1 << 20

#: Messages larger than this are decoded incrementally, STREAM_CHUNK bytes at a time, yielding
#: the interpreter between chunks: a large message never holds the GIL for long, so other
#: threads (the transport's heartbeats) keep running while it is decoded.
STREAM_BYTES = 1 << 20
STREAM_CHUNK = 256 * 1024

#: A connection that has not said hello may send at most this many bytes (a hello is ~200), and
#: its message is decoded under HELLO_LIMITS: no map or list of more than 16 entries, no string or
#: bin longer than 256 bytes, so that a stranger's message costs microseconds to decode whatever it
#: holds (before, 65,000 empty lists under the old 64 KiB cap took up to 438 ms each; issue 23).
HELLO_MAX_BYTES = 4096
HELLO_LIMITS = dict(max_map_len=16, max_array_len=16, max_str_len=256, max_bin_len=256, max_ext_len=0)

#: Arrays of at least this many bytes are packed from a view of their memory, not a copy.
ZERO_COPY_BYTES = 4096

#: Header keys, in the order they are written.
HEADER_KEYS = ("version", "sender", "kind", "window", "time", "seq", "body")

_ND_KEY = "__nd__"
_ND_KEYS = frozenset({_ND_KEY, "dtype", "shape", "data"})
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,63}")
_INT64_MIN = -(2**63)
_UINT64_MAX = 2**64 - 1


class ProtocolError(Exception):
    """A message was refused.

    ``code`` is a short machine-readable word (see ``docs/protocol.md``,
    "Error codes"); ``reason`` is a one-line human-readable explanation.
    """

    def __init__(self, reason: str, code: str = ErrorCode.MALFORMED):
        super().__init__(f"{code}: {reason}")
        self.reason = reason
        self.code = code


def valid_name(name: Any) -> bool:
    """True if ``name`` is an acceptable sender name (letter, then up to 63
    letters, digits, ``_``, ``.`` or ``-``)."""
    return isinstance(name, str) and _NAME_RE.fullmatch(name) is not None


@dataclass(frozen=True)
class Message:
    """One protocol message.  ``body`` is a dict with str keys."""

    sender: str
    kind: str
    window: int = 0
    time: float = 0.0
    seq: int = 0
    body: dict = field(default_factory=dict)
    version: int = PROTOCOL_VERSION


def error_body(code: str, reason: str, ref: Message | None = None) -> dict:
    """The body of an "error" message answering ``ref`` (or nothing); ``code`` an
    :class:`adapters.base.ErrorCode` (sent as its plain string)."""
    return {
        "code": str(code),
        "reason": reason,
        "ref_kind": ref.kind if ref is not None else None,
        "ref_seq": ref.seq if ref is not None else None,
    }


# ----------------------------------------------------------------------------
# encoding
# ----------------------------------------------------------------------------


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _array_to_wire(arr: np.ndarray) -> dict:
    dt = arr.dtype
    if dt.byteorder == ">":  # big-endian input: convert values, keep meaning
        dt = dt.newbyteorder("<")
        arr = arr.astype(dt)
    key = dt.str
    if key not in DTYPES:
        raise ProtocolError(
            f"array dtype {arr.dtype} not allowed (allowed: {', '.join(DTYPES)})",
            ErrorCode.BAD_ARRAY,
        )
    if arr.ndim > MAX_NDIM:
        raise ProtocolError(f"array has {arr.ndim} dimensions (max {MAX_NDIM})", ErrorCode.BAD_ARRAY)
    return {
        _ND_KEY: True,
        "dtype": key,
        "shape": [int(n) for n in arr.shape],
        # a large C-ordered array is packed straight from its memory (msgpack copies it once, into
        # the message); the bytes are the same as tobytes' (tests/wire/test_protocol.py)
        "data": memoryview(arr.reshape(-1)).cast("B") if arr.nbytes >= ZERO_COPY_BYTES and arr.flags.c_contiguous
        else arr.tobytes(order="C"),
    }


def _to_wire(obj: Any, depth: int) -> Any:
    """Check a body value and convert it into plain msgpack-able objects."""
    if obj is None or isinstance(obj, (bool, str, bytes, float)):
        return obj
    if _is_int(obj):
        if not (_INT64_MIN <= obj <= _UINT64_MAX):
            raise ProtocolError(f"integer {obj} does not fit in 64 bits", ErrorCode.BAD_FIELD)
        return obj
    if isinstance(obj, np.ndarray):
        return _array_to_wire(obj)
    if isinstance(obj, np.generic):  # numpy scalar: send the Python value
        if isinstance(obj, (np.bool_, np.integer, np.floating)):
            return _to_wire(obj.item(), depth)
        raise ProtocolError(f"numpy scalar of type {obj.dtype} not allowed", ErrorCode.BAD_FIELD)
    if isinstance(obj, (bytearray, memoryview)):
        return bytes(obj)
    if depth >= MAX_DEPTH:
        raise ProtocolError(f"body nested deeper than {MAX_DEPTH} levels", ErrorCode.BAD_FIELD)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ProtocolError(f"map key {k!r} is not a str", ErrorCode.BAD_FIELD)
            if k == _ND_KEY:
                raise ProtocolError(f"map key {_ND_KEY!r} is reserved for arrays", ErrorCode.BAD_FIELD)
            out[k] = _to_wire(v, depth + 1)
        return out
    if isinstance(obj, (list, tuple)):
        return [_to_wire(v, depth + 1) for v in obj]
    raise ProtocolError(f"value of type {type(obj).__name__} cannot be sent", ErrorCode.BAD_FIELD)


def _check_header(version, sender, kind, window, time, seq, body) -> None:
    """Type and range checks shared by encode and decode."""
    if not _is_int(version):
        raise ProtocolError(f"version must be an int, got {type(version).__name__}", ErrorCode.BAD_FIELD)
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"unsupported protocol version {version} (this side speaks {PROTOCOL_VERSION})",
            ErrorCode.BAD_VERSION,
        )
    if not isinstance(sender, str):
        raise ProtocolError(f"sender must be a str, got {type(sender).__name__}", ErrorCode.BAD_FIELD)
    if not valid_name(sender):
        raise ProtocolError(f"invalid sender name {sender[:80]!r}", ErrorCode.BAD_FIELD)
    if not isinstance(kind, str):
        raise ProtocolError(f"kind must be a str, got {type(kind).__name__}", ErrorCode.BAD_FIELD)
    if kind not in KINDS:
        raise ProtocolError(f"unknown message kind {kind[:80]!r}", ErrorCode.UNKNOWN_KIND)
    if not _is_int(window) or not (0 <= window <= _UINT64_MAX):
        raise ProtocolError(f"window must be a non-negative int, got {window!r:.80}", ErrorCode.BAD_FIELD)
    if not isinstance(time, float):
        raise ProtocolError(f"time must be a float, got {type(time).__name__}", ErrorCode.BAD_FIELD)
    if not math.isfinite(time):
        raise ProtocolError(f"time must be finite, got {time!r}", ErrorCode.BAD_FIELD)
    if not _is_int(seq) or not (0 <= seq <= _UINT64_MAX):
        raise ProtocolError(f"seq must be a non-negative int, got {seq!r:.80}", ErrorCode.BAD_FIELD)
    if not isinstance(body, dict):
        raise ProtocolError(f"body must be a map, got {type(body).__name__}", ErrorCode.BAD_FIELD)


def encode(msg: Message, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
    """Encode ``msg`` to bytes; raise ProtocolError if it cannot be sent.

    ``time`` may be given as an int (it is converted to float).  Arrays are
    copied into little-endian C-order bytes; numpy scalars are sent as plain
    ints/floats/bools.
    """
    time = float(msg.time) if _is_int(msg.time) or isinstance(msg.time, np.floating) else msg.time
    window = int(msg.window) if isinstance(msg.window, np.integer) else msg.window
    seq = int(msg.seq) if isinstance(msg.seq, np.integer) else msg.seq
    _check_header(msg.version, msg.sender, msg.kind, window, time, seq, msg.body)
    wire = {
        "version": msg.version,
        "sender": msg.sender,
        "kind": msg.kind,
        "window": window,
        "time": time,
        "seq": seq,
        "body": _to_wire(msg.body, 1),
    }
    try:
        data = msgpack.packb(wire, use_bin_type=True)
    except Exception as exc:  # should not happen after _to_wire
        raise ProtocolError(f"msgpack could not pack the message: {exc}", ErrorCode.BAD_FIELD) from None
    if len(data) > max_bytes:
        raise ProtocolError(
            f"encoded message is {len(data)} bytes (limit {max_bytes})", ErrorCode.TOO_LARGE
        )
    return data


# ----------------------------------------------------------------------------
# decoding
# ----------------------------------------------------------------------------


def _array_from_wire(m: dict) -> np.ndarray:
    if set(m) != _ND_KEYS:
        raise ProtocolError(
            f"array map must have exactly the keys {sorted(_ND_KEYS)}, got {sorted(map(str, m))}",
            ErrorCode.BAD_ARRAY,
        )
    if m[_ND_KEY] is not True:
        raise ProtocolError(f"array tag {_ND_KEY!r} must be true", ErrorCode.BAD_ARRAY)
    dtype, shape, data = m["dtype"], m["shape"], m["data"]
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise ProtocolError(
            f"array dtype {dtype!r:.40} not allowed (allowed: {', '.join(DTYPES)})", ErrorCode.BAD_ARRAY
        )
    if not isinstance(shape, list):
        raise ProtocolError("array shape must be a list", ErrorCode.BAD_ARRAY)
    if len(shape) > MAX_NDIM:
        raise ProtocolError(f"array has {len(shape)} dimensions (max {MAX_NDIM})", ErrorCode.BAD_ARRAY)
    count = 1
    for n in shape:
        if not _is_int(n) or n < 0:
            raise ProtocolError(f"array shape entries must be ints >= 0, got {n!r:.40}", ErrorCode.BAD_ARRAY)
        count *= n
    if not isinstance(data, bytes):
        raise ProtocolError("array data must be msgpack bin", ErrorCode.BAD_ARRAY)
    dt = DTYPES[dtype]
    if count * dt.itemsize != len(data):
        raise ProtocolError(
            f"array data is {len(data)} bytes but shape {shape} of {dtype} needs "
            f"{count * dt.itemsize}",
            ErrorCode.BAD_ARRAY,
        )
    if dt.kind == "b" and data.strip(b"\x00\x01"):
        raise ProtocolError("bool array data must contain only bytes 0 and 1", ErrorCode.BAD_ARRAY)
    return np.frombuffer(data, dtype=dt).reshape(tuple(shape)).copy()


def _from_wire(obj: Any, depth: int) -> Any:
    """Check a decoded body value and turn tagged maps into arrays."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    if depth >= MAX_DEPTH and isinstance(obj, (dict, list)):
        raise ProtocolError(f"body nested deeper than {MAX_DEPTH} levels", ErrorCode.BAD_FIELD)
    if isinstance(obj, dict):
        if _ND_KEY in obj:
            return _array_from_wire(obj)
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ProtocolError(f"map key {k!r:.40} is not a str", ErrorCode.BAD_FIELD)
            out[k] = _from_wire(v, depth + 1)
        return out
    if isinstance(obj, list):
        return [_from_wire(v, depth + 1) for v in obj]
    # msgpack.ExtType, msgpack.Timestamp, ...
    raise ProtocolError(f"msgpack value of type {type(obj).__name__} not allowed", ErrorCode.BAD_FIELD)


def _unpack_stream(data, size: int, limits: dict):
    """msgpack.unpackb in STREAM_CHUNK pieces (the same result and errors), yielding between them
    (adapters/statecodec.py: unpack_in_pieces, shared with the states' decoding)."""
    return unpack_in_pieces(data, limits, STREAM_CHUNK)


def _decode(data: Any, max_bytes: int, budget: dict | None = None) -> Message:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"expected bytes, got {type(data).__name__}", ErrorCode.MALFORMED)
    size = memoryview(data).nbytes
    if size > max_bytes:
        raise ProtocolError(f"message is {size} bytes (limit {max_bytes})", ErrorCode.TOO_LARGE)
    if size == 0:
        raise ProtocolError("empty message", ErrorCode.MALFORMED)
    limits = dict(raw=False, strict_map_key=True, use_list=True, max_str_len=size, max_bin_len=size,
                  max_map_len=min(MAX_MAP_LEN, size), max_array_len=min(MAX_ARRAY_LEN, size))
    limits.update(budget or {})
    try:
        obj = msgpack.unpackb(data, **limits) if size <= STREAM_BYTES else _unpack_stream(data, size, limits)
    except Exception as exc:
        raise ProtocolError(
            f"not a valid msgpack object ({type(exc).__name__}: {str(exc)[:80]})", ErrorCode.MALFORMED
        ) from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"message must be a msgpack map, got {type(obj).__name__}", ErrorCode.MALFORMED)
    if "version" not in obj:
        raise ProtocolError("header field 'version' missing", ErrorCode.BAD_FIELD)
    version = obj["version"]
    if _is_int(version) and version != PROTOCOL_VERSION:
        # refuse foreign versions before looking at any other field
        raise ProtocolError(
            f"unsupported protocol version {version} (this side speaks {PROTOCOL_VERSION})",
            ErrorCode.BAD_VERSION,
        )
    keys = set(obj)
    if keys != set(HEADER_KEYS):
        missing = sorted(set(HEADER_KEYS) - keys)
        extra = sorted(repr(k)[:40] for k in keys - set(HEADER_KEYS))
        raise ProtocolError(f"header fields missing {missing}, unexpected {extra}", ErrorCode.BAD_FIELD)
    _check_header(*(obj[k] for k in HEADER_KEYS))
    body = _from_wire(obj["body"], 1)
    return Message(
        sender=obj["sender"],
        kind=obj["kind"],
        window=obj["window"],
        time=obj["time"],
        seq=obj["seq"],
        body=body,
        version=version,
    )


def decode(data: bytes, max_bytes: int = DEFAULT_MAX_BYTES) -> Message:
    """Decode one message; raise ProtocolError (and nothing else) if refused."""
    try:
        return _decode(data, max_bytes)
    except ProtocolError:
        raise
    except Exception as exc:  # defensive: no other exception type may escape
        raise ProtocolError(
            f"undecodable message ({type(exc).__name__}: {str(exc)[:80]})", ErrorCode.MALFORMED
        ) from None


def decode_hello(data: bytes) -> Message:
    """Decode the message of a connection that has not said hello (a stranger's): at most
    HELLO_MAX_BYTES, under the element budget HELLO_LIMITS; ProtocolError (and nothing else) if
    refused. The hub calls it before it knows who sent the frame, so it must stay cheap."""
    try:
        return _decode(data, HELLO_MAX_BYTES, HELLO_LIMITS)
    except ProtocolError as exc:
        if exc.code == ErrorCode.TOO_LARGE:
            raise ProtocolError(f"{exc.reason}: a connection that has not said hello may send "
                                f"{HELLO_MAX_BYTES} bytes at most", exc.code) from None
        raise
    except Exception as exc:
        raise ProtocolError(
            f"undecodable message ({type(exc).__name__}: {str(exc)[:80]})", ErrorCode.MALFORMED
        ) from None


# ----------------------------------------------------------------------------
# sequence numbers
# ----------------------------------------------------------------------------


class SequenceChecker:
    """Enforces the ``seq`` rule per sender.

    The first message seen from a sender (or the first after :meth:`forget`)
    fixes the baseline.  After that each message must carry exactly the
    previous accepted seq + 1.  A repeated or older seq (replay, reordering)
    is refused and the baseline is kept.  A seq that jumps ahead (lost
    messages) is refused once, and the checker resynchronises on it so the
    sender is not locked out.  With ``allow_gaps=True`` jumps ahead are
    accepted silently and only replays are refused.
    """

    def __init__(self, allow_gaps: bool = False):
        self.allow_gaps = allow_gaps
        self._last: dict[Hashable, int] = {}

    def check(self, sender: Hashable, seq: int) -> None:
        """Accept ``seq`` from ``sender`` or raise ProtocolError("out_of_sequence")."""
        last = self._last.get(sender)
        if last is None:
            self._last[sender] = seq
            return
        if seq <= last:
            raise ProtocolError(
                f"seq {seq} from {sender!r} is not after the last accepted seq {last}",
                ErrorCode.OUT_OF_SEQUENCE,
            )
        self._last[sender] = seq
        if seq != last + 1 and not self.allow_gaps:
            raise ProtocolError(
                f"seq {seq} from {sender!r} skips {seq - last - 1} message(s) after {last}",
                ErrorCode.OUT_OF_SEQUENCE,
            )

    def last(self, sender: Hashable) -> int | None:
        """The last accepted seq of ``sender`` (None if none yet)."""
        return self._last.get(sender)

    def forget(self, sender: Hashable) -> None:
        """Drop the baseline for ``sender`` (e.g. on a new hello)."""
        self._last.pop(sender, None)
